//! The ch. 5.10 flight test in simulation: the square in a 12–14 km/h
//! wind from north-north-west, with the translation actor's velocity range
//! at the thesis's ±1 m/s and extended to ±5 m/s; how far the vehicle's
//! horizontal speed leaves the ±1 m/s range.
//!
//! `cargo run -p quadrotor --example saturation`

use nalgebra::Vector3;
use quadrotor::controller::Adaptation;
use quadrotor::flight::{FlightConfig, Trajectory, fly};

fn main() -> anyhow::Result<()> {
    // Blowing from 337.5° (N-NW), i.e. the air moves towards S-SE.
    let towards = (337.5_f64 + 180.0).to_radians();
    println!(
        "{:>6} {:>7} {:>7} {:>7} {:>9} {:>10}",
        "km/h", "range", "rms m", "max m", "stable", "max |v| m/s"
    );
    for kmh in [12.0, 14.0] {
        let speed = kmh / 3.6;
        for range in [1.0, 5.0] {
            let mut config = FlightConfig::new(Trajectory::thesis_square(), 160.0);
            config.wind_ned = Vector3::new(speed * towards.cos(), speed * towards.sin(), 0.0);
            config.adaptation = Some(Adaptation {
                translation_range: range,
                ..Adaptation::default()
            });
            let s = fly(&config)?;
            let fastest = s
                .samples
                .iter()
                .map(|x| (x.state.attitude * x.state.velocity_body).xy().norm())
                .fold(0.0, f64::max);
            println!(
                "{kmh:>6.0} {range:>7.1} {:>7.3} {:>7.3} {:>9} {:>10.2}",
                s.rms_error, s.max_error, s.stable, fastest
            );
        }
    }
    Ok(())
}
