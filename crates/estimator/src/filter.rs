//! Second-order Butterworth low-passes on vectors of samples, from the `biquad` crate
//! (transposed direct form II, coefficients computed once).

use biquad::{Biquad, Coefficients, DirectForm2Transposed, ToHertz, Type, Q_BUTTERWORTH_F32};

/// `N` identical low-passes, one per channel.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LowPass<const N: usize> {
    ch: [DirectForm2Transposed<f32>; N],
}

impl<const N: usize> LowPass<N> {
    /// Cutoff `cutoff_hz` at a sample rate of `rate_hz`, each channel started at `start` (no
    /// transient at the first sample). `None` when the cutoff is not below the Nyquist rate.
    pub fn new(rate_hz: f32, cutoff_hz: f32, start: [f32; N]) -> Option<Self> {
        let c = Coefficients::<f32>::from_params(
            Type::LowPass,
            rate_hz.hz(),
            cutoff_hz.hz(),
            Q_BUTTERWORTH_F32,
        )
        .ok()?;
        let mut lp = Self {
            ch: [DirectForm2Transposed::<f32>::new(c); N],
        };
        lp.settle(start);
        Some(lp)
    }

    /// Put every channel in the steady state of a constant input `x`.
    pub fn settle(&mut self, x: [f32; N]) {
        // A unit-DC-gain filter driven long enough by a constant settles on it; 64 samples
        // leave an error below f32 resolution for cutoffs above 1/20 of the rate.
        for _ in 0..64 {
            self.run(x);
        }
    }

    /// Filter one sample per channel.
    pub fn run(&mut self, x: [f32; N]) -> [f32; N] {
        core::array::from_fn(|i| self.ch[i].run(x[i]))
    }
}
