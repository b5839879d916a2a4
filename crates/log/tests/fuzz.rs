//! Fuzz-style property of the log reader (a fixed budget, proptest's seed): a small valid log,
//! with bytes flipped, cut or appended, is read without a panic — records up to the damage,
//! the damage named — and `decode` of what was read never panics either.

use pipesnake_log::{decode, read, Writer};
use pipesnake_types::messages::{Plan, ServoState};
use proptest::prelude::*;

fn small_log() -> Vec<u8> {
    log_of(20)
}

fn log_of(n: u64) -> Vec<u8> {
    let mut w = Writer::new(
        std::io::Cursor::new(Vec::new()),
        "fuzz",
        "prefix = \"fuzz\"\n",
        "name = \"x\"\n",
    )
    .unwrap();
    let plan = w
        .channel("plan", "pipesnake/Plan/v3", &serde_json::json!({}))
        .unwrap();
    let servo = w
        .channel(
            "servo_state",
            "pipesnake/ServoState/v3",
            &serde_json::json!({}),
        )
        .unwrap();
    for k in 0..n {
        let mut p = Plan {
            modules: 5,
            ..Default::default()
        };
        p.header.tick = k;
        p.head_s_m = k as f64 * 0.001;
        w.message(
            plan,
            k * 10_000_000,
            k,
            serde_json::to_string(&p).unwrap().as_bytes(),
        )
        .unwrap();
        let st = ServoState {
            units: 11,
            ..Default::default()
        };
        w.message(
            servo,
            k * 10_000_000 + 1,
            k,
            serde_json::to_string(&st).unwrap().as_bytes(),
        )
        .unwrap();
    }
    w.finish(&[]).unwrap().into_inner()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn damaged_logs_read_without_panicking(flips in proptest::collection::vec((0usize..100_000, any::<u8>()), 0..8), cut in 0usize..100_000, tail in proptest::collection::vec(any::<u8>(), 0..64)) {
        let mut bytes = small_log();
        for (at, b) in flips {
            let n = bytes.len();
            bytes[at % n] = b;
        }
        bytes.truncate(cut % (bytes.len() + 1) + 8);
        bytes.extend_from_slice(&tail);
        let path = std::env::temp_dir().join(format!("pipesnake-log-fuzz-{}.mcap", std::process::id()));
        std::fs::write(&path, &bytes).unwrap();
        if let Ok((records, _torn)) = read(&path) {
            let _ = decode::<Plan>(&records, "plan");
            let _ = decode::<ServoState>(&records, "servo_state");
        }
        let _ = std::fs::remove_file(&path);
    }
}

/// Every offset of a small log overwritten with a huge little-endian length: whatever field it
/// lands on (a record length, a chunk's sizes), the reader errs or tears and never allocates
/// what the field claims (the mcap crate's own flattener aborted on 2·10¹⁷ bytes).
#[test]
fn a_huge_length_anywhere_is_refused_not_allocated() {
    let good = log_of(2);
    let path =
        std::env::temp_dir().join(format!("pipesnake-log-lengths-{}.mcap", std::process::id()));
    for at in 0..good.len().saturating_sub(8) {
        let mut bytes = good.clone();
        bytes[at..at + 8].copy_from_slice(&0x0300_0000_0000_0000u64.to_le_bytes());
        std::fs::write(&path, &bytes).unwrap();
        let _ = read(&path);
    }
    let _ = std::fs::remove_file(&path);
}
