//! The structured flight controller (ch. 4, Figure 32) flying the model
//! with simulated sensors: hover and the thesis's 10 m square, calm and in
//! the 5 m/s north + 5 m/s east wind of ch. 5.9.
//!
//! The bounds are the figures measured when this was written (README,
//! "Structured controller") with about a factor two of margin.

use nalgebra::Vector3;
use quadrotor::flight::{FlightConfig, Trajectory, fly};

fn hover() -> Trajectory {
    Trajectory::Hover {
        position: Vector3::new(0.0, 0.0, -5.0),
    }
}

const WIND: Vector3<f64> = Vector3::new(5.0, 5.0, 0.0);

#[test]
fn hovers_within_centimetres_on_noisy_sensors() {
    // Measured: RMS 0.072 m, max 0.114 m, estimation RMS 0.70°.
    let s = fly(&FlightConfig::new(hover(), 60.0)).unwrap();
    assert!(s.stable);
    assert!(s.rms_error < 0.15, "{}", s.rms_error);
    assert!(s.max_error < 0.25, "{}", s.max_error);
    assert!(
        s.rms_estimation_error < 1.5_f64.to_radians(),
        "{}",
        s.rms_estimation_error
    );
    // It is hovering, not resting: level within a degree or two.
    assert!(s.max_tilt < 2_f64.to_radians(), "{}", s.max_tilt);
}

#[test]
fn flies_the_thesis_square() {
    // Measured: RMS 0.095 m, max 0.34 m (at the corners), tilt 9.3°.
    let s = fly(&FlightConfig::new(Trajectory::thesis_square(), 160.0)).unwrap();
    assert!(s.stable);
    assert!(s.rms_error < 0.2, "{}", s.rms_error);
    assert!(s.max_error < 0.6, "{}", s.max_error);
    assert!(
        s.rms_estimation_error < 2.5_f64.to_radians(),
        "{}",
        s.rms_estimation_error
    );
    // It did go round: the reference visited all four corners.
    let far = s
        .samples
        .iter()
        .map(|x| (x.state.position.xy() - nalgebra::Vector2::new(10.0, 10.0)).norm())
        .fold(f64::INFINITY, f64::min);
    assert!(far < 0.5, "closest to (10, 10): {far}");
}

#[test]
fn flies_the_square_in_wind_with_a_steady_offset() {
    // Measured: RMS 0.303 m, max 0.696 m (the wind's onset at t = 0), mean
    // offset 0.20 m N and 0.19 m E, tilt 13.8°: the PD translation loop (no
    // horizontal integral, as in ch. 4) leaves the wind's drag as a steady
    // offset downwind.
    let mut config = FlightConfig::new(Trajectory::thesis_square(), 160.0);
    config.wind_ned = WIND;
    let s = fly(&config).unwrap();
    assert!(s.stable);
    assert!(s.rms_error < 0.6, "{}", s.rms_error);
    assert!(s.max_error < 1.3, "{}", s.max_error);
    let offsets: Vec<_> = s
        .samples
        .iter()
        .map(|x| x.state.position - x.reference.position)
        .collect();
    let mean = offsets.iter().sum::<Vector3<f64>>() / offsets.len() as f64;
    assert!(mean.x > 0.1 && mean.y > 0.1, "blown north-east: {mean:?}");
    // The altitude integral (ch. 4.6) takes out the extra lift of the
    // rotors in edgewise flow, which the nominal model does not expect.
    assert!(mean.z.abs() < 0.1, "{mean:?}");
    // Leaning into the wind.
    assert!(s.max_tilt > 5_f64.to_radians());
}

#[test]
fn without_the_absolute_correction_the_gyro_bias_drifts_the_attitude() {
    // K_e = 0 is gyro integration alone (Figure 26 without QUEST).
    let corrected = fly(&FlightConfig::new(hover(), 30.0)).unwrap();
    let mut config = FlightConfig::new(hover(), 30.0);
    config.gains.estimator = 0.0;
    let drifting = fly(&config).unwrap();
    assert!(
        drifting.max_estimation_error > 5.0 * corrected.max_estimation_error,
        "{} vs {}",
        drifting.max_estimation_error,
        corrected.max_estimation_error
    );
    assert!(drifting.max_error > corrected.max_error);
}

#[test]
fn a_flight_is_deterministic_per_seed() {
    // With the actors learning, which is the more fragile case.
    let mut config = FlightConfig::new(hover(), 5.0);
    config.adaptation = Some(quadrotor::controller::Adaptation::default());
    let a = fly(&config).unwrap();
    let b = fly(&config).unwrap();
    let bits = |s: &quadrotor::flight::FlightSummary| {
        s.samples
            .iter()
            .flat_map(|x| {
                x.state
                    .to_vector()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));
    let mut other = config.clone();
    other.seed = 2;
    assert_ne!(bits(&a), bits(&fly(&other).unwrap()));
}

/// The ch. 5.9 weight imbalance used here: 0.1 kg at (0.1, 0.1) m.
fn imbalanced(mut config: FlightConfig) -> FlightConfig {
    config.plant = config.plant.with_imbalance(0.1, 0.1, 0.1);
    config
}

#[test]
fn an_unmodelled_imbalance_costs_metres_but_stays_stable() {
    // Measured: RMS 1.945 m, max 2.287 m, tilt 18.7°. The PD attitude loop
    // holds a steady tilt error against the imbalance's moment, which the
    // PD translation loop can only answer with a position error. (The
    // thesis's PD-initialised actors did the same, Figure 44 left.)
    let s = fly(&imbalanced(FlightConfig::new(
        Trajectory::thesis_square(),
        160.0,
    )))
    .unwrap();
    assert!(s.stable);
    assert!(s.rms_error > 1.0 && s.rms_error < 3.5, "{}", s.rms_error);
    assert!(s.max_error < 4.0, "{}", s.max_error);
}

#[test]
fn wind_and_imbalance_together_stay_stable_here() {
    // Measured: RMS 1.780 m, max 2.142 m. The thesis found its vehicle
    // unstable in this case without adaptation (ch. 5.9); this one, with
    // these gains and a 0.1 kg imbalance, is not; with 0.18 kg it is (the
    // test below).
    let mut config = imbalanced(FlightConfig::new(Trajectory::thesis_square(), 160.0));
    config.wind_ned = WIND;
    let s = fly(&config).unwrap();
    assert!(s.stable);
    assert!(s.rms_error < 3.5, "{}", s.rms_error);
}

fn adapting(mut config: FlightConfig) -> FlightConfig {
    config.adaptation = Some(quadrotor::controller::Adaptation::default());
    config
}

#[test]
fn the_adapting_attitude_actor_learns_the_imbalance_away() {
    // Measured: RMS 1.945 m without adaptation, 0.104 m with (max 0.771 m,
    // early, while it learns), 16 neurons added.
    let square = || FlightConfig::new(Trajectory::thesis_square(), 160.0);
    let plain = fly(&imbalanced(square())).unwrap();
    let adapted = fly(&adapting(imbalanced(square()))).unwrap();
    assert!(adapted.stable);
    assert!(adapted.rms_error < 0.3, "{}", adapted.rms_error);
    assert!(adapted.rms_error < 0.25 * plain.rms_error);
    assert!(adapted.neurons_added > 0);
    assert_eq!(plain.neurons_added, 0);
    // Learned, not just damped: the last lap is tighter than the first.
    let lap = |from: f64, to: f64| {
        adapted
            .samples
            .iter()
            .filter(|x| x.time >= from && x.time < to)
            .map(|x| (x.state.position - x.reference.position).norm())
            .fold(0.0, f64::max)
    };
    assert!(
        lap(80.0, 160.0) < 0.5 * lap(0.0, 80.0),
        "{} vs {}",
        lap(80.0, 160.0),
        lap(0.0, 80.0)
    );
}

#[test]
fn adapting_actors_take_out_wind_and_imbalance() {
    // Measured: calm RMS 0.058 m (0.095 m with the PD: the translation
    // actor also learns the inner loops' lag), wind 0.084 m (0.303 m),
    // wind + imbalance 0.103 m (1.780 m).
    let calm = fly(&adapting(FlightConfig::new(
        Trajectory::thesis_square(),
        160.0,
    )))
    .unwrap();
    assert!(calm.stable && calm.rms_error < 0.2, "{}", calm.rms_error);
    let mut both = adapting(imbalanced(FlightConfig::new(
        Trajectory::thesis_square(),
        160.0,
    )));
    both.wind_ned = WIND;
    let both = fly(&both).unwrap();
    assert!(both.stable && both.rms_error < 0.6, "{}", both.rms_error);
}

/// The thesis gives neither the imbalance's mass nor its place. Swept in
/// `examples/imbalance_sweep.rs`: at the front-right corner the PD's
/// stability ends between 0.18 and 0.20 kg calm, and the ch. 5.9 wind
/// moves that edge below 0.18 kg; at the rear-left corner the wind helps
/// instead. So "unstable without adaptation only under both" holds here
/// at 0.18 kg front-right, at the edge of what the PD holds at all.
#[test]
fn near_its_edge_the_pd_holds_the_imbalance_but_not_imbalance_and_wind() {
    // Measured: PD calm RMS 5.09 m, max 16.8 m, flown to the end; PD in
    // wind lost after 7.6 s; the actors 0.302 / 0.264 m RMS.
    let heavy = || {
        let mut config = FlightConfig::new(Trajectory::thesis_square(), 160.0);
        config.plant = config.plant.with_imbalance(0.18, 0.1, 0.1);
        config
    };
    let windy = || {
        let mut config = heavy();
        config.wind_ned = WIND;
        config
    };
    let pd_calm = fly(&heavy()).unwrap();
    assert!(
        pd_calm.stable && pd_calm.rms_error > 2.0,
        "{}",
        pd_calm.rms_error
    );
    let pd_windy = fly(&windy()).unwrap();
    assert!(!pd_windy.stable);
    assert!(pd_windy.flown < 30.0, "{}", pd_windy.flown);
    for config in [heavy(), windy()] {
        let adapted = fly(&adapting(config)).unwrap();
        assert!(
            adapted.stable && adapted.rms_error < 0.5,
            "{}",
            adapted.rms_error
        );
    }
}
