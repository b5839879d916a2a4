//! The logger's file format: JSON lines, one record per message, so that any tool reads it and
//! a killed logger leaves every line it flushed readable. The first record is the run's
//! metadata (config and scenario text); each message record carries its topic, the time it was
//! logged and the message itself with its header (sequence numbers make gaps visible); the last
//! record of a clean stop is a summary with the gaps counted per topic.
//! (MCAP output for Foxglove is the logging issue's; this format is what replay reads today.)

#![warn(missing_docs)]

use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};
use std::path::Path;

/// One line of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Record {
    /// The run's metadata (first line).
    Meta {
        /// Stack prefix.
        prefix: String,
        /// The stack config, as text.
        config: String,
        /// The scenario, as text (empty if none).
        scenario: String,
    },
    /// A message.
    Message {
        /// Topic leaf name.
        topic: String,
        /// When the logger received it, CLOCK_MONOTONIC ns.
        log_ns: u64,
        /// The message (JSON of the fixed-layout payload).
        msg: serde_json::Value,
    },
    /// The end of a clean stop.
    Summary {
        /// (topic, messages, gaps, publisher restarts).
        topics: Vec<(String, u64, u64, u64)>,
    },
}

/// Writes records as JSON lines.
pub struct Writer<W: Write> {
    out: std::io::BufWriter<W>,
}

impl<W: Write> Writer<W> {
    /// Wraps `out`.
    pub fn new(out: W) -> Self {
        Writer {
            out: std::io::BufWriter::with_capacity(1 << 16, out),
        }
    }

    /// Appends a record.
    pub fn write(&mut self, r: &Record) -> std::io::Result<()> {
        serde_json::to_writer(&mut self.out, r)?;
        self.out.write_all(b"\n")
    }

    /// Flushes buffered records to the file.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    /// The underlying writer.
    pub fn get_mut(&mut self) -> &mut W {
        self.out.get_mut()
    }
}

/// Reads every complete record of a log (a torn last line, as a killed logger may leave, is
/// reported as the error of the second element, with everything before it returned).
pub fn read(path: &Path) -> std::io::Result<(Vec<Record>, Option<String>)> {
    let f = std::fs::File::open(path)?;
    let mut out = Vec::new();
    for (k, line) in std::io::BufReader::new(f).lines().enumerate() {
        let line = line?;
        if line.is_empty() {
            continue;
        }
        match serde_json::from_str::<Record>(&line) {
            Ok(r) => out.push(r),
            Err(e) => {
                return Ok((
                    out,
                    Some(format!("{}: line {}: {e}", path.display(), k + 1)),
                ))
            }
        }
    }
    Ok((out, None))
}

/// The messages of one topic in a log, decoded.
pub fn messages<T: serde::de::DeserializeOwned>(records: &[Record], topic: &str) -> Vec<T> {
    records
        .iter()
        .filter_map(|r| match r {
            Record::Message { topic: t, msg, .. } if t == topic => {
                serde_json::from_value(msg.clone()).ok()
            }
            _ => None,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipesnake_types::messages::Plan;

    #[test]
    fn round_trip_and_torn_tail() {
        let dir = std::env::temp_dir().join(format!("pipesnake-logger-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("log.jsonl");
        let mut w = Writer::new(std::fs::File::create(&path).unwrap());
        w.write(&Record::Meta {
            prefix: "p".into(),
            config: "c".into(),
            scenario: String::new(),
        })
        .unwrap();
        let mut p = Plan::default();
        p.head_s_m = 1.25;
        p.header.seq = 1;
        w.write(&Record::Message {
            topic: "plan".into(),
            log_ns: 5,
            msg: serde_json::to_value(p).unwrap(),
        })
        .unwrap();
        w.flush().unwrap();
        w.get_mut()
            .write_all(b"{\"kind\":\"message\",\"top")
            .unwrap();
        let (records, torn) = read(&path).unwrap();
        assert_eq!(records.len(), 2);
        assert!(torn.unwrap().contains("line 3"));
        let plans: Vec<Plan> = messages(&records, "plan");
        assert_eq!(plans, vec![p]);
    }
}
