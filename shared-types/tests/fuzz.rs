//! Fuzz-style properties of the loaders (a fixed budget of cases, proptest's own seed, so a
//! failure prints the input that broke it): the shipped config and every shipped scenario,
//! each number replaced by a hostile one or bytes cut and spliced, never panic — every input
//! is either accepted (and then designs a route) or refused with the file and the field named.

use pipesnake_types::config::StackConfig;
use pipesnake_types::scenario::Scenario;
use proptest::prelude::*;
use std::path::Path;

fn shipped(rel: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)).unwrap()
}

/// Numbers that break arithmetic: zero, signs, extremes, non-finite, integer edges.
const HOSTILE: [&str; 14] = [
    "0",
    "-1",
    "1e308",
    "-1e308",
    "1e-300",
    "nan",
    "inf",
    "-inf",
    "18446744073709551615",
    "-9223372036854775808",
    "4294967296",
    "0.0000001",
    "\"x\"",
    "[]",
];

/// `text` with its `k`-th numeric literal (mod their count) replaced by `with`.
fn replace_number(text: &str, k: usize, with: &str) -> String {
    let spans: Vec<(usize, usize)> = {
        let b = text.as_bytes();
        let mut v = vec![];
        let mut i = 0;
        while i < b.len() {
            let starts = (b[i].is_ascii_digit() || b[i] == b'-')
                && (i == 0 || matches!(b[i - 1], b' ' | b'=' | b'[' | b','));
            if starts {
                let j = (i + 1..b.len())
                    .find(|&j| {
                        !(b[j].is_ascii_alphanumeric() || matches!(b[j], b'.' | b'-' | b'+' | b'_'))
                    })
                    .unwrap_or(b.len());
                v.push((i, j));
                i = j;
            } else {
                i += 1;
            }
        }
        v
    };
    if spans.is_empty() {
        return text.to_string();
    }
    let (a, b) = spans[k % spans.len()];
    format!("{}{}{}", &text[..a], with, &text[b..])
}

fn splice(text: &str, at: usize, cut: usize, insert: &str) -> String {
    let mut b = text.as_bytes().to_vec();
    let at = at % (b.len() + 1);
    let end = (at + cut).min(b.len());
    b.splice(at..end, insert.bytes());
    String::from_utf8_lossy(&b).into_owned()
}

const FILES: [&str; 7] = [
    "deploy/stack.toml",
    "deploy/scenarios/case1.toml",
    "deploy/scenarios/case2.toml",
    "deploy/scenarios/case3.toml",
    "deploy/scenarios/case4.toml",
    "deploy/scenarios/case5.toml",
    "deploy/scenarios/case6.toml",
];

fn load(file: &str, text: &str) {
    let origin = Path::new(file);
    if file.ends_with("stack.toml") {
        if let Err(e) = StackConfig::parse(text, origin, Path::new("/")) {
            assert!(e.to_string().contains(file), "{e}");
        }
    } else {
        let robot = StackConfig::default().robot;
        match Scenario::parse(text, origin, &robot) {
            Ok(s) => assert!(s.designed.end_s_m.is_finite() && s.designed.end_s_m > 0.0),
            Err(e) => assert!(e.to_string().contains(file), "{e}"),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn a_hostile_number_anywhere_is_accepted_or_named(f in 0..FILES.len(), k in 0usize..200, h in 0..HOSTILE.len()) {
        let text = replace_number(&shipped(FILES[f]), k, HOSTILE[h]);
        load(FILES[f], &text);
    }

    #[test]
    fn cut_and_spliced_bytes_are_accepted_or_named(f in 0..FILES.len(), at in 0usize..4000, cut in 0usize..40, insert in "[\\[\\]=\"\\n a-z0-9.#]{0,12}") {
        let text = splice(&shipped(FILES[f]), at, cut, &insert);
        load(FILES[f], &text);
    }
}

#[test]
fn the_mutations_reach_the_loaders_checks() {
    // Not vacuous: hostile numbers get refused by name, and some mutated files still load.
    let (mut refused, mut accepted) = (0, 0);
    for f in FILES {
        for k in 0..40 {
            let text = replace_number(&shipped(f), k, "-1");
            assert_ne!(text, shipped(f));
            let robot = StackConfig::default().robot;
            let ok = if f.ends_with("stack.toml") {
                StackConfig::parse(&text, Path::new(f), Path::new("/")).is_ok()
            } else {
                Scenario::parse(&text, Path::new(f), &robot).is_ok()
            };
            if ok {
                accepted += 1
            } else {
                refused += 1
            }
        }
    }
    assert!(
        refused > 100 && accepted > 0,
        "refused {refused}, accepted {accepted}"
    );
}
