//! The driver against the emulator through a real pty: start-up, torque on from the present
//! positions, one cycle per tick, faults by servo name, stale servos, the safe state.

use pipesnake_dynamixel::bus::Bus;
use pipesnake_dynamixel::emulator::{Emulator, Faults};
use pipesnake_dynamixel::table::Protocol;
use pipesnake_servo::{Command, HoldCause, ServoBackend};
use pipesnake_servo_driver::driver::{Driver, StartupError};
use pipesnake_types::config::{DriverConfig, YawIntegralJoints};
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

/// The driver's cycle with the servo loop's rule: a cycle after a blind one holds.
fn cycle_as_the_loop_does(
    d: &mut Driver<Box<dyn serialport::SerialPort>>,
    last_blind: bool,
    t: &JointTargets,
) -> pipesnake_types::messages::ServoState {
    let command = if last_blind {
        Command::Hold(HoldCause::Blind)
    } else {
        Command::Track(t)
    };
    d.cycle(command, now(), 0.01)
}

#[test]
fn a_restarted_driver_under_a_braced_robot_changes_nothing() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let ids: Vec<u8> = (1..=31).collect();
        let (emu, mut d) = setup(protocol, &ids);
        {
            // The robot as the last driver left it: every joint holding somewhere of its own
            // with torque on, wheels in wheel mode (2.0: operating mode 1) and stopped.
            let mut e = emu.lock().unwrap();
            for id in 1..=21u8 {
                e.place(id, 1500 + 40 * id as i32, true);
            }
            for id in 22..=31u8 {
                let t = &mut e.servos.get_mut(&id).unwrap().table;
                match protocol {
                    Protocol::V1 => t[8..10].copy_from_slice(&0u16.to_le_bytes()),
                    Protocol::V2 => t[11] = 1,
                }
            }
            for s in e.servos.values_mut() {
                match protocol {
                    Protocol::V1 => s.table[5] = 0,
                    Protocol::V2 => s.table[9] = 0,
                }
            }
        }
        d.startup().unwrap();
        let mut st = d.cycle(Command::Hold(HoldCause::NoTargets), now(), 0.01);
        for _ in 0..5 {
            std::thread::sleep(Duration::from_millis(10));
            st = d.cycle(Command::Hold(HoldCause::NoTargets), now(), 0.01);
        }
        let e = emu.lock().unwrap();
        for id in 1..=21u8 {
            let s = &e.servos[&id];
            assert_eq!(
                s.torque_off_writes, 0,
                "{protocol:?}: id {id} was switched off"
            );
            let moved = e.position_ticks(id).unwrap() - (1500 + 40 * id as i32) as f64;
            assert!(
                moved.abs() < 0.5,
                "{protocol:?}: id {id} moved {moved} ticks"
            );
        }
        assert!(e.servos.values().all(|s| s.torque_off_writes == 0));
        assert!(st.servos().all(|(_, r)| r.torque_on == 1), "{st:?}");
    }
}

#[test]
fn on_2_0_torque_goes_off_only_for_a_servo_whose_mode_must_change_and_comes_back() {
    let ids: Vec<u8> = (1..=31).collect();
    let (emu, mut d) = setup(Protocol::V2, &ids);
    {
        let mut e = emu.lock().unwrap();
        for id in 1..=31u8 {
            e.place(id, 2048, true);
            let t = &mut e.servos.get_mut(&id).unwrap().table;
            t[9] = 0;
            t[11] = if id >= 22 { 1 } else { 3 };
        }
        // Pitch 3 (id 14) was left in velocity mode by someone.
        e.servos.get_mut(&14).unwrap().table[11] = 1;
    }
    d.startup().unwrap();
    let e = emu.lock().unwrap();
    for (id, s) in &e.servos {
        let want = (*id == 14) as u32;
        assert_eq!(s.torque_off_writes, want, "id {id}");
        assert_eq!(s.table[64], 1, "id {id}: torque back on after start-up");
    }
    assert_eq!(e.servos[&14].table[11], 3, "pitch 3 back in position mode");
}

#[test]
fn a_servo_that_shuts_itself_down_is_named_and_reported_with_torque_off() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let ids: Vec<u8> = (1..=31).collect();
        let (emu, mut d) = setup(protocol, &ids);
        d.startup().unwrap();
        let t = targets(0.0, 0.0);
        let mut st = d.cycle(Command::Track(&t), now(), 0.01);
        assert_eq!(st.shut_down(), None);
        assert!(emu.lock().unwrap().shut_down(14));
        // Its status packets carry the alarm: read back at once, not on its round-robin turn.
        for _ in 0..2 {
            st = d.cycle(Command::Track(&t), now(), 0.01);
        }
        assert_eq!(
            st.shut_down().map(|n| n.to_string()).as_deref(),
            Some("pitch 3"),
            "{protocol:?}"
        );
        assert_eq!(st.pitch[2].torque_on, 0);
        assert_eq!(st.pitch[2].stale, 0, "it still answers");
        assert!(st.pitch[2].faults >= 1);
        assert_eq!(st.yaw[0].torque_on, 1, "the others keep torque");
    }
}

#[test]
fn a_cut_bus_is_blind_the_loop_holds_and_a_restored_bus_drives_again() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let ids: Vec<u8> = (1..=31).collect();
        let (emu, mut d) = setup(protocol, &ids);
        d.startup().unwrap();
        let t = targets(0.0, 2.0);
        let mut st = d.cycle(Command::Track(&t), now(), 0.01);
        for _ in 0..5 {
            std::thread::sleep(Duration::from_millis(10));
            st = cycle_as_the_loop_does(&mut d, st.blind(), &t);
        }
        assert!(!st.blind());
        assert!(st.wheel[3].speed_rad_s > 1.5, "{:?}", st.wheel[3]);
        let timeouts_before = d.stats().timeouts;
        emu.lock().unwrap().cut = true;
        let mut held = 0;
        for _ in 0..20 {
            std::thread::sleep(Duration::from_millis(10));
            st = cycle_as_the_loop_does(&mut d, st.blind(), &t);
            held += (st.safe_state == 1) as u32;
        }
        assert!(st.blind(), "{protocol:?}: 200 ms without a reply is blind");
        assert!(
            held >= 10,
            "{protocol:?}: the loop held {held} of 20 cycles"
        );
        assert!(st.wheel[3].stale == 1 && st.wheel[3].age_ns > 100_000_000);
        // 31 servos x 20 cycles, each a counted timeout, each servo's own faults counted.
        assert!(
            d.stats().timeouts - timeouts_before >= 31 * 15,
            "{:?}",
            d.stats()
        );
        assert!(st.servos().all(|(_, r)| r.faults >= 15));
        let wheel_speed_raw = |e: &Emulator| match protocol {
            Protocol::V1 => {
                u16::from_le_bytes([e.servos[&24].table[32], e.servos[&24].table[33]]) as i32
            }
            Protocol::V2 => i32::from_le_bytes(e.servos[&24].table[104..108].try_into().unwrap()),
        };
        {
            // What the hardware does meanwhile: a 2.0 servo's bus watchdog stops its wheel; a
            // 1.0 servo has none and keeps its last goal (the README's "cable pulled").
            let mut e = emu.lock().unwrap();
            e.advance(0.2);
            match protocol {
                Protocol::V1 => assert!(wheel_speed_raw(&e) != 0, "1.0 keeps turning"),
                Protocol::V2 => {
                    assert_eq!(wheel_speed_raw(&e), 0, "2.0's watchdog stopped the wheel");
                    assert_eq!(e.servos[&24].table[98], 0xFF);
                }
            }
            e.cut = false;
        }
        // Restored: the first packets through are the hold (wheels 0), then, with fresh
        // readings, tracking again (2.0: the watchdog re-armed so goals are taken again).
        std::thread::sleep(Duration::from_millis(10));
        st = cycle_as_the_loop_does(&mut d, st.blind(), &t);
        assert_eq!(st.safe_state, 1);
        assert_eq!(
            wheel_speed_raw(&emu.lock().unwrap()),
            0,
            "{protocol:?}: the hold stopped the wheel"
        );
        assert!(!st.blind(), "{protocol:?}: the servos answer again");
        for _ in 0..5 {
            std::thread::sleep(Duration::from_millis(10));
            st = cycle_as_the_loop_does(&mut d, st.blind(), &t);
        }
        assert_eq!(st.safe_state, 0);
        let e = emu.lock().unwrap();
        assert!(
            wheel_speed_raw(&e) != 0,
            "{protocol:?}: tracking again after the cut"
        );
        if protocol == Protocol::V2 {
            assert_eq!(e.servos[&24].table[98], 5, "watchdog re-armed");
        }
    }
}

/// Cycles of `t` 10 ms apart until `done` holds of the state (at most `cycles`); the last state.
fn track_until(
    d: &mut Driver<Box<dyn serialport::SerialPort>>,
    t: &JointTargets,
    cycles: usize,
    done: impl Fn(&pipesnake_types::messages::ServoState) -> bool,
) -> pipesnake_types::messages::ServoState {
    let mut st = d.cycle(Command::Track(t), now(), 0.01);
    for _ in 1..cycles {
        if done(&st) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
        st = d.cycle(Command::Track(t), now(), 0.01);
    }
    st
}

/// On 2.0 a host that stalls past the bus watchdog (100 ms without a packet: a loaded machine,
/// a long start-up) finds every servo's watchdog fired, each stopped where it was and refusing
/// goals until its watchdog is written; the driver clears and arms them again before its next
/// goals, so the robot follows its targets again instead of holding deaf to them. A watchdog
/// that fired on one servo alone is found by the round-robin read-back and re-armed too.
#[test]
fn fired_bus_watchdogs_are_rearmed_and_the_goals_taken_again() {
    let ids: Vec<u8> = (1..=31).collect();
    let (emu, mut d) = setup(Protocol::V2, &ids);
    d.startup().unwrap();
    let near = |goal: f64| {
        move |st: &pipesnake_types::messages::ServoState| {
            (0..11).all(|u| (st.yaw[u].position_rad - goal).abs() < 0.01)
        }
    };
    let st = track_until(&mut d, &targets(0.0, 0.0), 100, near(0.0));
    assert!(near(0.0)(&st), "at 0 first: {:?}", st.yaw[0]);
    // The host stalls: no packet for 250 ms, every watchdog fires at the next byte it hears.
    std::thread::sleep(Duration::from_millis(250));
    // At once, not servo by servo as the read-back would find them (an MX-64 turns 0.3 rad in
    // about 45 ms; 15 cycles, where the round robin takes 31).
    let st = track_until(&mut d, &targets(0.3, 0.0), 15, near(0.3));
    assert!(
        near(0.3)(&st),
        "after the stall the goals are taken: {:?}",
        &st.yaw[..11]
    );
    let watchdogs: Vec<u8> = {
        let e = emu.lock().unwrap();
        e.servos
            .values()
            .map(|s| s.table[pipesnake_dynamixel::table::v2::BUS_WATCHDOG as usize])
            .collect()
    };
    assert!(
        watchdogs.iter().all(|&w| w == 5),
        "armed again: {watchdogs:?}"
    );
    // Yaw 1's watchdog alone fired (as if it had missed its packets): its goals are refused
    // until the round-robin read-back (one servo a cycle, 31 servos) finds and re-arms it.
    emu.lock().unwrap().servos.get_mut(&1).unwrap().table
        [pipesnake_dynamixel::table::v2::BUS_WATCHDOG as usize] = 0xFF;
    let st = track_until(&mut d, &targets(-0.2, 0.0), 31 + 100, near(-0.2));
    assert!(
        near(-0.2)(&st),
        "yaw 1 re-armed and tracking: {:?}",
        st.yaw[0]
    );
    assert!(
        st.yaw[0].faults >= 1,
        "the fired watchdog is counted: {:?}",
        st.yaw[0]
    );
}

/// A bus cycle's replies that come after its timeout (a USB adapter's latency timer, a loaded
/// machine) are still in the port when the next cycle asks: on 1.0 a reply names no address, so
/// they are the same ids and lengths as that cycle's own. They must be dropped, never taken for
/// the next cycle's readings (the servo's position of a cycle before, stamped now).
#[test]
fn a_late_cycles_replies_are_never_read_as_the_next_cycles() {
    for protocol in [Protocol::V1, Protocol::V2] {
        let ids: Vec<u8> = (1..=31).collect();
        let (emu, mut d) = setup(protocol, &ids);
        d.startup().unwrap();
        d.bus_mut().margin_us = 2_000;
        let t = targets(0.0, 0.0);
        let mut st = d.cycle(Command::Track(&t), now(), 0.01);
        for _ in 0..3 {
            std::thread::sleep(Duration::from_millis(10));
            st = cycle_as_the_loop_does(&mut d, st.blind(), &t);
        }
        let yaw1 = servos()
            .iter()
            .find(|s| s.role == pipesnake_types::config::Role::Yaw(0))
            .unwrap()
            .id;
        assert!(st.yaw[0].position_rad.abs() < 0.05, "{:?}", st.yaw[0]);
        let faults_before = st.yaw[0].faults;
        // This cycle's replies come 30 ms late (its timeout: 1.5 wire times + 2 ms): it times out.
        emu.lock()
            .unwrap()
            .servos
            .get_mut(&yaw1)
            .unwrap()
            .faults
            .delay_us = 30_000;
        st = d.cycle(Command::Track(&t), now(), 0.01);
        assert!(
            st.yaw[0].faults > faults_before,
            "{protocol:?}: the late cycle did not time out"
        );
        // By the next cycle they have arrived; meanwhile yaw 1 was moved by hand, 0.9 rad.
        std::thread::sleep(Duration::from_millis(40));
        {
            let mut e = emu.lock().unwrap();
            e.servos.get_mut(&yaw1).unwrap().faults.delay_us = 0;
            assert!(e.place(yaw1, 2048 + 590, true));
        }
        let faults_late = st.yaw[0].faults;
        st = d.cycle(Command::Track(&t), now(), 0.01);
        assert!(
            st.yaw[0].position_rad.abs() > 0.8,
            "{protocol:?}: yaw 1 read {:.3} rad, the late cycle's reading, not where it is now",
            st.yaw[0].position_rad
        );
        assert_eq!(
            st.yaw[0].faults, faults_late,
            "{protocol:?}: this cycle's own reply was not taken"
        );
        assert!(d.stats().discarded > 0, "{protocol:?}: {:?}", d.stats());
    }
}

/// A servo whose replies come later than the bus's margin (a slow adapter, a starved host) is
/// still found at start-up: each retry waits longer (×4, ×16), since the late reply of the try
/// before is dropped, not taken for the retry's (CI: "no answer from yaw 6" beside a spinning
/// kinematics process). A reply later than even the longest wait is a missing servo's: 300 ms,
/// where the three tries wait 3 + 12 + 48 ms (80 ms until 2026-12-22, when a loaded run of the
/// suite stretched the tries enough that the first try's late reply landed in the third's
/// window and was taken for it).
#[test]
fn start_up_waits_longer_for_a_servo_that_answers_late() {
    let ids: Vec<u8> = (1..=31).collect();
    for (delay_us, found) in [(8_000, true), (300_000, false)] {
        let (emu, mut d) = setup(Protocol::V1, &ids);
        d.bus_mut().margin_us = 3_000;
        emu.lock()
            .unwrap()
            .servos
            .get_mut(&6)
            .unwrap()
            .faults
            .delay_us = delay_us;
        let r = d.startup();
        match (found, r) {
            (true, Ok(())) => assert!(d.stats().timeouts > 0, "{:?}", d.stats()),
            // (The emulator answers one request at a time: its 300 ms holds for id 6 make the
            // next ids' pings miss too, as a servo talking late on a real bus would.)
            (false, Err(StartupError::Missing(names))) => {
                assert_eq!(names[0], "yaw 6 (id 6)", "{names:?}")
            }
            (_, r) => panic!("{delay_us} µs late: {r:?}"),
        }
        assert_eq!(
            d.bus_mut().margin_us,
            3_000,
            "the margin is the bus's again"
        );
    }
}

/// Start-up writes the yaw servos' I gain when `[driver] yaw_i_gain` sets one for every yaw
/// servo (`yaw_i_gain_joints = "all"`; README, "The braced body twists round the pipe"): on
/// protocol 1.0 into register 27 of every yaw servo and of no other, on protocol 2.0 into
/// register 82; with none set (the default) nothing.
#[test]
fn start_up_gives_the_yaw_servos_the_configured_integral_term() {
    let ids: Vec<u8> = (1..=31).collect();
    for (gain, expect) in [(Some(41u16), Some(41u8)), (None, None)] {
        let (emu, mut d) = setup(Protocol::V1, &ids);
        let before: Vec<u8> = (1..=31u8)
            .map(|id| emu.lock().unwrap().servos[&id].table[27])
            .collect();
        d.set_yaw_i_gain(gain, YawIntegralJoints::All);
        d.startup().unwrap();
        let e = emu.lock().unwrap();
        for id in 1..=31u8 {
            let i_gain = e.servos[&id].table[27];
            match expect {
                Some(g) if id <= 11 => assert_eq!(i_gain, g, "yaw {id}"),
                _ => assert_eq!(i_gain, before[id as usize - 1], "id {id} keeps its own"),
            }
        }
    }
    for (gain, expect) in [(Some(120u16), Some(120u16)), (None, None)] {
        let (emu, mut d) = setup(Protocol::V2, &ids);
        let before = emu.lock().unwrap().servos[&3].table[82..84].to_vec();
        d.set_yaw_i_gain(gain, YawIntegralJoints::All);
        d.startup().unwrap();
        let e = emu.lock().unwrap();
        let read = |id: u8| u16::from_le_bytes([e.servos[&id].table[82], e.servos[&id].table[83]]);
        match expect {
            Some(g) => {
                assert_eq!(read(3), g, "yaw 3");
                assert_ne!(read(14), g, "pitch 3 keeps its own");
            }
            None => assert_eq!(
                e.servos[&3].table[82..84],
                before[..],
                "yaw 3 keeps its own"
            ),
        }
    }
}

/// With the gain for braced yaw servos only (`yaw_i_gain_joints = "braced"`, the default),
/// start-up writes 0 into every yaw servo, and each cycle's targets put the gain into the yaw
/// servos their `braced_yaw` bits name and 0 into the others (one sync write when the set
/// changes, and the whole set again every `I_GAIN_REFRESH_CYCLES`, since a sync write has no
/// reply); the safe state changes nothing, and no other servo's register is touched. Both
/// protocols, the registers read back from the emulated servos.
#[test]
fn the_yaw_i_gain_follows_the_braced_modules() {
    let ids: Vec<u8> = (1..=31).collect();
    for (protocol, gain, reg, width) in [(Protocol::V1, 41u16, 27, 1), (Protocol::V2, 120, 82, 2)] {
        let (emu, mut d) = setup(protocol, &ids);
        // Every servo's register set to 7 first, so that a write of 0 shows.
        for id in 1..=31u8 {
            emu.lock().unwrap().servos.get_mut(&id).unwrap().table[reg..reg + width].fill(7);
        }
        d.set_yaw_i_gain(Some(gain), YawIntegralJoints::Braced);
        d.startup().unwrap();
        let read = |emu: &Arc<Mutex<Emulator>>, id: u8| {
            let e = emu.lock().unwrap();
            let t = &e.servos[&id].table;
            if width == 1 {
                t[reg] as u16
            } else {
                u16::from_le_bytes([t[reg], t[reg + 1]])
            }
        };
        let seven = if width == 1 { 7 } else { 0x0707 };
        for id in 1..=11 {
            assert_eq!(read(&emu, id), 0, "{protocol:?}: yaw {id} at start-up");
        }
        for id in 12..=31 {
            assert_eq!(read(&emu, id), seven, "{protocol:?}: id {id} untouched");
        }
        // Modules 2 and 3 braced: yaw joints 4–7 (bits 3–6); then module 1 braced as well,
        // which brings the head unit's yaw joint (bit 0) and yaw joints 2, 3; then none.
        for bits in [0b111_1000u32, 0b111_1111, 0] {
            let mut t = targets(0.0, 0.0);
            t.braced_yaw = bits;
            for _ in 0..3 {
                d.cycle(Command::Track(&t), now(), 0.01);
            }
            for i in 0..11u8 {
                let want = if bits & (1 << i) != 0 { gain } else { 0 };
                assert_eq!(
                    read(&emu, i + 1),
                    want,
                    "{protocol:?} bits {bits:#b}: yaw {}",
                    i + 1
                );
            }
            for id in 12..=31 {
                assert_eq!(read(&emu, id), seven, "{protocol:?}: id {id} untouched");
            }
        }
        // A write the bus lost (the register changed behind the driver's back): the set is
        // written whole again within I_GAIN_REFRESH_CYCLES cycles.
        let mut t = targets(0.0, 0.0);
        t.braced_yaw = 0b111_1000;
        d.cycle(Command::Track(&t), now(), 0.01);
        emu.lock().unwrap().servos.get_mut(&5).unwrap().table[reg..reg + width].fill(7);
        d.cycle(Command::Track(&t), now(), 0.01);
        assert_eq!(
            read(&emu, 5),
            seven,
            "{protocol:?}: not written while the set stands"
        );
        for _ in 0..pipesnake_servo_driver::driver::I_GAIN_REFRESH_CYCLES {
            d.cycle(Command::Track(&t), now(), 0.01);
        }
        assert_eq!(read(&emu, 5), gain, "{protocol:?}: yaw 5 written again");
        assert_eq!(read(&emu, 3), 0, "{protocol:?}: yaw 3 still 0");
        // The safe state keeps whatever the last targets set.
        let mut t = targets(0.0, 0.0);
        t.braced_yaw = 0b110;
        d.cycle(Command::Track(&t), now(), 0.01);
        for _ in 0..3 {
            d.cycle(Command::Hold(HoldCause::NoTargets), now(), 0.01);
        }
        for i in 0..11u8 {
            let want = if 0b110 & (1 << i) != 0 { gain } else { 0 };
            assert_eq!(read(&emu, i + 1), want, "{protocol:?} held: yaw {}", i + 1);
        }
    }
}

/// A gain the register cannot hold is refused with the field named.
#[test]
fn a_yaw_i_gain_beyond_the_register_is_refused() {
    let c = DriverConfig {
        yaw_i_gain: Some(300),
        ..Default::default()
    };
    let e = c.validate("driver", 11).unwrap_err();
    assert!(e.to_string().contains("driver.yaw_i_gain"), "{e}");
    assert!(e.to_string().contains("0..=254"), "{e}");
    assert_eq!(DriverConfig::default().yaw_i_gain, None);
    let v2 = DriverConfig {
        protocol: 2,
        yaw_i_gain: Some(16_000),
        ..Default::default()
    };
    assert!(v2.validate("driver", 11).is_ok());
}

/// [`pipesnake_types::config::YAW_I_GAIN_V1`], the protocol 1.0 register value that stands for
/// the plant's yaw integral term: by the MX series' Ki = I · 1000 / 2048 and Kp = P / 8, with
/// the factory P of 32 for the plant's 60 N·m/rad, its Ki/Kp is the plant's 300 / 60 = 5 s⁻¹.
#[test]
fn the_protocol_1_yaw_i_gain_is_the_plants_integral_term() {
    let ki = pipesnake_types::config::YAW_I_GAIN_V1 as f64 * 1000.0 / 2048.0;
    let kp = 32.0 / 8.0;
    let plant =
        300.0 / pipesnake_types::config::PhysicsConfig::default().joint_stiffness_nm_per_rad;
    assert!(
        (ki / kp - plant).abs() < 0.01 * plant,
        "{} against {plant}",
        ki / kp
    );
}
