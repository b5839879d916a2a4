//! Fault injection for the simulated backends: a servo made to stop answering, the way a dead
//! servo looks on a bus. Its reading freezes at its last answer, ages, goes stale once
//! `stale_after_ns` has passed, and each silent cycle counts a fault; every other servo reads
//! fresh. The kinematic simulator and the physics plant share it, so a silent servo means the
//! same in both (and what the Dynamixel driver reports for a servo that times out).

use pipesnake_control::MAX_UNITS;
use pipesnake_types::config::Role;
use pipesnake_types::messages::ServoReading;

/// A silenced servo: when it last answered, and what it said then (`present == 0`: not yet
/// read since it was silenced).
#[derive(Debug, Clone, Copy)]
struct Silent {
    since_ns: u64,
    reading: ServoReading,
}

/// The silenced servos of one backend and the faults counted per servo.
#[derive(Debug, Clone)]
pub struct Silencer {
    stale_after_ns: u64,
    /// Yaw, pitch, wheel by index.
    silent: [[Option<Silent>; MAX_UNITS]; 3],
    faults: [[u32; MAX_UNITS]; 3],
}

/// The silencer's table row and column of `role`.
fn slot(role: Role) -> (usize, usize) {
    match role {
        Role::Yaw(i) => (0, i),
        Role::Pitch(i) => (1, i),
        Role::Wheel(i) => (2, i),
    }
}

impl Silencer {
    /// No servo silent; a silenced one goes stale after `stale_after_ns`.
    pub fn new(stale_after_ns: u64) -> Self {
        Silencer {
            stale_after_ns,
            silent: [[None; MAX_UNITS]; 3],
            faults: [[0; MAX_UNITS]; 3],
        }
    }

    /// Makes the servo in `role` stop answering from the next reading on (`silent = false`:
    /// answering again).
    pub fn silence(&mut self, role: Role, silent: bool, now_ns: u64) {
        let (k, i) = slot(role);
        self.silent[k][i] = silent.then_some(Silent {
            since_ns: now_ns,
            reading: ServoReading::default(),
        });
    }

    /// What the servo in `role` reports at `now_ns` when it would have read `fresh`: `fresh`,
    /// or its last answer frozen and ageing while it is silent.
    pub fn read(&mut self, role: Role, fresh: ServoReading, now_ns: u64) -> ServoReading {
        let (k, i) = slot(role);
        match &mut self.silent[k][i] {
            None => ServoReading {
                faults: self.faults[k][i],
                ..fresh
            },
            Some(s) => {
                if s.reading.present == 0 {
                    // The first silent reading: its last answer is the one before.
                    s.reading = fresh;
                    s.since_ns = now_ns;
                }
                self.faults[k][i] += 1;
                let age_ns = now_ns.saturating_sub(s.since_ns);
                ServoReading {
                    age_ns,
                    stale: (age_ns > self.stale_after_ns) as u8,
                    faults: self.faults[k][i],
                    ..s.reading
                }
            }
        }
    }

    /// Faults counted over every servo.
    pub fn faults(&self) -> u64 {
        self.faults.iter().flatten().map(|&f| f as u64).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fresh(position_rad: f64) -> ServoReading {
        ServoReading {
            position_rad,
            present: 1,
            torque_on: 1,
            ..Default::default()
        }
    }

    #[test]
    fn a_silent_servo_freezes_ages_goes_stale_and_counts_faults() {
        let mut s = Silencer::new(50);
        assert_eq!(s.read(Role::Pitch(2), fresh(0.1), 0).position_rad, 0.1);
        s.silence(Role::Pitch(2), true, 0);
        let first = s.read(Role::Pitch(2), fresh(0.2), 10);
        assert_eq!((first.position_rad, first.age_ns, first.stale), (0.2, 0, 0));
        let later = s.read(Role::Pitch(2), fresh(0.3), 70);
        assert_eq!(
            (later.position_rad, later.age_ns, later.stale),
            (0.2, 60, 1)
        );
        assert_eq!(later.faults, 2);
        // Another servo, even of the same index, is unaffected.
        let other = s.read(Role::Yaw(2), fresh(0.4), 70);
        assert_eq!((other.position_rad, other.stale, other.faults), (0.4, 0, 0));
        s.silence(Role::Pitch(2), false, 80);
        let back = s.read(Role::Pitch(2), fresh(0.5), 90);
        assert_eq!((back.position_rad, back.stale, back.faults), (0.5, 0, 2));
        assert_eq!(s.faults(), 2);
    }
}
