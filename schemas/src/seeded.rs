//! The one seeded generator of the workspace: SplitMix64 (Steele, Lea and Flood, "Fast splittable
//! pseudorandom number generators", OOPSLA 2014), written out here so that what is drawn from a
//! seed (a demonstration's variations, a t-SNE start) never changes with a `rand` release or
//! platform. It lives in `schemas` because those numbers are part of what a seed means, and it is
//! pure arithmetic: no I/O, no state beyond one `u64`.
//!
//! ```
//! use ropeline_schemas::seeded::SplitMix64;
//!
//! let mut a = SplitMix64::new(7);
//! let mut b = SplitMix64::new(7);
//! assert_eq!(a.next_u64(), b.next_u64());
//! let x = a.range(-1.0, 1.0);
//! assert!((-1.0..1.0).contains(&x));
//! ```
//!
//! It is not for cryptography, and not for streams that must be statistically strong over more
//! than ~2^64 draws; `rand_chacha` is the choice there.

/// SplitMix64: a 64-bit counter advanced by the golden-ratio increment, then mixed.
///
/// Every draw method consumes exactly one [`next_u64`](Self::next_u64), except
/// [`gaussian`](Self::gaussian), which consumes two; callers rely on that to keep their sequences.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

/// The golden-ratio increment of the counter (2^64 / φ, odd).
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// 2^53: the number of evenly spaced `f64` values in [0, 1) a draw chooses from.
const UNIT_STEPS: f64 = (1u64 << 53) as f64;

impl SplitMix64 {
    /// A generator whose sequence is fixed by `seed` (any value, 0 included).
    pub const fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 uniformly distributed bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GAMMA);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1): the top 53 bits of a draw.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / UNIT_STEPS
    }

    /// Uniform in (0, 1]: never 0, so its logarithm is finite (the Box–Muller transform needs it).
    pub fn unit_nonzero(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / UNIT_STEPS
    }

    /// Uniform in [lo, hi) (for lo < hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Standard normal, by the Box–Muller transform of two [`unit_nonzero`](Self::unit_nonzero)
    /// draws (the second value of the pair is not kept, so each call consumes two draws).
    pub fn gaussian(&mut self) -> f64 {
        let (u, v) = (self.unit_nonzero(), self.unit_nonzero());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference outputs of SplitMix64 from seed 0 (as in Vigna's `splitmix64.c`): a change
    /// of constants or order fails here before it silently changes every seeded output.
    #[test]
    fn matches_the_reference_sequence() {
        let mut rng = SplitMix64::new(0);
        let drawn: Vec<u64> = (0..4).map(|_| rng.next_u64()).collect();
        assert_eq!(
            drawn,
            [
                0xE220_A839_7B1D_CDAF,
                0x6E78_9E6A_A1B9_65F4,
                0x06C4_5D18_8009_454F,
                0xF88B_B8A8_724C_81EC
            ]
        );
    }

    #[test]
    fn unit_draws_are_the_top_53_bits() {
        let (mut bits, mut units, mut nonzero) = (SplitMix64::new(42), SplitMix64::new(42), SplitMix64::new(42));
        for _ in 0..1000 {
            let top = (bits.next_u64() >> 11) as f64;
            assert_eq!(units.unit(), top / UNIT_STEPS);
            assert_eq!(nonzero.unit_nonzero(), (top + 1.0) / UNIT_STEPS);
        }
    }

    #[test]
    fn ranges_stay_inside_their_bounds_and_cover_them() {
        let mut rng = SplitMix64::new(3);
        let draws: Vec<f64> = (0..10_000).map(|_| rng.range(-2.0, 5.0)).collect();
        assert!(draws.iter().all(|x| (-2.0..5.0).contains(x)));
        let (lo, hi) = draws
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(lo < -1.99 && hi > 4.99, "range [{lo}, {hi}] does not cover [-2, 5)");
    }

    #[test]
    fn gaussian_has_mean_zero_and_unit_variance() {
        let mut rng = SplitMix64::new(11);
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|_| rng.gaussian()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
    }

    #[test]
    fn gaussian_consumes_two_draws() {
        let (mut a, mut b) = (SplitMix64::new(5), SplitMix64::new(5));
        a.gaussian();
        b.next_u64();
        b.next_u64();
        assert_eq!(a, b);
    }
}
