//! A fixed-rate loop clock on CLOCK_MONOTONIC with absolute deadlines, so the period does not
//! drift with the work done in it; late ticks are counted, not silently absorbed.

use pipesnake_types::monotonic_ns;

/// Wakes every `period_ns` on an absolute schedule.
pub struct Ticker {
    period_ns: u64,
    next_ns: u64,
    /// How many periods behind the schedule a tick may start before the schedule restarts
    /// (the periods in between skipped); until then late ticks run back to back.
    catch_up_periods: u64,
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
            catch_up_periods: 1,
            overruns: 0,
        }
    }

    /// A ticker that, behind its schedule by up to `periods` periods, runs the late ticks back
    /// to back instead of skipping them (at least 1, [`Ticker::new`]'s). For a plant: each tick
    /// is robot time, and one slow step (a contact-heavy MuJoCo step, the host busy for a few
    /// tens of milliseconds) must not drop the periods after it while the plant can step faster
    /// than real time on average; a plant slower than that for longer still falls behind by
    /// more than `periods` and restarts, and the skipped periods are counted where they are
    /// judged (`pipesnake_servo::Pace`).
    pub fn with_catch_up(period_ns: u64, periods: u64) -> Self {
        Ticker {
            catch_up_periods: periods.max(1),
            ..Ticker::new(period_ns)
        }
    }

    /// Sleeps until the next deadline (at most `max_sleep_ns` at a time so that signals are seen)
    /// and returns its time, ns.
    pub fn wait(&mut self) -> u64 {
        let deadline = self.next_ns;
        let now = monotonic_ns();
        if now > deadline + self.catch_up_periods * self.period_ns {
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

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 2_000_000;

    /// Ticks started after a stall of `stall_periods` periods, and how many of the next
    /// `ticks` ticks' deadlines were in the past (run back to back).
    fn after_a_stall(mut t: Ticker, stall_periods: u64, ticks: usize) -> (u64, usize) {
        t.wait();
        sleep_until(monotonic_ns() + stall_periods * P);
        let mut late = 0;
        for _ in 0..ticks {
            let before = monotonic_ns();
            let deadline = t.wait();
            if deadline < before {
                late += 1;
            }
        }
        (t.overruns, late)
    }

    #[test]
    fn a_ticker_skips_the_periods_of_a_stall_longer_than_one() {
        let (overruns, late) = after_a_stall(Ticker::new(P), 5, 3);
        assert_eq!(overruns, 1);
        // The schedule restarted at the first tick after the stall: none late after it.
        assert!(late <= 1, "{late}");
    }

    #[test]
    fn a_catching_up_ticker_runs_the_stalled_periods_back_to_back() {
        let (overruns, late) = after_a_stall(Ticker::with_catch_up(P, 10), 5, 8);
        assert_eq!(overruns, 0);
        // The five periods of the stall are run late, one after the other.
        assert!(late >= 4, "{late}");
        // Beyond its budget it restarts like the plain ticker.
        let (overruns, _) = after_a_stall(Ticker::with_catch_up(P, 3), 8, 3);
        assert_eq!(overruns, 1);
    }
}
