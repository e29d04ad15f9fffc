//! Named, seeded random streams: one per robot and per noise source, so adding
//! a robot or a sensor never changes the noise anyone else sees.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The noise sources of the simulation. The discriminant is the ChaCha stream
/// number, so it must never be reordered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    Accel = 1,
    Gyro = 2,
    EncoderLeft = 3,
    EncoderRight = 4,
    /// Camera background noise and distractors (robot id 0: the camera).
    Camera = 5,
    /// Randomised scenario generation and tests.
    Scenario = 6,
    /// The proximity board's range and bearing noise.
    Proximity = 7,
}

/// SplitMix64's golden-ratio increment.
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's finaliser: every input bit affects every output bit.
pub fn splitmix64_finish(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The RNG for `(seed, robot, stream)`.
pub fn stream(seed: u64, robot: u32, stream: Stream) -> ChaCha8Rng {
    // The finaliser spreads (seed, robot) over the 256-bit key.
    let z = splitmix64_finish(seed ^ u64::from(robot).wrapping_mul(GOLDEN_GAMMA));
    let mut rng = ChaCha8Rng::seed_from_u64(z);
    rng.set_stream(stream as u64);
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    #[test]
    fn streams_are_independent_and_reproducible() {
        let a = stream(7, 1, Stream::Accel).next_u64();
        assert_eq!(a, stream(7, 1, Stream::Accel).next_u64());
        assert_ne!(a, stream(7, 2, Stream::Accel).next_u64());
        assert_ne!(a, stream(7, 1, Stream::Gyro).next_u64());
        assert_ne!(a, stream(8, 1, Stream::Accel).next_u64());
    }
}
