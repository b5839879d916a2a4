//! systemd's notification protocol (sd_notify): `READY=1` once a process serves, `WATCHDOG=1`
//! while it is alive, `STATUS=` for humans, `STOPPING=1` on the way out. Messages go as one
//! datagram to the Unix socket named by `$NOTIFY_SOCKET` (a leading `@` is the abstract
//! namespace), which systemd or `pipesnake launch` provides; without it they are no-ops.

use std::os::unix::net::UnixDatagram;
use std::time::Duration;

/// A connection to the service manager, if there is one.
pub struct Notifier {
    socket: Option<(UnixDatagram, std::os::unix::net::SocketAddr)>,
    watchdog: Option<Duration>,
    last_ping_ns: u64,
}

impl Notifier {
    /// Reads `$NOTIFY_SOCKET` and `$WATCHDOG_USEC`.
    pub fn from_env() -> Notifier {
        let socket = std::env::var("NOTIFY_SOCKET").ok().and_then(|path| {
            let addr = if let Some(name) = path.strip_prefix('@') {
                use std::os::linux::net::SocketAddrExt;
                std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).ok()?
            } else {
                std::os::unix::net::SocketAddr::from_pathname(&path).ok()?
            };
            let sock = UnixDatagram::unbound().ok()?;
            Some((sock, addr))
        });
        let watchdog = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|v| v.parse::<u64>().ok())
            .filter(|&us| us > 0)
            .map(Duration::from_micros);
        Notifier {
            socket,
            watchdog,
            last_ping_ns: 0,
        }
    }

    /// Sends a raw notification (e.g. `"READY=1\nSTATUS=serving"`).
    pub fn send(&self, message: &str) {
        if let Some((sock, addr)) = &self.socket {
            if let Err(e) = sock.send_to_addr(message.as_bytes(), addr) {
                tracing::warn!("sd_notify {message:?} failed: {e}");
            }
        }
    }

    /// Reports readiness.
    pub fn ready(&self, status: &str) {
        self.send(&format!(
            "READY=1\nSTATUS={status}\nMAINPID={}",
            std::process::id()
        ));
    }

    /// Reports a status line.
    pub fn status(&self, status: &str) {
        self.send(&format!("STATUS={status}"));
    }

    /// Pings the watchdog if half its interval has passed since the last ping (call every loop).
    pub fn watchdog(&mut self, now_ns: u64) {
        if let Some(w) = self.watchdog {
            if now_ns.saturating_sub(self.last_ping_ns) >= w.as_nanos() as u64 / 2 {
                self.last_ping_ns = now_ns;
                self.send("WATCHDOG=1");
            }
        }
    }

    /// Reports that the process is stopping.
    pub fn stopping(&self) {
        self.send("STOPPING=1");
    }
}
