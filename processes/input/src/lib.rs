//! Operator input for the stack. An [`OperatorSource`] is the small trait behind which the
//! gamepad and the scripted operator are interchangeable (as embedded-hal puts hardware behind
//! traits): each is sampled at a fixed rate, and [`to_command`] turns the sample into the
//! operator command published as a heartbeat. A released enable button or a lost gamepad gives a
//! zero command; never a stale one.

#![warn(missing_docs)]

pub mod process;
pub mod route;

use pipesnake_control::route::Fitting;
use pipesnake_types::codes::Source;
use pipesnake_types::config::{FieldError, GamepadConfig};
use pipesnake_types::messages::{LoopSwitch, OperatorCommand, RouteChoice};
use pipesnake_types::scenario::{OperatorScript, ScriptLoopSwitch};
use route::{Menu, RouteView, ScriptedSight};

/// One reading of an operator source (already scaled to SI units).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Requested head speed, m/s.
    pub head_speed_m_s: f64,
    /// ω_add, rad/s.
    pub omega_add_rad_s: f64,
    /// Dead-man button held.
    pub enable: bool,
    /// Emergency stop pressed.
    pub estop: bool,
    /// The device is there (always true for the script).
    pub connected: bool,
    /// The operator's switch of the position loop.
    pub position_loop: LoopSwitch,
}

/// A source of operator input: a gamepad, a script, a test double.
pub trait OperatorSource {
    /// Reads the source at scenario time `t_s` (simulated seconds since the start).
    fn sample(&mut self, t_s: f64) -> Sample;
    /// Which kind of source (the `source` field of the command).
    fn kind(&self) -> Source;
    /// The operator's choice of a live route's next fitting to send now, if any, seeing
    /// `view` at scenario time `t_s` (a source that cannot choose never does).
    fn route_choice(&mut self, _view: &RouteView, _t_s: f64) -> Option<RouteChoice> {
        None
    }
}

/// The message for a sample: zero motion unless enabled and connected.
pub fn to_command(s: &Sample, source: Source) -> OperatorCommand {
    let moving = s.enable && s.connected && !s.estop;
    OperatorCommand {
        head_speed_m_s: if moving { s.head_speed_m_s } else { 0.0 },
        omega_add_rad_s: if moving { s.omega_add_rad_s } else { 0.0 },
        enable: s.enable as u8,
        estop: s.estop as u8,
        source: source as u8,
        connected: s.connected as u8,
        position_loop: s.position_loop as u8,
        ..Default::default()
    }
}

/// The position loop's switch on a gamepad: each press of its button turns the loop the other
/// way from where it is, starting from the stack config's `enabled`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopToggle {
    configured_on: bool,
    state: Option<bool>,
}

impl LoopToggle {
    /// Before any press: as the config says (`configured_on`).
    pub fn new(configured_on: bool) -> LoopToggle {
        LoopToggle {
            configured_on,
            state: None,
        }
    }

    /// One press of the button; returns whether the loop is now on.
    pub fn press(&mut self) -> bool {
        let on = !self.state.unwrap_or(self.configured_on);
        self.state = Some(on);
        on
    }

    /// The switch to send.
    pub fn switch(&self) -> LoopSwitch {
        match self.state {
            None => LoopSwitch::Config,
            Some(true) => LoopSwitch::On,
            Some(false) => LoopSwitch::Off,
        }
    }
}

/// The scenario's operator timeline.
pub struct Script(pub OperatorScript);

impl OperatorSource for Script {
    fn sample(&mut self, t_s: f64) -> Sample {
        let st = self.0.at(t_s);
        Sample {
            head_speed_m_s: st.head_speed_m_s,
            omega_add_rad_s: st.omega_add_rad_s,
            enable: st.enable,
            estop: st.estop,
            connected: true,
            position_loop: match st.position_loop {
                ScriptLoopSwitch::Config => LoopSwitch::Config,
                ScriptLoopSwitch::On => LoopSwitch::On,
                ScriptLoopSwitch::Off => LoopSwitch::Off,
            },
        }
    }
    fn kind(&self) -> Source {
        Source::Script
    }
}

/// The scenario's scripted operator: its timeline, and with a live route its eyes.
pub struct ScriptedOperator {
    /// The timeline.
    pub script: Script,
    /// What it sees of a live route (`None`: the route is known from the start).
    pub sight: Option<ScriptedSight>,
}

impl OperatorSource for ScriptedOperator {
    fn sample(&mut self, t_s: f64) -> Sample {
        self.script.sample(t_s)
    }
    fn kind(&self) -> Source {
        Source::Script
    }
    fn route_choice(&mut self, view: &RouteView, t_s: f64) -> Option<RouteChoice> {
        self.sight.as_mut()?.choose(view, t_s)
    }
}

/// A gamepad mapping resolved to gilrs's axes and buttons.
#[derive(Debug, Clone, Copy)]
pub struct Mapping {
    head: gilrs::Axis,
    omega: gilrs::Axis,
    enable: gilrs::Button,
    estop: gilrs::Button,
    loop_toggle: gilrs::Button,
    route_next: gilrs::Button,
    route_previous: gilrs::Button,
    route_confirm: gilrs::Button,
    max_head_speed_m_s: f64,
    max_omega_add_rad_s: f64,
    deadzone: f64,
}

fn axis(name: &str) -> Option<gilrs::Axis> {
    use gilrs::Axis::*;
    Some(match name {
        "LeftStickX" => LeftStickX,
        "LeftStickY" => LeftStickY,
        "LeftZ" => LeftZ,
        "RightStickX" => RightStickX,
        "RightStickY" => RightStickY,
        "RightZ" => RightZ,
        "DPadX" => DPadX,
        "DPadY" => DPadY,
        _ => return None,
    })
}

fn button(name: &str) -> Option<gilrs::Button> {
    use gilrs::Button::*;
    Some(match name {
        "South" => South,
        "East" => East,
        "North" => North,
        "West" => West,
        "C" => C,
        "Z" => Z,
        "LeftTrigger" => LeftTrigger,
        "LeftTrigger2" => LeftTrigger2,
        "RightTrigger" => RightTrigger,
        "RightTrigger2" => RightTrigger2,
        "Select" => Select,
        "Start" => Start,
        "Mode" => Mode,
        "LeftThumb" => LeftThumb,
        "RightThumb" => RightThumb,
        "DPadUp" => DPadUp,
        "DPadDown" => DPadDown,
        "DPadLeft" => DPadLeft,
        "DPadRight" => DPadRight,
        _ => return None,
    })
}

impl Mapping {
    /// Resolves the names of `cfg`; the error names the field (`input.gamepad.<name>`).
    pub fn new(cfg: &GamepadConfig) -> Result<Mapping, FieldError> {
        let ax = |field: &str, v: &str| {
            axis(v).ok_or_else(|| FieldError::new(format!("input.gamepad.{field}"), format!("{v:?} is not a gilrs axis (LeftStickX, LeftStickY, LeftZ, RightStickX, RightStickY, RightZ, DPadX, DPadY)")))
        };
        let bt = |field: &str, v: &str| {
            button(v).ok_or_else(|| FieldError::new(format!("input.gamepad.{field}"), format!("{v:?} is not a gilrs button (South, East, North, West, LeftTrigger, LeftTrigger2, RightTrigger, RightTrigger2, Select, Start, Mode, LeftThumb, RightThumb, DPadUp, DPadDown, DPadLeft, DPadRight, C, Z)")))
        };
        Ok(Mapping {
            head: ax("head_axis", &cfg.head_axis)?,
            omega: ax("omega_axis", &cfg.omega_axis)?,
            enable: bt("enable_button", &cfg.enable_button)?,
            estop: bt("estop_button", &cfg.estop_button)?,
            loop_toggle: bt("loop_button", &cfg.loop_button)?,
            route_next: bt("route_next_button", &cfg.route_next_button)?,
            route_previous: bt("route_previous_button", &cfg.route_previous_button)?,
            route_confirm: bt("route_confirm_button", &cfg.route_confirm_button)?,
            max_head_speed_m_s: cfg.max_head_speed_m_s,
            max_omega_add_rad_s: cfg.max_omega_add_rad_s,
            deadzone: cfg.deadzone,
        })
    }

    /// Deadzone and scaling of a raw axis value in [−1, 1]: 0 inside the deadzone, then linear
    /// from 0 at its edge to ±1 at full deflection.
    pub fn shape(&self, raw: f32) -> f64 {
        let v = (raw as f64).clamp(-1.0, 1.0);
        if v.abs() <= self.deadzone {
            0.0
        } else {
            v.signum() * (v.abs() - self.deadzone) / (1.0 - self.deadzone)
        }
    }
}

/// A gamepad through gilrs. The first connected gamepad is used; when it vanishes the sample
/// is a zero command with `connected = false` until one is plugged in.
pub struct Gamepad {
    gilrs: Option<gilrs::Gilrs>,
    mapping: Mapping,
    active: Option<gilrs::GamepadId>,
    /// The position loop's switch (kept while the gamepad is away: the operator's choice).
    toggle: LoopToggle,
    /// The menu of fittings for a live route.
    menu: Menu,
    /// True while no gamepad is connected.
    pub waiting: bool,
}

impl Gamepad {
    /// Opens gilrs (a platform without gamepad support is a warning: no gamepad will appear);
    /// `loop_configured_on` is the stack config's `[planner.position_loop] enabled`, `menu` the
    /// config's `[[input.route_menu]]`.
    pub fn new(mapping: Mapping, loop_configured_on: bool, menu: Vec<Fitting>) -> Gamepad {
        let gilrs = match gilrs::Gilrs::new() {
            Ok(g) => Some(g),
            Err(gilrs::Error::NotImplemented(g)) => {
                tracing::warn!("gamepads are not supported on this platform");
                Some(g)
            }
            Err(e) => {
                tracing::warn!("cannot open the gamepad subsystem: {e}");
                None
            }
        };
        Gamepad {
            gilrs,
            mapping,
            active: None,
            toggle: LoopToggle::new(loop_configured_on),
            menu: Menu::new(menu),
            waiting: true,
        }
    }
}

impl OperatorSource for Gamepad {
    fn sample(&mut self, _t_s: f64) -> Sample {
        let Some(g) = self.gilrs.as_mut() else {
            return Sample::default();
        };
        while let Some(ev) = g.next_event() {
            match ev.event {
                gilrs::EventType::Disconnected if Some(ev.id) == self.active => {
                    tracing::warn!("gamepad disconnected: zero command until one is back");
                    self.active = None;
                }
                gilrs::EventType::ButtonPressed(b, _)
                    if b == self.mapping.loop_toggle && Some(ev.id) == self.active =>
                {
                    let on = self.toggle.press();
                    tracing::info!(on, "the operator switched the position loop");
                }
                gilrs::EventType::ButtonPressed(b, _) if Some(ev.id) == self.active => {
                    if b == self.mapping.route_next {
                        self.menu.cycle(1);
                    } else if b == self.mapping.route_previous {
                        self.menu.cycle(-1);
                    } else if b == self.mapping.route_confirm {
                        self.menu.press_confirm();
                    }
                }
                _ => {}
            }
        }
        if self.active.is_none_or(|id| !g.gamepad(id).is_connected()) {
            self.active = g
                .gamepads()
                .find(|(_, gp)| gp.is_connected())
                .map(|(id, gp)| {
                    tracing::info!(name = gp.name(), "gamepad connected");
                    id
                });
        }
        let Some(id) = self.active else {
            self.waiting = true;
            return Sample {
                position_loop: self.toggle.switch(),
                ..Sample::default()
            };
        };
        self.waiting = false;
        let gp = g.gamepad(id);
        Sample {
            head_speed_m_s: self.mapping.shape(gp.value(self.mapping.head))
                * self.mapping.max_head_speed_m_s,
            omega_add_rad_s: self.mapping.shape(gp.value(self.mapping.omega))
                * self.mapping.max_omega_add_rad_s,
            enable: gp.is_pressed(self.mapping.enable),
            estop: gp.is_pressed(self.mapping.estop),
            connected: true,
            position_loop: self.toggle.switch(),
        }
    }
    fn kind(&self) -> Source {
        Source::Gamepad
    }
    fn route_choice(&mut self, view: &RouteView, t_s: f64) -> Option<RouteChoice> {
        self.menu.choose(view, t_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn released_enable_or_lost_device_is_a_zero_command() {
        let s = Sample {
            head_speed_m_s: 0.05,
            omega_add_rad_s: 0.3,
            enable: true,
            estop: false,
            connected: true,
            position_loop: LoopSwitch::Off,
        };
        assert_eq!(to_command(&s, Source::Gamepad).head_speed_m_s, 0.05);
        let off = to_command(&Sample { enable: false, ..s }, Source::Gamepad);
        assert_eq!((off.head_speed_m_s, off.omega_add_rad_s), (0.0, 0.0));
        // The switch goes out whether the robot may move or not.
        assert_eq!(off.position_loop, LoopSwitch::Off as u8);
        let lost = to_command(
            &Sample {
                connected: false,
                ..s
            },
            Source::Gamepad,
        );
        assert_eq!((lost.head_speed_m_s, lost.connected), (0.0, 0));
        let stop = to_command(&Sample { estop: true, ..s }, Source::Gamepad);
        assert_eq!((stop.head_speed_m_s, stop.estop), (0.0, 1));
    }

    #[test]
    fn the_loop_button_turns_the_loop_the_other_way_from_the_config_on() {
        let mut t = LoopToggle::new(true);
        assert_eq!(t.switch(), LoopSwitch::Config);
        assert!(!t.press());
        assert_eq!(t.switch(), LoopSwitch::Off);
        assert!(t.press());
        assert_eq!(t.switch(), LoopSwitch::On);
        let mut t = LoopToggle::new(false);
        assert!(t.press());
        assert_eq!(t.switch(), LoopSwitch::On);
    }

    #[test]
    fn mapping_names_are_checked_and_the_deadzone_is_continuous() {
        let mut cfg = GamepadConfig::default();
        let m = Mapping::new(&cfg).unwrap();
        assert_eq!(m.shape(0.05), 0.0);
        assert!((m.shape(1.0) - 1.0).abs() < 1e-12);
        assert!(m.shape(0.081) > 0.0 && m.shape(0.081) < 0.01);
        assert!(m.shape(-0.5) < 0.0);
        cfg.enable_button = "Trigger".into();
        let e = Mapping::new(&cfg).unwrap_err();
        assert_eq!(e.field, "input.gamepad.enable_button");
        assert!(e.problem.contains("Trigger"));
    }
}
