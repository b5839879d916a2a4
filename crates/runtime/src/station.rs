//! One machine playing both sides of the link to an operator's station (`pipesnake run
//! --station`, the latency bench's link variants): the robot's config made the robot side and
//! a station's config made from it, with a fresh password for user `station` in both key files.
//! Exists so that the run and the bench split a stack the same way.

use crate::Error;
use pipesnake_types::config::{LinkRole, StackConfig};
use std::net::SocketAddr;
use std::path::Path;

/// 16 random bytes as hex, from the kernel.
fn random_hex() -> Result<String, Error> {
    use std::io::Read;
    let mut b = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut b))
        .map_err(|e| Error::failed(format!("/dev/urandom: {e}")))?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// Writes a file only its owner can read (a key file).
pub fn write_private(path: &Path, text: &str) -> Result<(), Error> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let _ = std::fs::remove_file(path);
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .and_then(|mut f| f.write_all(text.as_bytes()))
        .map_err(|e| Error::failed(format!("{}: {e}", path.display())))
}

/// Makes `config` the robot's side, its link listening at `listen`, and returns the station's
/// (prefix `<robot's>st`, its link connecting to `connect`: `listen`, or a proxy in between).
/// The key files (`link-users`, `link-password`) go in `dir`, readable by the owner only.
pub fn split_for_station(
    config: &mut StackConfig,
    dir: &Path,
    listen: SocketAddr,
    connect: SocketAddr,
) -> Result<StackConfig, Error> {
    let password = random_hex()?;
    let users = dir.join("link-users");
    let password_file = dir.join("link-password");
    write_private(&users, &format!("station:{password}\n"))?;
    write_private(&password_file, &format!("{password}\n"))?;
    config.link.role = LinkRole::Robot;
    config.link.listen = vec![format!("tcp/{listen}")];
    config.link.credentials_file = Some(users);
    let mut station = config.clone();
    station.prefix = format!("{}st", config.prefix);
    station.link.role = LinkRole::Station;
    station.link.connect = vec![format!("tcp/{connect}")];
    station.link.user = "station".into();
    station.link.password_file = Some(password_file);
    station.link.credentials_file = None;
    station.planner.state_file = None;
    station.simulator.state_file = None;
    Ok(station)
}
