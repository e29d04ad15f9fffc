//! Reading scenario text: the bounded file read, TOML parsing, and errors
//! that name the file, the line and the key.

use super::{MAX_SCENARIO_BYTES, Scenario};
use std::fmt;
use std::path::{Path, PathBuf};

impl Scenario {
    /// Reads and validates a scenario file: a regular file (a FIFO or a
    /// device could never end) of at most [`MAX_SCENARIO_BYTES`].
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let error = |message: String| ScenarioError {
            file: path.to_path_buf(),
            line: None,
            key: None,
            message,
        };
        let text = read_limited(path, MAX_SCENARIO_BYTES)
            .map_err(|e| error(format!("cannot read scenario file: {e}")))?;
        Scenario::from_toml_str(&text, path)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Scenario, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError {
            file: file.to_path_buf(),
            line: e.span().map(|s| line_of(text, s.start)),
            key: None,
            message: e.message().trim().to_string(),
        })?;
        scenario.validate(file, Some(text))?;
        Ok(scenario)
    }
}

/// The text of the regular file at `path`, if it has at most `limit` bytes.
/// Opened without blocking (a FIFO would wait for a writer) and checked on
/// the open file, so it cannot be swapped between check and read.
pub fn read_limited(path: &Path, limit: u64) -> std::io::Result<String> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    if !file.metadata()?.is_file() {
        return Err(std::io::Error::other("not a regular file"));
    }
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::other(format!("larger than {limit} bytes")));
    }
    String::from_utf8(bytes).map_err(|_| std::io::Error::other("not UTF-8 text"))
}

#[derive(Clone, Debug, PartialEq)]
pub(super) enum KeyPart {
    Key(String),
    Index(usize),
}

pub(super) fn key_display(path: &[KeyPart]) -> String {
    let mut s = String::new();
    for part in path {
        match part {
            KeyPart::Key(k) if s.is_empty() => s.push_str(k),
            KeyPart::Key(k) => {
                s.push('.');
                s.push_str(k);
            }
            KeyPart::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The line of the deepest part of `path` present in the document: the key
/// itself, or the table it is missing from.
pub(super) fn line_of_key(text: &str, path: &[KeyPart]) -> Option<usize> {
    use toml::de::{DeTable, DeValue};
    let root = DeTable::parse(text).ok()?;
    let mut table = root.get_ref();
    let mut array: Option<&[toml::Spanned<DeValue<'_>>]> = None;
    let mut best = None;
    for part in path {
        let found = match (part, array) {
            (KeyPart::Index(i), Some(items)) => {
                items.get(*i).map(|v| (v.span().start, v.get_ref()))
            }
            (KeyPart::Key(k), None) => table
                .iter()
                .find(|(key, _)| key.get_ref().as_ref() == k.as_str())
                .map(|(key, v)| (key.span().start, v.get_ref())),
            _ => None,
        };
        let Some((offset, value)) = found else { break };
        best = Some(line_of(text, offset));
        array = None;
        match value {
            DeValue::Table(t) => table = t,
            DeValue::Array(items) => array = Some(items.as_ref()),
            _ => break,
        }
    }
    best
}

/// A scenario that could not be loaded: the file, the line and key when
/// known, and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub struct ScenarioError {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(key) = &self.key {
            write!(f, ": `{key}`")?;
        }
        write!(f, ": {}", self.message)
    }
}
