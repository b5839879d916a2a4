//! The servo contract's conformance suite against the kinematic simulator.

use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::Route;
use pipesnake_control::scheduler::{Plan, SchedulerParams};
use pipesnake_servo::conformance::Rig;
use pipesnake_servo::ServoLimits;
use pipesnake_simulator::Sim;
use pipesnake_types::codes::Backend;
use pipesnake_types::config::{Role, ServoContractConfig, SimulatorConfig};

const STALE_AFTER_NS: u64 = 50_000_000;

struct SimRig {
    sim: Sim,
    now_ns: u64,
}

impl SimRig {
    fn new() -> Self {
        let robot = RobotParams::default();
        let d = Route::paper_case1().design(&robot).unwrap();
        let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let start = Plan::initial(&p, &d.regions, 1.95).unwrap();
        SimRig {
            sim: Sim::new(
                robot,
                d,
                SimulatorConfig::default(),
                pipesnake_control::fit::Fit::Paper,
                &start,
                STALE_AFTER_NS,
            ),
            now_ns: 0,
        }
    }
}

impl Rig for SimRig {
    type Backend = Sim;
    fn backend(&mut self) -> &mut Sim {
        &mut self.sim
    }
    fn units(&self) -> usize {
        11
    }
    fn expected_backend(&self) -> Backend {
        Backend::Kinematic
    }
    fn limits(&self) -> ServoLimits {
        ServoLimits::for_robot(
            &RobotParams::default(),
            ServoContractConfig::default().joint_speed_limit_rad_s,
        )
    }
    fn resolution_rad(&self) -> f64 {
        self.sim.resolution_rad()
    }
    fn speed_resolution_rad_s(&self) -> f64 {
        // The kinematic simulator reports the speeds it applies, exactly.
        0.0
    }
    fn stale_after_s(&self) -> f64 {
        STALE_AFTER_NS as f64 * 1e-9
    }
    fn advance(&mut self, dt_s: f64) {
        // The model integrates inside its cycle; only the rig's clock moves.
        self.now_ns += (dt_s * 1e9) as u64;
    }
    fn plant_time_s(&self) -> f64 {
        self.now_ns as f64 * 1e-9
    }
    fn silence(&mut self, role: Role) {
        self.sim.silence(role, true, self.now_ns);
    }
}

pipesnake_servo::conformance_tests!(SimRig::new());
