//! Where the joints work: each joint servo's load over a recorded run, by the phase of the module
//! the joint belongs to (`pipesnake log torques LOG`). A run's totals ("a joint was at its torque
//! limit in 9 454 of 10 900 ticks") mix the braced modules, whose zigzag presses at the stall
//! torque by design (eq. 13), with the modules that follow the curve, where a joint at its limit
//! is a fit pushing a wheel into the wall; this separates them.
//!
//! Load is what the servo reports (`ServoReading::load`: its torque as a fraction of the stall
//! torque, signed); a joint is *at its limit* when |load| ≥ [`AT_LIMIT`]. Each servo state is
//! matched to the plan of its tick (the targets it applied came from that plan), and its joints
//! take the phase of their module in that plan. Stale or absent readings are left out.
//!
//! Joints and modules (the control crate's indices, zero-based): module j owns pitch joint 2j
//! (its front end; for j > 0 shared with module j − 1's rear end, whose fold it also carries),
//! its inner pitch joint 2j + 1, and its inner yaw joints 2j + 1 and 2j + 2; yaw joint 0, the
//! head unit's, goes with module 0.

use crate::{decode, read};
use pipesnake_types::control::{MAX_MODULES, MAX_UNITS};
use pipesnake_types::messages::{Plan, ServoReading, ServoState};
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;

/// |load| at or above this is a joint at its torque limit (the physics plant reports exactly 1
/// there; a real MX-64 reports its load in steps of 0.1 %).
pub const AT_LIMIT: f64 = 0.999;

/// The phases a module's joints can be in, in table order.
pub const PHASES: [&str; 3] = ["anti-slip", "transition", "normal"];

/// Phase index of a plan's `mode` code: anti-slip (0), extending or contracting (1, 3: a
/// transition), normal (2); `None` for a code that is none of them.
fn phase(mode: u8) -> Option<usize> {
    match mode {
        0 => Some(0),
        1 | 3 => Some(1),
        2 => Some(2),
        _ => None,
    }
}

/// What one joint's servo did in one phase.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Load {
    /// Servo states counted.
    pub samples: u64,
    /// Of them, at the torque limit.
    pub at_limit: u64,
    /// Mean |load|.
    pub mean_abs: f64,
    /// 95th percentile of |load|.
    pub p95_abs: f64,
}

impl Load {
    fn of(mut abs: Vec<f64>) -> Load {
        if abs.is_empty() {
            return Load::default();
        }
        abs.sort_by(f64::total_cmp);
        let n = abs.len();
        Load {
            samples: n as u64,
            at_limit: abs.iter().filter(|&&a| a >= AT_LIMIT).count() as u64,
            mean_abs: abs.iter().sum::<f64>() / n as f64,
            p95_abs: abs[((n - 1) as f64 * 0.95).round() as usize],
        }
    }
}

/// One joint's loads, per phase ([`PHASES`] order).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct JointLoads {
    /// `yaw 1` … `yaw n`, `pitch 1` … `pitch n−1` (the paper's one-based numbers).
    pub joint: String,
    /// Module it belongs to, one-based.
    pub module: usize,
    /// Per phase.
    pub phases: [Load; 3],
}

/// The breakdown of one run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Breakdown {
    /// Servo states matched to a plan.
    pub states: u64,
    /// Servo states whose tick had no plan in the log (left out).
    pub unmatched: u64,
    /// Every joint, yaw joints first.
    pub joints: Vec<JointLoads>,
    /// The joints by kind — `yaw`, `pitch (module ends)`, `pitch (inner)` — per phase.
    pub kinds: Vec<JointLoads>,
}

/// The module of yaw joint `i` and of pitch joint `i` (zero-based), by the rule of this
/// module's doc comment.
fn module_of_yaw(i: usize) -> usize {
    i.saturating_sub(1) / 2
}

fn module_of_pitch(i: usize) -> usize {
    i / 2
}

/// The breakdown of `servos` against `plans` (both as logged, any order).
pub fn breakdown(plans: &[Plan], servos: &[ServoState]) -> Result<Breakdown, String> {
    let mut mode_at: HashMap<u64, ([u8; MAX_MODULES], usize)> = HashMap::new();
    for p in plans {
        mode_at
            .entry(p.header.tick)
            .or_insert((p.mode, p.modules as usize));
    }
    let units = servos.first().map_or(0, |s| s.units as usize);
    if units > MAX_UNITS {
        return Err(format!("servo_state: {units} units, at most {MAX_UNITS}"));
    }
    // |load| samples per (joint, phase); joints: yaw 0..n, then pitch 0..n−1.
    let joints = 2 * units - usize::from(units > 0);
    let mut samples: Vec<[Vec<f64>; 3]> = (0..joints).map(|_| Default::default()).collect();
    let (mut states, mut unmatched) = (0, 0);
    for (k, s) in servos.iter().enumerate() {
        if s.units as usize != units {
            return Err(format!(
                "servo_state message {} (tick {}): {} units, the first had {units}",
                k + 1,
                s.header.tick,
                s.units
            ));
        }
        let Some((mode, modules)) = mode_at.get(&s.header.tick) else {
            unmatched += 1;
            continue;
        };
        states += 1;
        let mut add = |slot: usize, module: usize, r: &ServoReading| -> Result<(), String> {
            if r.present == 0 || r.stale == 1 {
                return Ok(());
            }
            if module >= *modules {
                return Err(format!(
                    "tick {}: a joint of module {} but the plan has {modules} modules",
                    s.header.tick,
                    module + 1
                ));
            }
            let p = phase(mode[module]).ok_or_else(|| {
                format!(
                    "plan of tick {}: module {} has mode {}, not 0–3",
                    s.header.tick,
                    module + 1,
                    mode[module]
                )
            })?;
            samples[slot][p].push(r.load.abs());
            Ok(())
        };
        for i in 0..units {
            add(i, module_of_yaw(i), &s.yaw[i])?;
            if i + 1 < units {
                add(units + i, module_of_pitch(i), &s.pitch[i])?;
            }
        }
    }
    let name = |slot: usize| {
        if slot < units {
            (format!("yaw {}", slot + 1), module_of_yaw(slot))
        } else {
            let i = slot - units;
            (format!("pitch {}", i + 1), module_of_pitch(i))
        }
    };
    let mut kinds: [[Vec<f64>; 3]; 3] = Default::default();
    let mut rows = Vec::with_capacity(joints);
    for (slot, per_phase) in samples.into_iter().enumerate() {
        let kind = if slot < units {
            0
        } else if (slot - units) % 2 == 0 {
            1
        } else {
            2
        };
        let (joint, module) = name(slot);
        let mut phases = [Load::default(); 3];
        for (p, v) in per_phase.into_iter().enumerate() {
            kinds[kind][p].extend_from_slice(&v);
            phases[p] = Load::of(v);
        }
        rows.push(JointLoads {
            joint,
            module: module + 1,
            phases,
        });
    }
    let kinds = ["yaw", "pitch (module ends)", "pitch (inner)"]
        .iter()
        .zip(kinds)
        .map(|(k, per_phase)| JointLoads {
            joint: k.to_string(),
            module: 0,
            phases: per_phase.map(Load::of),
        })
        .collect();
    Ok(Breakdown {
        states,
        unmatched,
        joints: rows,
        kinds,
    })
}

/// The breakdown of the log at `path`; an error names the file and the message that is wrong.
pub fn analyse(path: &Path) -> Result<Breakdown, String> {
    let (records, torn) = read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if let Some(t) = torn {
        tracing::warn!("{t}");
    }
    let at = |e: String| format!("{}: {e}", path.display());
    let plans: Vec<Plan> = decode(&records, "plan").map_err(at)?;
    let servos: Vec<ServoState> = decode(&records, "servo_state").map_err(at)?;
    if servos.is_empty() {
        return Err(format!("{}: no servo_state messages", path.display()));
    }
    breakdown(&plans, &servos).map_err(at)
}

/// Prints the kinds, then every joint: per phase, the share of samples at the limit and the 95th
/// percentile of |load|.
pub fn print(b: &Breakdown) {
    println!(
        "{} servo states matched to their plans ({} without one, left out); load = torque / stall torque",
        b.states, b.unmatched
    );
    let header = || {
        print!("{:<22}", "joint");
        for p in PHASES {
            print!(" {:>30}", format!("{p}: at limit / p95 |load|"));
        }
        println!();
    };
    let row = |r: &JointLoads| {
        let label = if r.module == 0 {
            r.joint.clone()
        } else {
            format!("{} (module {})", r.joint, r.module)
        };
        print!("{label:<22}");
        for l in &r.phases {
            if l.samples == 0 {
                print!(" {:>30}", "-");
            } else {
                let share = 100.0 * l.at_limit as f64 / l.samples as f64;
                print!(
                    " {:>30}",
                    format!("{share:5.1} % of {:>6} / {:.2}", l.samples, l.p95_abs)
                );
            }
        }
        println!();
    };
    header();
    b.kinds.iter().for_each(row);
    println!();
    header();
    b.joints.iter().for_each(row);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(tick: u64, modes: [u8; 5]) -> Plan {
        let mut p = Plan::default();
        p.header.tick = tick;
        p.modules = 5;
        p.mode[..5].copy_from_slice(&modes);
        p
    }

    /// 11 units, every reading present and fresh with `load`.
    fn state(tick: u64, load: impl Fn(bool, usize) -> f64) -> ServoState {
        let mut s = ServoState {
            units: 11,
            ..Default::default()
        };
        s.header.tick = tick;
        for i in 0..11 {
            s.yaw[i].present = 1;
            s.yaw[i].load = load(true, i);
            if i < 10 {
                s.pitch[i].present = 1;
                s.pitch[i].load = load(false, i);
            }
        }
        s
    }

    #[test]
    fn each_joint_is_counted_in_its_modules_phase() {
        // Module 2 (index 1) in normal mode at tick 1 and anti-slip at tick 2; the others braced.
        let plans = [plan(1, [0, 2, 0, 0, 0]), plan(2, [0; 5])];
        // Module 2's pitch joints 3 and 4 (indices 2, 3) at the limit, the rest at half.
        let load = |yaw: bool, i: usize| {
            if !yaw && (i == 2 || i == 3) {
                -1.0
            } else {
                0.5
            }
        };
        let servos = [state(1, load), state(2, load), state(3, load)];
        let b = breakdown(&plans, &servos).unwrap();
        assert_eq!((b.states, b.unmatched), (2, 1), "tick 3 has no plan");
        let joint = |name: &str| b.joints.iter().find(|j| j.joint == name).unwrap();
        let p3 = joint("pitch 3");
        assert_eq!(p3.module, 2);
        assert_eq!(p3.phases[2].samples, 1, "normal at tick 1");
        assert_eq!(p3.phases[0].samples, 1, "anti-slip at tick 2");
        assert_eq!(p3.phases[2].at_limit, 1);
        // Yaw joints 1 (head) and 2, 3 belong to module 1; 4 and 5 to module 2.
        assert_eq!(joint("yaw 1").module, 1);
        assert_eq!(joint("yaw 3").module, 1);
        assert_eq!(joint("yaw 4").module, 2);
        assert_eq!(joint("yaw 5").module, 2);
        assert_eq!(joint("yaw 4").phases[2].samples, 1);
        assert_eq!(joint("pitch 10").module, 5);
        // By kind: pitch 3 is a module end, pitch 4 an inner joint; both at the limit in both
        // ticks, nothing else is.
        let kind = |name: &str| b.kinds.iter().find(|k| k.joint == name).unwrap();
        let ends = kind("pitch (module ends)");
        assert_eq!(ends.phases[0].samples + ends.phases[2].samples, 10);
        assert_eq!(ends.phases[0].at_limit + ends.phases[2].at_limit, 2);
        assert_eq!(
            kind("yaw").phases.iter().map(|l| l.at_limit).sum::<u64>(),
            0
        );
        assert!((kind("yaw").phases[0].mean_abs - 0.5).abs() < 1e-12);
        assert_eq!(kind("pitch (inner)").phases[2].at_limit, 1);
    }

    #[test]
    fn stale_readings_are_left_out_and_bad_modes_named() {
        let plans = [plan(1, [0, 1, 3, 2, 0])];
        let mut s = state(1, |_, _| 0.2);
        s.pitch[0].stale = 1;
        let b = breakdown(&plans, &[s]).unwrap();
        let p1 = b.joints.iter().find(|j| j.joint == "pitch 1").unwrap();
        assert_eq!(p1.phases.iter().map(|l| l.samples).sum::<u64>(), 0);
        // Modules 2 and 3 are transitions.
        let p4 = b.joints.iter().find(|j| j.joint == "pitch 4").unwrap();
        assert_eq!(p4.phases[1].samples, 1);
        let bad = [plan(1, [0, 7, 0, 0, 0])];
        let e = breakdown(&bad, &[state(1, |_, _| 0.2)]).unwrap_err();
        assert!(e.contains("module 2 has mode 7"), "{e}");
    }
}
