//! The critic-trained translation actors (ch. 5.4) on the thesis's square:
//! they must lower the utility (eq 153) they are trained on against the
//! same learners frozen at their PD start (same probing noise, no
//! learning). Measured with `examples/policy_search.rs`.

use nalgebra::Vector3;
use quadrotor::controller::PolicySearch;
use quadrotor::flight::{FlightConfig, FlightSummary, Trajectory, fly};

fn square(search: PolicySearch, wind: bool, imbalance: bool) -> FlightSummary {
    let mut config = FlightConfig::new(Trajectory::thesis_square(), 160.0);
    config.policy_search = Some(search);
    if wind {
        config.wind_ned = Vector3::new(5.0, 5.0, 0.0);
    }
    if imbalance {
        config.plant = config.plant.with_imbalance(0.1, 0.1, 0.1);
    }
    fly(&config).unwrap()
}

fn frozen() -> PolicySearch {
    PolicySearch {
        actor_rate: 0.0,
        critic_rate: 0.0,
        ..PolicySearch::default()
    }
}

#[test]
fn the_critic_trained_actors_lower_the_utility_under_an_imbalance() {
    // Measured: mean utility 4.21 frozen, 1.97 learning; RMS 1.945 → 1.242 m.
    let before = square(frozen(), false, true);
    let after = square(PolicySearch::default(), false, true);
    let (u0, u1) = (
        before.translation_utility.unwrap(),
        after.translation_utility.unwrap(),
    );
    assert!(after.stable);
    assert!(u1 < 0.7 * u0, "utility {u1} vs {u0} frozen");
    assert!(after.rms_error < 0.8 * before.rms_error);
}

#[test]
fn the_critic_trained_actors_lower_the_utility_in_wind() {
    // Measured: 0.1125 frozen, 0.0931 learning; RMS 0.303 → 0.270 m.
    let u0 = square(frozen(), true, false).translation_utility.unwrap();
    let after = square(PolicySearch::default(), true, false);
    let u1 = after.translation_utility.unwrap();
    assert!(after.stable);
    assert!(u1 < 0.92 * u0, "utility {u1} vs {u0} frozen");
}
