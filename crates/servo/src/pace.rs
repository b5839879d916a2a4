//! Whether the plant kept the stack's pace. A simulator steps its plant on its own clock, one
//! step of `dt` per tick of wall period `dt / time_scale`; when a step comes later than a whole
//! period (a time scale the host cannot give it, a starved core), its clock restarts the
//! schedule and the robot time of the periods in between is never simulated, while the planner
//! and the kinematics go on. For the physics plant that is not the robot's motion: wheels rolled
//! less than they were driven, the joints were sent targets the body had no time to follow
//! (seen: case 1 at `--time-scale 2`, the plant stepping 55 % of the ticks, stuck in the elbow
//! with 50 kN on one axle). `pipesnake run` counts it with this, from the ground truth alone: its
//! sequence number (one per plant step, whatever the run's own subscriber missed) against its
//! stamp (when the step was published) over the run, from the plant's first step that applied
//! joint targets (before it, the plant is placing the body and the planner waits for it).

/// The plant's steps against the wall periods they should have filled.
#[derive(Debug, Clone, Copy)]
pub struct Pace {
    period_ns: u64,
    /// The stamp of the first step that applied targets.
    start_ns: Option<u64>,
    /// The newest step's stamp and sequence number.
    last: Option<(u64, u64)>,
    steps: u64,
}

impl Pace {
    /// For a plant stepping once every `period_ns` of wall time (`Config::wall_period_ns`).
    pub fn new(period_ns: u64) -> Self {
        Pace {
            period_ns: period_ns.max(1),
            start_ns: None,
            last: None,
            steps: 0,
        }
    }

    /// A ground truth of sequence number `seq`, published at `stamp_ns`, for the targets of
    /// plan tick `tick` (0: none applied yet). A restarted plant counts on from its first.
    pub fn truth(&mut self, seq: u64, tick: u64, stamp_ns: u64) {
        if self.start_ns.is_none() {
            if tick == 0 {
                return;
            }
            self.start_ns = Some(stamp_ns);
        } else if let Some((_, prev)) = self.last {
            self.steps += if seq > prev { seq - prev } else { 1 };
        }
        self.last = Some((stamp_ns, seq));
    }

    /// Wall periods since the first step that applied targets.
    pub fn ticks(&self) -> u64 {
        match (self.start_ns, self.last) {
            // Steps come on the period's boundaries, late by less than one when kept.
            (Some(t0), Some((t, _))) => {
                (t.saturating_sub(t0) + self.period_ns / 2) / self.period_ns
            }
            _ => 0,
        }
    }

    /// Of those, the periods that had no step of the plant's.
    pub fn lost_ticks(&self) -> u64 {
        self.ticks().saturating_sub(self.steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 5_000_000;

    #[test]
    fn a_plant_that_steps_every_period_loses_none_however_late_within_one() {
        let mut p = Pace::new(P);
        p.truth(1, 0, 0); // placing the body
        for k in 1..=500u64 {
            // Up to 0.9 of a period late, at random-ish.
            let late = (k * 7919 % 10) * P / 11;
            p.truth(1 + k, 20 + k, k * P + late);
        }
        assert_eq!(p.lost_ticks(), 0);
    }

    #[test]
    fn steps_the_run_missed_count_as_stepped_and_skipped_periods_as_lost() {
        let mut p = Pace::new(P);
        p.truth(100, 3, 0);
        // The run's subscriber saw every 5th ground truth; the plant stepped every period.
        for k in (5..=200u64).step_by(5) {
            p.truth(100 + k, 3 + k, k * P);
        }
        assert_eq!(p.lost_ticks(), 0);
        // Then a plant stepping every second period only.
        for j in 1..=100u64 {
            p.truth(300 + j, 203 + 2 * j, (200 + 2 * j) * P);
        }
        assert_eq!((p.lost_ticks(), p.ticks()), (100, 400));
    }

    #[test]
    fn a_restarted_plant_counts_its_time_down_as_lost() {
        let mut p = Pace::new(P);
        for k in 1..=100u64 {
            p.truth(k, k, k * P);
        }
        // Down for 30 periods, then a new plant whose sequence starts again.
        for (j, k) in (131..=150u64).enumerate() {
            p.truth(1 + j as u64, k, k * P);
        }
        assert_eq!(p.lost_ticks(), 30);
    }
}
