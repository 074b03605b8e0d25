//! PX4's parameters, by PX4's names and in PX4's units (deg, deg/s, Hz, normalized thrust), with
//! PX4's defaults (v1.13-v1.15, `*_params.c` / `*_params.yaml` beside each module).

use core::fmt;

/// PX4's `CONSTANTS_ONE_G`, m/s^2: the gravity its position control assumes.
pub const G: f32 = 9.806_65;

/// The peer's parameters, each field the PX4 parameter of the same name in lower case.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[allow(missing_docs)]
pub struct Px4Params {
    // mc_pos_control: position P (1/s), velocity PID in acceleration units
    // ((m/s^2)/(m/s), (m/s^2)/m, (m/s^2)/(m/s^2)).
    pub mpc_xy_p: f32,
    pub mpc_z_p: f32,
    pub mpc_xy_vel_p_acc: f32,
    pub mpc_xy_vel_i_acc: f32,
    pub mpc_xy_vel_d_acc: f32,
    pub mpc_z_vel_p_acc: f32,
    pub mpc_z_vel_i_acc: f32,
    pub mpc_z_vel_d_acc: f32,
    /// m/s.
    pub mpc_xy_vel_max: f32,
    /// m/s.
    pub mpc_z_vel_max_up: f32,
    /// m/s.
    pub mpc_z_vel_max_dn: f32,
    /// deg.
    pub mpc_tiltmax_air: f32,
    /// Normalized collective thrust, 0..1.
    pub mpc_thr_min: f32,
    pub mpc_thr_max: f32,
    /// The collective thrust that hovers, 0..1; `None`: this vehicle's own (what PX4's hover
    /// thrust estimator, `MPC_USE_HTE`, converges to), from the nominal model.
    pub mpc_thr_hover: Option<f32>,
    pub mpc_thr_xy_marg: f32,
    /// Hz: the low-pass on the velocity derivative of the D term.
    pub mpc_veld_lp: f32,
    // mc_att_control: 1/s.
    pub mc_roll_p: f32,
    pub mc_pitch_p: f32,
    pub mc_yaw_p: f32,
    pub mc_yaw_weight: f32,
    /// deg/s.
    pub mc_rollrate_max: f32,
    pub mc_pitchrate_max: f32,
    pub mc_yawrate_max: f32,
    // mc_rate_control: normalized torque per rad/s (P), per rad (I), per rad/s^2 (D).
    pub mc_rollrate_p: f32,
    pub mc_rollrate_i: f32,
    pub mc_rollrate_d: f32,
    pub mc_rollrate_k: f32,
    pub mc_rollrate_ff: f32,
    pub mc_rr_int_lim: f32,
    pub mc_pitchrate_p: f32,
    pub mc_pitchrate_i: f32,
    pub mc_pitchrate_d: f32,
    pub mc_pitchrate_k: f32,
    pub mc_pitchrate_ff: f32,
    pub mc_pr_int_lim: f32,
    pub mc_yawrate_p: f32,
    pub mc_yawrate_i: f32,
    pub mc_yawrate_d: f32,
    pub mc_yawrate_k: f32,
    pub mc_yawrate_ff: f32,
    pub mc_yr_int_lim: f32,
    /// Hz: the gyro's low-pass (sensors, `vehicle_angular_velocity`).
    pub imu_gyro_cutoff: f32,
    /// Hz: the angular acceleration's low-pass (the rate loop's D).
    pub imu_dgyro_cutoff: f32,
    /// Thrust model: thrust = f u^2 + (1 - f) u of the actuator output u.
    pub thr_mdl_fac: f32,
}

impl Px4Params {
    /// PX4's defaults, hover thrust this vehicle's own.
    pub const fn px4_default() -> Self {
        Self {
            mpc_xy_p: 0.95,
            mpc_z_p: 1.0,
            mpc_xy_vel_p_acc: 1.8,
            mpc_xy_vel_i_acc: 0.4,
            mpc_xy_vel_d_acc: 0.2,
            mpc_z_vel_p_acc: 4.0,
            mpc_z_vel_i_acc: 2.0,
            mpc_z_vel_d_acc: 0.0,
            mpc_xy_vel_max: 12.0,
            mpc_z_vel_max_up: 3.0,
            mpc_z_vel_max_dn: 1.5,
            mpc_tiltmax_air: 45.0,
            mpc_thr_min: 0.12,
            mpc_thr_max: 1.0,
            mpc_thr_hover: None,
            mpc_thr_xy_marg: 0.3,
            mpc_veld_lp: 5.0,
            mc_roll_p: 6.5,
            mc_pitch_p: 6.5,
            mc_yaw_p: 2.8,
            mc_yaw_weight: 0.4,
            mc_rollrate_max: 220.0,
            mc_pitchrate_max: 220.0,
            mc_yawrate_max: 200.0,
            mc_rollrate_p: 0.15,
            mc_rollrate_i: 0.2,
            mc_rollrate_d: 0.003,
            mc_rollrate_k: 1.0,
            mc_rollrate_ff: 0.0,
            mc_rr_int_lim: 0.3,
            mc_pitchrate_p: 0.15,
            mc_pitchrate_i: 0.2,
            mc_pitchrate_d: 0.003,
            mc_pitchrate_k: 1.0,
            mc_pitchrate_ff: 0.0,
            mc_pr_int_lim: 0.3,
            mc_yawrate_p: 0.2,
            mc_yawrate_i: 0.1,
            mc_yawrate_d: 0.0,
            mc_yawrate_k: 1.0,
            mc_yawrate_ff: 0.0,
            mc_yr_int_lim: 0.3,
            imu_gyro_cutoff: 40.0,
            imu_dgyro_cutoff: 30.0,
            thr_mdl_fac: 0.0,
        }
    }

    /// The set `firmware-sim px4-tune` finds for the consistent vehicle (`docs/PX4_TUNING.md`):
    /// PX4's defaults but for the thrust model, the rate, attitude and horizontal velocity
    /// gains. What a board flies the peer with; the harness checks it is still what the
    /// procedure finds.
    pub const fn tuned_consistent() -> Self {
        let mut p = Self::px4_default();
        p.mpc_xy_p = 1.2;
        p.mpc_xy_vel_p_acc = 4.0;
        p.mpc_xy_vel_i_acc = 0.888_888_96;
        p.mpc_xy_vel_d_acc = 0.4;
        p.mc_roll_p = 3.0;
        p.mc_pitch_p = 3.0;
        p.mc_yaw_p = 1.5;
        p.mc_rollrate_p = 0.099_750_616;
        p.mc_rollrate_i = 0.133_000_82;
        p.mc_rollrate_d = 0.009_975_063;
        p.mc_rollrate_k = 4.01;
        p.mc_pitchrate_p = 0.099_750_616;
        p.mc_pitchrate_i = 0.133_000_82;
        p.mc_pitchrate_d = 0.009_975_063;
        p.mc_pitchrate_k = 4.01;
        p.mc_yawrate_d = 0.01;
        p.mc_yawrate_k = 5.0;
        p.thr_mdl_fac = 1.0;
        p
    }

    /// Set the parameter PX4 calls `name` (case as PX4 writes it, upper) to `value`, in PX4's
    /// units. Unknown names and values outside PX4's own range are refused and nothing changes.
    pub fn set(&mut self, name: &str, value: f32) -> Result<(), ParamError> {
        let Some(p) = PARAMS.iter().find(|p| p.name == name) else {
            return Err(ParamError::Unknown);
        };
        if !(value.is_finite() && value >= p.min && value <= p.max) {
            return Err(ParamError::OutOfRange {
                min: p.min,
                max: p.max,
            });
        }
        match p.field {
            Some(f) => *f(self) = value,
            None => self.mpc_thr_hover = Some(value),
        }
        Ok(())
    }

    /// The value of the parameter PX4 calls `name`; `None` for an unknown name and for
    /// `MPC_THR_HOVER` left to the vehicle.
    pub fn get(&self, name: &str) -> Option<f32> {
        let p = PARAMS.iter().find(|p| p.name == name)?;
        match p.field {
            Some(f) => {
                let mut copy = *self;
                Some(*f(&mut copy))
            }
            None => self.mpc_thr_hover,
        }
    }

    /// Every parameter's name, in PX4's spelling.
    pub fn names() -> impl Iterator<Item = &'static str> {
        PARAMS.iter().map(|p| p.name)
    }
}

impl Default for Px4Params {
    fn default() -> Self {
        Self::px4_default()
    }
}

/// Why a parameter was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ParamError {
    /// No PX4 parameter of the peer has that name.
    Unknown,
    /// Not finite, or outside PX4's range for the parameter.
    OutOfRange {
        /// Lowest value PX4 accepts.
        min: f32,
        /// Highest value PX4 accepts.
        max: f32,
    },
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Unknown => write!(f, "not a parameter of the PX4 cascade"),
            Self::OutOfRange { min, max } => write!(f, "not a finite value in [{min}, {max}]"),
        }
    }
}

type Field = fn(&mut Px4Params) -> &mut f32;

struct Param {
    name: &'static str,
    /// `None` for `MPC_THR_HOVER`, the one optional field.
    field: Option<Field>,
    min: f32,
    max: f32,
}

const fn p(name: &'static str, field: Field, min: f32, max: f32) -> Param {
    Param {
        name,
        field: Some(field),
        min,
        max,
    }
}

/// PX4's names with their ranges (the `min` / `max` of PX4's parameter metadata; open-ended
/// ranges bounded at a value no airframe flies past).
const PARAMS: [Param; 45] = [
    p("MPC_XY_P", |s| &mut s.mpc_xy_p, 0.0, 2.0),
    p("MPC_Z_P", |s| &mut s.mpc_z_p, 0.0, 1.5),
    p("MPC_XY_VEL_P_ACC", |s| &mut s.mpc_xy_vel_p_acc, 1.2, 5.0),
    p("MPC_XY_VEL_I_ACC", |s| &mut s.mpc_xy_vel_i_acc, 0.0, 60.0),
    p("MPC_XY_VEL_D_ACC", |s| &mut s.mpc_xy_vel_d_acc, 0.1, 2.0),
    p("MPC_Z_VEL_P_ACC", |s| &mut s.mpc_z_vel_p_acc, 2.0, 15.0),
    p("MPC_Z_VEL_I_ACC", |s| &mut s.mpc_z_vel_i_acc, 0.2, 3.0),
    p("MPC_Z_VEL_D_ACC", |s| &mut s.mpc_z_vel_d_acc, 0.0, 2.0),
    p("MPC_XY_VEL_MAX", |s| &mut s.mpc_xy_vel_max, 0.0, 20.0),
    p("MPC_Z_VEL_MAX_UP", |s| &mut s.mpc_z_vel_max_up, 0.5, 8.0),
    p("MPC_Z_VEL_MAX_DN", |s| &mut s.mpc_z_vel_max_dn, 0.5, 4.0),
    p("MPC_TILTMAX_AIR", |s| &mut s.mpc_tiltmax_air, 20.0, 89.0),
    p("MPC_THR_MIN", |s| &mut s.mpc_thr_min, 0.05, 1.0),
    p("MPC_THR_MAX", |s| &mut s.mpc_thr_max, 0.0, 1.0),
    Param {
        name: "MPC_THR_HOVER",
        field: None,
        min: 0.1,
        max: 0.8,
    },
    p("MPC_THR_XY_MARG", |s| &mut s.mpc_thr_xy_marg, 0.0, 0.5),
    p("MPC_VELD_LP", |s| &mut s.mpc_veld_lp, 0.0, 10.0),
    p("MC_ROLL_P", |s| &mut s.mc_roll_p, 0.0, 12.0),
    p("MC_PITCH_P", |s| &mut s.mc_pitch_p, 0.0, 12.0),
    p("MC_YAW_P", |s| &mut s.mc_yaw_p, 0.0, 5.0),
    p("MC_YAW_WEIGHT", |s| &mut s.mc_yaw_weight, 0.0, 1.0),
    p("MC_ROLLRATE_MAX", |s| &mut s.mc_rollrate_max, 0.0, 1800.0),
    p("MC_PITCHRATE_MAX", |s| &mut s.mc_pitchrate_max, 0.0, 1800.0),
    p("MC_YAWRATE_MAX", |s| &mut s.mc_yawrate_max, 0.0, 1800.0),
    p("MC_ROLLRATE_P", |s| &mut s.mc_rollrate_p, 0.01, 0.5),
    p("MC_ROLLRATE_I", |s| &mut s.mc_rollrate_i, 0.0, 10.0),
    p("MC_ROLLRATE_D", |s| &mut s.mc_rollrate_d, 0.0, 0.01),
    p("MC_ROLLRATE_K", |s| &mut s.mc_rollrate_k, 0.01, 5.0),
    p("MC_ROLLRATE_FF", |s| &mut s.mc_rollrate_ff, 0.0, 10.0),
    p("MC_RR_INT_LIM", |s| &mut s.mc_rr_int_lim, 0.0, 1.0),
    p("MC_PITCHRATE_P", |s| &mut s.mc_pitchrate_p, 0.01, 0.6),
    p("MC_PITCHRATE_I", |s| &mut s.mc_pitchrate_i, 0.0, 10.0),
    p("MC_PITCHRATE_D", |s| &mut s.mc_pitchrate_d, 0.0, 0.01),
    p("MC_PITCHRATE_K", |s| &mut s.mc_pitchrate_k, 0.01, 5.0),
    p("MC_PITCHRATE_FF", |s| &mut s.mc_pitchrate_ff, 0.0, 10.0),
    p("MC_PR_INT_LIM", |s| &mut s.mc_pr_int_lim, 0.0, 1.0),
    p("MC_YAWRATE_P", |s| &mut s.mc_yawrate_p, 0.0, 0.6),
    p("MC_YAWRATE_I", |s| &mut s.mc_yawrate_i, 0.0, 10.0),
    p("MC_YAWRATE_D", |s| &mut s.mc_yawrate_d, 0.0, 0.01),
    p("MC_YAWRATE_K", |s| &mut s.mc_yawrate_k, 0.0, 5.0),
    p("MC_YAWRATE_FF", |s| &mut s.mc_yawrate_ff, 0.0, 10.0),
    p("MC_YR_INT_LIM", |s| &mut s.mc_yr_int_lim, 0.0, 1.0),
    p("IMU_GYRO_CUTOFF", |s| &mut s.imu_gyro_cutoff, 0.0, 1000.0),
    p("IMU_DGYRO_CUTOFF", |s| &mut s.imu_dgyro_cutoff, 0.0, 1000.0),
    p("THR_MDL_FAC", |s| &mut s.thr_mdl_fac, 0.0, 1.0),
];

#[cfg(test)]
mod tests {
    use super::*;

    /// Every name is PX4's upper-case spelling and appears once, and each reaches a field of
    /// its own: setting one parameter to a value no other holds changes that one alone.
    #[test]
    fn every_name_is_unique_and_reaches_its_own_field() {
        let names: [&str; 45] = core::array::from_fn(|i| PARAMS[i].name);
        for (i, a) in names.iter().enumerate() {
            assert_eq!(a.to_ascii_uppercase(), *a);
            assert!(!names[i + 1..].contains(a), "{a} twice");
        }
        for p in &PARAMS {
            let mut s = Px4Params::px4_default();
            let v = p.min + 0.37 * (p.max - p.min);
            s.set(p.name, v).unwrap();
            assert_eq!(s.get(p.name), Some(v), "{}", p.name);
            let changed = Px4Params::names()
                .filter(|n| s.get(n) != Px4Params::px4_default().get(n))
                .count();
            assert_eq!(changed, 1, "{}", p.name);
        }
    }

    /// A misspelt name and a value out of PX4's range are refused; nothing changes.
    #[test]
    fn unknown_names_and_bad_values_are_refused() {
        let mut s = Px4Params::px4_default();
        assert_eq!(s.set("MPC_XY_PP", 1.0), Err(ParamError::Unknown));
        assert_eq!(s.set("mpc_xy_p", 1.0), Err(ParamError::Unknown));
        assert!(matches!(
            s.set("MPC_XY_P", f32::NAN),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            s.set("MC_ROLL_P", 13.0),
            Err(ParamError::OutOfRange { .. })
        ));
        assert_eq!(s, Px4Params::px4_default());
    }
}
