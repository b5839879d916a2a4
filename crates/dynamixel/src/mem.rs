//! The emulator behind an in-memory [`Port`]: the real bus and driver code against a robot's
//! worth of emulated MX-64s, in one thread, without a pty or a kernel wake-up. Time is the
//! caller's: the emulated servos move only when [`EmulatorHandle::advance`] says so, so a test
//! that drives the bus cycle by cycle sees the same bytes on every run.

use crate::bus::Port;
use crate::emulator::Emulator;
use std::io;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

/// A port whose far end is an [`Emulator`].
pub struct EmulatorPort {
    emu: Arc<Mutex<Emulator>>,
    rx: Vec<u8>,
    replies: Vec<u8>,
}

/// The test's hold on the emulator behind an [`EmulatorPort`]: its time and its faults.
#[derive(Clone)]
pub struct EmulatorHandle(Arc<Mutex<Emulator>>);

impl EmulatorHandle {
    /// The emulator, to inject faults or read a control table.
    pub fn lock(&self) -> MutexGuard<'_, Emulator> {
        // A panic while a test held the lock leaves the emulator as it was: keep using it.
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Lets `dt_s` of servo time pass: positions move toward their goals, wheels turn.
    pub fn advance(&self, dt_s: f64) {
        self.lock().advance(dt_s);
    }
}

impl EmulatorPort {
    /// A port to `emu`, and the handle that keeps its time.
    pub fn new(emu: Emulator) -> (EmulatorPort, EmulatorHandle) {
        let emu = Arc::new(Mutex::new(emu));
        (
            EmulatorPort {
                emu: emu.clone(),
                rx: Vec::new(),
                replies: Vec::new(),
            },
            EmulatorHandle(emu),
        )
    }
}

impl Port for EmulatorPort {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.rx.extend_from_slice(bytes);
        let mut emu = self.emu.lock().unwrap_or_else(|p| p.into_inner());
        emu.feed(&mut self.rx, &mut self.replies);
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], _timeout: Duration) -> io::Result<usize> {
        // Every reply is complete the moment the request is fed: what is not here now never comes.
        let n = buf.len().min(self.replies.len());
        buf[..n].copy_from_slice(&self.replies[..n]);
        self.replies.drain(..n);
        Ok(n)
    }
}
