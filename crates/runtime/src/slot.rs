//! A state kept in a memory-mapped file, stored by the tick itself with a copy into the page
//! cache: no write call, no thread, no lag. A process that is killed (SIGKILL, a panic) and
//! restarted must find the state of its last tick: the planner its plan (or the robot would
//! replan from an older body and step back), a plant its body. State written off the tick by a
//! thread of its own was behind by as long as that thread was kept from running: a clean-clone
//! CI run, two cores shared with other stacks, saw the kinematic simulator resume 6 mm (12 ticks)
//! behind the body it had published, and the planner a tick behind the plan it had sent. Written
//! on the tick with `write(2)` instead, a store can block for as long as the kernel throttles
//! writers with too many dirty pages (seen: 860 ms right after a 4 GB build). Stores into a
//! shared mapping are in the kernel's page cache the moment they are made and outlive the
//! process that made them; the kernel writes them back to the disk on its own schedule, so what
//! a whole-machine power loss leaves is as old as that (nothing here calls `fsync`). A page the
//! kernel wrote back is write-protected again, and the next store's fault can be throttled like a
//! write, though only once per writeback of a page, not at every store; a slot on a tmpfs
//! (`/run`) has no writeback at all (and no state after a reboot).
//!
//! Layout (native endianness, every field 8-byte aligned), two records so that a process killed
//! in the middle of a store leaves the previous record whole:
//!
//! ```text
//! 0   magic   b"pssslot1"
//! 8   capacity_bytes   u64: the payload room of each record
//! 16  seq      u64: stores made; record `seq % 2` is the newest
//! 64  record 0 { tick u64, len u64, checksum u64, payload [u8; capacity] }
//!     record 1 (the same)
//! ```
//!
//! A record is valid when its checksum (64-bit FNV-1a over tick, len and payload) matches; a
//! zeroed record never does. The file's blocks are reserved when it is opened (`posix_fallocate`),
//! so a full disk is an error at open, never a SIGBUS at a store.

use std::fs::{File, OpenOptions};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{fence, AtomicU64, Ordering};

const MAGIC: &[u8; 8] = b"pssslot1";
const HEADER_BYTES: usize = 64;
const RECORD_HEADER_BYTES: usize = 24;

/// 64-bit FNV-1a over the record's tick, length and payload.
fn checksum(tick: u64, payload: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |b: u8| {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    };
    tick.to_ne_bytes().into_iter().for_each(&mut eat);
    (payload.len() as u64)
        .to_ne_bytes()
        .into_iter()
        .for_each(&mut eat);
    payload.iter().copied().for_each(&mut eat);
    h
}

fn record_stride(capacity_bytes: usize) -> usize {
    RECORD_HEADER_BYTES + capacity_bytes.div_ceil(8) * 8
}

fn file_bytes(capacity_bytes: usize) -> usize {
    HEADER_BYTES + 2 * record_stride(capacity_bytes)
}

/// The writer's end: the one process that stores into the file.
pub struct StateSlot {
    path: PathBuf,
    map: *mut u8,
    len: usize,
    capacity_bytes: usize,
    seq: u64,
    _file: File,
}

// SAFETY: the mapping is owned by this value alone; moving it to another thread moves that
// ownership (no shared references into it are handed out).
unsafe impl Send for StateSlot {}

impl StateSlot {
    /// Opens (or creates) the slot at `path` with room for `capacity_bytes` per record. A file
    /// that already is a slot of that capacity keeps its records (the state stays readable until
    /// the first store); anything else there is replaced by an empty slot. Errors name the file.
    pub fn open(path: &Path, capacity_bytes: usize) -> Result<StateSlot, String> {
        let name = path.display();
        let len = file_bytes(capacity_bytes);
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| format!("opening the state slot {name}: {e}"))?;
        let existing = file
            .metadata()
            .map_err(|e| format!("reading the size of the state slot {name}: {e}"))?
            .len();
        let fresh = existing != len as u64;
        if fresh {
            file.set_len(0)
                .map_err(|e| format!("emptying the state slot {name}: {e}"))?;
        }
        // SAFETY: a plain call on an open descriptor; it returns an errno, it sets none.
        let rc = unsafe { libc::posix_fallocate(file.as_raw_fd(), 0, len as libc::off_t) };
        if rc != 0 {
            return Err(format!(
                "reserving {len} bytes for the state slot {name}: {}",
                std::io::Error::from_raw_os_error(rc)
            ));
        }
        // SAFETY: a shared read-write mapping of `len` bytes the file now has (reserved above).
        let map = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if map == libc::MAP_FAILED {
            return Err(format!(
                "mapping the state slot {name}: {}",
                std::io::Error::last_os_error()
            ));
        }
        let mut slot = StateSlot {
            path: path.to_path_buf(),
            map: map.cast(),
            len,
            capacity_bytes,
            seq: 0,
            _file: file,
        };
        let bytes = slot.bytes_mut();
        let ours = bytes[..8] == MAGIC[..]
            && u64::from_ne_bytes(bytes[8..16].try_into().unwrap()) == capacity_bytes as u64;
        if fresh || !ours {
            bytes.fill(0);
            bytes[..8].copy_from_slice(MAGIC);
            bytes[8..16].copy_from_slice(&(capacity_bytes as u64).to_ne_bytes());
        } else {
            slot.seq = slot.seq_cell().load(Ordering::Acquire);
        }
        Ok(slot)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the path still names the file this slot stores into. A slot's stores go into the
    /// file it opened; removed (a cleaner, an operator) or replaced by another file there, they
    /// reach no one who opens the path, and a restarted process would find no state or a stale
    /// one. A `stat` and an `fstat`: for a check now and then, not every tick.
    pub fn check(&self) -> Result<(), String> {
        use std::os::unix::fs::MetadataExt;
        let name = self.path.display();
        let ours = self
            ._file
            .metadata()
            .map_err(|e| format!("reading the state slot {name}: {e}"))?;
        match std::fs::metadata(&self.path) {
            Ok(there) if (there.dev(), there.ino()) == (ours.dev(), ours.ino()) => Ok(()),
            Ok(_) => Err(format!(
                "the state slot {name} was replaced by another file: what is stored no longer reaches it"
            )),
            Err(e) => Err(format!(
                "the state slot {name} is gone ({e}): what is stored no longer reaches it"
            )),
        }
    }

    /// The payload room of a record, bytes.
    pub fn capacity_bytes(&self) -> usize {
        self.capacity_bytes
    }

    fn bytes_mut(&mut self) -> &mut [u8] {
        // SAFETY: `map` is a live mapping of `len` bytes owned by `self`.
        unsafe { std::slice::from_raw_parts_mut(self.map, self.len) }
    }

    fn seq_cell(&self) -> &AtomicU64 {
        // SAFETY: offset 16 of a page-aligned mapping is 8-byte aligned and inside it; only
        // atomics touch these 8 bytes after `open`.
        unsafe { AtomicU64::from_ptr(self.map.add(16).cast()) }
    }

    /// Stores `payload` as the state of `tick`: into the older record, then the sequence that
    /// makes it the newest. A copy and a checksum; no system call. Fails (and stores nothing)
    /// when the payload is larger than the record.
    pub fn store(&mut self, tick: u64, payload: &[u8]) -> Result<(), String> {
        if payload.len() > self.capacity_bytes {
            return Err(format!(
                "the state of tick {tick} is {} bytes, the slot {} holds {}",
                payload.len(),
                self.path.display(),
                self.capacity_bytes
            ));
        }
        let next = self.seq + 1;
        let at = HEADER_BYTES + (next % 2) as usize * record_stride(self.capacity_bytes);
        let sum = checksum(tick, payload);
        let bytes = self.bytes_mut();
        bytes[at..at + 8].copy_from_slice(&tick.to_ne_bytes());
        bytes[at + 8..at + 16].copy_from_slice(&(payload.len() as u64).to_ne_bytes());
        bytes[at + 16..at + 24].copy_from_slice(&sum.to_ne_bytes());
        bytes[at + 24..at + 24 + payload.len()].copy_from_slice(payload);
        fence(Ordering::Release);
        self.seq_cell().store(next, Ordering::Release);
        self.seq = next;
        Ok(())
    }
}

impl Drop for StateSlot {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `open`, unmapped once.
        unsafe { libc::munmap(self.map.cast(), self.len) };
    }
}

/// What a slot file holds: the newest whole record as `(tick, payload)`, `Ok(None)` when there
/// is no file or no valid record yet; an error naming the file when it is not a slot or cannot
/// be read.
pub fn load(path: &Path) -> Result<Option<(u64, Vec<u8>)>, String> {
    let name = path.display();
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("reading the state slot {name}: {e}")),
    };
    let word = |at: usize| u64::from_ne_bytes(bytes[at..at + 8].try_into().unwrap());
    if bytes.len() < HEADER_BYTES || bytes[..8] != MAGIC[..] {
        return Err(format!("{name} is not a state slot (no `pssslot1` header)"));
    }
    let capacity_bytes = word(8) as usize;
    if bytes.len() as u64 != file_bytes(capacity_bytes) as u64 {
        return Err(format!(
            "{name}: {} bytes, a slot of {capacity_bytes}-byte records has {}",
            bytes.len(),
            file_bytes(capacity_bytes)
        ));
    }
    let seq = word(16);
    let record = |i: u64| {
        let at = HEADER_BYTES + (i % 2) as usize * record_stride(capacity_bytes);
        let (tick, len, sum) = (word(at), word(at + 8) as usize, word(at + 16));
        if len > capacity_bytes {
            return None;
        }
        let payload = &bytes[at + 24..at + 24 + len];
        (checksum(tick, payload) == sum).then(|| (tick, payload.to_vec()))
    };
    // The newest record; the other one if the newest is torn (a power loss mid-writeback).
    Ok(record(seq).or_else(|| seq.checked_sub(1).and_then(record)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pipesnake-slot-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn the_newest_store_is_read_back_and_survives_reopening() {
        let d = dir("newest");
        let path = d.join("plant.state");
        assert_eq!(load(&path), Ok(None), "no file yet");
        let mut slot = StateSlot::open(&path, 100).unwrap();
        assert_eq!(load(&path), Ok(None), "no record yet");
        for t in 1..=5u64 {
            slot.store(t, format!("tick {t}").as_bytes()).unwrap();
            assert_eq!(load(&path), Ok(Some((t, format!("tick {t}").into_bytes()))));
        }
        drop(slot);
        // A new writer keeps the records until it stores, then goes on from them.
        let mut slot = StateSlot::open(&path, 100).unwrap();
        assert_eq!(load(&path), Ok(Some((5, b"tick 5".to_vec()))));
        slot.store(6, b"tick 6").unwrap();
        assert_eq!(load(&path), Ok(Some((6, b"tick 6".to_vec()))));
        // Too large: refused, named, nothing stored.
        let e = slot.store(7, &[0u8; 101]).unwrap_err();
        assert!(e.contains("101 bytes") && e.contains("plant.state"), "{e}");
        assert_eq!(load(&path), Ok(Some((6, b"tick 6".to_vec()))));
        // The path named: the slot's own file; removed or replaced, said.
        assert_eq!(slot.check(), Ok(()));
        let kept = d.join("kept.state");
        std::fs::rename(&path, &kept).unwrap();
        let e = slot.check().unwrap_err();
        assert!(e.contains("is gone") && e.contains("plant.state"), "{e}");
        std::fs::write(&path, b"another file").unwrap();
        let e = slot.check().unwrap_err();
        assert!(e.contains("replaced"), "{e}");
        std::fs::rename(&kept, &path).unwrap();
        assert_eq!(slot.check(), Ok(()));
        // Another capacity: a fresh slot.
        drop(slot);
        let _slot = StateSlot::open(&path, 200).unwrap();
        assert_eq!(load(&path), Ok(None));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_torn_newest_record_falls_back_to_the_one_before_and_garbage_is_named() {
        let d = dir("torn");
        let path = d.join("plant.state");
        let mut slot = StateSlot::open(&path, 16).unwrap();
        slot.store(1, b"one").unwrap();
        slot.store(2, b"two").unwrap();
        drop(slot);
        // Tear the newest record (seq 2 → record 0): one payload byte changed.
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[HEADER_BYTES + 24] ^= 0xff;
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(load(&path), Ok(Some((1, b"one".to_vec()))));

        std::fs::write(&path, b"{\"tick\": 3}").unwrap();
        let e = load(&path).unwrap_err();
        assert!(
            e.contains("not a state slot") && e.contains("plant.state"),
            "{e}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_store_made_by_a_killed_process_is_there_for_the_next() {
        // The writer is a child process killed with SIGKILL right after its store returned: no
        // destructor, no flush ran. What it stored is in the file.
        let d = dir("killed");
        let path = d.join("plant.state");
        // SAFETY: fork in a test; the child only stores and waits to be killed.
        let pid = unsafe { libc::fork() };
        assert!(pid >= 0);
        if pid == 0 {
            let mut slot = StateSlot::open(&path, 64).unwrap();
            slot.store(41, b"where the body was").unwrap();
            std::fs::write(d.join("stored"), b"").unwrap();
            loop {
                std::thread::sleep(std::time::Duration::from_secs(1));
            }
        }
        let t0 = std::time::Instant::now();
        while !d.join("stored").exists() {
            assert!(t0.elapsed().as_secs() < 10, "the child never stored");
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        // SAFETY: signalling and reaping our own child.
        unsafe {
            libc::kill(pid, libc::SIGKILL);
            libc::waitpid(pid, std::ptr::null_mut(), 0);
        }
        assert_eq!(load(&path), Ok(Some((41, b"where the body was".to_vec()))));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
