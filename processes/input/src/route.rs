//! The operator's choices of a live route's next fitting. Two choosers, as the two operators:
//! the scenario's scripted operator sees each fitting of the pipe once the head is within
//! `[live_route] sight_m` of its start (the head camera's view, in arc), and the gamepad's menu
//! of pre-designed fittings, cycled and confirmed with buttons. Either sends its confirmed
//! choice again every [`RESEND_S`] until the planner's route status knows the fitting: the link
//! may drop a sample, and a choice is idempotent (it names its place in the route).

use pipesnake_control::route::Fitting;
use pipesnake_types::codes::RouteVerdict;
use pipesnake_types::messages::{RouteChoice, RouteStatus};
use pipesnake_types::scenario::LoadedScenario;

/// A confirmed choice is sent again this often (scenario seconds) until the route knows it.
pub const RESEND_S: f64 = 0.5;

/// What the operator sees of the route: where the head is and the planner's route status.
#[derive(Debug, Clone, Copy, Default)]
pub struct RouteView {
    /// The head's arc s_h from the newest plan, m (`None` before the first).
    pub head_s_m: Option<f64>,
    /// The newest route status.
    pub status: Option<RouteStatus>,
}

/// Resending a confirmed choice until the route status knows it (the gamepad's menu, the
/// scripted operator and `pipesnake view`'s buttons share it).
#[derive(Debug, Default)]
pub struct Pending {
    choice: Option<(RouteChoice, f64)>,
    /// The refusal last said (verdict, reason), so it is said once.
    said: Option<(u8, String)>,
}

impl Pending {
    /// Sends `c` at the next [`Pending::due`] and again until the route knows it; a refusal
    /// of an earlier choice is said again if it recurs.
    pub fn confirm(&mut self, c: RouteChoice) {
        self.choice = Some((c, f64::NEG_INFINITY));
        self.said = None;
    }

    /// The fitting (its index in the route) waiting to be known, if any.
    pub fn waiting(&self) -> Option<u32> {
        self.choice.map(|(c, _)| c.index)
    }

    /// The choice to send now, if any: a new one at once, a pending one every [`RESEND_S`].
    pub fn due(&mut self, status: &RouteStatus, t_s: f64) -> Option<RouteChoice> {
        let (c, sent) = self.choice?;
        if status.known_fittings > c.index {
            self.choice = None;
            return None;
        }
        let refused = status.verdict != RouteVerdict::Accepted as u8
            && status.verdict != RouteVerdict::None as u8;
        if refused && status.known_fittings == c.index {
            let now = (status.verdict, status.reason());
            if self.said.as_ref() != Some(&now) {
                tracing::warn!(
                    fitting = c.index,
                    "the planner refused the choice: {}",
                    now.1
                );
                self.said = Some(now);
            }
        }
        (t_s - sent >= RESEND_S || t_s < sent).then(|| {
            self.choice = Some((c, t_s));
            c
        })
    }
}

/// The scripted operator's eyes: the pipe as the scenario lists it, each fitting chosen once
/// the head is within sight of its start.
#[derive(Debug)]
pub struct ScriptedSight {
    fittings: Vec<Fitting>,
    starts_s_m: Vec<f64>,
    sight_m: f64,
    pending: Pending,
}

impl ScriptedSight {
    /// For `scenario`; `None` when its route is known from the start or a person chooses.
    pub fn new(scenario: &LoadedScenario) -> Option<ScriptedSight> {
        let live = scenario.scenario.live_route.filter(|l| l.scripted)?;
        let fittings = scenario.scenario.route.fittings.clone();
        Some(ScriptedSight {
            starts_s_m: (0..fittings.len())
                .map(|k| scenario.fitting_start_s_m(k))
                .collect(),
            fittings,
            sight_m: live.sight_m,
            pending: Pending::default(),
        })
    }

    /// The choice to send at scenario time `t_s`, if any.
    pub fn choose(&mut self, view: &RouteView, t_s: f64) -> Option<RouteChoice> {
        let (Some(head), Some(status)) = (view.head_s_m, view.status.as_ref()) else {
            return None;
        };
        let next = status.known_fittings as usize;
        let pending_for = self.pending.choice.map(|(c, _)| c.index as usize);
        if pending_for != Some(next)
            && next < self.fittings.len()
            && head + self.sight_m >= self.starts_s_m[next]
        {
            tracing::info!(
                fitting = next,
                head_s_m = head,
                "the scripted operator sees the next fitting"
            );
            let c = RouteChoice::of(next as u32, &self.fittings[next]);
            self.pending.confirm(c);
        }
        self.pending.due(status, t_s)
    }
}

/// The gamepad's menu of pre-designed fittings: a selection cycled with two buttons and
/// confirmed with a third.
#[derive(Debug)]
pub struct Menu {
    items: Vec<Fitting>,
    selected: usize,
    /// A confirm press not yet turned into a choice (it needs the route status).
    confirm: bool,
    /// A selection change not yet shown.
    shown: bool,
    pending: Pending,
}

impl Menu {
    /// A menu of `items` (at least one: the config checks it), the first selected.
    pub fn new(items: Vec<Fitting>) -> Menu {
        Menu {
            items,
            selected: 0,
            confirm: false,
            shown: false,
            pending: Pending::default(),
        }
    }

    /// The selected fitting.
    pub fn selected(&self) -> Fitting {
        self.items[self.selected]
    }

    /// One press of the next (`+1`) or previous (`-1`) button.
    pub fn cycle(&mut self, step: isize) {
        let n = self.items.len() as isize;
        self.selected = (self.selected as isize + step).rem_euclid(n) as usize;
        self.shown = false;
        tracing::info!(selected = ?self.selected(), "route menu");
    }

    /// One press of the confirm button.
    pub fn press_confirm(&mut self) {
        self.confirm = true;
    }

    /// The message to send at scenario time `t_s`: a confirmed choice (for the fitting after
    /// those the route knows), its resend, or the new selection to show.
    pub fn choose(&mut self, view: &RouteView, t_s: f64) -> Option<RouteChoice> {
        let status = view.status.as_ref()?;
        if std::mem::take(&mut self.confirm) {
            let c = RouteChoice::of(status.known_fittings, &self.selected());
            tracing::info!(fitting = c.index, choice = ?self.selected(), "route choice confirmed");
            self.pending.confirm(c);
            self.shown = true;
        }
        if let Some(c) = self.pending.due(status, t_s) {
            return Some(c);
        }
        (!std::mem::replace(&mut self.shown, true)).then(|| RouteChoice {
            confirmed: 0,
            ..RouteChoice::of(status.known_fittings, &self.selected())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipesnake_types::scenario::Scenario;
    use std::path::Path;

    fn case1_live(sight_m: f64) -> LoadedScenario {
        let text = format!(
            "name = \"t\"\n[route]\ninner_diameter_m = 0.203\nfittings = [{{ type = \"straight\", length_m = 2.0 }}, {{ type = \"elbow\", angle_rad = 1.5707963267948966, radius_m = 0.15, direction_rad = 0.0 }}, {{ type = \"straight\", length_m = 1.0 }}]\n[start]\nhead_s_m = 1.4\n[[operator.steps]]\nat_s = 0.0\nhead_speed_m_s = 0.05\n[live_route]\nsight_m = {sight_m}\n"
        );
        Scenario::parse(&text, Path::new("t.toml"), &Default::default()).unwrap()
    }

    fn status(known: u32, verdict: RouteVerdict, reason: &str) -> RouteStatus {
        let mut s = RouteStatus {
            known_fittings: known,
            verdict: verdict as u8,
            live: 1,
            ..Default::default()
        };
        s.set_reason(reason);
        s
    }

    #[test]
    fn the_scripted_operator_chooses_each_fitting_once_in_sight_and_resends_until_known() {
        let sc = case1_live(0.5);
        assert_eq!(
            sc.initially_known(),
            1,
            "the elbow at 2.0 m is out of sight from 1.4 m"
        );
        let mut eye = ScriptedSight::new(&sc).unwrap();
        let at = |head: f64, st: RouteStatus| RouteView {
            head_s_m: Some(head),
            status: Some(st),
        };
        let known1 = status(1, RouteVerdict::None, "");
        assert!(
            eye.choose(&at(1.45, known1), 1.0).is_none(),
            "2.0 m is not in sight"
        );
        let c = eye
            .choose(&at(1.5, known1), 2.0)
            .expect("in sight at 1.5 m");
        assert_eq!((c.index, c.confirmed), (1, 1));
        assert_eq!(c.fitting().unwrap(), sc.scenario.route.fittings[1]);
        assert!(
            eye.choose(&at(1.5, known1), 2.2).is_none(),
            "resent every 0.5 s"
        );
        let again = eye.choose(&at(1.5, known1), 2.5).expect("resent");
        assert_eq!(again.index, 1);
        let known2 = status(2, RouteVerdict::Accepted, "");
        assert!(
            eye.choose(&at(1.6, known2), 3.0).is_none(),
            "known: not sent again"
        );
        // The last straight starts at the elbow's end on the contact line.
        let end = sc.fitting_start_s_m(2);
        assert!(eye.choose(&at(end - 0.51, known2), 3.5).is_none());
        let c = eye
            .choose(&at(end - 0.49, known2), 4.0)
            .expect("the straight in sight");
        assert_eq!(c.index, 2);
        assert!(eye
            .choose(&at(1.8, status(3, RouteVerdict::Accepted, "")), 5.0)
            .is_none());
        assert!(eye
            .choose(&at(3.0, status(3, RouteVerdict::Accepted, "")), 9.0)
            .is_none());
        let whole = case1_live(1e3);
        assert_eq!(whole.initially_known(), 3);
        assert!(ScriptedSight::new(
            &Scenario::parse(
                &std::fs::read_to_string(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/../../tests/scenarios/case1-short.toml"
                ))
                .unwrap(),
                Path::new("c.toml"),
                &Default::default()
            )
            .unwrap()
        )
        .is_none());
        // A live route a person chooses: the scripted operator only drives.
        let person = Scenario::parse(
            &std::fs::read_to_string(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../tests/scenarios/case1-live.toml"
            ))
            .unwrap()
            .replace("sight_m = 0.3\n", "sight_m = 0.3\nscripted = false\n"),
            Path::new("p.toml"),
            &Default::default(),
        )
        .unwrap();
        assert_eq!(person.initially_known(), 1);
        assert!(ScriptedSight::new(&person).is_none());
    }

    #[test]
    fn the_menu_shows_a_selection_and_confirms_the_next_fitting_until_the_route_knows_it() {
        let items = vec![
            Fitting::Straight { length_m: 1.0 },
            Fitting::Straight { length_m: 2.0 },
        ];
        let mut m = Menu::new(items.clone());
        let view = |known: u32| RouteView {
            head_s_m: Some(1.0),
            status: Some(status(known, RouteVerdict::None, "")),
        };
        assert!(
            m.choose(&RouteView::default(), 0.0).is_none(),
            "no status yet"
        );
        let shown = m
            .choose(&view(1), 0.0)
            .expect("the first selection is shown");
        assert_eq!(shown.confirmed, 0);
        m.cycle(-1);
        assert_eq!(m.selected(), items[1], "wraps around");
        let shown = m.choose(&view(1), 0.1).unwrap();
        assert_eq!((shown.confirmed, shown.fitting().unwrap()), (0, items[1]));
        assert!(m.choose(&view(1), 0.2).is_none(), "nothing new");
        m.press_confirm();
        let c = m.choose(&view(1), 0.3).unwrap();
        assert_eq!((c.confirmed, c.index), (1, 1));
        let refused = RouteView {
            head_s_m: Some(1.0),
            status: Some(status(1, RouteVerdict::TooLate, "too late: module 1")),
        };
        assert!(m.choose(&refused, 0.5).is_none());
        assert_eq!(m.choose(&refused, 0.8).map(|c| c.index), Some(1), "resent");
        assert!(m.choose(&view(2), 1.5).is_none(), "known now");
    }
}
