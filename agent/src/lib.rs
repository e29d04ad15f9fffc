//! One robot's mind (thesis 3.5 and 6.3): its EKF, its estimates of every
//! peer, trust and predictability of every peer, hops to the leader, the
//! potential-field control law and the link-selection game.
//!
//! Every module here is pure: no IPC, no clock; time, `dt` and inputs are
//! arguments, so `swarm sim` and the agent process run the same
//! [`node::Agent::step`].

pub mod behaviour;
pub mod checkpoint;
pub mod ekf;
pub mod evasion;
pub mod evidence;
pub mod field;
pub mod hops;
pub mod linkfault;
pub mod links;
pub mod node;
pub mod peers;
pub mod predictability;
pub mod runner;
pub mod safety;
pub mod trust;
pub mod validate;
