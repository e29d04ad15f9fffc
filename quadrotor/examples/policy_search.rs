//! Compares the translation schemes on the thesis's square: the PD, the
//! model-error actors, and the critic-trained actors (ch. 5.4), with the
//! mean utility (eq 153) the critic scheme collects.
//!
//! `cargo run --release -p quadrotor --example policy_search`

use nalgebra::Vector3;
use quadrotor::controller::{Adaptation, PolicySearch};
use quadrotor::flight::{FlightConfig, Trajectory, fly};

fn main() -> anyhow::Result<()> {
    let frozen = PolicySearch {
        actor_rate: 0.0,
        critic_rate: 0.0,
        ..PolicySearch::default()
    };
    let schemes: [(&str, Option<Adaptation>, Option<PolicySearch>); 5] = [
        ("PD", None, None),
        ("PD through the frozen learner", None, Some(frozen)),
        ("model-error actors", Some(Adaptation::default()), None),
        ("critic", None, Some(PolicySearch::default())),
        (
            "critic + attitude actor",
            Some(Adaptation {
                translation_rate: 0.0,
                ..Adaptation::default()
            }),
            Some(PolicySearch::default()),
        ),
    ];
    println!(
        "{:<28} {:<20} {:>7} {:>7} {:>7} {:>9} {:>7}",
        "scheme", "disturbance", "rms m", "max m", "stable", "utility", "neurons"
    );
    for (disturbance, wind, heavy) in [
        ("none", false, false),
        ("wind", true, false),
        ("imbalance", false, true),
        ("wind and imbalance", true, true),
    ] {
        for (name, adaptation, search) in schemes {
            let mut config = FlightConfig::new(Trajectory::thesis_square(), 160.0);
            config.adaptation = adaptation;
            config.policy_search = search;
            if wind {
                config.wind_ned = Vector3::new(5.0, 5.0, 0.0);
            }
            if heavy {
                config.plant = config.plant.with_imbalance(0.1, 0.1, 0.1);
            }
            let s = fly(&config)?;
            println!(
                "{name:<28} {disturbance:<20} {:>7.3} {:>7.3} {:>7} {:>9.4} {:>7}",
                s.rms_error,
                s.max_error,
                s.stable,
                s.translation_utility.unwrap_or(f64::NAN),
                s.neurons_added
            );
        }
    }
    Ok(())
}
