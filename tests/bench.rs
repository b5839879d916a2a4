//! `pipesnake bench latency` end to end: every variant runs its real pipeline (one process, Unix
//! sockets to a child process, the stack's processes over iceoryx2) and reports every hop. The
//! figures themselves are the benchmark's to report (README), not asserted here; what is asserted
//! is that each variant measured what it claims, tick by tick, and that the link's added delay
//! shows where the README says it does.

use pipesnake_e2e::*;

#[test]
fn bench_latency_measures_every_hop_of_every_variant() {
    let _one = one_at_a_time();
    let dir = temp_dir("bench");
    let json = dir.join("bench.json");
    let out = std::process::Command::new(bin_dir().join("pipesnake"))
        .current_dir(root())
        .args([
            "bench",
            "latency",
            "--duration",
            "2",
            "--rate",
            "500",
            "--json",
        ])
        .arg(&json)
        .arg("--work-dir")
        .arg(dir.join("work"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let names: Vec<&str> = r["variants"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "inproc",
            "uds-unpinned",
            "uds-pinned",
            "iox-event-unpinned",
            "iox-event-pinned",
            "iox-spin-unpinned",
            "iox-spin-pinned",
            "link-event-unpinned+0ms",
            "link-event-unpinned+20ms",
            "link-event-pinned+0ms",
            "link-event-pinned+20ms",
        ]
    );
    let mut across = std::collections::HashMap::new();
    for v in r["variants"].as_array().unwrap() {
        let name = v["name"].as_str().unwrap();
        let plans = v["loss"]["plans"].as_u64().unwrap();
        // 2 s at 500 Hz: 1000 ticks at most (give or take the window's edges); a loaded machine
        // overruns some (the ticker skips rather than bunches them), never most of them.
        assert!((500..=1010).contains(&plans), "{name}: {plans} plans");
        assert_eq!(
            v["loss"]["bench_gaps"], 0,
            "{name}: the bench itself lost messages"
        );
        let hops = v["hops"].as_array().unwrap();
        let linked = name.starts_with("link");
        assert_eq!(hops.len(), if linked { 8 } else { 7 }, "{name}: {hops:?}");
        // Every planned tick is measured on every hop it reached: the counts and the losses
        // account for each other (to a tick or two at the edges of the window).
        let loss = |k: &str| v["loss"][k].as_u64().unwrap() as i64;
        let targeted = plans as i64 - loss("targets_missing");
        let commanded = targeted - loss("commands_missing");
        let expected = [
            plans as i64,
            targeted,
            targeted,
            commanded,
            commanded,
            commanded,
            targeted,
            targeted,
        ];
        // How many arrived is the benchmark's figure, not a pass mark (a loaded machine has
        // lost more than half of an unpinned variant's commands); that some did, and that every
        // lost one is counted, is the test's.
        assert!(commanded > 0, "{name}: no command reached the driver: {v}");
        for (h, want) in hops.iter().zip(expected) {
            let count = h["count"].as_u64().unwrap() as i64;
            assert!(
                (count - want).abs() <= 2,
                "{name} {}: {count} measured, {want} expected: {v}",
                h["hop"]
            );
            let q: Vec<f64> = ["p50_us", "p90_us", "p99_us", "p999_us", "max_us"]
                .iter()
                .map(|k| h[*k].as_f64().unwrap())
                .collect();
            assert!(
                q.windows(2).all(|w| w[0] <= w[1]) && q[0] >= 0.0,
                "{name} {}: {q:?}",
                h["hop"]
            );
            let cdf = h["cdf"].as_array().unwrap();
            assert!(
                cdf.len() > 100 && cdf.last().unwrap()[1] == 1.0,
                "{name}: cdf"
            );
        }
        // Tick by tick the end-to-end time contains the driver's part, so its median does too.
        let p50 = |hop: &str| {
            hops.iter().find(|h| h["hop"] == hop).unwrap()["p50_us"]
                .as_f64()
                .unwrap()
        };
        assert!(
            p50("plan -> command bytes on the port") >= p50("driver: targets in -> command bytes"),
            "{name}"
        );
        if linked {
            // The robot's bound on when a command was made is never later than the making.
            assert!(
                p50("operator input -> joint targets (robot's bound)")
                    >= p50("operator input -> joint targets"),
                "{name}"
            );
            across.insert(name.to_string(), p50("operator input -> joint targets"));
            // The bound is the ping the station answered, older by the ping's way out: with
            // 20 ms each way, about 20 ms later than the making.
            if name.ends_with("+20ms") {
                let slack = p50("operator input -> joint targets (robot's bound)")
                    - p50("operator input -> joint targets");
                assert!((15_000.0..30_000.0).contains(&slack), "{name}: {slack} µs");
            }
        }
    }
    // The proxy's 20 ms each way is in the input's way to the targets once (the command
    // crosses to the robot; nothing waits for an answer): the medians differ by about that.
    for pin in ["unpinned", "pinned"] {
        let (zero, twenty) = (
            across[&format!("link-event-{pin}+0ms")],
            across[&format!("link-event-{pin}+20ms")],
        );
        assert!(
            (15_000.0..30_000.0).contains(&(twenty - zero)),
            "{pin}: +0 ms {zero} µs, +20 ms {twenty} µs"
        );
    }
    assert!(stdout.contains("machine: "), "{stdout}");
}

/// `bench latency --foxglove`: each iceoryx2 variant again beside the live Foxglove server, whose
/// client (in the bench) subscribed to every channel and received them; both measured alike.
#[test]
fn bench_latency_runs_beside_the_live_foxglove_server() {
    let _one = one_at_a_time();
    let dir = temp_dir("benchfx");
    let json = dir.join("bench.json");
    let out = std::process::Command::new(bin_dir().join("pipesnake"))
        .current_dir(root())
        .args([
            "bench",
            "latency",
            "--duration",
            "2",
            "--rate",
            "500",
            "--transport",
            "iox",
            "--wait",
            "event",
            "--pinning",
            "pinned",
            "--foxglove",
            "--json",
        ])
        .arg(&json)
        .arg("--work-dir")
        .arg(dir.join("w"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let v = r["variants"].as_array().unwrap();
    let names: Vec<&str> = v.iter().map(|v| v["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["iox-event-pinned", "iox-event-pinned+foxglove"]);
    assert_eq!(v[0]["foxglove"], serde_json::Value::Null);
    let f = &v[1]["foxglove"];
    // Seven stack topics and four scene topics, and a stream of them.
    assert_eq!(f["channels"], 11, "{f}");
    assert!(f["messages"].as_u64().unwrap() > 1000, "{f}");
    for v in v {
        let kin = v["hops"]
            .as_array()
            .unwrap()
            .iter()
            .find(|h| h["hop"] == "kinematics: plan in -> targets out")
            .unwrap();
        let plans = v["loss"]["plans"].as_u64().unwrap();
        assert!(kin["count"].as_u64().unwrap() + 10 >= plans, "{v}");
    }
}
