//! Per-tick cost of the control core for the paper's robot (m = 5): one scheduler step plus the
//! joint targets (eqs. 3–8), in a mid-traverse state of case 1 (modules in every mode).
//! Criterion gives the mean; the percentile pass below gives p50/p99/max per call, which is what
//! the goal (p99 ≤ 2 µs) is stated in, over case 1 and, for the on-curve fit, over the rolled
//! routes whose bends are not in the pitch plane (case 3 at −π/4 on the centre axis, case 4 at
//! −π/2: a yaw bend), where the solves start from a chord's guess rather than their root.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use pipesnake_control::joints::{
    joint_targets, on_curve_targets, on_curve_targets_reusing, LastFit,
};
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{CurveMode, DesignedRoute, Fitting, Route};
use pipesnake_control::scheduler::{step, Mode, Operator, Plan, SchedulerParams};
use std::time::Instant;

fn setup() -> (RobotParams, DesignedRoute, SchedulerParams, Plan) {
    setup_on(Route::paper_case1())
}

/// Case 1's fittings rolled by `roll_rad`, the curve in `curve_mode`.
fn rolled(roll_rad: f64, curve_mode: CurveMode) -> Route {
    let mut route = Route::paper_case1();
    route.roll_rad = roll_rad;
    route.curve_mode = curve_mode;
    route.fittings = vec![
        Fitting::Straight { length_m: 2.0 },
        Fitting::Elbow {
            angle_rad: std::f64::consts::FRAC_PI_2,
            radius_m: 0.15,
            direction_rad: 0.0,
        },
        Fitting::Straight { length_m: 2.0 },
    ];
    route
}

fn setup_on(route: Route) -> (RobotParams, DesignedRoute, SchedulerParams, Plan) {
    let robot = RobotParams::default();
    let d = route.design(&robot).unwrap();
    let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
    let mut plan = Plan::initial(&p, &d.regions, 1.95).unwrap();
    let op = Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.1,
    };
    // Drive until a module is extending while others are normal and anti-slip.
    while !(plan.mode[1] == Mode::Extending && plan.mode[0] == Mode::Normal) {
        plan = step(&plan, &op, &d.regions, &p);
        assert!(plan.tick < 100_000, "the bench state was never reached");
    }
    (robot, d, p, plan)
}

fn bench_tick(c: &mut Criterion) {
    let (robot, d, p, plan) = setup();
    let op = Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.1,
    };
    c.bench_function("tick m=5 (step + joint_targets)", |b| {
        b.iter(|| {
            let next = step(black_box(&plan), black_box(&op), &d.regions, &p);
            joint_targets(&d.curve, &next, &robot)
        })
    });
    c.bench_function("joint_targets m=5", |b| {
        b.iter(|| joint_targets(&d.curve, black_box(&plan), &robot))
    });
    c.bench_function("on_curve_targets m=5", |b| {
        b.iter(|| on_curve_targets(&d.curve, d.contact(), black_box(&plan), &robot))
    });

    // Percentiles of single calls over a whole traverse's worth of states, for each fit: the
    // on-curve fit as the kinematics runs it (the last tick's body kept, one fit a tick) and
    // fitting both bodies (a tick after a skipped plan); then the on-curve fit on the rolled
    // routes.
    let case3 = setup_on(rolled(-std::f64::consts::FRAC_PI_4, CurveMode::Centre));
    let case4 = setup_on(rolled(-std::f64::consts::FRAC_PI_2, CurveMode::Wall));
    let case1 = (robot, d, p, plan);
    for (name, fit, (robot, d, p, plan)) in [
        ("paper fit", 0, &case1),
        ("on-curve fit", 1, &case1),
        ("on-curve fit, both bodies fitted", 2, &case1),
        ("case 3, paper fit", 0, &case3),
        ("case 3, on-curve fit", 1, &case3),
        ("case 4, paper fit", 0, &case4),
        ("case 4, on-curve fit", 1, &case4),
    ] {
        let (robot, d, p, plan) = (*robot, d, p, *plan);
        let mut samples = Vec::with_capacity(200_000);
        let mut state = plan;
        let mut last = LastFit::default();
        for _ in 0..200_000 {
            let t0 = Instant::now();
            let next = step(&state, &op, &d.regions, p);
            let jt = match fit {
                0 => joint_targets(&d.curve, &next, &robot),
                1 => on_curve_targets_reusing(&d.curve, d.contact(), &next, &robot, &mut last),
                _ => on_curve_targets(&d.curve, d.contact(), &next, &robot),
            };
            let dt = t0.elapsed();
            black_box(jt);
            samples.push(dt.as_nanos() as u64);
            state = if next.head_s_m >= d.end_s_m - 1e-9 {
                plan
            } else {
                next
            };
        }
        samples.sort_unstable();
        let pct = |q: f64| samples[((samples.len() - 1) as f64 * q) as usize];
        println!(
            "tick m=5 ({name}) per call over {} calls: p50 {} ns, p90 {} ns, p99 {} ns, p99.9 {} ns, max {} ns",
            samples.len(),
            pct(0.5),
            pct(0.9),
            pct(0.99),
            pct(0.999),
            samples[samples.len() - 1]
        );
    }
}

criterion_group!(benches, bench_tick);
criterion_main!(benches);
