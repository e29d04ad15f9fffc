//! Finding the lit LED in a frame, in pixel coordinates (no camera geometry).
//!
//! The frame is scanned once for its brightest pixel (or, for several spots,
//! for the brightest pixel of each chunk); everything after that touches only
//! small windows, so the cost of a frame is the cost of that scan. The scan is written to be about as fast as reading the frame:
//! it takes the maximum of fixed-size chunks (which the compiler turns into
//! SIMD byte maxima with no bounds checks) and branches once per chunk, not
//! per pixel.
//!
//! Pixel `(i, j)` covers `[i, i+1) × [j, j+1)`, as in the renderer, so a
//! centroid over pixel indices is shifted by +0.5 to land in the continuous
//! image coordinates of `Camera::project`.

/// Bytes per chunk of the brightest-pixel scan: large enough that the
/// per-chunk horizontal maximum and branch are negligible, small enough that
/// re-scanning the winning chunk costs nothing.
const CHUNK: usize = 256;

/// A bright spot found in a frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Spot {
    /// Sub-pixel centroid in continuous image coordinates (pixel centres at
    /// `i + 0.5`).
    pub u: f64,
    pub v: f64,
    /// Grey level of the brightest pixel.
    pub peak: u8,
    /// Local background: median grey level of a ring around the spot.
    pub background: f64,
}

impl Spot {
    /// Background-subtracted peak: how far the spot stands out (the fix's
    /// quality).
    pub fn contrast(&self) -> f64 {
        f64::from(self.peak) - self.background
    }
}

/// Index and value of the brightest pixel (the first one in raster order on
/// ties); `None` for an empty frame.
pub fn brightest(pixels: &[u8]) -> Option<(usize, u8)> {
    if pixels.is_empty() {
        return None;
    }
    let chunks = pixels.chunks_exact(CHUNK);
    let tail = chunks.remainder();
    let tail_start = pixels.len() - tail.len();
    let mut best = 0u8;
    let mut best_chunk = 0;
    for (c, chunk) in chunks.enumerate() {
        let m = chunk.iter().fold(0, |a: u8, &b| a.max(b));
        if m > best {
            best = m;
            best_chunk = c;
        }
    }
    // The tail wins only if strictly brighter (ties go to the earlier pixel),
    // or if there were no whole chunks.
    let start = match tail.iter().copied().max() {
        Some(t) if t > best || tail_start == 0 => {
            best = t;
            tail_start
        }
        _ => best_chunk * CHUNK,
    };
    let offset = pixels[start..].iter().position(|&p| p == best)?;
    Some((start + offset, best))
}

/// Finds the brightest spot of a row-major `width × height` frame: its
/// brightest pixel, the median of a ring of pixels at Chebyshev distance
/// `window + 1 ..= window + 2` around it as local background, and the
/// centroid of `(pixel − background)` clamped at 0 over `±window` pixels.
///
/// Clamping keeps background noise from pulling weight below zero, at the
/// price of a slight pull towards the window centre (a few hundredths of a
/// pixel at the default noise). Near the border the window and ring are
/// clipped to the image. `None` for an empty frame or when `pixels` is
/// shorter than `width × height`.
pub fn find_spot(pixels: &[u8], width: usize, height: usize, window: usize) -> Option<Spot> {
    let pixels = pixels.get(..width.checked_mul(height)?)?;
    let (k, peak) = brightest(pixels)?;
    Some(spot_at(
        pixels,
        width,
        height,
        (k % width, k / width),
        peak,
        window,
    ))
}

/// Finds up to `out.len()` separate spots whose peak is at least `min_peak`,
/// brightest peak first, each measured as [`find_spot`] measures the
/// brightest one; returns how many it wrote. Two maxima closer than
/// `2·window + 1` pixels (Chebyshev) are one spot: the dimmer is that spot's
/// flank, not another light.
///
/// The frame is read once, for the maximum of each chunk of [`CHUNK`]
/// pixels; after that only the chunk holding the next maximum is searched
/// again, so the cost stays that of one [`brightest`] scan. 0 for an empty
/// frame or a `pixels` shorter than `width × height`.
pub fn find_spots(
    pixels: &[u8],
    width: usize,
    height: usize,
    window: usize,
    min_peak: u8,
    out: &mut [Spot],
) -> usize {
    let Some(pixels) = width.checked_mul(height).and_then(|n| pixels.get(..n)) else {
        return 0;
    };
    // Whole chunks have a length the compiler knows, so their maxima
    // vectorise; the tail is one more, shorter chunk.
    let chunks = pixels.chunks_exact(CHUNK);
    let tail = chunks.remainder();
    let mut maxima: Vec<u8> = Vec::with_capacity(pixels.len() / CHUNK + 1);
    maxima.extend(chunks.map(|c| c.iter().fold(0, |a: u8, &b| a.max(b))));
    if !tail.is_empty() {
        maxima.push(tail.iter().fold(0, |a: u8, &b| a.max(b)));
    }
    // Only chunks that reach min_peak can hold a spot: usually a few dozen
    // around each light, so the search below never walks the whole frame.
    let mut bright: Vec<(usize, u8)> = maxima
        .iter()
        .copied()
        .enumerate()
        .filter(|&(_, m)| m >= min_peak)
        .collect();
    let same_spot = 2 * window + 1;
    let mut centres = [(0usize, 0usize); 8];
    let capacity = out.len().min(centres.len());
    let mut found = 0;
    let suppressed = |centres: &[(usize, usize)], k: usize| {
        let (i, j) = (k % width, k / width);
        centres
            .iter()
            .any(|&(ci, cj)| i.abs_diff(ci) <= same_spot && j.abs_diff(cj) <= same_spot)
    };
    while found < capacity {
        // The chunk with the highest remaining maximum (the first on ties).
        let Some((slot, (c, peak))) = bright.iter().copied().enumerate().fold(
            None,
            |best: Option<(usize, (usize, u8))>, (slot, (c, m))| match best {
                Some((_, (_, b))) if b >= m => best,
                _ => Some((slot, (c, m))),
            },
        ) else {
            break;
        };
        // A chunk left with nothing but found spots reads 0: done.
        if peak < min_peak || (peak == 0 && found > 0) {
            break;
        }
        let start = c * CHUNK;
        let chunk = &pixels[start..(start + CHUNK).min(pixels.len())];
        let hit = chunk
            .iter()
            .enumerate()
            .find(|&(d, &p)| p == peak && !suppressed(&centres[..found], start + d));
        if let Some((d, _)) = hit {
            let k = start + d;
            let (i, j) = (k % width, k / width);
            out[found] = spot_at(pixels, width, height, (i, j), peak, window);
            centres[found] = (i, j);
            found += 1;
        }
        // This chunk's maximum over what is not yet part of a found spot
        // (the suppression test only for pixels that would raise it).
        let mut rest = 0;
        for (d, &p) in chunk.iter().enumerate() {
            if p > rest && !suppressed(&centres[..found], start + d) {
                rest = p;
            }
        }
        bright[slot].1 = rest;
    }
    found
}

/// The spot whose brightest pixel `peak` is at `(pi, pj)`, see [`find_spot`].
fn spot_at(
    pixels: &[u8],
    width: usize,
    height: usize,
    (pi, pj): (usize, usize),
    peak: u8,
    window: usize,
) -> Spot {
    let background = ring_median(pixels, width, height, (pi, pj), window + 1, window + 2);

    let (i0, i1) = (pi.saturating_sub(window), (pi + window + 1).min(width));
    let (j0, j1) = (pj.saturating_sub(window), (pj + window + 1).min(height));
    let (mut sum, mut sum_i, mut sum_j) = (0.0, 0.0, 0.0);
    for j in j0..j1 {
        let row = &pixels[j * width + i0..j * width + i1];
        let (mut row_sum, mut row_i) = (0.0, 0.0);
        for (di, &p) in row.iter().enumerate() {
            let w = (f64::from(p) - background).max(0.0);
            row_sum += w;
            row_i += w * di as f64;
        }
        sum += row_sum;
        sum_i += row_i + row_sum * i0 as f64;
        sum_j += row_sum * j as f64;
    }
    // The peak itself is above the background unless the frame is flat; a
    // flat frame's "spot" is its first pixel.
    let (u, v) = if sum > 0.0 {
        (sum_i / sum + 0.5, sum_j / sum + 0.5)
    } else {
        (pi as f64 + 0.5, pj as f64 + 0.5)
    };
    Spot {
        u,
        v,
        peak,
        background,
    }
}

/// Median grey level of the pixels at Chebyshev distance `r0..=r1` from
/// `(ci, cj)` that lie inside the image (0 if none do), by a histogram: no
/// allocation, no sort.
fn ring_median(
    pixels: &[u8],
    width: usize,
    height: usize,
    (ci, cj): (usize, usize),
    r0: usize,
    r1: usize,
) -> f64 {
    let mut hist = [0u32; 256];
    let mut count = 0u32;
    let (i0, i1) = (ci.saturating_sub(r1), (ci + r1 + 1).min(width));
    let (j0, j1) = (cj.saturating_sub(r1), (cj + r1 + 1).min(height));
    for j in j0..j1 {
        let dj = j.abs_diff(cj);
        let row = &pixels[j * width..(j + 1) * width];
        for (i, &p) in row.iter().enumerate().take(i1).skip(i0) {
            let d = dj.max(i.abs_diff(ci));
            if d >= r0 {
                hist[usize::from(p)] += 1;
                count += 1;
            }
        }
    }
    if count == 0 {
        return 0.0;
    }
    // Lower and upper middle elements (equal for an odd count).
    let (lo, hi) = ((count - 1) / 2, count / 2);
    let (mut lo_v, mut seen) = (None, 0);
    for (value, &n) in hist.iter().enumerate() {
        seen += n;
        if lo_v.is_none() && seen > lo {
            lo_v = Some(value);
        }
        if seen > hi {
            return (lo_v.unwrap_or(value) + value) as f64 / 2.0;
        }
    }
    unreachable!("the histogram holds `count` pixels")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brightest_finds_first_maximum_anywhere() {
        for len in [1, 5, 255, 256, 257, 1000, 307_200] {
            let mut frame = vec![7u8; len];
            assert_eq!(brightest(&frame), Some((0, 7)), "flat frame of {len}");
            for at in [0, len / 3, len - 1] {
                frame.fill(7);
                frame[at] = 200;
                frame[len - 1 - (len - 1 - at) / 2] = 200;
                assert_eq!(brightest(&frame), Some((at, 200)), "len {len}, at {at}");
            }
        }
        assert_eq!(brightest(&[]), None);
    }

    #[test]
    fn brightest_prefers_an_earlier_tail_tie_to_nothing() {
        // Max only in the tail after whole chunks.
        let mut frame = vec![1u8; 300];
        frame[290] = 9;
        assert_eq!(brightest(&frame), Some((290, 9)));
        // Equal in a chunk and the tail: the chunk comes first.
        frame[10] = 9;
        assert_eq!(brightest(&frame), Some((10, 9)));
    }

    #[test]
    fn ring_median_ignores_a_bright_neighbour() {
        let mut frame = vec![10u8; 40 * 40];
        for i in 0..12 {
            frame[17 * 40 + 14 + i] = 250; // a streak through part of the ring
        }
        assert_eq!(ring_median(&frame, 40, 40, (20, 20), 3, 4), 10.0);
        assert_eq!(
            ring_median(&frame, 40, 40, (0, 0), 3, 4),
            10.0,
            "clipped at a corner"
        );
    }

    #[test]
    fn centroid_of_a_symmetric_spot_is_its_centre() {
        let (w, h) = (30, 20);
        let mut frame = vec![10u8; w * h];
        // A plus-shaped spot centred on pixel (12, 8): centre (12.5, 8.5).
        for (di, dj, p) in [
            (0, 0, 200),
            (1, 0, 100),
            (-1, 0, 100),
            (0, 1, 100),
            (0, -1, 100),
        ] {
            frame[(8 + dj) as usize * w + (12 + di) as usize] = p;
        }
        let s = find_spot(&frame, w, h, 3).unwrap();
        assert_eq!((s.u, s.v, s.peak, s.background), (12.5, 8.5, 200, 10.0));
        assert_eq!(s.contrast(), 190.0);
    }

    fn frame_with(w: usize, h: usize, peaks: &[(usize, usize, u8)]) -> Vec<u8> {
        let mut frame = vec![10u8; w * h];
        for &(i, j, p) in peaks {
            frame[j * w + i] = p;
            // A flank brighter than the background, as a real spot has.
            frame[j * w + i + 1] = p / 2;
        }
        frame
    }

    #[test]
    fn find_spots_reports_separate_spots_brightest_first() {
        let (w, h) = (100, 80);
        // Chunks are 256 px: the spots sit in different and in shared chunks.
        let frame = frame_with(
            w,
            h,
            &[(10, 5, 120), (60, 5, 250), (40, 70, 180), (20, 70, 90)],
        );
        let mut out = [Spot::default(); 4];
        let n = find_spots(&frame, w, h, 3, 60, &mut out);
        let peaks: Vec<(u8, usize, usize)> = out[..n]
            .iter()
            .map(|s| (s.peak, s.u as usize, s.v as usize))
            .collect();
        assert_eq!(
            peaks,
            [(250, 60, 5), (180, 40, 70), (120, 10, 5), (90, 20, 70)]
        );
        assert_eq!(
            out[0],
            find_spot(&frame, w, h, 3).unwrap(),
            "the first is find_spot's"
        );
    }

    #[test]
    fn find_spots_takes_a_spots_flank_for_the_spot_and_stops_at_min_peak() {
        let (w, h) = (100, 80);
        let frame = frame_with(w, h, &[(50, 40, 200), (30, 10, 70), (80, 60, 50)]);
        let mut out = [Spot::default(); 4];
        // The 100-grey flank next to the 200 peak is not a second spot; the
        // 50 one is below min_peak.
        let n = find_spots(&frame, w, h, 3, 60, &mut out);
        assert_eq!(n, 2);
        assert_eq!((out[0].peak, out[1].peak), (200, 70));
        // Room for one: the brightest.
        let n = find_spots(&frame, w, h, 3, 60, &mut out[..1]);
        assert_eq!((n, out[0].peak), (1, 200));
        // Two peaks closer than 2·window + 1 are one spot.
        let near = frame_with(w, h, &[(50, 40, 200), (55, 40, 150)]);
        assert_eq!(find_spots(&near, w, h, 3, 60, &mut out), 1);
        assert_eq!(
            find_spots(&[0; 10], 4, 4, 2, 0, &mut out),
            0,
            "short buffer"
        );
    }

    #[test]
    fn short_buffer_has_no_spot() {
        assert_eq!(find_spot(&[0; 10], 4, 4, 2), None);
    }
}
