//! The recent plans a plant keeps: the joint targets it applies were computed from a plan a few
//! ticks older than the newest (kinematics runs after the planner; on a loaded machine, or after
//! a kinematics restart, several), and the body must be judged against *that* plan — placing the
//! angles of one plan with the modes of a later one braces the wrong modules.

use pipesnake_types::messages::Plan;

/// How many recent plans are kept: more than the planner's lead over the applied targets
/// (`MAX_LEAD_TICKS`) plus the servo loop's plan queue.
pub const PLAN_RING: usize = 32;

/// The plans observed lately, by tick.
#[derive(Debug, Clone)]
pub struct PlanRing {
    plans: [Option<Plan>; PLAN_RING],
    newest: Option<Plan>,
}

impl Default for PlanRing {
    fn default() -> Self {
        PlanRing {
            plans: [None; PLAN_RING],
            newest: None,
        }
    }
}

impl PlanRing {
    /// Keeps `plan` (every plan, in order of publication).
    pub fn observe(&mut self, plan: &Plan) {
        self.plans[plan.header.tick as usize % PLAN_RING] = Some(*plan);
        self.newest = Some(*plan);
    }

    /// The newest plan observed.
    pub fn newest(&self) -> Option<Plan> {
        self.newest
    }

    /// The plan of `tick` if it was observed, else the newest one before it, else the newest.
    pub fn of(&self, tick: u64) -> Option<Plan> {
        let exact = self.plans[tick as usize % PLAN_RING].filter(|p| p.header.tick == tick);
        exact
            .or_else(|| {
                self.plans
                    .iter()
                    .flatten()
                    .filter(|p| p.header.tick < tick)
                    .max_by_key(|p| p.header.tick)
                    .copied()
            })
            .or(self.newest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(tick: u64) -> Plan {
        let mut p = Plan::default();
        p.header.tick = tick;
        p.head_s_m = tick as f64;
        p
    }

    #[test]
    fn finds_the_plan_of_a_tick_or_the_one_before() {
        let mut r = PlanRing::default();
        assert_eq!(r.of(3), None);
        for t in [1, 2, 3, 5, 6] {
            r.observe(&plan(t));
        }
        assert_eq!(r.of(3).unwrap().header.tick, 3);
        assert_eq!(r.of(4).unwrap().header.tick, 3, "4 was never seen");
        assert_eq!(r.newest().unwrap().header.tick, 6);
        // Overwritten slots are not mistaken for their tick.
        for t in 7..(7 + PLAN_RING as u64) {
            r.observe(&plan(t));
        }
        let newest = 7 + PLAN_RING as u64 - 1;
        assert_eq!(
            r.of(3).unwrap().header.tick,
            newest,
            "3 is gone: the newest"
        );
        assert_eq!(r.of(newest).unwrap().header.tick, newest);
        assert_eq!(
            r.of(newest + 2).unwrap().header.tick,
            newest,
            "not yet seen"
        );
    }
}
