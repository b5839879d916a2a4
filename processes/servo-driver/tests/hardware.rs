//! The servo contract's conformance suite against a real Dynamixel bus, in real time: the robot's
//! servos on their stand, the driver on the serial port named by the environment.
//!
//! ```text
//! PIPESNAKE_DXL_PORT=/dev/ttyUSB0 PIPESNAKE_DXL_PROTOCOL=1 PIPESNAKE_DXL_BAUD=1000000 \
//!   cargo test --release -p pipesnake-servo-driver --test hardware -- --ignored --test-threads 1
//! ```
//!
//! What it moves (the robot on a stand, every link free): each test starts holding where the
//! servos are; one turns every joint by 0.4 rad (23°, yaw alternating sides) at the stack's joint
//! speed limit; one turns every wheel at 2 rad/s for 0.3 s; one drives yaw 3 to its upper limit
//! and wheel 5 to its speed limit. One silences pitch 2 by its status return level and puts the
//! level back when it ends. Servo ids and limits are the default map (`[driver]` without a
//! list); a robot with another map is tested with `pipesnake dxl check` first.
//!
//! The same rig and suite run here, not ignored, against the bus emulator on a pty in real time
//! (the emulator `pipesnake dxl emulate` serves): what the hardware run does is what CI runs.

use pipesnake_dynamixel::bus::Bus;
use pipesnake_dynamixel::emulator::Emulator;
use pipesnake_dynamixel::pty;
use pipesnake_dynamixel::table::{self, Protocol, RAD_PER_TICK};
use pipesnake_servo::conformance::Rig;
use pipesnake_servo::ServoLimits;
use pipesnake_servo_driver::driver::Driver;
use pipesnake_types::codes::Backend;
use pipesnake_types::config::{DriverConfig, Role, ServoContractConfig, ServoSpec, StackConfig};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

type Serial = Box<dyn serialport::SerialPort>;

fn specs() -> Vec<ServoSpec> {
    DriverConfig::default().resolved("driver", 11).unwrap()
}

/// One bus at a time, as on a robot: the assertions are in real time, and two rigs sharing two
/// cores would starve each other's cycles.
static ONE_BUS: Mutex<()> = Mutex::new(());

/// The driver on a serial port, servos moving in real time.
struct BusRig {
    _one: std::sync::MutexGuard<'static, ()>,
    driver: Driver<Serial>,
    /// rad/s per present-speed unit of the bus's protocol.
    speed_unit_rad_s: f64,
    stale_after: Duration,
    /// Servos silenced, with the status return level to put back.
    silenced: Vec<(u8, u8)>,
    /// When the next cycle is due.
    next: Option<Instant>,
    /// The plant's clock starts here: its servos move by the wall clock.
    born: Instant,
    /// Keeps an emulator alive for as long as the rig.
    _emulator: Option<Arc<Mutex<Emulator>>>,
}

fn status_return_level(protocol: Protocol) -> u16 {
    match protocol {
        Protocol::V1 => table::v1::STATUS_RETURN_LEVEL as u16,
        Protocol::V2 => table::v2::STATUS_RETURN_LEVEL,
    }
}

fn rig(path: &str, baud: u32, protocol: Protocol, stale_after: Duration, margin_us: u64) -> BusRig {
    let one = ONE_BUS.lock().unwrap_or_else(|e| e.into_inner());
    let port = serialport::new(path, baud)
        .timeout(Duration::from_millis(5))
        .open()
        .unwrap_or_else(|e| panic!("opening {path}: {e}"));
    let mut bus = Bus::new(port, protocol, baud);
    bus.margin_us = margin_us;
    BusRig {
        _one: one,
        speed_unit_rad_s: table::speed_unit_rad_s(protocol),
        driver: Driver::new(bus, &specs(), 11, stale_after),
        stale_after,
        silenced: vec![],
        next: None,
        born: Instant::now(),
        _emulator: None,
    }
}

/// The robot on `PIPESNAKE_DXL_PORT` (`PIPESNAKE_DXL_BAUD`, default 1000000;
/// `PIPESNAKE_DXL_PROTOCOL`, default 1).
fn hardware() -> BusRig {
    let port = std::env::var("PIPESNAKE_DXL_PORT")
        .expect("PIPESNAKE_DXL_PORT: the serial port of the robot's bus (see this file's header)");
    let baud = std::env::var("PIPESNAKE_DXL_BAUD")
        .map(|b| b.parse().expect("PIPESNAKE_DXL_BAUD: a baud rate"))
        .unwrap_or(1_000_000);
    let protocol = match std::env::var("PIPESNAKE_DXL_PROTOCOL").as_deref() {
        Ok("2") => Protocol::V2,
        Ok("1") | Err(_) => Protocol::V1,
        Ok(other) => panic!("PIPESNAKE_DXL_PROTOCOL={other}: expected 1 or 2"),
    };
    // The driver's own reply margin.
    rig(&port, baud, protocol, Duration::from_millis(100), 3_000)
}

/// The same rig on the emulator's pty, in real time.
fn emulated(protocol: Protocol) -> BusRig {
    let ids: Vec<u8> = specs().iter().map(|s| s.id).collect();
    let emu = Arc::new(Mutex::new(Emulator::new(protocol, &ids)));
    let path = pty::serve(emu.clone(), None).unwrap();
    // A loaded 2-core machine wakes the emulator's thread late, not the wire: a wide reply
    // margin and staleness bound (a real bus answers within its wire time).
    let mut r = rig(
        &path.to_string_lossy(),
        1_000_000,
        protocol,
        Duration::from_millis(500),
        20_000,
    );
    r._emulator = Some(emu);
    r
}

impl Rig for BusRig {
    type Backend = Driver<Serial>;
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
        let c = StackConfig::default();
        ServoLimits::for_robot(
            &c.robot,
            ServoContractConfig::default().joint_speed_limit_rad_s,
        )
    }
    fn resolution_rad(&self) -> f64 {
        RAD_PER_TICK
    }
    fn speed_resolution_rad_s(&self) -> f64 {
        self.speed_unit_rad_s
    }
    fn stale_after_s(&self) -> f64 {
        self.stale_after.as_secs_f64()
    }
    fn advance(&mut self, dt_s: f64) {
        // The servos move by the wall clock: a cycle every dt_s of it, as the suite counts
        // (deadline by deadline, so the bus's own time does not add up into drift).
        let now = Instant::now();
        let next = self
            .next
            .map_or(now, |n| n.max(now - Duration::from_millis(50)))
            + Duration::from_secs_f64(dt_s);
        if next > now {
            std::thread::sleep(next - now);
        }
        self.next = Some(next);
    }
    fn plant_time_s(&self) -> f64 {
        self.born.elapsed().as_secs_f64()
    }
    fn silence(&mut self, role: Role) {
        // Status return level 0: it answers PING only, so every read of it goes unanswered.
        let id = specs().iter().find(|s| s.role == role).unwrap().id;
        let bus = self.driver.bus_mut();
        let addr = status_return_level(bus.protocol);
        let level = bus
            .read(id, addr, 1)
            .ok()
            .and_then(|s| s.params.first().copied())
            .unwrap_or(2);
        // At level 0 it does not answer the write itself: what counts is that reads go
        // unanswered.
        let _ = bus.write(id, addr, &[0]);
        assert!(
            bus.read(id, addr, 1).is_err(),
            "servo {id} still answers reads at status return level 0"
        );
        self.silenced.push((id, level));
    }
}

impl Drop for BusRig {
    fn drop(&mut self) {
        // Its level back: a robot leaves the test as it came.
        let bus = self.driver.bus_mut();
        let addr = status_return_level(bus.protocol);
        for &(id, level) in &self.silenced {
            // A write to a servo at level 0 gets no status: its effect is what counts.
            let _ = bus.write(id, addr, &[level]);
        }
    }
}

mod hardware_bus {
    pipesnake_servo::conformance_tests!(
        ignore = "needs a robot on PIPESNAKE_DXL_PORT (see tests/hardware.rs)",
        super::hardware()
    );
}

mod emulated_protocol1 {
    pipesnake_servo::conformance_tests!(super::emulated(super::Protocol::V1));
}

mod emulated_protocol2 {
    pipesnake_servo::conformance_tests!(super::emulated(super::Protocol::V2));
}
