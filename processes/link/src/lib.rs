//! The link between the robot's computer and the operator's station. In an inspection the
//! operator sits at a laptop at the end of the tether, not at the robot's computer: the
//! station runs the input (and the view), the robot runs planner, kinematics, servo backend and
//! logger, each side on its own iceoryx2 bus, and one `pipesnake-link` process on each side
//! carries an allow-listed set of topics between them over Zenoh.
//!
//! # Why Zenoh, and why this way
//! Zenoh (1.10, the `zenoh` crate) is what copper-rs and dora-rs carry robot data between
//! machines with: TCP with reconnection, priorities (an emergency stop overtakes telemetry),
//! user/password authentication in the handshake (HMAC of a nonce: the password never crosses).
//! iceoryx2 0.10's own link layer with a Zenoh carrier (`iceoryx2-link`) is a prototype that
//! carries a service as it is, without a place for the age rule below or an allow-list; here
//! the link is one process of ours whose every crossing message is decoded, range-checked and,
//! for commands, judged by its age. Only TCP and user/password are compiled in (no QUIC, TLS,
//! WebSocket or shared memory), which keeps the build small; encryption (TLS) is not in it.
//!
//! # Safety stays on the robot
//! * Every command's age is bounded in the robot's own clock ([`wire`]): a command the link
//!   delivers late is refused, an admitted one carries the bound as `origin_stamp_ns`, by which
//!   the planner ages it out at the operator's deadline. A cut or stalled link therefore
//!   becomes the planner's "no fresh operator command" hold within the deadline, whatever Zenoh
//!   notices of it and when.
//! * An emergency stop crosses on its own publisher at Zenoh's real-time priority, express, and
//!   is passed on whatever its age; the planner latches it.
//! * The robot side listens only on its configured endpoints, with multicast and gossip
//!   scouting off, and admits only peers in its credentials file: a peer without them fails the
//!   handshake and its samples never arrive.
//! * Only `to_robot`'s topics (the operator's commands and route choices) cross in; only
//!   `to_station`'s go out.

#![warn(missing_docs)]

pub mod process;
pub mod wire;

use pipesnake_types::config::{read_credentials, read_password, LinkConfig, LinkRole};

/// Why the link cannot start.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkError {
    /// A key file cannot be used: which file, what is wrong.
    KeyFile(String),
    /// Zenoh refused its config or could not open (its message passed on).
    Zenoh(String),
}

impl std::fmt::Display for LinkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LinkError::KeyFile(m) => f.write_str(m),
            LinkError::Zenoh(m) => write!(f, "zenoh: {m}"),
        }
    }
}

impl std::error::Error for LinkError {}

/// The Zenoh config of one side of the link (checked by [`LinkConfig::for_role`] first):
/// peer mode, multicast and gossip scouting off, the robot listening only on `listen` with the
/// credentials file as Zenoh's user/password dictionary, the station connecting to `connect`
/// (and retrying for as long as it runs) with its user and password. The lease is 1 s, so a
/// dead TCP connection is closed and re-dialled within about a second.
pub fn zenoh_config(link: &LinkConfig) -> Result<zenoh::Config, LinkError> {
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| LinkError::Zenoh(format!("{key} = {value}: {e}")))
    };
    set("mode", json("peer"))?;
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    // Open returns at once instead of waiting half a second for a first connection (the
    // station keeps dialling in the background; the robot side only listens).
    set("scouting/delay", "0".into())?;
    set("transport/link/tx/lease", "1000".into())?;
    set("transport/link/tx/keep_alive", "4".into())?;
    match link.role {
        LinkRole::Robot => {
            let Some(file) = &link.credentials_file else {
                return Err(LinkError::KeyFile("no credentials file".into()));
            };
            read_credentials(file).map_err(LinkError::KeyFile)?;
            set("listen/endpoints", json(&link.listen))?;
            set("connect/endpoints", "[]".into())?;
            set(
                "transport/auth/usrpwd/dictionary_file",
                json(&file.display().to_string()),
            )?;
        }
        LinkRole::Station => {
            let Some(file) = &link.password_file else {
                return Err(LinkError::KeyFile("no password file".into()));
            };
            let password = read_password(file).map_err(LinkError::KeyFile)?;
            set("listen/endpoints", "[]".into())?;
            set("connect/endpoints", json(&link.connect))?;
            set("connect/timeout_ms", "-1".into())?;
            set("connect/exit_on_failure", "false".into())?;
            set(
                "connect/retry",
                "{period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2.0}".into(),
            )?;
            set("transport/auth/usrpwd/user", json(&link.user))?;
            set("transport/auth/usrpwd/password", json(&password))?;
        }
    }
    Ok(c)
}

/// JSON text of a value the config is built from.
fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("pipesnake-link-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn each_side_gets_its_zenoh_config() {
        let mut robot = LinkConfig {
            credentials_file: Some(file("users2", "station:s3cret\n")),
            ..Default::default()
        };
        let c = zenoh_config(&robot).unwrap();
        let text = format!("{c}");
        assert!(text.contains("7447"), "{text}");
        robot.credentials_file = Some(file("users3", "broken\n"));
        assert!(matches!(zenoh_config(&robot), Err(LinkError::KeyFile(_))));
        let station = LinkConfig {
            role: LinkRole::Station,
            connect: vec!["tcp/127.0.0.1:7448".into()],
            password_file: Some(file("pw2", "hunter2\n")),
            ..Default::default()
        };
        let text = format!("{}", zenoh_config(&station).unwrap());
        assert!(text.contains("7448"), "{text}");
    }
}
