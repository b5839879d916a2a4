//! The path to real hardware: Dynamixel MX-64 servos on one RS-485 bus.
//!
//! Layers: [`protocol`] (packets of both protocols, checked against every vector of
//! `reference/dynamixel-vectors.md`), [`table`] (MX-64 control tables and units), [`bus`] (one
//! transaction with computed timeouts and per-servo faults, over any [`bus::Port`]), [`driver`]
//! (start-up and the per-tick bus cycle), [`emulator`] and [`pty`] (a robot's worth of MX-64s
//! on a pseudo-terminal, for tests and `pipesnake dxl emulate`).

#![warn(missing_docs)]

pub mod bus;
pub mod driver;
pub mod emulator;
pub mod protocol;
pub mod pty;
pub mod table;
