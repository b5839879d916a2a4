//! The simulator process: the servo loop (`pipesnake_servo::serve`) around the plant
//! `[simulator] model` names — the kinematic simulator or the physics plant
//! (`pipesnake_physics`) — on its own fixed-rate clock (it is the plant), placing the body on
//! the scenario's pipe — at the scenario's start, or, restarted mid-run, where the stack's
//! newest plan has it (a plant that jumped back to the start would be a robot teleported; a
//! restarted physics plant is rebuilt standing braced there, its velocities lost). Where the
//! body was is kept in a state slot (`pipesnake_runtime::slot`) stored at every tick, so a
//! plant killed mid-run resumes from its last tick, not from a write that was still queued.

use crate::Sim;
use iceoryx2::service::Service;
use pipesnake_control::scheduler::{Plan as SchedPlan, SchedulerParams};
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
}

/// Room for the plant's state (a [`Plan`] as JSON) in each record of its slot: a JSON number
/// is at most 24 characters per 8-byte field, so four times the message's size and a margin.
pub const PLANT_STATE_BYTES: usize = 4 * std::mem::size_of::<Plan>() + 1024;

/// The plan a previous plant saved, if there is a usable one.
fn saved_plan(path: Option<&std::path::Path>) -> Result<Option<SchedPlan>, Error> {
    let Some(path) = path else { return Ok(None) };
    let bytes = match pipesnake_runtime::slot::load(path) {
        Ok(Some((_, bytes))) => bytes,
        Ok(None) => return Ok(None),
        Err(e) => {
            tracing::warn!("ignoring the plant state: {e}");
            return Ok(None);
        }
    };
    let p: pipesnake_types::messages::Plan = match serde_json::from_slice(&bytes) {
        Ok(p) => p,
        Err(e) => {
            tracing::warn!("ignoring the plant state {}: {e}", path.display());
            return Ok(None);
        }
    };
    match p.to_control() {
        Ok(p) => Ok(Some(p)),
        Err(e) => {
            tracing::warn!("ignoring the plant state {}: {e}", path.display());
            Ok(None)
        }
    }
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
fn newest_plan<S: Service>(ctx: &Context<S>) -> Result<Option<SchedPlan>, Error> {
    let mut plans = ctx.ipc.subscriber::<pipesnake_types::messages::Plan>(4)?;
    let give_up = pipesnake_types::monotonic_ns() + 4 * ctx.config.wall_period_ns().max(10_000_000);
    while pipesnake_types::monotonic_ns() < give_up {
        if let Some(p) = plans.latest()? {
            if p.header.tick == 0 {
                return Ok(None);
            }
            return p.to_control().map(Some).map_err(|e| {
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
        let params = SchedulerParams::for_route(&robot, d, c.planner.transition_rate_m_s, c.dt_s());
        let initial = SchedPlan::initial(&params, &d.regions, scenario.scenario.start.head_s_m)
            .map_err(Error::config)?;
        // A stack whose plan has not moved from the scenario's start is a fresh start.
        let moved = newest_plan(ctx)?.filter(|p| p.head_s_m != initial.head_s_m);
        let start = match moved {
            // Restarted mid-run: the body is where it was (the saved plan it was placed with),
            // or, with nothing saved, where the stack's newest plan has it — never the start.
            Some(newest) => match saved_plan(c.simulator.state_file.as_deref())? {
                Some(p) => {
                    tracing::warn!(
                        tick = p.tick,
                        head_s_m = p.head_s_m,
                        "resuming the plant where the body was"
                    );
                    p
                }
                None => {
                    tracing::warn!(
                        tick = newest.tick,
                        head_s_m = newest.head_s_m,
                        "no saved plant state: placing the body at the stack's newest plan"
                    );
                    newest
                }
            },
            None => initial,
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
            // A model that cannot be built is the user's input (the robot does not fit the
            // pipe; MuJoCo's own message): exit 2, not restarted.
            PlantModel::Physics => Plant::Physics(Box::new(
                Physics::new(
                    robot,
                    d.clone(),
                    c.physics.clone(),
                    c.simulator.ticks_per_turn,
                    c.kinematics.fit,
                    &start,
                )
                .map_err(Error::config)?
                .with_stale_after_ns(c.wall_ns(c.driver.stale_after_s)),
            )),
        };
        let limits = ServoLimits::for_robot(&robot, c.servo.joint_speed_limit_rad_s);
        Ok(Simulator {
            servo: ServoLoop::new(ctx, sim, limits, Pacing::Ticker)?,
            scenario: scenario.scenario.name,
            // Opened after the saved plan was read; the plant's memory, not the robot's safety:
            // a slot that cannot be opened (a full disk) is an error said, not a stop.
            slot: c.simulator.state_file.as_deref().and_then(|path| {
                StateSlot::open(path, PLANT_STATE_BYTES)
                    .map_err(|e| tracing::error!("the plant state will not be kept: {e}"))
                    .ok()
            }),
            stored_tick: None,
            store_failing: false,
        })
    }

    fn ready(&self) -> String {
        format!("simulating {}", self.scenario)
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        self.servo.step()?;
        if let (Some(slot), Some(p)) = (&mut self.slot, self.servo.backend().placed_with()) {
            if self.stored_tick != Some(p.header.tick) {
                self.stored_tick = Some(p.header.tick);
                let stored = serde_json::to_vec(&p)
                    .map_err(|e| format!("the plant state cannot be encoded: {e}"))
                    .and_then(|bytes| slot.store(p.header.tick, &bytes));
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
