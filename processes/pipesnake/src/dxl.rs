//! Set-up tools for a person with 31 new servos: `pipesnake dxl scan` finds every servo (id,
//! model, baud rate, protocol) and `pipesnake dxl set` gives one servo its id, baud rate and
//! return delay. New MX-64s all answer as id 1 at 57600 bps: connect them one at a time.

use anyhow::{anyhow, bail, Result};
use pipesnake_dynamixel::bus::Bus;
use pipesnake_dynamixel::table::{self, Protocol};
use std::path::Path;
use std::time::Duration;

fn open(port: &Path, baud: u32, protocol: u8) -> Result<Bus<Box<dyn serialport::SerialPort>>> {
    let p = match protocol {
        1 => Protocol::V1,
        2 => Protocol::V2,
        other => bail!("protocol {other}: expected 1 or 2"),
    };
    let sp = serialport::new(port.to_string_lossy(), baud)
        .timeout(Duration::from_millis(5))
        .open()
        .map_err(|e| anyhow!("opening {}: {e}", port.display()))?;
    Ok(Bus::new(sp, p, baud))
}

/// Pings ids 0..=max_id at each baud and protocol; prints what answers.
pub fn scan(port: &Path, bauds: &[u32], protocols: &[u8], max_id: u8) -> Result<()> {
    let mut found = 0;
    for &protocol in protocols {
        for &baud in bauds {
            let mut bus = open(port, baud, protocol)?;
            bus.margin_us = 1_500;
            for id in 0..=max_id.min(252) {
                if bus.ping(id).is_ok() {
                    let model = bus
                        .read(id, 0, 2)
                        .map(|s| u16::from_le_bytes([s.params[0], s.params[1]]))
                        .unwrap_or(0);
                    let name = match model {
                        table::MODEL_MX64_V1 | table::MODEL_MX64_V2 => "MX-64",
                        _ => "unknown model",
                    };
                    println!(
                        "id {id:3}  model {model:4} ({name})  protocol {protocol}  {baud} bps"
                    );
                    found += 1;
                }
            }
        }
    }
    println!("{found} servo(s) found");
    Ok(())
}

/// Writes a servo's id, baud-rate register and return delay.
pub fn set(
    port: &Path,
    baud: u32,
    protocol: u8,
    id: u8,
    new_id: Option<u8>,
    baud_register: Option<u8>,
    return_delay: Option<u8>,
) -> Result<()> {
    let mut bus = open(port, baud, protocol)?;
    bus.ping(id).map_err(|f| {
        anyhow!("servo {id} does not answer at {baud} bps, protocol {protocol}: {f:?}")
    })?;
    let (a_id, a_baud, a_delay) = match bus.protocol {
        Protocol::V1 => (
            table::v1::ID as u16,
            table::v1::BAUD_RATE as u16,
            table::v1::RETURN_DELAY as u16,
        ),
        Protocol::V2 => (table::v2::ID, table::v2::BAUD_RATE, table::v2::RETURN_DELAY),
    };
    if let Some(d) = return_delay {
        bus.write(id, a_delay, &[d])
            .map_err(|f| anyhow!("return delay: {f:?}"))?;
        println!("id {id}: return delay register = {d}");
    }
    if let Some(b) = baud_register {
        bus.write(id, a_baud, &[b])
            .map_err(|f| anyhow!("baud rate: {f:?}"))?;
        println!("id {id}: baud rate register = {b} (reconnect at the new rate)");
    }
    if let Some(n) = new_id {
        if n >= 253 {
            bail!("--new-id {n}: ids are 0..=252");
        }
        bus.write(id, a_id, &[n])
            .map_err(|f| anyhow!("id: {f:?}"))?;
        println!("id {id} -> {n}");
    }
    Ok(())
}
