//! `pipesnake view` in headless Chromium (Debian's `chromium`; `deploy/setup.sh --test` installs
//! it): the page loads, follows a running scenario (its tick advances between two loads), and a
//! screenshot shows the pipe and the robot in its mode colours. Also from a recorded log.

use pipesnake_e2e::*;
use std::io::BufRead;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const CHROMIUM: &str = "/usr/bin/chromium";

fn chromium(url: &str, extra: &[&str], profile: &std::path::Path) -> String {
    assert!(
        std::path::Path::new(CHROMIUM).exists(),
        "{CHROMIUM} is missing: ./deploy/setup.sh --test installs Debian's chromium"
    );
    let out = Command::new(CHROMIUM)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--window-size=1500,600",
            "--virtual-time-budget=1500",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(url)
        .output()
        .expect("running chromium");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The number in `<td id="tick">N</td>` of a dumped page.
fn tick_of(dom: &str) -> u64 {
    let at = dom
        .find("id=\"tick\">")
        .unwrap_or_else(|| panic!("no tick in the page: {dom}"))
        + 10;
    dom[at..].split('<').next().unwrap().parse().unwrap()
}

/// Starts `pipesnake view` with `args` on a free port; returns it and its address.
fn start_view(args: &[&str]) -> (Child, String) {
    let mut child = Command::new(bin_dir().join("pipesnake"))
        .arg("view")
        .args(args)
        .args(["--port", "0"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line.trim().rsplit(' ').next().unwrap().to_string();
    assert!(url.starts_with("http://127.0.0.1:"), "{line}");
    (child, url)
}

fn stop(mut child: Child) {
    kill(child.id() as i32, libc::SIGINT);
    let _ = child.wait();
}

/// Pixels of a PNG equal to `rgb` (within 8 per channel).
fn count(png_path: &std::path::Path, rgb: [u8; 3]) -> usize {
    let mut reader = png::Decoder::new(std::fs::File::open(png_path).unwrap())
        .read_info()
        .unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let px = info.color_type.samples();
    buf[..info.buffer_size()]
        .chunks(px)
        .filter(|c| (0..3).all(|k| c[k].abs_diff(rgb[k]) <= 8))
        .count()
}

#[test]
fn the_view_follows_a_running_scenario_in_chromium() {
    let dir = temp_dir("view-live");
    let run = start_run(&scenario("case1"), &dir, 2.0);
    let prefix = prefix(&dir);
    wait_for_head(&prefix, 1.96, Duration::from_secs(60));
    let config = dir.join("stack.toml");
    let (view, url) = start_view(&["--config", config.to_str().unwrap()]);
    let first = tick_of(&chromium(&url, &["--dump-dom"], &dir.join("profile1")));
    std::thread::sleep(Duration::from_secs(2));
    let second = tick_of(&chromium(&url, &["--dump-dom"], &dir.join("profile2")));
    assert!(
        first > 0 && second > first + 50,
        "the page's tick went {first} -> {second}"
    );
    let shot = dir.join("view.png");
    chromium(
        &url,
        &[&format!("--screenshot={}", shot.display())],
        &dir.join("profile3"),
    );
    stop(view);
    kill(run.id() as i32, libc::SIGINT);
    let _ = finish(run);
    // The pipe (#cfcfcf) fills a good part of the views; the robot's axles are drawn in their
    // modules' colours (anti-slip red at least, the rear modules at this point) and its present
    // posture in black.
    assert!(
        count(&shot, [0xcf, 0xcf, 0xcf]) > 20_000,
        "no pipe in the screenshot"
    );
    assert!(
        count(&shot, [0xd6, 0x27, 0x28]) > 200,
        "no anti-slip axles in the screenshot"
    );
    assert!(
        count(&shot, [0, 0, 0]) > 200,
        "no present posture in the screenshot"
    );
}

#[test]
fn the_view_replays_a_log() {
    let dir = temp_dir("view-log");
    let out = finish(start_run(&scenario("case2"), &dir, 8.0));
    assert!(out.status.success());
    let log = summary(&dir)["log"].as_str().unwrap().to_string();
    let (view, url) = start_view(&["--log", &log, "--speed", "50"]);
    std::thread::sleep(Duration::from_secs(3));
    let dom = chromium(&url, &["--dump-dom"], &dir.join("profile"));
    stop(view);
    assert!(tick_of(&dom) > 1000, "{dom}");
    assert!(dom.contains("(ended)") && dom.contains("case2"), "{dom}");
}

/// One raw HTTP request on a new connection; the whole response.
fn http(addr: &str, request: &[u8]) -> String {
    use std::io::{Read, Write};
    let mut c = std::net::TcpStream::connect(addr).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let _ = c.write_all(request);
    let mut out = String::new();
    let _ = c.read_to_string(&mut out);
    out
}

#[test]
fn idle_and_oversized_clients_do_not_hold_up_the_view() {
    let dir = temp_dir("view-limits");
    let out = finish(start_run(&scenario("case2"), &dir, 8.0));
    assert!(out.status.success());
    let log = summary(&dir)["log"].as_str().unwrap().to_string();
    let (view, url) = start_view(&["--log", &log, "--speed", "50"]);
    // Stopped even when an assertion fails (an orphan would hold the test's output open).
    struct Stop(Option<Child>);
    impl Drop for Stop {
        fn drop(&mut self) {
            if let Some(c) = self.0.take() {
                stop(c);
            }
        }
    }
    let _view = Stop(Some(view));
    let addr = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    // Ten connections that never send a byte.
    let idle: Vec<std::net::TcpStream> = (0..10)
        .map(|_| std::net::TcpStream::connect(&addr).unwrap())
        .collect();
    std::thread::sleep(Duration::from_millis(100));
    let t0 = std::time::Instant::now();
    let state = http(&addr, b"GET /state HTTP/1.1\r\n\r\n");
    let took = t0.elapsed();
    assert!(
        state.starts_with("HTTP/1.1 200") && state.contains("\"tick\""),
        "{state}"
    );
    assert!(
        took < Duration::from_millis(1500),
        "/state took {took:?} behind idle clients"
    );
    // A request line of 1 MB: refused after the cap, not kept.
    let mut huge = b"GET /".to_vec();
    huge.extend(std::iter::repeat(b'a').take(1 << 20));
    let refused = http(&addr, &huge);
    assert!(
        refused.starts_with("HTTP/1.1 414"),
        "{}",
        &refused[..refused.len().min(200)]
    );
    drop(idle);
}

/// The body of `GET path` from the view at `addr`, parsed.
fn get_json(addr: &str, path: &str) -> serde_json::Value {
    let r = http(addr, format!("GET {path} HTTP/1.1\r\n\r\n").as_bytes());
    let body = r.split("\r\n\r\n").nth(1).unwrap_or_else(|| panic!("{r}"));
    serde_json::from_str(body).unwrap_or_else(|e| panic!("GET {path}: {e}: {r}"))
}

/// `/state` once `what` holds of it, within 60 s.
fn state_when(
    addr: &str,
    what: &str,
    holds: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let mut last = serde_json::Value::Null;
    for _ in 0..600 {
        last = get_json(addr, "/state");
        if holds(&last) {
            return last;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("never {what}: last /state {last}")
}

/// A live route chosen by a person with the view's buttons: the robot waits at the end of the
/// first straight, the page offers the config's menu, a press of the elbow extends the route
/// and the robot moves on, a press of the last straight completes the pipe, and the run
/// finishes with both choices judged again by `replay --verify`. Bad presses get their errors.
#[test]
fn a_person_chooses_the_live_route_with_the_views_buttons() {
    let dir = temp_dir("view-choose");
    let run = start_run(&root().join("tests/scenarios/view-choose.toml"), &dir, 4.0);
    prefix(&dir);
    let config = dir.join("stack.toml");
    let (view, url) = start_view(&["--config", config.to_str().unwrap()]);
    let addr = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    let held = state_when(&addr, "held at the end of the known route", |s| {
        s["hold_name"] == "end of the known route"
    });
    assert_eq!(held["route"]["known_fittings"], 1, "{held}");
    assert!(held["can_choose"] == true, "{held}");
    let head = held["head_s_m"].as_f64().unwrap();
    assert!(
        (1.9..=2.0).contains(&head),
        "held at s_h = {head}, not at the route's end 2 m"
    );
    let dom = chromium(&url, &["--dump-dom"], &dir.join("profile"));
    assert!(dom.contains("next: elbow 90° R0.15 m toward 0°"), "{dom}");

    let menu = get_json(&addr, "/menu");
    let item = |want: serde_json::Value| {
        menu.as_array()
            .unwrap()
            .iter()
            .position(|f| *f == want)
            .unwrap_or_else(|| panic!("{want} not in the menu {menu}"))
    };
    let elbow = item(
        serde_json::json!({"type": "elbow", "angle_rad": std::f64::consts::FRAC_PI_2,
        "radius_m": 0.15, "direction_rad": 0.0}),
    );
    let straight = item(serde_json::json!({"type": "straight", "length_m": 2.0}));
    let post = |q: &str| {
        http(
            &addr,
            format!("POST /choose?{q} HTTP/1.1\r\nContent-Length: 0\r\n\r\n").as_bytes(),
        )
    };
    let bad = post("item=99");
    assert!(
        bad.starts_with("HTTP/1.1 400") && bad.contains("menu item"),
        "{bad}"
    );
    let get = http(&addr, b"GET /choose?item=0 HTTP/1.1\r\n\r\n");
    assert!(get.starts_with("HTTP/1.1 405"), "{get}");

    let sent = post(&format!("item={elbow}"));
    assert!(sent.starts_with("HTTP/1.1 202"), "{sent}");
    let moved = state_when(&addr, "moving on into the elbow", |s| {
        s["route"]["known_fittings"] == 2 && s["hold"] == 0 && s["head_s_m"].as_f64() > Some(2.05)
    });
    assert_eq!(moved["route"]["verdict"], "accepted", "{moved}");
    assert!(moved["curve_version"].as_u64() >= Some(2), "{moved}");
    let sent = post(&format!("item={straight}"));
    assert!(sent.starts_with("HTTP/1.1 202"), "{sent}");
    state_when(&addr, "knowing the whole pipe", |s| {
        s["route"]["known_fittings"] == 3
    });
    let out = finish(run);
    stop(view);
    let s = summary(&dir);
    assert!(out.status.success() && s["finished"] == true, "{s}");
    let replay = pipesnake(&["replay", "--verify", s["log"].as_str().unwrap()]);
    let text = String::from_utf8_lossy(&replay.stdout);
    assert!(
        replay.status.success() && text.contains("2 route choices judged again"),
        "{text}"
    );
}
