//! `pipesnake log export-urdf`: the robot of a stack config, or of the config a log recorded, as
//! URDF (`pipesnake_scene::urdf`), for ROS tools and Foxglove's URDF layer.

use crate::failure::{Failure, Result};
use pipesnake_log::{read, Record};
use pipesnake_scene::{urdf::urdf, Geometry};
use pipesnake_types::config::StackConfig;
use pipesnake_types::scenario::Scenario;
use std::path::Path;

/// The URDF of the robot of `log`'s recorded config (and scenario, which may bring its own
/// robot), or of `config`, or of the defaults.
pub fn export(log: Option<&Path>, config: Option<&Path>) -> Result<String> {
    let (cfg, scenario_robot) = match (log, config) {
        (Some(_), Some(_)) => {
            return Err(Failure::input(
                "give a log or --config, not both: a log carries its own config",
            ))
        }
        (Some(log), None) => {
            let (records, _) =
                read(log).map_err(|e| Failure::input(format!("{}: {e}", log.display())))?;
            let Some(Record::Meta {
                config, scenario, ..
            }) = records.iter().find(|r| matches!(r, Record::Meta { .. }))
            else {
                return Err(Failure::input(format!(
                    "{}: no run metadata (not a pipesnake log?)",
                    log.display()
                )));
            };
            let at = log.join("stack.toml");
            let cfg = StackConfig::parse(config, &at, Path::new(".")).map_err(Failure::input)?;
            let robot = if scenario.is_empty() {
                None
            } else {
                let at = log.join("scenario.toml");
                Some(
                    Scenario::parse(scenario, &at, &cfg.robot)
                        .map_err(Failure::input)?
                        .robot,
                )
            };
            (cfg, robot)
        }
        (None, Some(p)) => (StackConfig::load(p).map_err(Failure::input)?, None),
        (None, None) => (StackConfig::default(), None),
    };
    let robot = scenario_robot.unwrap_or(cfg.robot);
    Ok(urdf(
        "pipesnake",
        &robot,
        &Geometry::of(&robot, &cfg.physics),
    ))
}
