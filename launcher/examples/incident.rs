//! Prints robot 1's and robot 2's estimated vs true distance around their closest approach (tuning aid).
use launcher::sim::{Sim, SimOptions};
use std::path::Path;
use swarm_common::scenario::Scenario;
fn main() {
    let s = Scenario::load(Path::new(&std::env::args().nth(1).unwrap())).unwrap();
    let mut sim = Sim::new(&s, SimOptions::default());
    for _ in 0..s.ticks() {
        sim.step();
        let k = sim.tick();
        let tr = sim.world().states();
        let d = tr[0].distance_to(&tr[1]);
        if d < 0.35 {
            let a = &sim.agents()[0];
            let b = &sim.agents()[1];
            let e1 = a.peer_estimates();
            let e2 = b.peer_estimates();
            println!(
                "{k} true {d:.3} est1 {:.3} est2 {:.3} t12 {:+.2} t21 {:+.2} p12 {:+.2} p21 {:+.2} asked1 {:?} asked2 {:?}",
                e1[0].distance_to(&e1[1]),
                e2[0].distance_to(&e2[1]),
                a.trust()[1],
                b.trust()[0],
                a.predictability()[1],
                b.predictability()[0],
                a.asked(),
                b.asked()
            );
        }
    }
}
