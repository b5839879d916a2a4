//! The stack's configuration file (`deploy/stack.toml`): one file read by every process, so
//! that the prefix, the control rate and the robot are the same everywhere. Errors name the
//! file, the field and the problem; a process given a bad file starts nothing and exits 2.

use crate::names::validate_prefix;
use pipesnake_control::robot::RobotParams;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// A config or scenario file that cannot be used.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// The file.
    pub file: PathBuf,
    /// The field (dotted path), or empty when the file as a whole is at fault.
    pub field: String,
    /// What is wrong.
    pub problem: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.field.is_empty() {
            write!(f, "{}: {}", self.file.display(), self.problem)
        } else {
            write!(
                f,
                "{}: field `{}`: {}",
                self.file.display(),
                self.field,
                self.problem
            )
        }
    }
}

impl std::error::Error for ConfigError {}

impl ConfigError {
    /// An error about `field` of `file`.
    pub fn new(file: &Path, field: impl Into<String>, problem: impl Into<String>) -> Self {
        ConfigError {
            file: file.to_path_buf(),
            field: field.into(),
            problem: problem.into(),
        }
    }

    /// From a control-core validation error (which names its own field).
    pub fn from_control(file: &Path, e: &pipesnake_control::Error) -> Self {
        match e {
            pipesnake_control::Error::InvalidParameter {
                field,
                value,
                expected,
            } => ConfigError::new(
                file,
                field.clone(),
                format!("{value} is invalid: expected {expected}"),
            ),
            other => ConfigError::new(file, "", other.to_string()),
        }
    }
}

/// Reads and parses a TOML file into `T`, mapping every failure to a [`ConfigError`].
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| ConfigError::new(path, "", format!("cannot read the file: {e}")))?;
    toml::from_str(&text).map_err(|e| {
        // toml names the key in its message and gives the position; keep both.
        let msg = e.message().to_string();
        let field = msg
            .split('`')
            .nth(1)
            .filter(|_| msg.contains("field") || msg.contains("missing"))
            .unwrap_or("")
            .to_string();
        let position = e
            .span()
            .map(|s| {
                let line = text[..s.start.min(text.len())].matches('\n').count() + 1;
                format!(" (line {line})")
            })
            .unwrap_or_default();
        ConfigError::new(path, field, format!("{msg}{position}"))
    })
}

/// How the kinematics process waits for plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum WaitMode {
    /// Block on the plan's event service (default).
    #[default]
    Event,
    /// Busy-poll the subscriber on the hot core.
    Spin,
}

/// Where the operator's commands come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum InputSource {
    /// A gamepad through gilrs.
    #[default]
    Gamepad,
    /// The scenario's operator timeline.
    Script,
}

/// Gamepad mapping (gilrs axis and button names, e.g. `LeftStickY`, `South`, `LeftTrigger2`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GamepadConfig {
    /// Axis for the head speed s_h,add (forward positive).
    pub head_axis: String,
    /// Axis for ω_add.
    pub omega_axis: String,
    /// Button that must be held for any motion (dead man).
    pub enable_button: String,
    /// Emergency stop button.
    pub estop_button: String,
    /// Buttons that step the curve selection down / up.
    pub curve_prev_button: String,
    /// See `curve_prev_button`.
    pub curve_next_button: String,
    /// Head speed at full deflection, m/s.
    pub max_head_speed_m_s: f64,
    /// ω_add at full deflection, rad/s.
    pub max_omega_add_rad_s: f64,
    /// Axis values below this magnitude count as zero.
    pub deadzone: f64,
}

impl Default for GamepadConfig {
    fn default() -> Self {
        GamepadConfig {
            head_axis: "LeftStickY".into(),
            omega_axis: "RightStickY".into(),
            enable_button: "LeftTrigger".into(),
            estop_button: "East".into(),
            curve_prev_button: "DPadLeft".into(),
            curve_next_button: "DPadRight".into(),
            max_head_speed_m_s: 0.05,
            max_omega_add_rad_s: 1.0,
            deadzone: 0.08,
        }
    }
}

/// Input process settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputConfig {
    /// Gamepad or script.
    pub source: InputSource,
    /// Publication rate of the operator command (a heartbeat), Hz.
    pub rate_hz: f64,
    /// Gamepad mapping.
    pub gamepad: GamepadConfig,
}

impl Default for InputConfig {
    fn default() -> Self {
        InputConfig {
            source: InputSource::Gamepad,
            rate_hz: 50.0,
            gamepad: GamepadConfig::default(),
        }
    }
}

/// Planner settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// |k| of eq. (2), m/s.
    pub transition_rate_m_s: f64,
    /// The head speed is limited to this, m/s.
    pub max_head_speed_m_s: f64,
    /// An operator command (or servo state) older than this counts as absent, s of simulated time.
    pub operator_deadline_s: f64,
    /// Where the planner saves its state every tick so that a restart resumes where it was;
    /// none: a restart starts the scenario over.
    pub state_file: Option<PathBuf>,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            transition_rate_m_s: 0.02,
            max_head_speed_m_s: 0.1,
            operator_deadline_s: 0.25,
            state_file: None,
        }
    }
}

/// Kinematics settings (the hot path).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KinematicsConfig {
    /// CPU the process pins itself to; the others stay off it (systemd CPUAffinity).
    pub cpu: usize,
    /// Pin to `cpu` (false: leave placement to the kernel).
    pub pin: bool,
    /// SCHED_FIFO priority when permitted (0 disables).
    pub realtime_priority: i32,
    /// Lock memory (mlockall) when permitted.
    pub lock_memory: bool,
    /// How to wait for plans.
    pub wait: WaitMode,
}

impl Default for KinematicsConfig {
    fn default() -> Self {
        KinematicsConfig {
            cpu: 1,
            pin: true,
            realtime_priority: 50,
            lock_memory: true,
            wait: WaitMode::Event,
        }
    }
}

/// Simulator settings (also the safe-state deadline shared with the driver).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulatorConfig {
    /// Servo resolution, ticks per turn (MX-64: 4096).
    pub ticks_per_turn: u32,
    /// Servo speed limit, rad/s (MX-64: 78 rpm no-load at 14.8 V).
    pub joint_speed_limit_rad_s: f64,
    /// Joint targets older than this put the servos in the safe state, s.
    pub targets_deadline_s: f64,
}

impl Default for SimulatorConfig {
    fn default() -> Self {
        SimulatorConfig {
            ticks_per_turn: 4096,
            joint_speed_limit_rad_s: 78.0 * std::f64::consts::TAU / 60.0,
            targets_deadline_s: 0.2,
        }
    }
}

/// One servo on the Dynamixel bus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoConfig {
    /// Dynamixel id.
    pub id: u8,
    /// `"yaw <i>"`, `"pitch <i>"` or `"wheel <i>"` (1-based joint / axle index).
    pub role: String,
    /// +1 or −1: servo direction relative to the crate's joint convention.
    #[serde(default = "one")]
    pub sign: f64,
    /// Joint angle at the servo's centre position (2048), rad.
    #[serde(default)]
    pub zero_offset_rad: f64,
    /// Mechanical limits of this joint, rad (goals are clamped to them, and counted); for a
    /// wheel, the speed limit |ω| in rad/s as `max_rad`.
    #[serde(default)]
    pub min_rad: Option<f64>,
    /// See `min_rad`.
    #[serde(default)]
    pub max_rad: Option<f64>,
}

fn one() -> f64 {
    1.0
}

/// The Dynamixel servo-driver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriverConfig {
    /// Serial device (an RS-485 adapter, or the emulator's pty link).
    pub port: PathBuf,
    /// Baud rate, bit/s (up to 3 000 000 on protocol 1.0).
    pub baud: u32,
    /// Dynamixel protocol, 1 or 2.
    pub protocol: u8,
    /// A servo that has not answered for this long is marked stale, s.
    pub stale_after_s: f64,
    /// Busy-poll the port for replies (saves a kernel wake-up per cycle; costs a busy core).
    pub spin_wait: bool,
    /// The servos; empty: the default map for the robot (yaw i → id i, pitch i → id n + i,
    /// wheel i → id 2n − 2 + i for i = 2..n, i.e. ids 1..31 for the paper's robot).
    pub servos: Vec<ServoConfig>,
}

impl Default for DriverConfig {
    fn default() -> Self {
        DriverConfig {
            port: PathBuf::from("/dev/ttyUSB0"),
            baud: 1_000_000,
            protocol: 1,
            stale_after_s: 0.1,
            spin_wait: false,
            servos: vec![],
        }
    }
}

/// A configured servo, resolved and checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoSpec {
    /// Bus id.
    pub id: u8,
    /// Role.
    pub role: Role,
    /// Direction sign.
    pub sign: f64,
    /// Joint angle at the servo's centre, rad.
    pub zero_offset_rad: f64,
    /// Goal limits (rad for joints, rad/s for wheels as ±max).
    pub limits: Option<(f64, f64)>,
}

/// A servo's role on the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// Yaw joint i (0-based index).
    Yaw(usize),
    /// Pitch joint i (0-based).
    Pitch(usize),
    /// Wheel of axle i (0-based; axle 0 has no motor).
    Wheel(usize),
}

impl DriverConfig {
    /// The servo map with roles resolved, checked against a robot of `units` units: every
    /// joint and driven wheel exactly once, ids unique and below 253.
    pub fn resolved(&self, file: &Path, units: usize) -> Result<Vec<ServoSpec>, ConfigError> {
        let list: Vec<ServoConfig> = if self.servos.is_empty() {
            let n = units as u8;
            let mut v = vec![];
            for i in 1..=n {
                v.push(ServoConfig {
                    id: i,
                    role: format!("yaw {i}"),
                    sign: 1.0,
                    zero_offset_rad: 0.0,
                    min_rad: None,
                    max_rad: None,
                });
            }
            for i in 1..n {
                v.push(ServoConfig {
                    id: n + i,
                    role: format!("pitch {i}"),
                    sign: 1.0,
                    zero_offset_rad: 0.0,
                    min_rad: None,
                    max_rad: None,
                });
            }
            for i in 2..=n {
                v.push(ServoConfig {
                    id: 2 * n - 2 + i,
                    role: format!("wheel {i}"),
                    sign: 1.0,
                    zero_offset_rad: 0.0,
                    min_rad: None,
                    max_rad: None,
                });
            }
            v
        } else {
            self.servos.clone()
        };
        let mut out = vec![];
        let mut seen_ids = std::collections::HashSet::new();
        let mut seen_roles = std::collections::HashSet::new();
        for (k, s) in list.iter().enumerate() {
            let field = |f: &str| format!("driver.servos[{k}].{f}");
            let mut parts = s.role.split_whitespace();
            let (kind, idx) = (
                parts.next().unwrap_or(""),
                parts.next().and_then(|i| i.parse::<usize>().ok()),
            );
            let role = match (kind, idx) {
                ("yaw", Some(i)) if (1..=units).contains(&i) => Role::Yaw(i - 1),
                ("pitch", Some(i)) if (1..units).contains(&i) => Role::Pitch(i - 1),
                ("wheel", Some(i)) if (2..=units).contains(&i) => Role::Wheel(i - 1),
                _ => {
                    return Err(ConfigError::new(file, field("role"), format!("{:?} is invalid: expected \"yaw 1..{units}\", \"pitch 1..{}\" or \"wheel 2..{units}\"", s.role, units - 1)))
                }
            };
            if s.id >= 253 || !seen_ids.insert(s.id) {
                return Err(ConfigError::new(
                    file,
                    field("id"),
                    format!("{} is invalid: ids must be unique and below 253", s.id),
                ));
            }
            if !seen_roles.insert(role) {
                return Err(ConfigError::new(
                    file,
                    field("role"),
                    format!("{:?} appears twice", s.role),
                ));
            }
            if s.sign != 1.0 && s.sign != -1.0 {
                return Err(ConfigError::new(
                    file,
                    field("sign"),
                    format!("{} is invalid: expected 1 or -1", s.sign),
                ));
            }
            if !s.zero_offset_rad.is_finite() {
                return Err(ConfigError::new(
                    file,
                    field("zero_offset_rad"),
                    "expected a finite angle",
                ));
            }
            let limits = match (s.min_rad, s.max_rad) {
                (None, None) => None,
                (lo, Some(hi)) if matches!(role, Role::Wheel(_)) && lo.is_none() && hi > 0.0 => {
                    Some((-hi, hi))
                }
                (Some(lo), Some(hi))
                    if lo.is_finite()
                        && hi.is_finite()
                        && lo < hi
                        && !matches!(role, Role::Wheel(_)) =>
                {
                    Some((lo, hi))
                }
                _ => return Err(ConfigError::new(
                    file,
                    field("max_rad"),
                    "joints need both min_rad < max_rad; wheels only max_rad > 0 (a speed limit)",
                )),
            };
            out.push(ServoSpec {
                id: s.id,
                role,
                sign: s.sign,
                zero_offset_rad: s.zero_offset_rad,
                limits,
            });
        }
        let expected = units + (units - 1) + (units - 1);
        if out.len() != expected {
            return Err(ConfigError::new(file, "driver.servos", format!("{} servos listed; a robot of {units} units has {expected} (every joint and driven wheel once)", out.len())));
        }
        Ok(out)
    }
}

/// Logger settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggerConfig {
    /// Directory for run logs.
    pub dir: PathBuf,
    /// Flush to disk at this interval, s.
    pub sync_interval_s: f64,
}

impl Default for LoggerConfig {
    fn default() -> Self {
        LoggerConfig {
            dir: PathBuf::from("logs"),
            sync_interval_s: 1.0,
        }
    }
}

/// The whole stack's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StackConfig {
    /// Prefix of every service name and of iceoryx2's files.
    pub prefix: String,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Simulated seconds per wall-clock second (simulator runs; 1 on hardware).
    pub time_scale: f64,
    /// The scenario (route, start, scripted operator) the stack runs, if any.
    pub scenario: Option<PathBuf>,
    /// The robot (Table 2 by default).
    pub robot: RobotParams,
    /// Input process.
    pub input: InputConfig,
    /// Planner.
    pub planner: PlannerConfig,
    /// Kinematics.
    pub kinematics: KinematicsConfig,
    /// Simulator.
    pub simulator: SimulatorConfig,
    /// Logger.
    pub logger: LoggerConfig,
    /// Dynamixel servo-driver.
    pub driver: DriverConfig,
}

impl Default for StackConfig {
    fn default() -> Self {
        StackConfig {
            prefix: "pipesnake".into(),
            rate_hz: 100.0,
            time_scale: 1.0,
            scenario: None,
            robot: RobotParams::default(),
            input: InputConfig::default(),
            planner: PlannerConfig::default(),
            kinematics: KinematicsConfig::default(),
            simulator: SimulatorConfig::default(),
            logger: LoggerConfig::default(),
            driver: DriverConfig::default(),
        }
    }
}

fn positive(file: &Path, field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            file,
            field,
            format!("{v} is invalid: expected a finite value > 0"),
        ))
    }
}

impl StackConfig {
    /// Reads and validates `path`. A relative `scenario` or `logger.dir` is taken relative to the
    /// config file's directory.
    pub fn load(path: &Path) -> Result<StackConfig, ConfigError> {
        let mut c: StackConfig = read_toml(path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        if let Some(s) = &c.scenario {
            if s.is_relative() {
                c.scenario = Some(base.join(s));
            }
        }
        if c.logger.dir.is_relative() {
            c.logger.dir = base.join(&c.logger.dir);
        }
        if let Some(p) = &c.planner.state_file {
            if p.is_relative() {
                c.planner.state_file = Some(base.join(p));
            }
        }
        c.validate(path)?;
        Ok(c)
    }

    /// Checks every field; `file` is named in the error.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        validate_prefix(&self.prefix).map_err(|p| ConfigError::new(file, "prefix", p))?;
        positive(file, "rate_hz", self.rate_hz)?;
        if self.rate_hz > 10_000.0 {
            return Err(ConfigError::new(file, "rate_hz", "at most 10000 Hz"));
        }
        positive(file, "time_scale", self.time_scale)?;
        self.robot
            .validate("robot")
            .map_err(|e| ConfigError::from_control(file, &e))?;
        positive(file, "input.rate_hz", self.input.rate_hz)?;
        let g = &self.input.gamepad;
        positive(
            file,
            "input.gamepad.max_head_speed_m_s",
            g.max_head_speed_m_s,
        )?;
        positive(
            file,
            "input.gamepad.max_omega_add_rad_s",
            g.max_omega_add_rad_s,
        )?;
        if !(0.0..1.0).contains(&g.deadzone) {
            return Err(ConfigError::new(
                file,
                "input.gamepad.deadzone",
                format!("{} is invalid: expected 0 <= deadzone < 1", g.deadzone),
            ));
        }
        positive(
            file,
            "planner.transition_rate_m_s",
            self.planner.transition_rate_m_s,
        )?;
        positive(
            file,
            "planner.max_head_speed_m_s",
            self.planner.max_head_speed_m_s,
        )?;
        positive(
            file,
            "planner.operator_deadline_s",
            self.planner.operator_deadline_s,
        )?;
        positive(
            file,
            "simulator.joint_speed_limit_rad_s",
            self.simulator.joint_speed_limit_rad_s,
        )?;
        positive(
            file,
            "simulator.targets_deadline_s",
            self.simulator.targets_deadline_s,
        )?;
        if self.simulator.ticks_per_turn < 16 {
            return Err(ConfigError::new(
                file,
                "simulator.ticks_per_turn",
                "at least 16",
            ));
        }
        positive(file, "logger.sync_interval_s", self.logger.sync_interval_s)?;
        if !matches!(self.driver.protocol, 1 | 2) {
            return Err(ConfigError::new(
                file,
                "driver.protocol",
                format!("{} is invalid: expected 1 or 2", self.driver.protocol),
            ));
        }
        let max_baud = if self.driver.protocol == 1 {
            3_000_000
        } else {
            4_500_000
        };
        if self.driver.baud < 9600 || self.driver.baud > max_baud {
            return Err(ConfigError::new(
                file,
                "driver.baud",
                format!(
                    "{} is invalid: expected 9600..={max_baud}",
                    self.driver.baud
                ),
            ));
        }
        positive(file, "driver.stale_after_s", self.driver.stale_after_s)?;
        self.driver.resolved(file, self.robot.units())?;
        if !(0..=99).contains(&self.kinematics.realtime_priority) {
            return Err(ConfigError::new(
                file,
                "kinematics.realtime_priority",
                "expected 0..=99",
            ));
        }
        Ok(())
    }

    /// Control period in simulated time, s.
    pub fn dt_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Control period in wall-clock time, ns.
    pub fn wall_period_ns(&self) -> u64 {
        (1e9 / (self.rate_hz * self.time_scale)) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("pipesnake-config-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn unknown_and_bad_fields_are_named() {
        let p = write(
            "a.toml",
            "prefix = \"x\"\nrate_hz = 100\n[planner]\ntransition_rat = 1.0\n",
        );
        let e = StackConfig::load(&p).unwrap_err();
        assert_eq!(e.field, "transition_rat", "{e}");
        assert!(e.to_string().contains("a.toml"));
        let p = write("b.toml", "rate_hz = -5.0\n");
        let e = StackConfig::load(&p).unwrap_err();
        assert_eq!(e.field, "rate_hz");
        let p = write("c.toml", "[robot]\nlink_length_m = 0.0\n");
        assert_eq!(
            StackConfig::load(&p).unwrap_err().field,
            "robot.link_length_m"
        );
        let p = write("d.toml", "prefix = 3\n");
        assert!(StackConfig::load(&p)
            .unwrap_err()
            .to_string()
            .contains("line 1"));
        assert!(StackConfig::load(Path::new("/nonexistent/x.toml"))
            .unwrap_err()
            .to_string()
            .contains("cannot read"));
    }

    #[test]
    fn defaults_are_valid_and_relative_paths_resolve() {
        let p = write("e.toml", "scenario = \"scen/case1.toml\"\n");
        let c = StackConfig::load(&p).unwrap();
        assert_eq!(
            c.scenario.unwrap(),
            p.parent().unwrap().join("scen/case1.toml")
        );
    }
}
