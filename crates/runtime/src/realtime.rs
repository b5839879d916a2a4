//! Real-time set-up of the hot core: pin to one CPU, SCHED_FIFO, mlockall. Each step is tried
//! and reported; one that is not permitted (no CAP_SYS_NICE, a container) is a warning, never a
//! failure, because the stack must still run on a laptop.

/// What was applied.
#[derive(Debug, Default, Clone)]
pub struct Applied {
    /// Pinned to this CPU.
    pub cpu: Option<usize>,
    /// Running SCHED_FIFO at this priority.
    pub fifo_priority: Option<i32>,
    /// Memory locked.
    pub memory_locked: bool,
}

/// Pins the calling thread to `cpu`, sets SCHED_FIFO at `priority` (0: skip) and locks memory.
pub fn apply(cpu: Option<usize>, priority: i32, lock_memory: bool) -> Applied {
    let mut out = Applied::default();
    if let Some(cpu) = cpu {
        // Online CPUs, not this process's affinity mask (which a supervisor may already have set).
        // SAFETY: sysconf takes a constant.
        let available = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as usize;
        if cpu >= available {
            tracing::warn!(
                cpu,
                available,
                "cannot pin to CPU {cpu}: only {available} CPUs; not pinned"
            );
        } else {
            // SAFETY: cpu_set_t is plain data; sched_setaffinity reads it.
            let rc = unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
            };
            if rc == 0 {
                out.cpu = Some(cpu);
            } else {
                tracing::warn!(
                    cpu,
                    "sched_setaffinity failed: {}",
                    std::io::Error::last_os_error()
                );
            }
        }
    }
    if priority > 0 {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: sched_setscheduler reads one sched_param.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            out.fifo_priority = Some(priority);
        } else {
            tracing::warn!(
                priority,
                "SCHED_FIFO not permitted ({}); running with the default scheduler",
                std::io::Error::last_os_error()
            );
        }
    }
    if lock_memory {
        // SAFETY: mlockall takes flags only.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            out.memory_locked = true;
        } else {
            tracing::warn!(
                "mlockall not permitted ({}); memory may page",
                std::io::Error::last_os_error()
            );
        }
    }
    out
}
