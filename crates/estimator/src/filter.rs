//! Second-order Butterworth low-passes on vectors of samples: the coefficients of the
//! `biquad` crate's `Coefficients::from_params(Type::LowPass, ..)` (the audio-EQ cookbook's,
//! operation for operation), computed once and shared by the channels of a bank, each channel a
//! transposed direct form II (the crate's `DirectForm2Transposed::run`, step for step, with
//! the five coefficients stored once per bank instead of once per channel).
//!
//! The coefficients are computed here rather than by the crate because the crate takes its
//! sine and cosine from `num-traits`, which is the host's C library wherever some other crate
//! turns on `num-traits/std` and `libm` on the MCU: the two gave different bits, and the
//! estimator on the board then drifted from the SIL's. Here both are `bctt_math`'s.

/// The Butterworth quality factor, 1 / sqrt(2).
const Q_BUTTERWORTH: f32 = core::f32::consts::FRAC_1_SQRT_2;

/// Samples of the impulse response [`LowPass::noise_gain`] sums.
const NOISE_GAIN_SAMPLES: usize = 2048;

/// `N` identical low-passes, one per channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LowPass<const N: usize> {
    /// `b0, b1, b2, a1, a2`, normalized (`a0 = 1`).
    c: [f32; 5],
    s1: [f32; N],
    s2: [f32; N],
}

impl<const N: usize> LowPass<N> {
    /// Cutoff `cutoff_hz` at a sample rate of `rate_hz`, each channel started at `start` (no
    /// transient at the first sample). `None` when the cutoff is not below the Nyquist rate.
    pub fn new(rate_hz: f32, cutoff_hz: f32, start: [f32; N]) -> Option<Self> {
        let normalized = cutoff_hz / (rate_hz / 2.0);
        if !(0.0..1.0).contains(&normalized) {
            return None;
        }
        let (s, c) = bctt_math::sincos(core::f32::consts::PI * normalized);
        let alpha = s / (2.0 * Q_BUTTERWORTH);
        let div = 1.0 / (1.0 + alpha);
        let b0 = (1.0 - c) / 2.0;
        let mut lp = Self {
            c: [
                b0 * div,
                (1.0 - c) * div,
                b0 * div,
                -2.0 * c * div,
                (1.0 - alpha) * div,
            ],
            s1: [0.0; N],
            s2: [0.0; N],
        };
        lp.settle(start);
        Some(lp)
    }

    /// The root of the sum of the squared impulse response: white noise of standard deviation
    /// `sigma` per sample leaves the filter with `sigma` times this. Summed over
    /// [`NOISE_GAIN_SAMPLES`] samples from a channel at rest; the tail left out is below f32
    /// resolution for cutoffs above 1/1000 of the rate.
    pub fn noise_gain(&self) -> f32 {
        let mut lp = Self {
            s1: [0.0; N],
            s2: [0.0; N],
            ..*self
        };
        let mut sum = 0.0f32;
        for n in 0..NOISE_GAIN_SAMPLES {
            let h = lp.run([if n == 0 { 1.0 } else { 0.0 }; N]).first().copied();
            let h = h.unwrap_or(0.0);
            sum += h * h;
        }
        bctt_math::sqrt(sum)
    }

    /// Put every channel in the steady state of a constant input `x`.
    pub fn settle(&mut self, x: [f32; N]) {
        // A unit-DC-gain filter driven long enough by a constant settles on it; 64 samples
        // leave an error below f32 resolution for cutoffs above 1/20 of the rate.
        for _ in 0..64 {
            self.run(x);
        }
    }

    /// Move channel `i` as if its input had always been `delta` higher: its output and its
    /// state shift by the steady response to the constant `delta`.
    pub fn shift(&mut self, i: usize, delta: f32) {
        let [b0, _, b2, _, a2] = self.c;
        if let (Some(s1), Some(s2)) = (self.s1.get_mut(i), self.s2.get_mut(i)) {
            *s1 += (1.0 - b0) * delta;
            *s2 += (b2 - a2) * delta;
        }
    }

    /// Filter one sample per channel.
    pub fn run(&mut self, x: [f32; N]) -> [f32; N] {
        let [b0, b1, b2, a1, a2] = self.c;
        core::array::from_fn(|i| {
            let out = self.s1[i] + b0 * x[i];
            self.s1[i] = self.s2[i] + b1 * x[i] - a1 * out;
            self.s2[i] = b2 * x[i] - a2 * out;
            out
        })
    }
}
