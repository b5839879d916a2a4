//! `pipesnake station`: the operator's station on a machine of its own — the input (the
//! gamepad) and the station's side of the link to the robot, supervised from the same unit
//! files as the robot's stack, until Ctrl-C or a unit fails for good. Everything that keeps the
//! robot safe runs on the robot; a station that stops or loses the link leaves the robot held.

use crate::failure::{Failure, Result};
use crate::launch::station_units;
use anyhow::anyhow;
use pipesnake_runtime::signals;
use pipesnake_supervisor::{load_units, sibling_bin_dir, Event, Supervisor};
use pipesnake_types::config::{LinkRole, StackConfig};
use std::collections::HashMap;
use std::path::PathBuf;

/// What `pipesnake station` was given.
#[derive(Debug, Clone)]
pub struct StationArgs {
    /// The robot's link, HOST:PORT (or a Zenoh endpoint `tcp/HOST:PORT`).
    pub connect: String,
    /// The station's config, if any.
    pub config: Option<PathBuf>,
    /// Its password file, over the config's.
    pub password_file: Option<PathBuf>,
    /// Its user, over the config's.
    pub user: Option<String>,
    /// Unit files instead of the shipped ones.
    pub units: Option<PathBuf>,
}

/// The station's config: the file's (or the defaults, under the prefix `station`) with the
/// link's role, endpoint and keys from the flags; checked as the link process will check it.
pub fn station_config(a: &StationArgs) -> Result<StackConfig> {
    let mut cfg = match &a.config {
        Some(p) => StackConfig::load(p).map_err(Failure::input)?,
        None => StackConfig {
            prefix: "station".into(),
            ..Default::default()
        },
    };
    cfg.link.role = LinkRole::Station;
    let endpoint = if a.connect.starts_with("tcp/") {
        a.connect.clone()
    } else {
        format!("tcp/{}", a.connect)
    };
    cfg.link.connect = vec![endpoint];
    if let Some(p) = &a.password_file {
        cfg.link.password_file = Some(std::path::absolute(p).unwrap_or_else(|_| p.clone()));
    }
    if let Some(u) = &a.user {
        cfg.link.user = u.clone();
    }
    cfg.link.credentials_file = None;
    cfg.validate()
        .and_then(|_| cfg.link.for_role("link"))
        .map_err(|e| Failure::input(format!("pipesnake station: {e}")))?;
    if let Some(p) = &cfg.link.password_file {
        pipesnake_types::config::read_password(p).map_err(Failure::input)?;
    }
    Ok(cfg)
}

/// Runs the station until interrupted.
pub fn station(a: &StationArgs) -> Result {
    let cfg = station_config(a)?;
    let base = std::env::var_os("XDG_RUNTIME_DIR")
        .map(PathBuf::from)
        .filter(|d| d.is_absolute())
        .unwrap_or_else(std::env::temp_dir);
    let runtime = base.join(format!("pipesnake-station-{}", cfg.prefix));
    std::fs::create_dir_all(&runtime)
        .map_err(|e| Failure::input(format!("{}: {e}", runtime.display())))?;
    let config_path = runtime.join("station.toml");
    let text =
        toml::to_string(&cfg).map_err(|e| anyhow!("serialising the station's config: {e}"))?;
    std::fs::write(&config_path, text)
        .map_err(|e| Failure::input(format!("{}: {e}", config_path.display())))?;
    let units = station_units(&load_units(a.units.as_deref())?);
    let env: HashMap<String, String> = [(
        "PIPESNAKE_CONFIG".to_string(),
        config_path.display().to_string(),
    )]
    .into();
    let mut sup = Supervisor::start(&units, env, Some(&sibling_bin_dir()?), &runtime)?;
    println!(
        "pipesnake station up (prefix {}, input from the {}), linked to {}; Ctrl-C stops it",
        cfg.prefix,
        match cfg.input.source {
            pipesnake_types::config::InputSource::Gamepad => "gamepad",
            pipesnake_types::config::InputSource::Script => "scenario's script",
        },
        cfg.link.connect.join(", ")
    );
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
