//! The driver's side of the bus: instruction packets out, status packets back, with read
//! timeouts computed from the baud rate and the expected reply length, and every reply accounted
//! for — a missing, corrupt or foreign reply is a [`Fault`] for that servo, never a panic and
//! never silently dropped. One `read_many` is one BULK_READ (1.0) or SYNC_READ (2.0): never one
//! READ per servo.

use crate::protocol::{v1 as p1, v2 as p2, DecodeError, Status};
use crate::table::Protocol;
use std::io;
use std::time::{Duration, Instant};

/// A byte link to the bus (a serial port, a pty, a test double).
pub trait Port {
    /// Writes all of `bytes`.
    fn send(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// Reads what is available within `timeout`; 0 on timeout.
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;
}

impl Port for Box<dyn serialport::SerialPort> {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        io::Write::write_all(self, bytes)?;
        io::Write::flush(self)
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        // A zero timeout polls; a short one is rounded up to what the port can wait.
        self.set_timeout(if timeout.is_zero() {
            timeout
        } else {
            timeout.max(Duration::from_micros(100))
        })
        .map_err(io::Error::other)?;
        match io::Read::read(self, buf) {
            Ok(n) => Ok(n),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut
                        | io::ErrorKind::WouldBlock
                        | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(e),
        }
    }
}

/// What went wrong with one servo's reply.
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    /// No reply within the timeout.
    Timeout,
    /// A reply whose checksum/CRC did not match.
    Corrupt(DecodeError),
    /// The port failed.
    Io(String),
}

/// Counters of a bus.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stats {
    /// Packets sent.
    pub sent: u64,
    /// Good replies.
    pub replies: u64,
    /// Timeouts.
    pub timeouts: u64,
    /// Corrupt replies.
    pub corrupt: u64,
    /// Bytes of unexpected replies discarded.
    pub discarded: u64,
}

/// The bus.
pub struct Bus<P: Port> {
    port: P,
    /// The protocol.
    pub protocol: Protocol,
    /// Baud rate, bit/s.
    pub baud: u32,
    /// Fixed allowance per transaction for adapter latency and servo turnaround, µs.
    pub margin_us: u64,
    rx: Vec<u8>,
    /// Counters.
    pub stats: Stats,
    /// When the last write returned from the port, CLOCK_MONOTONIC ns.
    pub last_sent_ns: u64,
    /// Busy-poll the port while waiting for replies instead of sleeping in the kernel: saves a
    /// wake-up per transaction (tens of µs on a VM) at the price of a busy core.
    pub spin: bool,
}

impl<P: Port> Bus<P> {
    /// A bus on `port`.
    pub fn new(port: P, protocol: Protocol, baud: u32) -> Self {
        Bus {
            port,
            protocol,
            baud,
            margin_us: 3_000,
            rx: Vec::with_capacity(4096),
            stats: Stats::default(),
            last_sent_ns: 0,
            spin: false,
        }
    }

    /// Wire time of `bytes` bytes (10 bits each), µs.
    pub fn wire_us(&self, bytes: usize) -> u64 {
        (bytes as u64 * 10 * 1_000_000).div_ceil(self.baud as u64)
    }

    fn status_len(&self, params: usize) -> usize {
        match self.protocol {
            Protocol::V1 => 6 + params,
            Protocol::V2 => 11 + params,
        }
    }

    fn decode(&self, buf: &[u8]) -> Result<(Status, usize), (DecodeError, usize)> {
        match self.protocol {
            Protocol::V1 => p1::decode_status(buf),
            Protocol::V2 => p2::decode_status(buf),
        }
    }

    /// Reads and drops what arrives until `quiet` passes without a byte, and returns how many
    /// bytes that was (counted as discarded). After a request that timed out its reply may still
    /// come; on 1.0 a reply names no address, so a late one of the same length would be taken
    /// for the next request's (seen: a servo's present position read as its voltage).
    pub fn discard_input(&mut self, quiet: Duration) -> usize {
        self.rx.clear();
        let mut buf = [0u8; 256];
        let mut dropped = 0;
        while let Ok(n @ 1..) = self.port.recv(&mut buf, quiet) {
            dropped += n;
        }
        self.stats.discarded += dropped as u64;
        dropped
    }

    /// Sends a packet that gets no reply (SYNC_WRITE, broadcast). Whatever has arrived since the
    /// last transaction is dropped first (counted as discarded): no request is outstanding when
    /// a packet goes out, so those bytes are replies that came after their timeout, and on 1.0
    /// (no address in a reply) a late reply of the same id and length would read as the next
    /// request's — a servo's position of a cycle before, stamped now.
    pub fn send(&mut self, packet: &[u8]) -> Result<(), Fault> {
        self.rx.clear();
        let mut buf = [0u8; 256];
        while let Ok(n @ 1..) = self.port.recv(&mut buf, Duration::ZERO) {
            self.stats.discarded += n as u64;
        }
        self.stats.sent += 1;
        let sent = self.port.send(packet).map_err(|e| Fault::Io(e.to_string()));
        self.last_sent_ns = pipesnake_types::monotonic_ns();
        sent
    }

    /// Sends `packet` and collects one reply per id of `expect` (in bus order), each with
    /// `params` parameter bytes, within a timeout computed from the wire time.
    pub fn transact(
        &mut self,
        packet: &[u8],
        expect: &[(u8, usize)],
    ) -> Vec<Result<Status, Fault>> {
        self.transact_after(&[], packet, expect)
    }

    /// As [`Bus::transact`], with `before` (a packet that gets no reply, e.g. the SYNC_WRITE of
    /// the same cycle) sent back to back in the same write.
    pub fn transact_after(
        &mut self,
        before: &[u8],
        packet: &[u8],
        expect: &[(u8, usize)],
    ) -> Vec<Result<Status, Fault>> {
        let mut bytes = Vec::with_capacity(before.len() + packet.len());
        bytes.extend_from_slice(before);
        bytes.extend_from_slice(packet);
        if !before.is_empty() {
            self.stats.sent += 1;
        }
        let packet = bytes.as_slice();
        if let Err(f) = self.send(packet) {
            return expect.iter().map(|_| Err(f.clone())).collect();
        }
        let reply_bytes: usize = expect.iter().map(|(_, p)| self.status_len(*p)).sum();
        let budget = Duration::from_micros(
            self.wire_us(packet.len() + reply_bytes) * 3 / 2 + self.margin_us,
        );
        let deadline = Instant::now() + budget;
        let mut out: Vec<Option<Result<Status, Fault>>> = vec![None; expect.len()];
        let mut next = 0;
        let mut buf = [0u8; 1024];
        while next < expect.len() {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            let wait = if self.spin {
                Duration::ZERO
            } else {
                deadline - now
            };
            match self.port.recv(&mut buf, wait) {
                Ok(0) => continue,
                Ok(n) => self.rx.extend_from_slice(&buf[..n]),
                Err(e) => {
                    let f = Fault::Io(e.to_string());
                    for o in out.iter_mut().skip(next) {
                        *o = Some(Err(f.clone()));
                    }
                    return out.into_iter().map(|o| o.unwrap()).collect();
                }
            }
            loop {
                match self.decode(&self.rx) {
                    Ok((status, n)) => {
                        self.rx.drain(..n);
                        // Replies come in request order; a later id means the ones before it
                        // did not answer.
                        // A reply of another length is not the one awaited (a late reply to an
                        // earlier request from the same id): discarded, never misread.
                        let fits =
                            |len: usize| status.params.is_empty() || status.params.len() == len;
                        match expect[next..]
                            .iter()
                            .position(|(id, len)| *id == status.id && fits(*len))
                        {
                            Some(k) => {
                                for o in out.iter_mut().skip(next).take(k) {
                                    *o = Some(Err(Fault::Timeout));
                                }
                                out[next + k] = Some(Ok(status));
                                next += k + 1;
                            }
                            None => self.stats.discarded += n as u64,
                        }
                        if next >= expect.len() {
                            break;
                        }
                    }
                    Err((DecodeError::Incomplete, skip)) => {
                        self.rx.drain(..skip);
                        break;
                    }
                    Err((e, n)) => {
                        self.rx.drain(..n.max(1).min(self.rx.len()));
                        if next < expect.len() {
                            out[next] = Some(Err(Fault::Corrupt(e)));
                            next += 1;
                        }
                    }
                }
            }
        }
        let out: Vec<Result<Status, Fault>> = out
            .into_iter()
            .map(|o| o.unwrap_or(Err(Fault::Timeout)))
            .collect();
        for r in &out {
            match r {
                Ok(_) => self.stats.replies += 1,
                Err(Fault::Timeout) => self.stats.timeouts += 1,
                Err(Fault::Corrupt(_)) => self.stats.corrupt += 1,
                Err(Fault::Io(_)) => {}
            }
        }
        out
    }

    /// PING one servo; its model number on 2.0 (1.0 PING carries none: read address 0).
    pub fn ping(&mut self, id: u8) -> Result<Status, Fault> {
        let (pkt, params) = match self.protocol {
            Protocol::V1 => (p1::ping(id), 0),
            Protocol::V2 => (p2::ping(id), 3),
        };
        self.transact(&pkt, &[(id, params)]).remove(0)
    }

    /// READ `len` bytes at `addr`.
    pub fn read(&mut self, id: u8, addr: u16, len: u16) -> Result<Status, Fault> {
        let pkt = match self.protocol {
            Protocol::V1 => p1::read(id, addr as u8, len as u8),
            Protocol::V2 => p2::read(id, addr, len),
        };
        self.transact(&pkt, &[(id, len as usize)]).remove(0)
    }

    /// WRITE `data` at `addr` (with its status reply).
    pub fn write(&mut self, id: u8, addr: u16, data: &[u8]) -> Result<Status, Fault> {
        let pkt = match self.protocol {
            Protocol::V1 => p1::write(id, addr as u8, data),
            Protocol::V2 => p2::write(id, addr, data),
        };
        self.transact(&pkt, &[(id, 0)]).remove(0)
    }

    /// One SYNC_WRITE of `len` bytes at `addr`.
    pub fn sync_write(&mut self, addr: u16, len: u16, items: &[(u8, &[u8])]) -> Result<(), Fault> {
        let pkt = match self.protocol {
            Protocol::V1 => p1::sync_write(addr as u8, len as u8, items),
            Protocol::V2 => p2::sync_write(addr, len, items),
        };
        self.send(&pkt)
    }

    /// One BULK_READ (1.0) or SYNC_READ (2.0) of `len` bytes at `addr` from every id.
    pub fn read_many(&mut self, addr: u16, len: u16, ids: &[u8]) -> Vec<Result<Status, Fault>> {
        self.read_many_after(&[], addr, len, ids)
    }

    /// As [`Bus::read_many`], after `before` in the same write (one bus cycle: goals, then reads).
    pub fn read_many_after(
        &mut self,
        before: &[u8],
        addr: u16,
        len: u16,
        ids: &[u8],
    ) -> Vec<Result<Status, Fault>> {
        let pkt = match self.protocol {
            Protocol::V1 => {
                let items: Vec<(u8, u8, u8)> =
                    ids.iter().map(|&id| (id, addr as u8, len as u8)).collect();
                p1::bulk_read(&items)
            }
            Protocol::V2 => p2::sync_read(addr, len, ids),
        };
        let expect: Vec<(u8, usize)> = ids.iter().map(|&id| (id, len as usize)).collect();
        self.transact_after(before, &pkt, &expect)
    }
}
