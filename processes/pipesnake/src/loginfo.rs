//! `pipesnake log info|echo LOG`: what a recorded run holds — topics, counts, rates, duration and
//! gaps (recounted from sequence numbers, so a torn log without the logger's summary is covered
//! too) — and one topic's messages as JSON lines, for `jq` and the like. Both decode every
//! message of the stack's topics by its type and check it (ranges, codes) first: a bad one is an
//! error naming topic, message and tick, never a silent count or a line passed on.

use anyhow::{anyhow, bail, Result};
use pipesnake_log::{decode, read, Record};
use pipesnake_types::messages::{
    Checked, GroundTruth, Health, JointTargets, OperatorCommand, Plan, RouteChoice, RouteStatus,
    ServoState, TargetCurve,
};
use pipesnake_types::names::Topic;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// One topic of a log.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TopicInfo {
    /// Topic leaf name.
    pub topic: String,
    /// Messages.
    pub messages: u64,
    /// Messages per second of log time.
    pub rate_hz: f64,
    /// Messages missing, from sequence numbers (per publisher).
    pub gaps: u64,
    /// Times a publisher's sequence started over (a restarted process).
    pub restarts: u64,
}

/// A log's overview.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Info {
    /// Stack prefix of the run.
    pub prefix: String,
    /// First to last message, s.
    pub duration_s: f64,
    /// Topics in name order.
    pub topics: Vec<TopicInfo>,
    /// Whether the logger's clean-stop summary is present.
    pub clean_stop: bool,
    /// Where the file was torn, if it was.
    pub torn: Option<String>,
    /// Channels that are not the stack's topics (the Foxglove scene: `pipesnake_scene`), with
    /// their schemas and counts.
    pub other_channels: Vec<pipesnake_log::ChannelInfo>,
}

/// Decodes and checks every message on `topic` by the type of this stack's topic of that name.
fn check_topic(records: &[Record], topic: &str, path: &Path) -> Result<()> {
    fn all<T: serde::de::DeserializeOwned + Checked>(
        records: &[Record],
        topic: &str,
    ) -> Result<(), String> {
        decode::<T>(records, topic).map(|_| ())
    }
    let r = match Topic::ALL.iter().find(|t| t.leaf() == topic) {
        Some(Topic::Operator) => all::<OperatorCommand>(records, topic),
        Some(Topic::Plan) => all::<Plan>(records, topic),
        Some(Topic::Curve) => all::<TargetCurve>(records, topic),
        Some(Topic::JointTargets) => all::<JointTargets>(records, topic),
        Some(Topic::ServoState) => all::<ServoState>(records, topic),
        Some(Topic::GroundTruth) => all::<GroundTruth>(records, topic),
        Some(Topic::Health) => all::<Health>(records, topic),
        Some(Topic::RouteChoice) => all::<RouteChoice>(records, topic),
        Some(Topic::RouteStatus) => all::<RouteStatus>(records, topic),
        None => Err(format!(
            "topic `{topic}` is not one of this stack's: {}",
            Topic::ALL.map(|t| t.leaf()).join(", ")
        )),
    };
    r.map_err(|e| anyhow!("{}: {e}", path.display()))
}

/// Reads the log at `path` and summarises it.
pub fn info(path: &Path) -> Result<Info> {
    let (records, torn) = read(path).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let mut seen = std::collections::BTreeSet::new();
    for r in &records {
        if let Record::Message { topic, .. } = r {
            if seen.insert(topic.as_str()) {
                check_topic(&records, topic, path)?;
            }
        }
    }
    let mut prefix = String::new();
    let mut clean_stop = false;
    // (topic) -> (count, first, last, per-source last seq, gaps, restarts)
    struct Acc {
        n: u64,
        first: u64,
        last: u64,
        seq: BTreeMap<u64, u64>,
        gaps: u64,
        restarts: u64,
    }
    let mut acc: BTreeMap<String, Acc> = BTreeMap::new();
    for r in &records {
        match r {
            Record::Meta { prefix: p, .. } => prefix.clone_from(p),
            Record::Summary { .. } => clean_stop = true,
            Record::Message { topic, log_ns, msg } => {
                let a = acc.entry(topic.clone()).or_insert(Acc {
                    n: 0,
                    first: *log_ns,
                    last: *log_ns,
                    seq: BTreeMap::new(),
                    gaps: 0,
                    restarts: 0,
                });
                a.n += 1;
                a.first = a.first.min(*log_ns);
                a.last = a.last.max(*log_ns);
                // Health comes from every process, each with its own sequence.
                // Checked above: every message has its header.
                let (header, process) = pipesnake_log::header_of(msg).ok_or_else(|| {
                    anyhow!("{}: a {topic} message without a header", path.display())
                })?;
                let source = process.unwrap_or(0) as u64;
                let seq = header.seq;
                let last = a.seq.entry(source).or_insert(0);
                if seq <= *last {
                    a.restarts += 1;
                } else if *last != 0 {
                    a.gaps += seq - *last - 1;
                }
                *last = seq;
            }
        }
    }
    let first = acc.values().map(|a| a.first).min().unwrap_or(0);
    let last = acc.values().map(|a| a.last).max().unwrap_or(0);
    let duration_s = last.saturating_sub(first) as f64 / 1e9;
    let topics = acc
        .into_iter()
        .map(|(topic, a)| TopicInfo {
            topic,
            messages: a.n,
            rate_hz: if a.last > a.first {
                (a.n - 1) as f64 / ((a.last - a.first) as f64 / 1e9)
            } else {
                0.0
            },
            gaps: a.gaps,
            restarts: a.restarts,
        })
        .collect();
    let other_channels = pipesnake_log::channels(path)
        .map_err(|e| anyhow!("{}: {e}", path.display()))?
        .into_iter()
        .filter(|c| c.message_encoding != "json")
        .collect();
    Ok(Info {
        prefix,
        duration_s,
        topics,
        clean_stop,
        torn,
        other_channels,
    })
}

/// Prints an [`Info`].
pub fn print_info(path: &Path, i: &Info) {
    println!("log       {}", path.display());
    println!("prefix    {}", i.prefix);
    println!("duration  {:.3} s", i.duration_s);
    println!(
        "end       {}",
        match (&i.torn, i.clean_stop) {
            (Some(t), _) => format!("torn: {t}"),
            (None, true) => "clean stop (logger summary present)".into(),
            (None, false) => "no logger summary (the logger did not stop cleanly)".into(),
        }
    );
    println!(
        "{:<16} {:>10} {:>10} {:>8} {:>9}",
        "topic", "messages", "rate Hz", "gaps", "restarts"
    );
    for t in &i.topics {
        println!(
            "{:<16} {:>10} {:>10.1} {:>8} {:>9}",
            t.topic, t.messages, t.rate_hz, t.gaps, t.restarts
        );
    }
    for c in &i.other_channels {
        println!(
            "{:<16} {:>10}   {} ({})",
            c.topic, c.messages, c.schema, c.message_encoding
        );
    }
}

/// Prints the messages of `topic` as JSON lines (at most `limit`).
pub fn echo(path: &Path, topic: &str, limit: Option<usize>) -> Result<()> {
    let (records, torn) = read(path).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    if Topic::ALL.iter().any(|t| t.leaf() == topic) {
        // Nothing is printed from a log with a bad message on the topic.
        check_topic(&records, topic, path)?;
    }
    let mut known = std::collections::BTreeSet::new();
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut n = 0;
    for r in &records {
        if let Record::Message { topic: t, msg, .. } = r {
            known.insert(t.as_str());
            if t == topic && limit.is_none_or(|l| n < l) {
                out.write_all(msg.get().as_bytes())?;
                out.write_all(b"\n")?;
                n += 1;
            }
        }
    }
    out.flush()?;
    if n == 0 && !known.contains(topic) {
        bail!(
            "{}: no topic `{topic}`; the log has: {}",
            path.display(),
            known.into_iter().collect::<Vec<_>>().join(", ")
        );
    }
    if let Some(t) = torn {
        eprintln!("warning: {t}");
    }
    Ok(())
}
