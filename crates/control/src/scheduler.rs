//! The mode scheduler of Sections 3 and 5.2: per module anti-slip / extending / normal /
//! contracting, the module lengths L_j of eq. (2), and the head position s_h — the state the
//! planner owns and publishes each control tick.
//!
//! Rules (paper, with the extensions the product needs):
//! * A module in anti-slip mode is one straight simplified link of length L_min; in normal mode
//!   it is four links (L_j = 4l); in between, L_j(t) = L_j(t_s) + k (t − t_s) (eq. 2), k > 0
//!   extending, k < 0 contracting.
//! * Moving forward, a module extends when its front end (pitch joint 2j−1) reaches the start of
//!   a curved region: the head's advance is clamped so that the front end stops exactly there,
//!   and during the extension the front end stays put and everything behind it moves back
//!   (s_h constant). It contracts once its rear end (pitch joint 2j+1) has left the region: the
//!   rear end stays put and everything ahead moves back (s_h decreases by the shortening).
//! * Moving backward (negative head speed) the mirror image: a module extends when its rear end
//!   reaches the end of a region (rear fixed, everything ahead moves forward) and contracts once
//!   its front end has left the region's start (front fixed, everything behind moves forward).
//! * One transition at a time; when one is due in each direction, contraction goes first. The
//!   operator's head advance waits while a transition runs.
//! * Transitions progress only while the operator commands motion: a zero command (a released
//!   enable button, a lost gamepad) holds the robot still, mid-transition or not.
//! * Routes with several fittings: regions closer than 4l + (m − 1)·L_min are merged when the
//!   route is designed (see [`crate::route`]), which is the gap at which no extension or
//!   contraction can push an anti-slip module into a neighbouring region.
//!
//! * With a fit that places the body off the plan's arcs ([`step_with`], the on-curve fit), the
//!   module ends are also taken where the fit puts them: a module contracts once both have left
//!   the region, and a braced module extends, and the head is clamped, when either reaches the
//!   region's edge, so no zigzag is braced inside a bend. `regions_passed` needs no such care:
//!   the fit's walk starts at the plan's tail.
//!
//! [`step`] is a pure function of (plan, operator, regions, parameters): no allocation, no I/O.

use crate::error::Error;
use crate::route::Regions;
use crate::MAX_MODULES;
use crate::MAX_UNITS;

/// Tolerance on arc positions, m.
pub const ARC_EPS_M: f64 = 1e-9;

/// How close to a region's edge a braced module's end must be, by the fit's arcs, for it to
/// extend, m ([`step_with`]): the head's clamp moves the plan, and a fitted end follows it at
/// its own rate, so it reaches the edge geometrically, not exactly.
pub const FITTED_EDGE_M: f64 = 1e-6;
/// `Plan::region` value of a module that is passing no region.
pub const NO_REGION: u8 = u8::MAX;

/// Shape mode of one module.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Mode {
    /// Zigzag braced against the wall, L_j = L_min.
    #[default]
    AntiSlip = 0,
    /// L_j growing toward 4l.
    Extending = 1,
    /// Following the curve link by link, L_j = 4l.
    Normal = 2,
    /// L_j shrinking toward L_min.
    Contracting = 3,
}

impl Mode {
    /// Decodes the `repr(u8)` value.
    pub fn from_u8(v: u8) -> Option<Mode> {
        match v {
            0 => Some(Mode::AntiSlip),
            1 => Some(Mode::Extending),
            2 => Some(Mode::Normal),
            3 => Some(Mode::Contracting),
            _ => None,
        }
    }

    /// A short lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Mode::AntiSlip => "anti_slip",
            Mode::Extending => "extending",
            Mode::Normal => "normal",
            Mode::Contracting => "contracting",
        }
    }
}

/// Which end of the transitioning module stays put.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Anchor {
    /// The front end (pitch joint 2j−1): s_h constant.
    #[default]
    Front = 0,
    /// The rear end (pitch joint 2j+1): s_h changes by the change of L_j.
    Rear = 1,
}

/// The operator's command for one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Operator {
    /// Requested head speed along the curve, ṡ_h,add, m/s (negative: backward).
    pub head_speed_m_s: f64,
    /// Additional wheel speed ω_add, rad/s.
    pub omega_add_rad_s: f64,
}

/// Fixed parameters of the scheduler.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SchedulerParams {
    /// Number of modules m.
    pub modules: usize,
    /// Link length l, m.
    pub link_length_m: f64,
    /// Anti-slip module length L_min, m.
    pub l_min_m: f64,
    /// |k| of eq. (2), m/s.
    pub transition_rate_m_s: f64,
    /// Control period, s.
    pub dt_s: f64,
    /// The head never goes below this arc, m.
    pub head_min_s_m: f64,
    /// The head never goes beyond this arc (the route's end), m.
    pub head_max_s_m: f64,
    /// How fast a changing module's fold Ψ may turn, rad/s (∞: eq. 2's rate alone).
    pub fold_rate_limit_rad_s: f64,
}

impl SchedulerParams {
    /// The parameters for `robot` on a designed route: L_min from its anti-slip geometry, the
    /// head between the tail at the route's entrance (every module braced) and the route's end.
    pub fn for_route(
        robot: &crate::robot::RobotParams,
        route: &crate::route::DesignedRoute,
        transition_rate_m_s: f64,
        dt_s: f64,
    ) -> Self {
        SchedulerParams {
            modules: robot.modules,
            link_length_m: robot.link_length_m,
            l_min_m: route.anti_slip.l_min_m,
            transition_rate_m_s,
            dt_s,
            head_min_s_m: 2.0 * robot.link_length_m
                + robot.modules as f64 * route.anti_slip.l_min_m,
            head_max_s_m: route.end_s_m,
            fold_rate_limit_rad_s: f64::INFINITY,
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), Error> {
        if self.modules < 1 || self.modules > MAX_MODULES {
            return Err(Error::param(
                "scheduler.modules",
                self.modules as f64,
                format!("1..={MAX_MODULES}"),
            ));
        }
        crate::error::positive("scheduler.link_length_m", self.link_length_m)?;
        crate::error::positive("scheduler.transition_rate_m_s", self.transition_rate_m_s)?;
        crate::error::positive("scheduler.dt_s", self.dt_s)?;
        if !(self.l_min_m > 0.0 && self.l_min_m < 4.0 * self.link_length_m) {
            return Err(Error::param(
                "scheduler.l_min_m",
                self.l_min_m,
                "a length in (0, 4l)",
            ));
        }
        if !(self.head_min_s_m.is_finite()
            && self.head_max_s_m.is_finite()
            && self.head_min_s_m <= self.head_max_s_m)
        {
            return Err(Error::param(
                "scheduler.head_max_s_m",
                self.head_max_s_m,
                "finite head limits with min <= max",
            ));
        }
        Ok(())
    }

    /// Module length in normal mode, 4l.
    pub fn l_normal_m(&self) -> f64 {
        4.0 * self.link_length_m
    }
}

/// The scheduler's state after a tick: what the planner publishes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    /// Control tick number.
    pub tick: u64,
    /// Control period the rates refer to, s.
    pub dt_s: f64,
    /// Number of modules m.
    pub modules: usize,
    /// Head position s_h, m.
    pub head_s_m: f64,
    /// ṡ_h over the last tick, m/s.
    pub head_rate_m_s: f64,
    /// Mode of each module.
    pub mode: [Mode; MAX_MODULES],
    /// L_j, m.
    pub length_m: [f64; MAX_MODULES],
    /// L̇_j over the last tick, m/s.
    pub length_rate_m_s: [f64; MAX_MODULES],
    /// Region each module is passing (index into [`Regions`]), or [`NO_REGION`].
    pub region: [u8; MAX_MODULES],
    /// Which end of the transitioning module stays put.
    pub anchor: Anchor,
    /// ω_add passed through from the operator, rad/s.
    pub omega_add_rad_s: f64,
    /// Transitions started since the start.
    pub transitions: u32,
    /// The tick before, exactly: s_h, L_j and the modes this plan was stepped from, as the
    /// differences s_h − s_h,before and L_j − L_j,before and the modes (at the start, this
    /// plan's own: no motion). `head_rate_m_s` is the same step over dt_s, rounded; from these
    /// the fits' backward differences rebuild the last tick's body bit for bit, and the
    /// kinematics can reuse the fit it computed then ([`Plan::before`]).
    pub step: Step,
}

/// The differences of a plan from the plan of the tick before ([`Plan::step`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// s_h − s_h of the tick before, m (exact: two close arcs' difference is, by Sterbenz's
    /// lemma).
    pub head_m: f64,
    /// L_j − L_j of the tick before, m.
    pub length_m: [f64; MAX_MODULES],
    /// Modes of the tick before; `None` for a plan that did not carry them (logged before
    /// `pipesnake/Plan/v5`): [`Plan::before`] then infers them from the rates.
    pub mode_before: Option<[Mode; MAX_MODULES]>,
}

impl Step {
    /// No motion from a plan whose modes were `mode`.
    pub fn none(mode: [Mode; MAX_MODULES]) -> Step {
        Step {
            head_m: 0.0,
            length_m: [0.0; MAX_MODULES],
            mode_before: Some(mode),
        }
    }

    /// The step a plan of rates only implies (one logged before `pipesnake/Plan/v5`): each rate
    /// times dt, the modes inferred (as the kinematics of then did, bit for bit).
    pub fn from_rates(head_rate_m_s: f64, length_rate_m_s: &[f64; MAX_MODULES], dt_s: f64) -> Step {
        let mut length_m = [0.0; MAX_MODULES];
        for (d, rate) in length_m.iter_mut().zip(length_rate_m_s) {
            *d = rate * dt_s;
        }
        Step {
            head_m: head_rate_m_s * dt_s,
            length_m,
            mode_before: None,
        }
    }
}

/// Arc positions and rates of the simplified model's joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyArcs {
    /// Arc of wheel axle a+1 (pitch joint a+1; a = 2m: the tail end), m. The middle axle of a
    /// module that is not in normal mode sits at the middle of its straight link.
    pub axle_s_m: [f64; MAX_UNITS],
    /// Rates of `axle_s_m` over the last tick, m/s.
    pub axle_rate_m_s: [f64; MAX_UNITS],
    /// Arc of yaw joint u+1 (meaningful for yaw 1 and in normal modules), m.
    pub yaw_s_m: [f64; MAX_UNITS],
}

impl Plan {
    /// The initial plan: every module in anti-slip mode with the head at `head_s_m`.
    /// Fails if a module would sit in a curved region or the head is outside its limits.
    pub fn initial(
        params: &SchedulerParams,
        regions: &Regions,
        head_s_m: f64,
    ) -> Result<Plan, Error> {
        params.validate()?;
        if !(head_s_m >= params.head_min_s_m && head_s_m <= params.head_max_s_m) {
            return Err(Error::param(
                "start.head_s_m",
                head_s_m,
                format!(
                    "an arc in [{}, {}] m",
                    params.head_min_s_m, params.head_max_s_m
                ),
            ));
        }
        let mut plan = Plan {
            tick: 0,
            dt_s: params.dt_s,
            modules: params.modules,
            head_s_m,
            head_rate_m_s: 0.0,
            mode: [Mode::AntiSlip; MAX_MODULES],
            length_m: [params.l_min_m; MAX_MODULES],
            length_rate_m_s: [0.0; MAX_MODULES],
            region: [NO_REGION; MAX_MODULES],
            anchor: Anchor::Front,
            omega_add_rad_s: 0.0,
            transitions: 0,
            step: Step::none([Mode::AntiSlip; MAX_MODULES]),
        };
        for j in params.modules..MAX_MODULES {
            plan.length_m[j] = 0.0;
        }
        for j in 0..params.modules {
            let (front, rear) = plan.module_ends(j, params.link_length_m);
            for r in regions.as_slice() {
                if front > r.start_s_m + ARC_EPS_M && rear < r.end_s_m - ARC_EPS_M {
                    return Err(Error::param(
                        "start.head_s_m",
                        head_s_m,
                        format!(
                            "a head position that leaves every module in a straight part (module {} would span \
                             [{rear:.3}, {front:.3}] m, overlapping the curved region [{:.3}, {:.3}] m)",
                            j + 1,
                            r.start_s_m,
                            r.end_s_m
                        ),
                    ));
                }
            }
        }
        Ok(plan)
    }

    /// (front, rear) arc of module `j` (zero-based), m.
    pub fn module_ends(&self, j: usize, link_length_m: f64) -> (f64, f64) {
        let mut front = self.head_s_m - 2.0 * link_length_m;
        for k in 0..j {
            front -= self.length_m[k];
        }
        (front, front - self.length_m[j])
    }

    /// Arc of the tail end, m.
    pub fn tail_s_m(&self, link_length_m: f64) -> f64 {
        self.module_ends(self.modules - 1, link_length_m).1
    }

    /// The plan of the tick before, as far as the body's shape goes: s_h, L_j and the modes
    /// taken back by [`Plan::step`] (exactly: the arcs' differences are exact, so
    /// s_h − (s_h − s_h,before) is s_h,before bit for bit); the other fields are this plan's.
    ///
    /// Without the modes ([`Step::from_rates`]) they are this tick's, except where the rates
    /// show a switch between the folded and the curve-following model: a normal module still
    /// changing length has just finished extending, a contracting module whose length was 4l
    /// has just started.
    pub fn before(&self, link_length_m: f64) -> Plan {
        let mut prev = *self;
        prev.head_s_m -= self.step.head_m;
        for j in 0..self.modules {
            prev.length_m[j] -= self.step.length_m[j];
        }
        match self.step.mode_before {
            Some(mode) => prev.mode = mode,
            None => {
                for j in 0..self.modules {
                    let rate = self.length_rate_m_s[j];
                    if self.mode[j] == Mode::Normal && rate != 0.0 {
                        prev.mode[j] = Mode::Extending;
                    }
                    if self.mode[j] == Mode::Contracting && prev.length_m[j] >= 4.0 * link_length_m
                    {
                        prev.mode[j] = Mode::Normal;
                    }
                }
            }
        }
        prev
    }

    /// The module in transition, if any.
    pub fn transitioning(&self) -> Option<usize> {
        (0..self.modules).find(|&j| matches!(self.mode[j], Mode::Extending | Mode::Contracting))
    }

    /// Arc positions of the simplified model's joints (Section 5.2).
    pub fn arcs(&self, link_length_m: f64) -> BodyArcs {
        let l = link_length_m;
        let mut a = BodyArcs {
            axle_s_m: [0.0; MAX_UNITS],
            axle_rate_m_s: [0.0; MAX_UNITS],
            yaw_s_m: [0.0; MAX_UNITS],
        };
        a.axle_s_m[0] = self.head_s_m - 2.0 * l;
        a.axle_rate_m_s[0] = self.head_rate_m_s;
        a.yaw_s_m[0] = self.head_s_m - l;
        for j in 0..self.modules {
            let f = 2 * j;
            let (s, v) = (a.axle_s_m[f], a.axle_rate_m_s[f]);
            let (len, rate) = (self.length_m[j], self.length_rate_m_s[j]);
            a.axle_s_m[f + 2] = s - len;
            a.axle_rate_m_s[f + 2] = v - rate;
            if self.mode[j] == Mode::Normal {
                a.axle_s_m[f + 1] = s - 2.0 * l;
                // Non-zero only on the tick an extension completes.
                a.axle_rate_m_s[f + 1] = v - rate / 2.0;
            } else {
                a.axle_s_m[f + 1] = s - len / 2.0;
                a.axle_rate_m_s[f + 1] = v - rate / 2.0;
            }
            a.yaw_s_m[f + 1] = s - l;
            a.yaw_s_m[f + 2] = s - 3.0 * l;
        }
        a
    }

    /// Number of regions the whole body has passed (tail beyond the region's end).
    pub fn regions_passed(&self, regions: &Regions, link_length_m: f64) -> usize {
        let tail = self.tail_s_m(link_length_m);
        regions
            .as_slice()
            .iter()
            .filter(|r| tail >= r.end_s_m - ARC_EPS_M)
            .count()
    }
}

/// (front, rear) arc of each module where the joint-angle fit really puts it, when that differs
/// from the plan's arcs (the on-curve fit's walk, [`crate::fit::FittedBody::module_ends`]).
pub type ModuleEnds = [(f64, f64); MAX_MODULES];

/// Advances the plan by one control tick (see the module docs for the rules).
pub fn step(plan: &Plan, op: &Operator, regions: &Regions, p: &SchedulerParams) -> Plan {
    step_with(plan, op, regions, p, None)
}

/// [`step`], with the modules' ends where the fit puts them: a module contracts only once it
/// has left its region by both the plan's arcs and these (a chord walk along a contact line
/// that is longer than the curve, centre mode at the outer wall, leaves a module in the bend
/// after the plan's arcs have left it).
pub fn step_with(
    plan: &Plan,
    op: &Operator,
    regions: &Regions,
    p: &SchedulerParams,
    fitted: Option<&ModuleEnds>,
) -> Plan {
    let mut next = advance(plan, op, regions, p, fitted);
    next.step.head_m = next.head_s_m - plan.head_s_m;
    for j in 0..MAX_MODULES {
        next.step.length_m[j] = next.length_m[j] - plan.length_m[j];
    }
    next.step.mode_before = Some(plan.mode);
    next
}

/// [`step_with`] but for [`Plan::step`].
fn advance(
    plan: &Plan,
    op: &Operator,
    regions: &Regions,
    p: &SchedulerParams,
    fitted: Option<&ModuleEnds>,
) -> Plan {
    let mut next = *plan;
    next.tick = plan.tick.wrapping_add(1);
    next.dt_s = p.dt_s;
    next.head_rate_m_s = 0.0;
    next.length_rate_m_s = [0.0; MAX_MODULES];
    next.omega_add_rad_s = if op.omega_add_rad_s.is_finite() {
        op.omega_add_rad_s
    } else {
        0.0
    };
    let v = if op.head_speed_m_s.is_finite() {
        op.head_speed_m_s
    } else {
        0.0
    };
    if v == 0.0 {
        return next;
    }
    if let Some(j) = plan.transitioning() {
        advance_transition(&mut next, j, p);
        return next;
    }
    let forward = v > 0.0;
    let l = p.link_length_m;
    let regs = regions.as_slice();
    let m = plan.modules;

    // Contraction first, head-most (in the direction of travel) first.
    for idx in 0..m {
        let j = if forward { idx } else { m - 1 - idx };
        if plan.mode[j] != Mode::Normal || plan.region[j] == NO_REGION {
            continue;
        }
        let Some(r) = regs.get(plan.region[j] as usize) else {
            continue;
        };
        let (mut front, mut rear) = plan.module_ends(j, l);
        if let Some(ends) = fitted {
            front = front.max(ends[j].0);
            rear = rear.min(ends[j].1);
        }
        let anchor = if forward && rear > r.end_s_m + ARC_EPS_M {
            Some(Anchor::Rear)
        } else if !forward && front < r.start_s_m - ARC_EPS_M {
            Some(Anchor::Front)
        } else {
            None
        };
        if let Some(anchor) = anchor {
            start_transition(&mut next, j, Mode::Contracting, anchor, plan.region[j], p);
            return next;
        }
    }
    // Where a braced module's leading end (in the direction of travel) really is: the plan's
    // arc, or the fit's where its walk puts the module further into a region (chords through a
    // bend behind it cover more arc than the plan's straight-line lengths).
    let leading = |j: usize| {
        let (front, rear) = plan.module_ends(j, l);
        match fitted {
            Some(ends) if forward => (front, front.max(ends[j].0)),
            Some(ends) => (rear, rear.min(ends[j].1)),
            None if forward => (front, front),
            None => (rear, rear),
        }
    };
    // Extension: an anti-slip module standing at the edge of a region (by the plan's arcs, or by
    // the fit's to within FITTED_EDGE_M: the head's clamp below brings those to the edge at the
    // rate the fitted end moves, not exactly).
    for idx in 0..m {
        let j = if forward { idx } else { m - 1 - idx };
        if plan.mode[j] != Mode::AntiSlip {
            continue;
        }
        let (by_plan, by_fit) = leading(j);
        for (q, r) in regs.iter().enumerate() {
            let due = if forward {
                (by_plan - r.start_s_m).abs() <= ARC_EPS_M
                    || (fitted.is_some()
                        && by_plan < r.start_s_m
                        && by_fit >= r.start_s_m - FITTED_EDGE_M)
            } else {
                (by_plan - r.end_s_m).abs() <= ARC_EPS_M
                    || (fitted.is_some()
                        && by_plan > r.end_s_m
                        && by_fit <= r.end_s_m + FITTED_EDGE_M)
            };
            if due {
                let anchor = if forward { Anchor::Front } else { Anchor::Rear };
                start_transition(&mut next, j, Mode::Extending, anchor, q as u8, p);
                return next;
            }
        }
    }
    // Advance the head, clamped so that no anti-slip module crosses into a region.
    let mut delta = v * p.dt_s;
    if forward {
        delta = delta.min(p.head_max_s_m - plan.head_s_m);
        for j in 0..m {
            if plan.mode[j] != Mode::AntiSlip {
                continue;
            }
            let (front, fitted_front) = leading(j);
            if let Some(r) = regs.iter().find(|r| r.start_s_m >= front - ARC_EPS_M) {
                delta = delta.min((r.start_s_m - fitted_front).max(0.0));
            }
        }
        delta = delta.max(0.0);
    } else {
        delta = delta.max(p.head_min_s_m - plan.head_s_m);
        for j in 0..m {
            if plan.mode[j] != Mode::AntiSlip {
                continue;
            }
            let (rear, fitted_rear) = leading(j);
            if let Some(r) = regs.iter().rev().find(|r| r.end_s_m <= rear + ARC_EPS_M) {
                delta = delta.max((r.end_s_m - fitted_rear).min(0.0));
            }
        }
        delta = delta.min(0.0);
    }
    next.head_s_m = plan.head_s_m + delta;
    next.head_rate_m_s = (next.head_s_m - plan.head_s_m) / p.dt_s;
    next
}

fn start_transition(
    next: &mut Plan,
    j: usize,
    mode: Mode,
    anchor: Anchor,
    region: u8,
    p: &SchedulerParams,
) {
    next.mode[j] = mode;
    next.anchor = anchor;
    next.region[j] = region;
    next.transitions = next.transitions.wrapping_add(1);
    advance_transition(next, j, p);
}

fn advance_transition(next: &mut Plan, j: usize, p: &SchedulerParams) {
    let len = next.length_m[j];
    let mut step = p.transition_rate_m_s * p.dt_s;
    if p.fold_rate_limit_rad_s.is_finite() {
        // The fold Ψ = acos(L/4l) (eq. 5) turns at most ω_f·dt this tick: near L = 4l, where
        // dΨ/dL is unbounded, the length changes by 4l·(cos Ψ − cos(Ψ ± ω_f·dt)) at most.
        let four_l = 4.0 * p.link_length_m;
        let psi = (len / four_l).clamp(-1.0, 1.0).acos();
        let turn = p.fold_rate_limit_rad_s * p.dt_s;
        let limit = match next.mode[j] {
            Mode::Extending => four_l * ((psi - turn).max(0.0).cos() - psi.cos()),
            _ => four_l * (psi.cos() - (psi + turn).cos()),
        };
        step = step.min(limit);
    }
    let (new_len, done_mode) = match next.mode[j] {
        Mode::Extending => ((len + step).min(p.l_normal_m()), Mode::Normal),
        _ => ((len - step).max(p.l_min_m), Mode::AntiSlip),
    };
    let delta = new_len - len;
    next.length_m[j] = new_len;
    next.length_rate_m_s[j] = delta / p.dt_s;
    if next.anchor == Anchor::Rear {
        next.head_s_m += delta;
        next.head_rate_m_s = delta / p.dt_s;
    }
    let target = if done_mode == Mode::Normal {
        p.l_normal_m()
    } else {
        p.l_min_m
    };
    if new_len == target {
        next.mode[j] = done_mode;
        if done_mode == Mode::AntiSlip {
            next.region[j] = NO_REGION;
        }
    }
}
