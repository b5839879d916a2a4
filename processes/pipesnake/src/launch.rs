//! `pipesnake launch`: the stack of one config, supervised from its unit files where systemd is
//! not running, until Ctrl-C or a unit fails for good.

use crate::failure::{Failure, Result};
use crate::run::Driver;
use anyhow::anyhow;
use pipesnake_runtime::{signals, Ipc};
use pipesnake_supervisor::{load_units, sibling_bin_dir, Event, Supervisor, Unit};
use pipesnake_types::config::{PlantModel, StackConfig};
use pipesnake_types::scenario::Scenario;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// The unit that `driver` leaves out (the simulator and the servo-driver conflict).
pub fn skipped_unit(driver: Driver) -> &'static str {
    match driver {
        Driver::Sim | Driver::Physics => "pipesnake-servo-driver.service",
        Driver::Serial => "pipesnake-simulator.service",
    }
}

/// The unit of the live Foxglove server, started only when asked for.
pub const FOXGLOVE_UNIT: &str = "pipesnake-foxglove.service";

/// The unit of the link to the operator's station, started only when asked for.
pub const LINK_UNIT: &str = "pipesnake-link.service";

/// The operator's input.
pub const INPUT_UNIT: &str = "pipesnake-input.service";

/// The units of a stack on `driver`, with the Foxglove server when `foxglove` gives its address
/// (then set in `env` as `PIPESNAKE_FOXGLOVE_LISTEN`, which its unit passes to `--listen`), and
/// the link to a station when `link`.
pub fn stack_units(
    units: Vec<Unit>,
    driver: Driver,
    foxglove: Option<SocketAddr>,
    link: bool,
    env: &mut HashMap<String, String>,
) -> Vec<Unit> {
    if let Some(addr) = foxglove {
        env.insert("PIPESNAKE_FOXGLOVE_LISTEN".into(), addr.to_string());
    }
    units
        .into_iter()
        .filter(|u| u.name != skipped_unit(driver))
        .filter(|u| foxglove.is_some() || u.name != FOXGLOVE_UNIT)
        .filter(|u| link || u.name != LINK_UNIT)
        .collect()
}

/// The units of an operator's station: the input and the station's side of the link (the same
/// unit files as the robot's, run with the station's config).
pub fn station_units(units: &[Unit]) -> Vec<Unit> {
    units
        .iter()
        .filter(|u| u.name == INPUT_UNIT || u.name == LINK_UNIT)
        .cloned()
        .collect()
}

/// Supervises the stack of `config` until interrupted; a unit that fails for good fails it.
pub fn launch(
    config: &Path,
    units: Option<&Path>,
    driver: Driver,
    foxglove: Option<SocketAddr>,
) -> Result {
    let cfg = StackConfig::load(config).map_err(Failure::input)?;
    // The processes read the config itself: the plant it names must be the one asked for.
    let physics = cfg.simulator.model == PlantModel::Physics;
    if (driver == Driver::Physics) != physics && driver != Driver::Serial {
        return Err(Failure::input(format!(
            "{}: --driver {} but [simulator] model = \"{}\"; set model = \"{}\" in the config",
            config.display(),
            if driver == Driver::Physics {
                "physics"
            } else {
                "sim"
            },
            if physics { "physics" } else { "kinematic" },
            if driver == Driver::Physics {
                "physics"
            } else {
                "kinematic"
            },
        )));
    }
    if driver == Driver::Sim {
        crate::run::refuse_link_wise_on_the_kinematic_plant(&cfg)
            .map_err(|e| Failure::input(format!("{}: {e}", config.display())))?;
    }
    if let Some(s) = &cfg.scenario {
        let loaded = Scenario::load(s, &cfg.robot).map_err(Failure::input)?;
        if physics && driver == Driver::Physics {
            if let Some(why) = pipesnake_physics::model::rim_mismatch(&loaded.robot, &cfg.physics) {
                return Err(Failure::input(format!("{}: {why}", config.display())));
            }
        }
    }
    let config_abs = std::fs::canonicalize(config).unwrap_or_else(|_| PathBuf::from(config));
    let mut env: HashMap<String, String> = [(
        "PIPESNAKE_CONFIG".to_string(),
        config_abs.display().to_string(),
    )]
    .into();
    let units = stack_units(
        load_units(units)?,
        driver,
        foxglove,
        cfg.link.credentials_file.is_some(),
        &mut env,
    );
    // The notify sockets and the stack's lock: in the user's own runtime directory where there
    // is one, else in /tmp (created private and checked by the supervisor).
    let base = std::env::var_os("XDG_RUNTIME_DIR")
        .map(PathBuf::from)
        .filter(|d| d.is_absolute())
        .unwrap_or_else(std::env::temp_dir);
    let runtime = base.join(format!("pipesnake-launch-{}", cfg.prefix));
    // What processes of an earlier stack killed outright left in shared memory.
    let cleaned = Ipc::of(&cfg, "launch")?.cleanup_dead_nodes();
    if cleaned.removed + cleaned.failed > 0 {
        tracing::info!(
            removed = cleaned.removed,
            failed = cleaned.failed,
            "dead iceoryx2 nodes of an earlier stack"
        );
    }
    let mut sup = Supervisor::start(&units, env, Some(&sibling_bin_dir()?), &runtime)?;
    println!(
        "pipesnake stack up (prefix {}); Ctrl-C stops it",
        cfg.prefix
    );
    if let Some(addr) = foxglove {
        println!("Foxglove: open a connection to ws://{addr} (read-only)");
    }
    let mut failed = None;
    while !signals::terminating() && failed.is_none() {
        std::thread::sleep(std::time::Duration::from_millis(20));
        for ev in sup.poll() {
            match ev {
                Event::Failed { unit, reason } => failed = Some(format!("{unit} failed: {reason}")),
                other => tracing::info!("{other:?}"),
            }
        }
    }
    sup.stop_all();
    match failed {
        Some(f) => Err(Failure::Failed(anyhow!(f))),
        None => Ok(()),
    }
}
