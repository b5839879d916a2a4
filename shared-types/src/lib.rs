//! The contract between pipesnake's processes: the fixed-layout messages every topic carries,
//! the service names they travel under, and the config and scenario files a user writes.
//!
//! Units and frames follow the conventions written once at the top of `pipesnake-control`
//! (SI units in names, body frame (e_r, e_p, e_y), joint angle = rotation of the link behind
//! relative to the link ahead, zero-based joint indices). Times are `CLOCK_MONOTONIC`
//! nanoseconds (`_ns`), comparable across the processes of one machine.

#![warn(missing_docs)]

pub mod codes;
pub mod config;
pub mod docs;
pub mod messages;
pub mod names;
pub mod scenario;

pub use pipesnake_control as control;

/// `CLOCK_MONOTONIC` now, ns: the clock every stamp in pipesnake is taken from.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
