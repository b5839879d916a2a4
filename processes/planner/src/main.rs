//! pipesnake-planner: the fixed-rate control tick. Its life: read the scenario's route, resume
//! from the state file if there is one, publish the curve; then each tick take the newest
//! operator command and servo state, advance the scheduler (eq. 2, §5.2), publish the plan and
//! save the state. The tick is `pipesnake_planner::process`, the life cycle around it
//! `pipesnake_runtime::process`.

use pipesnake_planner::process::PlannerProcess;

fn main() -> std::process::ExitCode {
    pipesnake_runtime::process::main::<PlannerProcess<iceoryx2::prelude::ipc::Service>>()
}
