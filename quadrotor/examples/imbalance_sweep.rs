//! Where the PD stops holding the square under a growing weight imbalance,
//! calm and in the ch. 5.9 wind, and what the actors make of it: the
//! search for the thesis's "unstable without adaptation under both".
//!
//! `cargo run -p quadrotor --example imbalance_sweep`

use nalgebra::Vector3;
use quadrotor::controller::Adaptation;
use quadrotor::flight::{FlightConfig, Trajectory, fly};

fn main() -> anyhow::Result<()> {
    println!(
        "{:>6} {:>6} {:<6} {:<8} {:>7} {:>7} {:>7} {:>6}",
        "kg", "at m", "wind", "actors", "rms m", "max m", "stable", "s"
    );
    // The thesis gives neither the imbalance's mass nor its place: masses
    // from the 0.1 kg of the table to where the PD is lost, at the
    // front-right and the rear-left corner (with or against the wind).
    let masses = [0.1, 0.12, 0.14, 0.16, 0.18, 0.2];
    let cases = masses
        .iter()
        .flat_map(|&m| [(m, 0.1), (m, -0.1)])
        .collect::<Vec<_>>();
    for (mass, at) in cases {
        for wind in [false, true] {
            for adapt in [false, true] {
                let mut config = FlightConfig::new(Trajectory::thesis_square(), 160.0);
                config.plant = config.plant.with_imbalance(mass, at, at);
                if wind {
                    config.wind_ned = Vector3::new(5.0, 5.0, 0.0);
                }
                if adapt {
                    config.adaptation = Some(Adaptation::default());
                }
                let s = fly(&config)?;
                println!(
                    "{mass:>6.2} {at:>6.2} {:<6} {:<8} {:>7.3} {:>7.3} {:>7} {:>6.1}",
                    wind, adapt, s.rms_error, s.max_error, s.stable, s.flown
                );
            }
        }
    }
    Ok(())
}
