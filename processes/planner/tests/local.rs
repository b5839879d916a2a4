//! The planner and kinematics processes' logic driven step by step in one test process over
//! iceoryx2's `local::Service` (no other process, no shared memory between processes), with
//! recorded inputs: the operator's commands and the servos' state published by the test.

use iceoryx2::prelude::local;
use pipesnake_kinematics::process::{KinematicsArgs, KinematicsProcess};
use pipesnake_kinematics::Kinematics;
use pipesnake_planner::process::PlannerProcess;
use pipesnake_runtime::process::NoArgs;
use pipesnake_runtime::{Context, Ipc, Process};
use pipesnake_types::codes::HoldReason;
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::{JointTargets, OperatorCommand, Plan, ServoState, TargetCurve};
use std::path::PathBuf;

fn config(prefix: &str) -> StackConfig {
    let mut c = StackConfig {
        prefix: format!("{prefix}{}", std::process::id()),
        time_scale: 1000.0,
        scenario: Some(
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios/case1.toml"),
        ),
        ..Default::default()
    };
    c.kinematics.pin = false;
    c.kinematics.realtime_priority = 0;
    c.kinematics.lock_memory = false;
    c.planner.operator_deadline_s = 100.0;
    c
}

fn ctx(c: &StackConfig, name: &str) -> Context<local::Service> {
    Context::new(c.clone(), PathBuf::from("test.toml"), name).unwrap()
}

#[test]
fn planner_and_kinematics_step_in_one_process_from_recorded_inputs() {
    let c = config("loc");
    let test = Ipc::<local::Service>::create(&c.prefix, &c.ipc_dir, "test").unwrap();
    let mut ops = test.publisher::<OperatorCommand>().unwrap();
    let mut servos = test.publisher::<ServoState>().unwrap();
    let mut plans_seen = test.subscriber::<Plan>(64).unwrap();
    let mut targets_seen = test.subscriber::<JointTargets>(64).unwrap();
    let mut curves_seen = test.subscriber::<TargetCurve>(2).unwrap();

    let pctx = ctx(&c, "planner");
    let kctx = ctx(&c, "kinematics");
    let mut planner = PlannerProcess::<local::Service>::new(&pctx, NoArgs {}).unwrap();
    let mut kin =
        KinematicsProcess::<local::Service>::new(&kctx, KinematicsArgs::default()).unwrap();
    let ready = ServoState {
        units: 11,
        ..Default::default()
    };
    let mut command = OperatorCommand {
        head_speed_m_s: 0.05,
        enable: 1,
        connected: 1,
        source: 1,
        ..Default::default()
    };
    let mut reference = Kinematics::new(c.robot, c.kinematics.fit);
    let mut plans = vec![];
    let mut targets = vec![];
    for tick in 0..60 {
        // The operator lets go of the dead-man button for ticks 30..40.
        command.enable = !(30..40).contains(&tick) as u8;
        ops.send(&command).unwrap();
        servos.send(&ready).unwrap();
        planner.step(&pctx).unwrap();
        kin.step(&kctx).unwrap();
        if let Some(curve) = curves_seen.latest().unwrap() {
            reference.set_curve(&curve).unwrap();
        }
        plans_seen.drain(|p| plans.push(*p)).unwrap();
        targets_seen.drain(|t| targets.push(*t)).unwrap();
    }
    assert_eq!(plans.len(), 60, "a plan every tick");
    assert_eq!(targets.len(), 60, "joint targets for every plan");
    for (p, t) in plans.iter().zip(&targets) {
        assert_eq!(t.header.tick, p.header.tick);
        let mut expect = reference.targets(p).unwrap();
        // The stamps are the process's own; everything computed must be bit-identical.
        expect.header = t.header;
        expect.plan_received_ns = t.plan_received_ns;
        assert_eq!(*t, expect, "tick {}", p.header.tick);
    }
    let held: Vec<_> = plans.iter().map(|p| p.hold().unwrap()).collect();
    assert!(
        held[..30].iter().all(|h| *h == HoldReason::None),
        "{held:?}"
    );
    assert!(
        held[30..40].iter().all(|h| *h == HoldReason::NotEnabled),
        "{held:?}"
    );
    assert_eq!(plans[35].head_rate_m_s, 0.0, "released dead-man: no motion");
    assert!(
        plans[59].head_s_m > plans[29].head_s_m,
        "moving again after release"
    );
    assert_eq!(planner.last_plan().header.tick, plans[59].header.tick);
}

#[test]
fn the_planner_holds_while_the_servos_are_in_their_safe_state() {
    let c = config("los");
    let test = Ipc::<local::Service>::create(&c.prefix, &c.ipc_dir, "test").unwrap();
    let mut ops = test.publisher::<OperatorCommand>().unwrap();
    let mut servos = test.publisher::<ServoState>().unwrap();
    let pctx = ctx(&c, "planner");
    let mut planner = PlannerProcess::<local::Service>::new(&pctx, NoArgs {}).unwrap();
    let command = OperatorCommand {
        head_speed_m_s: 0.05,
        enable: 1,
        connected: 1,
        ..Default::default()
    };
    let safe = ServoState {
        units: 11,
        safe_state: 1,
        ..Default::default()
    };
    for _ in 0..10 {
        ops.send(&command).unwrap();
        servos.send(&safe).unwrap();
        planner.step(&pctx).unwrap();
        assert_eq!(planner.last_plan().hold(), Ok(HoldReason::RobotSafe));
        assert_eq!(planner.last_plan().head_rate_m_s, 0.0);
    }
}
