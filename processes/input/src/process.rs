//! The input process: samples the operator (gamepad or script) at a fixed rate and publishes the
//! command as a heartbeat, and the operator's choices of a live route's next fitting as they
//! come. The script's clock is the planner's: scenario time = plan tick × dt.

use crate::route::{RouteView, ScriptedSight};
use crate::{to_command, Gamepad, Mapping, OperatorSource, Script, ScriptedOperator};
use iceoryx2::service::Service;
use pipesnake_runtime::clock::Ticker;
use pipesnake_runtime::{Context, Error, Process, Pub, Sub, Vitals};
use pipesnake_types::codes::{ProcessKind, ProcessState};
use pipesnake_types::config::InputSource;
use pipesnake_types::messages::{OperatorCommand, Plan, RouteChoice, RouteStatus};
use pipesnake_types::scenario::Scenario;

/// The input process.
pub struct InputProcess<S: Service> {
    source: Box<dyn OperatorSource>,
    commands: Pub<OperatorCommand, S>,
    plans: Sub<Plan, S>,
    choices: Pub<RouteChoice, S>,
    route: Sub<RouteStatus, S>,
    view: RouteView,
    ticker: Ticker,
    scenario_time_s: f64,
    connected: Option<bool>,
    loops: u64,
}

impl<S: Service> Process<S> for InputProcess<S> {
    const KIND: ProcessKind = ProcessKind::Input;
    type Args = pipesnake_runtime::process::NoArgs;

    fn new(ctx: &Context<S>, _: Self::Args) -> Result<Self, Error> {
        let c = &ctx.config;
        let source: Box<dyn OperatorSource> = match c.input.source {
            InputSource::Script => {
                let Some(path) = &c.scenario else {
                    return Err(Error::Config(format!(
                        "{}: field `scenario`: input.source = \"script\" needs a scenario",
                        ctx.config_path.display()
                    )));
                };
                let loaded = Scenario::load(path, &c.robot)?;
                Box::new(ScriptedOperator {
                    sight: ScriptedSight::new(&loaded),
                    script: Script(loaded.scenario.operator),
                })
            }
            InputSource::Gamepad => {
                let mapping = Mapping::new(&c.input.gamepad)
                    .map_err(|e| Error::config(e.in_file(&ctx.config_path)))?;
                Box::new(Gamepad::new(
                    mapping,
                    c.planner.position_loop.enabled,
                    c.input.route_menu.clone(),
                ))
            }
        };
        Ok(InputProcess {
            source,
            commands: ctx.ipc.publisher::<OperatorCommand>()?,
            plans: ctx.ipc.subscriber::<Plan>(2)?,
            choices: ctx.ipc.publisher::<RouteChoice>()?,
            route: ctx.ipc.subscriber::<RouteStatus>(4)?,
            view: RouteView::default(),
            ticker: Ticker::new((1e9 / (c.input.rate_hz * c.time_scale)) as u64),
            scenario_time_s: 0.0,
            connected: None,
            loops: 0,
        })
    }

    fn ready(&self) -> String {
        format!("publishing operator commands ({})", self.source.kind())
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        self.ticker.wait();
        if let Some(p) = self.plans.latest()? {
            self.scenario_time_s = p.header.tick as f64 * p.dt_s;
            self.view.head_s_m = Some(p.head_s_m);
        }
        if let Some(r) = self.route.latest()? {
            self.view.status = Some(r);
        }
        if let Some(choice) = self.source.route_choice(&self.view, self.scenario_time_s) {
            self.choices.send(&choice)?;
        }
        let sample = self.source.sample(self.scenario_time_s);
        if self.connected != Some(sample.connected) {
            if sample.connected {
                tracing::info!("operator input connected");
            } else {
                tracing::warn!("waiting for a gamepad; publishing zero commands");
            }
            self.connected = Some(sample.connected);
        }
        let mut cmd = to_command(&sample, self.source.kind());
        cmd.header.tick = self.loops;
        self.commands.send(&cmd)?;
        self.loops += 1;
        Ok(())
    }

    fn vitals(&self) -> Vitals {
        Vitals {
            state: if self.connected == Some(true) {
                ProcessState::Running
            } else {
                ProcessState::Degraded
            },
            tick: self.loops,
            ..Default::default()
        }
    }

    fn status(&self) -> Option<String> {
        (self.connected != Some(true)).then(|| "waiting for a gamepad".to_string())
    }
}
