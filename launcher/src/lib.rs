//! The launcher: starts N-robot swarms from scenarios and collects their
//! results. `swarm sim` ([`sim`]) is the in-process reference run.

pub mod cli;
pub mod ctl;
pub mod out;
pub mod progress;
pub mod quad;
pub mod registry;
pub mod run;
pub mod sim;
pub mod supervise;
pub mod sweep;
pub use swarm_common::results as summary;
