//! Cost per frame of `Localizer::locate` against a plain copy of the frame
//! (the target: locate ≤ 3× the copy), plus the renderer's cost for scale.
//!
//! `cargo run --release -p camera-localizer --example cost`

use std::hint::black_box;
use std::time::{Duration, Instant};

use camera_localizer::Localizer;
use swarm_common::camera::{Camera, CameraConfig};
use swarm_common::scenario::Arena;
use world::render::FrameRenderer;

const BATCH: u32 = 200;
const BATCHES: usize = 25;

/// Median over batches of the time per call, so a stray interrupt does not
/// count.
fn per_call(mut f: impl FnMut()) -> Duration {
    let mut batches: Vec<Duration> = (0..BATCHES)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..BATCH {
                f();
            }
            start.elapsed() / BATCH
        })
        .collect();
    batches.sort();
    batches[BATCHES / 2]
}

fn main() {
    let camera = Camera::new(CameraConfig::default(), Arena::default().center());
    let n = camera.config.width_px as usize * camera.config.height_px as usize;
    let mut renderer = FrameRenderer::new(camera.clone(), 1);
    let localizer = Localizer::new(camera);
    let mut frame = vec![0u8; n];
    let mut copy = vec![0u8; n];

    let mut tick = 0;
    let render = per_call(|| {
        tick += 1;
        black_box(renderer.render(tick, 1, Some((0.9, 1.3)), black_box(&mut frame)));
    });
    let header = renderer.render(0, 1, Some((0.9, 1.3)), &mut frame);
    assert!(
        localizer.locate(&header, &frame).is_some(),
        "the LED is in view"
    );

    let memcpy = per_call(|| {
        copy.copy_from_slice(black_box(&frame));
        black_box(&mut copy);
    });
    let locate = per_call(|| {
        black_box(localizer.locate(black_box(&header), black_box(&frame)));
    });

    println!("frame: {n} bytes ({}×{})", header.width, header.height);
    println!(
        "copy_from_slice: {:8.2} µs/frame",
        memcpy.as_secs_f64() * 1e6
    );
    println!(
        "locate:          {:8.2} µs/frame",
        locate.as_secs_f64() * 1e6
    );
    println!(
        "locate / copy:   {:8.2}×",
        locate.as_secs_f64() / memcpy.as_secs_f64()
    );
    println!(
        "render:          {:8.2} µs/frame",
        render.as_secs_f64() * 1e6
    );
}
