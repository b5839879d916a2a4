//! The path to real hardware: Dynamixel MX-64 servos on one RS-485 bus.
//!
//! This crate so far holds the packet layer for both protocols ([`protocol`]), checked against
//! every vector of `reference/dynamixel-vectors.md`. The bus cycle (one SYNC_WRITE and one
//! BULK_READ / SYNC_READ per tick), start-up, fault accounting, the process and the pty bus
//! emulator build on it (issue 4).

#![warn(missing_docs)]

pub mod bus;
pub mod emulator;
pub mod protocol;
pub mod table;
