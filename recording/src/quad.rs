//! A quadrotor flight's `recording.mcap` (`swarm quad`): the vehicle's 3D
//! pose on `/tf` (`FrameTransforms`, world → `quad`) and a `/scene`
//! (`SceneUpdate`) with the vehicle's body and arms, the reference point
//! and the whole reference trajectory, so Foxglove's 3D panel shows it
//! flying.
//!
//! The flight is given in NED (north, east, down) with the attitude body
//! FRD → NED; Foxglove's frames are z-up, so the file's `world` frame is
//! north-west-up and the body frame front-left-up (both a rotation by π
//! about the x axis of the NED/FRD ones).

use crate::encode::{rgba, timestamp};
use crate::error::RecordingError;
use crate::writer::{McapWriter, create_mcap, encode_message, finish_mcap, write_message};
use foxglove::Encode;
use foxglove::messages::{
    Color, CubePrimitive, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose, Quaternion,
    SceneEntity, SceneUpdate, SpherePrimitive, Vector3, line_primitive,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const WORLD_FRAME: &str = "world";
const QUAD_FRAME: &str = "quad";

/// One recorded instant of a flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadSample {
    /// Flight time (s).
    pub time: f64,
    pub position_ned: [f64; 3],
    /// Body FRD → NED, as (w, x, y, z).
    pub attitude_wxyz: [f64; 4],
    pub reference_ned: [f64; 3],
}

/// Writes a flight's recording.
pub struct QuadRecorder {
    path: PathBuf,
    writer: McapWriter,
    tf: u16,
    scene: u16,
    sequence: u32,
    buf: Vec<u8>,
    /// The reference trajectory, drawn in every scene.
    reference_path: Vec<Point3>,
    arm: f64,
}

fn world_point(ned: &[f64; 3]) -> Point3 {
    Point3 {
        x: ned[0],
        y: -ned[1],
        z: -ned[2],
    }
}

fn world_vector(ned: &[f64; 3]) -> Vector3 {
    let p = world_point(ned);
    Vector3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

/// q_c q q_c⁻¹ with q_c the rotation by π about x: (w, x, −y, −z).
fn world_rotation(q: &[f64; 4]) -> Quaternion {
    Quaternion {
        w: q[0],
        x: q[1],
        y: -q[2],
        z: -q[3],
    }
}

const IDENTITY: Quaternion = Quaternion {
    x: 0.0,
    y: 0.0,
    z: 0.0,
    w: 1.0,
};

impl QuadRecorder {
    /// Creates (truncates) `path`; `reference_path` (NED) is the reference
    /// trajectory, `arm` the motor-to-centre distance (m) for the body.
    pub fn create(
        path: &Path,
        reference_path: &[[f64; 3]],
        arm: f64,
    ) -> Result<Self, RecordingError> {
        let write_err = |source| RecordingError::Write {
            path: path.into(),
            source,
        };
        let mut writer = create_mcap(path)?;
        let mut channel = |topic: &str, schema: foxglove::Schema| {
            let id = writer.add_schema(&schema.name, &schema.encoding, &schema.data)?;
            writer.add_channel(id, topic, "protobuf", &BTreeMap::new())
        };
        let tf = channel(
            "/tf",
            FrameTransforms::get_schema().expect("well-known schema"),
        )
        .map_err(write_err)?;
        let scene = channel(
            "/scene",
            SceneUpdate::get_schema().expect("well-known schema"),
        )
        .map_err(write_err)?;
        Ok(Self {
            path: path.into(),
            writer,
            tf,
            scene,
            sequence: 0,
            buf: Vec::with_capacity(4096),
            reference_path: reference_path.iter().map(world_point).collect(),
            arm,
        })
    }

    pub fn record(&mut self, sample: &QuadSample) -> Result<(), RecordingError> {
        let ns = (sample.time * 1e9).round() as u64;
        let stamp = Some(timestamp(ns));
        let transforms = FrameTransforms {
            transforms: vec![FrameTransform {
                timestamp: stamp,
                parent_frame_id: WORLD_FRAME.into(),
                child_frame_id: QUAD_FRAME.into(),
                translation: Some(world_vector(&sample.position_ned)),
                rotation: Some(world_rotation(&sample.attitude_wxyz)),
            }],
        };
        self.write(self.tf, ns, &transforms)?;
        let scene = self.scene(sample, stamp);
        self.write(self.scene, ns, &scene)?;
        self.sequence = self.sequence.wrapping_add(1);
        Ok(())
    }

    /// The body (a flat box and two crossed arms, front arm red) in the
    /// vehicle's frame; the reference point and path in the world frame.
    fn scene(
        &self,
        sample: &QuadSample,
        stamp: Option<foxglove::messages::Timestamp>,
    ) -> SceneUpdate {
        let a = self.arm;
        let cube = |x: f64, y: f64, sx: f64, sy: f64, color: Color| CubePrimitive {
            pose: Some(Pose {
                position: Some(Vector3 { x, y, z: 0.0 }),
                orientation: Some(IDENTITY),
            }),
            size: Some(Vector3 {
                x: sx,
                y: sy,
                z: 0.02,
            }),
            color: Some(color),
        };
        let body = SceneEntity {
            timestamp: stamp,
            frame_id: QUAD_FRAME.into(),
            id: "quad".into(),
            cubes: vec![
                cube(0.0, 0.0, 0.12, 0.12, BODY),
                cube(a / 2.0, 0.0, a, 0.02, FRONT),
                cube(-a / 2.0, 0.0, a, 0.02, BODY),
                cube(0.0, 0.0, 0.02, 2.0 * a, BODY),
            ],
            ..Default::default()
        };
        let reference = SceneEntity {
            timestamp: stamp,
            frame_id: WORLD_FRAME.into(),
            id: "reference".into(),
            spheres: vec![SpherePrimitive {
                pose: Some(Pose {
                    position: Some(world_vector(&sample.reference_ned)),
                    orientation: Some(IDENTITY),
                }),
                size: Some(Vector3 {
                    x: 0.15,
                    y: 0.15,
                    z: 0.15,
                }),
                color: Some(REFERENCE),
            }],
            lines: vec![LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                pose: Some(Pose {
                    position: Some(Vector3::default()),
                    orientation: Some(IDENTITY),
                }),
                thickness: 2.0,
                scale_invariant: true,
                points: self.reference_path.clone(),
                color: Some(REFERENCE),
                ..Default::default()
            }],
            ..Default::default()
        };
        SceneUpdate {
            deletions: Vec::new(),
            entities: vec![body, reference],
        }
    }

    fn write<T: Encode>(
        &mut self,
        channel: u16,
        ns: u64,
        message: &T,
    ) -> Result<(), RecordingError> {
        encode_message(&mut self.buf, message, &self.path, || {
            format!("message at {ns} ns")
        })?;
        write_message(
            &mut self.writer,
            &self.path,
            channel,
            self.sequence,
            ns,
            &self.buf,
        )
    }

    /// Writes the summary and closes the file.
    pub fn finish(self) -> Result<(), RecordingError> {
        finish_mcap(self.writer, &self.path)
    }
}

/// One message of a recording: topic, log time (ns) and payload.
pub type RecordedMessage = (String, u64, Vec<u8>);

/// Every message of a recording, in file order (for checks and tests:
/// two recordings of one flight hold the same messages, though the MCAP
/// summary's record order may differ).
pub fn read_messages(path: &Path) -> Result<Vec<RecordedMessage>, RecordingError> {
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
        path: path.into(),
        action: "read",
        source,
    })?;
    let bad = |e: mcap::McapError| RecordingError::BadInput {
        path: path.into(),
        what: e.to_string(),
    };
    mcap::MessageStream::new(&bytes)
        .map_err(bad)?
        .map(|m| {
            let m = m.map_err(bad)?;
            Ok((m.channel.topic.clone(), m.log_time, m.data.into_owned()))
        })
        .collect()
}

/// Messages per topic.
pub fn topic_counts(messages: &[RecordedMessage]) -> BTreeMap<String, usize> {
    let mut topics = BTreeMap::new();
    for (topic, _, _) in messages {
        *topics.entry(topic.clone()).or_default() += 1;
    }
    topics
}

const BODY: Color = rgba(0.2, 0.2, 0.25, 1.0);
const FRONT: Color = rgba(0.9, 0.15, 0.1, 1.0);
const REFERENCE: Color = rgba(0.1, 0.75, 0.25, 0.9);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ned_maps_to_a_z_up_world_and_the_rotation_follows() {
        let p = world_point(&[1.0, 2.0, -5.0]);
        assert_eq!((p.x, p.y, p.z), (1.0, -2.0, 5.0));
        // A yaw of +90° in NED (nose north → east) is −90° about world z.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = world_rotation(&[h, 0.0, 0.0, h]);
        assert_eq!((q.w, q.z), (h, -h));
    }

    #[test]
    fn writes_a_readable_file_with_both_topics() {
        let dir = std::env::temp_dir().join(format!("quad-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("recording.mcap");
        let mut rec =
            QuadRecorder::create(&path, &[[0.0, 0.0, -5.0], [0.0, 10.0, -5.0]], 0.225).unwrap();
        for k in 0..3 {
            rec.record(&QuadSample {
                time: k as f64 * 0.1,
                position_ned: [0.0, k as f64, -5.0],
                attitude_wxyz: [1.0, 0.0, 0.0, 0.0],
                reference_ned: [0.0, k as f64, -5.0],
            })
            .unwrap();
        }
        rec.finish().unwrap();
        let topics = topic_counts(&read_messages(&path).unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(topics.get("/tf"), Some(&3));
        assert_eq!(topics.get("/scene"), Some(&3));
    }
}
