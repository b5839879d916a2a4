// Throwaway analysis (not committed): per-joint residuals of the posture fit on a physics log.
use pipesnake_control::fit::Fit;
use pipesnake_control::joints::targets;
use pipesnake_control::scheduler::Mode;
use pipesnake_log::{decode, read};
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::{GroundTruth, Plan, ServoState};
use pipesnake_types::scenario::Scenario;
use std::collections::HashMap;
use std::path::Path;

fn main() {
    let path = std::env::args().nth(1).unwrap();
    let (records, _) = read(Path::new(&path)).unwrap();
    let pipesnake_log::Record::Meta {
        config, scenario, ..
    } = &records[0]
    else {
        panic!()
    };
    let cfg: StackConfig = toml::from_str(config).unwrap();
    let loaded = Scenario::parse(scenario, Path::new("s"), &cfg.robot).unwrap();
    let robot = loaded.robot;
    let d = &loaded.designed;
    let fit: Fit = cfg.kinematics.fit;
    let plans: Vec<Plan> = decode(&records, "plan").unwrap();
    let ss: Vec<ServoState> = decode(&records, "servo_state").unwrap();
    let gt: Vec<GroundTruth> = decode(&records, "ground_truth").unwrap();
    let pl: HashMap<u64, Plan> = plans.iter().map(|p| (p.header.tick, *p)).collect();
    let gtm: HashMap<u64, GroundTruth> = gt.iter().map(|g| (g.header.tick, *g)).collect();
    let n = robot.units();
    let every: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(200);
    for s in ss.iter().step_by(every) {
        let t = s.header.tick;
        let (Some(p), Some(g)) = (pl.get(&t), gtm.get(&t)) else {
            continue;
        };
        let plan = p.to_control().unwrap();
        let lag = plan.head_s_m - g.head_s_m;
        let at = |l: f64| {
            let mut q = plan;
            q.head_s_m -= l;
            targets(fit, &d.curve, d.curve_contact_offset_m, &q, &robot)
        };
        let (m0, mt) = (at(0.0), at(lag));
        let modes: String = plan.mode[..plan.modules]
            .iter()
            .map(|m| match m {
                Mode::Normal => 'N',
                Mode::AntiSlip => 'A',
                _ => 't',
            })
            .collect();
        // joints of normal-mode modules: pitch 2j-1..2j+1 (1-based) and yaw 2j, 2j+1; module j 1-based
        let mut use_y = [false; 16];
        let mut use_p = [false; 16];
        for j in 1..=plan.modules {
            if plan.mode[j - 1] == Mode::Normal {
                for pj in [2 * j - 1, 2 * j, 2 * j + 1] {
                    if pj <= n - 1 {
                        use_p[pj - 1] = true;
                    }
                }
                for yj in [2 * j, 2 * j + 1] {
                    if yj <= n {
                        use_y[yj - 1] = true;
                    }
                }
            }
        }
        let cost = |l: f64| {
            let m = at(l);
            let (mut dd, mut dm, mut mm) = (0.0, 0.0, 0.0);
            for u in 0..n {
                if use_y[u] {
                    let d = s.yaw[u].position_rad - m0.yaw_rad[u];
                    let x = m.yaw_rad[u] - m0.yaw_rad[u];
                    dd += d * d;
                    dm += d * x;
                    mm += x * x;
                }
                if u + 1 < n && use_p[u] {
                    let d = s.pitch[u].position_rad - m0.pitch_rad[u];
                    let x = m.pitch_rad[u] - m0.pitch_rad[u];
                    dd += d * d;
                    dm += d * x;
                    mm += x * x;
                }
            }
            let c = match std::env::var("C") {
                Ok(v) => v.parse().unwrap(),
                Err(_) => {
                    if mm > 1e-12 {
                        (dm / mm).clamp(0.0, 1.0)
                    } else {
                        0.0
                    }
                }
            };
            (dd - 2.0 * c * dm + c * c * mm, c)
        };
        let mut best = (f64::INFINITY, 0.0, 0.0);
        for k in 0..=80 {
            let l = -0.2 + k as f64 * 0.005;
            let (c, g) = cost(l);
            if c < best.0 {
                best = (c, l, g);
            }
        }
        let (c0, _) = cost(0.0);
        if std::env::var("SUMMARY").is_ok() {
            println!(
                "{t} {:.1} {:.1} {:.2} {:.4} {:.4} {modes}",
                lag * 1e3,
                best.1 * 1e3,
                best.2,
                best.0.sqrt(),
                c0.sqrt()
            );
            continue;
        }
        let mut line = format!(
            "t{t} lag{:.0}mm est{:.0}mm c{:.2} {modes} |",
            lag * 1e3,
            best.1 * 1e3,
            best.2
        );
        for u in 0..n {
            line += &format!(
                " y{}:{:+.0}/{:+.0}/{:+.0}",
                u + 1,
                (s.yaw[u].position_rad - m0.yaw_rad[u]) * 1e3,
                (s.yaw[u].position_rad - mt.yaw_rad[u]) * 1e3,
                s.yaw[u].load * 100.0
            );
        }
        line += " |";
        for u in 0..n - 1 {
            line += &format!(
                " p{}:{:+.0}/{:+.0}/{:+.0}",
                u + 1,
                (s.pitch[u].position_rad - m0.pitch_rad[u]) * 1e3,
                (s.pitch[u].position_rad - mt.pitch_rad[u]) * 1e3,
                s.pitch[u].load * 100.0
            );
        }
        println!("{line}");
    }
}
