//! Latency of a recorded run, per hop and end to end, from the stamps every message carries
//! (`pipesnake log latency LOG`): operator input → plan, plan → joint targets, joint targets →
//! servo state (the simulator or driver applying them), operator input → joint targets, and the
//! planner's tick jitter. Percentiles are exact (sorted samples), in microseconds.

use crate::{decode, read};
use pipesnake_types::messages::{JointTargets, Plan, ServoState};
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;

/// Percentiles of one latency, µs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Stats {
    /// What was measured.
    pub name: String,
    /// Samples.
    pub count: usize,
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest.
    pub max_us: f64,
}

fn stats(name: &str, mut ns: Vec<i64>) -> Stats {
    ns.sort_unstable();
    let q = |p: f64| {
        if ns.is_empty() {
            f64::NAN
        } else {
            ns[((ns.len() - 1) as f64 * p).round() as usize] as f64 / 1e3
        }
    };
    Stats {
        name: name.into(),
        count: ns.len(),
        p50_us: q(0.5),
        p90_us: q(0.9),
        p99_us: q(0.99),
        p999_us: q(0.999),
        max_us: q(1.0),
    }
}

/// Computes every hop of the log at `path`; an error names the file and the message that is
/// wrong.
pub fn analyse(path: &Path) -> Result<Vec<Stats>, String> {
    let (records, torn) = read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if let Some(t) = torn {
        tracing::warn!("{t}");
    }
    let at = |e: String| format!("{}: {e}", path.display());
    let plans: Vec<Plan> = decode(&records, "plan").map_err(at)?;
    let targets: Vec<JointTargets> = decode(&records, "joint_targets").map_err(at)?;
    let servos: Vec<ServoState> = decode(&records, "servo_state").map_err(at)?;
    let mut plan_at: HashMap<u64, u64> = HashMap::new();
    for p in &plans {
        plan_at.entry(p.header.tick).or_insert(p.header.stamp_ns);
    }
    let mut target_at: HashMap<u64, u64> = HashMap::new();
    for t in &targets {
        target_at.entry(t.header.tick).or_insert(t.header.stamp_ns);
    }
    let op_to_plan = plans
        .iter()
        .filter(|p| p.operator_fresh == 1)
        .map(|p| p.header.stamp_ns as i64 - p.header.origin_stamp_ns as i64)
        .collect();
    let plan_to_targets = targets
        .iter()
        .filter_map(|t| {
            plan_at
                .get(&t.header.tick)
                .map(|&p| t.header.stamp_ns as i64 - p as i64)
        })
        .collect();
    let mut applied: HashMap<u64, u64> = HashMap::new();
    for s in &servos {
        let e = applied.entry(s.header.tick).or_insert(u64::MAX);
        *e = (*e).min(s.header.stamp_ns);
    }
    let targets_to_servo = applied
        .iter()
        .filter_map(|(tick, &s)| target_at.get(tick).map(|&t| s as i64 - t as i64))
        .collect();
    let op_to_targets = targets
        .iter()
        .filter(|t| t.header.origin_stamp_ns != t.header.stamp_ns)
        .map(|t| t.header.stamp_ns as i64 - t.header.origin_stamp_ns as i64)
        .collect();
    // The wall period depends on the run's time scale: take the median interval as nominal.
    let stamps: Vec<i64> = plans.iter().map(|p| p.header.stamp_ns as i64).collect();
    let intervals: Vec<i64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    let mut sorted = intervals.clone();
    sorted.sort_unstable();
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0);
    let jitter = intervals
        .iter()
        .map(|i| (i - median).abs())
        .collect::<Vec<_>>();
    Ok(vec![
        stats("operator input -> plan", op_to_plan),
        stats("plan -> joint targets", plan_to_targets),
        stats("joint targets -> servo state", targets_to_servo),
        stats("operator input -> joint targets", op_to_targets),
        stats("planner tick jitter |interval - median|", jitter),
    ])
}

/// Prints the table.
pub fn print(rows: &[Stats]) {
    println!(
        "{:<46} {:>8} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "hop (µs)", "count", "p50", "p90", "p99", "p99.9", "max"
    );
    for r in rows {
        println!(
            "{:<46} {:>8} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
            r.name, r.count, r.p50_us, r.p90_us, r.p99_us, r.p999_us, r.max_us
        );
    }
}
