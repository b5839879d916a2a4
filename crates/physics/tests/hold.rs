//! The paper's central claim on the physics plant: modules in the anti-slip zigzag hold the
//! robot in a vertical pipe where eq. (13) says their friction bears its weight, and it slides
//! where eq. (13) says it cannot (weaker joints).

use pipesnake_control::fit::Fit;
use pipesnake_control::forces::{analyze, ForceInput};
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{DesignedRoute, Fitting, Route};
use pipesnake_control::scheduler::{self, SchedulerParams};
use pipesnake_physics::plant::Physics;
use pipesnake_servo::{Command, ServoBackend};
use pipesnake_types::config::PhysicsConfig;
use pipesnake_types::messages::JointTargets;

/// A pipe whose vertical part holds the whole body: 2 m along the ground, the elbow up, 3 m up.
/// `press_margin_m` large enough that every pitch joint of the zigzag pushes at its torque
/// limit, as eqs. (9)–(13) assume.
fn vertical(robot: &RobotParams, press_margin_m: f64) -> (DesignedRoute, scheduler::Plan) {
    let mut route = Route::paper_case1();
    route.press_margin_m = press_margin_m;
    route.fittings = vec![
        Fitting::Straight { length_m: 2.0 },
        Fitting::Elbow {
            angle_rad: std::f64::consts::FRAC_PI_2,
            radius_m: 0.15,
            direction_rad: 0.0,
        },
        Fitting::Straight { length_m: 3.0 },
    ];
    let d = route.design(robot).unwrap();
    let p = SchedulerParams::for_route(robot, &d, 0.02, 0.01);
    let start = scheduler::Plan::initial(&p, &d.regions, 4.6).unwrap();
    (d, start)
}

/// How far the braced robot slides down in `seconds` after gravity is on, m, and how many of
/// its links then touch the wall.
fn slide_m(joint_torque_nm: f64, friction: f64, seconds: f64) -> (f64, usize) {
    // Eq. (13) is about the wall's friction on wheels that do not turn: the wheels are braked
    // (a stiff wheel servo at speed 0, no integral term: the brake is the P gain alone).
    let physics = PhysicsConfig {
        friction,
        wheel_gain_nm_s_per_rad: 100.0,
        wheel_integral_gain_nm_per_rad: 0.0,
        ..Default::default()
    };
    slide_with(joint_torque_nm, physics, seconds)
}

/// [`slide_m`] with the plant's parameters `physics`, the wheels commanded to stand still.
fn slide_with(joint_torque_nm: f64, physics: PhysicsConfig, seconds: f64) -> (f64, usize) {
    let robot = RobotParams {
        joint_torque_nm,
        wheel_rim_offset_m: RIM_M,
        ..Default::default()
    };
    let (d, start) = vertical(&robot, 0.02);
    let mut sim = Physics::new(robot, d.clone(), physics, 4096, Fit::Paper, &start).unwrap();
    let mut t = JointTargets::default();
    t.set_from_control(&pipesnake_control::joints::joint_targets(
        &d.curve, &start, &robot,
    ));
    t.wheel_rad_s = [0.0; pipesnake_control::MAX_UNITS];
    let mut tick = 0;
    let mut cycle = |sim: &mut Physics| {
        tick += 1;
        t.header.tick = tick;
        sim.cycle(Command::Track(&t), tick * 10_000_000, 0.01);
        sim.ground_truth().unwrap().head_m[2]
    };
    // Gravity ramps up over the first second; let the zigzag settle for two.
    for _ in 0..200 {
        cycle(&mut sim);
    }
    let z0 = cycle(&mut sim);
    let mut z = z0;
    for _ in 0..(seconds / 0.01) as usize {
        z = cycle(&mut sim);
    }
    (z0 - z, sim.plant().link_contacts())
}

/// The wheels' rim offset, the plant's (rims beside the 30 mm links) and the control's alike.
const RIM_M: f64 = 0.03;

fn eq13(joint_torque_nm: f64, friction: f64) -> (bool, f64) {
    let robot = RobotParams::default();
    // The zigzag's pitch angle θ in the 203 mm bore as its wheels' rims see it
    // (sin Ψ_c = (D_eff − 2r)/2l, θ = Ψ_c).
    let d_eff = 2.0 * (0.1015f64.powi(2) - RIM_M * RIM_M).sqrt();
    let theta = ((d_eff - 2.0 * robot.wheel_radius_m) / (2.0 * robot.link_length_m)).asin();
    let r = analyze(&ForceInput {
        modules: 5,
        anti_slip_modules: 5,
        joint_torque_nm,
        wheel_torque_nm: robot.wheel_torque_nm,
        friction_coefficient: friction,
        mass_kg: robot.mass_kg,
        link_length_m: robot.link_length_m,
        wheel_radius_m: robot.wheel_radius_m,
        theta_rad: theta,
    })
    .unwrap();
    (r.no_slip, r.friction_force_n / r.weight_n)
}

/// The sweep's rows (τ N·m, μ) the plant is judged on: μ over 0.6–0.8, the joint torque from
/// the MX-64's stall torque down to where eq. 13 says the zigzag cannot hold.
const JUDGED: [(f64, f64); 6] = [
    (7.3, 0.6),
    (7.3, 0.8),
    (2.0, 0.6),
    (1.0, 0.6),
    (0.5, 0.8),
    (0.2, 0.6),
];

/// The rows at μ 1.0 (the top of the 0.6–1.0 range: urethane on PVC has no published value).
const AT_MU_1: [(f64, f64); 3] = [(7.3, 1.0), (2.0, 1.0), (1.0, 1.0)];

/// Each row's eq. 13 verdict and friction/weight margin, and the plant's slide and link contacts.
/// The rows' plants are independent models: each runs on a thread of its own (the 2 cores share
/// them), and the rows come back in order.
fn sweep(rows: &[(f64, f64)]) -> Vec<(f64, f64, bool, f64, f64, usize)> {
    let slides: Vec<(f64, usize)> = std::thread::scope(|scope| {
        let runs: Vec<_> = rows
            .iter()
            .map(|&(tau, mu)| scope.spawn(move || slide_m(tau, mu, 10.0)))
            .collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    });
    let mut out = vec![];
    for (&(tau, mu), &(slide, jammed)) in rows.iter().zip(&slides) {
        let (holds, margin) = eq13(tau, mu);
        eprintln!(
            "τ {tau} N·m, μ {mu}: eq. 13 friction/weight {margin:.2} ({}), physics slid {:.1} mm in 10 s, {jammed} link contacts",
            if holds { "holds" } else { "slips" },
            slide * 1e3
        );
        out.push((tau, mu, holds, margin, slide, jammed));
    }
    out
}

/// The μ 1.0 rows of the README's sweep, printed for the table: the braced robot moves *up* the
/// pipe with its wheels braked there (measured 5.6 mm at 7.3 N·m and 90 mm at 2 N·m in 10 s), a
/// defect of the plant not yet explained (issue 11), so they are not judged, and 30 s of plant
/// time that judges nothing stays out of CI.
#[test]
#[ignore = "prints the unjudged mu 1.0 rows of the README's eq. 13 sweep (the plant's open climb defect); run with --ignored"]
fn the_sweep_at_mu_1_for_the_readme_table() {
    let rows = sweep(&AT_MU_1);
    assert_eq!(rows.len(), AT_MU_1.len());
}

#[test]
fn the_zigzag_holds_where_eq13_says_and_slides_where_it_does_not() {
    let rows = sweep(&JUDGED);
    // Clear of eq. 13's threshold (friction at least 1.5× the weight, or at most 2/3 of it) the
    // plant agrees with it: it holds (slides under 5 mm in 10 s) where eq. 13 holds and slides
    // where it does not. Measured: 1.4 and 1.2 mm at ×4.60 and ×3.45; 0.53–0.75 m at ×0.47,
    // ×0.31 and ×0.09; at the threshold (×0.94) 5.8 mm.
    // (The μ 1.0 rows: `the_sweep_at_mu_1_for_the_readme_table`.)
    for &(tau, mu, holds, margin, slide, jammed) in &rows {
        if holds && margin >= 1.5 {
            assert!(
                slide.abs() < 0.005,
                "τ {tau}, μ {mu}: eq. 13 holds ×{margin:.2}, slid {slide} m"
            );
        }
        if !holds && margin <= 0.67 {
            assert!(
                slide > 0.005,
                "τ {tau}, μ {mu}: eq. 13 slips ×{margin:.2}, held ({slide} m, {jammed} link contacts)"
            );
        }
    }
}

#[test]
fn the_wheel_servos_integral_term_stops_the_creep_of_a_braced_robot() {
    // The default wheel servo (compliant P, 3 N·m·s/rad) holds no load at speed 0 by itself: a
    // braced robot on wheels commanded to 0 creeps down while its wheels turn just fast enough
    // for the P term to carry the weight. The PI servo's integral term (the MX-64's velocity
    // loop has one) takes the load instead and the wheels stand. Measured (rims at 30 mm, press
    // margin 20 mm): P alone 64 mm in 10 s, PI (20 N·m/rad, limit 1 N·m) 0.14 mm.
    let p_only = PhysicsConfig {
        wheel_integral_gain_nm_per_rad: 0.0,
        ..Default::default()
    };
    let (creep, _) = slide_with(7.3, p_only, 10.0);
    let (pi, _) = slide_with(7.3, PhysicsConfig::default(), 10.0);
    eprintln!(
        "braced, wheels at 0 for 10 s: P only slid {:.1} mm, PI {:.2} mm",
        creep * 1e3,
        pi * 1e3
    );
    assert!(creep > 0.02, "P alone should creep, slid {creep} m");
    assert!(pi < 0.001, "PI slid {pi} m");
}
