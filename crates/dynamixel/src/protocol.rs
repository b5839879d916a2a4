//! Dynamixel packets, protocol 1.0 and 2.0: encoding of instruction packets, decoding of status
//! packets from a byte stream, checksums (1.0), CRC-16 and byte stuffing (2.0). No I/O.
//!
//! Protocol 1.0: `FF FF ID LEN INST P… CHK`, LEN = parameters + 2,
//! CHK = ~(ID + LEN + INST + ΣP) & 0xFF; a status packet has ERR in place of INST.
//! Protocol 2.0: `FF FF FD 00 ID LEN_L LEN_H INST P… CRC_L CRC_H`, LEN = stuffed parameters + 3,
//! CRC-16 (polynomial 0x8005, init 0, no reflection) over everything before it; in INST and the
//! parameters every `FF FF FD` is followed by a stuffed `FD`. A status packet has INST = 0x55 and
//! ERR as its first parameter.

use std::fmt;

/// Broadcast id.
pub const BROADCAST_ID: u8 = 0xFE;

/// Instruction codes (shared by both protocols unless noted).
pub mod inst {
    /// PING.
    pub const PING: u8 = 0x01;
    /// READ.
    pub const READ: u8 = 0x02;
    /// WRITE.
    pub const WRITE: u8 = 0x03;
    /// SYNC_READ (2.0 only).
    pub const SYNC_READ: u8 = 0x82;
    /// SYNC_WRITE.
    pub const SYNC_WRITE: u8 = 0x83;
    /// BULK_READ.
    pub const BULK_READ: u8 = 0x92;
    /// BULK_WRITE (2.0 only).
    pub const BULK_WRITE: u8 = 0x93;
    /// Status packet marker (2.0).
    pub const STATUS: u8 = 0x55;
}

/// Why bytes did not make a status packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DecodeError {
    /// Not enough bytes yet for a whole packet.
    Incomplete,
    /// The checksum or CRC does not match.
    Checksum {
        /// Computed.
        expected: u16,
        /// Received.
        received: u16,
    },
    /// A length field that cannot be right.
    BadLength(usize),
    /// A 2.0 packet whose instruction is not a status (0x55).
    NotStatus(u8),
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::Incomplete => write!(f, "incomplete packet"),
            DecodeError::Checksum { expected, received } => {
                write!(
                    f,
                    "checksum mismatch: computed {expected:#06x}, received {received:#06x}"
                )
            }
            DecodeError::BadLength(n) => write!(f, "impossible length field {n}"),
            DecodeError::NotStatus(i) => {
                write!(f, "instruction {i:#04x} where a status (0x55) was expected")
            }
        }
    }
}

impl std::error::Error for DecodeError {}

/// A decoded status packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status {
    /// The servo's id.
    pub id: u8,
    /// The error byte (1.0: the error bits; 2.0: bit 7 hardware alert, low bits the result).
    pub error: u8,
    /// The parameters (unstuffed).
    pub params: Vec<u8>,
}

/// Protocol 1.0.
pub mod v1 {
    use super::*;

    /// ~(sum) & 0xFF over id, length, instruction and parameters.
    pub fn checksum(bytes: &[u8]) -> u8 {
        !bytes.iter().fold(0u8, |a, b| a.wrapping_add(*b))
    }

    /// An instruction packet.
    pub fn packet(id: u8, instruction: u8, params: &[u8]) -> Vec<u8> {
        let mut p = Vec::with_capacity(params.len() + 6);
        p.extend_from_slice(&[0xFF, 0xFF, id, (params.len() + 2) as u8, instruction]);
        p.extend_from_slice(params);
        p.push(checksum(&p[2..]));
        p
    }

    /// PING.
    pub fn ping(id: u8) -> Vec<u8> {
        packet(id, inst::PING, &[])
    }

    /// READ `len` bytes at `addr`.
    pub fn read(id: u8, addr: u8, len: u8) -> Vec<u8> {
        packet(id, inst::READ, &[addr, len])
    }

    /// WRITE `data` at `addr`.
    pub fn write(id: u8, addr: u8, data: &[u8]) -> Vec<u8> {
        let mut p = vec![addr];
        p.extend_from_slice(data);
        packet(id, inst::WRITE, &p)
    }

    /// SYNC_WRITE of `len` bytes at `addr` to each (id, data); every data must be `len` long.
    pub fn sync_write(addr: u8, len: u8, items: &[(u8, &[u8])]) -> Vec<u8> {
        let mut p = vec![addr, len];
        for (id, data) in items {
            debug_assert_eq!(data.len(), len as usize);
            p.push(*id);
            p.extend_from_slice(data);
        }
        packet(BROADCAST_ID, inst::SYNC_WRITE, &p)
    }

    /// BULK_READ of (id, addr, len) items; replies come one servo after another in this order.
    pub fn bulk_read(items: &[(u8, u8, u8)]) -> Vec<u8> {
        let mut p = vec![0x00];
        for (id, addr, len) in items {
            p.extend_from_slice(&[*len, *id, *addr]);
        }
        packet(BROADCAST_ID, inst::BULK_READ, &p)
    }

    /// Decodes the status packet at the start of `buf` (after skipping bytes before a header);
    /// returns it and the number of bytes consumed.
    pub fn decode_status(buf: &[u8]) -> Result<(Status, usize), (DecodeError, usize)> {
        let start = buf
            .windows(2)
            .position(|w| w == [0xFF, 0xFF])
            .ok_or((DecodeError::Incomplete, 0))?;
        let b = &buf[start..];
        if b.len() < 6 {
            return Err((DecodeError::Incomplete, start));
        }
        let len = b[3] as usize;
        if len < 2 {
            return Err((DecodeError::BadLength(len), start + 2));
        }
        let total = len + 4;
        if b.len() < total {
            return Err((DecodeError::Incomplete, start));
        }
        let expected = checksum(&b[2..total - 1]);
        if expected != b[total - 1] {
            return Err((
                DecodeError::Checksum {
                    expected: expected as u16,
                    received: b[total - 1] as u16,
                },
                start + total,
            ));
        }
        Ok((
            Status {
                id: b[2],
                error: b[4],
                params: b[5..total - 1].to_vec(),
            },
            start + total,
        ))
    }

    /// A status packet (what a servo, or the emulator, sends).
    pub fn status(id: u8, error: u8, params: &[u8]) -> Vec<u8> {
        packet(id, error, params)
    }

    /// Decodes an instruction packet (what the emulator receives): (id, instruction, params).
    pub fn decode_instruction(
        buf: &[u8],
    ) -> Result<((u8, u8, Vec<u8>), usize), (DecodeError, usize)> {
        // Same framing as a status packet, with INST in the error byte's place.
        decode_status(buf).map(|(s, n)| ((s.id, s.error, s.params), n))
    }
}

/// Protocol 2.0.
pub mod v2 {
    use super::*;

    const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];

    /// CRC-16 of the Dynamixel 2.0 protocol (polynomial 0x8005, init 0, MSB first).
    pub fn crc16(bytes: &[u8]) -> u16 {
        let mut crc: u16 = 0;
        for &b in bytes {
            crc ^= (b as u16) << 8;
            for _ in 0..8 {
                crc = if crc & 0x8000 != 0 {
                    (crc << 1) ^ 0x8005
                } else {
                    crc << 1
                };
            }
        }
        crc
    }

    /// Inserts an `FD` after every `FF FF FD` (byte stuffing).
    pub fn stuff(data: &[u8]) -> Vec<u8> {
        let mut out = Vec::with_capacity(data.len() + 4);
        for &b in data {
            out.push(b);
            let n = out.len();
            if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] {
                out.push(0xFD);
            }
        }
        out
    }

    /// Removes stuffing: `FF FF FD FD` → `FF FF FD`.
    pub fn unstuff(data: &[u8]) -> Vec<u8> {
        let mut out = Vec::with_capacity(data.len());
        let mut i = 0;
        while i < data.len() {
            out.push(data[i]);
            let n = out.len();
            if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] && data.get(i + 1) == Some(&0xFD) {
                i += 1;
            }
            i += 1;
        }
        out
    }

    /// An instruction packet (parameters are stuffed here).
    pub fn packet(id: u8, instruction: u8, params: &[u8]) -> Vec<u8> {
        let mut body = vec![instruction];
        body.extend_from_slice(params);
        let body = stuff(&body);
        let len = body.len() + 2;
        let mut p = Vec::with_capacity(len + 7);
        p.extend_from_slice(&HEADER);
        p.push(id);
        p.extend_from_slice(&(len as u16).to_le_bytes());
        p.extend_from_slice(&body);
        let crc = crc16(&p);
        p.extend_from_slice(&crc.to_le_bytes());
        p
    }

    /// PING.
    pub fn ping(id: u8) -> Vec<u8> {
        packet(id, inst::PING, &[])
    }

    /// READ `len` bytes at `addr`.
    pub fn read(id: u8, addr: u16, len: u16) -> Vec<u8> {
        let mut p = addr.to_le_bytes().to_vec();
        p.extend_from_slice(&len.to_le_bytes());
        packet(id, inst::READ, &p)
    }

    /// WRITE `data` at `addr`.
    pub fn write(id: u8, addr: u16, data: &[u8]) -> Vec<u8> {
        let mut p = addr.to_le_bytes().to_vec();
        p.extend_from_slice(data);
        packet(id, inst::WRITE, &p)
    }

    /// SYNC_READ of `len` bytes at `addr` from `ids` (replies in id order).
    pub fn sync_read(addr: u16, len: u16, ids: &[u8]) -> Vec<u8> {
        let mut p = addr.to_le_bytes().to_vec();
        p.extend_from_slice(&len.to_le_bytes());
        p.extend_from_slice(ids);
        packet(BROADCAST_ID, inst::SYNC_READ, &p)
    }

    /// SYNC_WRITE of `len` bytes at `addr` to each (id, data).
    pub fn sync_write(addr: u16, len: u16, items: &[(u8, &[u8])]) -> Vec<u8> {
        let mut p = addr.to_le_bytes().to_vec();
        p.extend_from_slice(&len.to_le_bytes());
        for (id, data) in items {
            debug_assert_eq!(data.len(), len as usize);
            p.push(*id);
            p.extend_from_slice(data);
        }
        packet(BROADCAST_ID, inst::SYNC_WRITE, &p)
    }

    /// BULK_READ of (id, addr, len) items.
    pub fn bulk_read(items: &[(u8, u16, u16)]) -> Vec<u8> {
        let mut p = vec![];
        for (id, addr, len) in items {
            p.push(*id);
            p.extend_from_slice(&addr.to_le_bytes());
            p.extend_from_slice(&len.to_le_bytes());
        }
        packet(BROADCAST_ID, inst::BULK_READ, &p)
    }

    /// BULK_WRITE of (id, addr, data) items.
    pub fn bulk_write(items: &[(u8, u16, &[u8])]) -> Vec<u8> {
        let mut p = vec![];
        for (id, addr, data) in items {
            p.push(*id);
            p.extend_from_slice(&addr.to_le_bytes());
            p.extend_from_slice(&(data.len() as u16).to_le_bytes());
            p.extend_from_slice(data);
        }
        packet(BROADCAST_ID, inst::BULK_WRITE, &p)
    }

    /// A status packet (what a servo, or the emulator, sends).
    pub fn status(id: u8, error: u8, params: &[u8]) -> Vec<u8> {
        let mut p = vec![error];
        p.extend_from_slice(params);
        packet(id, inst::STATUS, &p)
    }

    /// Decodes an instruction packet (what the emulator receives): (id, instruction, params).
    pub fn decode_instruction(
        buf: &[u8],
    ) -> Result<((u8, u8, Vec<u8>), usize), (DecodeError, usize)> {
        let (id, body, n) = decode_frame(buf)?;
        Ok(((id, body[0], body[1..].to_vec()), n))
    }

    fn decode_frame(buf: &[u8]) -> Result<(u8, Vec<u8>, usize), (DecodeError, usize)> {
        let start = buf
            .windows(4)
            .position(|w| w == HEADER)
            .ok_or((DecodeError::Incomplete, buf.len().saturating_sub(3)))?;
        let b = &buf[start..];
        if b.len() < 7 {
            return Err((DecodeError::Incomplete, start));
        }
        let len = u16::from_le_bytes([b[5], b[6]]) as usize;
        if len < 3 {
            return Err((DecodeError::BadLength(len), start + 4));
        }
        let total = 7 + len;
        if b.len() < total {
            return Err((DecodeError::Incomplete, start));
        }
        let expected = crc16(&b[..total - 2]);
        let received = u16::from_le_bytes([b[total - 2], b[total - 1]]);
        if expected != received {
            return Err((DecodeError::Checksum { expected, received }, start + total));
        }
        Ok((b[4], unstuff(&b[7..total - 2]), start + total))
    }

    /// Decodes the status packet at the start of `buf` (after skipping bytes before a header);
    /// returns it and the number of bytes consumed.
    pub fn decode_status(buf: &[u8]) -> Result<(Status, usize), (DecodeError, usize)> {
        let (id, body, n) = decode_frame(buf)?;
        if body[0] != inst::STATUS {
            return Err((DecodeError::NotStatus(body[0]), n));
        }
        if body.len() < 2 {
            return Err((DecodeError::BadLength(body.len()), n));
        }
        Ok((
            Status {
                id,
                error: body[1],
                params: body[2..].to_vec(),
            },
            n,
        ))
    }
}

#[cfg(test)]
mod tests {
    //! Every vector of `reference/dynamixel-vectors.md`.
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    #[test]
    fn protocol1_instruction_vectors() {
        // The manual's row reads "addr 12 = 100", but its bytes carry two data bytes (0x64, 0xAA):
        // LEN 5 = 3 parameters + 2, and the checksum DC covers both.
        assert_eq!(
            v1::write(1, 0x0C, &[0x64, 0xAA]),
            hex("FF FF 01 05 03 0C 64 AA DC")
        );
        assert_eq!(v1::ping(1), hex("FF FF 01 02 01 FB"));
        assert_eq!(v1::read(1, 43, 1), hex("FF FF 01 04 02 2B 01 CC"));
        assert_eq!(
            v1::sync_write(
                30,
                4,
                &[
                    (0, &[0x10, 0x00, 0x50, 0x01]),
                    (1, &[0x20, 0x02, 0x60, 0x03])
                ]
            ),
            hex("FF FF FE 0E 83 1E 04 00 10 00 50 01 01 20 02 60 03 67")
        );
        assert_eq!(
            v1::bulk_read(&[(1, 30, 2), (2, 36, 2)]),
            hex("FF FF FE 09 92 00 02 01 1E 02 02 24 1D")
        );
        let p = |v: u16| v.to_le_bytes();
        assert_eq!(
            v1::sync_write(30, 2, &[(1, &p(2048)), (2, &p(2048)), (3, &p(2048))]),
            hex("FF FF FE 0D 83 1E 02 01 00 08 02 00 08 03 00 08 33")
        );
        let ps = |a: u16, b: u16| [a.to_le_bytes(), b.to_le_bytes()].concat();
        assert_eq!(
            v1::sync_write(
                30,
                4,
                // The SDK row's id 3 speed is 200 with bit 10 set (wheel-mode direction): 0x04C8.
                &[
                    (1, &ps(2048, 0)),
                    (2, &ps(1024, 100)),
                    (3, &ps(0, 200 | 0x400))
                ]
            ),
            hex("FF FF FE 13 83 1E 04 01 00 08 00 00 02 00 04 64 00 03 00 00 C8 04 07")
        );
        assert_eq!(
            v1::bulk_read(&[(1, 36, 2), (2, 36, 2)]),
            hex("FF FF FE 09 92 00 02 01 24 02 02 24 17")
        );
        assert_eq!(v1::read(1, 36, 2), hex("FF FF 01 04 02 24 02 D2"));
    }

    #[test]
    fn protocol1_status_vectors() {
        let (s, n) = v1::decode_status(&hex("FF FF 01 04 00 00 08 F2")).unwrap();
        assert_eq!(
            (
                s.id,
                s.error,
                u16::from_le_bytes([s.params[0], s.params[1]]),
                n
            ),
            (1, 0, 2048, 8)
        );
        let (s, _) = v1::decode_status(&hex("FF FF 02 04 00 E8 03 0E")).unwrap();
        assert_eq!(u16::from_le_bytes([s.params[0], s.params[1]]), 1000);
        assert_eq!(
            v1::status(2, 0, &1000u16.to_le_bytes()),
            hex("FF FF 02 04 00 E8 03 0E")
        );
        // Corrupt, short, and garbage before the header.
        let mut bad = hex("FF FF 01 04 00 00 08 F2");
        bad[6] ^= 1;
        assert!(matches!(
            v1::decode_status(&bad),
            Err((DecodeError::Checksum { .. }, 8))
        ));
        assert!(matches!(
            v1::decode_status(&hex("FF FF 01 04 00")),
            Err((DecodeError::Incomplete, 0))
        ));
        let (s, n) = v1::decode_status(&hex("00 13 FF FF 01 04 00 00 08 F2")).unwrap();
        assert_eq!((s.id, n), (1, 10));
    }

    #[test]
    fn protocol2_crc_and_instruction_vectors() {
        assert_eq!(v2::crc16(b"123456789"), 0xFEE8);
        assert_eq!(v2::ping(1), hex("FF FF FD 00 01 03 00 01 19 4E"));
        assert_eq!(
            v2::read(1, 132, 4),
            hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15")
        );
        assert_eq!(
            v2::write(1, 116, &512u32.to_le_bytes()),
            hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89")
        );
        assert_eq!(
            v2::sync_read(132, 4, &[1, 2]),
            hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA")
        );
        assert_eq!(
            v2::sync_write(
                116,
                4,
                &[(1, &150u32.to_le_bytes()), (2, &170u32.to_le_bytes())]
            ),
            hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87")
        );
        assert_eq!(
            v2::bulk_read(&[(1, 144, 2), (2, 146, 1)]),
            hex("FF FF FD 00 FE 0D 00 92 01 90 00 02 00 02 92 00 01 00 1A 05")
        );
        assert_eq!(
            v2::bulk_write(&[(1, 32, &[0xA0, 0x00]), (2, 31, &[0x50])]),
            hex("FF FF FD 00 FE 10 00 93 01 20 00 02 00 A0 00 02 1F 00 01 00 50 B7 68")
        );
        assert_eq!(
            v2::sync_write(
                116,
                4,
                &[(1, &2048u32.to_le_bytes()), (2, &1024u32.to_le_bytes())]
            ),
            hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 00 08 00 00 02 00 04 00 00 98 4C")
        );
        assert_eq!(
            v2::write(1, 116, &[0xFF, 0xFF, 0xFD, 0x00]),
            hex("FF FF FD 00 01 0A 00 03 74 00 FF FF FD FD 00 21 E7")
        );
    }

    #[test]
    fn protocol2_status_vectors_and_faults() {
        for (bytes, id, value) in [
            ("FF FF FD 00 01 08 00 55 00 00 08 00 00 1C 38", 1, 2048u32),
            ("FF FF FD 00 02 08 00 55 00 00 04 00 00 4C 32", 2, 1024),
            ("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0", 1, 166),
        ] {
            let (s, n) = v2::decode_status(&hex(bytes)).unwrap();
            assert_eq!((s.id, s.error, n), (id, 0, 15));
            assert_eq!(u32::from_le_bytes(s.params[..4].try_into().unwrap()), value);
            assert_eq!(v2::status(id, 0, &value.to_le_bytes()), hex(bytes));
        }
        let mut bad = hex("FF FF FD 00 01 08 00 55 00 00 08 00 00 1C 38");
        bad[13] = 0;
        assert!(matches!(
            v2::decode_status(&bad),
            Err((DecodeError::Checksum { .. }, 15))
        ));
        assert!(matches!(
            v2::decode_status(&v2::ping(1)),
            Err((DecodeError::NotStatus(1), _))
        ));
        // Stuffing round-trips, including a run that ends in FF FF FD.
        for data in [
            vec![0xFF, 0xFF, 0xFD, 0x00],
            vec![1, 0xFF, 0xFF, 0xFD],
            vec![0xFF, 0xFF, 0xFD, 0xFD, 0xFF],
        ] {
            assert_eq!(v2::unstuff(&v2::stuff(&data)), data);
        }
        let (s, _) = v2::decode_status(&v2::status(3, 0x80, &[0xFF, 0xFF, 0xFD, 7])).unwrap();
        assert_eq!((s.error, s.params), (0x80, vec![0xFF, 0xFF, 0xFD, 7]));
    }
}
