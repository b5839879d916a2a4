//! The servo contract's conformance suite against the physics plant, on the bench
//! (`[physics] scene = "bench"`: no wall and no gravity, the servos alone, so that the suite's
//! targets — every joint 0.4 rad away, wheels spinning either way — are ones the servos can
//! reach; in a pipe the wall would stop them, as it should).

use pipesnake_control::fit::Fit;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::Route;
use pipesnake_control::scheduler::{Plan, SchedulerParams};
use pipesnake_physics::plant::Physics;
use pipesnake_servo::conformance::Rig;
use pipesnake_servo::ServoLimits;
use pipesnake_types::codes::Backend;
use pipesnake_types::config::{PhysicsConfig, Role, Scene, ServoContractConfig};

const STALE_AFTER_NS: u64 = 50_000_000;
/// The MX-64's resolution, ticks per turn.
const TICKS_PER_TURN: u32 = 4096;

struct PhysicsRig {
    physics: Physics,
    now_ns: u64,
}

/// The plant's robot: rims beside the links, where its wheels are.
fn robot() -> RobotParams {
    RobotParams {
        wheel_rim_offset_m: 0.03,
        ..Default::default()
    }
}

impl PhysicsRig {
    fn new() -> Self {
        Self::with(PhysicsConfig::default())
    }

    /// The bench with `config`'s servos.
    fn with(config: PhysicsConfig) -> Self {
        let robot = robot();
        let d = Route::paper_case1().design(&robot).unwrap();
        let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let start = Plan::initial(&p, &d.regions, 1.95).unwrap();
        let config = PhysicsConfig {
            scene: Scene::Bench,
            ..config
        };
        PhysicsRig {
            physics: Physics::new(robot, d, config, TICKS_PER_TURN, Fit::Paper, &start)
                .unwrap()
                .with_stale_after_ns(STALE_AFTER_NS),
            now_ns: 0,
        }
    }
}

impl Rig for PhysicsRig {
    type Backend = Physics;
    fn backend(&mut self) -> &mut Physics {
        &mut self.physics
    }
    fn units(&self) -> usize {
        robot().units()
    }
    fn expected_backend(&self) -> Backend {
        Backend::Physics
    }
    fn limits(&self) -> ServoLimits {
        ServoLimits::for_robot(
            &robot(),
            ServoContractConfig::default().joint_speed_limit_rad_s,
        )
    }
    fn resolution_rad(&self) -> f64 {
        std::f64::consts::TAU / TICKS_PER_TURN as f64
    }
    fn speed_resolution_rad_s(&self) -> f64 {
        pipesnake_physics::plant::SPEED_UNIT_RAD_S
    }
    fn stale_after_s(&self) -> f64 {
        STALE_AFTER_NS as f64 * 1e-9
    }
    fn advance(&mut self, dt_s: f64) {
        // MuJoCo steps inside the cycle, in lockstep with the ticks; only the rig's clock moves.
        self.now_ns += (dt_s * 1e9) as u64;
    }
    fn plant_time_s(&self) -> f64 {
        self.now_ns as f64 * 1e-9
    }
    fn silence(&mut self, role: Role) {
        self.physics.silence(role, true, self.now_ns);
    }
}

// The suite, assertion by assertion: the plant passes six of its seven and fails one, a defect
// of its joint servo model that the suite found (run it with `--ignored` to see the figure). The
// other defect it found, the unloaded wheel's chatter, was fixed with the wheels' rotors
// (2026-12-21), and every physics figure in the README measured again with it.
use pipesnake_servo::conformance as suite;

#[test]
fn starts_and_holds_with_torque_on() {
    suite::starts_and_holds_with_torque_on(PhysicsRig::new());
}

#[test]
fn a_silent_servo_is_stale_with_its_age() {
    suite::a_silent_servo_is_stale_with_its_age(PhysicsRig::new());
}

/// Passes on the bench as it is now: the links and wheels weigh next to nothing there. With the
/// robot's own masses the free chain, moved all at once, swings in its lowest mode (measured: a
/// period of about 0.6 s, pitch joints 0.47 rad off their goals at their torque limit 0.5 s in,
/// yaw 2 still 11 mrad past its target after 1 s): an inertia of the order of 1 kg·m² about a
/// middle joint against 60 N·m/rad and 1 N·m·s/rad, ζ ≈ 0.06 — what a real chain floating free
/// would do too, and not the servos' behaviour, which is what the suite tests.
#[test]
fn tracks_without_a_jump() {
    suite::tracks_without_a_jump(PhysicsRig::new());
}

/// Passes on the light bench for the same reason (with the robot's masses the chain's swing
/// drifted a joint by a tick in the safe state after motion).
#[test]
fn stale_targets_hold_joints_and_stop_wheels() {
    suite::stale_targets_hold_joints_and_stop_wheels(PhysicsRig::new());
}

/// Passes since each joint servo carries the MX-64's own rotor, 0.004 kg·m² through its 200:1
/// gear as on the wheels (`joint_armature_kg_m2`, the default since 2026-12-21): against 60
/// N·m/rad and the motor's back-EMF, 1 N·m·s/rad, a servo alone is damped at
/// ζ = c / (2√(K·J)) = 1.02 and stops at its limit.
#[test]
fn limits_clamp_and_are_counted() {
    suite::limits_clamp_and_are_counted(PhysicsRig::new());
}

/// The cause the test above names, kept as a test: with the plant's first guess at the rotor,
/// 0.01 kg·m² (ζ 0.65, underdamped), yaw 3 driven to its limit overshoots it by 3.6 mrad at
/// cycle 37 (the suite allows one step of the position's resolution, 1.5 mrad).
#[test]
#[should_panic(expected = "beyond its limit")]
fn an_underdamped_servo_overshoots_its_limit() {
    suite::limits_clamp_and_are_counted(PhysicsRig::with(PhysicsConfig {
        joint_armature_kg_m2: 0.01,
        ..Default::default()
    }));
}

/// Passes since the wheel servos carry their rotor (`wheel_armature_kg_m2` = 0.004, the
/// default since 2026-12-21). With almost none (1e-4) a wheel commanded to −3 rad/s with nothing
/// touching it read +21 rad/s: its force limit clamps from the first step (an error above 2.4
/// rad/s at 3 N·m·s/rad), MuJoCo then integrates it explicitly, and kv·dt / J = 3 × 0.001 /
/// 1.35e-4 = 22 ≫ 2, so it chattered by ±50 rad/s a step ([`an_unloaded_wheel_without_its_rotor_chatters`]).
#[test]
fn fields_mean_what_the_contract_says() {
    suite::fields_mean_what_the_contract_says(PhysicsRig::new());
}

/// The cause the test above names, kept as a test: without the rotor the same suite fails, on
/// the unloaded wheel's speed ("wheel 2 speed 21.1 of -3").
#[test]
#[should_panic(expected = " speed ")]
fn an_unloaded_wheel_without_its_rotor_chatters() {
    suite::fields_mean_what_the_contract_says(PhysicsRig::with(PhysicsConfig {
        wheel_armature_kg_m2: 1e-4,
        // The step the figures above are for (at 2 ms it fails too, on the wheel's travel).
        timestep_s: 0.001,
        ..Default::default()
    }));
}

/// Speeds are reported in whole MX-64 units (0.229 rpm, 0.024 rad/s), as the servo does; a
/// wheel stopped from 2 rad/s reads one unit for a few cycles and then 0, within the suite's
/// [`suite::STOP_SETTLE_S`].
#[test]
fn stop_leaves_the_safe_state() {
    suite::stop_leaves_the_safe_state(PhysicsRig::new());
}

/// Why a stopped wheel reads one speed unit for a while: its servo's integral term. The PI
/// loop that brakes the wheel gathers −ki·∫ω dt on the way down (the rotor's angle while it
/// stops), and that torque then turns the wheel back against the P term, decaying at the
/// slow pole ki/kv = 20/3 = 6.7 /s. Without the integral term the same stop reads 0 at once.
#[test]
fn a_stopped_wheel_reads_a_unit_only_while_its_integral_term_unwinds() {
    use pipesnake_servo::{Command, HoldCause, ServoBackend};
    let cycles_to_zero = |physics: PhysicsConfig| {
        let mut rig = PhysicsRig::with(physics);
        rig.physics.start().unwrap();
        let mut t = pipesnake_types::messages::JointTargets {
            units: robot().units() as u32,
            ..Default::default()
        };
        for u in 1..robot().units() {
            t.wheel_rad_s[u] = 2.0;
        }
        let dt = 0.01;
        let mut now = 0;
        for k in 0..20 {
            t.header.tick = k + 1;
            now += 10_000_000;
            rig.physics.cycle(Command::Track(&t), now, dt);
        }
        rig.physics.stop(now, dt).unwrap();
        let mut first = None;
        let mut readings = vec![];
        for k in 0..40 {
            now += 10_000_000;
            let st = rig.physics.cycle(Command::Hold(HoldCause::Stale), now, dt);
            let worst = (1..robot().units())
                .map(|u| st.wheel[u].speed_rad_s.abs())
                .fold(0.0, f64::max);
            readings.push(worst);
            if worst == 0.0 && first.is_none() {
                first = Some(k);
            }
        }
        (first, readings)
    };
    let (with_i, r) = cycles_to_zero(PhysicsConfig::default());
    let unit = pipesnake_physics::plant::SPEED_UNIT_RAD_S;
    assert!(
        matches!(with_i, Some(k) if (2..20).contains(&k)),
        "with the integral term: {with_i:?} {r:?}"
    );
    assert!(r[0] > 0.5 * unit && r[0] < 1.5 * unit, "{r:?}");
    let (without_i, r) = cycles_to_zero(PhysicsConfig {
        wheel_integral_gain_nm_per_rad: 0.0,
        ..Default::default()
    });
    assert_eq!(without_i, Some(0), "P only: {r:?}");
}

/// The bench scene is what the suite needs it to be: with no wall and no gravity a held robot
/// touches nothing and stays where it is.
#[test]
fn on_the_bench_nothing_touches_the_robot() {
    use pipesnake_servo::{Command, HoldCause, ServoBackend};
    let mut rig = PhysicsRig::new();
    assert_eq!(rig.physics.model().wall_boxes, 0);
    let first = rig
        .physics
        .cycle(Command::Hold(HoldCause::Stale), 10_000_000, 0.01);
    let mut last = first;
    for k in 2..200 {
        last = rig
            .physics
            .cycle(Command::Hold(HoldCause::Stale), k * 10_000_000, 0.01);
        assert_eq!(
            rig.physics.plant().contact_count(),
            0,
            "cycle {k}: a contact"
        );
    }
    for u in 0..robot().units() - 1 {
        let moved = (last.pitch[u].position_rad - first.pitch[u].position_rad).abs();
        assert!(
            moved <= 2.0 * rig.resolution_rad(),
            "pitch {} moved {moved} rad",
            u + 1
        );
    }
}

/// The yaw servos with their integral term (`[physics] yaw_integral_gain_nm_per_rad_s`, README
/// "The braced body twists round the pipe"), all of them running it, keep the contract too: they track without a jump,
/// hold still in the safe state (the plant holds the terms there), and a goal beyond a joint's
/// range stops at its end (no term winds up towards it: with one that did, yaw 3 went 2 mrad
/// past its limit at cycle 38–105, 2026-12-22).
#[test]
fn the_contract_holds_with_the_yaw_servos_integral_term() {
    let with_i = || PhysicsConfig {
        yaw_integral_gain_nm_per_rad_s: 300.0,
        yaw_integral_limit_nm: 5.0,
        // On every yaw servo: the suite's targets name no braced module.
        yaw_integral_joints: pipesnake_types::config::YawIntegralJoints::All,
        ..Default::default()
    };
    suite::tracks_without_a_jump(PhysicsRig::with(with_i()));
    suite::stale_targets_hold_joints_and_stop_wheels(PhysicsRig::with(with_i()));
    suite::limits_clamp_and_are_counted(PhysicsRig::with(with_i()));
    suite::stop_leaves_the_safe_state(PhysicsRig::with(with_i()));
}
