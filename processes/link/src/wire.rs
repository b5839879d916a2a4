//! What crosses the link, and the rule that keeps a late command from driving the robot.
//!
//! # Bytes
//! Every message crosses as postcard (serde, little-endian varints; f64 bit for bit, NaN
//! included) with its versioned type name (`pipesnake/Plan/v6`) as the sample's attachment, so
//! a station and a robot of different message versions refuse each other's messages by name
//! instead of misreading them. Key expressions are `<namespace>/<topic>` (`pipesnake/plan`),
//! `<namespace>/ping` for the robot's pings.
//!
//! # The age of a command, in the robot's clock
//! The two machines' clocks are unrelated (CLOCK_MONOTONIC on each), so a station's stamp says
//! nothing about a command's age on the robot. The robot link instead sends a ping with its own
//! stamp t₁ every 1/`ping_hz`; the station remembers the newest ping and when it read it (t₂,
//! station clock), and sends each command, made by its input at t_c (station clock), with t₁
//! and h = t_c − t₂ (signed: negative for a command made before that ping was read). The ping
//! was read after it was sent, robot(t₂) ≥ t₁, so in the robot's clock
//!
//! ```text
//!   robot(t_c) = robot(t₂) + (t_c − t₂) ≥ t₁ + h            (clock rates equal to ~1e-4)
//! ```
//!
//! and `origin = t₁ + h` is never later than the moment the operator's input made the command:
//! its age on the robot, now − origin, is never less than its real age, whatever the link did
//! with it (queued it behind a retransmission, delivered it after a cut). The bound is
//! pessimistic by the ping's own trip from robot to station. [`admit`] refuses a command older
//! than the operator's deadline; the planner, which judges every command's freshness by
//! `origin_stamp_ns`, ages an admitted one out at the same deadline. A station that reads t₂
//! late (after the ping arrived) only makes h smaller: still a lower bound.

use pipesnake_types::messages::{Checked, OperatorCommand};
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::fmt;

/// The robot's ping: its own clock when it sent it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ping {
    /// Counts from 1 in each life of the robot link.
    pub seq: u64,
    /// The robot's CLOCK_MONOTONIC at sending, ns.
    pub stamp_ns: u64,
}

/// The type name a ping carries as its attachment.
pub const PING_TYPE: &str = "pipesnake/link/Ping/v1";
/// The type name a carried command carries as its attachment.
pub const CARRIED_TYPE: &str = "pipesnake/link/Carried/v1";

/// An operator command as it crosses to the robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Carried {
    /// The newest ping the station had when it sent the command: its `stamp_ns` (robot clock).
    pub ping_stamp_ns: u64,
    /// From the station reading that ping to its input making the command, ns (station clock;
    /// negative when the command was made first).
    pub held_ns: i64,
    /// The station's own stamp of the command (its clock), ns.
    pub station_stamp_ns: u64,
    /// The command as the station's input made it.
    pub command: OperatorCommand,
}

/// A message that could not be read.
#[derive(Debug, Clone, PartialEq)]
pub enum WireError {
    /// Its attachment names another type (another message version, or another topic's).
    WrongType {
        /// The type name expected.
        expected: &'static str,
        /// What the attachment said (`none` when there was none).
        found: String,
    },
    /// The bytes do not decode as that type.
    Malformed(String),
    /// It decodes but a field is out of range.
    Invalid(String),
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WireError::WrongType { expected, found } => {
                write!(f, "a {found} where a {expected} was expected")
            }
            WireError::Malformed(e) => write!(f, "malformed: {e}"),
            WireError::Invalid(e) => write!(f, "invalid: {e}"),
        }
    }
}

impl std::error::Error for WireError {}

/// The bytes of `v`.
pub fn encode<T: Serialize>(v: &T) -> Vec<u8> {
    // Serialising plain structs of numbers and arrays into a Vec cannot fail.
    postcard::to_stdvec(v).unwrap_or_default()
}

/// `bytes` as a `T` named `type_name`, checked against the name in `attachment`.
pub fn decode<T: DeserializeOwned>(
    type_name: &'static str,
    attachment: Option<&[u8]>,
    bytes: &[u8],
) -> Result<T, WireError> {
    if attachment != Some(type_name.as_bytes()) {
        return Err(WireError::WrongType {
            expected: type_name,
            found: attachment
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .unwrap_or_else(|| "none".into()),
        });
    }
    postcard::from_bytes(bytes).map_err(|e| WireError::Malformed(e.to_string()))
}

/// A message of the stack as `T`, checked by its own range checks too.
pub fn decode_checked<T: DeserializeOwned + Checked>(
    type_name: &'static str,
    attachment: Option<&[u8]>,
    bytes: &[u8],
) -> Result<T, WireError> {
    let v: T = decode(type_name, attachment, bytes)?;
    v.check().map_err(WireError::Invalid)?;
    Ok(v)
}

/// The pings this life of the robot link has sent: a carried command must name one of them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PingsSent {
    /// The first one's stamp, ns (0: none yet).
    pub first_ns: u64,
    /// The newest one's stamp, ns.
    pub newest_ns: u64,
}

impl PingsSent {
    /// Records a ping sent at `stamp_ns`.
    pub fn sent(&mut self, stamp_ns: u64) {
        if self.first_ns == 0 {
            self.first_ns = stamp_ns;
        }
        self.newest_ns = stamp_ns;
    }
}

/// Why the robot did not pass a carried command on.
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    /// Older than the deadline by the bound of the module docs.
    Late {
        /// Its age bound, ns.
        age_ns: u64,
    },
    /// It names a ping this life of the robot link never sent (from before the link restarted).
    UnknownPing,
    /// It could not be read.
    Unreadable(WireError),
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Refusal::Late { age_ns } => write!(
                f,
                "late: up to {:.1} ms old on arrival",
                *age_ns as f64 * 1e-6
            ),
            Refusal::UnknownPing => {
                f.write_str("it answers a ping this link never sent (from before a restart)")
            }
            Refusal::Unreadable(e) => write!(f, "unreadable: {e}"),
        }
    }
}

/// The robot's rule for a carried command arriving at `now_ns`: the command to publish, its
/// `origin_stamp_ns` the lower bound t₁ + h of the module docs, or why not. An emergency stop
/// is passed on whatever its age (stopping is always safe), stamped `now_ns`, so that the
/// planner latches it at once.
pub fn admit(
    c: &Carried,
    now_ns: u64,
    pings: PingsSent,
    deadline_ns: u64,
) -> Result<OperatorCommand, Refusal> {
    c.command
        .check()
        .map_err(|e| Refusal::Unreadable(WireError::Invalid(e)))?;
    let mut cmd = c.command;
    cmd.station_stamp_ns = c.station_stamp_ns;
    cmd.header.seq = 0;
    cmd.header.stamp_ns = 0;
    if c.command.estop != 0 {
        cmd.header.origin_stamp_ns = now_ns;
        return Ok(cmd);
    }
    if pings.first_ns == 0 || c.ping_stamp_ns < pings.first_ns || c.ping_stamp_ns > pings.newest_ns
    {
        return Err(Refusal::UnknownPing);
    }
    let origin = (c.ping_stamp_ns as i128 + c.held_ns as i128).clamp(0, now_ns as i128) as u64;
    let age_ns = now_ns - origin;
    if age_ns > deadline_ns {
        return Err(Refusal::Late { age_ns });
    }
    cmd.header.origin_stamp_ns = origin;
    Ok(cmd)
}

/// The station's memory of the robot's newest ping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NewestPing {
    /// The ping, with the station's clock when it was read (t₂), ns; none before the first.
    pub ping: Option<(Ping, u64)>,
}

impl NewestPing {
    /// Records `ping`, read at `read_ns` (station clock); an older ping than the newest (a
    /// reordering) is ignored, a ping of a restarted robot link (its count started again)
    /// replaces it.
    pub fn record(&mut self, ping: Ping, read_ns: u64) {
        match self.ping {
            Some((p, _)) if ping.seq <= p.seq && ping.stamp_ns <= p.stamp_ns => {}
            _ => self.ping = Some((ping, read_ns)),
        }
    }

    /// `command` (its `header.stamp_ns` when the station's input made it) as it crosses; none
    /// before the first ping (the robot could not judge its age).
    pub fn carry(&self, command: &OperatorCommand) -> Option<Carried> {
        let (ping, read_ns) = self.ping?;
        Some(Carried {
            ping_stamp_ns: ping.stamp_ns,
            held_ns: (command.header.stamp_ns as i128 - read_ns as i128)
                .clamp(i64::MIN as i128, i64::MAX as i128) as i64,
            station_stamp_ns: command.header.stamp_ns,
            command: *command,
        })
    }

    /// Time since the newest ping was read, ns (none before the first).
    pub fn since_ns(&self, now_ns: u64) -> Option<u64> {
        self.ping.map(|(_, at)| now_ns.saturating_sub(at))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn command(enable: u8, estop: u8) -> OperatorCommand {
        let mut c = OperatorCommand {
            enable,
            estop,
            connected: 1,
            head_speed_m_s: if enable != 0 { 0.05 } else { 0.0 },
            ..Default::default()
        };
        c.header.stamp_ns = 777 * MS;
        c.header.seq = 9;
        c
    }

    /// The robot sends pings, the station answers one with a command after a one-way delay
    /// each way: the bound never says younger than the truth, and is pessimistic by the ping's
    /// trip alone.
    #[test]
    fn the_age_bound_is_never_younger_than_the_truth() {
        // Station clock = robot clock + 5 s (unrelated clocks). Robot → station 7 ms,
        // station → robot 11 ms; the station holds the ping 3 ms before it sends a command.
        let offset = 5_000 * MS;
        let mut pings = PingsSent::default();
        pings.sent(100 * MS);
        pings.sent(110 * MS);
        let mut station = NewestPing::default();
        station.record(
            Ping {
                seq: 2,
                stamp_ns: 110 * MS,
            },
            110 * MS + 7 * MS + offset,
        );
        let mut made = command(1, 0);
        made.header.stamp_ns = 110 * MS + 10 * MS + offset;
        let carried = station.carry(&made).unwrap();
        assert_eq!(carried.held_ns, 3 * MS as i64);
        let arrival = 120 * MS + 11 * MS; // robot clock
        let cmd = admit(&carried, arrival, pings, 250 * MS).unwrap();
        let true_send = 120 * MS;
        assert!(cmd.header.origin_stamp_ns <= true_send);
        // Pessimistic by exactly the ping's 7 ms trip.
        assert_eq!(true_send - cmd.header.origin_stamp_ns, 7 * MS);
        assert_eq!(cmd.station_stamp_ns, made.header.stamp_ns);
        assert_eq!((cmd.header.seq, cmd.header.stamp_ns), (0, 0));
        assert_eq!(cmd.enable, 1);
        // A command its input made before the station read that ping (2 ms before): h < 0,
        // and the bound is still earlier than the making.
        made.header.stamp_ns = 110 * MS + 5 * MS + offset;
        let carried = station.carry(&made).unwrap();
        assert_eq!(carried.held_ns, -2 * MS as i64);
        let cmd = admit(&carried, 126 * MS, pings, 250 * MS).unwrap();
        assert!(cmd.header.origin_stamp_ns <= 115 * MS);
        assert_eq!(cmd.header.origin_stamp_ns, 108 * MS);
    }

    #[test]
    fn a_command_delivered_late_is_refused_with_its_age() {
        let mut pings = PingsSent::default();
        pings.sent(1_000 * MS);
        let mut station = NewestPing::default();
        station.record(
            Ping {
                seq: 1,
                stamp_ns: 1_000 * MS,
            },
            42 * MS,
        );
        let mut made = command(1, 0);
        made.header.stamp_ns = 44 * MS;
        let carried = station.carry(&made).unwrap();
        // Held back 400 ms by the link (a retransmission, a cut): refused at a 250 ms deadline.
        let e = admit(&carried, 1_402 * MS, pings, 250 * MS).unwrap_err();
        assert_eq!(e, Refusal::Late { age_ns: 400 * MS });
        assert!(e.to_string().contains("400.0 ms"), "{e}");
        // The same command on time passes.
        assert!(admit(&carried, 1_100 * MS, pings, 250 * MS).is_ok());
    }

    #[test]
    fn an_emergency_stop_crosses_whatever_its_age() {
        let mut pings = PingsSent::default();
        pings.sent(1_000 * MS);
        let carried = Carried {
            ping_stamp_ns: 1_000 * MS,
            held_ns: 0,
            station_stamp_ns: 5,
            command: command(0, 1),
        };
        let cmd = admit(&carried, 9_000 * MS, pings, 250 * MS).unwrap();
        assert_eq!((cmd.estop, cmd.header.origin_stamp_ns), (1, 9_000 * MS));
    }

    #[test]
    fn a_command_that_answers_no_ping_of_this_link_is_refused() {
        let mut pings = PingsSent::default();
        let c = |ping_stamp_ns| Carried {
            ping_stamp_ns,
            held_ns: 0,
            station_stamp_ns: 0,
            command: command(1, 0),
        };
        assert_eq!(
            admit(&c(50 * MS), 60 * MS, pings, 250 * MS),
            Err(Refusal::UnknownPing)
        );
        pings.sent(100 * MS);
        pings.sent(110 * MS);
        // From before this life's first ping (the robot link restarted), or from the future.
        assert_eq!(
            admit(&c(50 * MS), 120 * MS, pings, 250 * MS),
            Err(Refusal::UnknownPing)
        );
        assert_eq!(
            admit(&c(115 * MS), 120 * MS, pings, 250 * MS),
            Err(Refusal::UnknownPing)
        );
        // A held time that would put the command after its own arrival is cut to the arrival.
        let mut late_clock = c(110 * MS);
        late_clock.held_ns = 1_000 * MS as i64;
        let cmd = admit(&late_clock, 120 * MS, pings, 250 * MS).unwrap();
        assert_eq!(cmd.header.origin_stamp_ns, 120 * MS);
    }

    #[test]
    fn a_command_out_of_range_is_refused_by_name() {
        let mut pings = PingsSent::default();
        pings.sent(100 * MS);
        let mut bad = command(1, 0);
        bad.head_speed_m_s = f64::NAN;
        let c = Carried {
            ping_stamp_ns: 100 * MS,
            held_ns: 0,
            station_stamp_ns: 0,
            command: bad,
        };
        let e = admit(&c, 101 * MS, pings, 250 * MS).unwrap_err();
        assert!(e.to_string().contains("head_speed_m_s"), "{e}");
    }

    #[test]
    fn the_station_keeps_the_newest_ping_and_follows_a_restarted_robot() {
        let mut s = NewestPing::default();
        assert!(
            s.carry(&command(1, 0)).is_none(),
            "no ping: nothing crosses"
        );
        s.record(
            Ping {
                seq: 5,
                stamp_ns: 500,
            },
            10,
        );
        s.record(
            Ping {
                seq: 4,
                stamp_ns: 400,
            },
            11,
        );
        assert_eq!(
            s.ping.unwrap().0.seq,
            5,
            "a reordered older ping is ignored"
        );
        // The robot link restarted: its count starts again, its clock goes on.
        s.record(
            Ping {
                seq: 1,
                stamp_ns: 900,
            },
            12,
        );
        assert_eq!(s.ping.unwrap().0.stamp_ns, 900);
        assert_eq!(s.since_ns(20), Some(8));
    }

    #[test]
    fn bytes_round_trip_and_a_wrong_type_is_named() {
        let c = Carried {
            ping_stamp_ns: 1,
            held_ns: 2,
            station_stamp_ns: 3,
            command: command(1, 0),
        };
        let bytes = encode(&c);
        let back: Carried = decode(CARRIED_TYPE, Some(CARRIED_TYPE.as_bytes()), &bytes).unwrap();
        assert_eq!(back, c);
        let e = decode::<Carried>(CARRIED_TYPE, Some(b"pipesnake/link/Carried/v0"), &bytes)
            .unwrap_err();
        assert!(e.to_string().contains("Carried/v0"), "{e}");
        let e = decode::<Carried>(CARRIED_TYPE, None, &bytes).unwrap_err();
        assert!(e.to_string().contains("none"), "{e}");
        let e = decode::<Carried>(CARRIED_TYPE, Some(CARRIED_TYPE.as_bytes()), &bytes[..5])
            .unwrap_err();
        assert!(matches!(e, WireError::Malformed(_)), "{e}");
    }
}
