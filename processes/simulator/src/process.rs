//! The simulator process: the servo loop (`pipesnake_servo::serve`) around the plant
//! `[simulator] model` names — the kinematic simulator or the physics plant
//! (`pipesnake_physics`) — on its own fixed-rate clock (it is the plant), placing the body on
//! the scenario's pipe — at the scenario's start, or, restarted mid-run, where the body was (a
//! plant that jumped back to the start would be a robot teleported). What the plant was is kept
//! in a state slot (`pipesnake_runtime::slot`) stored at every tick, so a plant killed mid-run
//! resumes from its last tick, not from a write that was still queued: the plan the body was
//! placed with, and for the physics plant its whole state (velocities, contacts, servo
//! integrators: [`Physics::snapshot_into`]), so that it steps on as the world would have. A
//! physics state that no longer fits (the config or the scenario changed) is said and the
//! body rebuilt standing braced at the saved plan instead.

use crate::Sim;
use iceoryx2::service::Service;
use pipesnake_control::scheduler::Plan as SchedPlan;
use pipesnake_physics::Physics;
use pipesnake_runtime::slot::StateSlot;
use pipesnake_runtime::{Context, Error, Process, Vitals};
use pipesnake_servo::serve::{Pacing, ServoLoop};
use pipesnake_servo::ServoLimits;
use pipesnake_servo::{BackendError, Command, ServoBackend};
use pipesnake_types::codes::Backend;
use pipesnake_types::codes::ProcessKind;
use pipesnake_types::config::PlantModel;
use pipesnake_types::messages::{GroundTruth, Plan, ServoState};
use pipesnake_types::scenario::{LoadedScenario, Scenario};

/// Either plant.
pub enum Plant {
    /// The kinematic simulator.
    Kinematic(Box<Sim>),
    /// The physics plant.
    Physics(Box<Physics>),
}

impl Plant {
    fn inner(&self) -> &dyn ServoBackend {
        match self {
            Plant::Kinematic(s) => s.as_ref(),
            Plant::Physics(p) => p.as_ref(),
        }
    }

    fn inner_mut(&mut self) -> &mut dyn ServoBackend {
        match self {
            Plant::Kinematic(s) => s.as_mut(),
            Plant::Physics(p) => p.as_mut(),
        }
    }

    /// The plan the body was last placed with or driven by (what a restarted plant resumes
    /// from).
    pub fn placed_with(&self) -> Option<Plan> {
        match self {
            Plant::Kinematic(s) => s.placed_with().copied(),
            Plant::Physics(p) => p.applied_plan(),
        }
    }
}

impl ServoBackend for Plant {
    fn backend(&self) -> Backend {
        self.inner().backend()
    }
    fn start(&mut self) -> Result<(), BackendError> {
        self.inner_mut().start()
    }
    fn cycle(&mut self, command: Command<'_>, now_ns: u64, dt_s: f64) -> ServoState {
        self.inner_mut().cycle(command, now_ns, dt_s)
    }
    fn observe_plan(&mut self, plan: &Plan) {
        self.inner_mut().observe_plan(plan)
    }
    fn ground_truth(&self) -> Option<GroundTruth> {
        self.inner().ground_truth()
    }
    fn faults(&self) -> u64 {
        self.inner().faults()
    }
    fn failure(&self) -> Option<String> {
        self.inner().failure()
    }
    fn plant_tick(&self) -> Option<u64> {
        self.inner().plant_tick()
    }
}

/// The simulator process.
pub struct Simulator<S: Service> {
    servo: ServoLoop<Plant, S>,
    scenario: String,
    /// The plant's state slot, stored at every new placement.
    slot: Option<StateSlot>,
    /// The plan tick last stored.
    stored_tick: Option<u64>,
    store_failing: bool,
    /// The physics plant's snapshot and the record, kept for their room.
    snapshot: Vec<f64>,
    record: Vec<u8>,
}

/// Room for the plan in each record of the plant's slot (a [`Plan`] as JSON): a JSON number is
/// at most 24 characters per 8-byte field, so four times the message's size and a margin.
pub const PLAN_STATE_BYTES: usize = 4 * std::mem::size_of::<Plan>() + 1024;

/// What the slot keeps of a plant: the plan the body was placed with and, for the physics
/// plant, its snapshot. A record is the plan's JSON length (u64, little-endian), the JSON, then
/// the snapshot's values (f64, little-endian; none for the kinematic plant).
pub struct SavedPlant {
    /// The plan the body was placed with.
    pub plan: SchedPlan,
    /// The physics plant's snapshot (empty for the kinematic plant).
    pub physics: Vec<f64>,
}

/// Room a record needs for a plant whose snapshot has `snapshot_len` values.
pub fn record_bytes(snapshot_len: usize) -> usize {
    8 + PLAN_STATE_BYTES + 8 * snapshot_len
}

/// Encodes a record into `out` (cleared first; no allocation once it has the room).
pub fn encode_record(plan: &Plan, snapshot: &[f64], out: &mut Vec<u8>) -> Result<(), String> {
    out.clear();
    out.extend_from_slice(&[0; 8]);
    serde_json::to_writer(&mut *out, plan)
        .map_err(|e| format!("the plant state cannot be encoded: {e}"))?;
    let json = (out.len() - 8) as u64;
    out[..8].copy_from_slice(&json.to_le_bytes());
    for v in snapshot {
        out.extend_from_slice(&v.to_le_bytes());
    }
    Ok(())
}

/// Decodes a record; the error says what of it is wrong.
pub fn decode_record(bytes: &[u8]) -> Result<SavedPlant, String> {
    let json = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().unwrap()) as usize)
        .filter(|&n| n <= bytes.len() - 8)
        .ok_or_else(|| format!("a record of {} bytes has no whole plan", bytes.len()))?;
    let (plan, rest) = bytes[8..].split_at(json);
    let plan: Plan = serde_json::from_slice(plan).map_err(|e| format!("its plan: {e}"))?;
    let plan = plan.to_control().map_err(|e| format!("its plan: {e}"))?;
    if rest.len() % 8 != 0 {
        return Err(format!(
            "its physics state is {} bytes, not whole 8-byte values",
            rest.len()
        ));
    }
    let physics = rest
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    Ok(SavedPlant { plan, physics })
}

/// What a previous plant saved, if there is a usable record.
fn saved_plant(path: Option<&std::path::Path>) -> Option<SavedPlant> {
    let path = path?;
    let bytes = match pipesnake_runtime::slot::load(path) {
        Ok(Some((_, bytes))) => bytes,
        Ok(None) => return None,
        Err(e) => {
            tracing::warn!("ignoring the plant state: {e}");
            return None;
        }
    };
    decode_record(&bytes)
        .map_err(|e| tracing::warn!("ignoring the plant state {}: {e}", path.display()))
        .ok()
}

/// The scenario a process's config names; an error naming the config's `scenario` field when
/// it names none.
pub fn scenario_of<S: Service>(ctx: &Context<S>, needs: &str) -> Result<LoadedScenario, Error> {
    let Some(path) = &ctx.config.scenario else {
        return Err(Error::Config(format!(
            "{}: field `scenario`: {needs}; set it",
            ctx.config_path.display()
        )));
    };
    Ok(Scenario::load(path, &ctx.config.robot)?)
}

/// The newest plan on the bus (its history), if the stack is already running: a planner
/// publishes one every tick. `None` at a fresh start.
fn newest_plan<S: Service>(ctx: &Context<S>) -> Result<Option<(SchedPlan, f64)>, Error> {
    let mut plans = ctx.ipc.subscriber::<pipesnake_types::messages::Plan>(4)?;
    let give_up = pipesnake_types::monotonic_ns() + 4 * ctx.config.wall_period_ns().max(10_000_000);
    while pipesnake_types::monotonic_ns() < give_up {
        if let Some(p) = plans.latest()? {
            if p.header.tick == 0 {
                return Ok(None);
            }
            return p.to_control().map(|c| Some((c, p.shift_m))).map_err(|e| {
                Error::Failed(format!(
                    "the newest plan on the bus (tick {}): {e}",
                    p.header.tick
                ))
            });
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    Ok(None)
}

impl<S: Service> Process<S> for Simulator<S> {
    const KIND: ProcessKind = ProcessKind::Simulator;
    type Args = pipesnake_runtime::process::NoArgs;

    fn new(ctx: &Context<S>, _: Self::Args) -> Result<Self, Error> {
        let c = &ctx.config;
        let scenario = scenario_of(ctx, "the simulator needs a pipe")?;
        let robot = scenario.robot;
        let d = &scenario.designed;
        let params = c.planner.scheduler(&robot, d, c.dt_s());
        let initial = SchedPlan::initial(&params, &d.regions, scenario.scenario.start.head_s_m)
            .map_err(Error::config)?;
        // The kinematic simulator places the body by the module-wise plan: a link-wise one
        // (the starting plan, unmoved) would show the robot standing (`pipesnake run` and
        // `launch` refuse the pair before starting anything; this is for a hand-made launch).
        if c.simulator.model == PlantModel::Kinematic
            && c.planner.shift == pipesnake_types::config::ShiftMethod::LinkWise
        {
            return Err(Error::Config(format!(
                "{}: planner.shift = \"link-wise\" with [simulator] model = \"kinematic\": it places \
                 the body by the module-wise plan; use the physics plant",
                ctx.config_path.display()
            )));
        }
        // A stack whose plan has not moved from the scenario's start (nor slid along it, under
        // the link-wise shift) is a fresh start.
        let moved = newest_plan(ctx)?
            .filter(|(p, shift_m)| p.head_s_m != initial.head_s_m || *shift_m != 0.0);
        let (start, saved_physics) = match moved {
            // Restarted mid-run: the body is where it was (the plant saved), or, with nothing
            // saved, where the stack's newest plan has it — never the start.
            Some((newest, shift_m)) => match saved_plant(c.simulator.state_file.as_deref()) {
                Some(saved) => {
                    tracing::warn!(
                        tick = saved.plan.tick,
                        head_s_m = saved.plan.head_s_m,
                        "resuming the plant where the body was"
                    );
                    (saved.plan, saved.physics)
                }
                None if shift_m != 0.0 => {
                    // The plant is built from a module-wise plan; a slid body is not one.
                    return Err(Error::Config(format!(
                        "restarted {shift_m} m into a link-wise shift with no saved plant state \
                         ([simulator] state_file): the body cannot be placed where it slid"
                    )));
                }
                None => {
                    tracing::warn!(
                        tick = newest.tick,
                        head_s_m = newest.head_s_m,
                        "no saved plant state: placing the body at the stack's newest plan"
                    );
                    (newest, Vec::new())
                }
            },
            None => (initial, Vec::new()),
        };
        let sim = match c.simulator.model {
            PlantModel::Kinematic => Plant::Kinematic(Box::new(Sim::new(
                robot,
                d.clone(),
                c.simulator.clone(),
                c.kinematics.fit,
                &start,
                c.wall_ns(c.driver.stale_after_s),
            ))),
            PlantModel::Physics => {
                // A model that cannot be built is the user's input (the robot does not fit the
                // pipe; MuJoCo's own message): exit 2, not restarted.
                let build = |at: &SchedPlan| {
                    Physics::new(
                        robot,
                        d.clone(),
                        c.physics.clone(),
                        c.simulator.ticks_per_turn,
                        c.kinematics.fit,
                        at,
                    )
                    .map(|p| p.with_stale_after_ns(c.wall_ns(c.driver.stale_after_s)))
                    .map_err(Error::config)
                };
                // The saved state resumes into the model the first plant was built as (at the
                // scenario's start); one that does not fit it is said, and the body is rebuilt
                // standing braced at the saved plan.
                let resumed = if saved_physics.is_empty() {
                    None
                } else {
                    let mut p = build(&initial)?;
                    match p.resume(&saved_physics) {
                        Ok(()) => {
                            tracing::warn!(
                                tick = p.plant_tick(),
                                "resuming the physics plant's state (velocities, contacts, servo integrators)"
                            );
                            Some(p)
                        }
                        Err(e) => {
                            tracing::warn!("the saved physics state does not resume ({e}): rebuilding the body braced at the saved plan, its velocities lost");
                            None
                        }
                    }
                };
                Plant::Physics(Box::new(match resumed {
                    Some(p) => p,
                    None => build(&start)?,
                }))
            }
        };
        let snapshot_len = match &sim {
            Plant::Kinematic(_) => 0,
            Plant::Physics(p) => p.snapshot_len(),
        };
        let limits = ServoLimits::for_robot(&robot, c.servo.joint_speed_limit_rad_s);
        Ok(Simulator {
            servo: ServoLoop::new(ctx, sim, limits, Pacing::Ticker)?,
            scenario: scenario.scenario.name,
            // Opened after the saved plan was read; the plant's memory, not the robot's safety:
            // a slot that cannot be opened (a full disk) is an error said, not a stop.
            slot: c.simulator.state_file.as_deref().and_then(|path| {
                StateSlot::open(path, record_bytes(snapshot_len))
                    .map_err(|e| tracing::error!("the plant state will not be kept: {e}"))
                    .ok()
            }),
            stored_tick: None,
            store_failing: false,
            snapshot: Vec::with_capacity(snapshot_len),
            record: Vec::with_capacity(record_bytes(snapshot_len)),
        })
    }

    fn ready(&self) -> String {
        format!("simulating {}", self.scenario)
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        self.servo.step()?;
        let plant = self.servo.backend();
        if let (Some(slot), Some(p)) = (&mut self.slot, plant.placed_with()) {
            // The physics plant is stored every tick (it moves while it holds too); the
            // kinematic one when it is placed anew.
            let physics = matches!(plant, Plant::Physics(_));
            if physics || self.stored_tick != Some(p.header.tick) {
                self.stored_tick = Some(p.header.tick);
                self.snapshot.clear();
                if let Plant::Physics(ph) = plant {
                    ph.snapshot_into(&mut self.snapshot);
                }
                let stored = encode_record(&p, &self.snapshot, &mut self.record)
                    .and_then(|()| slot.store(p.header.tick, &self.record));
                // Said once per stretch of failures.
                match stored {
                    Err(e) if !self.store_failing => {
                        tracing::error!("the plant state is no longer kept: {e}");
                        self.store_failing = true;
                    }
                    Ok(()) => self.store_failing = false,
                    Err(_) => {}
                }
            }
        }
        Ok(())
    }

    fn vitals(&self) -> Vitals {
        self.servo.vitals()
    }

    fn stop(&mut self, _: &Context<S>) -> Result<(), Error> {
        match self.servo.backend() {
            Plant::Kinematic(sim) => tracing::info!(
                safe_ticks = sim.safe_ticks,
                worst_penetration_mm = sim.worst_penetration_m * 1e3,
                worst_tracking_mm = sim.worst_tracking_m * 1e3,
                "simulator stopping"
            ),
            Plant::Physics(p) => tracing::info!(
                safe_ticks = p.safe_ticks,
                worst_penetration_mm = p.worst_penetration_m * 1e3,
                worst_slip_m_s = p.worst_slip_m_s,
                worst_joint_load = p.worst_joint_load,
                real_time_factor = p.real_time_factor(),
                "physics plant stopping"
            ),
        }
        self.servo.stop()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> Plan {
        let robot = pipesnake_control::robot::RobotParams::default();
        let d = pipesnake_control::route::Route::paper_case1()
            .design(&robot)
            .unwrap();
        let p = pipesnake_control::scheduler::SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let mut plan = Plan::default();
        plan.set_from_control(&SchedPlan::initial(&p, &d.regions, 1.95).unwrap());
        plan
    }

    #[test]
    fn a_record_keeps_the_plan_and_the_physics_state_and_bad_ones_are_named() {
        let plan = plan();
        let snapshot = [1.5, -0.0, f64::from_bits(u64::MAX - 7), 3e-300];
        let mut out = Vec::new();
        encode_record(&plan, &snapshot, &mut out).unwrap();
        assert!(out.len() <= record_bytes(snapshot.len()));
        let saved = decode_record(&out).unwrap();
        assert_eq!(saved.plan, plan.to_control().unwrap());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&saved.physics), bits(&snapshot));
        // The kinematic plant's: no physics state.
        encode_record(&plan, &[], &mut out).unwrap();
        assert!(decode_record(&out).unwrap().physics.is_empty());
        // Cut in the plan, cut in the state, no plan at all, not JSON: each named.
        encode_record(&plan, &snapshot, &mut out).unwrap();
        let err = decode_record(&out[..20]).err().unwrap();
        assert!(err.contains("no whole plan"), "{err}");
        let err = decode_record(&out[..out.len() - 3]).err().unwrap();
        assert!(err.contains("not whole 8-byte values"), "{err}");
        let err = decode_record(&[1, 2, 3]).err().unwrap();
        assert!(err.contains("no whole plan"), "{err}");
        let mut garbled = out.clone();
        garbled[8] = b'#';
        let err = decode_record(&garbled).err().unwrap();
        assert!(err.starts_with("its plan:"), "{err}");
    }
}
