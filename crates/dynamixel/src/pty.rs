//! The emulator on a pseudo-terminal, so the real driver opens it like a device: a pty pair, the
//! emulator serving the master side in a thread, and optionally a symlink at a path of the
//! user's choice pointing at the slave side.

use crate::emulator::Emulator;
use std::io;
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// How servo time passes for an emulator on a pty.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// With the wall clock: the servos move by the time between requests (a robot's worth of
    /// servos for `pipesnake dxl emulate`, the bench and the end-to-end tests).
    RealTime,
    /// Only when the owner calls [`Emulator::advance`]: the driver's bytes still cross a real pty,
    /// but what the servos do no longer depends on how loaded the machine is (the conformance
    /// suite).
    Manual,
}

/// Serves `emu` on a new pty in real time; returns the slave's device path (also linked at
/// `link`).
pub fn serve(emu: Arc<Mutex<Emulator>>, link: Option<&Path>) -> io::Result<PathBuf> {
    serve_with(emu, link, Clock::RealTime)
}

/// [`serve`] with the servos' clock chosen.
pub fn serve_with(
    emu: Arc<Mutex<Emulator>>,
    link: Option<&Path>,
    clock: Clock,
) -> io::Result<PathBuf> {
    let (mut master, mut slave) = (0, 0);
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: openpty writes two fds and a NUL-terminated name into the buffers given.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            name.as_mut_ptr(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: raw mode on the slave's termios so bytes pass unchanged.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        libc::tcgetattr(slave, &mut t);
        libc::cfmakeraw(&mut t);
        libc::tcsetattr(slave, libc::TCSANOW, &t);
    }
    // SAFETY: name is NUL-terminated by openpty.
    let path = PathBuf::from(
        unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
            .to_string_lossy()
            .into_owned(),
    );
    // SAFETY: both fds are fresh and ours. The slave stays open for the process's life so the
    // master does not see a hang-up between driver sessions.
    let master = std::fs::File::from(unsafe { OwnedFd::from_raw_fd(master) });
    std::mem::forget(unsafe { OwnedFd::from_raw_fd(slave) });
    if let Some(link) = link {
        // Only an earlier emulator's link (a symlink into /dev/pts) is replaced; anything else
        // at that path is someone's file and is left alone.
        match std::fs::symlink_metadata(link) {
            Ok(m)
                if m.file_type().is_symlink()
                    && std::fs::read_link(link).is_ok_and(|t| t.starts_with("/dev/pts/")) =>
            {
                std::fs::remove_file(link)?;
            }
            Ok(_) => {
                return Err(io::Error::new(
                    io::ErrorKind::AlreadyExists,
                    "exists and is not an emulator's link to a pty: not replaced",
                ))
            }
            Err(_) => {}
        }
        std::os::unix::fs::symlink(&path, link)?;
    }
    std::thread::spawn(move || {
        use std::io::{Read, Write};
        let mut f = master;
        let mut rx = Vec::new();
        let mut buf = [0u8; 4096];
        let mut last = std::time::Instant::now();
        let mut wire_bytes = 0usize;
        loop {
            let n = match f.read(&mut buf) {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            };
            rx.extend_from_slice(&buf[..n]);
            let mut out = Vec::new();
            let hold_us;
            let line = line_baud(&f);
            {
                let Ok(mut e) = emu.lock() else { return };
                if e.line_baud.is_some() {
                    // What the driver's side of the pty is set to: a real line's rate.
                    e.line_baud = line.or(e.line_baud);
                }
                let now = std::time::Instant::now();
                if clock == Clock::RealTime {
                    e.advance((now - last).as_secs_f64());
                }
                last = now;
                e.pending_delay_us = 0;
                let before = rx.len();
                e.feed(&mut rx, &mut out);
                // Packets without replies (SYNC_WRITE) still occupy the half-duplex wire: their
                // time is paid before the next reply can start.
                wire_bytes += before - rx.len();
                hold_us = if out.is_empty() {
                    0
                } else {
                    let t = e.wire_us(wire_bytes + out.len()) + e.pending_delay_us;
                    wire_bytes = 0;
                    t
                };
            }
            if hold_us > 0 {
                // The request and the replies on the wire (and any injected servo delay).
                let until = std::time::Instant::now() + std::time::Duration::from_micros(hold_us);
                while std::time::Instant::now() < until {
                    std::hint::spin_loop();
                }
            }
            if !out.is_empty() && f.write_all(&out).is_err() {
                return;
            }
        }
    });
    Ok(path)
}

/// The bit rate the slave side of the pty is set to (the master shares its terminal settings),
/// from `TCGETS2` so that rates without a `Bxxx` constant read right too.
fn line_baud(master: &std::fs::File) -> Option<u32> {
    use std::os::fd::AsRawFd;
    // SAFETY: TCGETS2 fills a termios2 of the right size for this fd.
    let mut t: libc::termios2 = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::ioctl(master.as_raw_fd(), libc::TCGETS2 as _, &mut t) };
    (rc == 0 && t.c_ospeed > 0).then_some(t.c_ospeed)
}
