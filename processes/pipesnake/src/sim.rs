//! `pipesnake sim export`: the physics plant's model of a scenario, written out so that a user
//! can look at robot and pipe in MuJoCo's own viewer — the same model `--driver physics` runs.
//! `pipesnake sim bench`: how fast that plant steps, a scenario driven through it in one thread
//! (the benchmark of the plant's real-time factor; `run` paces it to the wall clock instead).

use crate::failure::{Failure, Result};
use pipesnake_control::scheduler::{Plan, SchedulerParams};
use pipesnake_physics::plant::{start_model, Plant};
use pipesnake_physics::Model;
use pipesnake_types::config::StackConfig;
use pipesnake_types::scenario::Scenario;
use std::path::Path;

/// Generates the model of `scenario` (robot and `[physics]` from `config`), checks that MuJoCo
/// loads it, and writes it to `out`.
pub fn export(scenario: &Path, config: Option<&Path>, out: &Path) -> Result<Model> {
    let config = match config {
        Some(p) => StackConfig::load(p).map_err(Failure::input)?,
        None => StackConfig::default(),
    };
    let loaded = Scenario::load(scenario, &config.robot).map_err(Failure::input)?;
    let d = &loaded.designed;
    let params = SchedulerParams::for_route(
        &loaded.robot,
        d,
        config.planner.transition_rate_m_s,
        config.dt_s(),
    );
    let start = Plan::initial(&params, &d.regions, loaded.scenario.start.head_s_m)
        .map_err(|e| Failure::input(format!("{}: {e}", scenario.display())))?;
    let model = start_model(
        &loaded.robot,
        d,
        &config.physics,
        config.kinematics.fit,
        &start,
    )
    .map_err(|e| Failure::input(format!("{}: {e}", scenario.display())))?;
    Plant::new(&model, &config.physics)
        .map_err(|e| Failure::input(format!("{}: {e}", scenario.display())))?;
    std::fs::write(out, &model.xml)
        .map_err(|e| Failure::input(format!("{}: cannot write the model: {e}", out.display())))?;
    Ok(model)
}

/// What [`bench`] measured.
#[derive(Debug, Clone)]
pub struct BenchReport {
    /// Simulated time driven, s.
    pub simulated_s: f64,
    /// Control ticks driven.
    pub ticks: u64,
    /// Wall time of the whole loop (scheduler, fit, plant), s.
    pub wall_s: f64,
    /// Simulated seconds per wall second spent in MuJoCo's steps alone.
    pub plant_real_time_factor: f64,
    /// The plan reached the route's end with every module braced.
    pub reached_end: bool,
    /// Why the plant stopped, if it failed (an unstable step).
    pub failure: Option<String>,
}

/// Drives `scenario` through the physics plant in this thread as fast as it steps: each tick
/// the scripted operator's command, one scheduler step and the joint targets by the configured
/// fit (as planner and kinematics compute them), one plant cycle. Stops at `seconds` of
/// simulated time, at the scenario's time limit, when the plan has reached the route's end with
/// every module braced, or when the plant fails.
pub fn bench(scenario: &Path, config: Option<&Path>, seconds: Option<f64>) -> Result<BenchReport> {
    use pipesnake_control::fit::{scheduler_step, FitOn};
    use pipesnake_control::joints::targets;
    use pipesnake_control::scheduler::{Mode, Operator};
    use pipesnake_physics::plant::Physics;
    use pipesnake_servo::{Command, ServoBackend};
    use pipesnake_types::messages::{JointTargets, Plan as PlanMsg};

    let config = match config {
        Some(p) => StackConfig::load(p).map_err(Failure::input)?,
        None => StackConfig::default(),
    };
    if let Some(s) = seconds {
        if !(s.is_finite() && s > 0.0) {
            return Err(Failure::input(format!(
                "--seconds {s}: expected a positive time"
            )));
        }
    }
    let loaded = Scenario::load(scenario, &config.robot).map_err(Failure::input)?;
    let robot = loaded.robot;
    let d = loaded.designed.clone();
    let dt = config.dt_s();
    let params = SchedulerParams::for_route(&robot, &d, config.planner.transition_rate_m_s, dt);
    let mut plan = Plan::initial(&params, &d.regions, loaded.scenario.start.head_s_m)
        .map_err(|e| Failure::input(format!("{}: {e}", scenario.display())))?;
    let fit = config.kinematics.fit;
    let mut physics = Physics::new(
        robot,
        d.clone(),
        config.physics.clone(),
        config.simulator.ticks_per_turn,
        fit,
        &plan,
    )
    .map_err(|e| Failure::input(format!("{}: {e}", scenario.display())))?;
    let limit_s = seconds.unwrap_or(loaded.scenario.time_limit_s);
    let on = FitOn {
        fit,
        curve: &d.curve,
        contact_offset_m: d.curve_contact_offset_m,
    };
    let (mut targets_msg, mut plan_msg) = (JointTargets::default(), PlanMsg::default());
    let t0 = std::time::Instant::now();
    let mut tick: u64 = 0;
    let mut reached_end = false;
    while (tick as f64) * dt < limit_s {
        tick += 1;
        let step = loaded.scenario.operator.at(tick as f64 * dt);
        let moving = step.enable && !step.estop;
        let op = Operator {
            head_speed_m_s: if moving { step.head_speed_m_s } else { 0.0 },
            omega_add_rad_s: if moving { step.omega_add_rad_s } else { 0.0 },
        };
        plan = scheduler_step(on, &robot, &plan, &op, &d.regions, &params);
        plan_msg.set_from_control(&plan);
        plan_msg.header.tick = tick;
        physics.observe_plan(&plan_msg);
        targets_msg.set_from_control(&targets(
            fit,
            &d.curve,
            d.curve_contact_offset_m,
            &plan,
            &robot,
        ));
        targets_msg.header.tick = tick;
        physics.cycle(Command::Track(&targets_msg), tick * (dt * 1e9) as u64, dt);
        if physics.failure().is_some() {
            break;
        }
        if plan.head_s_m >= d.end_s_m - 1e-9
            && plan.mode[..plan.modules]
                .iter()
                .all(|m| *m == Mode::AntiSlip)
        {
            reached_end = true;
            if seconds.is_none() {
                break;
            }
        }
    }
    Ok(BenchReport {
        simulated_s: tick as f64 * dt,
        ticks: tick,
        wall_s: t0.elapsed().as_secs_f64(),
        plant_real_time_factor: physics.real_time_factor(),
        reached_end,
        failure: physics.failure(),
    })
}
