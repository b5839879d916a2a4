//! The simulator process: the servo loop (`pipesnake_servo::serve`) around the kinematic
//! simulator, on its own fixed-rate clock (it is the plant), placing the body on the scenario's
//! pipe — at the scenario's start, or, restarted mid-run, where the stack's newest plan has it
//! (a plant that jumped back to the start would be a robot teleported).

use crate::Sim;
use iceoryx2::service::Service;
use pipesnake_control::scheduler::{Plan as SchedPlan, SchedulerParams};
use pipesnake_runtime::{Context, Error, Process, Vitals};
use pipesnake_servo::serve::{Pacing, ServoLoop};
use pipesnake_servo::ServoLimits;
use pipesnake_types::codes::ProcessKind;
use pipesnake_types::scenario::{LoadedScenario, Scenario};

/// The simulator process.
pub struct Simulator<S: Service> {
    servo: ServoLoop<Sim, S>,
    scenario: String,
    state_file: Option<std::path::PathBuf>,
    saved_tick: Option<u64>,
    save_failing: bool,
}

/// Saves `plan` at `path` atomically (a temporary file renamed over it).
fn save_plan(
    path: &std::path::Path,
    plan: &pipesnake_types::messages::Plan,
) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(
        &tmp,
        serde_json::to_vec(plan).map_err(std::io::Error::other)?,
    )?;
    std::fs::rename(&tmp, path)
}

/// The plan a previous plant saved, if there is a usable one.
fn saved_plan(path: Option<&std::path::Path>) -> Result<Option<SchedPlan>, Error> {
    let Some(path) = path else { return Ok(None) };
    let Ok(bytes) = std::fs::read(path) else {
        return Ok(None);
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
        let sim = Sim::new(
            robot,
            d.clone(),
            c.simulator.clone(),
            c.kinematics.fit,
            &start,
            c.wall_ns(c.driver.stale_after_s),
        );
        let limits = ServoLimits::for_robot(&robot, c.servo.joint_speed_limit_rad_s);
        Ok(Simulator {
            servo: ServoLoop::new(ctx, sim, limits, Pacing::Ticker)?,
            scenario: scenario.scenario.name,
            state_file: c.simulator.state_file.clone(),
            saved_tick: None,
            save_failing: false,
        })
    }

    fn ready(&self) -> String {
        format!("simulating {}", self.scenario)
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        self.servo.step()?;
        if let (Some(path), Some(p)) = (&self.state_file, self.servo.backend().placed_with()) {
            if self.saved_tick != Some(p.header.tick) {
                self.saved_tick = Some(p.header.tick);
                if let Err(e) = save_plan(path, p) {
                    // The plant's memory, not the robot's safety: said once per stretch.
                    if !self.save_failing {
                        tracing::error!("the plant state is no longer saved: {e}");
                    }
                    self.save_failing = true;
                } else {
                    self.save_failing = false;
                }
            }
        }
        Ok(())
    }

    fn vitals(&self) -> Vitals {
        self.servo.vitals()
    }

    fn stop(&mut self, _: &Context<S>) -> Result<(), Error> {
        let sim = self.servo.backend();
        tracing::info!(
            safe_ticks = sim.safe_ticks,
            worst_penetration_mm = sim.worst_penetration_m * 1e3,
            worst_tracking_mm = sim.worst_tracking_m * 1e3,
            "simulator stopping"
        );
        self.servo.stop()
    }
}
