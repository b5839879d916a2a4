//! `pipesnake plot`: figures of a run in the paper's spirit, each as SVG and PNG — the mode of
//! every module over time (Figs. 15–17: one band per module, coloured by mode), the time integral
//! of ω_add (Figs. 18, 20), the joint-angle targets, the tracking error and wheel penetration,
//! and the robot's shape in the pipe at several instants (side and top views); for a run on the
//! physics plant also what the plant pushed back with (the head's lag behind the plan, the worst
//! wall force on one axle's wheels, the joints at their torque limit) — and, from a
//! `bench latency` report, the latency distribution of every hop by variant.
//!
//! Text is drawn with DejaVu Sans (Debian's fonts-dejavu-core), or the font given.

use anyhow::{anyhow, bail, Context, Result};
use pipesnake_control::scheduler::Mode;
use pipesnake_log::{decode, read};
use pipesnake_types::codes::Backend;
use pipesnake_types::messages::{GroundTruth, JointTargets, Plan};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/local/share/fonts/DejaVuSans.ttf",
];

/// Registers the font plotters draws text with (once per process).
fn font(path: Option<&Path>) -> Result<()> {
    static DONE: std::sync::OnceLock<std::result::Result<(), String>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        let candidates: Vec<PathBuf> = match path {
            Some(p) => vec![p.to_path_buf()],
            None => FONT_PATHS.iter().map(PathBuf::from).collect(),
        };
        let Some((p, bytes)) = candidates.iter().find_map(|p| std::fs::read(p).ok().map(|b| (p, b))) else {
            return Err(format!(
                "no font for the figures' text: looked for {}; install fonts-dejavu-core or pass --font PATH",
                candidates.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
            ));
        };
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{}: not a usable TrueType/OpenType font", p.display()))
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

/// Colour of a mode (anti-slip, extending, normal, contracting).
pub fn mode_colour(m: Mode) -> RGBColor {
    match m {
        Mode::AntiSlip => RGBColor(214, 39, 40),
        Mode::Extending => RGBColor(255, 157, 0),
        Mode::Normal => RGBColor(31, 119, 180),
        Mode::Contracting => RGBColor(44, 160, 44),
    }
}

const MODES: [(Mode, &str); 4] = [
    (Mode::AntiSlip, "anti-slip"),
    (Mode::Extending, "extending"),
    (Mode::Normal, "normal"),
    (Mode::Contracting, "contracting"),
];

/// Draws the body into `<dir>/<name>.svg` and `<dir>/<name>.png` (the same drawing code on
/// both backends); evaluates to both paths.
macro_rules! both {
    ($dir:expr, $name:expr, $size:expr, |$root:ident| $body:block) => {{
        let svg = $dir.join(format!("{}.svg", $name));
        let png = $dir.join(format!("{}.png", $name));
        {
            let $root = SVGBackend::new(&svg, $size).into_drawing_area();
            $root.fill(&WHITE).map_err(e)?;
            let draw = || -> Result<()> {
                let $root = &$root;
                $body
            };
            draw()?;
            $root
                .present()
                .map_err(|err| anyhow!("{}: {err}", svg.display()))?;
        }
        {
            let $root = BitMapBackend::new(&png, $size).into_drawing_area();
            $root.fill(&WHITE).map_err(e)?;
            let draw = || -> Result<()> {
                let $root = &$root;
                $body
            };
            draw()?;
            $root
                .present()
                .map_err(|err| anyhow!("{}: {err}", png.display()))?;
        }
        vec![svg, png]
    }};
}

fn e<E: std::fmt::Display>(x: E) -> anyhow::Error {
    anyhow!("drawing: {x}")
}

/// Two time series, blue and red, in one chart: the shape of the ω_add and tracking figures.
fn series<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    y_desc: &str,
    t_end: f64,
    (lo, hi): (f64, f64),
    series: &[(&str, &[(f64, f64)])],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let mut c = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end.max(1e-3), lo..hi)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("time (s)")
        .y_desc(y_desc)
        .draw()
        .map_err(e)?;
    for (&(label, points), colour) in series
        .iter()
        .zip([BLUE, RED, GREEN, MAGENTA].iter().cycle())
    {
        let colour = *colour;
        c.draw_series(LineSeries::new(
            points.iter().copied(),
            colour.stroke_width(2),
        ))
        .map_err(e)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    }
    c.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(e)?;
    Ok(())
}

/// `plant.svg`/`.png`: three panels over time from the physics plant's ground truth — the head's
/// lag behind the plan of the same tick (mm; negative: ahead), the worst normal force of the
/// wall on one axle's wheels (N), and how many joints were at their torque limit.
fn plant_figure(
    out: &Path,
    plans: &[Plan],
    truth: &[GroundTruth],
    t_end: f64,
) -> Result<Vec<PathBuf>> {
    let dt = plans[0].dt_s;
    // The plan's head: s_h plus the link-wise shift's slide (0 module-wise).
    let plan_head: std::collections::HashMap<u64, f64> = plans
        .iter()
        .map(|p| (p.header.tick, p.head_s_m + p.shift_m))
        .collect();
    let t = |g: &GroundTruth| g.header.tick as f64 * dt;
    let lag_mm: Vec<(f64, f64)> = truth
        .iter()
        .filter_map(|g| {
            plan_head
                .get(&g.header.tick)
                .map(|s| (t(g), (s - g.head_s_m) * 1e3))
        })
        .collect();
    let force_n: Vec<(f64, f64)> = truth
        .iter()
        .map(|g| {
            let n = g.units as usize;
            (
                t(g),
                g.contact_force_n[..n].iter().cloned().fold(0.0, f64::max),
            )
        })
        .collect();
    let saturated: Vec<(f64, f64)> = truth
        .iter()
        .map(|g| (t(g), g.saturated_joints as f64))
        .collect();
    let range = |v: &[(f64, f64)]| {
        let (lo, hi) = v
            .iter()
            .fold((0.0f64, 1.0f64), |(l, h), (_, y)| (l.min(*y), h.max(*y)));
        (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
    };
    Ok(both!(out, "plant", (1000, 900), |root| {
        let panels = root.split_evenly((3, 1));
        series(
            &panels[0],
            "Physics plant: the head's lag behind the plan",
            "mm",
            t_end,
            range(&lag_mm),
            &[("plan − body (mm; negative: ahead)", &lag_mm)],
        )?;
        series(
            &panels[1],
            "Worst normal force of the wall on one axle's wheels",
            "N",
            t_end,
            range(&force_n),
            &[("worst axle (N)", &force_n)],
        )?;
        series(
            &panels[2],
            "Joints at their torque limit",
            "joints",
            t_end,
            range(&saturated),
            &[("at the limit", &saturated)],
        )
    }))
}

/// A mode stretch of one module: (module, start s, end s, mode).
pub type Band = (usize, f64, f64, Mode);

/// The mode bands of every module over time, from the plans (time = tick × dt).
pub fn mode_bands(plans: &[Plan]) -> Vec<Band> {
    let mut out: Vec<Band> = vec![];
    let Some(first) = plans.first() else {
        return out;
    };
    let m = first.modules as usize;
    let mut open: Vec<Option<(f64, Mode)>> = vec![None; m];
    let mut last_t = 0.0;
    for p in plans {
        let t = p.header.tick as f64 * p.dt_s;
        last_t = t;
        for (j, o) in open.iter_mut().enumerate() {
            let Some(mode) = Mode::from_u8(p.mode[j]) else {
                continue;
            };
            match *o {
                Some((_, cur)) if cur == mode => {}
                Some((t0, cur)) => {
                    out.push((j, t0, t, cur));
                    *o = Some((t, mode));
                }
                None => *o = Some((t, mode)),
            }
        }
    }
    for (j, o) in open.iter().enumerate() {
        if let Some((t0, cur)) = o {
            out.push((j, *t0, last_t, *cur));
        }
    }
    out
}

/// Figures of the run logged at `log` into `out`; returns the files written.
pub fn run_figures(log: &Path, out: &Path, font_path: Option<&Path>) -> Result<Vec<PathBuf>> {
    font(font_path)?;
    let (records, torn) = read(log).map_err(|err| anyhow!("{}: {err}", log.display()))?;
    if let Some(t) = torn {
        eprintln!("warning: {t} (plotting what precedes it)");
    }
    let bad = |e: String| anyhow!("{}: {e}", log.display());
    let plans: Vec<Plan> = decode(&records, "plan").map_err(bad)?;
    let targets: Vec<JointTargets> = decode(&records, "joint_targets").map_err(bad)?;
    let truth: Vec<GroundTruth> = decode(&records, "ground_truth").map_err(bad)?;
    if plans.is_empty() {
        bail!("{}: no plans to plot", log.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let t_of = |tick: u64| tick as f64 * plans[0].dt_s;
    let t_end = t_of(plans.last().unwrap().header.tick);
    let m = plans[0].modules as usize;
    let mut files = vec![];

    // Modes (Figs. 15–17).
    let bands = mode_bands(&plans);
    files.extend(both!(out, "modes", (1000, 90 + 50 * m as u32), |root| {
        let mut c = ChartBuilder::on(root)
            .caption("Mode of each module", ("sans-serif", 22))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(90)
            .build_cartesian_2d(0.0..t_end.max(1e-3), 0.0..m as f64)
            .map_err(e)?;
        c.configure_mesh()
            .disable_y_mesh()
            .y_labels(m)
            .y_label_formatter(&|y| format!("module {}", m - (*y as usize).min(m - 1)))
            .x_desc("time (s)")
            .draw()
            .map_err(e)?;
        for (j, t0, t1, mode) in &bands {
            // Module 1 (the head's) on top.
            let y = (m - 1 - j) as f64;
            c.draw_series(std::iter::once(Rectangle::new(
                [(*t0, y + 0.15), (*t1, y + 0.85)],
                mode_colour(*mode).filled(),
            )))
            .map_err(e)?;
        }
        for (mode, name) in MODES {
            c.draw_series(std::iter::once(Rectangle::new(
                [(0.0, -1.0), (0.0, -1.0)],
                mode_colour(mode).filled(),
            )))
            .map_err(e)?
            .label(name)
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 14, y + 5)], mode_colour(mode).filled())
            });
        }
        c.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
        Ok(())
    }));

    // ∫ω_add dt (Figs. 18, 20).
    // With the position loop on, the operator's ω_add and the loop's apart (Fig. 18 for both).
    let looped = plans.iter().any(|p| p.position.state != 0);
    let parts: &[(&str, fn(&Plan) -> f64)] = if looped {
        &[
            ("operator", |p| p.position.omega_add_operator_rad_s),
            ("loop", |p| p.position.omega_add_auto_rad_s),
        ]
    } else {
        &[("", |p| p.omega_add_rad_s)]
    };
    let mut curves: Vec<(String, Vec<(f64, f64)>)> = vec![];
    for (name, of) in parts {
        let sep = if name.is_empty() { "" } else { " " };
        let (mut acc, mut integral, mut omega) = (0.0, vec![], vec![]);
        for p in &plans {
            acc += of(p) * p.dt_s;
            integral.push((t_of(p.header.tick), acc));
            omega.push((t_of(p.header.tick), of(p)));
        }
        curves.push((format!("∫ω_add dt{sep}{name} (rad)"), integral));
        curves.push((format!("ω_add{sep}{name} (rad/s)"), omega));
    }
    let (lo, hi) = curves
        .iter()
        .flat_map(|(_, c)| c.iter())
        .fold((0.0f64, 0.0f64), |(lo, hi), (_, v)| {
            (lo.min(*v), hi.max(*v))
        });
    let labelled: Vec<(&str, &[(f64, f64)])> = curves
        .iter()
        .map(|(n, c)| (n.as_str(), c.as_slice()))
        .collect();
    files.extend(both!(out, "omega_add", (1000, 400), |root| {
        series(
            root,
            "Additional wheel speed ω_add and its time integral",
            "rad/s, rad",
            t_end,
            (lo - 0.1, hi + 0.1),
            &labelled,
        )
    }));

    // The position loop's estimate of the body's lag against the plant's ground truth.
    if looped {
        let body: std::collections::HashMap<u64, f64> =
            truth.iter().map(|g| (g.header.tick, g.head_s_m)).collect();
        let (mut estimated, mut actual) = (vec![], vec![]);
        for p in plans.iter().filter(|p| p.position.source != 0) {
            let r = &p.position;
            estimated.push((t_of(p.header.tick), r.lag_m * 1e3));
            if let Some(b) = body.get(&r.servo_tick) {
                actual.push((t_of(p.header.tick), (r.plan_head_s_m - b) * 1e3));
            }
        }
        let (lo, hi) = estimated
            .iter()
            .chain(&actual)
            .fold((0.0f64, 0.0f64), |(lo, hi), (_, v)| {
                (lo.min(*v), hi.max(*v))
            });
        files.extend(both!(out, "position", (1000, 400), |root| {
            series(
                root,
                "The body's lag behind its plan: the position loop's estimate and the plant's truth",
                "mm",
                t_end,
                (lo - 1.0, hi + 1.0),
                &[("estimated (mm)", &estimated), ("ground truth (mm)", &actual)],
            )
        }));
    }

    // Joint-angle targets.
    if let Some(first) = targets.first() {
        let n = first.units as usize;
        let (lo, hi) = targets.iter().fold((0.0f64, 0.0f64), |(lo, hi), t| {
            let it = t.yaw_rad[..n].iter().chain(&t.pitch_rad[..n - 1]);
            it.fold((lo, hi), |(lo, hi), v| (lo.min(*v), hi.max(*v)))
        });
        files.extend(both!(out, "joints", (1000, 600), |root| {
            let areas = root.split_evenly((2, 1));
            for (k, (area, name)) in areas
                .iter()
                .zip(["yaw φ_i,d (rad)", "pitch ψ_i,d (rad)"])
                .enumerate()
            {
                let mut c = ChartBuilder::on(area)
                    .caption(format!("Joint targets: {name}"), ("sans-serif", 18))
                    .margin(8)
                    .x_label_area_size(30)
                    .y_label_area_size(50)
                    .build_cartesian_2d(0.0..t_end.max(1e-3), (lo - 0.05)..(hi + 0.05))
                    .map_err(e)?;
                c.configure_mesh().x_desc("time (s)").draw().map_err(e)?;
                let count = if k == 0 { n } else { n - 1 };
                for i in 0..count {
                    let colour = Palette99::pick(i).to_rgba();
                    c.draw_series(LineSeries::new(
                        targets.iter().map(|t| {
                            (
                                t_of(t.header.tick),
                                if k == 0 { t.yaw_rad[i] } else { t.pitch_rad[i] },
                            )
                        }),
                        colour,
                    ))
                    .map_err(e)?;
                }
            }
            Ok(())
        }));
    }

    // Tracking error and penetration (simulator ground truth).
    if !truth.is_empty() {
        let rows: Vec<(f64, f64, f64)> = truth
            .iter()
            .map(|g| {
                let pen = g.penetration_m[..g.units as usize]
                    .iter()
                    .cloned()
                    .fold(f64::NEG_INFINITY, f64::max);
                (t_of(g.header.tick), g.tracking_error_m * 1e3, pen * 1e3)
            })
            .collect();
        let hi = rows.iter().fold(1.0f64, |h, (_, a, b)| h.max(*a).max(*b));
        let lo = rows.iter().fold(0.0f64, |l, (_, _, b)| l.min(*b));
        let tracking_mm: Vec<(f64, f64)> = rows.iter().map(|(t, a, _)| (*t, *a)).collect();
        let penetration_mm: Vec<(f64, f64)> = rows.iter().map(|(t, _, b)| (*t, *b)).collect();
        files.extend(both!(out, "tracking", (1000, 400), |root| {
            series(
                root,
                "Tracking error of normal-mode joints and worst wheel penetration",
                "mm",
                t_end,
                (lo - 1.0, hi * 1.1),
                &[
                    ("tracking error (mm)", &tracking_mm),
                    (
                        "worst penetration (mm; negative: clearance)",
                        &penetration_mm,
                    ),
                ],
            )
        }));

        // The physics plant: what pushed back, tick by tick.
        if truth.iter().any(|g| g.plant == Backend::Physics as u8) {
            files.extend(plant_figure(out, &plans, &truth, t_end)?);
        }

        // The robot's shape at six instants: side (x–z) and top (x–y) views, axles coloured by
        // the mode of their module, the head's path as the curve followed.
        let picks: Vec<&GroundTruth> = (0..6).map(|k| &truth[(truth.len() - 1) * k / 5]).collect();
        let plan_at = |tick: u64| {
            plans
                .iter()
                .rev()
                .find(|p| p.header.tick <= tick)
                .unwrap_or(&plans[0])
        };
        let path: Vec<[f64; 3]> = truth.iter().step_by(10).map(|g| g.head_m).collect();
        let all = truth.iter().flat_map(|g| {
            g.axle_m[..g.units as usize]
                .iter()
                .copied()
                .chain([g.head_m])
        });
        let (mut mn, mut mx) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in all {
            for a in 0..3 {
                mn[a] = mn[a].min(p[a]);
                mx[a] = mx[a].max(p[a]);
            }
        }
        files.extend(both!(out, "shape", (1200, 700), |root| {
            let (side, top) = root.split_horizontally(600);
            for (area, (a, b), name) in [
                (&side, (0, 2), "side view (x–z)"),
                (&top, (0, 1), "top view (x–y)"),
            ] {
                let span = (mx[a] - mn[a]).max(mx[b] - mn[b]) + 0.1;
                let mut c = ChartBuilder::on(area)
                    .caption(format!("Robot in the pipe, {name}"), ("sans-serif", 18))
                    .margin(10)
                    .x_label_area_size(30)
                    .y_label_area_size(50)
                    .build_cartesian_2d(
                        (mn[a] - 0.05)..(mn[a] + span),
                        (mn[b] - 0.05)..(mn[b] + span),
                    )
                    .map_err(e)?;
                c.configure_mesh()
                    .x_desc("m")
                    .y_desc("m")
                    .draw()
                    .map_err(e)?;
                c.draw_series(LineSeries::new(
                    path.iter().map(|p| (p[a], p[b])),
                    BLACK.mix(0.3).stroke_width(6),
                ))
                .map_err(e)?;
                for g in &picks {
                    let plan = plan_at(g.header.tick);
                    let n = g.units as usize;
                    let pts: Vec<(f64, f64)> = std::iter::once(g.head_m)
                        .chain(g.axle_m[..n].iter().copied())
                        .map(|p| (p[a], p[b]))
                        .collect();
                    c.draw_series(LineSeries::new(pts.clone(), BLACK.stroke_width(1)))
                        .map_err(e)?;
                    for (i, p) in pts.iter().enumerate().skip(1) {
                        // Axle i sits on pitch joint i; module j spans pitch joints 2j−1..2j+1:
                        // colour axle i by module ⌈i/2⌉ (its front end or middle).
                        let module = (i.div_ceil(2)).clamp(1, m) - 1;
                        let colour = Mode::from_u8(plan.mode[module])
                            .map(mode_colour)
                            .unwrap_or(RGBColor(0, 0, 0));
                        c.draw_series(std::iter::once(Circle::new(*p, 4, colour.filled())))
                            .map_err(e)?;
                    }
                    c.draw_series(std::iter::once(Text::new(
                        format!("{:.0} s", t_of(g.header.tick)),
                        (g.head_m[a], g.head_m[b]),
                        ("sans-serif", 13),
                    )))
                    .map_err(e)?;
                }
            }
            Ok(())
        }));
    }
    Ok(files)
}

/// Latency distributions of a `bench latency` report (one panel per hop, one line per variant).
pub fn bench_figures(report: &Path, out: &Path, font_path: Option<&Path>) -> Result<Vec<PathBuf>> {
    font(font_path)?;
    let text =
        std::fs::read_to_string(report).with_context(|| format!("reading {}", report.display()))?;
    let r: pipesnake_bench::Report = serde_json::from_str(&text)
        .map_err(|err| anyhow!("{}: not a bench latency report: {err}", report.display()))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let hops = pipesnake_bench::HOPS;
    Ok(both!(out, "latency", (1400, 1200), |root| {
        let areas = root.split_evenly((4, 2));
        for (area, hop) in areas.iter().zip(hops) {
            let max = r
                .variants
                .iter()
                .flat_map(|v| v.hops.iter().filter(|h| h.hop == hop).map(|h| h.p999_us))
                .fold(1.0f64, f64::max);
            let mut c = ChartBuilder::on(area)
                .caption(hop, ("sans-serif", 15))
                .margin(6)
                .x_label_area_size(30)
                .y_label_area_size(45)
                .build_cartesian_2d((0.05f64..max * 1.5).log_scale(), 0.0..1.0)
                .map_err(e)?;
            c.configure_mesh()
                .x_desc("µs (log)")
                .y_desc("fraction ≤")
                .draw()
                .map_err(e)?;
            for (k, v) in r.variants.iter().enumerate() {
                let Some(h) = v.hops.iter().find(|h| h.hop == hop) else {
                    continue;
                };
                let colour = Palette99::pick(k).to_rgba();
                c.draw_series(LineSeries::new(
                    h.cdf.iter().map(|(us, f)| (us.max(0.05), *f)),
                    colour.stroke_width(2),
                ))
                .map_err(e)?
                .label(v.name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2))
                });
            }
            c.configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .label_font(("sans-serif", 11))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(e)?;
        }
        Ok(())
    }))
}
