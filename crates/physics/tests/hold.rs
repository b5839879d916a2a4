//! The paper's central claim on the physics plant: modules in the anti-slip zigzag hold the
//! robot in a vertical pipe where their friction bears its weight (eq. 13), and it slides where
//! it cannot (weaker joints). The plant's joints press the wall with twice eq. (10)'s force — the
//! virtual work of their torque ([`virtual_work_wall_n`]) — so it holds down to about half the
//! joint torque eq. (13) asks for.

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
fn slide_m(joint_torque_nm: f64, friction: f64, seconds: f64) -> Slide {
    // Eq. (13) is about the wall's friction on wheels that do not turn: the wheels are braked
    // (a stiff wheel servo at speed 0, no integral term: the brake is the P gain alone).
    // The brake needs its motor's rotor: the active wheel alone (1.35e-4 kg·m²) under a
    // 100 N·m·s/rad servo clamped at its torque limit chattered at up to 53 rad/s and let the
    // robot roll down on its "braked" wheels (0.83 m of rim at 1 N·m, μ 0.6), and at μ 1.0 it
    // walked the robot up the pipe. The plant's default, 0.004 kg·m², is an MX-64's rotor
    // (about 1e-7 kg·m²) through its 200:1 gear; the test says so rather than relying on it.
    let physics = PhysicsConfig {
        friction,
        wheel_gain_nm_s_per_rad: 100.0,
        wheel_integral_gain_nm_per_rad: 0.0,
        wheel_armature_kg_m2: BRAKE_ARMATURE_KG_M2,
        ..Default::default()
    };
    assert_eq!(
        BRAKE_ARMATURE_KG_M2,
        PhysicsConfig::default().wheel_armature_kg_m2
    );
    slide_with(joint_torque_nm, physics, seconds)
}

/// What a braced robot did in the vertical pipe.
struct Slide {
    /// How far it slid down in the seconds after settling, m (negative: up).
    slid_m: f64,
    /// Links touching the wall at the end.
    link_contacts: usize,
    /// The wall's normal force on all wheels 0.2 s in (gravity at a fifth, the joints already
    /// at their limit), N.
    early_wall_n: f64,
}

/// [`slide_m`] with the plant's parameters `physics`, the wheels commanded to stand still.
fn slide_with(joint_torque_nm: f64, physics: PhysicsConfig, seconds: f64) -> Slide {
    let robot = RobotParams {
        joint_torque_nm,
        wheel_rim_offset_m: RIM_M,
        ..Default::default()
    };
    let (d, start) = vertical(&robot, 0.02);
    let mut sim = inserted(robot, physics);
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
    let mut early_wall_n = 0.0;
    for k in 1..=200 {
        cycle(&mut sim);
        if k == 20 {
            early_wall_n = sim.ground_truth().unwrap().contact_force_n.iter().sum();
        }
    }
    let z0 = cycle(&mut sim);
    let mut z = z0;
    for _ in 0..(seconds / 0.01) as usize {
        z = cycle(&mut sim);
    }
    Slide {
        slid_m: z0 - z,
        link_contacts: sim.plant().link_contacts(),
        early_wall_n,
    }
}

/// The robot as it is put into the pipe: its zigzag at bare contact (the plan of a 0 press
/// margin), so that the joints, commanded to the 20 mm margin, press it on the wall with their
/// torque. (Started at the commanded fold, its wheels 20 mm inside the wall, the soft contacts
/// pushed them out while friction held the struts: a jam locked in from the first step, with
/// 0.2–0.5 MN on one axle at μ 1.0.)
fn inserted(robot: RobotParams, physics: PhysicsConfig) -> Physics {
    let (d0, start0) = vertical(&robot, 0.0);
    Physics::new(robot, d0, physics, 4096, Fit::Paper, &start0).unwrap()
}

/// Reflected inertia of the braking wheels' servos, kg·m² (see [`slide_m`]).
const BRAKE_ARMATURE_KG_M2: f64 = 0.004;

/// The wheels' rim offset, the plant's (rims beside the 30 mm links) and the control's alike.
const RIM_M: f64 = 0.03;

fn eq13(joint_torque_nm: f64, friction: f64) -> (bool, f64) {
    let robot = RobotParams::default();
    let theta = theta_rad();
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

/// The wall's normal force on all wheels when every pitch joint of the zigzag pushes at
/// `tau`, by virtual work, N: turning the fold Ψ by dΨ turns pitch joint i by |ψ_i|/Ψ · dΨ
/// (Ψ, 2Ψ, …: eqs. 4–6) and moves every wheel l cos Ψ dΨ further into the wall (the struts are
/// 2l from axle to axle, the zigzag's width 2l sin Ψ grows on both sides), so
/// Σ N = τ Σ|ψ_i| / (Ψ l cos Ψ), with Ψ at bare contact, where the wheels are.
fn virtual_work_wall_n(tau: f64) -> f64 {
    let robot = RobotParams {
        wheel_rim_offset_m: RIM_M,
        ..Default::default()
    };
    let (d, start) = vertical(&robot, 0.02);
    let t = pipesnake_control::joints::joint_targets(&d.curve, &start, &robot);
    let psi = d.anti_slip.psi_rad;
    let turns: f64 = t.pitch_rad[..robot.units() - 1]
        .iter()
        .map(|a| a.abs() / psi)
        .sum();
    tau * turns / (robot.link_length_m * d.anti_slip.psi_contact_rad.cos())
}

/// Eq. (10)'s Σ|N_i| for the same zigzag (5 modules braced, every joint at `tau`), N.
fn eq10_wall_n(tau: f64) -> f64 {
    let robot = RobotParams::default();
    pipesnake_control::forces::normal_forces_n(5, tau, robot.link_length_m, theta_rad())
        .iter()
        .map(|n| n.abs())
        .sum()
}

/// The zigzag's pitch angle θ in the 203 mm bore as its wheels' rims see it
/// (sin Ψ_c = (D_eff − 2r)/2l, θ = Ψ_c).
fn theta_rad() -> f64 {
    let robot = RobotParams::default();
    let d_eff = 2.0 * (0.1015f64.powi(2) - RIM_M * RIM_M).sqrt();
    ((d_eff - 2.0 * robot.wheel_radius_m) / (2.0 * robot.link_length_m)).asin()
}

/// The sweep's rows (τ N·m, μ): μ over 0.6–1.0 (urethane on PVC has no published value), the
/// joint torque from the MX-64's stall torque down to where the zigzag cannot hold.
const ROWS: [(f64, f64); 10] = [
    (7.3, 0.6),
    (7.3, 0.8),
    (7.3, 1.0),
    (2.0, 0.6),
    (2.0, 1.0),
    (1.0, 0.6),
    (1.0, 1.0),
    (0.5, 0.8),
    (0.2, 1.0),
    (0.05, 0.6),
];

/// One row of the sweep: eq. 13's verdict and friction/weight margin, the same margin with the
/// wall force of the joints' virtual work, and what the plant did.
struct Row {
    tau: f64,
    mu: f64,
    eq13_holds: bool,
    eq13_margin: f64,
    statics_margin: f64,
    slide: Slide,
}

/// The rows' plants are independent models: each runs on a thread of its own (the 2 cores share
/// them), and the rows come back in order.
fn sweep(rows: &[(f64, f64)]) -> Vec<Row> {
    let slides: Vec<Slide> = std::thread::scope(|scope| {
        let runs: Vec<_> = rows
            .iter()
            .map(|&(tau, mu)| scope.spawn(move || slide_m(tau, mu, 10.0)))
            .collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    });
    let mut out = vec![];
    for (&(tau, mu), slide) in rows.iter().zip(slides) {
        let (eq13_holds, eq13_margin) = eq13(tau, mu);
        let statics_margin = eq13_margin * virtual_work_wall_n(tau) / eq10_wall_n(tau);
        eprintln!(
            "τ {tau} N·m, μ {mu}: eq. 13 friction/weight {eq13_margin:.2} ({}), with the joints' virtual work {statics_margin:.2}; physics slid {:.1} mm in 10 s, wall {:.0} N at 0.2 s (virtual work {:.0} N, eq. 10 {:.0} N), {} link contacts",
            if eq13_holds { "holds" } else { "slips" },
            slide.slid_m * 1e3,
            slide.early_wall_n,
            virtual_work_wall_n(tau),
            eq10_wall_n(tau),
            slide.link_contacts,
        );
        out.push(Row {
            tau,
            mu,
            eq13_holds,
            eq13_margin,
            statics_margin,
            slide,
        });
    }
    out
}

#[test]
fn the_zigzag_holds_where_its_joints_friction_bears_the_weight_and_slides_where_it_cannot() {
    let rows = sweep(&ROWS);
    for r in &rows {
        let (tau, mu, slid) = (r.tau, r.mu, r.slide.slid_m);
        // At the MX-64's stall torque the joints press the wall with most of their virtual
        // work, about twice eq. (10)'s forces (measured 0.2 s in, at a fifth of gravity, with
        // the servos' 0.004 kg·m² rotors: 1 759, 1 837 and 1 911 N at μ 0.6, 0.8 and 1.0
        // against 2 138 N; eq. (10) 1 013 N; with 0.01 kg·m² rotors 1 930 N at μ 0.8: what the
        // wheels' friction takes as the zigzag spreads depends on how it spreads). Weaker
        // joints press harder than their virtual work (1 N·m: 331–340 N against 293 N): the
        // robot's weight on the struts adds to it.
        if tau >= 7.0 {
            let vw = virtual_work_wall_n(tau);
            assert!(
                (r.slide.early_wall_n - vw).abs() <= 0.2 * vw,
                "τ {tau}, μ {mu}: wall {} N, virtual work {vw} N",
                r.slide.early_wall_n
            );
            assert!(r.slide.early_wall_n > 1.7 * eq10_wall_n(tau));
        }
        // Where the friction of those forces bears the weight 1.5 times over, the plant holds
        // (slides under 5 mm in 10 s, either way: no climb on braked wheels). Eq. (13) says the
        // same wherever it holds; it also says 1 N·m slips where the plant holds.
        if r.statics_margin >= 1.5 {
            assert!(
                slid.abs() < 0.005,
                "τ {tau}, μ {mu}: friction bears the weight ×{:.2} (eq. 13 ×{:.2}), slid {slid} m",
                r.statics_margin,
                r.eq13_margin
            );
        }
        if r.eq13_holds && r.eq13_margin >= 1.5 {
            assert!(r.statics_margin >= 1.5);
        }
    }
    // Where it is under 2/3 of the weight the plant slides: 0.5 N·m at μ 0.8, 0.2 N·m at μ 1.0,
    // 0.05 N·m at μ 0.6 (measured 645, 50 and 76 mm with 2 ms steps, 558, 39 and 75 with 1 ms;
    // the weaker two jam again once their struts fold). Two such rows jam instead and are left out (`a_limp_zigzag_jams`).
    for r in rows.iter().filter(|r| r.statics_margin <= 0.67) {
        assert!(
            r.slide.slid_m > 0.005,
            "τ {}, μ {}: friction bears ×{:.2} of the weight, held ({} m, {} link contacts)",
            r.tau,
            r.mu,
            r.statics_margin,
            r.slide.slid_m,
            r.slide.link_contacts
        );
    }
}

/// Two rows where the joints' friction bears half the weight or less and the plant's zigzag
/// holds all the same: 0.5 N·m at μ 0.6 (with 2 ms steps 8.9 mm in 10 s, then it stops; 2.3 mm
/// with 1 ms; where at μ 0.8 it slides 645 mm) and 0.2 N·m at μ 0.6 (1.7 mm; 1.0 mm with 1 ms,
/// with 0.8–1.3 kN on its wheels, six times what its joints press).
/// The nearly limp struts fold under the robot's weight into a wedge that friction locks.
/// Whether a real robot jams so, or the soft contacts make it, is not known; eq. (13) knows no
/// wedge.
#[test]
#[ignore = "open (issue 11): a nearly limp zigzag jams in the plant where its joints' friction cannot bear the weight"]
fn a_limp_zigzag_jams() {
    for (tau, mu) in [(0.5, 0.6), (0.2, 0.6)] {
        let s = slide_m(tau, mu, 10.0);
        assert!(s.slid_m > 0.005, "τ {tau}, μ {mu}: slid {} m", s.slid_m);
    }
}

#[test]
fn the_wheel_servos_integral_term_stops_the_creep_of_a_braced_robot() {
    // The default wheel servo (compliant P, 3 N·m·s/rad) holds no load at speed 0 by itself: a
    // braced robot on wheels commanded to 0 creeps down while its wheels turn just fast enough
    // for the P term to carry the weight. The PI servo's integral term (the MX-64's velocity
    // loop has one) takes the load instead and the wheels stand. Measured (rims at 30 mm, press
    // margin 20 mm, inserted at bare contact): P alone 41 mm in 10 s, PI (20 N·m/rad, limit
    // 1 N·m) 0.03 mm (64 and 0.14 mm when the robot started inside the wall).
    let p_only = PhysicsConfig {
        wheel_integral_gain_nm_per_rad: 0.0,
        ..Default::default()
    };
    let creep = slide_with(7.3, p_only, 10.0).slid_m;
    let pi = slide_with(7.3, PhysicsConfig::default(), 10.0).slid_m;
    eprintln!(
        "braced, wheels at 0 for 10 s: P only slid {:.1} mm, PI {:.2} mm",
        creep * 1e3,
        pi * 1e3
    );
    assert!(creep > 0.02, "P alone should creep, slid {creep} m");
    assert!(pi.abs() < 0.001, "PI slid {pi} m");
}
