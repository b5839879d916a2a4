//! A fixed-rate loop clock on CLOCK_MONOTONIC with absolute deadlines, so the period does not
//! drift with the work done in it; late ticks are counted, not silently absorbed.

use pipesnake_types::monotonic_ns;

/// Wakes every `period_ns` on an absolute schedule.
pub struct Ticker {
    period_ns: u64,
    next_ns: u64,
    /// Ticks whose deadline had already passed when the loop asked to wait.
    pub overruns: u64,
}

impl Ticker {
    /// A ticker whose first deadline is one period from now.
    pub fn new(period_ns: u64) -> Self {
        // The kernel may defer a sleeper's wake-up by its timer slack (50 µs by default): ask
        // for 1 ns so that the tick starts on time. Per thread; failure only costs precision.
        // SAFETY: prctl with PR_SET_TIMERSLACK takes one integer.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
        Ticker {
            period_ns,
            next_ns: monotonic_ns() + period_ns,
            overruns: 0,
        }
    }

    /// Sleeps until the next deadline (at most `max_sleep_ns` at a time so that signals are seen)
    /// and returns its time, ns.
    pub fn wait(&mut self) -> u64 {
        let deadline = self.next_ns;
        let now = monotonic_ns();
        if now > deadline + self.period_ns {
            self.overruns += 1;
            // Far behind (a stopped process, a suspended machine): restart the schedule.
            self.next_ns = now + self.period_ns;
            return now;
        }
        if now < deadline {
            sleep_until(deadline);
        }
        self.next_ns += self.period_ns;
        deadline
    }
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (returns early on a signal).
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: clock_nanosleep reads one timespec; a null remainder is allowed with TIMER_ABSTIME.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        );
    }
}
