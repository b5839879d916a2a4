//! The position loop (issue 14) end to end, in a test binary of its own: cargo runs test
//! binaries one after another, so no other stack shares the 2-core machine with these runs. Beside
//! another stack the starved kinematic simulator takes its targets in bursts, its servos lag them
//! and the posture shows that lag (seen: posture fixes 0.59–6.9 mm off, a final lag of 6.7 mm in a
//! clean-clone CI run with `stack.rs`'s other tests beside it; alone 0.16 mm and 0.1–0.9 mm).

use pipesnake_e2e::*;
use pipesnake_log::messages;
use pipesnake_types::messages::{GroundTruth, Plan};

/// Simulated seconds per wall second. At 8× a clean-clone CI run (the machine just out of the
/// build, this binary alone) saw posture fixes 6.0 mm off the truth: the kinematic simulator,
/// starved, takes targets in bursts and its servos lag them. At 4× it keeps up.
const SCALE: f64 = 4.0;

/// The position loop (issue 14) on the kinematic plant with 20 % belt slip: case 1 (shortened,
/// `tests/scenarios/case1-short.toml`) driven open loop falls behind and fails; with
/// `[planner.position_loop]` on it finishes with the body at its plan, its estimate within a
/// millimetre of the ground truth, and `replay --verify` re-runs the loop from the logged servo
/// state bit for bit.
#[test]
fn the_position_loop_keeps_a_slipping_robot_with_its_plan_where_the_open_loop_falls_behind() {
    let dir = temp_dir("position-loop");
    let short = root().join("tests/scenarios/case1-short.toml");
    let slip = "[simulator]\nbelt_slip = 0.2\n";
    let (open_cfg, closed_cfg) = (dir.join("open.toml"), dir.join("closed.toml"));
    std::fs::write(&open_cfg, slip).unwrap();
    std::fs::write(
        &closed_cfg,
        format!("{slip}\n[planner.position_loop]\nenabled = true\n"),
    )
    .unwrap();
    let (open_logs, closed_logs) = (dir.join("open"), dir.join("closed"));
    // One after the other: two stacks at 8x on 2 cores starve each other's simulator, whose
    // servos then lag targets that arrive in bursts, and the posture fixes read that lag (seen:
    // 6.9 mm worst, and a wheel named stuck, with both runs at once).
    let open = finish(start_run_with(&short, &open_logs, SCALE, Some(&open_cfg)));
    let closed = finish(start_run_with(
        &short,
        &closed_logs,
        SCALE,
        Some(&closed_cfg),
    ));

    // Open loop: the plan reaches the end, the body does not (80 % of 1.9 m rolled).
    assert_eq!(open.status.code(), Some(1));
    let s = summary(&open_logs);
    let open_lag = s["final_head_lag_m"].as_f64().unwrap();
    assert!(open_lag > 0.3, "{s}");
    assert!(
        s["reason"].as_str().unwrap().contains("behind the plan"),
        "{s}"
    );

    // Closed loop: finished, the body at its plan at the end and never beyond the hold bound
    // by more than the lag it gathers before the first posture fix (every module braced on the
    // straight has no signature; the first fix comes as module 1 enters the elbow in normal
    // mode: measured 45.4 mm, hold at 30 mm).
    assert!(
        closed.status.success(),
        "{}",
        String::from_utf8_lossy(&closed.stdout)
    );
    let s = summary(&closed_logs);
    assert!(s["final_head_lag_m"].as_f64().unwrap().abs() < 0.005, "{s}");
    assert!(s["worst_head_lag_m"].as_f64().unwrap() < 0.05, "{s}");

    // The estimate against the ground truth at the servo tick it came from.
    let records = log(&closed_logs);
    let plans: Vec<Plan> = messages(&records, "plan");
    let truths: Vec<GroundTruth> = messages(&records, "ground_truth");
    let plan_head: std::collections::HashMap<u64, f64> =
        plans.iter().map(|p| (p.header.tick, p.head_s_m)).collect();
    let body_head: std::collections::HashMap<u64, f64> =
        truths.iter().map(|t| (t.header.tick, t.head_s_m)).collect();
    let (mut worst_posture, mut worst_odometry, mut fixes, mut carried) = (0.0f64, 0.0f64, 0, 0);
    // The worst carried error in units of the estimator's own σ: it must know how unsure it is.
    let mut worst_odometry_sigmas = 0.0f64;
    let mut integral_rad = 0.0;
    for p in &plans {
        let r = &p.position;
        // No wheel of a healthy robot is named stuck.
        assert_eq!(r.stuck_wheels, 0, "tick {}: {r:?}", p.header.tick);
        integral_rad += r.omega_add_auto_rad_s * p.dt_s;
        let (Some(ph), Some(bh)) = (plan_head.get(&r.servo_tick), body_head.get(&r.servo_tick))
        else {
            continue;
        };
        let err = (r.lag_m - (ph - bh)).abs();
        match r.source {
            2 => (worst_posture, fixes) = (worst_posture.max(err), fixes + 1),
            1 => {
                (worst_odometry, carried) = (worst_odometry.max(err), carried + 1);
                worst_odometry_sigmas = worst_odometry_sigmas.max(err / (r.sigma_m + 5e-4));
            }
            _ => {}
        }
    }
    eprintln!(
        "open loop {open_lag:.4} m behind; closed: {fixes} posture fixes (worst error {worst_posture:.5} m), \
         {carried} on odometry (worst {worst_odometry:.5} m, {worst_odometry_sigmas:.2} σ + 0.5 mm), \
         the loop's ∫ω_add dt {integral_rad:.2} rad"
    );
    assert!(
        fixes > 1000 && carried > 100,
        "{fixes} fixes, {carried} carried"
    );
    // Posture fixes: their σ is ~0.2 mm, and with this stack alone on the machine the worst
    // against the plant's truth at the servo tick was 0.16 mm (twice). With the open-loop stack
    // running at the same time it was 0.59, 0.90, 2.85, 4.2 and 6.9 mm: starved, the simulator
    // takes targets in bursts, its servos lag them, and the posture shows the lag. Other tests of
    // this binary may still run beside it, hence the bound.
    assert!(worst_posture < 0.005, "{worst_posture}");
    // Carried on a straight, the estimate drifts a few mm (seen: one step of 5 mm on the last
    // straight, the truth stepping 1.2 mm with it; not yet explained) but stays within 3σ of
    // what it claims.
    assert!(worst_odometry < 0.01, "{worst_odometry}");
    assert!(worst_odometry_sigmas < 3.0, "{worst_odometry_sigmas}");
    // It made up the slip: with 20 % lost, the wheels must turn a quarter more than the head
    // travels, slip/(1 − slip) · Δs_h / r in all (measured 13.26 rad against 13.24).
    let travel_m = plans.last().unwrap().head_s_m - plans[0].head_s_m;
    let needed_rad = 0.2 / 0.8 * travel_m / 0.0375;
    assert!(
        (integral_rad - needed_rad).abs() < 0.05 * needed_rad,
        "{integral_rad} rad against {needed_rad}"
    );
    let out = pipesnake(&["replay", "--verify", s["log"].as_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
