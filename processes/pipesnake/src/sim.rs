//! `pipesnake sim export`: the physics plant's model of a scenario, written out so that a user
//! can look at robot and pipe in MuJoCo's own viewer — the same model `--driver physics` runs.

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
