//! The stack's configuration file (`deploy/stack.toml`): one file read by every process, so
//! that the prefix, the control rate and the robot are the same everywhere. Errors name the
//! file, the field and the problem; a process given a bad file starts nothing and exits 2.

use crate::names::validate_prefix;
pub use pipesnake_control::fit::Fit;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{Fitting, Route, TeeOutlet};
pub use pipesnake_control::shift::ShiftMethod;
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
}

/// Largest config or scenario file read, bytes: a path to something that is not a config file
/// (a device, a log) is refused instead of read until memory runs out.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// Reads `path` as UTF-8 text: a regular file of at most [`MAX_FILE_BYTES`] bytes.
pub fn read_text(path: &Path) -> Result<String, ConfigError> {
    let meta = std::fs::metadata(path)
        .map_err(|e| ConfigError::new(path, "", format!("cannot read the file: {e}")))?;
    if !meta.is_file() {
        return Err(ConfigError::new(path, "", "not a regular file"));
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(ConfigError::new(
            path,
            "",
            format!(
                "{} bytes: larger than the {MAX_FILE_BYTES} bytes a config may have",
                meta.len()
            ),
        ));
    }
    std::fs::read_to_string(path)
        .map_err(|e| ConfigError::new(path, "", format!("cannot read the file: {e}")))
}

/// Reads and parses a TOML file into `T`, mapping every failure to a [`ConfigError`].
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    parse_toml(&read_text(path)?, path)
}

/// Parses TOML `text` into `T`; `origin` names where the text came from in errors. The field is
/// the full dotted path of the value at fault (`planner.transition_rate_m_s`,
/// `driver.servos[3].role`), an unknown key's included.
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &Path,
) -> Result<T, ConfigError> {
    serde_path_to_error::deserialize(toml::Deserializer::new(text)).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.inner();
        let msg = inner.message().to_string();
        // A missing key is reported at the table that holds it: add the key (an unknown key is
        // already the last element of the path).
        let key = msg
            .split('`')
            .nth(1)
            .filter(|_| msg.starts_with("unknown field") || msg.starts_with("missing field"));
        let field = match (path.as_str(), key) {
            (".", Some(k)) | ("", Some(k)) => k.to_string(),
            (".", None) => String::new(),
            (p, Some(k)) if !p.ends_with(k) => format!("{p}.{k}"),
            (p, _) => p.to_string(),
        };
        let position = inner
            .span()
            .map(|s| {
                let line = text[..s.start.min(text.len())].matches('\n').count() + 1;
                format!(" (line {line})")
            })
            .unwrap_or_default();
        ConfigError::new(origin, field, format!("{msg}{position}"))
    })
}

/// A field's problem before the file is known; [`FieldError::in_file`] makes it a [`ConfigError`].
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    /// The field (full dotted path).
    pub field: String,
    /// What is wrong.
    pub problem: String,
}

impl FieldError {
    /// `field` is wrong: `problem`.
    pub fn new(field: impl Into<String>, problem: impl Into<String>) -> Self {
        FieldError {
            field: field.into(),
            problem: problem.into(),
        }
    }

    /// The error in `file`.
    pub fn in_file(self, file: &Path) -> ConfigError {
        ConfigError {
            file: file.to_path_buf(),
            field: self.field,
            problem: self.problem,
        }
    }
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.field.is_empty() {
            f.write_str(&self.problem)
        } else {
            write!(f, "field `{}`: {}", self.field, self.problem)
        }
    }
}

impl std::error::Error for FieldError {}

impl From<pipesnake_control::Error> for FieldError {
    fn from(e: pipesnake_control::Error) -> Self {
        match e {
            pipesnake_control::Error::InvalidParameter {
                field,
                value,
                expected,
            } => FieldError::new(field, format!("{value} is invalid: expected {expected}")),
            other => FieldError::new("", other.to_string()),
        }
    }
}

/// `at.name`, or `name` at the top level.
pub fn join(at: &str, name: &str) -> String {
    if at.is_empty() {
        name.to_string()
    } else {
        format!("{at}.{name}")
    }
}

/// Checks that `v` (the field `at.name`) is finite and in `lo..=hi` (`lo` excluded when
/// `lo_open`), with the range in the message.
pub fn in_range(
    at: &str,
    name: &str,
    v: f64,
    lo: f64,
    lo_open: bool,
    hi: f64,
) -> Result<(), FieldError> {
    let ok = v.is_finite() && (if lo_open { v > lo } else { v >= lo }) && v <= hi;
    if ok {
        Ok(())
    } else {
        let open = if lo_open { "(" } else { "[" };
        Err(FieldError::new(
            join(at, name),
            format!("{v} is invalid: expected a value in {open}{lo}, {hi}]"),
        ))
    }
}

/// How the kinematics process waits for plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum WaitMode {
    /// Block on the plan's event service (default).
    #[default]
    Event,
    /// Spin-then-wait: poll the subscriber on the hot core for three quarters of a period, then
    /// block on the event (a late plan costs latency, never a lost plan).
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
    /// Button whose press switches the position loop on or off (from what
    /// `[planner.position_loop] enabled` says, until the first press).
    pub loop_button: String,
    /// Button that selects the next fitting of `[[input.route_menu]]` (a live route).
    pub route_next_button: String,
    /// Button that selects the fitting before.
    pub route_previous_button: String,
    /// Button that confirms the selected fitting as the route's next.
    pub route_confirm_button: String,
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
            loop_button: "North".into(),
            route_next_button: "DPadRight".into(),
            route_previous_button: "DPadLeft".into(),
            route_confirm_button: "DPadUp".into(),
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
    /// The pre-designed fittings the operator cycles through to choose a live route's next
    /// (`[[input.route_menu]]`, the route's own fitting tables).
    pub route_menu: Vec<Fitting>,
}

/// The menu of fittings a gamepad offers by default: VU 200 straights, the VUDL200 elbow (its
/// centreline radius is not published: 150 mm, as the scenarios) up, down, left and right, and
/// the VUDT200 tee's run and branch.
pub fn default_route_menu() -> Vec<Fitting> {
    use std::f64::consts::{FRAC_PI_2, PI};
    let elbow = |direction_rad: f64| Fitting::Elbow {
        angle_rad: FRAC_PI_2,
        radius_m: 0.15,
        direction_rad,
    };
    let tee = |outlet| Fitting::Tee {
        outlet,
        sweep_radius_m: 0.2,
        branch_angle_rad: FRAC_PI_2,
        direction_rad: 0.0,
        run_length_m: 0.3,
    };
    vec![
        Fitting::Straight { length_m: 0.5 },
        Fitting::Straight { length_m: 1.0 },
        Fitting::Straight { length_m: 2.0 },
        elbow(0.0),
        elbow(PI),
        elbow(FRAC_PI_2),
        elbow(-FRAC_PI_2),
        tee(TeeOutlet::Run),
        tee(TeeOutlet::Branch),
    ]
}

impl Default for InputConfig {
    fn default() -> Self {
        InputConfig {
            source: InputSource::Gamepad,
            rate_hz: 50.0,
            gamepad: GamepadConfig::default(),
            route_menu: default_route_menu(),
        }
    }
}

impl InputConfig {
    /// Checks the section `at`.
    pub fn validate(&self, at: &str) -> Result<(), FieldError> {
        in_range(at, "rate_hz", self.rate_hz, 1.0, false, 10_000.0)?;
        if self.route_menu.is_empty() {
            return Err(FieldError::new(
                join(at, "route_menu"),
                "at least one fitting to choose from",
            ));
        }
        // The sizes a pipe could have (the planner judges each choice against the real one).
        let route = Route {
            inner_diameter_m: 1e-3,
            roll_rad: 0.0,
            curve_mode: Default::default(),
            press_margin_m: 0.0,
            heading_rad: 0.0,
            fittings: self.route_menu.clone(),
        };
        route.validate().map_err(|e| {
            let text = e
                .to_string()
                .replace("route.fittings", &join(at, "route_menu"));
            FieldError::new(join(at, "route_menu"), text)
        })?;
        self.gamepad.validate(&join(at, "gamepad"))
    }
}

impl GamepadConfig {
    /// Checks the section `at` (the names themselves are checked by the input process, which
    /// knows gilrs's names).
    pub fn validate(&self, at: &str) -> Result<(), FieldError> {
        in_range(
            at,
            "max_head_speed_m_s",
            self.max_head_speed_m_s,
            0.0,
            true,
            10.0,
        )?;
        in_range(
            at,
            "max_omega_add_rad_s",
            self.max_omega_add_rad_s,
            0.0,
            true,
            100.0,
        )?;
        if !(0.0..1.0).contains(&self.deadzone) {
            return Err(FieldError::new(
                join(at, "deadzone"),
                format!("{} is invalid: expected 0 <= deadzone < 1", self.deadzone),
            ));
        }
        Ok(())
    }
}

/// Planner settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// |k| of eq. (2), m/s.
    pub transition_rate_m_s: f64,
    /// How fast a changing module's fold Ψ may turn, rad/s; none: eq. (2)'s rate alone, under
    /// which Ψ = acos(L/4l) (eq. 5) jumps 0.034 rad in the first 0.2 mm of a contraction (and the
    /// last of an extension) and the middle pitch joint, −2Ψ, is commanded 6.7 rad/s for a tick
    /// (82 % of an MX-64's no-load speed). With a limit the length changes by at most
    /// 4l·(cos Ψ − cos(Ψ ± ω_f·dt)) a tick there.
    pub fold_rate_limit_rad_s: Option<f64>,
    /// The head speed is limited to this, m/s.
    pub max_head_speed_m_s: f64,
    /// An operator command (or servo state) older than this counts as absent, s of simulated time.
    pub operator_deadline_s: f64,
    /// Where the planner saves its state every tick so that a restart resumes where it was;
    /// none: a restart starts the scenario over.
    pub state_file: Option<PathBuf>,
    /// The position loop (`[planner.position_loop]`): the robot estimates its own lag behind
    /// the plan and supplies ω_add (`pipesnake_control::position`).
    pub position_loop: PositionLoopConfig,
    /// How the body is moved: `"module-wise"`, the paper's control, or `"link-wise"`, the shift
    /// control of its refs. [22, 29] (`pipesnake_control::shift`), kept for the comparison of the
    /// paper's Fig. 4: in a vertical pipe it slips down. Link-wise has no modes to schedule, so
    /// the route's fittings are never judged passed and a run ends on its time limit.
    pub shift: ShiftMethod,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            transition_rate_m_s: 0.02,
            fold_rate_limit_rad_s: None,
            max_head_speed_m_s: 0.1,
            operator_deadline_s: 0.25,
            state_file: None,
            position_loop: PositionLoopConfig::default(),
            shift: ShiftMethod::ModuleWise,
        }
    }
}

/// The position loop's settings (`pipesnake_control::position`). Off by default: the paper's
/// feed-forward control, the operator's ω_add alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PositionLoopConfig {
    /// Run the loop: its ω_add is added to the operator's.
    pub enabled: bool,
    /// k_p, 1/s: wheel-rim speed added per metre of lag.
    pub proportional_per_s: f64,
    /// k_i, 1/s²: rim speed added per metre-second of lag.
    pub integral_per_s2: f64,
    /// |ω_add| the loop supplies at most, rad/s.
    pub max_omega_add_rad_s: f64,
    /// A lag beyond this holds s_h until the body catches up, m.
    pub hold_lag_m: f64,
    /// A held s_h moves again below this lag, m.
    pub resume_lag_m: f64,
}

impl Default for PositionLoopConfig {
    fn default() -> Self {
        PositionLoopConfig {
            enabled: false,
            proportional_per_s: 0.5,
            integral_per_s2: 0.1,
            max_omega_add_rad_s: 1.0,
            hold_lag_m: 0.03,
            resume_lag_m: 0.01,
        }
    }
}

impl PositionLoopConfig {
    /// Checks the section `at`.
    pub fn validate(&self, at: &str) -> Result<(), FieldError> {
        in_range(
            at,
            "proportional_per_s",
            self.proportional_per_s,
            0.0,
            false,
            100.0,
        )?;
        in_range(
            at,
            "integral_per_s2",
            self.integral_per_s2,
            0.0,
            false,
            100.0,
        )?;
        in_range(
            at,
            "max_omega_add_rad_s",
            self.max_omega_add_rad_s,
            0.0,
            false,
            100.0,
        )?;
        in_range(at, "hold_lag_m", self.hold_lag_m, 0.0, true, 1.0)?;
        in_range(at, "resume_lag_m", self.resume_lag_m, 0.0, false, 1.0)?;
        if self.resume_lag_m >= self.hold_lag_m {
            return Err(FieldError::new(
                join(at, "resume_lag_m"),
                format!(
                    "{} is invalid: it must be below hold_lag_m ({}), or a held plan never moves again",
                    self.resume_lag_m, self.hold_lag_m
                ),
            ));
        }
        Ok(())
    }
}

impl PlannerConfig {
    /// The scheduler's parameters for `robot` on `designed` with these settings, ticking every
    /// `dt_s`.
    pub fn scheduler(
        &self,
        robot: &RobotParams,
        designed: &pipesnake_control::route::DesignedRoute,
        dt_s: f64,
    ) -> pipesnake_control::scheduler::SchedulerParams {
        let mut p = pipesnake_control::scheduler::SchedulerParams::for_route(
            robot,
            designed,
            self.transition_rate_m_s,
            dt_s,
        );
        if let Some(rate) = self.fold_rate_limit_rad_s {
            p.fold_rate_limit_rad_s = rate;
        }
        p
    }

    /// Checks the section `at`.
    pub fn validate(&self, at: &str) -> Result<(), FieldError> {
        in_range(
            at,
            "transition_rate_m_s",
            self.transition_rate_m_s,
            0.0,
            true,
            1.0,
        )?;
        if let Some(rate) = self.fold_rate_limit_rad_s {
            in_range(at, "fold_rate_limit_rad_s", rate, 0.0, true, 100.0)?;
        }
        in_range(
            at,
            "max_head_speed_m_s",
            self.max_head_speed_m_s,
            0.0,
            true,
            1.0,
        )?;
        in_range(
            at,
            "operator_deadline_s",
            self.operator_deadline_s,
            0.0,
            true,
            10.0,
        )?;
        if self.shift == ShiftMethod::LinkWise && self.position_loop.enabled {
            return Err(FieldError::new(
                join(at, "shift"),
                "\"link-wise\" with [planner.position_loop] enabled: the loop estimates the body \
                 against the module-wise plan; switch one of them off",
            ));
        }
        self.position_loop.validate(&join(at, "position_loop"))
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
    /// Which fit turns plans into joint angles: `"paper"` (eqs. 3a–3d, the default) or
    /// `"on-curve"` (wheel axles on the contact line; see the README for where it holds).
    pub fit: Fit,
}

impl Default for KinematicsConfig {
    fn default() -> Self {
        KinematicsConfig {
            cpu: 1,
            pin: true,
            realtime_priority: 50,
            lock_memory: true,
            wait: WaitMode::Event,
            fit: Fit::Paper,
        }
    }
}

impl KinematicsConfig {
    /// Checks the section `at`.
    pub fn validate(&self, at: &str) -> Result<(), FieldError> {
        if !(0..=99).contains(&self.realtime_priority) {
            return Err(FieldError::new(
                join(at, "realtime_priority"),
                format!("{} is invalid: expected 0..=99", self.realtime_priority),
            ));
        }
        if self.cpu >= 1024 {
            return Err(FieldError::new(
                join(at, "cpu"),
                format!("{} is invalid: expected a CPU number below 1024", self.cpu),
            ));
        }
        Ok(())
    }
}

/// The servo contract's settings, the same for every backend (kinematic simulator, Dynamixel
/// driver, physics plant): when the safe state comes in and how fast joints may move.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServoContractConfig {
    /// Joint targets older than this put the servos in the safe state (joints held with torque
    /// on, wheels stopped), s of simulated time.
    pub targets_deadline_s: f64,
    /// Joint goals move toward their targets no faster than this, rad/s (MX-64: 78 rpm
    /// no-load at 14.8 V ≈ 8.17 rad/s); nothing jumps when torque comes on or targets resume.
    pub joint_speed_limit_rad_s: f64,
}

impl Default for ServoContractConfig {
    fn default() -> Self {
        ServoContractConfig {
            targets_deadline_s: 0.2,
            joint_speed_limit_rad_s: 78.0 * std::f64::consts::TAU / 60.0,
        }
    }
}

impl ServoContractConfig {
    /// Checks the section `at`.
    pub fn validate(&self, at: &str) -> Result<(), FieldError> {
        in_range(
            at,
            "targets_deadline_s",
            self.targets_deadline_s,
            0.0,
            true,
            10.0,
        )?;
        in_range(
            at,
            "joint_speed_limit_rad_s",
            self.joint_speed_limit_rad_s,
            0.0,
            true,
            100.0,
        )
    }
}

/// Which yaw servos run their integral term (the physics plant's `[physics]
/// yaw_integral_gain_nm_per_rad_s`, the driver's `[driver] yaw_i_gain`), by the joint targets'
/// `braced_yaw` bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum YawIntegralJoints {
    /// Only the yaw joints of braced modules (the default): it holds a braced zigzag across
    /// the pipe, and a module that follows the curve or changes length keeps its give, so the
    /// braced chain is not made stiff against torsion through it (README, "The braced body
    /// twists round the pipe").
    #[default]
    Braced,
    /// Every yaw joint, whatever its module does.
    All,
}

/// Which plant the simulator process runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PlantModel {
    /// The kinematic plant: ideal servos, the body placed on the curve (no forces).
    #[default]
    Kinematic,
    /// The physics plant: MuJoCo, with gravity, contact, friction and servo torque limits
    /// (`[physics]`).
    Physics,
}

/// Simulator settings (both plants).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulatorConfig {
    /// The plant: `kinematic` (default) or `physics`.
    pub model: PlantModel,
    /// Servo resolution, ticks per turn (MX-64: 4096).
    pub ticks_per_turn: u32,
    /// A run whose worst wheel goes further than this beyond the wall, m, has failed (`pipesnake
    /// run`). 50 mm by default: a body that left its pipe (a stale plan resumed: 546 mm) fails;
    /// the paper fit's own overhang (its chord, √(R′² + l²) − R′ = 17.4 mm in case 1's elbow,
    /// 20–33 mm as the kinematic simulator measures it with its lag) stays below.
    pub max_penetration_m: f64,
    /// A run whose robot ends further than this behind its plan, m (the plant's head arc
    /// against the plan's at the same tick), has failed: the plan reached the end, the robot
    /// did not (it slipped or stalled). The kinematic plant moves in lockstep with the plan;
    /// the physics plant pushes back.
    pub max_head_lag_m: f64,
    /// A physics run whose plant did not step in more than this fraction of its ticks (its
    /// steps came more than a period late: a time scale the host cannot give it) has failed
    /// (`pipesnake run`): the wheels rolled less than they were driven and the joints were sent
    /// targets the body had no time to follow. 0.01 by default: in real time on a 2-core VM a
    /// tick or two is lost now and then (20 and 27 of case 1's 10 700 measured, the planner waits
    /// them out as servos behind the plan); at twice real time 12 %.
    pub max_lost_fraction: f64,
    /// Belt slip of each active wheel, 0..0.9: the wheel turns at (1 − slip) of its motor's
    /// speed, and the body advances by that (the paper's timing belts slipped in the vertical
    /// pipe); the servos read their motors. 0 by default: the body moves with the plan. The
    /// kinematic plant's; the physics plant's is `[physics] belt_slip`.
    pub belt_slip: f64,
    /// Where the plant saves the plan it last placed the body with, every tick, so that a
    /// restarted simulator puts the body back where it was; none: a restart mid-run places it
    /// at the stack's newest plan (ahead by what the planner advanced before it held).
    pub state_file: Option<PathBuf>,
}

impl Default for SimulatorConfig {
    fn default() -> Self {
        SimulatorConfig {
            model: PlantModel::Kinematic,
            ticks_per_turn: 4096,
            max_penetration_m: 0.05,
            max_head_lag_m: 0.05,
            max_lost_fraction: 0.01,
            belt_slip: 0.0,
            state_file: None,
        }
    }
}

impl SimulatorConfig {
    /// Checks the section `at`.
    pub fn validate(&self, at: &str) -> Result<(), FieldError> {
        if !(16..=1 << 20).contains(&self.ticks_per_turn) {
            return Err(FieldError::new(
                join(at, "ticks_per_turn"),
                format!("{} is invalid: expected 16..=1048576", self.ticks_per_turn),
            ));
        }
        in_range(
            at,
            "max_penetration_m",
            self.max_penetration_m,
            0.0,
            true,
            1.0,
        )?;
        in_range(at, "max_head_lag_m", self.max_head_lag_m, 0.0, true, 100.0)?;
        in_range(
            at,
            "max_lost_fraction",
            self.max_lost_fraction,
            0.0,
            false,
            1.0,
        )?;
        in_range(at, "belt_slip", self.belt_slip, 0.0, false, 0.9)?;
        Ok(())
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
    /// Mechanical limits of this joint, rad (goals are clamped to them, and counted). Joints
    /// only: both or neither.
    #[serde(default)]
    pub min_rad: Option<f64>,
    /// See `min_rad`.
    #[serde(default)]
    pub max_rad: Option<f64>,
    /// Speed limit |ω| of this wheel, rad/s (goals are clamped to ±it, and counted). Wheels only.
    #[serde(default)]
    pub max_speed_rad_s: Option<f64>,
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
    /// The I gain written into every yaw servo at start-up, as the register holds it (protocol
    /// 1.0: "I Gain", address 27, 0–254, Ki = I · 1000 / 2048; protocol 2.0: "Position I Gain",
    /// address 82, 0–16383). Unset (the default): nothing is written, each keeps its own (the
    /// factory's is 0, the physics plant's default). On protocol 1.0, [`YAW_I_GAIN_V1`] = 41
    /// is the counterpart of the plant's `[physics] yaw_integral_gain_nm_per_rad_s = 300`:
    /// Ki = 20 against the factory Kp = P / 8 = 4, the same Ki/Kp of 5 s⁻¹ as 300 N·m/(rad·s)
    /// on 60 N·m/rad; on protocol 2.0 the e-manual gives that gain no time base to convert by
    /// (set it from a bench test of a yaw joint loaded sideways). README, "The braced body
    /// twists round the pipe", for what it does and what it costs.
    pub yaw_i_gain: Option<u16>,
    /// Which yaw servos get that I gain: `"braced"` (the default: start-up writes 0 into every
    /// yaw servo, and each cycle the gain into those the joint targets' `braced_yaw` bits name
    /// and 0 into the rest, one sync write when the set changes) or `"all"` (the gain into
    /// every yaw servo at start-up, nothing after).
    pub yaw_i_gain_joints: YawIntegralJoints,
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
            yaw_i_gain: None,
            yaw_i_gain_joints: YawIntegralJoints::Braced,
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
    /// Goal limits.
    pub limits: Option<Limits>,
}

/// A servo's goal limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Limits {
    /// A joint's angle range, rad.
    Angle {
        /// Lower limit, rad.
        min_rad: f64,
        /// Upper limit, rad.
        max_rad: f64,
    },
    /// A wheel's speed limit |ω|, rad/s.
    Speed {
        /// The limit, rad/s.
        max_speed_rad_s: f64,
    },
}

impl Limits {
    /// The goal range: (lo, hi) in rad for joints, rad/s for wheels.
    pub fn range(&self) -> (f64, f64) {
        match *self {
            Limits::Angle { min_rad, max_rad } => (min_rad, max_rad),
            Limits::Speed { max_speed_rad_s } => (-max_speed_rad_s, max_speed_rad_s),
        }
    }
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

impl Role {
    /// True for a wheel.
    pub fn is_wheel(self) -> bool {
        matches!(self, Role::Wheel(_))
    }
}

impl fmt::Display for Role {
    /// The name users see: `yaw 3`, `pitch 1`, `wheel 7` (1-based, as in the config).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Role::Yaw(i) => write!(f, "yaw {}", i + 1),
            Role::Pitch(i) => write!(f, "pitch {}", i + 1),
            Role::Wheel(i) => write!(f, "wheel {}", i + 1),
        }
    }
}

/// The default servo map for a robot of `units` units (see [`DriverConfig::servos`]).
pub fn default_servo_map(units: usize) -> Vec<ServoConfig> {
    let n = units as u8;
    let servo = |id: u8, role: String| ServoConfig {
        id,
        role,
        sign: 1.0,
        zero_offset_rad: 0.0,
        min_rad: None,
        max_rad: None,
        max_speed_rad_s: None,
    };
    let mut v: Vec<ServoConfig> = (1..=n).map(|i| servo(i, format!("yaw {i}"))).collect();
    v.extend((1..n).map(|i| servo(n + i, format!("pitch {i}"))));
    v.extend((2..=n).map(|i| servo(2 * n - 2 + i, format!("wheel {i}"))));
    v
}

/// The protocol 1.0 I gain of the physics plant's yaw servos with their integral term on
/// (`[driver] yaw_i_gain`, see there).
pub const YAW_I_GAIN_V1: u16 = 41;

impl DriverConfig {
    /// Checks the section `at` against a robot of `units` units and resolves the servo map.
    pub fn validate(&self, at: &str, units: usize) -> Result<Vec<ServoSpec>, FieldError> {
        if !matches!(self.protocol, 1 | 2) {
            return Err(FieldError::new(
                join(at, "protocol"),
                format!("{} is invalid: expected 1 or 2", self.protocol),
            ));
        }
        let max_baud = if self.protocol == 1 {
            3_000_000
        } else {
            4_500_000
        };
        if self.baud < 9600 || self.baud > max_baud {
            return Err(FieldError::new(
                join(at, "baud"),
                format!("{} is invalid: expected 9600..={max_baud}", self.baud),
            ));
        }
        in_range(at, "stale_after_s", self.stale_after_s, 0.0, true, 10.0)?;
        let max_gain = if self.protocol == 1 { 254 } else { 16_383 };
        if let Some(g) = self.yaw_i_gain.filter(|g| *g > max_gain) {
            return Err(FieldError::new(
                join(at, "yaw_i_gain"),
                format!(
                    "{g} is invalid: the register holds 0..={max_gain} on protocol {}",
                    self.protocol
                ),
            ));
        }
        self.resolved(at, units)
    }

    /// The servo map with roles resolved, checked against a robot of `units` units: every
    /// joint and driven wheel exactly once, ids unique and below 253.
    pub fn resolved(&self, at: &str, units: usize) -> Result<Vec<ServoSpec>, FieldError> {
        let list = if self.servos.is_empty() {
            default_servo_map(units)
        } else {
            self.servos.clone()
        };
        let mut out = vec![];
        let mut seen_ids = std::collections::HashSet::new();
        let mut seen_roles = std::collections::HashSet::new();
        for (k, s) in list.iter().enumerate() {
            let field = |f: &str| join(at, &format!("servos[{k}].{f}"));
            let mut parts = s.role.split_whitespace();
            let (kind, idx) = (
                parts.next().unwrap_or(""),
                parts.next().and_then(|i| i.parse::<usize>().ok()),
            );
            let role = match (kind, idx, parts.next()) {
                ("yaw", Some(i), None) if (1..=units).contains(&i) => Role::Yaw(i - 1),
                ("pitch", Some(i), None) if (1..units).contains(&i) => Role::Pitch(i - 1),
                ("wheel", Some(i), None) if (2..=units).contains(&i) => Role::Wheel(i - 1),
                _ => {
                    return Err(FieldError::new(field("role"), format!("{:?} is invalid: expected \"yaw 1..{units}\", \"pitch 1..{}\" or \"wheel 2..{units}\"", s.role, units - 1)))
                }
            };
            if s.id >= 253 || !seen_ids.insert(s.id) {
                return Err(FieldError::new(
                    field("id"),
                    format!("{} is invalid: ids must be unique and below 253", s.id),
                ));
            }
            if !seen_roles.insert(role) {
                return Err(FieldError::new(
                    field("role"),
                    format!("{:?} appears twice", s.role),
                ));
            }
            if s.sign != 1.0 && s.sign != -1.0 {
                return Err(FieldError::new(
                    field("sign"),
                    format!("{} is invalid: expected 1 or -1", s.sign),
                ));
            }
            if !(s.zero_offset_rad.is_finite() && s.zero_offset_rad.abs() <= std::f64::consts::PI) {
                return Err(FieldError::new(
                    field("zero_offset_rad"),
                    format!(
                        "{} is invalid: expected an angle in [-π, π]",
                        s.zero_offset_rad
                    ),
                ));
            }
            let limits = match (role.is_wheel(), s.min_rad, s.max_rad, s.max_speed_rad_s) {
                (_, None, None, None) => None,
                (true, None, None, Some(w)) if w.is_finite() && w > 0.0 => {
                    Some(Limits::Speed { max_speed_rad_s: w })
                }
                (true, _, _, _) => {
                    return Err(FieldError::new(
                        field(if s.max_speed_rad_s.is_some() { "max_speed_rad_s" } else { "max_rad" }),
                        "a wheel takes only max_speed_rad_s, a finite speed > 0 (min_rad/max_rad are joint angles)",
                    ))
                }
                (false, Some(lo), Some(hi), None) if lo.is_finite() && hi.is_finite() && lo < hi => {
                    Some(Limits::Angle { min_rad: lo, max_rad: hi })
                }
                (false, _, _, Some(_)) => {
                    return Err(FieldError::new(
                        field("max_speed_rad_s"),
                        "a joint takes min_rad and max_rad (max_speed_rad_s is for wheels)",
                    ))
                }
                (false, _, _, None) => {
                    return Err(FieldError::new(
                        field(if s.min_rad.is_none() { "min_rad" } else { "max_rad" }),
                        "a joint needs both min_rad < max_rad, finite",
                    ))
                }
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
            return Err(FieldError::new(join(at, "servos"), format!("{} servos listed; a robot of {units} units has {expected} (every joint and driven wheel once)", out.len())));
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
    /// After a write failed (a full disk), the logger starts a new file only once the log's
    /// file system has this many bytes free again, B (checked every second).
    pub resume_free_bytes: u64,
}

impl Default for LoggerConfig {
    fn default() -> Self {
        LoggerConfig {
            dir: PathBuf::from("logs"),
            sync_interval_s: 1.0,
            resume_free_bytes: 16 << 20,
        }
    }
}

impl LoggerConfig {
    /// Checks the section `at`.
    pub fn validate(&self, at: &str) -> Result<(), FieldError> {
        in_range(
            at,
            "sync_interval_s",
            self.sync_interval_s,
            0.0,
            true,
            3600.0,
        )?;
        if self.resume_free_bytes < 1 << 20 {
            return Err(FieldError::new(
                join(at, "resume_free_bytes"),
                format!(
                    "{} is invalid: at least 1048576 (1 MiB), or a logger that resumes writes the disk full again at once",
                    self.resume_free_bytes
                ),
            ));
        }
        Ok(())
    }
}

/// The physics plant (MuJoCo): what the paper does not publish, as parameters. Lengths in m,
/// masses in kg, torques in N·m; the robot's own numbers (Table 2) are `[robot]`'s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// What the robot is in: `"pipe"` (the scenario's route, gravity on: the default) or
    /// `"bench"` (no wall and no gravity: the servos alone, as on a bench rig that carries the
    /// robot's weight; the servo contract's conformance suite runs the plant so).
    pub scene: Scene,
    /// Integration step, s (MuJoCo `timestep`); the control period is a whole number of them.
    /// 2 ms, MuJoCo's own default (1 ms until 2026-12-21: the plant's tests give the same
    /// verdicts and figures within their scatter at both, and 2 ms steps twice as fast).
    pub timestep_s: f64,
    /// Sliding friction μ of urethane on PVC (no published value: sweep 0.6–1.0): the wheels'.
    pub friction: f64,
    /// Sliding friction of a link (the servo housings and frames) on PVC, where a link rubs the
    /// wall. No published value either: hard plastic or aluminium on PVC is commonly put at
    /// 0.3–0.5, hence 0.4 (until 2026-12-21 the links had the wheels' urethane μ, which held the
    /// rolled cases back where links rub: the README's μ sweep; set it to `friction` for that).
    pub link_friction: f64,
    /// Belt slip of each active wheel: the wheel turns at (1 − slip) of its motor's speed.
    pub belt_slip: f64,
    /// Width of each wheel, m.
    pub wheel_width_m: f64,
    /// Mass of each wheel (two per axle), kg; the links share the rest of `robot.mass_kg`.
    pub wheel_mass_kg: f64,
    /// Cross-section of a link box (along e_p, along e_y), m; it must clear the wall with the
    /// wheels touching it.
    pub link_width_m: f64,
    /// Height of a link box along e_y, m.
    pub link_height_m: f64,
    /// Position-servo stiffness of every joint, N·m/rad (the MX-64's P gain).
    pub joint_stiffness_nm_per_rad: f64,
    /// Joint damping, N·m·s/rad.
    pub joint_damping_nm_s_per_rad: f64,
    /// Reflected rotor inertia of a joint servo, kg·m²: 0.004, the same MX-64 rotor (about
    /// 1e-7 kg·m²) through the same 200:1 gear as a wheel's. With that, 60 N·m/rad and the
    /// motor's back-EMF (1 N·m·s/rad: 7.3 N·m stall over 8.2 rad/s no-load) a servo alone is
    /// damped at ζ = c / (2√(K·J)) = 1.02. (Until 2026-12-21 it was 0.01, a first guess: ζ 0.65,
    /// and a servo driven to its limit overshot it by 3.6 mrad.)
    pub joint_armature_kg_m2: f64,
    /// Reflected rotor inertia on an active wheel (its servo's rotor through the 200:1 gear and
    /// the belt), kg·m²: 0.004, an MX-64's rotor of about 1e-7 kg·m² times 200². The passive
    /// wheels have only their own. (Until 2026-12-21 it was 1e-4, almost none: an unloaded or
    /// stiffly braked wheel servo then chattered, clamped at its torque, by tens of rad/s.)
    pub wheel_armature_kg_m2: f64,
    /// Velocity gain of a wheel servo, N·m·s/rad. Compliant (3): wheels on opposite walls whose
    /// speeds disagree a little give way instead of fighting at full torque (at 100, case 1's
    /// wheels fought, lost the wall and the robot slid back out of the elbow). A velocity servo
    /// at speed 0 does not hold a load, though: braced in a vertical pipe on wheels commanded
    /// to 0 the robot creeps down about 3.3 mm/s (at 100: 1.3 mm in 10 s).
    pub wheel_gain_nm_s_per_rad: f64,
    /// Integral gain of a wheel servo, N·m per rad of accumulated speed error (the I of the
    /// MX-64's PI velocity loop): a wheel commanded to stand still then holds its angle under
    /// load, so a braced robot does not creep. 0 turns the I term off.
    pub wheel_integral_gain_nm_per_rad: f64,
    /// Largest torque of that integral term, N·m (anti-windup: it stops accumulating there). The
    /// velocity term gets the rest of `robot.wheel_torque_nm`, so the wheel's total stays within
    /// it; small, so that wheels on opposite walls whose speeds disagree still give way.
    pub wheel_integral_limit_nm: f64,
    /// Integral gain of a yaw joint servo, N·m per rad·s of accumulated angle error (the I of
    /// the MX-64's PID position loop, which ships at 0): a yaw servo then holds its goal under a
    /// steady sideways load instead of giving way by load / stiffness. 0 (the default, as the
    /// servos ship) turns it off; 300 within 5 N·m keeps a climbing body from twisting round
    /// the pipe, and has its own failure (README, "The braced body twists round the pipe").
    pub yaw_integral_gain_nm_per_rad_s: f64,
    /// Largest torque of that integral term, N·m (anti-windup); the P and I terms together
    /// stay within `robot.joint_torque_nm` whatever this is (the I term gets what the P term
    /// leaves).
    pub yaw_integral_limit_nm: f64,
    /// Which yaw servos have that integral term: `"braced"` (the default: those of braced
    /// modules, as the joint targets' `braced_yaw` bits name them, each one's term 0 while its
    /// module does anything else) or `"all"`.
    pub yaw_integral_joints: YawIntegralJoints,
    /// Boxes around the pipe's circumference in its wall model.
    pub wall_boxes: u32,
    /// Largest bend of one wall ring in a curved fitting, rad.
    pub wall_ring_angle_rad: f64,
    /// Thickness of the wall model, m.
    pub wall_thickness_m: f64,
    /// Gravity is ramped up over this time at the start, s (a robot dropped into its zigzag at
    /// full gravity holds less than one braced first).
    pub gravity_ramp_s: f64,
    /// MuJoCo's `noslip_iterations`: without them friction creeps at any joint torque.
    pub noslip_iterations: u32,
    /// Time constant of the contacts (MuJoCo `solref`, critically damped), s: the softer, the
    /// deeper a wheel sinks into the wall under load (at 0.02 s, MuJoCo's default, a lone
    /// 0.8 kg ball pressed with 100 N sinks 9 mm); at least two timesteps.
    pub contact_time_constant_s: f64,
    /// How much smaller a fitting's bore (elbow, tee) is than the pipe's, in radius, m (the
    /// hardware notes: "a few mm smaller"; negative: wider). A wheel rolling out of the pipe
    /// into the fitting meets a step of this height.
    pub fitting_bore_step_m: f64,
    /// Length of the gap at each joint of pipe and fitting (between the pipe's end and the
    /// socket's shoulder), m: a groove in the wall, `fitting_gap_depth_m` deep, where the
    /// paper's case 4 caught a wheel. 0: no gap.
    pub fitting_gap_m: f64,
    /// How far the gap's floor lies outside the pipe's bore, m (the socket takes the pipe's
    /// outside, so about the pipe's wall, 6.5 mm for VU 200).
    pub fitting_gap_depth_m: f64,
}

/// What the physics plant's robot is in ([`PhysicsConfig::scene`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scene {
    /// The scenario's pipe, under gravity.
    #[default]
    Pipe,
    /// No wall and no gravity: the servos alone.
    Bench,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            scene: Scene::Pipe,
            timestep_s: 0.002,
            friction: 0.8,
            link_friction: 0.4,
            belt_slip: 0.0,
            wheel_width_m: 0.015,
            wheel_mass_kg: 0.05,
            link_width_m: 0.03,
            link_height_m: 0.05,
            joint_stiffness_nm_per_rad: 60.0,
            joint_damping_nm_s_per_rad: 1.0,
            joint_armature_kg_m2: 0.004,
            wheel_armature_kg_m2: 0.004,
            wheel_gain_nm_s_per_rad: 3.0,
            wheel_integral_gain_nm_per_rad: 20.0,
            wheel_integral_limit_nm: 1.0,
            yaw_integral_gain_nm_per_rad_s: 0.0,
            yaw_integral_limit_nm: 5.0,
            yaw_integral_joints: YawIntegralJoints::Braced,
            wall_boxes: 24,
            wall_ring_angle_rad: 5f64.to_radians(),
            wall_thickness_m: 0.03,
            gravity_ramp_s: 1.0,
            noslip_iterations: 10,
            contact_time_constant_s: 0.02,
            fitting_bore_step_m: 0.0,
            fitting_gap_m: 0.0,
            fitting_gap_depth_m: 0.0065,
        }
    }
}

impl PhysicsConfig {
    /// Where the plant's wheels have their outer rim edges, m from the mid-plane: at
    /// `robot.wheel_rim_offset_m`, or, where that would put a wheel inside its link (the
    /// control's default 0 treats the wheels as discs in the mid-plane), beside the link box: at
    /// half the link's width plus a wheel's width. Narrower, the pair rolls the body over onto
    /// one wheel (the active wheels of a body with rims at 15 mm lost the wall and drove at 74 %
    /// of the commanded speed). The physics model, the Foxglove scene and the URDF use it.
    pub fn rim_offset_m(&self, robot: &RobotParams) -> f64 {
        robot
            .wheel_rim_offset_m
            .max(self.link_width_m / 2.0 + self.wheel_width_m)
    }

    /// Checks the section `at`.
    pub fn validate(&self, at: &str) -> Result<(), FieldError> {
        in_range(at, "timestep_s", self.timestep_s, 0.0, true, 0.01)?;
        in_range(at, "friction", self.friction, 0.0, true, 3.0)?;
        in_range(at, "link_friction", self.link_friction, 0.0, true, 3.0)?;
        in_range(at, "belt_slip", self.belt_slip, 0.0, false, 0.9)?;
        in_range(at, "wheel_width_m", self.wheel_width_m, 0.0, true, 0.2)?;
        in_range(at, "wheel_mass_kg", self.wheel_mass_kg, 0.0, true, 10.0)?;
        in_range(at, "link_width_m", self.link_width_m, 0.0, true, 0.5)?;
        in_range(at, "link_height_m", self.link_height_m, 0.0, true, 0.5)?;
        in_range(
            at,
            "joint_stiffness_nm_per_rad",
            self.joint_stiffness_nm_per_rad,
            0.0,
            true,
            1e4,
        )?;
        in_range(
            at,
            "joint_damping_nm_s_per_rad",
            self.joint_damping_nm_s_per_rad,
            0.0,
            false,
            1e3,
        )?;
        in_range(
            at,
            "joint_armature_kg_m2",
            self.joint_armature_kg_m2,
            0.0,
            false,
            10.0,
        )?;
        in_range(
            at,
            "wheel_armature_kg_m2",
            self.wheel_armature_kg_m2,
            0.0,
            false,
            10.0,
        )?;
        in_range(
            at,
            "wheel_gain_nm_s_per_rad",
            self.wheel_gain_nm_s_per_rad,
            0.0,
            true,
            1e3,
        )?;
        in_range(
            at,
            "wheel_integral_gain_nm_per_rad",
            self.wheel_integral_gain_nm_per_rad,
            0.0,
            false,
            1e3,
        )?;
        in_range(
            at,
            "wheel_integral_limit_nm",
            self.wheel_integral_limit_nm,
            0.0,
            false,
            1e3,
        )?;
        in_range(
            at,
            "yaw_integral_gain_nm_per_rad_s",
            self.yaw_integral_gain_nm_per_rad_s,
            0.0,
            false,
            1e4,
        )?;
        in_range(
            at,
            "yaw_integral_limit_nm",
            self.yaw_integral_limit_nm,
            0.0,
            false,
            1e3,
        )?;
        if !(8..=128).contains(&self.wall_boxes) {
            return Err(FieldError::new(
                join(at, "wall_boxes"),
                format!("{} is invalid: expected 8..=128", self.wall_boxes),
            ));
        }
        in_range(
            at,
            "wall_ring_angle_rad",
            self.wall_ring_angle_rad,
            0.0,
            true,
            0.5,
        )?;
        in_range(
            at,
            "wall_thickness_m",
            self.wall_thickness_m,
            0.0,
            true,
            0.1,
        )?;
        in_range(at, "gravity_ramp_s", self.gravity_ramp_s, 0.0, false, 60.0)?;
        in_range(
            at,
            "contact_time_constant_s",
            self.contact_time_constant_s,
            2.0 * self.timestep_s,
            false,
            1.0,
        )?;
        in_range(
            at,
            "fitting_bore_step_m",
            self.fitting_bore_step_m,
            -0.02,
            false,
            0.02,
        )?;
        in_range(at, "fitting_gap_m", self.fitting_gap_m, 0.0, false, 0.1)?;
        in_range(
            at,
            "fitting_gap_depth_m",
            self.fitting_gap_depth_m,
            0.0,
            false,
            0.05,
        )?;
        if self.noslip_iterations > 1000 {
            return Err(FieldError::new(
                join(at, "noslip_iterations"),
                format!("{} is invalid: expected 0..=1000", self.noslip_iterations),
            ));
        }
        Ok(())
    }
}

/// Which side of the link a `pipesnake-link` process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkRole {
    /// On the robot's computer: listens, admits only stations whose credentials it holds,
    /// carries the operator's commands in (each judged by its age) and the robot's state out.
    #[default]
    Robot,
    /// On the operator's station: connects to the robot with its user and password.
    Station,
}

/// The topics that may cross from the station to the robot: the operator's command and the
/// operator's choice of the next fitting (the station never drives the plan, the targets or
/// the servos; the planner judges every choice against where the body is).
pub const LINK_TO_ROBOT: &[&str] = &["operator", "route_choice"];

/// The topics that may cross from the robot to the station: what the station shows. The
/// operator's own topic never comes back (the station would hear its commands twice).
pub const LINK_TO_STATION: &[&str] = &[
    "plan",
    "curve",
    "joint_targets",
    "servo_state",
    "ground_truth",
    "health",
    "route_status",
];

/// The link between the robot's computer and the operator's station (`pipesnake-link`, one
/// process on each side): Zenoh over TCP with user/password authentication. The robot's and
/// the station's configs each have this section with their own `role`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// This side.
    pub role: LinkRole,
    /// Robot: the Zenoh endpoints it listens on, and nothing else (`tcp/ADDRESS:PORT`; the
    /// shipped `tcp/127.0.0.1:7447` is loopback only: put the tether's address here).
    pub listen: Vec<String>,
    /// Station: the robot's endpoints it connects to (`tcp/ADDRESS:PORT`).
    pub connect: Vec<String>,
    /// First part of every key expression (`<namespace>/<topic>`), the same on both sides: one
    /// robot per namespace.
    pub namespace: String,
    /// Station: the user name it authenticates with.
    pub user: String,
    /// Station: a file whose first line is its password.
    pub password_file: Option<PathBuf>,
    /// Robot: a file of `user:password` lines, one per station allowed to connect (Zenoh's
    /// user/password dictionary); a peer not in it is refused at the handshake.
    pub credentials_file: Option<PathBuf>,
    /// Topics carried from the station to the robot (of [`LINK_TO_ROBOT`]).
    pub to_robot: Vec<String>,
    /// Topics carried from the robot to the station (of [`LINK_TO_STATION`]).
    pub to_station: Vec<String>,
    /// Rate of the robot's pings, Hz: each command carries the newest ping the station had,
    /// which bounds the command's age in the robot's own clock.
    pub ping_hz: f64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            role: LinkRole::Robot,
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: vec![],
            namespace: "pipesnake".into(),
            user: "station".into(),
            password_file: None,
            credentials_file: None,
            to_robot: vec!["operator".into(), "route_choice".into()],
            to_station: [
                "plan",
                "curve",
                "servo_state",
                "ground_truth",
                "health",
                "route_status",
            ]
            .map(String::from)
            .to_vec(),
            ping_hz: 100.0,
        }
    }
}

/// Checks a Zenoh endpoint of the transports this build carries: `tcp/HOST:PORT`.
fn validate_endpoint(e: &str) -> Result<(), String> {
    let Some(addr) = e.strip_prefix("tcp/") else {
        return Err(format!(
            "{e:?}: expected tcp/HOST:PORT (the link is built with Zenoh's TCP transport only)"
        ));
    };
    let (host, port) = addr
        .rsplit_once(':')
        .ok_or_else(|| format!("{e:?}: expected tcp/HOST:PORT, no port"))?;
    if host.is_empty() {
        return Err(format!("{e:?}: expected tcp/HOST:PORT, no host"));
    }
    port.parse::<u16>()
        .map_err(|_| format!("{e:?}: port {port:?} is not a number in 0..=65535"))?;
    Ok(())
}

impl LinkConfig {
    /// Checks the section `at` (what the role needs is checked by [`LinkConfig::for_role`]).
    pub fn validate(&self, at: &str) -> Result<(), FieldError> {
        for (name, list) in [("listen", &self.listen), ("connect", &self.connect)] {
            for (k, e) in list.iter().enumerate() {
                validate_endpoint(e)
                    .map_err(|p| FieldError::new(format!("{}[{k}]", join(at, name)), p))?;
            }
        }
        validate_prefix(&self.namespace).map_err(|p| {
            FieldError::new(join(at, "namespace"), p.replace("prefix", "namespace"))
        })?;
        for (name, list, allowed) in [
            ("to_robot", &self.to_robot, LINK_TO_ROBOT),
            ("to_station", &self.to_station, LINK_TO_STATION),
        ] {
            for (k, t) in list.iter().enumerate() {
                if !allowed.contains(&t.as_str()) {
                    return Err(FieldError::new(
                        format!("{}[{k}]", join(at, name)),
                        format!(
                            "{t:?} may not cross this way; allowed: {}",
                            allowed.join(", ")
                        ),
                    ));
                }
                if list[..k].contains(t) {
                    return Err(FieldError::new(
                        format!("{}[{k}]", join(at, name)),
                        format!("{t:?} is listed twice"),
                    ));
                }
            }
        }
        in_range(at, "ping_hz", self.ping_hz, 1.0, false, 1000.0)?;
        Ok(())
    }

    /// Checks that the section has what its `role` needs: the robot its endpoints to listen on
    /// and its credentials file, the station the robot's endpoints, a user and its password file.
    pub fn for_role(&self, at: &str) -> Result<(), FieldError> {
        let need = |ok: bool, name: &str, what: &str| {
            if ok {
                Ok(())
            } else {
                Err(FieldError::new(join(at, name), what.to_string()))
            }
        };
        match self.role {
            LinkRole::Robot => {
                need(
                    !self.listen.is_empty(),
                    "listen",
                    "the robot side needs an endpoint to listen on",
                )?;
                need(
                    self.credentials_file.is_some(),
                    "credentials_file",
                    "the robot side needs the file of the stations' user:password lines (a link without it would admit anyone)",
                )
            }
            LinkRole::Station => {
                need(
                    !self.connect.is_empty(),
                    "connect",
                    "the station side needs the robot's endpoint",
                )?;
                need(
                    !self.user.is_empty(),
                    "user",
                    "the station side needs a user name",
                )?;
                need(
                    self.password_file.is_some(),
                    "password_file",
                    "the station side needs the file holding its password",
                )
            }
        }
    }
}

/// The first line of a station's password file, or what is wrong with it.
pub fn read_password(path: &Path) -> Result<String, String> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        format!(
            "{}: cannot read the link's password file: {e}",
            path.display()
        )
    })?;
    let password = text.lines().next().unwrap_or("").trim();
    if password.is_empty() {
        return Err(format!(
            "{}: the link's password file is empty (its first line is the password)",
            path.display()
        ));
    }
    Ok(password.to_string())
}

/// Checks a robot's credentials file (`user:password` lines) and returns the users it admits;
/// an error names the file and the line.
pub fn read_credentials(path: &Path) -> Result<Vec<String>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        format!(
            "{}: cannot read the link's credentials file: {e}",
            path.display()
        )
    })?;
    let mut users = vec![];
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let bad = |what: &str| {
            format!(
                "{}: line {}: {what} (expected user:password)",
                path.display(),
                k + 1
            )
        };
        let (user, password) = line.split_once(':').ok_or_else(|| bad("no ':'"))?;
        if user.trim().is_empty() {
            return Err(bad("empty user"));
        }
        if password.trim().is_empty() {
            return Err(bad("empty password"));
        }
        users.push(user.trim().to_string());
    }
    if users.is_empty() {
        return Err(format!(
            "{}: the link's credentials file admits no station",
            path.display()
        ));
    }
    Ok(users)
}

/// The whole stack's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StackConfig {
    /// Prefix of every service name and of iceoryx2's files.
    pub prefix: String,
    /// Where iceoryx2 keeps its node and service files and event sockets (its root path; the
    /// shared memory itself is in /dev/shm). Every process of a stack and every tool that
    /// joins it must use the same: under systemd with `PrivateTmp=` each unit has a /tmp of
    /// its own, so the shipped config puts it in the units' shared `RuntimeDirectory=`.
    pub ipc_dir: PathBuf,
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
    /// The servo contract, for every backend.
    pub servo: ServoContractConfig,
    /// The simulator (either plant).
    pub simulator: SimulatorConfig,
    /// The physics plant.
    pub physics: PhysicsConfig,
    /// Logger.
    pub logger: LoggerConfig,
    /// Dynamixel servo-driver.
    pub driver: DriverConfig,
    /// The link to the operator's station.
    pub link: LinkConfig,
}

impl Default for StackConfig {
    fn default() -> Self {
        StackConfig {
            prefix: "pipesnake".into(),
            ipc_dir: PathBuf::from(DEFAULT_IPC_DIR),
            rate_hz: 100.0,
            time_scale: 1.0,
            scenario: None,
            robot: RobotParams::default(),
            input: InputConfig::default(),
            planner: PlannerConfig::default(),
            kinematics: KinematicsConfig::default(),
            servo: ServoContractConfig::default(),
            simulator: SimulatorConfig::default(),
            physics: PhysicsConfig::default(),
            logger: LoggerConfig::default(),
            driver: DriverConfig::default(),
            link: LinkConfig::default(),
        }
    }
}

/// iceoryx2's own root path on Linux, the `ipc_dir` of a config that names none.
pub const DEFAULT_IPC_DIR: &str = "/tmp/iceoryx2";

/// An `ipc_dir` must be absolute (every process resolves it the same way, whatever its working
/// directory) and short enough for a Unix socket path inside it (108 bytes in all).
fn validate_ipc_dir(dir: &Path) -> Result<(), String> {
    let text = dir.to_str().ok_or("must be valid UTF-8")?;
    if !dir.is_absolute() {
        return Err(format!("{text:?} must be an absolute path"));
    }
    if text.len() > 48 {
        return Err(format!(
            "{text:?} is {} bytes: at most 48, so that the event sockets in it fit a Unix socket path",
            text.len()
        ));
    }
    Ok(())
}

impl StackConfig {
    /// Reads and validates `path`. A relative path in it (`scenario`, `logger.dir`, the state
    /// files, the link's password and credentials files) is taken relative to the config file's
    /// directory.
    pub fn load(path: &Path) -> Result<StackConfig, ConfigError> {
        let base = path.parent().unwrap_or(Path::new("."));
        Self::parse(&read_text(path)?, path, base)
    }

    /// Parses and validates config `text`; `origin` names it in errors, relative paths in it are
    /// taken relative to `base`.
    pub fn parse(text: &str, origin: &Path, base: &Path) -> Result<StackConfig, ConfigError> {
        let mut c: StackConfig = parse_toml(text, origin)?;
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
        if let Some(p) = &c.simulator.state_file {
            if p.is_relative() {
                c.simulator.state_file = Some(base.join(p));
            }
        }
        for p in [&mut c.link.password_file, &mut c.link.credentials_file]
            .into_iter()
            .flatten()
        {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        c.validate().map_err(|e| e.in_file(origin))?;
        Ok(c)
    }

    /// Checks every section, each by its own `validate`.
    pub fn validate(&self) -> Result<(), FieldError> {
        validate_prefix(&self.prefix).map_err(|p| FieldError::new("prefix", p))?;
        validate_ipc_dir(&self.ipc_dir).map_err(|p| FieldError::new("ipc_dir", p))?;
        in_range("", "rate_hz", self.rate_hz, 1.0, false, 10_000.0)?;
        // 1000× real time is far beyond what the simulator can keep up with; below 0.01 a
        // second of robot time takes minutes.
        in_range("", "time_scale", self.time_scale, 0.01, false, 1000.0)?;
        self.robot.validate("robot")?;
        self.input.validate("input")?;
        self.planner.validate("planner")?;
        self.kinematics.validate("kinematics")?;
        self.servo.validate("servo")?;
        self.simulator.validate("simulator")?;
        self.physics.validate("physics")?;
        self.logger.validate("logger")?;
        self.driver.validate("driver", self.robot.units())?;
        self.link.validate("link")?;
        Ok(())
    }

    /// The servo map of `[driver]`, resolved (already checked by [`StackConfig::validate`]).
    pub fn servo_map(&self) -> Result<Vec<ServoSpec>, FieldError> {
        self.driver.resolved("driver", self.robot.units())
    }

    /// Control period in simulated time, s.
    pub fn dt_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Control period in wall-clock time, ns.
    pub fn wall_period_ns(&self) -> u64 {
        (1e9 / (self.rate_hz * self.time_scale)) as u64
    }

    /// A span of simulated time `s` as wall-clock time, ns.
    pub fn wall_ns(&self, s: f64) -> u64 {
        (s / self.time_scale * 1e9) as u64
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
        assert_eq!(e.field, "planner.transition_rat", "{e}");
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
    fn errors_name_the_full_dotted_path_from_text() {
        let parse = |t: &str| StackConfig::parse(t, Path::new("inline.toml"), Path::new("."));
        let e = parse("[driver]\n[[driver.servos]]\nid = \"one\"\nrole = \"yaw 1\"\n").unwrap_err();
        assert_eq!(e.field, "driver.servos[0].id", "{e}");
        assert!(e.to_string().contains("line 3"), "{e}");
        let e = parse("[input.gamepad]\ndeadzone = 2.0\n").unwrap_err();
        assert_eq!(e.field, "input.gamepad.deadzone", "{e}");
        let e = parse("[servo]\ntargets_deadline_s = 1e300\n").unwrap_err();
        assert_eq!(e.field, "servo.targets_deadline_s", "{e}");
        let e = parse("time_scale = 1e-30\n").unwrap_err();
        assert_eq!(e.field, "time_scale", "{e}");
        let e = parse("rate_hz = 1e-300\n").unwrap_err();
        assert_eq!(e.field, "rate_hz", "{e}");
        // The fit: two names, the paper's by default.
        assert_eq!(parse("").unwrap().kinematics.fit, Fit::Paper);
        let c = parse("[kinematics]\nfit = \"on-curve\"\n").unwrap();
        assert_eq!(c.kinematics.fit, Fit::OnCurve);
        let e = parse("[kinematics]\nfit = \"chords\"\n").unwrap_err();
        assert_eq!(e.field, "kinematics.fit", "{e}");
        // The shift: the paper's module-wise by default; link-wise without the position loop.
        assert_eq!(parse("").unwrap().planner.shift, ShiftMethod::ModuleWise);
        let c = parse("[planner]\nshift = \"link-wise\"\n").unwrap();
        assert_eq!(c.planner.shift, ShiftMethod::LinkWise);
        let e = parse("[planner]\nshift = \"by-link\"\n").unwrap_err();
        assert_eq!(e.field, "planner.shift", "{e}");
        let e =
            parse("[planner]\nshift = \"link-wise\"\n[planner.position_loop]\nenabled = true\n")
                .unwrap_err();
        assert_eq!(e.field, "planner.shift", "{e}");
        assert!(e.problem.contains("position_loop"), "{e}");
        // The fold rate limit: none by default; a rate that is not positive and finite named.
        assert_eq!(parse("").unwrap().planner.fold_rate_limit_rad_s, None);
        let c = parse("[planner]\nfold_rate_limit_rad_s = 1.0\n").unwrap();
        assert_eq!(c.planner.fold_rate_limit_rad_s, Some(1.0));
        for bad in ["0.0", "-1.0", "nan", "inf"] {
            let e = parse(&format!("[planner]\nfold_rate_limit_rad_s = {bad}\n")).unwrap_err();
            assert_eq!(e.field, "planner.fold_rate_limit_rad_s", "{e}");
        }
        // The kinematic simulator's section no longer holds the contract's settings.
        let e = parse("[simulator]\ntargets_deadline_s = 0.2\n").unwrap_err();
        assert_eq!(e.field, "simulator.targets_deadline_s", "{e}");
    }

    #[test]
    fn the_link_carries_only_its_allowed_topics_and_names_what_a_role_lacks() {
        let parse = |t: &str| StackConfig::parse(t, Path::new("inline.toml"), Path::new("/etc/ps"));
        let c = parse("").unwrap();
        assert_eq!(c.link.to_robot, ["operator", "route_choice"]);
        // Robot state never goes to the robot, the operator's commands never come back.
        let e = parse("[link]\nto_robot = [\"operator\", \"joint_targets\"]\n").unwrap_err();
        assert_eq!(e.field, "link.to_robot[1]", "{e}");
        assert!(e.problem.contains("may not cross"), "{e}");
        let e = parse("[link]\nto_station = [\"plan\", \"operator\"]\n").unwrap_err();
        assert_eq!(e.field, "link.to_station[1]", "{e}");
        let e = parse("[link]\nto_station = [\"plan\", \"plan\"]\n").unwrap_err();
        assert!(e.problem.contains("twice"), "{e}");
        // Endpoints: TCP only, with a port.
        let e = parse("[link]\nlisten = [\"udp/1.2.3.4:7447\"]\n").unwrap_err();
        assert_eq!(e.field, "link.listen[0]", "{e}");
        let e = parse("[link]\nconnect = [\"tcp/1.2.3.4\"]\n").unwrap_err();
        assert_eq!(e.field, "link.connect[0]", "{e}");
        let e = parse("[link]\nconnect = [\"tcp/h:99999\"]\n").unwrap_err();
        assert!(e.problem.contains("port"), "{e}");
        let e = parse("[link]\nnamespace = \"a/b\"\n").unwrap_err();
        assert_eq!(e.field, "link.namespace", "{e}");
        // What each role needs, and relative key files taken from the config's directory.
        let robot = parse("").unwrap();
        let e = robot.link.for_role("link").unwrap_err();
        assert_eq!(e.field, "link.credentials_file", "{e}");
        let robot = parse("[link]\ncredentials_file = \"users\"\n").unwrap();
        assert_eq!(
            robot.link.credentials_file.as_deref(),
            Some(Path::new("/etc/ps/users"))
        );
        robot.link.for_role("link").unwrap();
        let station = parse("[link]\nrole = \"station\"\n").unwrap();
        assert_eq!(
            station.link.for_role("link").unwrap_err().field,
            "link.connect"
        );
        let station =
            parse("[link]\nrole = \"station\"\nconnect = [\"tcp/10.0.0.2:7447\"]\n").unwrap();
        assert_eq!(
            station.link.for_role("link").unwrap_err().field,
            "link.password_file"
        );
    }

    #[test]
    fn key_files_are_checked_and_named_in_errors() {
        let ok = write("users", "station:s3cret\n\nbackup : other\n");
        assert_eq!(read_credentials(&ok).unwrap(), ["station", "backup"]);
        let e = read_credentials(&write("bad", "station:s3cret\nnocolon\n")).unwrap_err();
        assert!(e.to_string().contains("bad: line 2: no ':'"), "{e}");
        let e = read_credentials(&write("nopw", "station:\n")).unwrap_err();
        assert!(e.to_string().contains("empty password"), "{e}");
        let e = read_credentials(&write("none", "\n")).unwrap_err();
        assert!(e.to_string().contains("admits no station"), "{e}");
        let e = read_credentials(Path::new("/nonexistent/users")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/users"), "{e}");
        assert_eq!(
            read_password(&write("pw", "  hunter2 \nignored\n")).unwrap(),
            "hunter2"
        );
        let e = read_password(&write("pw-empty", "\n")).unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
    }

    #[test]
    fn wheel_limits_are_speeds_and_joint_limits_angles() {
        let mut d = DriverConfig {
            servos: default_servo_map(11),
            ..Default::default()
        };
        let wheel = d.servos.iter().position(|s| s.role == "wheel 2").unwrap();
        d.servos[wheel].max_speed_rad_s = Some(4.0);
        d.servos[0].min_rad = Some(-1.0);
        d.servos[0].max_rad = Some(1.0);
        let specs = d.validate("driver", 11).unwrap();
        assert_eq!(
            specs[0].limits,
            Some(Limits::Angle {
                min_rad: -1.0,
                max_rad: 1.0
            })
        );
        assert_eq!(specs[wheel].limits.unwrap().range(), (-4.0, 4.0));
        assert_eq!(specs[wheel].role.to_string(), "wheel 2");
        d.servos[wheel].max_rad = Some(4.0);
        d.servos[wheel].max_speed_rad_s = None;
        let e = d.validate("driver", 11).unwrap_err();
        assert_eq!(e.field, format!("driver.servos[{wheel}].max_rad"));
        d.servos[wheel].max_rad = None;
        d.servos[0].max_speed_rad_s = Some(2.0);
        assert_eq!(
            d.validate("driver", 11).unwrap_err().field,
            "driver.servos[0].max_speed_rad_s"
        );
    }

    #[test]
    fn a_path_that_is_not_a_regular_file_is_refused() {
        let e = StackConfig::load(Path::new("/dev/zero")).unwrap_err();
        assert!(e.problem.contains("not a regular file"), "{e}");
        let big = write("big.toml", &"# padding\n".repeat(200_000));
        let e = StackConfig::load(&big).unwrap_err();
        assert!(e.problem.contains("larger than"), "{e}");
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
