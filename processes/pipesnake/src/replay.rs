//! `pipesnake replay LOG --verify`: recomputes every logged joint-target message from the logged
//! plan of the same tick and the logged curve with the kinematics library the process runs, and
//! compares them bit for bit. The first difference is reported by tick and field. (Re-running
//! the planner from the logged operator inputs is the logging issue's next step: the plan does
//! not yet record why a tick held.)

use anyhow::{anyhow, bail, Result};
use pipesnake_kinematics::Kinematics;
use pipesnake_logger::{messages, read, Record};
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::{JointTargets, Plan, TargetCurve};
use pipesnake_types::scenario::Scenario;
use std::collections::HashMap;
use std::path::Path;

/// What a verification found.
#[derive(Debug, Clone, PartialEq)]
pub struct Verified {
    /// Joint-target messages recomputed and identical.
    pub identical: usize,
    /// Targets whose plan is not in the log (not verified).
    pub without_plan: usize,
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
    (a.hold != b.hold).then(|| format!("hold: logged {} recomputed {}", a.hold, b.hold))
}

/// Verifies the log at `path`; an error names the first diverging tick and field.
pub fn verify(path: &Path) -> Result<Verified> {
    let (records, torn) = read(path).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    if let Some(t) = torn {
        eprintln!("warning: {t} (verifying what precedes it)");
    }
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
    let curves: Vec<TargetCurve> = messages(&records, "curve");
    let plans: Vec<Plan> = messages(&records, "plan");
    let targets: Vec<JointTargets> = messages(&records, "joint_targets");
    if targets.is_empty() {
        bail!("{}: no joint targets to verify", path.display());
    }
    let mut kin = Kinematics::new(robot);
    let curve = curves
        .last()
        .ok_or_else(|| anyhow!("{}: no curve logged", path.display()))?;
    kin.set_curve(curve)?;
    let mut by_tick: HashMap<u64, Vec<&Plan>> = HashMap::new();
    for p in &plans {
        by_tick.entry(p.header.tick).or_default().push(p);
    }
    let mut v = Verified {
        identical: 0,
        without_plan: 0,
    };
    for t in &targets {
        let Some(candidates) = by_tick.get(&t.header.tick) else {
            v.without_plan += 1;
            continue;
        };
        // After a planner restart a tick can appear twice; the targets match one of them.
        let mut diff = None;
        let mut ok = false;
        for p in candidates {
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
