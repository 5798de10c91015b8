//! Seeded randomness: one ChaCha stream per purpose, all derived from the
//! scenario seed, so that the same scenario and seed give the same run and a
//! change in how one purpose draws never shifts another's numbers.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a random stream is for. The discriminant is the ChaCha stream id:
/// never renumber (it would change every seeded run).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Purpose {
    /// Scan-to-scan jitter of each beam's direction.
    BeamJitter = 1,
    /// Gaussian range noise (σ_static table, docs/system.md §1).
    RangeNoise = 2,
    /// Which beams pulse noise replaces, and with what.
    PulseNoise = 3,
    /// Telegram corruption on the wire.
    Telegram = 4,
    /// The base's odometry, gyro and tilt-sensor errors.
    BaseSensors = 5,
    /// The turntable's backlash and stepping.
    Turntable = 6,
}

/// The random stream for `purpose` of a run seeded with `seed`.
pub fn stream(seed: u64, purpose: Purpose) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(purpose as u64);
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_independent() {
        let a: Vec<u64> = (0..4).map(|_| 0).scan(stream(7, Purpose::RangeNoise), |r, _| Some(r.random())).collect();
        let b: Vec<u64> = (0..4).map(|_| 0).scan(stream(7, Purpose::RangeNoise), |r, _| Some(r.random())).collect();
        let c: Vec<u64> = (0..4).map(|_| 0).scan(stream(7, Purpose::PulseNoise), |r, _| Some(r.random())).collect();
        let d: Vec<u64> = (0..4).map(|_| 0).scan(stream(8, Purpose::RangeNoise), |r, _| Some(r.random())).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }
}
