//! `pipesnake sim export`: the physics plant's model of a scenario, written out so that a user
//! can look at robot and pipe in MuJoCo's own viewer — the same model `--driver physics` runs.
//! `pipesnake sim bench`: how fast that plant steps, a scenario driven through it in one thread
//! (the benchmark of the plant's real-time factor; `run` paces it to the wall clock instead).

use crate::failure::{Failure, Result};
use pipesnake_control::scheduler::Plan;
use pipesnake_physics::plant::{start_model, Plant};
use pipesnake_physics::Model;
use pipesnake_types::config::StackConfig;
use pipesnake_types::scenario::Scenario;
use std::path::Path;

/// Generates the model of `scenario` (robot and `[physics]` from `config`), checks that MuJoCo
/// loads it, and writes it to `out`.
pub fn export(scenario: &Path, config: Option<&Path>, out: &Path) -> Result<Model> {
    let config = match config {
        Some(p) => StackConfig::load(p).map_err(Failure::input)?,
        None => StackConfig::default(),
    };
    let loaded = Scenario::load(scenario, &config.robot).map_err(Failure::input)?;
    let d = &loaded.designed;
    let params = config.planner.scheduler(&loaded.robot, d, config.dt_s());
    let start = Plan::initial(&params, &d.regions, loaded.scenario.start.head_s_m)
        .map_err(|e| Failure::input(format!("{}: {e}", scenario.display())))?;
    let model = start_model(
        &loaded.robot,
        d,
        &config.physics,
        config.kinematics.fit,
        &start,
    )
    .map_err(|e| Failure::input(format!("{}: {e}", scenario.display())))?;
    Plant::new(&model, &config.physics)
        .map_err(|e| Failure::input(format!("{}: {e}", scenario.display())))?;
    std::fs::write(out, &model.xml)
        .map_err(|e| Failure::input(format!("{}: cannot write the model: {e}", out.display())))?;
    Ok(model)
}

/// What [`bench`] and each run of [`omega_add`] measured.
#[derive(Debug, Clone)]
pub struct BenchReport {
    /// Simulated time driven, s.
    pub simulated_s: f64,
    /// Control ticks driven.
    pub ticks: u64,
    /// Wall time of the whole loop (scheduler, fit, plant), s.
    pub wall_s: f64,
    /// Simulated seconds per wall second spent in MuJoCo's steps alone.
    pub plant_real_time_factor: f64,
    /// The plan reached the route's end with every module braced.
    pub reached_end: bool,
    /// Why the plant stopped, if it failed (an unstable step).
    pub failure: Option<String>,
    /// The ω_add the operator added while moving, rad/s (`None`: the script's own).
    pub omega_add_rad_s: Option<f64>,
    /// The plan's head arc minus the body's at the last tick, m (positive: the body behind).
    pub final_head_lag_m: f64,
    /// The largest |plan − body| of the head's arc on the way, m.
    pub worst_head_lag_m: f64,
    /// The deepest a wheel reached beyond the wall, m.
    pub worst_penetration_m: f64,
    /// The largest normal force the wall put on one axle's wheels, N.
    pub worst_wheel_force_n: f64,
    /// Ticks with a joint at its torque limit.
    pub saturated_ticks: u64,
    /// How far the plan's head went, m (its end minus its start).
    pub plan_travel_m: f64,
    /// Simulated time the operator was moving (enabled, no emergency stop): the time ω_add
    /// was added to every wheel, s.
    pub moving_s: f64,
    /// The bounds `run` judges a run by (`[simulator] max_head_lag_m`, `max_penetration_m`).
    pub head_lag_bound_m: f64,
    /// As above, the penetration's.
    pub penetration_bound_m: f64,
}

impl BenchReport {
    /// `run`'s verdict on the plant's side: the plan reached the end, the body ended within
    /// the head-lag bound of it either way, no wheel beyond the penetration bound, the plant
    /// never failed.
    pub fn finished(&self) -> bool {
        self.reached_end
            && self.failure.is_none()
            && self.final_head_lag_m.abs() <= self.head_lag_bound_m
            && self.worst_penetration_m <= self.penetration_bound_m
    }
}

/// What an in-process drive changes from what the scenario and the config say.
#[derive(Debug, Clone, Default)]
pub struct DriveOptions {
    /// A CSV file to write a line per tick to: the plan's and the body's head, the lag, the
    /// deepest wheel and its axle, the largest wall force and its axle, the joints at their
    /// limit, the modes; then each axle's wall force, slip, arc and lag.
    pub csv: Option<std::path::PathBuf>,
    /// Stop after this much simulated time, s.
    pub seconds: Option<f64>,
    /// ω_add while the operator moves, rad/s, instead of the script's.
    pub omega_add_rad_s: Option<f64>,
    /// `[physics] belt_slip` instead of the config's.
    pub belt_slip: Option<f64>,
    /// Each wheel motor commanded at this many times its wheel's speed (eq. 7, relative to its
    /// link): 1/(1 − σ) is the belts' own law, which makes up a slip σ wheel by wheel, where an
    /// ω_add adds the same speed to every wheel, the standing ones too.
    pub motor_gain: Option<f64>,
}

/// Drives `scenario` through the physics plant in this thread as fast as it steps: each tick
/// the scripted operator's command, one scheduler step and the joint targets by the configured
/// fit (as planner and kinematics compute them), one plant cycle. Stops at `seconds` of
/// simulated time, at the scenario's time limit, when the plan has reached the route's end with
/// every module braced, or when the plant fails.
pub fn bench(
    scenario: &Path,
    config: Option<&Path>,
    seconds: Option<f64>,
    csv: Option<&Path>,
    motor_gain: Option<f64>,
) -> Result<BenchReport> {
    let config = load_config(config)?;
    let opts = DriveOptions {
        seconds,
        csv: csv.map(Path::to_path_buf),
        motor_gain,
        ..DriveOptions::default()
    };
    drive(scenario, &config, opts)
}

fn load_config(config: Option<&Path>) -> Result<StackConfig> {
    match config {
        Some(p) => StackConfig::load(p).map_err(Failure::input),
        None => Ok(StackConfig::default()),
    }
}

/// The loop of [`bench`] with `opts`, on a loaded config.
pub fn drive(scenario: &Path, config: &StackConfig, opts: DriveOptions) -> Result<BenchReport> {
    use pipesnake_control::fit::{scheduler_step, FitOn};
    use pipesnake_control::joints::targets;
    use pipesnake_control::scheduler::{Mode, Operator};
    use pipesnake_physics::plant::Physics;
    use pipesnake_servo::{Command, ServoBackend};
    use pipesnake_types::messages::{JointTargets, Plan as PlanMsg};

    if let Some(s) = opts.seconds {
        if !(s.is_finite() && s > 0.0) {
            return Err(Failure::input(format!(
                "--seconds {s}: expected a positive time"
            )));
        }
    }
    if let Some(w) = opts.omega_add_rad_s {
        if !(w.is_finite() && w.abs() <= config.robot.wheel_speed_limit_rad_s) {
            return Err(Failure::input(format!(
                "--omega-add {w}: expected rad/s within the wheels' speed limit of ±{}",
                config.robot.wheel_speed_limit_rad_s
            )));
        }
    }
    let motor_gain = opts.motor_gain.unwrap_or(1.0);
    if !(motor_gain.is_finite() && (0.1..=10.0).contains(&motor_gain)) {
        return Err(Failure::input(format!(
            "--motor-gain {motor_gain}: expected a factor in [0.1, 10] on the wheel motors' speeds"
        )));
    }
    let mut physics_config = config.physics.clone();
    if let Some(b) = opts.belt_slip {
        if !(0.0..0.9).contains(&b) {
            return Err(Failure::input(format!(
                "--belt-slip {b}: expected a fraction in [0, 0.9) of the motor's turn the belt loses"
            )));
        }
        physics_config.belt_slip = b;
    }
    let loaded = Scenario::load(scenario, &config.robot).map_err(Failure::input)?;
    let robot = loaded.robot;
    let d = loaded.designed.clone();
    let dt = config.dt_s();
    let params = config.planner.scheduler(&robot, &d, dt);
    let mut plan = Plan::initial(&params, &d.regions, loaded.scenario.start.head_s_m)
        .map_err(|e| Failure::input(format!("{}: {e}", scenario.display())))?;
    let fit = config.kinematics.fit;
    let mut physics = Physics::new(
        robot,
        d.clone(),
        physics_config.clone(),
        config.simulator.ticks_per_turn,
        fit,
        &plan,
    )
    .map_err(|e| Failure::input(format!("{}: {e}", scenario.display())))?;
    let limit_s = opts.seconds.unwrap_or(loaded.scenario.time_limit_s);
    let on = FitOn {
        fit,
        curve: &d.curve,
        contact: d.contact(),
    };
    let (mut targets_msg, mut plan_msg) = (JointTargets::default(), PlanMsg::default());
    let mut report = BenchReport {
        simulated_s: 0.0,
        ticks: 0,
        wall_s: 0.0,
        plant_real_time_factor: 0.0,
        reached_end: false,
        failure: None,
        omega_add_rad_s: opts.omega_add_rad_s,
        final_head_lag_m: 0.0,
        worst_head_lag_m: 0.0,
        worst_penetration_m: 0.0,
        worst_wheel_force_n: 0.0,
        saturated_ticks: 0,
        plan_travel_m: 0.0,
        moving_s: 0.0,
        head_lag_bound_m: config.simulator.max_head_lag_m,
        penetration_bound_m: config.simulator.max_penetration_m,
    };
    let mut csv = match &opts.csv {
        None => None,
        Some(path) => {
            use std::io::Write;
            let file = std::fs::File::create(path).map_err(|e| {
                Failure::input(format!("--csv {}: cannot create it: {e}", path.display()))
            })?;
            let mut w = std::io::BufWriter::new(file);
            // Then per axle a (0 the head's): the wall's force on its wheels, its active
            // wheel's slip, its arc on the curve, its lag behind its planned arc, and its wheel
            // motor's commanded speed and load (the servo's reading, a fraction of its stall
            // torque; 0 for the head, which has no wheel motor), and where it is across the pipe:
            // its offset from the pipe's axis in the axis's frame there, along e_y (the wheels'
            // press direction at the route's roll) and e_p (sideways).
            let per_axle = (0..robot.units())
                .map(|a| {
                    format!(",force_{a}_n,slip_{a}_m_s,arc_{a}_m,lag_{a}_m,wheel_{a}_rad_s,wheel_load_{a},axis_{a}_y_m,axis_{a}_p_m")
                })
                .collect::<String>();
            writeln!(w, "t_s,plan_head_s_m,body_head_s_m,head_lag_m,tail_lag_m,worst_penetration_m,penetration_axle,worst_wall_force_n,force_axle,saturated_joints,link_contacts,wheels_off_wall,modes{per_axle}")
                .map_err(|e| Failure::input(format!("--csv {}: {e}", path.display())))?;
            Some((path.clone(), w))
        }
    };
    let t0 = std::time::Instant::now();
    let mut tick: u64 = 0;
    while (tick as f64) * dt < limit_s {
        // A drive takes tens of seconds and a search many drives: SIGINT or SIGTERM (the
        // handlers `main` installed) stop it at the next tick, the CSV so far kept.
        if pipesnake_runtime::signals::terminating() {
            return Err(Failure::Failed(anyhow::anyhow!(
                "stopped by a signal {:.2} s into {} (of {limit_s:.1} s)",
                tick as f64 * dt,
                scenario.display()
            )));
        }
        tick += 1;
        let step = loaded.scenario.operator.at(tick as f64 * dt);
        let moving = step.enable && !step.estop;
        report.moving_s += if moving { dt } else { 0.0 };
        let op = Operator {
            head_speed_m_s: if moving { step.head_speed_m_s } else { 0.0 },
            omega_add_rad_s: match (moving, opts.omega_add_rad_s) {
                (false, _) => 0.0,
                (true, Some(w)) => w,
                (true, None) => step.omega_add_rad_s,
            },
        };
        plan = scheduler_step(on, &robot, &plan, &op, &d.regions, &params);
        plan_msg.set_from_control(&plan);
        plan_msg.header.tick = tick;
        physics.observe_plan(&plan_msg);
        targets_msg.set_from_control(&targets(fit, &d.curve, d.contact(), &plan, &robot));
        targets_msg.header.tick = tick;
        targets_msg.braced_yaw = pipesnake_control::joints::braced_yaw_joints(&plan);
        // (Beyond the wheels' speed limit the plant clamps and counts it, as a servo does.)
        for w in &mut targets_msg.wheel_rad_s {
            *w *= motor_gain;
        }
        let servo = physics.cycle(Command::Track(&targets_msg), tick * (dt * 1e9) as u64, dt);
        if physics.failure().is_some() {
            break;
        }
        if let Some(t) = physics.ground_truth() {
            let units = t.units as usize;
            for a in 0..units {
                report.worst_penetration_m = report.worst_penetration_m.max(t.penetration_m[a]);
                report.worst_wheel_force_n = report.worst_wheel_force_n.max(t.contact_force_n[a]);
            }
            report.saturated_ticks += (t.saturated_joints > 0) as u64;
            report.final_head_lag_m = plan.head_s_m - t.head_s_m;
            report.worst_head_lag_m = report.worst_head_lag_m.max(report.final_head_lag_m.abs());
            if let Some((path, w)) = &mut csv {
                use std::io::Write;
                let argmax = |v: &[f64]| {
                    (0..v.len()).fold(0, |best, a| if v[a] > v[best] { a } else { best })
                };
                // Each axle's lag, as the head's: plan arc minus the body's (the arc nearest the
                // axle, searched from the planned one).
                let planned = plan.arcs(robot.link_length_m).axle_s_m;
                let arc = |a: usize| {
                    let p = t.axle_m[a];
                    d.curve.nearest_arc(
                        &pipesnake_control::curve::Vector3::new(p[0], p[1], p[2]),
                        planned[a],
                    )
                };
                let lag = |a: usize| planned[a] - arc(a);
                let across = |a: usize| {
                    let p = t.axle_m[a];
                    let p = pipesnake_control::curve::Vector3::new(p[0], p[1], p[2]);
                    let pose = d
                        .centre_curve
                        .pose_at(d.centre_curve.nearest_arc(&p, planned[a]));
                    let o = pose.rotation.inverse() * (p - pose.position_m);
                    (o.z, o.y)
                };
                let per_axle = (0..units)
                    .map(|a| {
                        let (y, p) = across(a);
                        format!(
                            ",{:.1},{:.4},{:.6},{:.6},{:.4},{:.4},{y:.5},{p:.5}",
                            t.contact_force_n[a],
                            t.slip_m_s[a],
                            arc(a),
                            lag(a),
                            targets_msg.wheel_rad_s[a],
                            servo.wheel[a].load
                        )
                    })
                    .collect::<String>();
                let pa = argmax(&t.penetration_m[..units]);
                let fa = argmax(&t.contact_force_n[..units]);
                writeln!(
                    w,
                    "{:.2},{:.6},{:.6},{:.6},{:.6},{:.6},{pa},{:.1},{fa},{},{},{},{}{per_axle}",
                    tick as f64 * dt,
                    plan.head_s_m,
                    t.head_s_m,
                    plan.head_s_m - t.head_s_m,
                    lag(units - 1),
                    t.penetration_m[pa],
                    t.contact_force_n[fa],
                    t.saturated_joints,
                    physics.plant().link_contacts(),
                    (0..units)
                        .map(|a| physics
                            .plant()
                            .wheels_touching(a)
                            .iter()
                            .filter(|w| !**w)
                            .count())
                        .sum::<usize>(),
                    crate::run::modes_string(&plan_msg)
                )
                .map_err(|e| Failure::Failed(anyhow::anyhow!("--csv {}: {e}", path.display())))?;
            }
        }
        if plan.head_s_m >= d.end_s_m - 1e-9
            && plan.mode[..plan.modules]
                .iter()
                .all(|m| *m == Mode::AntiSlip)
        {
            report.reached_end = true;
            if opts.seconds.is_none() {
                break;
            }
        }
    }
    report.simulated_s = tick as f64 * dt;
    report.plan_travel_m = plan.head_s_m - loaded.scenario.start.head_s_m;
    report.ticks = tick;
    report.wall_s = t0.elapsed().as_secs_f64();
    report.plant_real_time_factor = physics.real_time_factor();
    report.failure = physics.failure();
    if let Some((path, mut w)) = csv {
        use std::io::Write;
        w.flush()
            .map_err(|e| Failure::Failed(anyhow::anyhow!("--csv {}: {e}", path.display())))?;
    }
    Ok(report)
}

/// What [`omega_add`] found for one scenario: every run it made, and the ω_add the scripted
/// operator needs with the belts slipping (the paper's Fig. 18, where the operator added it by
/// ear).
#[derive(Debug, Clone)]
pub struct OmegaAddReport {
    /// The belt slip σ the runs had.
    pub belt_slip: f64,
    /// What the belt model alone predicts on a straight: σ/(1 − σ)·v/r for the script's
    /// largest head speed v, rad/s.
    pub predicted_rad_s: f64,
    /// The same over the whole run: ω_add is added to every wheel all the time the operator
    /// moves, also while the head stands for a module's change of length, so making up for the
    /// belts' loss on the plan's travel D over that time T takes σ/(1 − σ)·D/(r·T), rad/s (from
    /// the run without ω_add).
    pub averaged_rad_s: f64,
    /// The runs, in the order made (the first without ω_add).
    pub runs: Vec<BenchReport>,
    /// The least ω_add in size tried that finished, rad/s (negative where the head ran ahead
    /// without it; `None`: none of the runs did).
    pub needed_rad_s: Option<f64>,
}

/// The least ω_add (in size) a case needs with belt slip σ (`belt_slip`), to
/// `resolution_rad_s`, searched with whole runs of [`drive`]: without ω_add (if that finishes, 0
/// is the answer); then, where the head ended too far *behind*, with the belt model's
/// prediction, doubled until the head's final lag is within `run`'s bound (or until more ω_add
/// no longer takes lag off: then there is no answer); where it ended too far *ahead* (a body
/// that grows longer than its plan, case 6's sag), the same with negative ω_add from the lead
/// spread over the run's moving time, −|Δ|/(r·T) (what the operator of the paper's cases 5 and 6
/// did through its interface); then a bisection of the final lag (monotone in ω_add) between
/// the last ω_add that left the head too far off and the least that did not, until they are one
/// step apart. The figure reported is bracketed by two runs, one step apart, that the report
/// holds; it counts only if that run also finished (too much ω_add runs the head the other way,
/// a wheel into the wall).
pub fn omega_add(
    scenario: &Path,
    config: Option<&Path>,
    belt_slip: f64,
    resolution_rad_s: f64,
    mut each: impl FnMut(&BenchReport),
) -> Result<OmegaAddReport> {
    if !(resolution_rad_s.is_finite() && resolution_rad_s > 0.0) {
        return Err(Failure::input(format!(
            "--resolution {resolution_rad_s}: expected a positive rad/s"
        )));
    }
    let config = load_config(config)?;
    let loaded = Scenario::load(scenario, &config.robot).map_err(Failure::input)?;
    let v = loaded
        .scenario
        .operator
        .steps
        .iter()
        .filter(|s| s.enable && !s.estop)
        .map(|s| s.head_speed_m_s.abs())
        .fold(0.0, f64::max);
    let r_wheel = config.robot.wheel_radius_m;
    let predicted_rad_s = belt_slip / (1.0 - belt_slip) * v / r_wheel;
    let mut runs: Vec<BenchReport> = Vec::new();
    let mut run = |w: f64, runs: &mut Vec<BenchReport>| -> Result<BenchReport> {
        let opts = DriveOptions {
            omega_add_rad_s: Some(w),
            belt_slip: Some(belt_slip),
            ..DriveOptions::default()
        };
        let r = drive(scenario, &config, opts)?;
        each(&r);
        runs.push(r.clone());
        Ok(r)
    };
    let r0 = run(0.0, &mut runs)?;
    let needed_rad_s = search(
        &r0,
        predicted_rad_s,
        r_wheel,
        resolution_rad_s,
        config.robot.wheel_speed_limit_rad_s,
        |w| run(w, &mut runs),
    )?;
    let averaged_rad_s = if r0.moving_s > 0.0 {
        belt_slip / (1.0 - belt_slip) * r0.plan_travel_m / (r_wheel * r0.moving_s)
    } else {
        0.0
    };
    Ok(OmegaAddReport {
        belt_slip,
        predicted_rad_s,
        averaged_rad_s,
        runs,
        needed_rad_s,
    })
}

/// The search of [`omega_add`] after its first run `r0` (without ω_add): `first_behind_rad_s`
/// the first try for a head behind, the lead spread over the moving time, −|Δ|/(r·T), for one
/// ahead; then doubled and bisected on a grid of `resolution_rad_s` within ±`limit_rad_s`, each
/// further run made by `run(ω_add)`. The least ω_add in size whose run finished (0 if `r0` did).
fn search(
    r0: &BenchReport,
    first_behind_rad_s: f64,
    wheel_radius_m: f64,
    resolution_rad_s: f64,
    limit_rad_s: f64,
    mut run: impl FnMut(f64) -> Result<BenchReport>,
) -> Result<Option<f64>> {
    let step = |w: f64| (w / resolution_rad_s).round() as i64;
    let at = |k: i64| k as f64 * resolution_rad_s;
    let bound = r0.head_lag_bound_m;
    // The way ω_add must go: +1 for a head behind, −1 for one ahead; `off(r)` is the lag that
    // way (too far off while above the bound).
    let sign = if r0.final_head_lag_m >= 0.0 {
        1.0
    } else {
        -1.0
    };
    let off = |r: &BenchReport| sign * r.final_head_lag_m;
    let mut finished: Option<f64> = r0.finished().then_some(0.0);
    let mut try_one = |k: i64| -> Result<BenchReport> {
        let w = sign * at(k);
        let r = run(w)?;
        if r.finished() && finished.is_none_or(|f: f64| w.abs() < f.abs()) {
            finished = Some(w);
        }
        Ok(r)
    };
    if !r0.finished() && off(r0) > bound {
        // Steps of the grid, in size: `lo` left the head too far off, `hi` did not.
        let (mut lo, mut hi) = (0i64, None);
        let first_rad_s = if sign > 0.0 {
            first_behind_rad_s
        } else if r0.moving_s > 0.0 {
            off(r0) / (wheel_radius_m * r0.moving_s)
        } else {
            0.0
        };
        let mut k = step(first_rad_s).max(1);
        let mut last_off_m = off(r0);
        for _ in 0..4 {
            if at(k) > limit_rad_s {
                break;
            }
            let r = try_one(k)?;
            if off(&r) <= bound && r.failure.is_none() {
                hi = Some(k);
                break;
            }
            if off(&r) >= last_off_m {
                // More ω_add left the head no nearer (the wheels slip the more): doubling again
                // will not reach the bound; the runs so far say so.
                break;
            }
            last_off_m = off(&r);
            lo = k;
            k *= 2;
        }
        if let Some(mut h) = hi {
            while h - lo > 1 {
                let mid = (lo + h) / 2;
                let r = try_one(mid)?;
                if off(&r) <= bound && r.failure.is_none() {
                    h = mid;
                } else {
                    lo = mid;
                }
            }
        }
    }
    Ok(finished)
}

/// A run's figures on one line, its verdict first.
pub fn figures(r: &BenchReport) -> String {
    format!(
        "{}; head {:.1} mm {} the plan at the end (bound {:.0} mm), {:.1} mm at worst; worst wheel {:.1} mm beyond the wall; {:.0} N worst on one axle; a joint at its torque limit in {} ticks",
        if r.finished() { "finished" } else if r.reached_end { "not finished" } else { "plan not at the end" },
        r.final_head_lag_m.abs() * 1e3,
        if r.final_head_lag_m >= 0.0 { "behind" } else { "ahead of" },
        r.head_lag_bound_m * 1e3,
        r.worst_head_lag_m * 1e3,
        r.worst_penetration_m * 1e3,
        r.worst_wheel_force_n,
        r.saturated_ticks
    )
}

#[cfg(test)]
mod tests {
    //! The ω_add search's logic on a stand-in for the plant: a final lag linear in ω_add (the
    //! plant's own runs are `tests/physics.rs`' and the README's).
    use super::*;

    /// A finished-or-not report of a run whose head ended `lag_m` behind (negative: ahead).
    fn report(w: f64, lag_m: f64) -> BenchReport {
        BenchReport {
            simulated_s: 100.0,
            ticks: 10_000,
            wall_s: 10.0,
            plant_real_time_factor: 10.0,
            reached_end: true,
            failure: None,
            omega_add_rad_s: Some(w),
            final_head_lag_m: lag_m,
            worst_head_lag_m: lag_m.abs(),
            worst_penetration_m: 0.001,
            worst_wheel_force_n: 300.0,
            saturated_ticks: 0,
            plan_travel_m: 2.4,
            moving_s: 100.0,
            head_lag_bound_m: 0.05,
            penetration_bound_m: 0.01,
        }
    }

    /// The search on a plant whose final lag is `lag(ω)`: the answer and the ω_adds tried.
    fn searched(first_behind_rad_s: f64, lag: impl Fn(f64) -> f64) -> (Option<f64>, Vec<f64>) {
        let mut tried = Vec::new();
        let r0 = report(0.0, lag(0.0));
        let found = search(&r0, first_behind_rad_s, 0.0375, 0.01, 10.0, |w| {
            tried.push(w);
            Ok(report(w, lag(w)))
        })
        .unwrap();
        (found, tried)
    }

    #[test]
    fn a_head_behind_gets_the_least_positive_omega_add_that_finishes() {
        // 300 mm behind without, 2 m of lag taken off per rad/s: 0.13 rad/s leaves 40 mm.
        let (found, tried) = searched(0.333, |w| 0.3 - 2.0 * w);
        assert_eq!(found.map(|w| (w * 100.0).round()), Some(13.0), "{tried:?}");
        assert!(
            tried.iter().any(|w| (w * 100.0).round() == 12.0),
            "the step below is in the report: {tried:?}"
        );
    }

    #[test]
    fn a_head_ahead_gets_the_least_negative_omega_add_that_finishes() {
        // Case 6's shape: 163 mm ahead without, a lead of 2 m per rad/s taken back; the first
        // try is the lead over the moving time, −0.163 / (0.0375 · 100) = −0.04 rad/s.
        let (found, tried) = searched(0.0, |w| -0.163 - 2.0 * w);
        assert_eq!(
            tried.first().map(|w| (w * 100.0).round()),
            Some(-4.0),
            "{tried:?}"
        );
        assert_eq!(found.map(|w| (w * 100.0).round()), Some(-6.0), "{tried:?}");
        assert!(tried.iter().all(|w| *w < 0.0), "{tried:?}");
        assert!(
            tried.iter().any(|w| (w * 100.0).round() == -5.0),
            "the step below is in the report: {tried:?}"
        );
    }

    #[test]
    fn a_head_within_its_bound_needs_none_and_more_that_takes_no_lag_off_finds_none() {
        let (found, tried) = searched(0.333, |_| 0.02);
        assert_eq!((found, tried.len()), (Some(0.0), 0));
        // Wheels that slip the more the faster they turn: the lag does not fall, no answer.
        let (found, tried) = searched(0.1, |w| 0.3 + w);
        assert_eq!(found, None, "{tried:?}");
        assert_eq!(
            tried.len(),
            1,
            "stops once more ω_add takes no lag off: {tried:?}"
        );
    }
}
