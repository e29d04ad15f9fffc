//! A hundred agents in one process: the limits computed from n hold (every
//! subscriber, publisher and node fits), the sensors publisher's capped
//! preallocation does not run out, and provenance holds for every sender.

mod common;

use common::{DEADLINE, TestRun};
use swarm_common::{AgentId, Command, PeerState, SensorPacket};
use transport::messages::Telemetry;
use transport::{AgentPorts, LocalizerPorts, ModeControl, Wake, WorldPorts};

const N: AgentId = 100;
const PEERS: usize = 4;
const TICKS: u64 = 5;

#[test]
fn a_hundred_agents_tick_together() {
    let t = TestRun::new("scale");
    let ids: Vec<AgentId> = (1..=N).collect();
    let n = ids.len();
    let world = WorldPorts::create(&t.run, &ids, 640, 480).unwrap();
    let loc = LocalizerPorts::create(&t.run, &ids, 640, 480).unwrap();
    let mut agents: Vec<AgentPorts> = ids
        .iter()
        .map(|&id| AgentPorts::create(&t.run, id, &ids).unwrap())
        .collect();
    let telemetry = Telemetry {
        trust: vec![0.5; n],
        ..Telemetry::default()
    };
    for k in 1..=TICKS {
        let packets: Vec<SensorPacket> = ids
            .iter()
            .map(|&robot| SensorPacket {
                tick: k,
                robot,
                ..SensorPacket::default()
            })
            .collect();
        world
            .publish_sensors(
                k,
                &packets,
                &vec![ModeControl::Scenario; packets.len()],
                &Default::default(),
            )
            .unwrap();
        world
            .publish_frame(k, ids[k as usize % n], |px| px[0] = 255)
            .unwrap();
        world.notify_tick(k).unwrap();
        for a in agents.iter_mut() {
            assert_eq!(a.wait_tick(DEADLINE).unwrap(), Wake::Tick(k));
            let s = a.sensors().unwrap().unwrap();
            let (tick, packet) = (s.tick, s.packet);
            assert_eq!((tick, packet.robot), (k, a.me()));
            let me = a.me();
            // the next PEERS agents, wrapping around
            for j in 1..=PEERS {
                let to = ids[(a.index() + j) % n];
                a.send_state(&PeerState {
                    from: me,
                    to,
                    tick: k,
                    state: Default::default(),
                    trust: vec![1.0; n],
                    hops: 0,
                    in_degree: 0,
                })
                .unwrap();
            }
            a.send_command(k, Command::STOP, &telemetry).unwrap();
            a.notify_done().unwrap();
        }
        assert_eq!(loc.wait_tick(DEADLINE).unwrap(), Wake::Tick(k));
        assert_eq!(
            loc.with_frame(|h, px| (h.tick, px[0])).unwrap(),
            Some((k, 255))
        );
        let mut reports = vec![];
        world.receive_commands(&mut reports).unwrap();
        assert_eq!(reports.len(), n);
        assert!(reports.iter().all(|r| r.authentic && r.tick == k));
        for a in &agents {
            let (mut states, mut requests) = (vec![], vec![]);
            a.inbox(&mut states, &mut requests).unwrap();
            assert_eq!(states.len(), PEERS, "agent {} tick {k}", a.me());
            assert_eq!((a.dropped(), a.impostors()), (0, 0));
        }
    }
}
