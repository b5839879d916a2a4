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
