//! The path to real hardware: Dynamixel MX-64 servos on one RS-485 bus, as a library of its own
//! so that the servo-driver process, the `pipesnake dxl` tools and the benchmarks share it.
//!
//! Layers: [`protocol`] (packets of both protocols, checked against every vector of
//! `reference/dynamixel-vectors.md`), [`table`] (MX-64 control tables and units), [`bus`] (one
//! transaction with computed timeouts and per-servo faults, over any [`bus::Port`]),
//! [`emulator`] (a robot's worth of MX-64s), and two ports to it: [`pty`] (a pseudo-terminal,
//! opened by the real driver like a device; `pipesnake dxl emulate`) and [`mem`] (in memory,
//! for tests that step the bus cycle by cycle); [`bringup`] is what the `pipesnake dxl` bring-up
//! tools do on a bus.

#![warn(missing_docs)]

pub mod bringup;
pub mod bus;
pub mod emulator;
pub mod mem;
pub mod protocol;
pub mod pty;
pub mod table;
