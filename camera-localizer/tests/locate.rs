//! The localizer against the real renderer: accuracy over the whole default
//! arena, the "no fix" cases, and the behaviours the agent relies on
//! (distractors, quality).

use camera_localizer::Localizer;
use rand::Rng;
use swarm_common::camera::{Camera, CameraConfig};
use swarm_common::rng::{Stream, stream};
use swarm_common::scenario::Arena;
use world::render::{FrameRenderer, add_spot};

const SEED: u64 = 20_240_517;

struct Rig {
    renderer: FrameRenderer,
    localizer: Localizer,
    frame: Vec<u8>,
}

impl Rig {
    /// The default camera over the default arena (3.0 × 2.25 m), centred on
    /// the arena's centre.
    fn new(config: CameraConfig) -> Self {
        let camera = Camera::new(config, Arena::default().center());
        let frame = vec![0; camera.config.width_px as usize * camera.config.height_px as usize];
        Self {
            renderer: FrameRenderer::new(camera.clone(), SEED),
            localizer: Localizer::new(camera),
            frame,
        }
    }

    fn fix(&mut self, tick: u64, led: Option<(f64, f64)>) -> Option<swarm_common::Fix> {
        let header = self.renderer.render(tick, 7, led, &mut self.frame);
        self.localizer.locate(&header, &self.frame)
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

#[test]
fn accurate_over_the_whole_arena_with_noise() {
    let arena = Arena::default();
    let mut rig = Rig::new(CameraConfig::default());
    let mut rng = stream(SEED, 0, Stream::Scenario);
    let n = 2500;
    let mut errors = Vec::with_capacity(n);
    let (mut bias_x, mut bias_y) = (0.0, 0.0);
    for tick in 0..n as u64 {
        let (x, y) = (
            rng.random_range(0.0..=arena.width),
            rng.random_range(0.0..=arena.height),
        );
        let fix = rig
            .fix(tick, Some((x, y)))
            .unwrap_or_else(|| panic!("no fix for LED at ({x}, {y})"));
        assert_eq!((fix.tick, fix.robot), (tick, 7));
        assert_eq!(fix.candidates().len(), 1, "one LED, no reflection");
        let fix = fix.best();
        errors.push((fix.x - x).hypot(fix.y - y));
        bias_x += fix.x - x;
        bias_y += fix.y - y;
    }
    errors.sort_by(f64::total_cmp);
    let (median, p99, max) = (
        percentile(&errors, 0.5),
        percentile(&errors, 0.99),
        errors[n - 1],
    );
    let (bias_x, bias_y) = (bias_x / n as f64, bias_y / n as f64);
    eprintln!(
        "{n} positions: median {:.3} mm, p99 {:.3} mm, max {:.3} mm, mean error ({:.3}, {:.3}) mm",
        median * 1e3,
        p99 * 1e3,
        max * 1e3,
        bias_x * 1e3,
        bias_y * 1e3
    );
    assert!(median <= 0.005, "median error {median} m");
    assert!(p99 <= 0.015, "99th percentile error {p99} m");
    // A half-pixel slip between the renderer's and the centroid's pixel-centre
    // conventions would show as a 2.6 mm mean error on both axes.
    assert!(
        bias_x.abs() < 2e-4 && bias_y.abs() < 2e-4,
        "mean error ({bias_x}, {bias_y}) m"
    );
}

#[test]
fn no_fix_without_a_visible_led() {
    let mut rig = Rig::new(CameraConfig::default());
    assert_eq!(rig.fix(0, None), None, "no LED lit");
    for (tick, led) in [
        (1, (-1.0, 1.0)),
        (2, (1.5, 4.0)),
        (3, (5.0, -3.0)),
        (4, (1.5, f64::NAN)),
    ] {
        assert_eq!(
            rig.fix(tick, Some(led)),
            None,
            "LED at {led:?} is out of view"
        );
    }
    assert!(
        rig.fix(5, Some((1.5, 1.0))).is_some(),
        "the same rig sees an LED in view"
    );

    let mut dim = Rig::new(CameraConfig {
        led_peak: 40.0,
        ..Default::default()
    });
    assert_eq!(
        dim.fix(0, Some((1.5, 1.0))),
        None,
        "an LED below the quality threshold"
    );
}

#[test]
fn a_frame_that_does_not_fit_the_camera_has_no_fix() {
    let mut rig = Rig::new(CameraConfig::default());
    let header = rig.renderer.render(0, 1, Some((1.5, 1.0)), &mut rig.frame);
    assert!(rig.localizer.locate(&header, &rig.frame).is_some());
    let narrow = swarm_common::FrameHeader {
        width: 320,
        ..header
    };
    assert_eq!(
        rig.localizer.locate(&narrow, &rig.frame),
        None,
        "header size differs"
    );
    assert_eq!(
        rig.localizer.locate(&header, &rig.frame[..1000]),
        None,
        "truncated buffer"
    );
}

/// A reflection brighter than the LED is reported first, with a good
/// quality, and the LED second: choosing between them is the agent's data
/// association (it knows where the robot should be).
#[test]
fn a_brighter_distractor_far_away_comes_first_and_the_led_second() {
    let mut rig = Rig::new(CameraConfig::default());
    let cam = rig.localizer.camera().clone();
    let (led, reflection) = ((0.6, 0.5), (2.4, 1.8));
    let header = rig.renderer.render(0, 3, Some(led), &mut rig.frame);
    let (u, v) = cam.project(reflection.0, reflection.1, cam.config.led_height);
    add_spot(
        &mut rig.frame,
        640,
        480,
        (u, v),
        240.0,
        cam.config.led_sigma_px,
    );

    let fix = rig.localizer.locate(&header, &rig.frame).expect("a fix");
    assert_eq!(fix.robot, 3, "attributed to the lit robot");
    let c = fix.candidates();
    assert_eq!(c.len(), 2, "{c:?}");
    let off = |c: &swarm_common::FixCandidate, p: (f64, f64)| (c.x - p.0).hypot(c.y - p.1);
    assert!(
        off(&c[0], reflection) < 0.005,
        "first at the reflection: {c:?}"
    );
    assert!(c[0].quality > 200.0, "and it looks good: {c:?}");
    assert!(off(&c[1], led) < 0.005, "second at the LED: {c:?}");
    assert!(c[1].quality < c[0].quality);
}

/// The same through the renderer's own random distractors: every frame has
/// the distractor and the LED, each within 5 mm.
#[test]
fn a_rendered_brighter_distractor_and_the_led_are_both_reported() {
    let config = CameraConfig {
        distractors: 1,
        distractor_peak: 250.0,
        ..Default::default()
    };
    let mut rig = Rig::new(config);
    let cam = rig.localizer.camera().clone();
    let led = (1.5, 1.125);
    let (lu, lv) = cam.project(led.0, led.1, cam.config.led_height);
    let mut checked = 0;
    for tick in 0..50 {
        let header = rig.renderer.render(tick, 2, Some(led), &mut rig.frame);
        let (du, dv) = rig.renderer.distractors()[0];
        // Far from the LED and whole in the image.
        let whole = (10.0..630.0).contains(&du) && (10.0..470.0).contains(&dv);
        if !whole || (du - lu).hypot(dv - lv) < 50.0 {
            continue;
        }
        let fix = rig.localizer.locate(&header, &rig.frame).expect("a fix");
        let (dx, dy) = cam.back_project(du, dv, cam.config.led_height);
        let c = fix.candidates();
        assert_eq!(c.len(), 2, "tick {tick}: {c:?}");
        assert!(
            (c[0].x - dx).hypot(c[0].y - dy) < 0.005,
            "tick {tick}: first at the distractor"
        );
        assert!(
            (c[1].x - led.0).hypot(c[1].y - led.1) < 0.005,
            "tick {tick}: second at the LED"
        );
        checked += 1;
    }
    assert!(checked >= 30, "only {checked} frames checked");
}

#[test]
fn a_dimmer_led_gives_a_lower_quality() {
    let mut bright = Rig::new(CameraConfig::default());
    let mut dim = Rig::new(CameraConfig {
        led_peak: 110.0,
        ..Default::default()
    });
    let mut rng = stream(SEED, 1, Stream::Scenario);
    for tick in 0..200 {
        let led = (rng.random_range(0.1..2.9), rng.random_range(0.1..2.15));
        // Same seed and tick: same background noise, only the LED differs.
        let b = bright.fix(tick, Some(led)).expect("bright fix").best();
        let d = dim.fix(tick, Some(led)).expect("dim fix").best();
        assert!(
            d.quality < b.quality,
            "tick {tick}: dim {} vs bright {}",
            d.quality,
            b.quality
        );
        // The peak pixel holds 91–100 % of the spot's peak (it is within
        // half a pixel of its centre), give or take the noise.
        assert!(
            (180.0..=235.0).contains(&b.quality),
            "bright quality {}",
            b.quality
        );
        assert!(
            (80.0..=125.0).contains(&d.quality),
            "dim quality {}",
            d.quality
        );
    }
}
