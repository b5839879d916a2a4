//! Static force analysis of Section 6 (eqs. 9–14): can the modules in anti-slip mode hold the
//! robot in a vertical pipe (friction), and can the wheels lift it?
//!
//! Table 1 of the paper came through misaligned; its meaning (`paper/NOTES.md`): f_i static
//! friction at unit i, τ_i,joint joint torque, τ_i,wheel wheel torque, M_m total mass, g gravity,
//! l link length, N_i normal force, θ the pitch angle of the zigzag links. As in Section 7.1 the
//! analysis counts only the m' modules in anti-slip mode (the friction of normal-mode modules is
//! taken as zero), so the sums run over their 2m' + 1 units.

use crate::error::{positive, Error};
use crate::STANDARD_GRAVITY_M_S2;

/// Inputs of the analysis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceInput {
    /// Total number of modules m (eq. 11 counts 2m + 1 units).
    pub modules: usize,
    /// Modules in anti-slip mode m'.
    pub anti_slip_modules: usize,
    /// Torque of each pitch joint, N·m.
    pub joint_torque_nm: f64,
    /// Torque of each wheel, N·m.
    pub wheel_torque_nm: f64,
    /// Coefficient of static friction μ.
    pub friction_coefficient: f64,
    /// Total mass M_m, kg.
    pub mass_kg: f64,
    /// Link length l, m.
    pub link_length_m: f64,
    /// Wheel radius r, m.
    pub wheel_radius_m: f64,
    /// Pitch angle θ of the zigzag links, rad.
    pub theta_rad: f64,
}

/// Results of the analysis.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceReport {
    /// N_i of eqs. (9)/(10) for units 1..2m'+1, N.
    pub normal_forces_n: Vec<f64>,
    /// Σ f_i with f_i = μ|N_i|/2 (eqs. 12, 13), N.
    pub friction_force_n: f64,
    /// M_m g, N.
    pub weight_n: f64,
    /// F_wheel = Σ τ_i,wheel / r over the anti-slip units (eq. 14), N.
    pub wheel_force_n: f64,
    /// Eq. (13) holds: Σ f_i ≥ M_m g.
    pub no_slip: bool,
    /// Σ f_i as eq. (12) takes it (μ/2 of each normal force) with the normal forces the same
    /// joint torques make by virtual work, N: turning the fold θ by dθ turns each joint i =
    /// 2..2m' by 2 dθ and moves every wheel l cos θ dθ into the wall (neighbouring axles are 2l
    /// apart), so Σ N = 2(2m' − 1) τ / (l cos θ), twice eq. (10)'s Σ|N_i|. The physics plant's
    /// wall forces are these (`crates/physics/tests/hold.rs`).
    pub virtual_work_friction_force_n: f64,
    /// The same bound with [`ForceReport::virtual_work_friction_force_n`].
    pub virtual_work_no_slip: bool,
    /// Eq. (14) holds: F_wheel ≥ M_m g.
    pub can_lift: bool,
}

/// Normal forces of eq. (9) (m' = 1) or eq. (10) (m' ≥ 2), with every joint at torque τ.
pub fn normal_forces_n(
    anti_slip_modules: usize,
    tau_nm: f64,
    link_length_m: f64,
    theta_rad: f64,
) -> Vec<f64> {
    let mp = anti_slip_modules;
    let c = 4.0 * link_length_m * theta_rad.cos();
    let units = 2 * mp + 1;
    // τ_i for i = 1..=2m'+1 (1-based; τ_1 and τ_2m'+1 do not appear).
    let tau = |_i: usize| tau_nm;
    (1..=units)
        .map(|i| {
            if mp == 1 {
                match i {
                    1 => -tau(2) / c,
                    2 => 2.0 * tau(2) / c,
                    _ => -tau(2) / c,
                }
            } else if i == 1 {
                -tau(2) / c
            } else if i == 2 {
                (2.0 * tau(2) + tau(3)) / c
            } else if i < 2 * mp {
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                sign * (tau(i - 1) + 2.0 * tau(i) + tau(i + 1)) / c
            } else if i == 2 * mp {
                (tau(i - 1) + 2.0 * tau(i)) / c
            } else {
                -tau(i - 1) / c
            }
        })
        .collect()
}

/// Runs eqs. (9)–(14).
pub fn analyze(input: &ForceInput) -> Result<ForceReport, Error> {
    if input.modules < 1 {
        return Err(Error::param("modules", input.modules as f64, "at least 1"));
    }
    if input.anti_slip_modules < 1 || input.anti_slip_modules > input.modules {
        return Err(Error::param(
            "anti_slip",
            input.anti_slip_modules as f64,
            format!(
                "an integer in 1..={} (the number of modules)",
                input.modules
            ),
        ));
    }
    positive("joint_torque_nm", input.joint_torque_nm)?;
    positive("wheel_torque_nm", input.wheel_torque_nm)?;
    positive("mu", input.friction_coefficient)?;
    positive("mass_kg", input.mass_kg)?;
    positive("link_length_m", input.link_length_m)?;
    positive("wheel_radius_m", input.wheel_radius_m)?;
    if !(input.theta_rad.is_finite() && input.theta_rad.abs() < std::f64::consts::FRAC_PI_2) {
        return Err(Error::param(
            "theta_rad",
            input.theta_rad,
            "an angle with |θ| < π/2",
        ));
    }
    let normal_forces_n = normal_forces_n(
        input.anti_slip_modules,
        input.joint_torque_nm,
        input.link_length_m,
        input.theta_rad,
    );
    let friction_force_n: f64 = normal_forces_n
        .iter()
        .map(|n| input.friction_coefficient * n.abs() / 2.0)
        .sum();
    let weight_n = input.mass_kg * STANDARD_GRAVITY_M_S2;
    let joints = (2 * input.anti_slip_modules - 1) as f64;
    let virtual_work_friction_force_n = input.friction_coefficient / 2.0
        * (2.0 * joints * input.joint_torque_nm)
        / (input.link_length_m * input.theta_rad.cos());
    let wheel_force_n =
        (2 * input.anti_slip_modules + 1) as f64 * input.wheel_torque_nm / input.wheel_radius_m;
    Ok(ForceReport {
        normal_forces_n,
        friction_force_n,
        weight_n,
        wheel_force_n,
        no_slip: friction_force_n >= weight_n,
        virtual_work_friction_force_n,
        virtual_work_no_slip: virtual_work_friction_force_n >= weight_n,
        can_lift: wheel_force_n >= weight_n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn paper(mp: usize) -> ForceInput {
        ForceInput {
            modules: 5,
            anti_slip_modules: mp,
            joint_torque_nm: 7.30,
            wheel_torque_nm: 7.30,
            friction_coefficient: 0.8,
            mass_kg: 8.99,
            link_length_m: 0.088,
            wheel_radius_m: 0.0375,
            theta_rad: 0.8,
        }
    }

    #[test]
    fn paper_figures_for_m5_m2() {
        let r = analyze(&paper(2)).unwrap();
        assert!(
            (r.wheel_force_n - 973.33).abs() < 0.05,
            "{}",
            r.wheel_force_n
        );
        assert!((r.weight_n - 88.17).abs() < 0.05, "{}", r.weight_n);
        assert!(r.can_lift);
    }

    #[test]
    fn eq10_sums_to_the_closed_form_of_eq13() {
        for mp in 1..=6 {
            let i = paper(mp);
            let r = analyze(&ForceInput { modules: 6, ..i }).unwrap();
            let closed = i.friction_coefficient / 2.0 * (2 * mp - 1) as f64 * i.joint_torque_nm
                / (i.link_length_m * i.theta_rad.cos());
            assert_relative_eq!(r.friction_force_n, closed, max_relative = 1e-12);
            // Forces alternate in sign along the chain (walls on alternate sides) and balance.
            assert_relative_eq!(
                r.normal_forces_n.iter().sum::<f64>().abs(),
                0.0,
                epsilon = 1e-9
            );
        }
    }

    #[test]
    fn the_virtual_work_of_a_v_is_twice_eq9() {
        // One module braced: a V of two struts 2l long at θ to the axis, its middle joint at
        // 2θ pushing with τ. Its width across the pipe is w = 2l sin θ; by virtual work the
        // middle wheel bears τ d(2θ)/dw and each end half of it. Differentiated numerically here,
        // not by the formula under test.
        let i = paper(1);
        let (l, th, tau) = (i.link_length_m, i.theta_rad, i.joint_torque_nm);
        let h = 1e-6;
        let w = |t: f64| 2.0 * l * t.sin();
        let n_mid = tau * (2.0 * h) / (w(th + h) - w(th - h)) * 2.0;
        let total = 2.0 * n_mid;
        let r = analyze(&i).unwrap();
        assert_relative_eq!(
            r.virtual_work_friction_force_n,
            i.friction_coefficient / 2.0 * total,
            max_relative = 1e-6
        );
        let eq9: f64 = r.normal_forces_n.iter().map(|n| n.abs()).sum();
        assert_relative_eq!(total, 2.0 * eq9, max_relative = 1e-6);
        // And for m' modules it stays twice eq. (10)'s Σ|N_i|.
        for mp in 2..=5 {
            let r = analyze(&paper(mp)).unwrap();
            let eq10: f64 = r.normal_forces_n.iter().map(|n| n.abs()).sum();
            assert_relative_eq!(
                r.virtual_work_friction_force_n,
                2.0 * i.friction_coefficient / 2.0 * eq10,
                max_relative = 1e-12
            );
        }
    }

    #[test]
    fn too_little_friction_is_reported() {
        let r = analyze(&ForceInput {
            friction_coefficient: 0.05,
            anti_slip_modules: 1,
            ..paper(1)
        })
        .unwrap();
        assert!(!r.no_slip);
        assert!(analyze(&ForceInput {
            anti_slip_modules: 6,
            ..paper(1)
        })
        .unwrap_err()
        .to_string()
        .contains("anti_slip"));
    }
}
