//! The bus against the emulator through a real pty, both protocols, with injected faults.

use pipesnake_dynamixel::bus::{Bus, Fault};
use pipesnake_dynamixel::emulator::{Emulator, Faults};
use pipesnake_dynamixel::table::{self, Calibration, Protocol};
use std::sync::{Arc, Mutex};
use std::time::Duration;

fn emulate(emu: Arc<Mutex<Emulator>>) -> String {
    pipesnake_dynamixel::pty::serve(emu, None)
        .unwrap()
        .display()
        .to_string()
}

fn open(path: &str, protocol: Protocol) -> Bus<Box<dyn serialport::SerialPort>> {
    let port = serialport::new(path, 1_000_000)
        .timeout(Duration::from_millis(5))
        .open()
        .unwrap();
    let mut bus = Bus::new(port, protocol, 1_000_000);
    // A generous margin: these tests check faults, not timing, and share two cores with others.
    bus.margin_us = 20_000;
    bus
}

fn cycle(protocol: Protocol) {
    let ids: Vec<u8> = (1..=31).collect();
    let emu = Arc::new(Mutex::new(Emulator::new(protocol, &ids)));
    let path = emulate(emu.clone());
    let mut bus = open(&path, protocol);
    // Every servo answers a ping; an absent id times out.
    for &id in &ids {
        bus.ping(id).unwrap_or_else(|f| panic!("ping {id}: {f:?}"));
    }
    assert_eq!(bus.ping(40), Err(Fault::Timeout));
    // Torque on, then one SYNC_WRITE of goals and one read of every present position.
    let (torque, goal, present, width) = match protocol {
        Protocol::V1 => (
            table::v1::TORQUE_ENABLE as u16,
            table::v1::GOAL_POSITION as u16,
            table::v1::PRESENT_POSITION as u16,
            2,
        ),
        Protocol::V2 => (
            table::v2::TORQUE_ENABLE,
            table::v2::GOAL_POSITION,
            table::v2::PRESENT_POSITION,
            4,
        ),
    };
    for &id in &ids {
        bus.write(id, torque, &[1]).unwrap();
    }
    let cal = Calibration::default();
    let goals: Vec<(u8, Vec<u8>)> = ids
        .iter()
        .map(|&id| {
            let t = cal.ticks(0.01 * id as f64) as u32;
            (id, t.to_le_bytes()[..width].to_vec())
        })
        .collect();
    let items: Vec<(u8, &[u8])> = goals.iter().map(|(id, d)| (*id, d.as_slice())).collect();
    bus.sync_write(goal, width as u16, &items).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    let replies = bus.read_many(present, width as u16, &ids);
    assert_eq!(replies.len(), 31);
    for (id, r) in ids.iter().zip(&replies) {
        let s = r.as_ref().unwrap_or_else(|f| panic!("id {id}: {f:?}"));
        let mut b = [0u8; 4];
        b[..width].copy_from_slice(&s.params[..width]);
        let angle = cal.angle_rad(i32::from_le_bytes(b) as i64);
        assert!(
            (angle - 0.01 * *id as f64).abs() < 2.0 * table::RAD_PER_TICK,
            "id {id}: {angle}"
        );
    }
    // Faults: id 3 drops every reply, id 5 corrupts, id 7 reports overload; the others answer.
    {
        let mut e = emu.lock().unwrap();
        e.servos.get_mut(&3).unwrap().faults = Faults {
            drop_every: 1,
            ..Default::default()
        };
        e.servos.get_mut(&5).unwrap().faults = Faults {
            corrupt_every: 1,
            ..Default::default()
        };
        e.servos.get_mut(&7).unwrap().faults = Faults {
            error_bits: 0x20,
            ..Default::default()
        };
    }
    let replies = bus.read_many(present, width as u16, &ids);
    for (id, r) in ids.iter().zip(&replies) {
        match id {
            3 => assert_eq!(r, &Err(Fault::Timeout), "id 3"),
            5 => assert!(matches!(r, Err(Fault::Corrupt(_))), "id 5: {r:?}"),
            7 => assert_eq!(r.as_ref().unwrap().error, 0x20),
            _ => assert!(r.is_ok(), "id {id}: {r:?}"),
        }
    }
    assert!(
        bus.stats.timeouts >= 2 && bus.stats.corrupt >= 1,
        "{:?}",
        bus.stats
    );
    // A servo whose reply comes later than the computed timeout is a timeout for it alone;
    // one delayed within the margin still answers; the late reply does not poison the next one.
    {
        let mut e = emu.lock().unwrap();
        e.wire_baud = Some(1_000_000);
        for s in e.servos.values_mut() {
            s.faults = Faults::default();
        }
        e.servos.get_mut(&9).unwrap().faults = Faults {
            delay_us: 500,
            ..Default::default()
        };
    }
    let r = bus.read(9, present, width as u16);
    assert!(r.is_ok(), "500 µs late is inside the margin: {r:?}");
    late_reply_from_9(&mut bus, &emu, present, width as u16);
    let r = bus.read(10, present, width as u16);
    assert_eq!(
        r.map(|s| s.id),
        Ok(10),
        "a late reply does not poison the next transaction"
    );
    // A late reply from the same id to another request (its length differs) is not taken for
    // the awaited one: the driver's 1-byte torque read-back must not read a position byte.
    late_reply_from_9(&mut bus, &emu, present, width as u16);
    let torque = match protocol {
        Protocol::V1 => table::v1::TORQUE_ENABLE as u16,
        Protocol::V2 => table::v2::TORQUE_ENABLE,
    };
    let r = bus.read(9, torque, 1).expect("the awaited reply");
    assert_eq!(r.params.len(), 1, "{r:?}");
}

/// A read of servo 9 whose reply comes 100 ms late: a timeout now, and the reply lands in the
/// port's buffer for whatever transaction comes next.
fn late_reply_from_9(
    bus: &mut Bus<Box<dyn serialport::SerialPort>>,
    emu: &Arc<Mutex<Emulator>>,
    addr: u16,
    len: u16,
) {
    emu.lock().unwrap().servos.get_mut(&9).unwrap().faults = Faults {
        delay_us: 100_000,
        ..Default::default()
    };
    assert_eq!(bus.read(9, addr, len), Err(Fault::Timeout));
    std::thread::sleep(Duration::from_millis(120));
    emu.lock().unwrap().servos.get_mut(&9).unwrap().faults = Faults::default();
}

/// Both protocols one after the other, not as two tests side by side: each emulator busy-waits
/// out its wire time on a core of its own, and two of them beside the two tests' threads on a
/// 2-core machine made a reply "500 µs late, inside the 3 ms margin" miss it once.
#[test]
fn bus_cycles_through_a_pty_on_both_protocols() {
    cycle(Protocol::V1);
    cycle(Protocol::V2);
}
