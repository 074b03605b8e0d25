//! The seeded random numbers of the harness: every batch flight, fault and mismatch draws from
//! its own stream, so a result depends on the seed alone, never on the thread count.
//!
//! The generator is xoshiro256++ (`rand_xoshiro`), the distributions those of `rand_distr`
//! (the Ziggurat normal, the exponential); both are the rand project's own, well tested and
//! no_std-capable. A stream is seeded through `SeedableRng::seed_from_u64`, the expansion
//! rand recommends for 64-bit seeds, twice: once from the batch seed, once from that
//! generator's first word combined with the stream number, so that every (seed, stream) pair
//! starts from a well-mixed state.

use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Exp, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

/// One stream of random numbers.
#[derive(Clone, Debug)]
pub struct Rng(Xoshiro256PlusPlus);

impl Rng {
    /// Stream `stream` of `seed` (flight `i` of a batch is stream `i`; the fault models use
    /// streams of their own).
    pub fn for_flight(seed: u64, stream: u64) -> Self {
        let mut root = Xoshiro256PlusPlus::seed_from_u64(seed);
        let first: u64 = root.random();
        Self(Xoshiro256PlusPlus::seed_from_u64(first ^ stream))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.random()
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        self.0.random()
    }

    /// Uniform in [lo, hi) (`lo` itself when the interval is empty).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform among `0..n` (n > 0), without modulo bias.
    pub fn index(&mut self, n: usize) -> usize {
        self.0.random_range(0..n.max(1))
    }

    /// A standard normal draw.
    pub fn gauss(&mut self) -> f64 {
        StandardNormal.sample(&mut self.0)
    }

    /// An exponential draw of mean `mean` (> 0).
    pub fn exponential(&mut self, mean: f64) -> f64 {
        Exp::new(1.0 / mean).map_or(0.0, |d| d.sample(&mut self.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_repeat_and_differ() {
        let a: Vec<u64> = (0..4).map(|_| Rng::for_flight(1, 7).next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]), "same seed, same stream");
        let mut x = Rng::for_flight(1, 7);
        let mut y = Rng::for_flight(1, 8);
        let mut z = Rng::for_flight(2, 7);
        let (x, y, z) = (x.next_u64(), y.next_u64(), z.next_u64());
        assert!(x != y && x != z && y != z);
    }

    #[test]
    fn moments_are_those_of_the_distributions() {
        // 100 000 draws: the standard error of a mean is 1/sqrt(n) of the deviation, 0.3 %;
        // the tolerances are five of them.
        let mut r = Rng::for_flight(3, 0);
        let n = 100_000;
        let g: Vec<f64> = (0..n).map(|_| r.gauss()).collect();
        let mean = g.iter().sum::<f64>() / n as f64;
        let var = g.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.016 && (var - 1.0).abs() < 0.03,
            "{mean} {var}"
        );
        let e = (0..n).map(|_| r.exponential(10.0)).sum::<f64>() / n as f64;
        assert!((e - 10.0).abs() < 0.16, "{e}");
        let u: Vec<f64> = (0..n).map(|_| r.range(-2.0, 3.0)).collect();
        assert!(u.iter().all(|x| (-2.0..3.0).contains(x)));
        let mu = u.iter().sum::<f64>() / n as f64;
        assert!((mu - 0.5).abs() < 0.023, "{mu}");
        assert!((0..1000).all(|_| r.index(4) < 4));
    }
}
