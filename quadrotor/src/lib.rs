//! The quadrotor of the thesis's chapters 3.2–3.3, 4 and 5, as pure code: no
//! IPC, no clock; time steps and seeds are arguments.
//!
//! - [`params`]: a documented ~1 kg quadrotor;
//! - [`rotor`], [`model`]: the 17-state model with motor voltages as inputs
//!   and its RK4 integration;
//! - [`inversion`]: the three-step dynamic inversion of ch. 3.3;
//! - [`attitude`]: the body-frame tilt/yaw error and the pilot-referenced
//!   command of ch. 4.5 and 4.7;
//! - [`sensors`], [`estimator`]: simulated gyros, accelerometers and
//!   magnetometer, and the attitude estimation of Figure 26;
//! - [`controller`]: the structured flight controller of Figure 32;
//! - [`rbf`], [`critic`]: the adaptive RBF networks of ch. 5.7 and the
//!   actor–critic of ch. 5.4 (utility, TD critic, ∂Q/∂u policy update);
//! - [`flight`]: closed-loop flights (hover, the 10 m square) and their
//!   tracking figures.

pub mod attitude;
pub mod controller;
pub mod critic;
pub mod estimator;
pub mod flight;
pub mod inversion;
pub mod model;
pub mod params;
pub mod rbf;
pub mod rotor;
pub mod sensors;
