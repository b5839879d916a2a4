//! Anti-slip geometry: how far the zigzag of a module must fold (Ψ, eq. 5) and how short the
//! module then is (L_min) so that its end wheels press one wall and its middle wheel the opposite
//! one. The paper leaves L_min to be "determined from the dimensions of the robot and pipe"; this
//! module derives it (see `reference/hardware.md`).
//!
//! A folded module is two straight link pairs (2l each) meeting at the middle pitch joint. Wheel
//! centres sit on the pitch-joint axes, so the end wheels' axles lie on a line at r from one wall
//! and the middle wheel's axle at r from the other when
//!
//! ```text
//!   2l · sin Ψ_c = D_eff − 2r,      L_min = 4l · cos Ψ
//! ```
//!
//! where D_eff = 2·sqrt((D/2)² − b²) is the diameter seen by a wheel whose rim edge sits at a
//! lateral offset b (a wide wheel touches a round pipe with its rim edge first). The command
//! presses `press_margin_m` further than bare contact: sin Ψ = (D_eff + δ − 2r) / 2l.

use crate::error::{non_negative, positive, Error};
use crate::robot::RobotParams;

/// Where the wheels meet the pipe, relative to the target curve (what the on-curve fit walks):
/// the wheels' contact line — their axles' line at bare contact with the wall on the −e_y side —
/// lies `offset_m` from the curve along −e_y (0 in wall mode, where the curve is that line;
/// D_eff/2 − r in centre mode) and `axle_radius_m` from the pipe's centre axis whichever line the
/// curve is (D_eff/2 − r, [`AntiSlip::contact_offset_m`]). The second is what an axle moved
/// beside the line, round the wall, needs (the fit's F7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// The contact line's offset from the curve along −e_y, m.
    pub offset_m: f64,
    /// The contact line's distance from the pipe's centre axis, m.
    pub axle_radius_m: f64,
}

/// The anti-slip shape for one pipe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntiSlip {
    /// Effective inner diameter D_eff, m.
    pub effective_diameter_m: f64,
    /// Fold angle at bare contact Ψ_c, rad.
    pub psi_contact_rad: f64,
    /// Commanded fold angle Ψ (with the press margin), rad.
    pub psi_rad: f64,
    /// Commanded module length in anti-slip mode, L_min = 4l cos Ψ, m.
    pub l_min_m: f64,
    /// Module length at bare contact, 4l cos Ψ_c, m.
    pub l_contact_m: f64,
    /// Distance from the pipe's centre axis to the line of the end wheels' axles (the contact
    /// line the target curve follows in wall mode), D_eff/2 − r, m.
    pub contact_offset_m: f64,
    /// The press margin δ, m.
    pub press_margin_m: f64,
}

impl AntiSlip {
    /// Derives Ψ and L_min for `inner_diameter_m` and `press_margin_m`; a pipe the robot cannot
    /// brace in is an [`Error::CannotBrace`].
    pub fn new(
        robot: &RobotParams,
        inner_diameter_m: f64,
        press_margin_m: f64,
    ) -> Result<Self, Error> {
        positive("pipe.inner_diameter_m", inner_diameter_m)?;
        non_negative("pipe.press_margin_m", press_margin_m)?;
        let l = robot.link_length_m;
        let r = robot.wheel_radius_m;
        let b = robot.wheel_rim_offset_m;
        let half = inner_diameter_m / 2.0;
        if b >= half {
            return Err(Error::CannotBrace {
                effective_diameter_m: 0.0,
                reason: format!(
                    "the wheel rim offset {:.1} mm is not smaller than the pipe radius {:.1} mm",
                    b * 1e3,
                    half * 1e3
                ),
            });
        }
        let d_eff = 2.0 * (half * half - b * b).sqrt();
        let gap = d_eff - 2.0 * r;
        if gap <= 0.0 {
            return Err(Error::CannotBrace {
                effective_diameter_m: d_eff,
                reason: format!(
                    "the wheels (diameter {:.1} mm) do not fit in the pipe",
                    2e3 * r
                ),
            });
        }
        let reach = 2.0 * l;
        if gap + press_margin_m >= reach {
            return Err(Error::CannotBrace {
                effective_diameter_m: d_eff,
                reason: format!(
                    "a module can span at most 2l = {:.1} mm across, but wall-to-wall between wheel \
                     axles is {:.1} mm plus a press margin of {:.1} mm: the pipe is too wide",
                    reach * 1e3,
                    gap * 1e3,
                    press_margin_m * 1e3
                ),
            });
        }
        let psi_contact_rad = (gap / reach).asin();
        let psi_rad = ((gap + press_margin_m) / reach).asin();
        Ok(AntiSlip {
            effective_diameter_m: d_eff,
            psi_contact_rad,
            psi_rad,
            l_min_m: 4.0 * l * psi_rad.cos(),
            l_contact_m: 4.0 * l * psi_contact_rad.cos(),
            contact_offset_m: d_eff / 2.0 - r,
            press_margin_m,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn vu200_matches_reference_figure() {
        // reference/hardware.md: L_min ≈ 242 mm for D = 203 mm, l = 88 mm, r = 37.5 mm.
        let g = AntiSlip::new(&RobotParams::default(), 0.203, 0.0).unwrap();
        assert_relative_eq!(
            g.psi_contact_rad.sin(),
            (0.203 - 0.075) / 0.176,
            epsilon = 1e-12
        );
        assert!((g.l_min_m - 0.242).abs() < 0.001, "{}", g.l_min_m);
        assert_relative_eq!(g.contact_offset_m, 0.064, epsilon = 1e-12);
    }

    #[test]
    fn press_margin_folds_further() {
        let a = AntiSlip::new(&RobotParams::default(), 0.203, 0.0).unwrap();
        let b = AntiSlip::new(&RobotParams::default(), 0.203, 0.004).unwrap();
        assert!(b.psi_rad > a.psi_rad && b.l_min_m < a.l_min_m);
        assert_relative_eq!(b.l_contact_m, a.l_min_m, epsilon = 1e-12);
    }

    #[test]
    fn rim_offset_shrinks_the_pipe() {
        let robot = RobotParams {
            wheel_rim_offset_m: 0.03,
            ..Default::default()
        };
        let g = AntiSlip::new(&robot, 0.203, 0.0).unwrap();
        assert_relative_eq!(
            g.effective_diameter_m,
            2.0 * (0.1015f64.powi(2) - 0.03f64.powi(2)).sqrt()
        );
    }

    #[test]
    fn pipes_it_cannot_brace_in_are_errors() {
        let r = RobotParams::default();
        let wide = AntiSlip::new(&r, 0.30, 0.0).unwrap_err();
        assert!(wide.to_string().contains("too wide"), "{wide}");
        let narrow = AntiSlip::new(&r, 0.07, 0.0).unwrap_err();
        assert!(narrow.to_string().contains("do not fit"), "{narrow}");
        assert!(AntiSlip::new(&r, -1.0, 0.0)
            .unwrap_err()
            .to_string()
            .contains("pipe.inner_diameter_m"));
    }
}
