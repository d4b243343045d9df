//! The study's randomness: SplitMix64 (Steele, Lea & Flood 2014), fixed
//! and versioned so that a study draws the same cases on every machine, in
//! any order, with any number of jobs or shards.
//!
//! **Algorithm v1** ([`ALGORITHM`]):
//! - the seed of draw `j` (the `j`-th Monte Carlo sample) is the
//!   `(j + 1)`-th output of SplitMix64 started at the study seed:
//!   [`derive`]`(seed, j)`; each case is independent of every other (no
//!   sequential stream to replay);
//! - random axis `k` (its position among the file's axes) draws from its
//!   own SplitMix64 stream started at `derive(sample_seed, k)`;
//! - a uniform number in `[0, 1)` is the top 53 bits of one output
//!   divided by 2⁵³; a normal one is Box–Muller (`√(−2 ln u₁) cos 2πu₂`,
//!   `u₁ ∈ (0, 1]`) with the `libm` crate's `log`, `cos` and `exp` (a
//!   pure-Rust libm: the same bits on every platform, unlike the system's).
//!
//! Rust's `DefaultHasher` and `rand`'s `StdRng` are deliberately not used:
//! neither promises the same output across versions.

/// The name of the algorithm, recorded in the manifest.
pub const ALGORITHM: &str = "splitmix64-v1";

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output function.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The `(i + 1)`-th output of SplitMix64 started at `seed`.
pub fn derive(seed: u64, i: u64) -> u64 {
    mix(seed.wrapping_add(GOLDEN.wrapping_mul(i.wrapping_add(1))))
}

/// A SplitMix64 stream.
#[derive(Clone, Debug)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN);
        mix(self.state)
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller, two outputs per draw).
    pub fn standard_normal(&mut self) -> f64 {
        let u1 = 1.0 - self.unit(); // (0, 1]
        let u2 = self.unit();
        libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(2.0 * std::f64::consts::PI * u2)
    }

    /// An index in `0..n` (`n ≥ 1`).
    pub fn index(&mut self, n: usize) -> usize {
        ((self.unit() * n as f64) as usize).min(n.saturating_sub(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_its_reference_outputs() {
        // The reference implementation (Vigna, splitmix64.c) seeded with
        // 1234567: its first outputs.
        let mut s = SplitMix64::new(1234567);
        let want = [
            6457827717110365317u64,
            3203168211198807973,
            9817491932198370423,
            4593380528125082431,
            16408922859458223821,
        ];
        for w in want {
            assert_eq!(s.next_u64(), w);
        }
        assert_eq!(derive(1234567, 0), want[0]);
        assert_eq!(derive(1234567, 4), want[4]);
    }

    #[test]
    fn draws_are_in_range_and_roughly_distributed() {
        let mut s = SplitMix64::new(7);
        let n = 20_000;
        let (mut sum, mut sq) = (0.0, 0.0);
        for _ in 0..n {
            let u = s.unit();
            assert!((0.0..1.0).contains(&u));
            let z = s.standard_normal();
            assert!(z.is_finite());
            sum += z;
            sq += z * z;
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
        assert!((0..1000).all(|_| s.index(3) < 3));
    }
}
