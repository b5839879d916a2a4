//! pipesnake-kinematics: the hot path. Its life: pin itself to its core, then wake on each plan
//! and publish its joint targets (eqs. 3–8) in the same tick, every plan in order. The step is
//! `pipesnake_kinematics::process`, the life cycle around it `pipesnake_runtime::process`.

use pipesnake_kinematics::process::KinematicsProcess;

fn main() -> std::process::ExitCode {
    pipesnake_runtime::process::main::<KinematicsProcess<iceoryx2::prelude::ipc::Service>>()
}
