//! The gain conditions of Theorem 1 (below (129)) and the largest `alpha` they allow.
//!
//! Theorem 1 concludes `V' <= -alpha V + C` (130) when every condition below holds for some
//! `alpha > 0`; [`certificate`] returns the largest such `alpha`, or names the conditions that
//! leave none.
//!
//! What the certificate does **not** cover: the proof treats the intermediate errors
//! `u_1e .. u_4e` (61), (86), (98) as bounded disturbances whatever their size, so saturation,
//! actuator lag and slew never enter it; it is a continuous-time argument (the controller runs
//! at 1 kHz against a 1000 1/s propeller compensator); and the bound `C / alpha` of (132) is
//! never computed, so "uniformly ultimately bounded" may mean errors of metres. The paper's own
//! gains satisfy every condition (`alpha = 0.5`) and are nonetheless unstable at hover on the
//! consistent plant, growth about +37 1/s (the angle loop is made faster than the rate,
//! propeller and motor loops that drive it). Use the certificate to reject gains, never to
//! accept them.

use crate::config::Gains;
use bctt_math::MinMax;

/// Number of conditions checked.
pub const CONDITIONS: usize = 23;

/// One condition of Theorem 1, with the largest `alpha` it allows.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Condition {
    /// The condition as printed, e.g. `"P11 >= (1 + alpha)/2"`.
    pub text: &'static str,
    /// The largest `alpha` for which it holds (it holds for no positive `alpha` when this is
    /// zero or below).
    pub alpha_max: f32,
}

/// Every condition and the largest `alpha` all of them allow.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Certificate {
    /// The conditions, in the order printed below (129).
    pub conditions: [Condition; CONDITIONS],
    /// `min` of the conditions' `alpha_max`; the certificate holds when it is positive.
    pub alpha: f32,
}

impl Certificate {
    /// True when some `alpha > 0` satisfies every condition.
    pub fn holds(&self) -> bool {
        self.alpha > 0.0
    }

    /// The conditions that allow no positive `alpha`.
    pub fn failing(&self) -> impl Iterator<Item = &Condition> {
        self.conditions.iter().filter(|c| c.alpha_max <= 0.0)
    }

    /// The condition that limits `alpha` (the first of the smallest).
    pub fn limiting(&self) -> &Condition {
        let mut best = &self.conditions[0];
        for c in &self.conditions[1..] {
            if c.alpha_max < best.alpha_max {
                best = c;
            }
        }
        best
    }
}

fn min(v: &[f32]) -> f32 {
    v.iter().copied().fold(f32::INFINITY, f32::min)
}

/// The conditions below (129) for `g`, each solved for `alpha`.
pub fn certificate(g: &Gains) -> Certificate {
    let [b2, b3, b4, b5] = g.beta;
    let [e1, e2, e3, e4, e5] = g.filter_tc;
    let c = |text, alpha_max| Condition { text, alpha_max };
    let conditions = [
        c("P11 >= (1 + alpha)/2", 2.0 * min(&g.p11) - 1.0),
        c("P12 >= alpha/2", 2.0 * min(&g.p12)),
        c("P2 >= (beta2 + alpha + 1)/2", 2.0 * min(&g.p2) - b2 - 1.0),
        c("P3 >= (beta3 + alpha)/2", 2.0 * min(&g.p3) - b3),
        c("P4 >= (beta4 + alpha)/2", 2.0 * min(&g.p4) - b4),
        c("P5 >= (beta5 + alpha)/2", 2.0 * min(&g.p5) - b5),
        c("1/epsilon1 >= 1 + alpha/2", 2.0 * (1.0 / e1 - 1.0)),
        c(
            "1/epsilon3 >= 1 + (beta3 + alpha)/2",
            2.0 * (1.0 / e3 - 1.0) - b3,
        ),
        c("1/epsilon2 >= (1 + beta2 + alpha)/2", 2.0 / e2 - 1.0 - b2),
        c("1/epsilon4 >= (1 + beta4 + alpha)/2", 2.0 / e4 - 1.0 - b4),
        c("1/epsilon5 >= (1 + beta5 + alpha)/2", 2.0 / e5 - 1.0 - b5),
        c("gamma11/kappaL1 >= alpha", g.gamma_l[0] / g.kappa_l[0]),
        c("gamma21/kappaL2 >= alpha", g.gamma_l[1] / g.kappa_l[1]),
        c("gamma31/kappaL3 >= alpha", g.gamma_l[2] / g.kappa_l[2]),
        c("gamma41/kappaL4 >= alpha", g.gamma_l[3] / g.kappa_l[3]),
        c("gamma51/kappaL5 >= alpha", g.gamma_l[4] / g.kappa_l[4]),
        c(
            "gamma12/(2 kappa_rho1) >= alpha",
            g.gamma_rho[0] / (2.0 * g.kappa_rho[0]),
        ),
        c(
            "gamma32/(2 kappa_rho3) >= alpha",
            g.gamma_rho[1] / (2.0 * g.kappa_rho[1]),
        ),
        c(
            "gamma42/(2 kappa_rho4) >= alpha",
            g.gamma_rho[2] / (2.0 * g.kappa_rho[2]),
        ),
        // The conditions the proof also needs but prints only implicitly: every gain of (67),
        // (78), (104), (111) and the tanh width positive (they enter (115)-(129) as divisors
        // or as the sign of the sliding dynamics).
        c(
            "K11, K12 > 0",
            if min(&g.k11).fmin(min(&g.k12)) > 0.0 {
                f32::INFINITY
            } else {
                0.0
            },
        ),
        c("K2 > 0", if min(&g.k2) > 0.0 { f32::INFINITY } else { 0.0 }),
        c(
            "K4, K5 > 0",
            if min(&g.k4).fmin(min(&g.k5)) > 0.0 {
                f32::INFINITY
            } else {
                0.0
            },
        ),
        c(
            "epsilon > 0",
            if g.tanh_width > 0.0 {
                f32::INFINITY
            } else {
                0.0
            },
        ),
    ];
    let alpha = conditions
        .iter()
        .map(|c| c.alpha_max)
        .fold(f32::INFINITY, f32::min);
    Certificate { conditions, alpha }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_gains_get_alpha_one_half_from_the_rho_laws() {
        let c = certificate(&Gains::paper());
        // gamma_i2 / (2 kappa_rho,i) = 2 / 4 = 0.5 is the smallest; P4 = 1 allows 1.
        assert!((c.alpha - 0.5).abs() < 1e-6, "{}", c.alpha);
        assert!(c.holds());
        assert!(c.limiting().text.starts_with("gamma12"));
        let p4 = c
            .conditions
            .iter()
            .find(|x| x.text.starts_with("P4"))
            .unwrap();
        assert!((p4.alpha_max - 1.0).abs() < 1e-6);
    }

    #[test]
    fn a_slow_position_filter_fails_by_name() {
        let mut g = Gains::paper();
        g.filter_tc[0] = 2.0; // 1/epsilon1 = 0.5 < 1
        g.p11 = [0.4; 3]; // 2 * 0.4 - 1 < 0
        let c = certificate(&g);
        assert!(!c.holds());
        let failing: Vec<&str> = c.failing().map(|x| x.text).collect();
        assert!(
            failing.contains(&"1/epsilon1 >= 1 + alpha/2"),
            "{failing:?}"
        );
        assert!(failing.contains(&"P11 >= (1 + alpha)/2"), "{failing:?}");
    }
}
