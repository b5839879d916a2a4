//! Where a spinning hop's time goes: one iceoryx2 hop of a `Plan` between two processes, the
//! subscriber busy-polling on its own core, with the publisher's `send` timed separately.
//! `cargo run --release -p pipesnake-runtime --example hop` (it starts its own subscriber).

use pipesnake_runtime::{realtime, Ipc};
use pipesnake_types::messages::Plan;
use pipesnake_types::monotonic_ns;
use std::time::Duration;

fn pct(mut v: Vec<u64>, name: &str) {
    v.sort_unstable();
    let q = |p: f64| v[((v.len() - 1) as f64 * p) as usize] as f64 / 1e3;
    println!(
        "{name:<44} p50 {:7.2} µs  p90 {:7.2}  p99 {:7.2}  max {:8.2}",
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0)
    );
}

fn main() -> anyhow::Result<()> {
    let prefix = format!("hop{}", std::process::id());
    let n = 5000;
    if std::env::args().nth(1).as_deref() == Some("sub") {
        let prefix = std::env::args().nth(2).unwrap();
        realtime::apply(Some(1), 0, false);
        let ipc = Ipc::new(&prefix, "sub")?;
        let mut sub = ipc.subscriber::<Plan>(2)?;
        let (mut seen, mut has, mut recv) = (vec![], vec![], vec![]);
        while seen.len() < n {
            let t0 = monotonic_ns();
            if sub.has_samples()? {
                let t1 = monotonic_ns();
                let mut got = None;
                sub.drain(|p| got = Some(p.header.stamp_ns))?;
                let t2 = monotonic_ns();
                if let Some(stamp) = got {
                    seen.push(t1 - stamp);
                    recv.push(t2 - t1);
                }
            } else {
                has.push(monotonic_ns() - t0);
            }
        }
        pct(seen, "stamp -> has_samples() true (the hop)");
        pct(
            has.split_off(has.len() / 2),
            "has_samples() call, when false",
        );
        pct(recv, "drain (receive + copy)");
        return Ok(());
    }
    realtime::apply(Some(0), 0, false);
    let ipc = Ipc::new(&prefix, "pub")?;
    let mut publisher = ipc.publisher::<Plan>()?;
    let mut child = std::process::Command::new(std::env::current_exe()?)
        .args(["sub", &prefix])
        .spawn()?;
    std::thread::sleep(Duration::from_millis(500));
    let mut send = vec![];
    for tick in 0..(n as u64 + 200) {
        let mut p = Plan::default();
        p.header.tick = tick;
        let t0 = monotonic_ns();
        publisher.send(&p)?;
        send.push(monotonic_ns() - t0);
        std::thread::sleep(Duration::from_millis(1));
        if child.try_wait()?.is_some() {
            break;
        }
    }
    pct(send, "publisher send() whole (loan, copy, send, notify)");
    child.wait()?;
    Ok(())
}
