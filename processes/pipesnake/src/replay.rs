//! `pipesnake replay LOG --verify`: re-runs the planner from the logged operator commands (each
//! plan names the command it used by its stamp, and whether the servos were ready: the planner's
//! whole input) and the kinematics from the logged curve, with the libraries the processes run,
//! and compares every plan and every joint target bit for bit. The first difference is reported
//! by tick and field. A planner restart (the tick sequence resuming from the state file) is
//! followed by re-seeding from the logged plan it resumed from, as the process did. A log split
//! into several files (`<prefix>.mcap`, `<prefix>.1.mcap`, … by a restarted logger or one that
//! lost its disk) is verified as one: across the hole between two files the planner is re-seeded
//! from the first plan of the later file, which is then the one plan not verified.
//!
//! A live route's choices are replayed too: each route status names the choice it judged (by
//! stamp) and the tick before which the planner judged it; the choice is judged again there and
//! the verdict, the reason and the route it leaves must be the logged ones. Targets are
//! recomputed on the curve version their plan names.

use anyhow::{anyhow, bail, Result};
use pipesnake_kinematics::Kinematics;
use pipesnake_log::{decode, read, Record};
use pipesnake_planner::{Planner, Servos};
use pipesnake_types::codes::HoldReason;
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::{
    JointTargets, LoopLost, OperatorCommand, Plan, RouteChoice, RouteStatus, ServoState,
    TargetCurve, AXLE_RADIUS_NOT_LOGGED, BRACED_YAW_NOT_LOGGED,
};
use pipesnake_types::scenario::Scenario;
use std::collections::HashMap;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// What a verification found.
#[derive(Debug, Clone, PartialEq)]
pub struct Verified {
    /// Plans re-planned from the logged operator commands and identical.
    pub plans_identical: usize,
    /// Planner restarts followed (re-seeded from the logged plan).
    pub planner_restarts: usize,
    /// The files of the log, in order.
    pub files: Vec<PathBuf>,
    /// Holes between files the planner was re-seeded across (their first plan not verified).
    pub holes: usize,
    /// Plans after a hole whose operator command came during it (not in the log): re-seeded
    /// from, not verified.
    pub input_in_hole: usize,
    /// Route choices judged again with the logged verdict.
    pub choices_identical: usize,
    /// Joint-target messages recomputed and identical.
    pub identical: usize,
    /// Targets whose plan is not in the log (not verified).
    pub without_plan: usize,
    /// The fit the run's kinematics used (from the logged config).
    pub fit: pipesnake_types::config::Fit,
}

fn first_difference(a: &JointTargets, b: &JointTargets) -> Option<String> {
    let n = a.units as usize;
    for (name, x, y) in [
        ("yaw_rad", &a.yaw_rad, &b.yaw_rad),
        ("pitch_rad", &a.pitch_rad, &b.pitch_rad),
        ("wheel_rad_s", &a.wheel_rad_s, &b.wheel_rad_s),
    ] {
        for i in 0..n {
            if x[i].to_bits() != y[i].to_bits() {
                return Some(format!("{name}[{i}]: logged {} recomputed {}", x[i], y[i]));
            }
        }
    }
    for (name, x, y) in [
        ("yaw_clamped", a.yaw_clamped, b.yaw_clamped),
        ("pitch_clamped", a.pitch_clamped, b.pitch_clamped),
        ("wheel_clamped", a.wheel_clamped, b.wheel_clamped),
    ] {
        if x != y {
            return Some(format!("{name}: logged {x:#x} recomputed {y:#x}"));
        }
    }
    // (A log from before `JointTargets/v3` did not record the braced yaw joints.)
    if a.braced_yaw != BRACED_YAW_NOT_LOGGED && a.braced_yaw != b.braced_yaw {
        return Some(format!(
            "braced_yaw: logged {:#x} recomputed {:#x}",
            a.braced_yaw, b.braced_yaw
        ));
    }
    (a.hold != b.hold).then(|| format!("hold: logged {} recomputed {}", a.hold, b.hold))
}

/// The files of the run whose log begins at `path`: it, then `<stem>.1.mcap`, `<stem>.2.mcap`, …
/// as long as they exist.
pub fn files_of(path: &Path) -> Vec<PathBuf> {
    let stem = path.with_extension("");
    let mut out = vec![path.to_path_buf()];
    for k in 1.. {
        let next = PathBuf::from(format!("{}.{k}.mcap", stem.display()));
        if !next.is_file() {
            break;
        }
        out.push(next);
    }
    out
}

/// The records of every file of the log, one metadata record first; the tick of each later
/// file's first plan (where a hole in the log may be).
fn read_all(files: &[PathBuf]) -> Result<(Vec<Record>, HashSet<u64>)> {
    let mut all: Vec<Record> = Vec::new();
    let mut starts = HashSet::new();
    let mut prefix0 = None;
    for f in files {
        let (records, torn) = read(f).map_err(|e| anyhow!("{}: {e}", f.display()))?;
        if let Some(t) = torn {
            eprintln!("warning: {t} (verifying what precedes it)");
        }
        let Some(Record::Meta { prefix, .. }) = records.first() else {
            bail!("{}: no metadata record", f.display())
        };
        match &prefix0 {
            None => prefix0 = Some(prefix.clone()),
            Some(p) if p != prefix => bail!(
                "{}: a log of stack {prefix:?}, not of {p:?} like {}",
                f.display(),
                files[0].display()
            ),
            Some(_) => {
                let first: Vec<Plan> =
                    decode(&records, "plan").map_err(|e| anyhow!("{}: {e}", f.display()))?;
                if let Some(p) = first.first() {
                    starts.insert(p.header.tick);
                }
            }
        }
        let skip = usize::from(!all.is_empty());
        all.extend(records.into_iter().skip(skip));
    }
    Ok((all, starts))
}

/// Verifies the log at `path` (and the files that continue it); an error names the first
/// diverging tick and field.
pub fn verify(path: &Path) -> Result<Verified> {
    let files = files_of(path);
    let (records, starts) = read_all(&files)?;
    let Some(Record::Meta {
        config, scenario, ..
    }) = records.first()
    else {
        bail!("{}: no metadata record", path.display())
    };
    let cfg: StackConfig = toml::from_str(config).map_err(|e| anyhow!("the logged config: {e}"))?;
    let robot = match toml::from_str::<Scenario>(scenario) {
        Ok(s) => s.robot.unwrap_or(cfg.robot),
        Err(_) => cfg.robot,
    };
    let bad = |e: String| anyhow!("{}: {e}", path.display());
    let mut curves: Vec<TargetCurve> = decode(&records, "curve").map_err(bad)?;
    // A curve logged before pipesnake/TargetCurve/v3 lacks the axle line's distance from the
    // pipe's axis; it is the logged scenario's (its pipe and robot), designed again.
    if curves
        .iter()
        .any(|c| c.axle_radius_m == AXLE_RADIUS_NOT_LOGGED)
    {
        let loaded = Scenario::parse(scenario, Path::new("scenario.toml (logged)"), &cfg.robot)
            .map_err(|e| anyhow!("the logged scenario: {e}"))?;
        for c in curves
            .iter_mut()
            .filter(|c| c.axle_radius_m == AXLE_RADIUS_NOT_LOGGED)
        {
            c.axle_radius_m = loaded.designed.contact().axle_radius_m;
        }
    }
    let plans: Vec<Plan> = decode(&records, "plan").map_err(bad)?;
    let targets: Vec<JointTargets> = decode(&records, "joint_targets").map_err(bad)?;
    if targets.is_empty() {
        bail!("{}: no joint targets to verify", path.display());
    }
    let mut kin = Kinematics::new(robot, cfg.kinematics.fit);
    if curves.is_empty() {
        bail!("{}: no curve logged", path.display());
    }
    // Each version's curve (a restarted planner sends the same version's again).
    let curve_of: HashMap<u32, &TargetCurve> = curves.iter().map(|c| (c.version, c)).collect();
    let mut by_tick: HashMap<u64, Vec<&Plan>> = HashMap::new();
    for p in &plans {
        by_tick.entry(p.header.tick).or_default().push(p);
    }
    let mut v = Verified {
        plans_identical: 0,
        planner_restarts: 0,
        choices_identical: 0,
        files,
        holes: 0,
        input_in_hole: 0,
        identical: 0,
        without_plan: 0,
        fit: cfg.kinematics.fit,
    };
    replan(&cfg, scenario, &records, &plans, &starts, &mut v)?;
    for t in &targets {
        let Some(candidates) = by_tick.get(&t.header.tick) else {
            v.without_plan += 1;
            continue;
        };
        // After a planner restart a tick can appear twice; the targets match one of them.
        let mut diff = None;
        let mut ok = false;
        for p in candidates {
            if kin.curve_version() != Some(p.curve_version) {
                let c = curve_of.get(&p.curve_version).ok_or_else(|| {
                    anyhow!(
                        "tick {}: its plan names curve version {}, which is not in the log",
                        t.header.tick,
                        p.curve_version
                    )
                })?;
                kin.set_curve(c)?;
            }
            let r = kin
                .targets(p)
                .map_err(|e| anyhow!("tick {}: {e:?}", t.header.tick))?;
            match first_difference(t, &r) {
                None => {
                    ok = true;
                    break;
                }
                Some(d) => diff = Some(d),
            }
        }
        if !ok {
            bail!(
                "joint targets diverge at tick {}: {}",
                t.header.tick,
                diff.unwrap_or_default()
            );
        }
        v.identical += 1;
    }
    Ok(v)
}

/// The first field (a JSON path) where two messages differ, comparing numbers bit for bit.
fn first_json_difference(
    path: &str,
    a: &serde_json::Value,
    b: &serde_json::Value,
) -> Option<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => x.iter().find_map(|(k, va)| {
            let p = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            match y.get(k) {
                Some(vb) => first_json_difference(&p, va, vb),
                None => Some(format!("{p}: missing")),
            }
        }),
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .find_map(|(i, (va, vb))| first_json_difference(&format!("{path}[{i}]"), va, vb)),
        (Value::Number(x), Value::Number(y)) => {
            let same = match (x.as_u64(), y.as_u64()) {
                (Some(p), Some(q)) => p == q,
                _ => x.as_f64().map(f64::to_bits) == y.as_f64().map(f64::to_bits),
            };
            (!same).then(|| format!("{path}: logged {x} recomputed {y}"))
        }
        _ => (a != b).then(|| format!("{path}: logged {a} recomputed {b}")),
    }
}

/// Re-runs the planner over the log's plans from the logged operator commands.
fn replan(
    cfg: &StackConfig,
    scenario_text: &str,
    records: &[Record],
    plans: &[Plan],
    file_starts: &HashSet<u64>,
    v: &mut Verified,
) -> Result<()> {
    if plans.is_empty() {
        bail!("no plans to verify");
    }
    // The scenario as the run had it: Scenario::load validates and designs the route.
    let loaded = Scenario::parse(
        scenario_text,
        Path::new("scenario.toml (logged)"),
        &cfg.robot,
    )
    .map_err(|e| anyhow!("the logged scenario: {e}"))?;
    let ops: HashMap<u64, OperatorCommand> = decode::<OperatorCommand>(records, "operator")
        .map_err(|e| anyhow!(e))?
        .into_iter()
        .map(|c| (c.header.origin_stamp_ns, c))
        .collect();
    // The position loop's input: the servo state each plan names by its stamp (the loop may be
    // on by the operator's switch whatever the config says).
    let servo_states: HashMap<u64, ServoState> = decode::<ServoState>(records, "servo_state")
        .map_err(|e| anyhow!(e))?
        .into_iter()
        .map(|s| (s.header.stamp_ns, s))
        .collect();
    // The route choices, each before the tick its first status names.
    let choices: HashMap<u64, RouteChoice> = decode::<RouteChoice>(records, "route_choice")
        .map_err(|e| anyhow!(e))?
        .into_iter()
        .map(|c| (c.header.stamp_ns, c))
        .collect();
    let mut judged: HashMap<u64, Vec<RouteStatus>> = HashMap::new();
    let mut seen = HashSet::new();
    for st in decode::<RouteStatus>(records, "route_status").map_err(|e| anyhow!(e))? {
        if st.choice_stamp_ns != 0 && seen.insert(st.choice_stamp_ns) {
            judged.entry(st.header.tick).or_default().push(st);
        }
    }
    let mut known = loaded.scenario.route.fittings[..loaded.initially_known()].to_vec();
    let mut planner: Option<Planner> = None;
    let mut previous: Option<&Plan> = None;
    for (k, logged) in plans.iter().enumerate() {
        let tick = logged.header.tick;
        let follows = previous.is_some_and(|p| p.header.tick + 1 == tick);
        // A restarted planner starts its sequence numbers over.
        let restarted = previous.is_some_and(|p| logged.header.seq <= p.header.seq);
        if planner.is_none() || !follows || restarted {
            // The start of the log, or a restarted planner resuming from its state file (the
            // plan of the tick before): re-seed from that plan as the process did.
            let seed = plans[..k].iter().rev().find(|p| p.header.tick + 1 == tick);
            if seed.is_none() && previous.is_some() && file_starts.contains(&tick) {
                // The first plan after a hole between two files: the plans before it are in
                // no file. It seeds the planner, as a state file would; the next is verified.
                planner = Some(seeded(cfg, &loaded, logged, &mut known, planner.as_ref())?);
                v.holes += 1;
                previous = Some(logged);
                continue;
            }
            let resume = match previous {
                None if tick <= 1 => None,
                _ => {
                    let seed = seed.ok_or_else(|| {
                        anyhow!("tick {tick}: the plan it resumed from is not in the log")
                    })?;
                    v.planner_restarts += restarted as usize;
                    Some(seed)
                }
            };
            planner = Some(match resume {
                None => Planner::new(cfg, &loaded, None)?,
                Some(seed) => seeded(cfg, &loaded, seed, &mut known, planner.as_ref())?,
            });
        }
        let missing = logged.operator_seq != 0 && !ops.contains_key(&logged.header.origin_stamp_ns);
        if missing && v.holes > 0 {
            // Its operator command came while no file was written (a hole just before): the
            // plan's input is gone, so it seeds the planner instead of being verified.
            planner = Some(seeded(cfg, &loaded, logged, &mut known, planner.as_ref())?);
            v.input_in_hole += 1;
            previous = Some(logged);
            continue;
        }
        let p = planner.as_mut().expect("set above");
        for logged_status in judged.get(&tick).into_iter().flatten() {
            let c = choices.get(&logged_status.choice_stamp_ns).ok_or_else(|| {
                anyhow!("tick {tick}: the route choice it judged is not in the log")
            })?;
            let re = p.choose(c).ok_or_else(|| {
                anyhow!("tick {tick}: the route choice (fitting {}) was judged, but is not judged again", c.index)
            })?;
            for (field, a, b) in [
                ("verdict", logged_status.verdict as f64, re.verdict as f64),
                (
                    "known_fittings",
                    logged_status.known_fittings as f64,
                    re.known_fittings as f64,
                ),
                (
                    "curve_version",
                    logged_status.curve_version as f64,
                    re.curve_version as f64,
                ),
                (
                    "known_end_s_m",
                    logged_status.known_end_s_m,
                    re.known_end_s_m,
                ),
            ] {
                if a.to_bits() != b.to_bits() {
                    bail!(
                        "route choice at tick {tick} diverges: {field}: logged {a} recomputed {b}"
                    );
                }
            }
            if logged_status.reason() != re.reason() {
                bail!(
                    "route choice at tick {tick} diverges: reason: logged {:?} recomputed {:?}",
                    logged_status.reason(),
                    re.reason()
                );
            }
            v.choices_identical += 1;
        }
        let op = match logged.operator_seq {
            0 => None,
            _ => Some(ops.get(&logged.header.origin_stamp_ns).ok_or_else(|| {
                anyhow!(
                    "tick {tick}: the operator command it used (seq {}) is not in the log",
                    logged.operator_seq
                )
            })?),
        };
        // What the servos allowed: ready, or the robot's reason the plan records (a hold for
        // the operator's sake outranks it and hides which one; any is the same tick then).
        let robot = match (logged.robot_ready, HoldReason::try_from(logged.hold)) {
            (1, _) => Ok(()),
            (
                _,
                Ok(
                    h @ (HoldReason::RobotSafe
                    | HoldReason::ServosBlind
                    | HoldReason::ServoShutdown
                    | HoldReason::RobotBehind),
                ),
            ) => Err(h),
            _ => Err(HoldReason::RobotSafe),
        };
        let report = &logged.position;
        let servos = if report.servo_stamp_ns != 0 {
            Servos::Fresh(servo_states.get(&report.servo_stamp_ns).ok_or_else(|| {
                anyhow!(
                    "tick {tick}: the servo state its position loop used (tick {}) is not in the log",
                    report.servo_tick
                )
            })?)
        } else if report.lost == LoopLost::ServosBlind as u8 {
            Servos::Late
        } else {
            Servos::Absent
        };
        let mut re = p.tick(op, robot, servos);
        // What the process stamps, not plans: sequence, publication stamp, deadline.
        re.header.seq = logged.header.seq;
        re.header.stamp_ns = logged.header.stamp_ns;
        re.deadline_ns = logged.deadline_ns;
        if re.header.origin_stamp_ns == 0 {
            re.header.origin_stamp_ns = logged.header.origin_stamp_ns;
        }
        let (a, b) = (serde_json::to_value(logged)?, serde_json::to_value(re)?);
        if let Some(d) = first_json_difference("", &a, &b) {
            bail!("plans diverge at tick {tick}: {d}");
        }
        v.plans_identical += 1;
        previous = Some(logged);
    }
    Ok(())
}

/// A planner re-seeded from the logged plan `at` (a restart, a hole), knowing the route the
/// planner before it knew (`known`, kept up to date).
fn seeded(
    cfg: &StackConfig,
    loaded: &pipesnake_types::scenario::LoadedScenario,
    at: &Plan,
    known: &mut Vec<pipesnake_control::route::Fitting>,
    before: Option<&Planner>,
) -> Result<Planner> {
    if let Some(p) = before {
        *known = p.known_fittings().to_vec();
    }
    let plan = at
        .to_control()
        .map_err(|e| anyhow!("tick {}: {e}", at.header.tick))?;
    Ok(Planner::new(
        cfg,
        loaded,
        Some(pipesnake_planner::Resume {
            plan,
            fittings: known.clone(),
            curve_version: at.curve_version,
            shift_m: at.shift_m,
        }),
    )?)
}
