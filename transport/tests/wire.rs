//! Wire types: sizes are what the compile-time checks say, and every f64
//! survives the trip bit for bit, both through the conversions and through
//! real shared memory (NaN payloads are carried, not rejected; −0.0 and
//! subnormals are kept).

mod common;

use std::mem::size_of;

use common::{DEADLINE, IDS, TestRun};
use swarm_common::linkfault::{LinkOverride, LiveLinks};
use swarm_common::results::AgentCounters;
use swarm_common::scenario::MisbehaviourMode;
use swarm_common::{
    Command, Detection, FIX_CANDIDATES, Fix, FixCandidate, FrameHeader, InReach, PeerState,
    Proximity, Request, RobotState, SensorPacket,
};
use transport::messages::Telemetry;
use transport::wire::*;
use transport::{AgentPorts, LocalizerPorts, ModeControl, Wake, WorldPorts};

/// Values a lossy path would change: signed zero, subnormals, infinities,
/// quiet and signalling NaNs with payload bits, extremes.
fn specials() -> Vec<f64> {
    vec![
        -0.0,
        0.0,
        f64::from_bits(1),                      // smallest subnormal
        f64::MIN_POSITIVE / 3.0,                // subnormal
        -f64::from_bits(0x000f_ffff_ffff_ffff), // largest negative subnormal
        f64::from_bits(0x7ff8_0000_dead_beef),  // quiet NaN, payload
        f64::from_bits(0x7ff0_0000_0000_0001),  // signalling NaN
        f64::from_bits(0xfff8_0000_0000_0042),  // negative NaN
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::MAX,
        f64::MIN,
        f64::EPSILON,
        std::f64::consts::PI,
        0.1 + 0.2,
    ]
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn state_bits(s: &RobotState) -> [u64; 5] {
    [s.x, s.y, s.theta, s.v, s.omega].map(f64::to_bits)
}

#[test]
fn sizes_match_the_compile_time_checks() {
    assert_eq!(size_of::<WireState>(), 40);
    assert_eq!(size_of::<SensorsHeader>(), 24 + 80 * 8);
    assert_eq!(size_of::<WireSensor>(), 376);
    assert_eq!(size_of::<FrameWireHeader>(), 24);
    assert_eq!(size_of::<WireFix>(), 120);
    assert_eq!(size_of::<InboxHeader>(), 72);
    assert_eq!(size_of::<CommandHeader>(), 80 + 8 * 17);
    assert_eq!(size_of::<WireClock>(), 16);
}

#[test]
fn conversions_are_bit_exact() {
    let s = specials();
    for w in s.windows(5) {
        let state = RobotState {
            x: w[0],
            y: w[1],
            theta: w[2],
            v: w[3],
            omega: w[4],
        };
        let back: RobotState = WireState::from(state).into();
        assert_eq!(state_bits(&back), state_bits(&state));

        let p = SensorPacket {
            tick: u64::MAX,
            robot: 7,
            accel: w[0],
            gyro: w[1],
            wheel_left: w[2],
            wheel_right: w[3],
            proximity: Proximity::new(&[Detection {
                id: 9,
                range: w[4],
                bearing: w[0],
            }]),
            in_reach: InReach::new([9, 3]),
        };
        let q = SensorPacket::from(&WireSensor::from(&p));
        assert_eq!(
            [q.accel, q.gyro, q.wheel_left, q.wheel_right].map(f64::to_bits),
            [p.accel, p.gyro, p.wheel_left, p.wheel_right].map(f64::to_bits)
        );
        let (d, e) = (q.proximity.detections(), p.proximity.detections());
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].id, 9);
        assert_eq!(
            [d[0].range, d[0].bearing].map(f64::to_bits),
            [e[0].range, e[0].bearing].map(f64::to_bits)
        );
        assert_eq!(q.in_reach.ids(), &[9, 3]);
        assert_eq!((q.tick, q.robot), (p.tick, p.robot));

        let candidates = [
            FixCandidate {
                x: w[0],
                y: w[1],
                quality: w[2],
            },
            FixCandidate {
                x: w[2],
                y: w[0],
                quality: w[1],
            },
        ];
        let fix = Fix::new(3, 7, &candidates).unwrap();
        let f = WireFix::new(3, 7, Some(&fix)).to_fix().unwrap();
        assert_eq!(f.candidates().len(), 2);
        for (got, sent) in f.candidates().iter().zip(&candidates) {
            assert_eq!(
                [got.x, got.y, got.quality].map(f64::to_bits),
                [sent.x, sent.y, sent.quality].map(f64::to_bits)
            );
        }
    }
    assert_eq!(WireFix::new(3, 7, None).to_fix(), None);
    // More candidates than fit are cut, not wrapped.
    let many = [FixCandidate::default(); FIX_CANDIDATES + 2];
    let fix = Fix::new(3, 7, &many).unwrap();
    assert_eq!(fix.candidates().len(), FIX_CANDIDATES);
    let mut wire = WireFix::new(3, 7, Some(&fix));
    wire.count = 1000;
    assert_eq!(wire.to_fix().unwrap().candidates().len(), FIX_CANDIDATES);

    let trust = specials();
    let msg = PeerState {
        from: 1,
        to: 2,
        tick: 9,
        state: RobotState {
            x: -0.0,
            y: f64::from_bits(1),
            theta: f64::NAN,
            v: 1.0,
            omega: -1.0,
        },
        trust: trust.clone(),
        hops: 4,
        in_degree: 2,
    };
    let h = InboxHeader::for_state(&msg);
    match InboxMessage::decode(&h, &trust, 2, trust.len()).unwrap() {
        InboxMessage::State(back) => {
            assert_eq!(bits(&back.trust), bits(&msg.trust));
            assert_eq!(state_bits(&back.state), state_bits(&msg.state));
            assert_eq!(
                (back.from, back.to, back.tick, back.hops, back.in_degree),
                (1, 2, 9, 4, 2)
            );
        }
        other => panic!("decoded {other:?}"),
    }
    let req = Request {
        from: 3,
        to: 2,
        tick: 5,
        in_degree: 1,
    };
    assert_eq!(
        InboxMessage::decode(&InboxHeader::for_request(&req), &[], 2, 3),
        Ok(InboxMessage::Request(req))
    );

    let header = FrameHeader {
        tick: 1,
        lit_robot: 2,
        width: 3,
        height: 4,
    };
    assert_eq!(FrameHeader::from(&FrameWireHeader::from(&header)), header);
}

#[test]
fn decoding_rejects_what_does_not_fit() {
    let req = Request {
        from: 3,
        to: 2,
        tick: 5,
        in_degree: 1,
    };
    let mut h = InboxHeader::for_request(&req);
    assert_eq!(
        InboxMessage::decode(&h, &[], 1, 3),
        Err(Malformed::Recipient {
            expected: 1,
            got: 2
        })
    );
    assert!(matches!(
        InboxMessage::decode(&h, &[1.0], 2, 3),
        Err(Malformed::Length { .. })
    ));
    h.kind = 7;
    assert_eq!(InboxMessage::decode(&h, &[], 2, 3), Err(Malformed::Kind(7)));
    h.version = WIRE_VERSION + 1;
    assert!(matches!(
        InboxMessage::decode(&h, &[], 2, 3),
        Err(Malformed::Version(_))
    ));
}

/// The same special values through real iceoryx2 services: sensors, inbox,
/// command and fix.
#[test]
fn shared_memory_round_trip_is_bit_exact() {
    let t = TestRun::new("wire-shm");
    let a = AgentPorts::create(&t.run, 1, &IDS).unwrap();
    let mut b = AgentPorts::create(&t.run, 2, &IDS).unwrap();
    let world = WorldPorts::create(&t.run, &IDS, 4, 2).unwrap();
    let loc = LocalizerPorts::create(&t.run, &IDS, 4, 2).unwrap();
    let s = specials();

    let packets: Vec<SensorPacket> = IDS
        .iter()
        .enumerate()
        .map(|(i, &robot)| SensorPacket {
            tick: 1,
            robot,
            accel: s[i],
            gyro: s[i + 3],
            wheel_left: s[i + 6],
            wheel_right: s[i + 9],
            proximity: Proximity::new(&[Detection {
                id: 40 + robot,
                range: s[i + 1],
                bearing: s[i + 4],
            }]),
            in_reach: InReach::new([40 + robot, 7]),
        })
        .collect();
    let controls = [
        ModeControl::Misbehave(MisbehaviourMode::Liar),
        ModeControl::Honest,
        ModeControl::Scenario,
    ];
    let mut live = LiveLinks::default();
    for words in [
        &["loss=0.25", "delay=3"][..],
        &["2->*", "burst=0.1,0.4,0.9"],
        &["*->3", "duplicate=0.5", "reorder=0.125", "jitter=2"],
    ] {
        live.add(LinkOverride::parse_words(words).unwrap()).unwrap();
    }
    world
        .publish_sensors(1, &packets, &controls, &live)
        .unwrap();
    world.notify_tick(1).unwrap();
    assert_eq!(a.wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    let sample = a.sensors().unwrap().unwrap();
    let (tick, got, control) = (sample.tick, sample.packet, sample.mode);
    assert_eq!(tick, 1);
    assert_eq!(control, controls[0], "each agent gets its own mode control");
    assert_eq!(sample.links, live, "the live link overrides arrive whole");
    let b_sample = b.sensors().unwrap().unwrap();
    assert_eq!((b_sample.mode, b_sample.links), (controls[1], live));
    assert_eq!(
        [got.accel, got.gyro, got.wheel_left, got.wheel_right].map(f64::to_bits),
        [s[0], s[3], s[6], s[9]].map(f64::to_bits)
    );
    let d = got.proximity.detections();
    assert_eq!((d.len(), d[0].id), (1, 40 + IDS[0]));
    assert_eq!(
        [d[0].range, d[0].bearing].map(f64::to_bits),
        [s[1], s[4]].map(f64::to_bits)
    );
    assert_eq!(got.in_reach.ids(), &[40 + IDS[0], 7]);

    let trust = vec![s[2], s[5], s[6]];
    let msg = PeerState {
        from: 2,
        to: 1,
        tick: 1,
        state: RobotState {
            x: s[0],
            y: s[3],
            theta: s[5],
            v: s[6],
            omega: s[7],
        },
        trust: trust.clone(),
        hops: 1,
        in_degree: 2,
    };
    b.send_state(&msg).unwrap();
    let (mut states, mut requests) = (vec![], vec![]);
    a.inbox(&mut states, &mut requests).unwrap();
    assert_eq!(states.len(), 1);
    assert_eq!(bits(&states[0].trust), bits(&trust));
    assert_eq!(state_bits(&states[0].state), state_bits(&msg.state));

    let telemetry = Telemetry {
        mode: Some("trust-attack".into()),
        estimate: msg.state,
        hops: 3,
        trust: trust.clone(),
        predictability: vec![s[1], s[4], s[8]],
        peer_estimates: vec![msg.state, RobotState::default(), msg.state],
        asked: vec![1, 3],
        sent_to: vec![3],
        counters: AgentCounters::from_array([
            u64::MAX,
            0,
            1,
            2,
            3,
            4,
            5,
            6,
            7,
            8,
            9,
            10,
            11,
            12,
            13,
            14,
            15,
        ]),
    };
    let command = Command {
        v_ref: s[5],
        omega_ref: s[0],
    };
    b.send_command(1, command, &telemetry).unwrap();
    let mut reports = vec![];
    world.receive_commands(&mut reports).unwrap();
    assert_eq!(reports.len(), 1);
    let r = &reports[0];
    assert_eq!(
        [r.command.v_ref, r.command.omega_ref].map(f64::to_bits),
        [command.v_ref, command.omega_ref].map(f64::to_bits)
    );
    assert_eq!(bits(&r.telemetry.trust), bits(&trust));
    assert_eq!(
        state_bits(&r.telemetry.estimate),
        state_bits(&telemetry.estimate)
    );
    assert_eq!(r.telemetry.counters, telemetry.counters);
    assert_eq!(
        bits(&r.telemetry.predictability),
        bits(&telemetry.predictability)
    );
    assert_eq!(
        r.telemetry
            .peer_estimates
            .iter()
            .map(state_bits)
            .collect::<Vec<_>>(),
        telemetry
            .peer_estimates
            .iter()
            .map(state_bits)
            .collect::<Vec<_>>()
    );
    assert_eq!(
        (&r.telemetry.asked, &r.telemetry.sent_to, r.telemetry.hops),
        (&telemetry.asked, &telemetry.sent_to, 3)
    );
    assert_eq!(r.telemetry.mode.as_deref(), Some("trust-attack"));

    let fix = Fix::single(1, 1, s[3], s[6], s[5]);
    loc.publish_fix(1, 1, Some(fix)).unwrap();
    let fixes = a.fixes().unwrap();
    assert_eq!(fixes.len(), 1);
    assert_eq!(
        [
            fixes[0].best().x,
            fixes[0].best().y,
            fixes[0].best().quality
        ]
        .map(f64::to_bits),
        [fix.best().x, fix.best().y, fix.best().quality].map(f64::to_bits)
    );
}

#[test]
fn live_link_overrides_round_trip_and_bad_ones_are_refused() {
    let mut live = LiveLinks::default();
    live.add(LinkOverride::parse_words(&["4->2", "loss=0.5", "burst=0.2,0.3,0.7"]).unwrap())
        .unwrap();
    live.add(LinkOverride::parse_words(&["delay=5"]).unwrap())
        .unwrap();
    let h = SensorsHeader::new(3, 9, &live);
    assert_eq!((h.tick, h.live_count), (9, 2));
    assert_eq!(h.live_links(), Ok(live));
    let mut over = h;
    over.live_count = 9;
    assert!(matches!(over.live_links(), Err(Malformed::Links(_))));
    let mut bad = h;
    bad.live_links[0].loss = 2.0;
    assert!(matches!(bad.live_links(), Err(Malformed::Links(_))));
    let mut long = h;
    long.live_links[1].delay = 500;
    assert!(matches!(long.live_links(), Err(Malformed::Links(_))));
    assert_eq!(
        SensorsHeader::new(3, 0, &LiveLinks::default()).live_links(),
        Ok(LiveLinks::default())
    );
}
