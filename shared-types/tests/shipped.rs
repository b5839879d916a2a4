//! Every shipped config and scenario parses and validates (openrr's `verify_sample_configs`),
//! and every shipped scenario, driven by its own scripted operator through the control core,
//! reaches the route's end with every fitting passed within its time limit.

use pipesnake_control::joints::joint_targets;
use pipesnake_control::scheduler::{step, Mode, Operator, Plan, SchedulerParams};
use pipesnake_types::config::StackConfig;
use pipesnake_types::scenario::Scenario;
use std::path::PathBuf;

fn deploy() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

#[test]
fn the_shipped_stack_config_is_valid() {
    let c = StackConfig::load(&deploy().join("stack.toml")).unwrap();
    assert_eq!(c.rate_hz, 100.0);
    assert_eq!(
        c.robot,
        pipesnake_control::robot::RobotParams {
            yaw_limit_rad: 2.618,
            pitch_limit_rad: 2.618,
            wheel_speed_limit_rad_s: 8.168,
            ..Default::default()
        }
    );
}

#[test]
fn every_shipped_scenario_completes_on_the_control_core() {
    let mut names = vec![];
    for entry in std::fs::read_dir(deploy().join("scenarios")).unwrap() {
        let path = entry.unwrap().path();
        let s = Scenario::load(&path, &Default::default()).unwrap_or_else(|e| panic!("{e}"));
        let d = &s.designed;
        let p = SchedulerParams::for_route(&s.robot, d, 0.02, 0.01);
        let mut plan = Plan::initial(&p, &d.regions, s.scenario.start.head_s_m).unwrap();
        let mut t = 0.0;
        loop {
            let done = plan.head_s_m >= d.end_s_m - 1e-9
                && plan.mode[..plan.modules]
                    .iter()
                    .all(|m| *m == Mode::AntiSlip)
                && plan.regions_passed(&d.regions, s.robot.link_length_m)
                    == d.regions.as_slice().len();
            if done {
                break;
            }
            assert!(
                t < s.scenario.time_limit_s,
                "{}: not finished within {} s",
                path.display(),
                s.scenario.time_limit_s
            );
            let st = s.scenario.operator.at(t);
            let op = if st.enable && !st.estop {
                Operator {
                    head_speed_m_s: st.head_speed_m_s,
                    omega_add_rad_s: st.omega_add_rad_s,
                }
            } else {
                Operator::default()
            };
            plan = step(&plan, &op, &d.regions, &p);
            let jt = joint_targets(&d.curve, &plan, &s.robot);
            assert!(!jt.any_clamped(), "{}: clamped at t = {t}", path.display());
            t += 0.01;
        }
        names.push(s.scenario.name.clone());
    }
    names.sort();
    assert_eq!(
        names,
        [
            "case1",
            "case2",
            "case3",
            "case3-wall",
            "case4",
            "case5",
            "case6",
            "case6-operator"
        ]
    );
}
