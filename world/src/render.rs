//! The overhead camera's frames (3.4–3.5: one robot's LED lit per sample
//! period, seen by a camera above the arena).
//!
//! [`FrameRenderer`] writes one 8-bit mono frame into a buffer the caller owns
//! (in the running system, a shared-memory loan that the localizer reads
//! without a copy), so it never allocates per frame. The frame is what the
//! localizer has to cope with on the real testbed: a dark noisy background, a
//! Gaussian spot at the LED's projected (distorted) position, and optional
//! bright distractors (reflections) at random positions.
//!
//! Conventions shared with `camera-localizer`:
//! - pixel `(i, j)` covers `[i, i+1) × [j, j+1)` in the continuous image
//!   coordinates of [`Camera::project`], so spots are evaluated at pixel
//!   centres `(i + 0.5, j + 0.5)`, and a centroid over pixel indices must add
//!   0.5 before back-projection;
//! - spots add to the background and saturate at 255.
//!
//! Noise is cheap by construction: the ChaCha stream fills the frame with
//! random bytes and a 256-entry table maps each byte to a grey level through
//! the Gaussian's inverse CDF (an 8-bit quantile table: Gaussian up to ±2.9σ,
//! no tails beyond). Each frame starts at a word position of the stream fixed
//! by its tick, so frame k is a pure function of (seed, k, LED) whatever was
//! rendered before it (a restarted world renders the same frames).

use rand::{Rng, RngCore};
use rand_chacha::ChaCha8Rng;
use swarm_common::AgentId;
use swarm_common::FrameHeader;
use swarm_common::camera::Camera;
use swarm_common::rng::{Stream, stream};

/// ChaCha's block size in 32-bit words: frame strides are whole blocks.
const BLOCK_WORDS: u128 = 16;

/// Renders the overhead camera's frames for one scenario.
#[derive(Clone, Debug)]
pub struct FrameRenderer {
    camera: Camera,
    rng: ChaCha8Rng,
    /// Grey level for each random byte: background mean plus Gaussian noise.
    noise_lut: [u8; 256],
    /// Stream words reserved per frame (frame k starts at word k · stride).
    words_per_frame: u128,
    /// Pixel positions of the last frame's distractors (capacity reserved once).
    distractors: Vec<(f64, f64)>,
}

impl FrameRenderer {
    /// A renderer for `camera`; `seed` is the scenario seed, and the noise
    /// comes from its camera stream (robot 0, [`Stream::Camera`]).
    pub fn new(camera: Camera, seed: u64) -> Self {
        let c = &camera.config;
        let noise_lut = noise_table(c.background_mean, c.background_noise);
        let pixels = u128::from(c.width_px) * u128::from(c.height_px);
        // fill_bytes takes ceil(len / 4) words, each distractor two u64 draws;
        // one spare block absorbs the BlockRng's partial-word bookkeeping.
        let words = pixels.div_ceil(4) + 4 * u128::from(c.distractors) + BLOCK_WORDS;
        let words_per_frame = words.div_ceil(BLOCK_WORDS) * BLOCK_WORDS;
        let distractors = Vec::with_capacity(c.distractors as usize);
        Self {
            camera,
            rng: stream(seed, 0, Stream::Camera),
            noise_lut,
            words_per_frame,
            distractors,
        }
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Pixel positions `(u, v)` of the distractors drawn in the last frame
    /// (ground truth for robustness tests and the recorder).
    pub fn distractors(&self) -> &[(f64, f64)] {
        &self.distractors
    }

    /// Renders frame `tick` into `pixels` (row-major, `width_px × height_px`
    /// bytes) with the LED at world `(x, y)` lit at the camera's `led_height`;
    /// no LED is drawn when `led` is `None` or the LED projects outside the
    /// image.
    ///
    /// # Panics
    /// If `pixels` is not exactly one frame long (a caller bug).
    pub fn render(
        &mut self,
        tick: u64,
        lit_robot: AgentId,
        led: Option<(f64, f64)>,
        pixels: &mut [u8],
    ) -> FrameHeader {
        let c = &self.camera.config;
        let (width, height) = (c.width_px as usize, c.height_px as usize);
        assert_eq!(
            pixels.len(),
            width * height,
            "frame buffer for tick {tick} must be {width}×{height} bytes"
        );
        let start = u128::from(tick) * self.words_per_frame;
        self.rng.set_word_pos(start);

        self.rng.fill_bytes(pixels);
        let lut = &self.noise_lut;
        for p in pixels.iter_mut() {
            *p = lut[usize::from(*p)];
        }

        self.distractors.clear();
        for _ in 0..c.distractors {
            let u = self.rng.random::<f64>() * width as f64;
            let v = self.rng.random::<f64>() * height as f64;
            add_spot(
                pixels,
                width,
                height,
                (u, v),
                c.distractor_peak,
                c.led_sigma_px,
            );
            self.distractors.push((u, v));
        }
        debug_assert!(self.rng.get_word_pos() <= start + self.words_per_frame);

        if let Some((x, y)) = led {
            let (u, v) = self.camera.project(x, y, c.led_height);
            if self.camera.in_image(u, v) {
                add_spot(pixels, width, height, (u, v), c.led_peak, c.led_sigma_px);
            }
        }

        FrameHeader {
            tick,
            lit_robot,
            width: c.width_px,
            height: c.height_px,
        }
    }
}

/// Adds a Gaussian spot of `peak` grey levels and standard deviation `sigma`
/// (pixels) centred at `(u, v)` to a `width × height` frame, evaluated at pixel
/// centres, over ±4σ only (there it has fallen to e^−8 ≈ 3·10⁻⁴ of its peak:
/// under half a grey level for any peak below 1,400), saturating at 255.
///
/// # Panics
/// If `pixels` is shorter than `width × height`.
pub fn add_spot(
    pixels: &mut [u8],
    width: usize,
    height: usize,
    (u, v): (f64, f64),
    peak: f64,
    sigma: f64,
) {
    let pixels = &mut pixels[..width * height];
    let reach = 4.0 * sigma;
    let Some((i0, i1)) = clip(u - reach, u + reach, width) else {
        return;
    };
    let Some((j0, j1)) = clip(v - reach, v + reach, height) else {
        return;
    };
    let inv_two_var = 1.0 / (2.0 * sigma * sigma);
    for j in j0..j1 {
        let dy = j as f64 + 0.5 - v;
        let row = &mut pixels[j * width + i0..j * width + i1];
        for (k, p) in row.iter_mut().enumerate() {
            let dx = (i0 + k) as f64 + 0.5 - u;
            let g = peak * (-(dx * dx + dy * dy) * inv_two_var).exp();
            // `as u8` saturates: 255 for anything brighter.
            *p = (f64::from(*p) + g).round() as u8;
        }
    }
}

/// The pixel index range `[lo, hi)` covering `[a, b]`, clipped to `0..n`;
/// `None` when it is empty.
fn clip(a: f64, b: f64, n: usize) -> Option<(usize, usize)> {
    let lo = a.floor().max(0.0);
    let hi = (b.floor() + 1.0).min(n as f64);
    // `as usize` of a NaN is 0: a non-finite spot draws nothing.
    (lo < hi).then_some((lo as usize, hi as usize))
}

/// Grey level for each random byte `b`: `mean + σ·Φ⁻¹((b + 0.5) / 256)`,
/// rounded and clamped to 0..=255.
fn noise_table(mean: f64, sigma: f64) -> [u8; 256] {
    std::array::from_fn(|b| {
        let z = probit((b as f64 + 0.5) / 256.0);
        (mean + sigma * z).round().clamp(0.0, 255.0) as u8
    })
}

/// Inverse of the standard normal CDF, Acklam's rational approximation
/// (relative error below 1.2e-9, far finer than a grey level).
fn probit(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.024_25;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - P_LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_common::camera::CameraConfig;

    const ARENA_CENTER: [f64; 2] = [1.5, 1.125];

    fn renderer(config: CameraConfig, seed: u64) -> (FrameRenderer, Vec<u8>) {
        let n = config.width_px as usize * config.height_px as usize;
        (
            FrameRenderer::new(Camera::new(config, ARENA_CENTER), seed),
            vec![0; n],
        )
    }

    fn argmax(pixels: &[u8], width: usize) -> (usize, usize) {
        let (k, _) = pixels
            .iter()
            .enumerate()
            .max_by_key(|&(k, &p)| (p, usize::MAX - k))
            .unwrap();
        (k % width, k / width)
    }

    #[test]
    fn probit_matches_known_quantiles() {
        assert!(probit(0.5).abs() < 1e-12);
        assert!((probit(0.975) - 1.959_963_985).abs() < 1e-8);
        assert!((probit(0.001) + 3.090_232_306).abs() < 1e-8);
    }

    #[test]
    fn same_seed_same_frames_other_seed_other_noise() {
        let (mut a, mut fa) = renderer(
            CameraConfig {
                distractors: 2,
                ..Default::default()
            },
            7,
        );
        let (mut b, mut fb) = renderer(
            CameraConfig {
                distractors: 2,
                ..Default::default()
            },
            7,
        );
        let (mut c, mut fc) = renderer(
            CameraConfig {
                distractors: 2,
                ..Default::default()
            },
            8,
        );
        for tick in 0..5 {
            let ha = a.render(tick, 3, Some((1.0, 0.7)), &mut fa);
            let hb = b.render(tick, 3, Some((1.0, 0.7)), &mut fb);
            c.render(tick, 3, Some((1.0, 0.7)), &mut fc);
            assert_eq!(ha, hb);
            assert_eq!(fa, fb, "tick {tick}");
            assert_eq!(a.distractors(), b.distractors());
            assert_ne!(fa, fc, "another seed gives other noise");
        }
    }

    #[test]
    fn frame_depends_on_tick_not_on_history() {
        let (mut seq, mut f_seq) = renderer(
            CameraConfig {
                distractors: 3,
                ..Default::default()
            },
            11,
        );
        for tick in 0..4 {
            seq.render(tick, 1, Some((0.5, 0.5)), &mut f_seq);
        }
        let (mut fresh, mut f_fresh) = renderer(
            CameraConfig {
                distractors: 3,
                ..Default::default()
            },
            11,
        );
        fresh.render(3, 1, Some((0.5, 0.5)), &mut f_fresh);
        assert_eq!(f_seq, f_fresh);
        assert_eq!(seq.distractors(), fresh.distractors());
        let mut f2 = f_fresh.clone();
        fresh.render(2, 1, Some((0.5, 0.5)), &mut f2);
        assert_ne!(f2, f_fresh, "successive frames have fresh noise");
    }

    #[test]
    fn header_says_who_was_lit_and_the_size() {
        let (mut r, mut f) = renderer(CameraConfig::default(), 1);
        let h = r.render(42, 5, None, &mut f);
        assert_eq!(
            h,
            FrameHeader {
                tick: 42,
                lit_robot: 5,
                width: 640,
                height: 480
            }
        );
    }

    #[test]
    fn background_has_configured_mean_and_noise() {
        let (mut r, mut f) = renderer(CameraConfig::default(), 3);
        r.render(0, 1, None, &mut f);
        let n = f.len() as f64;
        let mean = f.iter().map(|&p| f64::from(p)).sum::<f64>() / n;
        let var = f
            .iter()
            .map(|&p| (f64::from(p) - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!((mean - 12.0).abs() < 0.05, "mean {mean}");
        assert!((var.sqrt() - 3.0).abs() < 0.15, "σ {}", var.sqrt());
        assert!(
            f.iter().all(|&p| (3..=21).contains(&p)),
            "tails stop at ±2.9σ"
        );
    }

    #[test]
    fn brightest_pixel_is_where_the_camera_projects_the_led() {
        let (mut r, mut f) = renderer(CameraConfig::default(), 5);
        let cam = r.camera().clone();
        let mut checked = 0;
        // A grid over the arena including its corners (the most distorted).
        for gx in 0..=30 {
            for gy in 0..=20 {
                let (x, y) = (0.1 * f64::from(gx), 2.25 * f64::from(gy) / 20.0);
                let (u, v) = cam.project(x, y, cam.config.led_height);
                // Near a pixel border the neighbour may win on noise; the
                // margin keeps the spot's step (≥ 25 grey levels) above the
                // noise's ±9.
                let central = |t: f64| (0.3..0.7).contains(&t.fract());
                if !(central(u) && central(v)) {
                    continue;
                }
                r.render(checked, 1, Some((x, y)), &mut f);
                assert_eq!(
                    argmax(&f, 640),
                    (u as usize, v as usize),
                    "LED at ({x}, {y})"
                );
                checked += 1;
            }
        }
        assert!(checked > 50, "only {checked} positions checked");
    }

    #[test]
    fn spot_has_configured_peak_and_saturates() {
        let config = CameraConfig {
            background_noise: 0.0,
            ..Default::default()
        };
        let (mut r, mut f) = renderer(config.clone(), 5);
        let cam = r.camera().clone();
        // Pick the world point that projects onto a pixel centre.
        let (x, y) = cam.back_project(300.5, 200.5, config.led_height);
        r.render(0, 1, Some((x, y)), &mut f);
        assert_eq!(f[200 * 640 + 300], 12 + 220);
        let bright = CameraConfig {
            led_peak: 1000.0,
            ..config
        };
        let (mut r, mut f) = renderer(bright, 5);
        r.render(0, 1, Some((x, y)), &mut f);
        assert_eq!(f[200 * 640 + 300], 255);
        assert_eq!(f[200 * 640 + 310], 12, "nothing beyond 4σ (6.4 px)");
    }

    #[test]
    fn no_spot_without_led_or_outside_the_view() {
        let config = CameraConfig {
            background_noise: 0.0,
            ..Default::default()
        };
        let (mut r, mut f) = renderer(config, 5);
        r.render(0, 1, None, &mut f);
        assert!(f.iter().all(|&p| p == 12));
        r.render(1, 1, Some((-2.0, 1.0)), &mut f);
        assert!(f.iter().all(|&p| p == 12));
        r.render(2, 1, Some((1.5, f64::NAN)), &mut f);
        assert!(f.iter().all(|&p| p == 12));
    }

    #[test]
    fn distractors_are_drawn_where_reported() {
        let config = CameraConfig {
            background_noise: 0.0,
            distractors: 3,
            ..Default::default()
        };
        let (mut r, mut f) = renderer(config, 9);
        r.render(0, 1, None, &mut f);
        assert_eq!(r.distractors().len(), 3);
        for &(u, v) in r.distractors() {
            assert!(
                f[v as usize * 640 + u as usize] > 12 + 150,
                "distractor at ({u}, {v})"
            );
        }
        let lit = f.iter().filter(|&&p| p > 12).count();
        assert!(
            lit <= 3 * 14 * 14,
            "spots stay in their ±4σ windows ({lit} lit pixels)"
        );
    }

    #[test]
    #[should_panic(expected = "frame buffer for tick 4 must be 640×480 bytes")]
    fn wrong_buffer_size_is_a_caller_bug() {
        let (mut r, _) = renderer(CameraConfig::default(), 1);
        r.render(4, 1, None, &mut [0; 100]);
    }
}
