//! What the in-process drives of the plant's tests share: one tick of the paper's joint targets
//! for a plan, through the plant, its ground truth back.

use pipesnake_control::joints;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::DesignedRoute;
use pipesnake_control::scheduler::Plan;
use pipesnake_physics::plant::Physics;
use pipesnake_servo::{Command, ServoBackend};
use pipesnake_types::messages::{GroundTruth, JointTargets};

/// Tick `tick` (of `dt_s`): `plan`'s targets by eq. 3 to `sim`, naming the yaw joints in
/// `braced_yaw` braced (the kinematics names `joints::braced_yaw_joints(plan)`), which must not
/// fail; the plant's ground truth after it.
pub fn track(
    sim: &mut Physics,
    d: &DesignedRoute,
    plan: &Plan,
    robot: &RobotParams,
    (tick, dt_s): (u64, f64),
    braced_yaw: u32,
) -> GroundTruth {
    let mut t = JointTargets::default();
    t.set_from_control(&joints::joint_targets(&d.curve, plan, robot));
    t.header.tick = tick;
    t.braced_yaw = braced_yaw;
    sim.cycle(Command::Track(&t), tick * (dt_s * 1e9) as u64, dt_s);
    assert!(sim.failure().is_none(), "{:?}", sim.failure());
    sim.ground_truth().unwrap()
}
