//! Prints the structured controller's figures: hover and the thesis's
//! 10 m square, calm and in wind.
//!
//! `cargo run -p quadrotor --example flights`

use nalgebra::Vector3;
use quadrotor::controller::Adaptation;
use quadrotor::flight::{FlightConfig, FlightSummary, Trajectory, fly};

/// The weight imbalance of the ch. 5.9 runs: kg at (x, y) m in body axes.
const IMBALANCE: (f64, f64, f64) = (0.1, 0.1, 0.1);

fn row(name: &str, s: &FlightSummary) {
    println!(
        "{name:<34} {:>8.3} {:>8.3} {:>9.2} {:>9.2} {:>8.1} {:>7} {:>6.1}",
        s.rms_error,
        s.max_error,
        s.rms_estimation_error.to_degrees(),
        s.max_estimation_error.to_degrees(),
        s.max_tilt.to_degrees(),
        s.stable,
        s.flown
    );
}

fn main() -> anyhow::Result<()> {
    println!(
        "{:<34} {:>8} {:>8} {:>9} {:>9} {:>8} {:>7} {:>6}",
        "flight", "rms m", "max m", "est rms°", "est max°", "tilt°", "stable", "s"
    );
    let hover = Trajectory::Hover {
        position: Vector3::new(0.0, 0.0, -5.0),
    };
    row("hover 60 s", &fly(&FlightConfig::new(hover, 60.0))?);
    let mut windy = FlightConfig::new(hover, 60.0);
    windy.wind_ned = Vector3::new(5.0, 5.0, 0.0);
    row("hover 60 s, wind 5 N 5 E m/s", &fly(&windy)?);
    let square = Trajectory::thesis_square();
    row(
        "square 2 laps 160 s",
        &fly(&FlightConfig::new(square, 160.0))?,
    );
    let mut windy = FlightConfig::new(square, 160.0);
    windy.wind_ned = Vector3::new(5.0, 5.0, 0.0);
    row("square, wind 5 N 5 E m/s", &fly(&windy)?);
    let imbalance = |config: &mut FlightConfig| {
        config.plant = config
            .plant
            .with_imbalance(IMBALANCE.0, IMBALANCE.1, IMBALANCE.2);
    };
    let mut heavy = FlightConfig::new(square, 160.0);
    imbalance(&mut heavy);
    row("square, imbalance", &fly(&heavy)?);
    imbalance(&mut windy);
    row("square, wind and imbalance", &fly(&windy)?);
    println!("with the attitude actor adapting:");
    for (name, wind, heavy) in [
        ("square", false, false),
        ("square, wind", true, false),
        ("square, imbalance", false, true),
        ("square, wind and imbalance", true, true),
    ] {
        let mut config = FlightConfig::new(square, 160.0);
        config.adaptation = Some(Adaptation::default());
        if wind {
            config.wind_ned = Vector3::new(5.0, 5.0, 0.0);
        }
        if heavy {
            imbalance(&mut config);
        }
        let s = fly(&config)?;
        row(name, &s);
        println!(
            "{:<34} neurons +{} -{}",
            "", s.neurons_added, s.neurons_removed
        );
    }
    Ok(())
}
