//! State files written off the control tick. The planner and the plant save their state every
//! tick so that a restarted process resumes where the robot is; but a write into the page cache
//! can block for as long as the kernel likes when it throttles writers with too many dirty pages
//! (seen: 860 ms right after a 4 GB build, the planner missing its deadline and the robot holding
//! "servos blind"). A [`StateSaver`] owns one writer thread per file: the tick hands it the newest
//! bytes and goes on; the writer replaces the file atomically (a temporary beside it, then a
//! rename), always with the newest bytes offered — one slow write skips the ticks in between,
//! it never queues them. What the writer last managed, and since when it fails, is read back
//! with [`StateSaver::status`], so the process still reports a full disk as a fault.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

/// What the writer has done so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SaveStatus {
    /// The tick of the newest bytes on disk (`None`: nothing written yet).
    pub saved_tick: Option<u64>,
    /// Since the write of which tick saving fails, and the newest error; `None` while it works.
    pub failing: Option<(u64, String)>,
    /// Writes that failed, over the saver's life.
    pub failed_writes: u64,
}

#[derive(Default)]
struct Slot {
    pending: Option<(u64, Vec<u8>)>,
    /// The writer is busy with bytes it took (so `flush` waits for it too).
    writing: bool,
    stop: bool,
    status: SaveStatus,
}

struct Shared {
    slot: Mutex<Slot>,
    wake: Condvar,
}

impl Shared {
    /// The lock is only ever held for a few field moves; a writer that panicked inside it left
    /// no half-done state behind, so a poisoned lock is taken as it is.
    fn lock(&self) -> MutexGuard<'_, Slot> {
        self.slot.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A state file written by its own thread; see the module comment.
pub struct StateSaver {
    path: PathBuf,
    shared: Arc<Shared>,
    writer: Option<JoinHandle<()>>,
}

impl StateSaver {
    /// Starts the writer thread for `path`. Fails only when the OS refuses a thread.
    pub fn new(path: &Path) -> std::io::Result<StateSaver> {
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot::default()),
            wake: Condvar::new(),
        });
        let writer = {
            let shared = shared.clone();
            let path = path.to_path_buf();
            std::thread::Builder::new()
                .name("state-saver".into())
                .spawn(move || write_loop(&shared, &path))?
        };
        Ok(StateSaver {
            path: path.to_path_buf(),
            shared,
            writer: Some(writer),
        })
    }

    /// A saver for `path` when a state file is configured, `None` when not; the error names the
    /// file (the OS refused a thread).
    pub fn configured(path: Option<&Path>) -> Result<Option<StateSaver>, crate::Error> {
        path.map(|p| {
            StateSaver::new(p).map_err(|e| {
                crate::Error::Failed(format!(
                    "starting the writer of the state file {}: {e}",
                    p.display()
                ))
            })
        })
        .transpose()
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Hands the writer the state of `tick`; bytes offered before and not yet written are
    /// dropped (the newest state is the only one worth having). Never waits for the disk.
    pub fn offer(&self, tick: u64, bytes: Vec<u8>) {
        self.shared.lock().pending = Some((tick, bytes));
        self.shared.wake.notify_one();
    }

    /// What the writer has done so far.
    pub fn status(&self) -> SaveStatus {
        self.shared.lock().status.clone()
    }

    /// Waits until everything offered so far is written (or failed), and returns the status.
    pub fn flush(&self) -> SaveStatus {
        let mut slot = self.shared.lock();
        while slot.pending.is_some() || slot.writing {
            slot = self
                .shared
                .wake
                .wait(slot)
                .unwrap_or_else(|p| p.into_inner());
        }
        slot.status.clone()
    }
}

impl Drop for StateSaver {
    /// Writes what is pending, then ends the writer.
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        self.shared.wake.notify_all();
        if let Some(w) = self.writer.take() {
            let _ = w.join();
        }
    }
}

fn write_loop(shared: &Shared, path: &Path) {
    let tmp = path.with_extension("tmp");
    loop {
        let (tick, bytes) = {
            let mut slot = shared.lock();
            loop {
                if let Some(p) = slot.pending.take() {
                    slot.writing = true;
                    break p;
                }
                if slot.stop {
                    return;
                }
                slot = shared.wake.wait(slot).unwrap_or_else(|p| p.into_inner());
            }
        };
        let result = std::fs::write(&tmp, &bytes)
            .map_err(|e| format!("writing {}: {e}", tmp.display()))
            .and_then(|()| {
                std::fs::rename(&tmp, path)
                    .map_err(|e| format!("renaming to {}: {e}", path.display()))
            });
        let mut slot = shared.lock();
        slot.writing = false;
        let status = &mut slot.status;
        match result {
            Ok(()) => {
                status.saved_tick = Some(tick);
                status.failing = None;
            }
            Err(e) => {
                status.failed_writes += 1;
                let since = status.failing.as_ref().map_or(tick, |(t, _)| *t);
                status.failing = Some((since, e));
            }
        }
        drop(slot);
        shared.wake.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_newest_offer_is_on_disk_after_a_flush_and_failures_are_reported_until_it_works_again() {
        let dir = std::env::temp_dir().join(format!("pipesnake-saver-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("x.state");
        let saver = StateSaver::new(&path).unwrap();
        for t in 1..=50u64 {
            saver.offer(t, format!("tick {t}").into_bytes());
        }
        let st = saver.flush();
        assert_eq!(st.saved_tick, Some(50));
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "tick 50");
        assert!(st.failing.is_none());

        // A directory where the temporary file goes: the write fails, named, from its tick on.
        std::fs::create_dir_all(path.with_extension("tmp")).unwrap();
        saver.offer(51, b"tick 51".to_vec());
        saver.flush();
        saver.offer(52, b"tick 52".to_vec());
        let st = saver.flush();
        assert_eq!(st.saved_tick, Some(50));
        let (since, why) = st.failing.expect("the failure is reported");
        assert_eq!(since, 51);
        assert!(why.contains("x.tmp"), "{why}");
        assert_eq!(st.failed_writes, 2);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "tick 50");

        std::fs::remove_dir(path.with_extension("tmp")).unwrap();
        saver.offer(53, b"tick 53".to_vec());
        let st = saver.flush();
        assert_eq!((st.saved_tick, st.failing), (Some(53), None));

        // Dropping the saver writes what is pending.
        saver.offer(54, b"tick 54".to_vec());
        drop(saver);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "tick 54");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
