//! The sweep's results as one table: a row per point, the axes and every
//! scalar figure of its `summary.json` as columns; written as CSV and
//! Parquet.

use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// One cell. Summary figures are numbers, booleans or strings; a point that
/// lacks a column (it failed, or its summary has no such figure) has `Null`.
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    Null,
    Bool(bool),
    Int(i64),
    Float(f64),
    Text(String),
}

impl Cell {
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Cell::Int(v) => Some(v as f64),
            Cell::Float(v) => Some(v),
            Cell::Bool(v) => Some(f64::from(u8::from(v))),
            Cell::Null | Cell::Text(_) => None,
        }
    }

    pub fn from_toml(value: &toml::Value) -> Cell {
        match value {
            toml::Value::Boolean(b) => Cell::Bool(*b),
            toml::Value::Integer(i) => Cell::Int(*i),
            toml::Value::Float(f) => Cell::Float(*f),
            other => Cell::Text(super::spec::Display(other).to_string()),
        }
    }

    fn csv(&self) -> String {
        match self {
            Cell::Null => String::new(),
            Cell::Bool(b) => b.to_string(),
            Cell::Int(i) => i.to_string(),
            Cell::Float(f) => f.to_string(),
            Cell::Text(t) if t.contains([',', '"', '\n', '\r']) => {
                format!("\"{}\"", t.replace('"', "\"\""))
            }
            Cell::Text(t) => t.clone(),
        }
    }
}

/// Columns in order, rows of cells.
#[derive(Debug, Default)]
pub struct Table {
    pub columns: Vec<String>,
    index: HashMap<String, usize>,
    pub rows: Vec<Vec<Cell>>,
}

impl Table {
    pub fn column(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    /// Adds a row from (column, cell) pairs; new columns are appended.
    pub fn push(&mut self, cells: Vec<(String, Cell)>) {
        let mut row = vec![Cell::Null; self.columns.len()];
        for (name, cell) in cells {
            let at = match self.index.get(&name) {
                Some(&at) => at,
                None => {
                    self.index.insert(name.clone(), self.columns.len());
                    self.columns.push(name);
                    for r in &mut self.rows {
                        r.push(Cell::Null);
                    }
                    row.push(Cell::Null);
                    self.columns.len() - 1
                }
            };
            row[at] = cell;
        }
        self.rows.push(row);
    }

    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut text = self
            .columns
            .iter()
            .map(|c| Cell::Text(c.clone()).csv())
            .collect::<Vec<_>>()
            .join(",");
        text.push('\n');
        for row in &self.rows {
            text.push_str(&row.iter().map(Cell::csv).collect::<Vec<_>>().join(","));
            text.push('\n');
        }
        swarm_common::results::write_atomically(path, text.as_bytes())
    }

    /// Writes the table as one Parquet row group: a column of integers is
    /// INT64, of numbers DOUBLE, of booleans BOOLEAN, anything else UTF-8
    /// text; every column is optional (null where a point lacks it).
    pub fn write_parquet(&self, path: &Path) -> Result<(), parquet::errors::ParquetError> {
        use parquet::basic::{LogicalType, Repetition, Type as Physical};
        use parquet::column::writer::ColumnWriter;
        use parquet::data_type::ByteArray;
        use parquet::file::properties::WriterProperties;
        use parquet::file::writer::SerializedFileWriter;
        use parquet::schema::types::Type;

        let kinds: Vec<Kind> = (0..self.columns.len()).map(|c| self.kind(c)).collect();
        let fields = self
            .columns
            .iter()
            .zip(&kinds)
            .map(|(name, kind)| {
                let builder = match kind {
                    Kind::Int => Type::primitive_type_builder(name, Physical::INT64),
                    Kind::Float => Type::primitive_type_builder(name, Physical::DOUBLE),
                    Kind::Bool => Type::primitive_type_builder(name, Physical::BOOLEAN),
                    Kind::Text => Type::primitive_type_builder(name, Physical::BYTE_ARRAY)
                        .with_logical_type(Some(LogicalType::String)),
                };
                builder
                    .with_repetition(Repetition::OPTIONAL)
                    .build()
                    .map(Arc::new)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let schema = Type::group_type_builder("results")
            .with_fields(fields)
            .build()?;
        let props = Arc::new(WriterProperties::builder().build());
        let mut writer = SerializedFileWriter::new(Vec::new(), Arc::new(schema), props)?;
        let mut group = writer.next_row_group()?;
        let mut column = 0;
        while let Some(mut col) = group.next_column()? {
            let cells = self.rows.iter().map(|r| &r[column]);
            let levels: Vec<i16> = cells.clone().map(|c| i16::from(*c != Cell::Null)).collect();
            match col.untyped() {
                ColumnWriter::Int64ColumnWriter(w) => {
                    let values: Vec<i64> = cells
                        .filter_map(|c| match c {
                            Cell::Int(v) => Some(*v),
                            _ => None,
                        })
                        .collect();
                    w.write_batch(&values, Some(&levels), None)?;
                }
                ColumnWriter::DoubleColumnWriter(w) => {
                    let values: Vec<f64> = cells.filter_map(Cell::as_f64).collect();
                    w.write_batch(&values, Some(&levels), None)?;
                }
                ColumnWriter::BoolColumnWriter(w) => {
                    let values: Vec<bool> = cells
                        .filter_map(|c| match c {
                            Cell::Bool(v) => Some(*v),
                            _ => None,
                        })
                        .collect();
                    w.write_batch(&values, Some(&levels), None)?;
                }
                ColumnWriter::ByteArrayColumnWriter(w) => {
                    let values: Vec<ByteArray> = cells
                        .filter(|c| **c != Cell::Null)
                        .map(|c| ByteArray::from(text_of(c).as_str()))
                        .collect();
                    w.write_batch(&values, Some(&levels), None)?;
                }
                _ => unreachable!("the schema has only INT64, DOUBLE, BOOLEAN and BYTE_ARRAY"),
            }
            col.close()?;
            column += 1;
        }
        group.close()?;
        let bytes = writer.into_inner()?;
        swarm_common::results::write_atomically(path, &bytes)?;
        Ok(())
    }

    /// The narrowest type that holds every non-null cell of `column`.
    fn kind(&self, column: usize) -> Kind {
        let mut kind = None;
        for row in &self.rows {
            let this = match row[column] {
                Cell::Null => continue,
                Cell::Bool(_) => Kind::Bool,
                Cell::Int(_) => Kind::Int,
                Cell::Float(_) => Kind::Float,
                Cell::Text(_) => Kind::Text,
            };
            kind = Some(match (kind, this) {
                (None, k) => k,
                (Some(a), b) if a == b => a,
                (Some(Kind::Int | Kind::Float), Kind::Int | Kind::Float) => Kind::Float,
                _ => Kind::Text,
            });
        }
        kind.unwrap_or(Kind::Text)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Bool,
    Int,
    Float,
    Text,
}

fn text_of(cell: &Cell) -> String {
    match cell {
        Cell::Text(t) => t.clone(),
        other => other.csv(),
    }
}

/// A summary's scalar figures as (dotted name, cell): nested objects
/// (`messages.fixes_fused`) and objects in lists (`detection.0.caught`) are
/// flattened, and every list gives its length (`events.count`);
/// the elements of lists of numbers (per-agent rows, matrices) stay in the
/// point's summary.json.
pub fn figures(summary: &Value) -> Vec<(String, Cell)> {
    let mut out = Vec::new();
    flatten(summary, String::new(), &mut out);
    out
}

fn flatten(value: &Value, name: String, out: &mut Vec<(String, Cell)>) {
    let join = |key: &str| match name.is_empty() {
        true => key.to_string(),
        false => format!("{name}.{key}"),
    };
    match value {
        Value::Object(map) => {
            for (key, v) in map {
                flatten(v, join(key), out);
            }
        }
        Value::Array(items) => {
            out.push((join("count"), Cell::Int(items.len() as i64)));
            if items.iter().all(Value::is_object) {
                for (i, v) in items.iter().enumerate() {
                    flatten(v, join(&i.to_string()), out);
                }
            }
        }
        Value::Null => out.push((name, Cell::Null)),
        Value::Bool(b) => out.push((name, Cell::Bool(*b))),
        Value::Number(n) => out.push((
            name,
            n.as_i64()
                .map_or_else(|| Cell::Float(n.as_f64().unwrap_or(f64::NAN)), Cell::Int),
        )),
        Value::String(s) => out.push((name, Cell::Text(s.clone()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summaries_flatten_to_scalar_columns() {
        let summary = serde_json::json!({
            "collisions": 2,
            "min_distance_m": 0.25,
            "trust_enabled": true,
            "messages": { "fixes_fused": 10 },
            "detection": [{ "id": 3, "rate": 0.5 }],
            "trust_min": [[1.0, 0.5], [0.5, 1.0]],
            "mode": "sim",
        });
        let cells = figures(&summary);
        let get = |k: &str| cells.iter().find(|(n, _)| n == k).map(|(_, c)| c.clone());
        assert_eq!(get("collisions"), Some(Cell::Int(2)));
        assert_eq!(get("min_distance_m"), Some(Cell::Float(0.25)));
        assert_eq!(get("messages.fixes_fused"), Some(Cell::Int(10)));
        assert_eq!(get("detection.0.rate"), Some(Cell::Float(0.5)));
        assert_eq!(get("trust_min"), None, "matrices stay in summary.json");
        assert_eq!(get("trust_min.count"), Some(Cell::Int(2)));
        assert_eq!(get("detection.count"), Some(Cell::Int(1)));
        assert_eq!(get("mode"), Some(Cell::Text("sim".into())));
    }

    #[test]
    fn csv_quotes_what_needs_it_and_leaves_missing_cells_empty() {
        let mut t = Table::default();
        t.push(vec![
            ("a".into(), Cell::Int(1)),
            ("b".into(), Cell::Text("x,y".into())),
        ]);
        t.push(vec![
            ("a".into(), Cell::Int(2)),
            ("c".into(), Cell::Text("say \"hi\"".into())),
        ]);
        let dir = std::env::temp_dir().join(format!("swarm-table-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.csv");
        t.write_csv(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(text, "a,b,c\n1,\"x,y\",\n2,,\"say \"\"hi\"\"\"\n");
    }

    #[test]
    fn parquet_holds_the_table_with_its_types_and_nulls() {
        use parquet::file::reader::{FileReader, SerializedFileReader};
        use parquet::record::Field;
        let mut t = Table::default();
        t.push(vec![
            ("seed".into(), Cell::Int(1)),
            ("rmse".into(), Cell::Float(0.5)),
            ("ok".into(), Cell::Bool(true)),
            ("name".into(), Cell::Text("a".into())),
        ]);
        t.push(vec![
            ("seed".into(), Cell::Int(2)),
            ("rmse".into(), Cell::Int(1)),
        ]);
        let dir = std::env::temp_dir().join(format!("swarm-parquet-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.parquet");
        t.write_parquet(&path).unwrap();
        let reader = SerializedFileReader::new(std::fs::File::open(&path).unwrap()).unwrap();
        assert_eq!(reader.metadata().file_metadata().num_rows(), 2);
        let rows: Vec<_> = reader
            .get_row_iter(None)
            .unwrap()
            .map(Result::unwrap)
            .collect();
        std::fs::remove_dir_all(&dir).unwrap();
        let fields = |i: usize| -> Vec<(String, Field)> {
            rows[i]
                .get_column_iter()
                .map(|(n, f)| (n.clone(), f.clone()))
                .collect()
        };
        assert_eq!(
            fields(0),
            vec![
                ("seed".into(), Field::Long(1)),
                ("rmse".into(), Field::Double(0.5)),
                ("ok".into(), Field::Bool(true)),
                ("name".into(), Field::Str("a".into())),
            ]
        );
        assert_eq!(
            fields(1)[1],
            ("rmse".into(), Field::Double(1.0)),
            "int widened"
        );
        assert_eq!(fields(1)[2], ("ok".into(), Field::Null));
    }
}
