//! The simulator process: the servo loop (`pipesnake_servo::serve`) around the kinematic
//! simulator, on its own fixed-rate clock (it is the plant), placing the body on the scenario's
//! pipe.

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

impl<S: Service> Process<S> for Simulator<S> {
    const KIND: ProcessKind = ProcessKind::Simulator;
    type Args = pipesnake_runtime::process::NoArgs;

    fn new(ctx: &Context<S>, _: Self::Args) -> Result<Self, Error> {
        let c = &ctx.config;
        let scenario = scenario_of(ctx, "the simulator needs a pipe")?;
        let robot = scenario.robot;
        let d = &scenario.designed;
        let params = SchedulerParams::for_route(&robot, d, c.planner.transition_rate_m_s, c.dt_s());
        let start = SchedPlan::initial(&params, &d.regions, scenario.scenario.start.head_s_m)
            .map_err(Error::config)?;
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
        })
    }

    fn ready(&self) -> String {
        format!("simulating {}", self.scenario)
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        self.servo.step()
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
