//! PX4's filters as its sources write them: the first-order `BlockLowPass` behind
//! `BlockDerivative` (the velocity derivative of `mc_pos_control`, `MPC_VELD_LP`) and the
//! second-order Butterworth `math::LowPassFilter2p` (the gyro, `IMU_GYRO_CUTOFF`, and its
//! derivative, `IMU_DGYRO_CUTOFF`). PX4 differentiates the measurement numerically and filters
//! the difference; the peer does the same, so that it is the cascade users fly.

/// `BlockLowPass`: `y += a (x - y)` with `a = b / (1 + b)`, `b = 2 pi f_c dt` (a backward-Euler
/// first-order low-pass). A cut-off of zero passes the input through.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LowPass1 {
    a: f32,
    y: Option<f32>,
}

impl LowPass1 {
    pub(crate) fn new(cutoff_hz: f32, dt: f32) -> Self {
        let a = if cutoff_hz > 0.0 {
            let b = 2.0 * core::f32::consts::PI * cutoff_hz * dt;
            b / (1.0 + b)
        } else {
            1.0
        };
        Self { a, y: None }
    }

    pub(crate) fn update(&mut self, x: f32) -> f32 {
        let y = match self.y {
            Some(y) => y + self.a * (x - y),
            None => x,
        };
        self.y = Some(y);
        y
    }
}

/// `BlockDerivative`: the difference quotient of successive inputs through a [`LowPass1`];
/// zero on the first input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Derivative {
    last: Option<f32>,
    inv_dt: f32,
    lp: LowPass1,
}

impl Derivative {
    pub(crate) fn new(cutoff_hz: f32, dt: f32) -> Self {
        Self {
            last: None,
            inv_dt: 1.0 / dt,
            lp: LowPass1::new(cutoff_hz, dt),
        }
    }

    pub(crate) fn update(&mut self, x: f32) -> f32 {
        let d = match self.last {
            Some(last) => self.lp.update((x - last) * self.inv_dt),
            None => 0.0,
        };
        self.last = Some(x);
        d
    }
}

/// `math::LowPassFilter2p`: a second-order Butterworth low-pass by the bilinear transform
/// (direct form II). A cut-off of zero, or at or above half the sample rate, passes the input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LowPass2 {
    b0: f32,
    a1: f32,
    a2: f32,
    d1: f32,
    d2: f32,
    primed: bool,
    pass: bool,
}

impl LowPass2 {
    pub(crate) fn new(cutoff_hz: f32, dt: f32) -> Self {
        let sample_hz = 1.0 / dt;
        let mut f = Self {
            b0: 1.0,
            a1: 0.0,
            a2: 0.0,
            d1: 0.0,
            d2: 0.0,
            primed: false,
            pass: true,
        };
        if cutoff_hz > 0.0 && cutoff_hz < 0.5 * sample_hz {
            let ohm = bctt_math::tan(core::f32::consts::PI * cutoff_hz / sample_hz);
            let cos_q = core::f32::consts::FRAC_1_SQRT_2;
            let c = 1.0 + 2.0 * cos_q * ohm + ohm * ohm;
            f.b0 = ohm * ohm / c;
            f.a1 = 2.0 * (ohm * ohm - 1.0) / c;
            f.a2 = (1.0 - 2.0 * cos_q * ohm + ohm * ohm) / c;
            f.pass = false;
        }
        f
    }

    /// The filter at rest at `x` (PX4's `reset`): the first sample fills the delays.
    fn reset(&mut self, x: f32) {
        // DC gain (b0 + b1 + b2) / (1 + a1 + a2) = 1, so the delay at rest is x / (4 b0).
        let d = x / (4.0 * self.b0);
        self.d1 = d;
        self.d2 = d;
        self.primed = true;
    }

    pub(crate) fn update(&mut self, x: f32) -> f32 {
        if self.pass {
            return x;
        }
        if !self.primed {
            self.reset(x);
        }
        let d0 = x - self.d1 * self.a1 - self.d2 * self.a2;
        let y = self.b0 * (d0 + 2.0 * self.d1 + self.d2);
        self.d2 = self.d1;
        self.d1 = d0;
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::DT;

    /// The first-order filter's step response is `1 - (1 - a)^n` (its discrete law), and at
    /// 5 Hz and 1 kHz `a = 0.0305`: 63 % after 32 samples (tau = 1 / (2 pi 5) = 31.8 ms).
    #[test]
    fn first_order_step_follows_its_law() {
        let mut f = LowPass1::new(5.0, DT);
        assert_eq!(f.update(0.0), 0.0);
        let b = 2.0 * core::f32::consts::PI * 5.0 * DT;
        let a = b / (1.0 + b);
        let mut y = 0.0;
        for n in 1..=32 {
            y = f.update(1.0);
            let law = 1.0 - libm::powf(1.0 - a, n as f32);
            assert!((y - law).abs() < 1e-5, "{n}: {y} {law}");
        }
        assert!((y - 0.63).abs() < 0.01, "{y}");
    }

    /// The derivative of a ramp of slope 3 settles at 3 (filtered), and starts at zero.
    #[test]
    fn derivative_of_a_ramp_is_its_slope() {
        let mut d = Derivative::new(5.0, DT);
        assert_eq!(d.update(0.0), 0.0);
        let mut y = 0.0;
        for n in 1..2000 {
            y = d.update(3.0 * n as f32 * DT);
        }
        // 2 s is 63 time constants: the filter has settled to the f32 rounding of the
        // difference quotient (3e-3 / 1e-3 with inputs near 6: 1e-3 relative).
        assert!((y - 3.0).abs() < 3e-3, "{y}");
    }

    /// The Butterworth at its cut-off: a sine at 40 Hz sampled at 1 kHz comes out at
    /// 1/sqrt(2) of its amplitude (-3 dB, the bilinear transform's prewarped point); DC passes
    /// with unit gain from the first sample.
    #[test]
    fn butterworth_is_minus_3_db_at_cutoff_and_unity_at_dc() {
        let mut f = LowPass2::new(40.0, DT);
        for _ in 0..10 {
            assert!((f.update(2.5) - 2.5).abs() < 1e-5);
        }
        let mut f = LowPass2::new(40.0, DT);
        let mut peak = 0.0f32;
        for n in 0..4000 {
            let y = f.update(bctt_math::sin(
                2.0 * core::f32::consts::PI * 40.0 * n as f32 * DT,
            ));
            if n > 2000 {
                peak = peak.max(y.abs());
            }
        }
        // Sampled at 25 points a period the peak is read within 1 - cos(pi/25) = 0.8 %.
        assert!(
            (peak - core::f32::consts::FRAC_1_SQRT_2).abs() < 0.01,
            "{peak}"
        );
    }
}
