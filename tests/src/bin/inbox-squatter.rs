//! Test helper, a rogue process of the same user: takes every free publisher
//! slot of one agent's inbox in a run, says how many on stdout, and holds
//! them until its stdin closes (then exits cleanly, releasing them).
//!
//! `inbox-squatter RUN_ID VICTIM ID,ID,...` (the run's agent ids, in order).

use std::io::{Read, Write};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [run, victim, ids] = args.as_slice() else {
        eprintln!("usage: inbox-squatter RUN_ID VICTIM ID,ID,...");
        std::process::exit(2);
    };
    let run = transport::RunId::new(run.as_str()).expect("run id");
    let victim = victim.parse().expect("victim id");
    let ids: Vec<_> = ids
        .split(',')
        .map(|i| i.parse().expect("agent id"))
        .collect();
    let squatter = transport::intruder::InboxSquatter::occupy(&run, &ids, victim, "squatter")
        .unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(1);
        });
    println!("taken {}", squatter.taken());
    std::io::stdout().flush().expect("stdout");
    let _ = std::io::stdin().read_to_end(&mut Vec::new());
    drop(squatter);
}
