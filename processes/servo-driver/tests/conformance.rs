//! The servo contract's conformance suite against the Dynamixel driver: over an in-memory port
//! to the bus emulator (the driver's bytes, stepped cycle by cycle) and over a real pty (the
//! driver opening a serial device, the emulator answering from its own thread), both protocols.

use pipesnake_dynamixel::bus::Bus;
use pipesnake_dynamixel::emulator::{Emulator, Faults};
use pipesnake_dynamixel::mem::{EmulatorHandle, EmulatorPort};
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

/// The driver over an in-memory port: servo time passes only when the suite says so.
struct MemRig {
    driver: Driver<EmulatorPort>,
    emu: EmulatorHandle,
}

impl MemRig {
    fn new(protocol: Protocol) -> Self {
        let ids: Vec<u8> = specs().iter().map(|s| s.id).collect();
        let (port, emu) = EmulatorPort::new(Emulator::new(protocol, &ids));
        let mut bus = Bus::new(port, protocol, 1_000_000);
        bus.margin_us = 200;
        MemRig {
            driver: Driver::new(bus, &specs(), 11, STALE_AFTER),
            emu,
        }
    }
}

impl Rig for MemRig {
    type Backend = Driver<EmulatorPort>;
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
    fn stale_after_s(&self) -> f64 {
        STALE_AFTER.as_secs_f64()
    }
    fn advance(&mut self, dt_s: f64) {
        self.emu.advance(dt_s);
    }
    fn silence(&mut self, role: Role) {
        self.emu.lock().servos.get_mut(&id_of(role)).unwrap().faults = Faults {
            drop_every: 1,
            ..Default::default()
        };
    }
}

/// The driver opening the emulator's pty like a device; the emulator's servos move in real
/// time, so the suite's cycles are paced by sleeping their period.
struct PtyRig {
    driver: Driver<Box<dyn serialport::SerialPort>>,
    emu: Arc<Mutex<Emulator>>,
    /// The next cycle's start: cycles are paced to absolute deadlines, so the emulator's servos
    /// (which move in real time) see the suite's period, not the period plus the cycle's cost.
    next: Option<std::time::Instant>,
}

impl PtyRig {
    fn new(protocol: Protocol) -> Self {
        let ids: Vec<u8> = specs().iter().map(|s| s.id).collect();
        let emu = Arc::new(Mutex::new(Emulator::new(protocol, &ids)));
        let path = pipesnake_dynamixel::pty::serve(emu.clone(), None).unwrap();
        let port = serialport::new(path.to_string_lossy(), 1_000_000)
            .timeout(Duration::from_millis(5))
            .open()
            .unwrap();
        let mut bus = Bus::new(port, protocol, 1_000_000);
        bus.margin_us = 20_000; // a loaded machine's thread wake-ups, not the wire, are slow here
        PtyRig {
            driver: Driver::new(bus, &specs(), 11, STALE_AFTER),
            emu,
            next: None,
        }
    }
}

impl Rig for PtyRig {
    type Backend = Driver<Box<dyn serialport::SerialPort>>;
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
    fn stale_after_s(&self) -> f64 {
        STALE_AFTER.as_secs_f64()
    }
    fn advance(&mut self, dt_s: f64) {
        let now = std::time::Instant::now();
        let next = self.next.unwrap_or(now) + Duration::from_secs_f64(dt_s);
        std::thread::sleep(next.saturating_duration_since(now));
        self.next = Some(next);
    }
    fn silence(&mut self, role: Role) {
        self.emu
            .lock()
            .unwrap()
            .servos
            .get_mut(&id_of(role))
            .unwrap()
            .faults = Faults {
            drop_every: 1,
            ..Default::default()
        };
    }
}

mod memory_protocol1 {
    pipesnake_servo::conformance_tests!(super::MemRig::new(super::Protocol::V1));
}

mod memory_protocol2 {
    pipesnake_servo::conformance_tests!(super::MemRig::new(super::Protocol::V2));
}

mod pty_protocol1 {
    pipesnake_servo::conformance_tests!(super::PtyRig::new(super::Protocol::V1));
}

mod pty_protocol2 {
    pipesnake_servo::conformance_tests!(super::PtyRig::new(super::Protocol::V2));
}
