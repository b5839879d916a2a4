//! A scenario: the route to traverse, the robot's start on it, and a scripted operator (the
//! paper's gamepad inputs as a timeline) for headless runs. `deploy/scenarios/` holds the
//! paper's cases 1–6.

use crate::config::{parse_toml, read_text, ConfigError, FieldError};
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{DesignedRoute, Route};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Where the robot starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Start {
    /// Head position on the curve, m (every module must be in a straight part).
    pub head_s_m: f64,
}

/// One step of the scripted operator: from `at_s` on, these inputs hold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorStep {
    /// Simulated time the step starts, s.
    pub at_s: f64,
    /// ṡ_h,add, m/s.
    pub head_speed_m_s: f64,
    /// ω_add, rad/s.
    #[serde(default)]
    pub omega_add_rad_s: f64,
    /// The dead-man button held.
    #[serde(default = "yes")]
    pub enable: bool,
    /// The emergency stop pressed.
    #[serde(default)]
    pub estop: bool,
    /// The operator's switch of the position loop from this step on: `"on"`, `"off"`, or left
    /// out for what the stack config says.
    #[serde(default)]
    pub position_loop: ScriptLoopSwitch,
}

/// A scripted operator's switch of the position loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScriptLoopSwitch {
    /// As `[planner.position_loop] enabled` says.
    #[default]
    Config,
    /// On.
    On,
    /// Off.
    Off,
}

fn yes() -> bool {
    true
}

/// The scripted operator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorScript {
    /// Steps in increasing `at_s`.
    pub steps: Vec<OperatorStep>,
}

impl OperatorScript {
    /// The inputs in force at simulated time `t_s` (zero command before the first step).
    pub fn at(&self, t_s: f64) -> OperatorStep {
        let mut cur = OperatorStep {
            at_s: 0.0,
            head_speed_m_s: 0.0,
            omega_add_rad_s: 0.0,
            enable: false,
            estop: false,
            position_loop: ScriptLoopSwitch::Config,
        };
        for s in &self.steps {
            if s.at_s <= t_s {
                cur = *s;
            } else {
                break;
            }
        }
        cur
    }
}

/// A scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// What it shows.
    #[serde(default)]
    pub description: String,
    /// The robot, when it differs from the stack config's.
    #[serde(default)]
    pub robot: Option<RobotParams>,
    /// The route.
    pub route: Route,
    /// The start.
    pub start: Start,
    /// The scripted operator.
    pub operator: OperatorScript,
    /// A run that has not finished after this much simulated time fails, s.
    #[serde(default = "default_time_limit")]
    pub time_limit_s: f64,
    /// The route is chosen live: the planner starts knowing only the fittings in sight, and
    /// the scripted operator chooses each of the others as it comes into view. The pipe (what
    /// the simulator builds) is still the whole `route`.
    #[serde(default)]
    pub live_route: Option<LiveRoute>,
}

/// `[live_route]`: how far ahead the scripted operator sees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveRoute {
    /// A fitting is in view (and chosen) once the head is within this arc of its start, m.
    /// For a robot with a real operator, set it past the scenario's route: the planner then
    /// knows the whole of it, and the gamepad's choices extend it.
    pub sight_m: f64,
    /// The scripted operator chooses each fitting as it comes into view (the default); with
    /// `false` it only drives, and a person chooses with the gamepad's menu or the buttons of
    /// `pipesnake view` (the planner still starts knowing the fittings within `sight_m`).
    #[serde(default = "scripted_default")]
    pub scripted: bool,
}

fn scripted_default() -> bool {
    true
}

impl LoadedScenario {
    /// The arc on the curve where fitting `k` of the route starts, m.
    pub fn fitting_start_s_m(&self, k: usize) -> f64 {
        match k {
            0 => 0.0,
            _ => self.designed.fitting_end_s_m[k - 1],
        }
    }

    /// How many fittings the planner knows at the start: all of them, or with a live route
    /// those that start within sight of the head (always the one the head is in).
    pub fn initially_known(&self) -> usize {
        let n = self.scenario.route.fittings.len();
        match self.scenario.live_route {
            None => n,
            Some(l) => {
                (1..n)
                    .take_while(|&k| {
                        self.fitting_start_s_m(k) <= self.scenario.start.head_s_m + l.sight_m
                    })
                    .count()
                    + 1
            }
        }
    }
}

fn default_time_limit() -> f64 {
    900.0
}

/// A scenario with its route designed for its robot.
#[derive(Debug, Clone)]
pub struct LoadedScenario {
    /// The file's contents.
    pub scenario: Scenario,
    /// The robot in force.
    pub robot: RobotParams,
    /// The designed route.
    pub designed: DesignedRoute,
}

impl Scenario {
    /// Reads, validates and designs `path` for `default_robot` (unless the scenario has its own).
    pub fn load(path: &Path, default_robot: &RobotParams) -> Result<LoadedScenario, ConfigError> {
        Self::parse(&read_text(path)?, path, default_robot)
    }

    /// Parses, validates and designs scenario `text`; `origin` names it in errors.
    pub fn parse(
        text: &str,
        origin: &Path,
        default_robot: &RobotParams,
    ) -> Result<LoadedScenario, ConfigError> {
        let s: Scenario = parse_toml(text, origin)?;
        s.design(default_robot).map_err(|e| e.in_file(origin))
    }

    /// Checks every field and designs the route for `default_robot` (unless the scenario has its
    /// own robot).
    pub fn design(self, default_robot: &RobotParams) -> Result<LoadedScenario, FieldError> {
        let s = self;
        let robot = s.robot.unwrap_or(*default_robot);
        robot.validate("robot")?;
        let designed = s.route.design(&robot)?;
        if s.operator.steps.is_empty() {
            return Err(FieldError::new("operator.steps", "at least one step"));
        }
        let mut last = f64::NEG_INFINITY;
        for (k, st) in s.operator.steps.iter().enumerate() {
            let field = |f: &str| format!("operator.steps[{k}].{f}");
            if !(st.at_s.is_finite() && st.at_s >= 0.0 && st.at_s >= last) {
                return Err(FieldError::new(
                    field("at_s"),
                    format!(
                        "{} is invalid: expected times >= 0 in increasing order",
                        st.at_s
                    ),
                ));
            }
            last = st.at_s;
            if !(st.head_speed_m_s.is_finite() && st.head_speed_m_s.abs() <= 1.0) {
                return Err(FieldError::new(
                    field("head_speed_m_s"),
                    format!(
                        "{} is invalid: expected a speed in [-1, 1] m/s",
                        st.head_speed_m_s
                    ),
                ));
            }
            if !(st.omega_add_rad_s.is_finite() && st.omega_add_rad_s.abs() <= 100.0) {
                return Err(FieldError::new(
                    field("omega_add_rad_s"),
                    format!(
                        "{} is invalid: expected a speed in [-100, 100] rad/s",
                        st.omega_add_rad_s
                    ),
                ));
            }
        }
        if !(s.time_limit_s.is_finite() && s.time_limit_s > 0.0 && s.time_limit_s <= 86_400.0) {
            return Err(FieldError::new(
                "time_limit_s",
                format!(
                    "{} is invalid: expected a time in (0, 86400] s",
                    s.time_limit_s
                ),
            ));
        }
        if let Some(live) = &s.live_route {
            if !(live.sight_m.is_finite() && live.sight_m >= 0.0) {
                return Err(FieldError::new(
                    "live_route.sight_m",
                    format!("{} is invalid: expected a distance >= 0 m", live.sight_m),
                ));
            }
        }
        let l = robot.link_length_m;
        let tail = s.start.head_s_m - 2.0 * l - robot.modules as f64 * designed.anti_slip.l_min_m;
        if !(s.start.head_s_m.is_finite() && s.start.head_s_m <= designed.end_s_m && tail >= 0.0) {
            return Err(FieldError::new(
                "start.head_s_m",
                format!(
                    "{} is invalid: the whole robot must be on the route (head <= {:.3} m, tail >= 0 needs head >= {:.3} m)",
                    s.start.head_s_m,
                    designed.end_s_m,
                    s.start.head_s_m - tail
                ),
            ));
        }
        Ok(LoadedScenario {
            scenario: s,
            robot,
            designed,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CASE: &str = r#"
name = "t"
[route]
inner_diameter_m = 0.203
fittings = [{ type = "straight", length_m = 3.0 }]
[start]
head_s_m = 2.0
[[operator.steps]]
at_s = 0.0
head_speed_m_s = 0.05
"#;

    #[test]
    fn a_scenario_parses_from_a_string_and_its_errors_name_the_full_path() {
        let r = RobotParams::default();
        let o = Path::new("inline.toml");
        let s = Scenario::parse(CASE, o, &r).unwrap();
        assert_eq!(s.scenario.name, "t");
        let bad = CASE.replace(
            "head_speed_m_s = 0.05",
            "head_speed_m_s = 0.05\nenabel = true",
        );
        let e = Scenario::parse(&bad, o, &r).unwrap_err();
        assert_eq!(e.field, "operator.steps[0].enabel", "{e}");
        assert!(
            e.to_string()
                .starts_with("inline.toml: field `operator.steps[0].enabel`"),
            "{e}"
        );
        let bad = CASE.replace("head_speed_m_s = 0.05", "head_speed_m_s = 1e300");
        assert_eq!(
            Scenario::parse(&bad, o, &r).unwrap_err().field,
            "operator.steps[0].head_speed_m_s"
        );
        let bad = CASE.replace("inner_diameter_m = 0.203", "inner_diameter_m = \"wide\"");
        let e = Scenario::parse(&bad, o, &r).unwrap_err();
        assert_eq!(e.field, "route.inner_diameter_m", "{e}");
        assert!(e.problem.contains("line 4"), "{e}");
    }

    #[test]
    fn timeline_holds_the_last_step() {
        let s = OperatorScript {
            steps: vec![
                OperatorStep {
                    at_s: 1.0,
                    head_speed_m_s: 0.05,
                    omega_add_rad_s: 0.0,
                    enable: true,
                    estop: false,
                    position_loop: ScriptLoopSwitch::Config,
                },
                OperatorStep {
                    at_s: 5.0,
                    head_speed_m_s: 0.0,
                    omega_add_rad_s: 0.2,
                    enable: true,
                    estop: false,
                    position_loop: ScriptLoopSwitch::Off,
                },
            ],
        };
        assert!(!s.at(0.5).enable);
        assert_eq!(s.at(1.0).head_speed_m_s, 0.05);
        assert_eq!(s.at(1.0).position_loop, ScriptLoopSwitch::Config);
        assert_eq!(s.at(7.0).omega_add_rad_s, 0.2);
        assert_eq!(s.at(7.0).position_loop, ScriptLoopSwitch::Off);
    }

    #[test]
    fn a_step_switches_the_position_loop_by_name_and_an_unknown_switch_is_named() {
        let ok: OperatorScript = toml::from_str(
            "[[steps]]\nat_s = 0.0\nhead_speed_m_s = 0.05\nposition_loop = \"on\"\n",
        )
        .unwrap();
        assert_eq!(ok.steps[0].position_loop, ScriptLoopSwitch::On);
        let e = toml::from_str::<OperatorScript>(
            "[[steps]]\nat_s = 0.0\nhead_speed_m_s = 0.05\nposition_loop = \"maybe\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("maybe") && e.contains("position_loop"), "{e}");
    }
}
