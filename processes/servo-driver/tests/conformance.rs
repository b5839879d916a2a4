//! The servo contract's conformance suite against the Dynamixel driver: over an in-memory port
//! to the bus emulator (the driver's bytes, stepped cycle by cycle) and over a real pty (the
//! driver opening a serial device, the emulator answering from its own thread), both protocols;
//! servo time is the suite's on both.

use pipesnake_dynamixel::bus::{Bus, Port};
use pipesnake_dynamixel::emulator::{Emulator, Faults};
use pipesnake_dynamixel::mem::{EmulatorHandle, EmulatorPort};
use pipesnake_dynamixel::pty;
use pipesnake_dynamixel::table::{Protocol, RAD_PER_TICK};
use pipesnake_servo::conformance::Rig;
use pipesnake_servo::ServoLimits;
use pipesnake_servo_driver::driver::Driver;
use pipesnake_types::codes::Backend;
use pipesnake_types::config::{DriverConfig, Role, ServoContractConfig, ServoSpec, StackConfig};
use std::sync::{Arc, Mutex};
use std::time::Duration;

const STALE_AFTER: Duration = Duration::from_millis(50);

fn specs() -> Vec<ServoSpec> {
    DriverConfig::default().resolved("driver", 11).unwrap()
}

fn limits() -> ServoLimits {
    let c = StackConfig::default();
    ServoLimits::for_robot(
        &c.robot,
        ServoContractConfig::default().joint_speed_limit_rad_s,
    )
}

fn id_of(role: Role) -> u8 {
    specs().iter().find(|s| s.role == role).unwrap().id
}

/// The emulator behind the driver. Its servos move only when the suite advances them, over the
/// in-memory port and over the pty alike (the pty's clock is manual), so no assertion depends on
/// how loaded the machine is.
enum Clock {
    /// Over an in-memory port.
    Stepped(EmulatorHandle),
    /// Over a pty: the driver's bytes cross a real pseudo-terminal.
    Pty(Arc<Mutex<Emulator>>),
}

/// The driver on a port to the bus emulator, both protocols.
struct DriverRig<P: Port> {
    driver: Driver<P>,
    /// rad/s per present-speed unit of the bus's protocol.
    speed_unit_rad_s: f64,
    clock: Clock,
    /// Time the emulator has been advanced by, s.
    plant_s: f64,
}

fn rig<P: Port>(mut bus: Bus<P>, margin_us: u64, clock: Clock) -> DriverRig<P> {
    bus.margin_us = margin_us;
    DriverRig {
        speed_unit_rad_s: pipesnake_dynamixel::table::speed_unit_rad_s(bus.protocol),
        driver: Driver::new(bus, &specs(), 11, STALE_AFTER),
        clock,
        plant_s: 0.0,
    }
}

fn emulator(protocol: Protocol) -> Emulator {
    let ids: Vec<u8> = specs().iter().map(|s| s.id).collect();
    Emulator::new(protocol, &ids)
}

/// The driver over an in-memory port.
fn memory(protocol: Protocol) -> DriverRig<EmulatorPort> {
    let (port, emu) = EmulatorPort::new(emulator(protocol));
    rig(
        Bus::new(port, protocol, 1_000_000),
        200,
        Clock::Stepped(emu),
    )
}

/// The driver opening the emulator's pty like a device.
fn pty(protocol: Protocol) -> DriverRig<Box<dyn serialport::SerialPort>> {
    let emu = Arc::new(Mutex::new(emulator(protocol)));
    let path = pipesnake_dynamixel::pty::serve_with(emu.clone(), None, pty::Clock::Manual).unwrap();
    let port = serialport::new(path.to_string_lossy(), 1_000_000)
        .timeout(Duration::from_millis(5))
        .open()
        .unwrap();
    // A loaded machine's thread wake-ups, not the wire, are slow here: a wide reply margin.
    let bus = Bus::new(port, protocol, 1_000_000);
    rig(bus, 20_000, Clock::Pty(emu))
}

impl<P: Port> Rig for DriverRig<P> {
    type Backend = Driver<P>;
    fn backend(&mut self) -> &mut Self::Backend {
        &mut self.driver
    }
    fn units(&self) -> usize {
        11
    }
    fn expected_backend(&self) -> Backend {
        Backend::Dynamixel
    }
    fn limits(&self) -> ServoLimits {
        limits()
    }
    fn resolution_rad(&self) -> f64 {
        RAD_PER_TICK
    }
    fn speed_resolution_rad_s(&self) -> f64 {
        self.speed_unit_rad_s
    }
    fn stale_after_s(&self) -> f64 {
        STALE_AFTER.as_secs_f64()
    }
    fn advance(&mut self, dt_s: f64) {
        match &self.clock {
            Clock::Stepped(emu) => emu.advance(dt_s),
            Clock::Pty(emu) => emu.lock().unwrap().advance(dt_s),
        }
        self.plant_s += dt_s;
    }
    fn plant_time_s(&self) -> f64 {
        self.plant_s
    }
    fn silence(&mut self, role: Role) {
        let mut emu = match &self.clock {
            Clock::Stepped(emu) => emu.lock(),
            Clock::Pty(emu) => emu.lock().unwrap(),
        };
        emu.servos.get_mut(&id_of(role)).unwrap().faults = Faults {
            drop_every: 1,
            ..Default::default()
        };
    }
}

mod memory_protocol1 {
    pipesnake_servo::conformance_tests!(super::memory(super::Protocol::V1));
}

mod memory_protocol2 {
    pipesnake_servo::conformance_tests!(super::memory(super::Protocol::V2));
}

mod pty_protocol1 {
    pipesnake_servo::conformance_tests!(super::pty(super::Protocol::V1));
}

mod pty_protocol2 {
    pipesnake_servo::conformance_tests!(super::pty(super::Protocol::V2));
}
