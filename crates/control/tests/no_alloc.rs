//! The per-tick path (scheduler step + joint targets, either fit, and the link-wise shift's
//! targets) allocates nothing: counted by a global
//! allocator over a whole traverse of case 1, after the set-up that may allocate. Only the test's
//! own thread is counted: the test harness allocates on its threads meanwhile (seen: 4 in one
//! run of 100).

use pipesnake_control::joints::joint_targets;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::Route;
use pipesnake_control::scheduler::{step, Mode, Operator, Plan, SchedulerParams};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Set on the thread under test (const-initialised: reading it allocates nothing).
    static COUNTED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTED.with(|c| c.get()) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations this thread makes while `f` runs.
fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    COUNTED.with(|c| c.set(true));
    f();
    COUNTED.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::SeqCst) - before
}

/// The kinematics' tick of the on-curve fit: this plan's targets, the last body kept.
fn kept_targets(
    d: &pipesnake_control::route::DesignedRoute,
    plan: &Plan,
    robot: &RobotParams,
    last: &mut pipesnake_control::joints::LastFit,
) -> pipesnake_control::joints::JointTargets {
    pipesnake_control::joints::on_curve_targets_reusing(&d.curve, d.contact(), plan, robot, last)
}

#[test]
fn a_whole_traverse_allocates_nothing_per_tick() {
    let robot = RobotParams::default();
    let route = Route::paper_case1();
    let d = route.design(&robot).unwrap();
    let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
    let mut plan = Plan::initial(&p, &d.regions, 1.95).unwrap();
    let op = Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.2,
    };
    let mut checksum = 0.0;
    let mut seen = [false; 4];
    let mut last = pipesnake_control::joints::LastFit::default();
    let allocations = allocations_in(|| {
        for _ in 0..12_000 {
            plan = step(&plan, &op, &d.regions, &p);
            let jt = joint_targets(&d.curve, &plan, &robot);
            let on =
                pipesnake_control::joints::on_curve_targets(&d.curve, d.contact(), &plan, &robot);
            let kept = kept_targets(&d, &plan, &robot, &mut last);
            checksum += jt.pitch_rad[3] + jt.wheel_rad_s[4] + on.pitch_rad[3] + on.wheel_rad_s[4];
            checksum += kept.wheel_rad_s[4];
            // The link-wise shift's targets, as the kinematics computes them for a link-wise plan.
            let backbone = pipesnake_control::shift::Backbone {
                start: jt,
                start_head_s_m: plan.head_s_m,
            };
            let shifted = pipesnake_control::shift::link_shift_targets(
                &backbone, &d.curve, 0.1, 0.05, 0.2, &robot,
            );
            checksum += shifted.pitch_rad[3] + shifted.wheel_rad_s[4];
            for m in &plan.mode[..5] {
                seen[*m as usize] = true;
            }
        }
    });
    assert!(checksum.is_finite());
    assert_eq!(seen, [true; 4], "the loop must pass through every mode");
    assert_eq!(allocations, 0, "allocations on the per-tick path");
    assert_eq!(
        last.reused,
        12_000 - 1,
        "the kinematics' path was the one measured"
    );
    assert_eq!(plan.mode[..5], [Mode::AntiSlip; 5]);
}

#[test]
fn a_rolled_route_allocates_nothing_per_tick() {
    // Case 4: a yaw bend for the body, where the on-curve fit runs F6's root scan and F7's
    // secant steps (neither is evaluated on case 1's pitch-plane route).
    use pipesnake_control::fit::{scheduler_step, Fit, FitOn};
    use pipesnake_control::route::{CurveMode, Fitting};
    let robot = RobotParams::default();
    let route = Route {
        roll_rad: -std::f64::consts::FRAC_PI_2,
        curve_mode: CurveMode::Wall,
        ..Route::paper_case1()
    };
    assert!(route
        .fittings
        .iter()
        .any(|f| matches!(f, Fitting::Elbow { .. })));
    let d = route.design(&robot).unwrap();
    assert!(!d.curve.is_pitch_planar());
    let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
    let mut plan = Plan::initial(&p, &d.regions, d.regions.as_slice()[0].start_s_m - 0.05).unwrap();
    let op = Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.0,
    };
    let on = FitOn {
        fit: Fit::OnCurve,
        curve: &d.curve,
        contact: d.contact(),
    };
    let mut last = pipesnake_control::joints::LastFit::default();
    let (mut checksum, mut beside) = (0.0, 0.0f64);
    let allocations = allocations_in(|| {
        for _ in 0..9_000 {
            plan = scheduler_step(on, &robot, &plan, &op, &d.regions, &p);
            let kept = kept_targets(&d, &plan, &robot, &mut last);
            checksum += kept.yaw_rad[3] + kept.wheel_rad_s[4];
            if let Some(b) = last.body() {
                beside = beside.max(b.axle_lateral_m.iter().fold(0.0, |m, x| m.max(x.abs())));
            }
        }
    });
    assert!(checksum.is_finite());
    assert!(beside > 0.005, "F7 was evaluated: {beside} m");
    assert_eq!(allocations, 0, "allocations on the per-tick path");
}
