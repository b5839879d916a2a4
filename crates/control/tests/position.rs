//! The position estimate and loop of `pipesnake_control::position` on case 1's route: the
//! posture finds a known lag wherever the body is in the bend and admits it has none on the
//! straight; the loop, closed around a body whose belts slip, keeps it with its plan where the
//! open loop falls behind.

use pipesnake_control::fit::{scheduler_step, Fit, FitOn};
use pipesnake_control::joints::targets;
use pipesnake_control::position::{
    posture_lag, Estimator, LoopParams, LoopState, Measured, PositionLoop, Source,
    MAX_POSTURE_SIGMA_M,
};
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{DesignedRoute, Route};
use pipesnake_control::scheduler::{Mode, Operator, Plan, SchedulerParams};

const DT_S: f64 = 0.01;
const RESOLUTION_RAD: f64 = std::f64::consts::TAU / 4096.0;

fn quantise(v: f64) -> f64 {
    (v / RESOLUTION_RAD).round() * RESOLUTION_RAD
}

fn case1() -> (RobotParams, DesignedRoute, SchedulerParams) {
    let robot = RobotParams::default();
    let d = Route::paper_case1().design(&robot).unwrap();
    let p = SchedulerParams::for_route(&robot, &d, 0.02, DT_S);
    (robot, d, p)
}

/// The plans of case 1 from s_h = 1.95 m at 0.05 m/s until the body has passed the elbow.
fn plans(fit: Fit) -> Vec<Plan> {
    let (robot, d, p) = case1();
    let mut plan = Plan::initial(&p, &d.regions, 1.95).unwrap();
    let op = Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.0,
    };
    let on = FitOn {
        fit,
        curve: &d.curve,
        contact: d.contact(),
    };
    let mut out = vec![];
    while plan.head_s_m < 3.3 {
        plan = scheduler_step(on, &robot, &plan, &op, &d.regions, &p);
        out.push(plan);
    }
    out
}

/// The joint readings of a body `lag_m` behind `plan`: the fit at its own head, quantised.
fn readings(fit: Fit, plan: &Plan, lag_m: f64) -> ([f64; 17], [f64; 17]) {
    let (robot, d, _) = case1();
    let mut at = *plan;
    at.head_s_m -= lag_m;
    let t = targets(fit, &d.curve, d.contact(), &at, &robot);
    (t.yaw_rad.map(quantise), t.pitch_rad.map(quantise))
}

#[test]
fn the_posture_finds_a_known_lag_in_the_bend_and_admits_none_on_the_straight() {
    for fit in [Fit::Paper, Fit::OnCurve] {
        let (robot, d, _) = case1();
        let lag = 0.03;
        let (mut fixes, mut in_bend, mut worst) = (0, 0, 0.0f64);
        for plan in plans(fit).iter().step_by(10) {
            let (yaw, pitch) = readings(fit, plan, lag);
            let f = posture_lag(
                fit,
                &d.curve,
                d.contact(),
                plan,
                &robot,
                &yaw,
                &pitch,
                RESOLUTION_RAD,
            );
            let bending = plan.mode[..plan.modules].contains(&Mode::Normal);
            in_bend += bending as usize;
            if f.usable() {
                fixes += 1;
                // Within 3σ of the truth (σ from the quantisation of the readings).
                let err = (f.lag_m - lag).abs();
                assert!(
                    err <= 3.0 * f.sigma_m + 1e-6,
                    "{fit:?} s_h {:.3}: found {:.5} m for {lag} (σ {:.5})",
                    plan.head_s_m,
                    f.lag_m,
                    f.sigma_m
                );
                worst = worst.max(err);
            }
        }
        // With a module in normal mode (the body in the bend) the posture says where it is most
        // of the time.
        assert!(
            fixes * 10 >= in_bend * 8,
            "{fit:?}: {fixes} fixes in {in_bend} samples in the bend"
        );
        eprintln!("{fit:?}: {fixes} fixes, {in_bend} in the bend, worst error {worst:.6} m");
    }
    // Every module braced in the straight before the elbow: no signature, and it says so.
    let (robot, d, p) = case1();
    let plan = Plan::initial(&p, &d.regions, 1.5).unwrap();
    let (yaw, pitch) = readings(Fit::Paper, &plan, 0.03);
    let f = posture_lag(
        Fit::Paper,
        &d.curve,
        d.contact(),
        &plan,
        &robot,
        &yaw,
        &pitch,
        RESOLUTION_RAD,
    );
    assert!(f.sigma_m > MAX_POSTURE_SIGMA_M && !f.usable(), "{f:?}");
}

#[test]
fn the_posture_fit_is_bit_identical_for_identical_inputs() {
    let (robot, d, _) = case1();
    let plan = plans(Fit::OnCurve)[2000];
    let (yaw, pitch) = readings(Fit::OnCurve, &plan, 0.017);
    let run = || {
        posture_lag(
            Fit::OnCurve,
            &d.curve,
            d.contact(),
            &plan,
            &robot,
            &yaw,
            &pitch,
            RESOLUTION_RAD,
        )
    };
    let (a, b) = (run(), run());
    assert_eq!(a.lag_m.to_bits(), b.lag_m.to_bits());
    assert_eq!(a.sigma_m.to_bits(), b.sigma_m.to_bits());
    assert_eq!(a.residual_rad.to_bits(), b.residual_rad.to_bits());
}

/// Case 1 with belts that pass on (1 − `belt_slip`) of what the motors turn: the body advances by
/// (1 − slip)(ṡ_h + r ω_add) per tick. Returns the final lag and the worst lag, m, and the states
/// the loop went through.
fn drive(belt_slip: f64, closed: bool) -> (f64, f64, Vec<LoopState>) {
    let (end, worst, states, _) = drive_with(belt_slip, closed, None);
    (end, worst, states)
}

/// [`drive`], with the motor of wheel index `stuck.0` jammed from the first tick at or after
/// `stuck.1` at which its module is braced; also returns, for each estimate that named it
/// stuck, how far it had been commanded to roll since the jam, m.
fn drive_with(
    belt_slip: f64,
    closed: bool,
    stuck: Option<(usize, usize)>,
) -> (f64, f64, Vec<LoopState>, Vec<f64>) {
    let (robot, d, p) = case1();
    let fit = Fit::Paper;
    let r = robot.wheel_radius_m;
    let params = LoopParams {
        proportional_per_s: 0.5,
        integral_per_s2: 0.1,
        max_omega_add_rad_s: 1.0,
        hold_lag_m: 0.03,
        resume_lag_m: 0.01,
        wheel_radius_m: r,
    };
    let on = FitOn {
        fit,
        curve: &d.curve,
        contact: d.contact(),
    };
    let mut plan = Plan::initial(&p, &d.regions, 1.95).unwrap();
    let mut body_head = plan.head_s_m;
    let mut motor = [0.0f64; 17];
    let (mut est, mut lp) = (Estimator::default(), PositionLoop::default());
    let (mut out, mut worst, mut states) = (Default::default(), 0.0f64, vec![]);
    let mut named = vec![];
    let mut jammed_at: Option<usize> = None;
    let mut commanded_since_jam_m = 0.0;
    for k in 0..12_000 {
        let op = Operator {
            head_speed_m_s: if closed && out_hold(&out) { 0.0 } else { 0.05 },
            omega_add_rad_s: if closed { omega(&out) } else { 0.0 },
        };
        let (before, lengths_before) = (plan.head_s_m, plan.length_m);
        plan = scheduler_step(on, &robot, &plan, &op, &d.regions, &p);
        // The motors turn at ṡ/r + ω_add (a braced module's rear-end wheel less what the modules
        // ahead of it grew: eq. 7); the body gets (1 − slip) of it.
        let rolled = (plan.head_s_m - before) + r * plan.omega_add_rad_s * DT_S;
        body_head += (1.0 - belt_slip) * rolled;
        if let Some((w, from)) = stuck {
            if jammed_at.is_none() && k >= from && plan.mode[(w - 2) / 2] == Mode::AntiSlip {
                jammed_at = Some(k);
            }
        }
        for j in 0..plan.modules {
            let ahead: f64 = (0..=j).map(|i| plan.length_m[i] - lengths_before[i]).sum();
            let a = 2 * j + 2;
            if stuck.is_some_and(|(w, _)| w == a) && jammed_at.is_some() {
                commanded_since_jam_m += (rolled - ahead).abs();
                continue;
            }
            motor[a] += (rolled - ahead) / r;
        }
        let lag = plan.head_s_m - body_head;
        worst = worst.max(lag.abs());
        let (yaw, pitch) = readings(fit, &plan, lag);
        let e = est.update(
            fit,
            &d.curve,
            d.contact(),
            &robot,
            &Measured {
                plan: &plan,
                yaw_rad: &yaw,
                pitch_rad: &pitch,
                wheel_rad: &motor,
                resolution_rad: RESOLUTION_RAD,
            },
        );
        if e.source == Source::Posture {
            assert!((e.lag_m - lag).abs() < 0.002, "{e:?} vs {lag}");
        }
        match (stuck, jammed_at) {
            (Some((w, _)), Some(_)) if e.stuck_wheels & (1 << w) != 0 => {
                named.push(commanded_since_jam_m)
            }
            _ => assert_eq!(e.stuck_wheels, 0, "tick {k}: {e:?}"),
        }
        out = lp.step(&params, &e, plan.head_rate_m_s, DT_S);
        if states.last() != Some(&out.state) {
            states.push(out.state);
        }
        if plan.head_s_m >= d.end_s_m - 1e-9 {
            break;
        }
    }
    (plan.head_s_m - body_head, worst, states, named)
}

fn out_hold(o: &pipesnake_control::position::LoopOutput) -> bool {
    o.hold_head
}

fn omega(o: &pipesnake_control::position::LoopOutput) -> f64 {
    o.omega_add_rad_s
}

#[test]
fn the_loop_keeps_a_slipping_body_with_its_plan_where_the_open_loop_falls_behind() {
    let (open_end, _, _) = drive(0.2, false);
    let (closed_end, closed_worst, states) = drive(0.2, true);
    eprintln!("open loop: {open_end:.4} m behind at the end; closed: {closed_end:.4} m (worst {closed_worst:.4} m), states {states:?}");
    // 20 % slip over the 2.3 m run leaves the open loop ~0.46 m behind.
    assert!(open_end > 0.3, "{open_end}");
    assert!(closed_end.abs() < 0.02, "{closed_end}");
    assert!(states.contains(&LoopState::Tracking));
}

#[test]
fn a_stuck_odometry_wheel_is_named_before_it_misses_6_mm_and_the_loop_backs_off() {
    // Module 2's rear-end wheel (index 4) jams after tick 8000 (s_h ≈ 3.0 m: the body through
    // the elbow, the loop tracking), once module 2 is braced. A braced module standing still
    // while the modules ahead of it move has nothing to roll: the jam shows once it should.
    let (_, _, states, named) = drive_with(0.2, true, Some((4, 8000)));
    let first = *named.first().expect("the stuck wheel is named");
    eprintln!(
        "named after {:.2} mm of commanded roll, {} estimates; states {:?}",
        first * 1e3,
        named.len(),
        &states[..states.len().min(6)]
    );
    // The sums need |e| > 3 mm (STUCK_MIN_M); a jammed motor's error is all of what it missed.
    assert!(first <= 0.006, "{first}");
    // While it is named the estimate is lost: the loop backs off (Lost after Tracking).
    let tracking = states
        .iter()
        .position(|s| *s == LoopState::Tracking)
        .unwrap();
    assert!(states[tracking..].contains(&LoopState::Lost), "{states:?}");
}
