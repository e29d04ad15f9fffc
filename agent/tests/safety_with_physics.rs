//! The safety layer in closed loop with the world's physics (on-board speed
//! loops, motor lag, contacts) and its proximity sensing: a crowd whose
//! nominal commands all drive into the same spot never comes into contact.

use agent::safety::{Bounds, Neighbour, SafetyFilter, SafetyInput, SafetyParams};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use swarm_common::Command;
use swarm_common::scenario::Scenario;
use world::World;
use world::proximity::{ProximityConfig, ProximityScan};

/// Heads for `goal` at up to v_max, turning first (the field's law, eq 189).
fn towards(pose: [f64; 3], goal: [f64; 2], v_max: f64) -> Command {
    let (dx, dy) = (goal[0] - pose[0], goal[1] - pose[1]);
    let error = swarm_common::angle::wrap(dy.atan2(dx) - pose[2]);
    Command {
        v_ref: (2.6 * dx.hypot(dy)).min(v_max) * error.cos().max(0.0),
        omega_ref: (3.0 * error).clamp(-3.0, 3.0),
    }
}

/// Runs `n` robots of the grid scenario for `ticks`, every one heading for
/// the arena's centre, each filtered; returns (contacts, closest centres,
/// interventions).
fn crowd_into_the_centre(n: usize, seed: u64, ticks: u64) -> (usize, f64, usize) {
    let scenario = Scenario::grid(n, seed).expect("grid scenario");
    let mut world = World::new(&scenario);
    let ids = scenario.agent_ids();
    let r_robot = scenario.params.r_robot;
    let bounds = Bounds {
        x_min: r_robot,
        x_max: scenario.arena.width - r_robot,
        y_min: r_robot,
        y_max: scenario.arena.height - r_robot,
    };
    let centre = [0.5 * scenario.arena.width, 0.5 * scenario.arena.height];
    let params: Vec<SafetyParams> = scenario
        .robots
        .iter()
        .map(|r| {
            let kind = r.kind.params();
            SafetyParams {
                enabled: true,
                rim_speed_max: kind.wheel_radius * kind.max_wheel_speed,
                half_axle: 0.5 * kind.axle_length,
                v_max: scenario.params.v_max,
                v_min: -scenario.params.v_max,
                ..SafetyParams::default()
            }
        })
        .collect();
    let config = ProximityConfig::default();
    let mut noise: Vec<ChaCha8Rng> = (0..n as u64)
        .map(|i| ChaCha8Rng::seed_from_u64(seed * 1000 + i))
        .collect();
    let mut scan = ProximityScan::new();
    let mut filters = vec![SafetyFilter::new(); n];
    let mut previous = vec![Command::STOP; n];
    let mut neighbours: Vec<Neighbour> = Vec::new();
    let (mut contacts, mut closest, mut interventions) = (0, f64::INFINITY, 0);
    let everyone = vec![true; n];
    for _ in 0..ticks {
        scan.sense(&ids, world.states(), &config, &mut noise);
        let mut commands = vec![Command::STOP; n];
        for i in 0..n {
            let s = world.states()[i];
            let pose = [s.x, s.y, s.theta];
            neighbours.clear();
            neighbours.extend(scan.detections(i).iter().map(|d| Neighbour {
                offset: d.offset(),
                velocity: [0.0, 0.0],
                motion: [0.0, 0.0],
                trusted: true,
                cooperative: true,
            }));
            let out = filters[i].filter(
                &params[i],
                &SafetyInput {
                    nominal: towards(pose, centre, params[i].v_max),
                    previous: previous[i],
                    pose,
                    neighbours: &neighbours,
                    walls: Some(bounds),
                    dt: scenario.dt,
                },
            );
            interventions += usize::from(out.intervened);
            commands[i] = out.command;
        }
        contacts += world.step(&commands).new_contacts.len();
        previous = commands;
        closest = closest.min(world.pair_distance_min(&everyone));
    }
    (contacts, closest, interventions)
}

#[test]
fn a_crowd_driving_into_one_spot_through_the_physics_has_no_contact() {
    let safe_distance = SafetyParams::default().safe_distance;
    for (n, seed) in [(20, 1), (50, 2)] {
        let (contacts, closest, interventions) = crowd_into_the_centre(n, seed, 600);
        eprintln!(
            "N = {n}: {contacts} contacts, closest {closest:.4} m, {interventions} interventions"
        );
        assert_eq!(contacts, 0, "N = {n}");
        // Motor lag and sensing noise eat into the margin, never through it.
        assert!(closest >= safe_distance - 0.02, "N = {n}: {closest}");
        assert!(interventions > 100 * n, "N = {n}: {interventions}");
    }
}

#[test]
fn without_the_filter_the_same_crowd_collides() {
    // The control experiment for the test above: the nominal commands alone
    // do bring the crowd into contact, so the filter is what prevents it.
    let scenario = Scenario::grid(20, 1).expect("grid scenario");
    let mut world = World::new(&scenario);
    let centre = [0.5 * scenario.arena.width, 0.5 * scenario.arena.height];
    let mut contacts = 0;
    for _ in 0..600 {
        let commands: Vec<Command> = world
            .states()
            .iter()
            .map(|s| towards([s.x, s.y, s.theta], centre, scenario.params.v_max))
            .collect();
        contacts += world.step(&commands).new_contacts.len();
    }
    assert!(contacts > 10, "{contacts}");
}
