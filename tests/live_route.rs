//! Live routes end to end: the planner starts knowing the first straight only, and the scripted
//! operator (the input process) chooses each fitting as it comes into view; the planner judges
//! each choice against where the body is, extends the curve (a new version, kinematics switching
//! at a plan's tick) or refuses with the reason, and holds the robot at the end of what it knows.
//! `replay --verify` judges every choice again.

use pipesnake_e2e::*;
use pipesnake_types::codes::{HoldReason, RouteVerdict};
use pipesnake_types::messages::{Plan, RouteChoice, RouteStatus};
use pipesnake_types::scenario::Scenario;

const SCALE: f64 = 8.0;

fn scenario_file(name: &str) -> std::path::PathBuf {
    root().join(format!("tests/scenarios/{name}.toml"))
}

/// The verdicts of a log's route statuses, each choice once, in order.
fn verdicts(records: &[pipesnake_log::Record]) -> Vec<RouteStatus> {
    let mut seen = std::collections::HashSet::new();
    pipesnake_log::messages::<RouteStatus>(records, "route_status")
        .into_iter()
        .filter(|s| s.choice_stamp_ns != 0 && seen.insert(s.choice_stamp_ns))
        .collect()
}

/// `replay --verify` of the run in `dir`: passes, and judged `choices` again.
fn replays(dir: &std::path::Path, choices: usize) {
    let s = summary(dir);
    let out = pipesnake(&["replay", "--verify", s["log"].as_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains(&format!("{choices} route choices judged again")),
        "{text}"
    );
}

/// A run of `name` (a live route whose operator sees far enough ahead) finishes; each fitting
/// after the first was chosen once in sight, accepted, and its curve version used from the
/// tick the status names; the robot never had to wait at the end of the known route.
fn chosen_live_to_completion(name: &str) {
    let dir = temp_dir(name);
    let path = scenario_file(name);
    let out = finish(start_run(&path, &dir, SCALE));
    let s = summary(&dir);
    assert!(
        out.status.success() && s["finished"] == true,
        "{s}\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let loaded = Scenario::load(&path, &Default::default()).unwrap();
    let sight = loaded.scenario.live_route.unwrap().sight_m;
    let n = loaded.scenario.route.fittings.len();
    assert_eq!(loaded.initially_known(), 1, "only the first straight known");
    let records = log(&dir);
    let plans: Vec<Plan> = pipesnake_log::messages(&records, "plan");
    let choices: Vec<RouteChoice> = pipesnake_log::messages(&records, "route_choice");
    let judged = verdicts(&records);
    assert_eq!(judged.len(), n - 1, "{judged:?}");
    for (k, st) in judged.iter().enumerate() {
        let index = k + 1;
        assert_eq!(st.verdict, RouteVerdict::Accepted as u8, "{}", st.reason());
        assert_eq!(st.known_fittings as usize, index + 1);
        assert_eq!(st.curve_version as usize, index + 1);
        let c = choices
            .iter()
            .find(|c| c.header.stamp_ns == st.choice_stamp_ns)
            .expect("the judged choice is logged");
        assert_eq!(c.fitting().unwrap(), loaded.scenario.route.fittings[index]);
        // Chosen once in sight (the plan the input saw is a tick or two old).
        let first = plans
            .iter()
            .find(|p| p.header.tick + 1 >= st.header.tick)
            .unwrap();
        let start = loaded.fitting_start_s_m(index);
        assert!(
            first.head_s_m + sight >= start - 0.02,
            "fitting {index} chosen at s_h {} before it came into view at {}",
            first.head_s_m,
            start - sight
        );
        // From that tick on, plans name the new curve.
        assert!(plans
            .iter()
            .filter(|p| p.header.tick >= st.header.tick)
            .all(|p| p.curve_version as usize > index));
    }
    assert!(
        plans.iter().all(|p| p.hold != HoldReason::RouteEnd as u8),
        "the robot waited at the end of the known route"
    );
    replays(&dir, n - 1);
}

#[test]
fn case1_with_the_route_chosen_live_runs_to_completion() {
    chosen_live_to_completion("case1-live");
}

#[test]
fn case2_with_the_route_chosen_live_runs_to_completion() {
    chosen_live_to_completion("case2-live");
}

/// The second of two close elbows, seen 5 cm ahead, comes into view with module 1 already in
/// the first: refused as too late with the reason; the robot holds at the end of the route it
/// knows (never beyond it) until the time limit, and the run fails saying why.
#[test]
fn a_late_choice_is_refused_with_its_reason_and_the_robot_holds_at_the_known_end() {
    let dir = temp_dir("late-choice");
    let path = scenario_file("late-choice");
    let out = finish(start_run(&path, &dir, SCALE));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{stdout}");
    let s = summary(&dir);
    assert_eq!(s["finished"], false, "{s}");
    let reason = s["reason"].as_str().unwrap();
    assert!(
        reason.contains("time limit") && reason.contains("end of the known route"),
        "{reason}"
    );
    let loaded = Scenario::load(&path, &Default::default()).unwrap();
    let records = log(&dir);
    let judged = verdicts(&records);
    let late = judged
        .iter()
        .find(|st| st.verdict == RouteVerdict::TooLate as u8)
        .unwrap_or_else(|| panic!("no choice refused as late: {judged:?}"));
    assert_eq!(
        late.known_fittings, 3,
        "the straight between the elbows known"
    );
    assert!(
        late.reason()
            .contains("module 1 is already passing the bend"),
        "{}",
        late.reason()
    );
    // Nothing was accepted after it, and the head never went past the known end.
    assert!(judged
        .iter()
        .all(|st| st.verdict != RouteVerdict::Accepted as u8 || st.known_fittings <= 3));
    let known_end = loaded.fitting_start_s_m(3);
    assert!((late.known_end_s_m - known_end).abs() < 1e-9);
    let plans: Vec<Plan> = pipesnake_log::messages(&records, "plan");
    let furthest = plans.iter().map(|p| p.head_s_m).fold(0.0, f64::max);
    assert!(
        furthest <= known_end + 1e-9,
        "s_h {furthest} past {known_end}"
    );
    // Held there until the run was stopped: from the first plan held at the known end on,
    // every plan holds the robot still at that end (for the route's end; or for what a busy
    // machine or the stack's shutdown adds: the servos a few ticks behind the plan, in their
    // safe state as the stack stops), and the route's end is still the reason in the run's
    // last second.
    let first = plans
        .iter()
        .position(|p| p.hold == HoldReason::RouteEnd as u8)
        .expect("never held at the known end");
    for p in &plans[first..] {
        assert_ne!(p.hold, HoldReason::None as u8, "moving again: {p:?}");
        assert!((p.head_s_m - known_end).abs() < 1e-9, "{p:?}");
    }
    let last_end = plans
        .iter()
        .rposition(|p| p.hold == HoldReason::RouteEnd as u8)
        .unwrap();
    let last = plans[last_end];
    assert!(
        plans.len() - last_end < 100,
        "the last {} plans held for other reasons",
        plans.len() - last_end
    );
    let held: Vec<&Plan> = plans
        .iter()
        .filter(|p| p.hold == HoldReason::RouteEnd as u8)
        .collect();
    assert!(held.iter().all(|p| (p.head_s_m - known_end).abs() < 1e-9));
    let held_s = held.len() as f64 * last.dt_s;
    assert!(held_s > 20.0, "held at the known end for {held_s} s only");
    // The refusal is replayed as it was judged (the resent choices met the same refusal, which
    // the planner does not judge twice).
    replays(&dir, judged.len());
}

/// The planner and the scripted operator in one thread, with no processes: the paper's six
/// cases (`deploy/scenarios/case1..6`) with their routes unknown in advance, each fitting chosen
/// once it is 5 cm ahead (each case then chooses at least one live). Every choice is accepted, the robot never waits at the end of the
/// known route, every case finishes, and tick by tick the scheduler does exactly what it does
/// with the route known from the start (choices in time change nothing).
#[test]
fn every_paper_case_runs_with_its_route_chosen_live_as_with_it_known() {
    use pipesnake_input::route::{RouteView, ScriptedSight};
    use pipesnake_input::{to_command, OperatorSource, Script};
    use pipesnake_planner::{Planner, Servos};
    use pipesnake_types::codes::Source;
    use pipesnake_types::config::StackConfig;
    let config = StackConfig::default();
    for case in 1..=6 {
        let path = root().join(format!("deploy/scenarios/case{case}.toml"));
        let text = std::fs::read_to_string(&path).unwrap();
        let known = Scenario::parse(&text, &path, &config.robot).unwrap();
        let live = Scenario::parse(
            &format!("{text}\n[live_route]\nsight_m = 0.05\n"),
            &path,
            &config.robot,
        )
        .unwrap();
        let n = known.scenario.route.fittings.len();
        let mut a = Planner::new(&config, &known, None).unwrap();
        let mut b = Planner::new(&config, &live, None).unwrap();
        let mut sight = ScriptedSight::new(&live).unwrap();
        let mut script = Script(live.scenario.operator.clone());
        let dt = config.dt_s();
        let limit = (live.scenario.time_limit_s / dt) as u64;
        let (mut accepted, mut finished) = (0, false);
        for tick in 0..limit {
            let t_s = tick as f64 * dt;
            let view = RouteView {
                head_s_m: Some(b.plan().head_s_m),
                status: Some(b.route_status()),
            };
            if let Some(c) = sight.choose(&view, t_s) {
                if let Some(st) = b.choose(&c) {
                    assert_eq!(
                        st.verdict,
                        RouteVerdict::Accepted as u8,
                        "case {case} at {t_s} s: {}",
                        st.reason()
                    );
                    accepted += 1;
                }
            }
            let mut op = to_command(&script.sample(t_s), Source::Script);
            op.header.stamp_ns = 1 + tick;
            let (pa, pb) = (
                a.tick(Some(&op), Ok(()), Servos::Absent),
                b.tick(Some(&op), Ok(()), Servos::Absent),
            );
            assert_ne!(
                pb.hold,
                HoldReason::RouteEnd as u8,
                "case {case} at {t_s} s"
            );
            assert_eq!(
                (a.plan().head_s_m, a.plan().mode, a.plan().length_m),
                (b.plan().head_s_m, b.plan().mode, b.plan().length_m),
                "case {case} at {t_s} s: the live route's schedule differs"
            );
            assert_eq!(pa.finished, pb.finished, "case {case} at {t_s} s");
            if pb.finished != 0 {
                finished = true;
                break;
            }
        }
        assert!(finished, "case {case} did not finish");
        eprintln!(
            "case {case}: {accepted} of {n} fittings chosen live, finished at {:.2} s",
            b.plan().tick as f64 * dt
        );
        assert_eq!(accepted, n - live.initially_known(), "case {case}");
        assert_eq!(b.known_fittings(), &known.scenario.route.fittings[..]);
    }
}
