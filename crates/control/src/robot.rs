//! The robot's dimensions and limits, with the paper's robot (Table 2) as the default, validated
//! once so that the per-tick code can trust them.

use crate::error::{non_negative, positive, Error};
use crate::{MAX_MODULES, STANDARD_GRAVITY_M_S2};
use serde::{Deserialize, Serialize};

/// Mechanical parameters of the articulated wheeled robot (Section 2, Table 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotParams {
    /// Number of modules m (n = 2m + 1 units). Table 2: 5.
    pub modules: usize,
    /// Link length l, m. Table 2: 0.088.
    pub link_length_m: f64,
    /// Wheel radius r, m. Table 2: 0.0375.
    pub wheel_radius_m: f64,
    /// Lateral offset b of a wheel's rim edge from the body's mid-plane, m. A wide wheel touches a
    /// round pipe at its rim edge first; 0 treats the wheel as a disc in the mid-plane.
    /// Not published: a parameter.
    pub wheel_rim_offset_m: f64,
    /// Total mass M_m (robot and cable), kg. Table 2: 8.99.
    pub mass_kg: f64,
    /// Joint (servo) torque available, N·m. Table 2: 7.30 (MX-64 stall torque at 14.8 V).
    pub joint_torque_nm: f64,
    /// Wheel torque available, N·m (MX-64: 7.30).
    pub wheel_torque_nm: f64,
    /// Symmetric limit of every yaw joint, rad.
    pub yaw_limit_rad: f64,
    /// Symmetric limit of every pitch joint, rad.
    pub pitch_limit_rad: f64,
    /// Limit of the commanded wheel speed, rad/s (MX-64: 78 rpm no-load at 14.8 V ≈ 8.17 rad/s).
    pub wheel_speed_limit_rad_s: f64,
}

impl Default for RobotParams {
    fn default() -> Self {
        RobotParams {
            modules: 5,
            link_length_m: 0.088,
            wheel_radius_m: 0.0375,
            wheel_rim_offset_m: 0.0,
            mass_kg: 8.99,
            joint_torque_nm: 7.30,
            wheel_torque_nm: 7.30,
            yaw_limit_rad: 150f64.to_radians(),
            pitch_limit_rad: 150f64.to_radians(),
            wheel_speed_limit_rad_s: 78.0 * std::f64::consts::TAU / 60.0,
        }
    }
}

impl RobotParams {
    /// Number of units n = 2m + 1.
    pub fn units(&self) -> usize {
        2 * self.modules + 1
    }

    /// Module length in normal mode, 4l.
    pub fn module_length_normal_m(&self) -> f64 {
        4.0 * self.link_length_m
    }

    /// Weight M_m g, N.
    pub fn weight_n(&self) -> f64 {
        self.mass_kg * STANDARD_GRAVITY_M_S2
    }

    /// Checks every field; the error names the field (prefixed by `prefix`, e.g. `robot`).
    pub fn validate(&self, prefix: &str) -> Result<(), Error> {
        let f = |name: &str| format!("{prefix}.{name}");
        if self.modules < 1 || self.modules > MAX_MODULES {
            return Err(Error::param(
                f("modules"),
                self.modules as f64,
                format!("an integer in 1..={MAX_MODULES}"),
            ));
        }
        positive(&f("link_length_m"), self.link_length_m)?;
        positive(&f("wheel_radius_m"), self.wheel_radius_m)?;
        non_negative(&f("wheel_rim_offset_m"), self.wheel_rim_offset_m)?;
        positive(&f("mass_kg"), self.mass_kg)?;
        positive(&f("joint_torque_nm"), self.joint_torque_nm)?;
        positive(&f("wheel_torque_nm"), self.wheel_torque_nm)?;
        for (name, v) in [
            ("yaw_limit_rad", self.yaw_limit_rad),
            ("pitch_limit_rad", self.pitch_limit_rad),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= std::f64::consts::PI) {
                return Err(Error::param(f(name), v, "a finite angle in (0, π]"));
            }
        }
        positive(&f("wheel_speed_limit_rad_s"), self.wheel_speed_limit_rad_s)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table2_defaults_validate() {
        let r = RobotParams::default();
        r.validate("robot").unwrap();
        assert_eq!(r.units(), 11);
        assert!((r.module_length_normal_m() - 0.352).abs() < 1e-12);
    }

    #[test]
    fn bad_field_is_named() {
        let r = RobotParams {
            link_length_m: -1.0,
            ..Default::default()
        };
        let e = r.validate("robot").unwrap_err();
        assert!(e.to_string().contains("robot.link_length_m"), "{e}");
        let r = RobotParams {
            modules: 0,
            ..Default::default()
        };
        assert!(r
            .validate("robot")
            .unwrap_err()
            .to_string()
            .contains("robot.modules"));
    }
}
