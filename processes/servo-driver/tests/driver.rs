//! The driver against the emulator through a real pty: start-up, torque on from the present
//! positions, one cycle per tick, faults by servo name, stale servos, the safe state.

use pipesnake_servo_driver::bus::Bus;
use pipesnake_servo_driver::driver::{Driver, StartupError};
use pipesnake_servo_driver::emulator::{Emulator, Faults};
use pipesnake_servo_driver::table::Protocol;
use pipesnake_types::config::DriverConfig;
use pipesnake_types::messages::JointTargets;
use std::sync::{Arc, Mutex};
use std::time::Duration;

fn servos() -> Vec<pipesnake_types::config::ServoSpec> {
    DriverConfig::default()
        .resolved(std::path::Path::new("test"), 11)
        .unwrap()
}

fn setup(
    protocol: Protocol,
    ids: &[u8],
) -> (
    Arc<Mutex<Emulator>>,
    Driver<Box<dyn serialport::SerialPort>>,
) {
    let emu = Arc::new(Mutex::new(Emulator::new(protocol, ids)));
    let path = pipesnake_servo_driver::pty::serve(emu.clone(), None).unwrap();
    let port = serialport::new(path.to_string_lossy(), 1_000_000)
        .timeout(Duration::from_millis(5))
        .open()
        .unwrap();
    let mut bus = Bus::new(port, protocol, 1_000_000);
    bus.margin_us = 20_000; // faults, not timing, are under test here
    let driver = Driver::new(bus, &servos(), 11, 8.0, Duration::from_millis(50));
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

fn drive(protocol: Protocol) {
    let ids: Vec<u8> = (1..=31).collect();
    let (emu, mut d) = setup(protocol, &ids);
    d.startup().unwrap();
    // Before any command: torque off, positions read back.
    let st = d.cycle(None, now(), 0.01);
    assert_eq!(st.yaw[0].torque_on, 0);
    assert_eq!(st.safe_state, 1);
    // Commands: torque comes on and joints move toward 0.3 rad at the rate limit, never jump.
    let mut last = st.yaw[0].position_rad;
    for _ in 0..60 {
        let st = d.cycle(Some(&targets(0.3, 1.0)), now(), 0.01);
        assert_eq!(st.yaw[0].torque_on, 1);
        assert!(
            st.yaw[0].position_rad - last <= 8.0 * 0.01 + 0.01,
            "jump {} -> {}",
            last,
            st.yaw[0].position_rad
        );
        last = st.yaw[0].position_rad;
        std::thread::sleep(Duration::from_millis(5));
    }
    let st = d.cycle(Some(&targets(0.3, 1.0)), now(), 0.01);
    assert!(
        (st.yaw[4].position_rad - 0.3).abs() < 0.01,
        "{}",
        st.yaw[4].position_rad
    );
    assert!((st.pitch[4].position_rad + 0.3).abs() < 0.01);
    assert!(
        (st.wheel[5].speed_rad_s - 1.0).abs() < 0.05,
        "{}",
        st.wheel[5].speed_rad_s
    );
    // A servo that stops answering goes stale with its age; the others keep working; an
    // overloaded one reports its error bits.
    emu.lock().unwrap().servos.get_mut(&14).unwrap().faults = Faults {
        drop_every: 1,
        ..Default::default()
    };
    emu.lock().unwrap().servos.get_mut(&3).unwrap().faults = Faults {
        error_bits: 0x20,
        ..Default::default()
    };
    let faults_before = st.pitch[2].faults;
    let mut st = d.cycle(Some(&targets(0.3, 1.0)), now(), 0.01);
    for _ in 0..10 {
        std::thread::sleep(Duration::from_millis(10));
        st = d.cycle(Some(&targets(0.3, 1.0)), now(), 0.01);
    }
    assert_eq!(st.pitch[2].stale, 1, "pitch 3 (id 14) is stale");
    assert!(st.pitch[2].age_ns > 50_000_000);
    assert!(st.pitch[2].faults > faults_before);
    assert_eq!(st.yaw[2].error_bits, 0x20);
    assert_eq!(st.yaw[3].stale, 0);
    // Safe state: joints held where they are, torque on, wheels stopped.
    let held = st;
    for _ in 0..20 {
        st = d.cycle(None, now(), 0.01);
        std::thread::sleep(Duration::from_millis(2));
    }
    assert_eq!(st.safe_state, 1);
    for u in [0usize, 4, 8] {
        assert_eq!(st.yaw[u].torque_on, 1);
        assert!((st.yaw[u].position_rad - held.yaw[u].position_rad).abs() < 0.005);
    }
    assert!(
        st.wheel[5].speed_rad_s.abs() < 1e-9,
        "{}",
        st.wheel[5].speed_rad_s
    );
}

#[test]
fn protocol1_drive_faults_and_safe_state() {
    drive(Protocol::V1);
}

#[test]
fn protocol2_drive_faults_and_safe_state() {
    drive(Protocol::V2);
}

#[test]
fn goals_beyond_a_servos_limits_are_clamped_and_counted() {
    let ids: Vec<u8> = (1..=31).collect();
    let emu = Arc::new(Mutex::new(Emulator::new(Protocol::V1, &ids)));
    let path = pipesnake_servo_driver::pty::serve(emu, None).unwrap();
    let port = serialport::new(path.to_string_lossy(), 1_000_000)
        .timeout(Duration::from_millis(5))
        .open()
        .unwrap();
    let mut specs = servos();
    specs[4].limits = Some((-0.2, 0.2)); // yaw 5
    let mut bus = Bus::new(port, Protocol::V1, 1_000_000);
    bus.margin_us = 20_000;
    let mut d = Driver::new(bus, &specs, 11, 8.0, Duration::from_millis(50));
    d.startup().unwrap();
    d.cycle(None, now(), 0.01);
    let mut st = d.cycle(Some(&targets(0.3, 0.0)), now(), 0.01);
    for _ in 0..40 {
        std::thread::sleep(Duration::from_millis(5));
        st = d.cycle(Some(&targets(0.3, 0.0)), now(), 0.01);
    }
    assert!(
        (st.yaw[4].position_rad - 0.2).abs() < 0.005,
        "{}",
        st.yaw[4].position_rad
    );
    assert!((st.yaw[3].position_rad - 0.3).abs() < 0.005);
    assert!(st.yaw[4].faults > 0 && st.yaw[3].faults == 0);
}
