//! A robot's worth of MX-64s on a byte stream: the bus emulator behind `pipesnake dxl emulate`
//! and the driver's tests. Each servo has a control table; positions move toward their goals
//! at the servo's speed, wheel-mode servos turn at their goal speed, and faults can be injected
//! per servo (dropped replies, corrupt checksums, error bits, reply delays). Both protocols.
//!
//! What a real bus does when things go wrong, as far as the driver's safety depends on it:
//! a cut cable ([`Emulator::cut`]: nothing arrives, nothing answers, every servo goes on with
//! its last goals — on 1.0 a wheel keeps turning); the 2.0 bus watchdog (address 98: no packet
//! for its value × 20 ms and the servo stops, wheels at 0 and joints where they are, its goals
//! refused until the watchdog is written again); an alarm shutdown ([`Emulator::shut_down`]:
//! torque off, the overload bit in every status packet, torque refused until a reboot). Every
//! write of torque off is counted per servo, so a test can show a driver never made one.

use crate::protocol::{inst, v1 as p1, v2 as p2, BROADCAST_ID};
use crate::table::{self, Protocol};
use std::collections::BTreeMap;

/// Faults to inject for one servo.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Faults {
    /// Drop every n-th reply (0: never, 1: always).
    pub drop_every: u32,
    /// Corrupt the checksum of every n-th reply (0: never).
    pub corrupt_every: u32,
    /// Error bits set in every status packet.
    pub error_bits: u8,
    /// Extra reply delay, µs (only with wire timing).
    pub delay_us: u32,
}

/// One emulated servo.
#[derive(Debug, Clone)]
pub struct Servo {
    /// Control table bytes.
    pub table: [u8; 256],
    /// Present position with sub-tick precision.
    position: f64,
    /// Faults.
    pub faults: Faults,
    replies: u32,
    /// Time since the last packet addressed to it, s (the 2.0 bus watchdog's clock).
    since_packet_s: f64,
    /// Shut down by its alarm: torque stays off until a reboot.
    pub shut_down: bool,
    /// Writes of torque off it received.
    pub torque_off_writes: u32,
    /// Mounted the other way round: its joint turns opposite to its ticks (what the person
    /// watching a wiggle sees, [`Servo::watched`]).
    pub reversed: bool,
    /// Signed ticks it has turned since it was last watched.
    turned_ticks: f64,
    /// Its joint's speed measurement ([`SPEED_WINDOW_S`]).
    speed: SpeedWindow,
    /// The direction of its first clear motion since it was last watched (+1 / −1 in ticks).
    first_motion: f64,
}

/// Ticks a servo must turn before the person watching sees which way it went.
const VISIBLE_TICKS: f64 = 10.0;

impl Servo {
    fn turn(&mut self, ticks: f64) {
        self.turned_ticks += ticks;
        if self.first_motion == 0.0 && self.turned_ticks.abs() > VISIBLE_TICKS {
            self.first_motion = self.turned_ticks.signum();
        }
    }

    /// What a person watching the joint saw since they last looked: +1 it turned the way its
    /// ticks count up (the joint's positive way when it is mounted as the default map assumes),
    /// −1 the other way (also what a reversed servo counting up shows), 0 no visible motion.
    pub fn watched(&mut self) -> i8 {
        let seen = self.first_motion * if self.reversed { -1.0 } else { 1.0 };
        self.turned_ticks = 0.0;
        self.first_motion = 0.0;
        seen as i8
    }
}

/// The emulated bus.
#[derive(Debug, Clone)]
pub struct Emulator {
    /// The protocol it answers.
    pub protocol: Protocol,
    /// The servos by id.
    pub servos: BTreeMap<u8, Servo>,
    /// Maximum joint speed, ticks/s (MX-64: 78 rpm ≈ 5325 ticks/s).
    pub max_speed_ticks_s: f64,
    /// Emulate the wire: replies are held back by the time the request and the replies take on
    /// a bus at this baud rate (10 bits a byte), plus each servo's injected delay. None: instant.
    pub wire_baud: Option<u32>,
    /// Injected delay accumulated by the replies of the current packet, µs.
    pub pending_delay_us: u64,
    /// The cable is cut: packets are lost, nobody answers.
    pub cut: bool,
    /// The bit rate the line is driven at, when the port knows it (the pty reads it from the
    /// terminal settings the driver made): a servo whose baud-rate register selects another rate
    /// hears only noise and answers nothing, as on a real bus. None: every servo hears.
    pub line_baud: Option<u32>,
    /// The instruction being handled (what a status return level allows an answer to).
    instruction: u8,
    /// The servo the packet being handled is addressed to, if it heard it.
    heard: Option<u8>,
    renamed: Vec<(u8, u8, Servo)>,
}

fn rd16(t: &[u8; 256], a: usize) -> u16 {
    u16::from_le_bytes([t[a], t[a + 1]])
}

fn rd32(t: &[u8; 256], a: usize) -> i32 {
    i32::from_le_bytes([t[a], t[a + 1], t[a + 2], t[a + 3]])
}

impl Emulator {
    /// Servos `ids` at their centre position, torque off, factory defaults.
    pub fn new(protocol: Protocol, ids: &[u8]) -> Emulator {
        let mut servos = BTreeMap::new();
        for &id in ids {
            let mut t = [0u8; 256];
            match protocol {
                Protocol::V1 => {
                    t[..2].copy_from_slice(&table::MODEL_MX64_V1.to_le_bytes());
                    t[table::v1::FIRMWARE as usize] = 41;
                    t[table::v1::PRESENT_VOLTAGE as usize] = 148;
                    t[table::v1::PRESENT_TEMPERATURE as usize] = 34;
                    t[table::v1::STATUS_RETURN_LEVEL as usize] = 2;
                    t[table::v1::ID as usize] = id;
                    t[table::v1::BAUD_RATE as usize] = 1;
                    t[table::v1::RETURN_DELAY as usize] = 250;
                    t[table::v1::CCW_ANGLE_LIMIT as usize..][..2]
                        .copy_from_slice(&4095u16.to_le_bytes());
                    t[table::v1::GOAL_POSITION as usize..][..2]
                        .copy_from_slice(&2048u16.to_le_bytes());
                    t[table::v1::PRESENT_POSITION as usize..][..2]
                        .copy_from_slice(&2048u16.to_le_bytes());
                }
                Protocol::V2 => {
                    t[..2].copy_from_slice(&table::MODEL_MX64_V2.to_le_bytes());
                    t[table::v2::FIRMWARE as usize] = 45;
                    t[table::v2::ID as usize] = id;
                    // 1 Mbps: a robot already set up (the factory's is 57600, register 1).
                    t[table::v2::BAUD_RATE as usize] = 3;
                    t[table::v2::OPERATING_MODE as usize] = 3;
                    t[table::v2::STATUS_RETURN_LEVEL as usize] = 2;
                    t[table::v2::VELOCITY_LIMIT as usize..][..4]
                        .copy_from_slice(&285i32.to_le_bytes());
                    t[table::v2::MAX_POSITION_LIMIT as usize..][..4]
                        .copy_from_slice(&4095i32.to_le_bytes());
                    t[table::v2::PRESENT_VOLTAGE as usize..][..2]
                        .copy_from_slice(&148u16.to_le_bytes());
                    t[table::v2::PRESENT_TEMPERATURE as usize] = 34;
                    t[table::v2::GOAL_POSITION as usize..][..4]
                        .copy_from_slice(&2048i32.to_le_bytes());
                    t[table::v2::PRESENT_POSITION as usize..][..4]
                        .copy_from_slice(&2048i32.to_le_bytes());
                }
            }
            servos.insert(
                id,
                Servo {
                    table: t,
                    position: 2048.0,
                    faults: Faults::default(),
                    replies: 0,
                    since_packet_s: 0.0,
                    shut_down: false,
                    torque_off_writes: 0,
                    reversed: false,
                    turned_ticks: 0.0,
                    speed: SpeedWindow::default(),
                    first_motion: 0.0,
                },
            );
        }
        Emulator {
            protocol,
            servos,
            max_speed_ticks_s: 78.0 / 60.0 * 4096.0,
            wire_baud: None,
            pending_delay_us: 0,
            cut: false,
            line_baud: None,
            instruction: 0,
            heard: None,
            renamed: vec![],
        }
    }

    /// Time the wire takes for `bytes` bytes at `wire_baud` (0 without wire timing), µs.
    pub fn wire_us(&self, bytes: usize) -> u64 {
        self.wire_baud
            .map_or(0, |b| (bytes as u64 * 10 * 1_000_000).div_ceil(b as u64))
    }

    /// Moves every servo by `dt_s` (a joint's present speed is measured over
    /// [`SPEED_WINDOW_S`], as a servo measures it, not per packet).
    pub fn advance(&mut self, dt_s: f64) {
        let max = self.max_speed_ticks_s * dt_s;
        let protocol = self.protocol;
        for s in self.servos.values_mut() {
            s.since_packet_s += dt_s;
            let before = s.position;
            let t = &mut s.table;
            if protocol == Protocol::V2 {
                let wd = t[table::v2::BUS_WATCHDOG as usize];
                if (1..=127).contains(&wd) && s.since_packet_s > wd as f64 * 0.020 {
                    // Bus watchdog error: the servo stops where it is; 0xFF is its -1.
                    t[table::v2::BUS_WATCHDOG as usize] = 0xFF;
                    t[table::v2::GOAL_VELOCITY as usize..][..4]
                        .copy_from_slice(&0i32.to_le_bytes());
                    let here = s.position.round() as i32;
                    t[table::v2::GOAL_POSITION as usize..][..4]
                        .copy_from_slice(&here.to_le_bytes());
                }
            }
            match self.protocol {
                Protocol::V1 => {
                    let torque = t[table::v1::TORQUE_ENABLE as usize] != 0;
                    let wheel = rd16(t, 6) == 0 && rd16(t, 8) == 0;
                    let speed_raw = rd16(t, table::v1::MOVING_SPEED as usize);
                    let mut speed_ticks = 0.0;
                    if torque && wheel {
                        let mag = (speed_raw & 0x3FF) as f64 * table::V1_SPEED_RAD_S
                            / table::RAD_PER_TICK;
                        speed_ticks = if speed_raw & 0x400 != 0 { -mag } else { mag };
                        s.position = (s.position + speed_ticks * dt_s).rem_euclid(4096.0);
                    } else if torque {
                        let goal = rd16(t, table::v1::GOAL_POSITION as usize) as f64;
                        let lim = if speed_raw == 0 {
                            max
                        } else {
                            (speed_raw as f64 * table::V1_SPEED_RAD_S / table::RAD_PER_TICK * dt_s)
                                .min(max)
                        };
                        let step = (goal - s.position).clamp(-lim, lim);
                        s.position += step;
                        speed_ticks = s.speed.measure(step, dt_s);
                    }
                    let p = s.position.round() as u16 % 4096;
                    t[36..38].copy_from_slice(&p.to_le_bytes());
                    let v = ((speed_ticks.abs() * table::RAD_PER_TICK / table::V1_SPEED_RAD_S)
                        .round() as u16)
                        .min(1023)
                        | if speed_ticks < 0.0 { 0x400 } else { 0 };
                    t[38..40].copy_from_slice(&v.to_le_bytes());
                }
                Protocol::V2 => {
                    let torque = t[table::v2::TORQUE_ENABLE as usize] != 0;
                    let mode = t[table::v2::OPERATING_MODE as usize];
                    let mut speed_ticks = 0.0;
                    if torque && mode == 1 {
                        speed_ticks = rd32(t, table::v2::GOAL_VELOCITY as usize) as f64
                            * table::V2_VELOCITY_RAD_S
                            / table::RAD_PER_TICK;
                        s.position += speed_ticks * dt_s;
                    } else if torque {
                        let goal = rd32(t, table::v2::GOAL_POSITION as usize) as f64;
                        let step = (goal - s.position).clamp(-max, max);
                        s.position += step;
                        speed_ticks = s.speed.measure(step, dt_s);
                    }
                    t[132..136].copy_from_slice(&(s.position.round() as i32).to_le_bytes());
                    let v = (speed_ticks * table::RAD_PER_TICK / table::V2_VELOCITY_RAD_S).round()
                        as i32;
                    t[128..132].copy_from_slice(&v.to_le_bytes());
                }
            }
            // What it turned, across the wrap of a 1.0 wheel's 4096 ticks.
            let d = s.position - before;
            s.turn(d - 4096.0 * (d / 4096.0).round());
        }
    }

    /// Whether servo `id` can hear the line: its baud-rate register selects the line's rate.
    pub fn hears(&self, id: u8) -> bool {
        let (Some(line), Some(s)) = (self.line_baud, self.servos.get(&id)) else {
            return true;
        };
        let reg = match self.protocol {
            Protocol::V1 => s.table[table::v1::BAUD_RATE as usize],
            Protocol::V2 => s.table[table::v2::BAUD_RATE as usize],
        };
        table::baud_of_register(self.protocol, reg).is_some_and(|b| table::same_rate(b, line))
    }

    /// Servo `id`'s status return level lets it answer `instruction`.
    fn answers(&self, id: u8, instruction: u8) -> bool {
        let Some(s) = self.servos.get(&id) else {
            return false;
        };
        let level = match self.protocol {
            Protocol::V1 => s.table[table::v1::STATUS_RETURN_LEVEL as usize],
            Protocol::V2 => s.table[table::v2::STATUS_RETURN_LEVEL as usize],
        };
        match instruction {
            inst::PING => true,
            inst::READ | inst::SYNC_READ | inst::BULK_READ => level >= 1,
            _ => level >= 2,
        }
    }

    fn reply(&mut self, id: u8, params: &[u8], out: &mut Vec<u8>) {
        let protocol = self.protocol;
        if !(self.hears(id) || self.heard == Some(id)) || !self.answers(id, self.instruction) {
            return;
        }
        let Some(s) = self.servos.get_mut(&id) else {
            return;
        };
        s.replies += 1;
        s.since_packet_s = 0.0;
        let f = s.faults;
        self.pending_delay_us += f.delay_us as u64;
        if f.drop_every > 0 && s.replies % f.drop_every == 0 {
            return;
        }
        let mut pkt = match protocol {
            Protocol::V1 => p1::status(id, f.error_bits, params),
            Protocol::V2 => p2::status(id, f.error_bits, params),
        };
        if f.corrupt_every > 0 && s.replies % f.corrupt_every == 0 {
            let n = pkt.len();
            pkt[n - 1] ^= 0x5A;
        }
        out.extend_from_slice(&pkt);
    }

    fn read(&self, id: u8, addr: usize, len: usize) -> Option<Vec<u8>> {
        let s = self.servos.get(&id)?;
        (addr + len <= 256).then(|| s.table[addr..addr + len].to_vec())
    }

    fn write(&mut self, id: u8, addr: usize, data: &[u8]) {
        let (torque, goals, watchdog) = match self.protocol {
            Protocol::V1 => (table::v1::TORQUE_ENABLE as usize, 30..34, None),
            Protocol::V2 => (
                table::v2::TORQUE_ENABLE as usize,
                table::v2::GOAL_VELOCITY as usize..table::v2::GOAL_POSITION as usize + 4,
                Some(table::v2::BUS_WATCHDOG as usize),
            ),
        };
        if !self.hears(id) {
            return;
        }
        if let Some(s) = self.servos.get_mut(&id) {
            s.since_packet_s = 0.0;
            if addr + data.len() <= 256 {
                let old = s.table;
                s.table[addr..addr + data.len()].copy_from_slice(data);
                let wrote = |a: usize| (addr..addr + data.len()).contains(&a);
                if wrote(torque) && data[torque - addr] == 0 {
                    s.torque_off_writes += 1;
                }
                if wrote(torque) && s.shut_down {
                    s.table[torque] = 0;
                }
                // In a bus watchdog error the goals are refused until the watchdog is written.
                if let Some(w) = watchdog {
                    if old[w] == 0xFF && !wrote(w) {
                        for a in goals.clone() {
                            s.table[a] = old[a];
                        }
                    }
                }
            }
        }
        // A new id takes effect at once (after the reply, which still comes from the old id).
        let id_addr = match self.protocol {
            Protocol::V1 => table::v1::ID as usize,
            Protocol::V2 => table::v2::ID as usize,
        };
        if (addr..addr + data.len()).contains(&id_addr) {
            let new = data[id_addr - addr];
            if new != id && !self.servos.contains_key(&new) {
                if let Some(s) = self.servos.remove(&id) {
                    self.renamed.push((id, new, s));
                }
            }
        }
    }

    /// Puts servo `id` at `ticks` holding there (goal = present), torque `on`: a robot the
    /// driver finds already braced. False when there is no such servo.
    pub fn place(&mut self, id: u8, ticks: i32, on: bool) -> bool {
        let protocol = self.protocol;
        let Some(s) = self.servos.get_mut(&id) else {
            return false;
        };
        s.position = ticks as f64;
        let t = &mut s.table;
        match protocol {
            Protocol::V1 => {
                let v = (ticks.clamp(0, 4095) as u16).to_le_bytes();
                t[table::v1::PRESENT_POSITION as usize..][..2].copy_from_slice(&v);
                t[table::v1::GOAL_POSITION as usize..][..2].copy_from_slice(&v);
                t[table::v1::TORQUE_ENABLE as usize] = on as u8;
            }
            Protocol::V2 => {
                t[table::v2::PRESENT_POSITION as usize..][..4]
                    .copy_from_slice(&ticks.to_le_bytes());
                t[table::v2::GOAL_POSITION as usize..][..4].copy_from_slice(&ticks.to_le_bytes());
                t[table::v2::TORQUE_ENABLE as usize] = on as u8;
            }
        }
        true
    }

    /// Servo `id`'s present position, ticks (None: no such servo).
    pub fn position_ticks(&self, id: u8) -> Option<f64> {
        self.servos.get(&id).map(|s| s.position)
    }

    /// Servo `id`'s alarm shuts it down (an overload): torque off, the overload bit in every
    /// status packet (2.0: the alert bit, and overload in its hardware error status), torque
    /// refused until a reboot. False when there is no such servo.
    pub fn shut_down(&mut self, id: u8) -> bool {
        let protocol = self.protocol;
        let Some(s) = self.servos.get_mut(&id) else {
            return false;
        };
        s.shut_down = true;
        match protocol {
            Protocol::V1 => {
                s.table[table::v1::TORQUE_ENABLE as usize] = 0;
                s.faults.error_bits |= table::v1::ERR_OVERLOAD;
            }
            Protocol::V2 => {
                s.table[table::v2::TORQUE_ENABLE as usize] = 0;
                s.table[table::v2::HARDWARE_ERROR as usize] |= table::v2::HW_OVERLOAD;
                s.faults.error_bits |= table::v2::ERR_ALERT;
            }
        }
        true
    }

    /// Handles one instruction packet; appends the replies (in bus order) to `out`.
    pub fn handle(&mut self, id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
        self.instruction = instruction;
        // A servo that heard the packet answers it, at the rate it heard it at, even when the
        // packet changed its rate.
        self.heard = (id != BROADCAST_ID && self.hears(id)).then_some(id);
        self.handle_inner(id, instruction, params, out);
        for (old, new, s) in self.renamed.drain(..) {
            if instruction == inst::WRITE && old == id {
                // The status of the WRITE that renamed it, from its old id.
                let pkt = match self.protocol {
                    Protocol::V1 => p1::status(old, s.faults.error_bits, &[]),
                    Protocol::V2 => p2::status(old, s.faults.error_bits, &[]),
                };
                out.extend_from_slice(&pkt);
            }
            self.servos.insert(new, s);
        }
    }

    fn handle_inner(&mut self, id: u8, instruction: u8, params: &[u8], out: &mut Vec<u8>) {
        match (self.protocol, instruction) {
            (_, inst::PING) if id != BROADCAST_ID => {
                let p = match self.protocol {
                    Protocol::V1 => vec![],
                    Protocol::V2 => {
                        let m = self.read(id, 0, 2).unwrap_or_default();
                        vec![
                            m.first().copied().unwrap_or(0),
                            m.get(1).copied().unwrap_or(0),
                            41,
                        ]
                    }
                };
                self.reply(id, &p, out);
            }
            (Protocol::V1, inst::READ) if params.len() == 2 => {
                if let Some(d) = self.read(id, params[0] as usize, params[1] as usize) {
                    self.reply(id, &d, out);
                }
            }
            (Protocol::V2, inst::READ) if params.len() == 4 => {
                let (a, l) = (
                    u16::from_le_bytes([params[0], params[1]]) as usize,
                    u16::from_le_bytes([params[2], params[3]]) as usize,
                );
                if let Some(d) = self.read(id, a, l) {
                    self.reply(id, &d, out);
                }
            }
            (Protocol::V1, inst::WRITE) if !params.is_empty() => {
                self.write(id, params[0] as usize, &params[1..]);
                if id != BROADCAST_ID {
                    self.reply(id, &[], out);
                }
            }
            (Protocol::V2, inst::WRITE) if params.len() >= 2 => {
                self.write(
                    id,
                    u16::from_le_bytes([params[0], params[1]]) as usize,
                    &params[2..],
                );
                if id != BROADCAST_ID {
                    self.reply(id, &[], out);
                }
            }
            (Protocol::V1, inst::SYNC_WRITE) if params.len() >= 2 => {
                let (addr, len) = (params[0] as usize, params[1] as usize);
                for item in params[2..].chunks(len + 1) {
                    if item.len() == len + 1 {
                        self.write(item[0], addr, &item[1..]);
                    }
                }
            }
            (Protocol::V2, inst::SYNC_WRITE) if params.len() >= 4 => {
                let (addr, len) = (
                    u16::from_le_bytes([params[0], params[1]]) as usize,
                    u16::from_le_bytes([params[2], params[3]]) as usize,
                );
                for item in params[4..].chunks(len + 1) {
                    if item.len() == len + 1 {
                        self.write(item[0], addr, &item[1..]);
                    }
                }
            }
            (Protocol::V2, inst::BULK_WRITE) => {
                let mut rest = params;
                while rest.len() >= 5 {
                    let (id, addr, len) = (
                        rest[0],
                        u16::from_le_bytes([rest[1], rest[2]]) as usize,
                        u16::from_le_bytes([rest[3], rest[4]]) as usize,
                    );
                    if rest.len() < 5 + len {
                        break;
                    }
                    self.write(id, addr, &rest[5..5 + len]);
                    rest = &rest[5 + len..];
                }
            }
            (Protocol::V2, inst::BULK_READ) => {
                for item in params.chunks(5) {
                    if let [id, a0, a1, l0, l1] = *item {
                        if let Some(d) = self.read(
                            id,
                            u16::from_le_bytes([a0, a1]) as usize,
                            u16::from_le_bytes([l0, l1]) as usize,
                        ) {
                            self.reply(id, &d, out);
                        }
                    }
                }
            }
            (Protocol::V1, inst::BULK_READ) if !params.is_empty() => {
                for item in params[1..].chunks(3) {
                    if let [len, id, addr] = *item {
                        if let Some(d) = self.read(id, addr as usize, len as usize) {
                            self.reply(id, &d, out);
                        }
                    }
                }
            }
            (Protocol::V2, inst::SYNC_READ) if params.len() >= 4 => {
                let (addr, len) = (
                    u16::from_le_bytes([params[0], params[1]]) as usize,
                    u16::from_le_bytes([params[2], params[3]]) as usize,
                );
                for &id in &params[4..] {
                    if let Some(d) = self.read(id, addr, len) {
                        self.reply(id, &d, out);
                    }
                }
            }
            _ => {
                if id != BROADCAST_ID && self.servos.contains_key(&id) {
                    let bits = match self.protocol {
                        Protocol::V1 => table::v1::ERR_INSTRUCTION,
                        Protocol::V2 => 0x02,
                    };
                    let saved = self.servos[&id].faults.error_bits;
                    self.servos.get_mut(&id).unwrap().faults.error_bits |= bits;
                    self.reply(id, &[], out);
                    self.servos.get_mut(&id).unwrap().faults.error_bits = saved;
                }
            }
        }
    }

    /// Feeds received bytes: every complete instruction packet in `buf` is handled and removed;
    /// a corrupt one is discarded (a real servo stays silent).
    pub fn feed(&mut self, buf: &mut Vec<u8>, out: &mut Vec<u8>) {
        if self.cut {
            buf.clear();
            return;
        }
        loop {
            let r = match self.protocol {
                Protocol::V1 => p1::decode_instruction(buf),
                Protocol::V2 => p2::decode_instruction(buf),
            };
            match r {
                Ok(((id, instruction, params), n)) => {
                    buf.drain(..n);
                    self.handle(id, instruction, &params, out);
                }
                Err((crate::protocol::DecodeError::Incomplete, skip)) => {
                    buf.drain(..skip.min(buf.len()));
                    return;
                }
                Err((_, n)) => {
                    buf.drain(..n.max(1).min(buf.len()));
                }
            }
        }
    }
}

/// How long a joint's present speed is measured over, s. The emulator moves a joint at its
/// speed limit toward each new goal, so within a control cycle it runs and then stands: the
/// distance over the time since the previous packet (as it was) made the reading depend on
/// where in the cycle the packets fell (a 1 rad/s ramp read 0.44–0.98 rad/s on one machine and
/// 1.0 on another). Over at least this window it is the speed of the motion.
pub const SPEED_WINDOW_S: f64 = 0.008;

/// A joint's speed measurement: ticks moved and time elapsed in the open window, and the
/// speed the last full window published.
#[derive(Debug, Clone, Copy, Default)]
struct SpeedWindow {
    ticks: f64,
    s: f64,
    measured_ticks_s: f64,
}

impl SpeedWindow {
    /// One step: `step` ticks in `dt_s`; returns the speed to report, ticks/s (the last full
    /// window's; a step as long as the window is its own window).
    fn measure(&mut self, step: f64, dt_s: f64) -> f64 {
        self.ticks += step;
        self.s += dt_s;
        if self.s >= SPEED_WINDOW_S {
            self.measured_ticks_s = self.ticks / self.s;
            self.ticks = 0.0;
            self.s = 0.0;
        }
        self.measured_ticks_s
    }
}
