//! `pipesnake analyze`: the paper's static force analysis (Section 6, eqs. 9–14) and the
//! anti-slip geometry, as numbers a designer can check before building. Defaults are the
//! paper's robot (Table 2) in a VU 200 pipe.

use anyhow::Result;
use clap::{Args, Subcommand};
use pipesnake_control::forces::{analyze, ForceInput};
use pipesnake_control::geometry::AntiSlip;
use pipesnake_control::robot::RobotParams;

/// What to analyse.
#[derive(Subcommand)]
pub enum Analyze {
    /// Friction of the anti-slip modules against the weight (eq. 13) and the wheels' lift (eq. 14).
    Force(ForceArgs),
    /// Fold angle Ψ and module length L_min of the anti-slip zigzag in a pipe.
    Geometry(GeometryArgs),
}

/// The pipe and robot dimensions both analyses share.
#[derive(Args, Clone)]
pub struct Dimensions {
    /// Pipe inner diameter D, m.
    #[arg(long, default_value_t = 0.203)]
    pub diameter_m: f64,
    /// Press margin beyond bare contact, m.
    #[arg(long, default_value_t = 0.003)]
    pub press_margin_m: f64,
    /// Link length l, m.
    #[arg(long, default_value_t = 0.088)]
    pub link_length_m: f64,
    /// Wheel radius r, m.
    #[arg(long, default_value_t = 0.0375)]
    pub wheel_radius_m: f64,
    /// Wheel rim offset b, m.
    #[arg(long, default_value_t = 0.0)]
    pub rim_offset_m: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `analyze force` arguments.
#[derive(Args)]
pub struct ForceArgs {
    /// Number of modules m.
    #[arg(long, default_value_t = 5)]
    pub modules: usize,
    /// Modules in anti-slip mode m'.
    #[arg(long = "anti-slip", default_value_t = 2)]
    pub anti_slip: usize,
    /// Joint torque, N·m.
    #[arg(long, default_value_t = 7.30)]
    pub joint_torque_nm: f64,
    /// Wheel torque, N·m.
    #[arg(long, default_value_t = 7.30)]
    pub wheel_torque_nm: f64,
    /// Static friction coefficient μ (urethane on PVC: 0.6–1.0, not published).
    #[arg(long, default_value_t = 0.8)]
    pub mu: f64,
    /// Total mass M_m, kg.
    #[arg(long, default_value_t = 8.99)]
    pub mass_kg: f64,
    /// Pitch angle θ of the zigzag links, rad (default: Ψ for the pipe below).
    #[arg(long)]
    pub theta_rad: Option<f64>,
    /// Pipe and robot dimensions.
    #[command(flatten)]
    pub dims: Dimensions,
}

/// `analyze geometry` arguments.
#[derive(Args)]
pub struct GeometryArgs {
    /// Pipe and robot dimensions.
    #[command(flatten)]
    pub dims: Dimensions,
}

fn robot(d: &Dimensions) -> RobotParams {
    RobotParams {
        link_length_m: d.link_length_m,
        wheel_radius_m: d.wheel_radius_m,
        wheel_rim_offset_m: d.rim_offset_m,
        ..Default::default()
    }
}

/// Runs the analysis and prints it.
pub fn run(a: &Analyze) -> Result<()> {
    match a {
        Analyze::Geometry(g) => {
            let s = AntiSlip::new(&robot(&g.dims), g.dims.diameter_m, g.dims.press_margin_m)?;
            if g.dims.json {
                println!(
                    "{}",
                    serde_json::json!({
                        "effective_diameter_m": s.effective_diameter_m,
                        "psi_contact_rad": s.psi_contact_rad,
                        "psi_rad": s.psi_rad,
                        "l_min_m": s.l_min_m,
                        "l_contact_m": s.l_contact_m,
                        "contact_offset_m": s.contact_offset_m,
                    })
                );
            } else {
                println!(
                    "pipe D = {:.1} mm (effective {:.1} mm), l = {:.1} mm, r = {:.1} mm",
                    g.dims.diameter_m * 1e3,
                    s.effective_diameter_m * 1e3,
                    g.dims.link_length_m * 1e3,
                    g.dims.wheel_radius_m * 1e3
                );
                println!(
                    "Ψ at contact      {:.4} rad ({:.2}°), L = {:.1} mm",
                    s.psi_contact_rad,
                    s.psi_contact_rad.to_degrees(),
                    s.l_contact_m * 1e3
                );
                println!(
                    "Ψ commanded       {:.4} rad ({:.2}°) with a {:.1} mm press margin",
                    s.psi_rad,
                    s.psi_rad.to_degrees(),
                    s.press_margin_m * 1e3
                );
                println!("L_min             {:.1} mm", s.l_min_m * 1e3);
                println!(
                    "contact line      {:.1} mm from the pipe axis",
                    s.contact_offset_m * 1e3
                );
            }
        }
        Analyze::Force(f) => {
            let theta = match f.theta_rad {
                Some(t) => t,
                None => {
                    AntiSlip::new(&robot(&f.dims), f.dims.diameter_m, f.dims.press_margin_m)?
                        .psi_rad
                }
            };
            let input = ForceInput {
                modules: f.modules,
                anti_slip_modules: f.anti_slip,
                joint_torque_nm: f.joint_torque_nm,
                wheel_torque_nm: f.wheel_torque_nm,
                friction_coefficient: f.mu,
                mass_kg: f.mass_kg,
                link_length_m: f.dims.link_length_m,
                wheel_radius_m: f.dims.wheel_radius_m,
                theta_rad: theta,
            };
            let r = analyze(&input)?;
            if f.dims.json {
                println!(
                    "{}",
                    serde_json::json!({
                        "modules": f.modules,
                        "anti_slip_modules": f.anti_slip,
                        "theta_rad": theta,
                        "normal_forces_n": r.normal_forces_n,
                        "friction_force_n": r.friction_force_n,
                        "weight_n": r.weight_n,
                        "wheel_force_n": r.wheel_force_n,
                        "no_slip": r.no_slip,
                        "virtual_work_friction_force_n": r.virtual_work_friction_force_n,
                        "virtual_work_no_slip": r.virtual_work_no_slip,
                        "can_lift": r.can_lift,
                    })
                );
            } else {
                let yes = |b: bool| if b { "holds" } else { "FAILS" };
                println!(
                    "m = {}, m' = {} in anti-slip mode, θ = {:.4} rad, μ = {}",
                    f.modules, f.anti_slip, theta, f.mu
                );
                println!(
                    "Σ f_i     = {:8.2} N   (eq. 13: friction of the anti-slip modules)",
                    r.friction_force_n
                );
                println!(
                    "M_m g     = {:8.2} N   (eq. 11: {} kg)",
                    r.weight_n, f.mass_kg
                );
                println!("F_wheel   = {:8.2} N   (eq. 14)", r.wheel_force_n);
                println!("eq. (13) Σ f_i ≥ M_m g: {}", yes(r.no_slip));
                println!(
                    "Σ f_i     = {:8.2} N   (the same with the joints' virtual work: twice eq. 10's normal forces) {}",
                    r.virtual_work_friction_force_n,
                    yes(r.virtual_work_no_slip)
                );
                println!("eq. (14) F_wheel ≥ M_m g: {}", yes(r.can_lift));
            }
        }
    }
    Ok(())
}
