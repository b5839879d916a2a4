//! The driver against the emulator through a real pty: start-up, torque on from the present
//! positions, one cycle per tick, faults by servo name, stale servos, the safe state.

use pipesnake_dynamixel::bus::Bus;
use pipesnake_dynamixel::emulator::{Emulator, Faults};
use pipesnake_dynamixel::table::Protocol;
use pipesnake_servo::{Command, HoldCause, ServoBackend};
use pipesnake_servo_driver::driver::{Driver, StartupError};
use pipesnake_types::config::DriverConfig;
use pipesnake_types::messages::JointTargets;
use std::sync::{Arc, Mutex};
use std::time::Duration;

fn servos() -> Vec<pipesnake_types::config::ServoSpec> {
    DriverConfig::default().resolved("driver", 11).unwrap()
}

fn setup(
    protocol: Protocol,
    ids: &[u8],
) -> (
    Arc<Mutex<Emulator>>,
    Driver<Box<dyn serialport::SerialPort>>,
) {
    let emu = Arc::new(Mutex::new(Emulator::new(protocol, ids)));
    let path = pipesnake_dynamixel::pty::serve(emu.clone(), None).unwrap();
    let port = serialport::new(path.to_string_lossy(), 1_000_000)
        .timeout(Duration::from_millis(5))
        .open()
        .unwrap();
    let mut bus = Bus::new(port, protocol, 1_000_000);
    bus.margin_us = 20_000; // faults, not timing, are under test here
    let driver = Driver::new(bus, &servos(), 11, Duration::from_millis(50));
    (emu, driver)
}

fn targets(angle: f64, wheel: f64) -> JointTargets {
    let mut t = JointTargets {
        units: 11,
        ..Default::default()
    };
    t.yaw_rad[..11].fill(angle);
    t.pitch_rad[..10].fill(-angle);
    t.wheel_rad_s[1..11].fill(wheel);
    t
}

fn now() -> u64 {
    pipesnake_types::monotonic_ns()
}

#[test]
fn startup_names_the_missing_servos() {
    let ids: Vec<u8> = (1..=31).filter(|&i| i != 14 && i != 25).collect();
    let (_emu, mut d) = setup(Protocol::V1, &ids);
    match d.startup() {
        Err(StartupError::Missing(names)) => {
            assert_eq!(names, vec!["pitch 3 (id 14)", "wheel 5 (id 25)"])
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn error_bits_are_reported_by_servo_and_counted() {
    let ids: Vec<u8> = (1..=31).collect();
    let (emu, mut d) = setup(Protocol::V1, &ids);
    d.startup().unwrap();
    emu.lock().unwrap().servos.get_mut(&3).unwrap().faults = Faults {
        error_bits: 0x20,
        ..Default::default()
    };
    let mut st = d.cycle(Command::Hold(HoldCause::NoTargets), now(), 0.01);
    for _ in 0..3 {
        st = d.cycle(Command::Track(&targets(0.0, 0.0)), now(), 0.01);
    }
    assert_eq!(st.yaw[2].error_bits, 0x20, "yaw 3 (id 3) reports overload");
    assert!(st.yaw[2].faults >= 3);
    assert_eq!((st.yaw[3].error_bits, st.yaw[3].faults), (0, 0));
}
