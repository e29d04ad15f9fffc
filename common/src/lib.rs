//! Plain domain types shared by every swarm crate.
//!
//! Nothing here does IPC or reads the clock: time, `dt` and seeds are always
//! arguments, so the algorithms built on these types stay pure and
//! deterministic (same scenario and seed, same bits).

pub mod angle;
pub mod camera;
pub mod linkfault;
pub mod results;
pub mod rng;
pub mod robot_type;
pub mod scenario;
pub mod snapshot;
pub mod types;

pub use types::*;
