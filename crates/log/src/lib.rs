//! The logger's file format: one MCAP file per run (<https://mcap.dev>), so that Foxglove,
//! Lichtblick and the official `mcap` readers open it. Every topic is a channel whose messages are
//! JSON (`message_encoding = "json"`) described by a JSON Schema generated from the message type
//! (`schema_encoding = "jsonschema"`, named by the versioned type name, field descriptions with
//! units from the doc comments). The run's config and scenario are attachments (`stack.toml`,
//! `scenario.toml`) and its prefix a metadata record (`pipesnake`); a clean stop adds a metadata
//! record (`pipesnake.summary`) with messages, gaps and publisher restarts per topic, then the
//! MCAP summary and footer.
//!
//! Times: `log_time` is when the logger took the message in and `publish_time` the message's own
//! `header.stamp_ns`, both CLOCK_MONOTONIC ns like every stamp of the stack; the `pipesnake`
//! metadata gives `realtime_minus_monotonic_ns` to turn them into wall-clock time.
//!
//! Chunks are zstd-compressed and closed at every [`Writer::flush`] (the logger flushes and
//! fsyncs at intervals), so a killed logger leaves a file readable up to its last flushed chunk:
//! [`read`] returns those records and says where the file was torn.

#![warn(missing_docs)]

pub mod latency;
pub mod torques;

use pipesnake_types::messages::Checked;
use pipesnake_types::messages::Header;
use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// A log's contents, in the order written.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum Record {
    /// The run's metadata.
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
        /// The message: the JSON of the fixed-layout payload, kept as text (a parsed
        /// `serde_json::Value` costs seven times the memory; [`messages`] and [`header_of`]
        /// decode it).
        msg: Box<RawValue>,
    },
    /// The end of a clean stop.
    Summary {
        /// Per topic.
        topics: Vec<TopicStats>,
    },
}

/// What the logger counted on one topic.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopicStats {
    /// The topic's name (`plan`).
    pub topic: String,
    /// Messages logged.
    pub messages: u64,
    /// Messages lost, from sequence numbers.
    pub gaps: u64,
    /// Times a publisher started its sequence again (a restarted process).
    pub restarts: u64,
    /// Messages received but not written: the log could not be written (a full disk) when they
    /// came. Counted over the logger's life, so a later file's summary covers earlier files.
    #[serde(default)]
    pub unrecorded: u64,
}

impl PartialEq for Record {
    fn eq(&self, other: &Record) -> bool {
        match (self, other) {
            (
                Record::Message { topic, log_ns, msg },
                Record::Message {
                    topic: t,
                    log_ns: l,
                    msg: m,
                },
            ) => topic == t && log_ns == l && msg.get() == m.get(),
            (
                Record::Meta {
                    prefix,
                    config,
                    scenario,
                },
                Record::Meta {
                    prefix: p,
                    config: c,
                    scenario: s,
                },
            ) => prefix == p && config == c && scenario == s,
            (Record::Summary { topics }, Record::Summary { topics: t }) => topics == t,
            _ => false,
        }
    }
}

/// The header of a logged message (every payload starts with one), and the `process` field
/// where there is one (health: one sequence per process).
pub fn header_of(msg: &RawValue) -> Option<(Header, Option<u8>)> {
    #[derive(Deserialize)]
    struct Peek {
        header: Header,
        #[serde(default)]
        process: Option<u8>,
    }
    serde_json::from_str::<Peek>(msg.get())
        .ok()
        .map(|p| (p.header, p.process))
}

/// A logging error.
pub type Error = mcap::McapError;

/// Uncompressed bytes at which the writer closes a chunk on its own.
pub const CHUNK_BYTES: u64 = 1 << 20;

/// Writes a run's MCAP file. It closes chunks itself (at [`CHUNK_BYTES`] and at each
/// [`Writer::flush`]), so it knows which messages are only in the open chunk: those a file that
/// ends now (a full disk, a kill) may lose ([`Writer::unwritten`]), and where the last closed
/// chunk ends ([`Writer::closed_bytes`]), so that [`Writer::abandon`] can read back which of them
/// the file kept after all.
pub struct Writer<W: Write + Seek> {
    mcap: mcap::Writer<Tracked<W>>,
    channels: HashMap<String, u16>,
    sequence: u32,
    /// Messages per channel given since the last chunk closed (the open chunk's).
    open: HashMap<u16, u64>,
    /// Their JSON bytes.
    open_bytes: u64,
    /// The output's stream position, kept by [`Tracked`].
    position: Arc<AtomicU64>,
    /// The file's length when the last chunk closed (0 before the first).
    closed_bytes: u64,
}

/// The output with its stream position kept where the [`Writer`] can read it (the mcap writer
/// owns the output and does not say).
struct Tracked<W> {
    inner: W,
    position: Arc<AtomicU64>,
}

impl<W: Write> Write for Tracked<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.position.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Seek> Seek for Tracked<W> {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        let at = self.inner.seek(pos)?;
        self.position.store(at, Ordering::Relaxed);
        Ok(at)
    }

    // The output's own (a `BufWriter`'s does not flush, where the default `seek` would).
    fn stream_position(&mut self) -> std::io::Result<u64> {
        self.inner.stream_position()
    }
}

/// What [`Writer::abandon`] found of a file whose write failed.
#[derive(Debug)]
pub struct Abandoned {
    /// Messages per channel given to the writer that are not in the file.
    pub lost: HashMap<u16, u64>,
    /// Why the file could not be read back, in which case `lost` counts every message of the
    /// open chunk (the file may have kept some: counted lost rather than claimed).
    pub read_error: Option<std::io::Error>,
}

impl<W: Write + Seek> Writer<W> {
    /// Starts the file with the run's metadata and attachments.
    pub fn new(mut out: W, prefix: &str, config: &str, scenario: &str) -> Result<Self, Error> {
        let position = Arc::new(AtomicU64::new(out.stream_position()?));
        let out = Tracked {
            inner: out,
            position: position.clone(),
        };
        let mut mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(None)
            .profile("")
            .library(concat!("pipesnake-logger ", env!("CARGO_PKG_VERSION")))
            .create(out)?;
        let realtime = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as i128)
            .unwrap_or(0);
        let offset = realtime - pipesnake_types::monotonic_ns() as i128;
        mcap.write_metadata(&mcap::records::Metadata {
            name: "pipesnake".into(),
            metadata: BTreeMap::from([
                ("prefix".to_string(), prefix.to_string()),
                (
                    "realtime_minus_monotonic_ns".to_string(),
                    offset.to_string(),
                ),
            ]),
        })?;
        // Stamped when the file starts, like its messages (CLOCK_MONOTONIC): at 0 they made
        // Lichtblick's timeline start at 0 and squeezed the run into its last pixels.
        let start_ns = pipesnake_types::monotonic_ns();
        for (name, text) in [("stack.toml", config), ("scenario.toml", scenario)] {
            mcap.attach(&mcap::Attachment {
                log_time: start_ns,
                create_time: start_ns,
                name: name.into(),
                media_type: "application/toml".into(),
                data: std::borrow::Cow::Borrowed(text.as_bytes()),
            })?;
        }
        Ok(Writer {
            mcap,
            channels: HashMap::new(),
            sequence: 0,
            open: HashMap::new(),
            open_bytes: 0,
            position,
            closed_bytes: 0,
        })
    }

    /// Declares the channel of `topic` (messages of `type_name` described by `schema`).
    pub fn channel(
        &mut self,
        topic: &str,
        type_name: &str,
        schema: &serde_json::Value,
    ) -> Result<u16, Error> {
        let schema_id = self.mcap.add_schema(
            type_name,
            "jsonschema",
            &serde_json::to_vec(schema).unwrap_or_default(),
        )?;
        let id = self
            .mcap
            .add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Declares a channel of another encoding: the Foxglove scene (`pipesnake_scene`), protobuf
    /// messages of Foxglove's own schemas. [`read`] does not return its messages (they are not
    /// the stack's); [`channels`] lists it.
    pub fn raw_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_encoding: &str,
        schema_data: &[u8],
        message_encoding: &str,
    ) -> Result<u16, Error> {
        let schema_id = self
            .mcap
            .add_schema(schema_name, schema_encoding, schema_data)?;
        let id = self
            .mcap
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Appends one message (its JSON) on a declared channel. It counts in the open chunk
    /// ([`Writer::unwritten`]) even when this fails: whether it reached the file then is for
    /// [`Writer::abandon`] to find out.
    pub fn message(
        &mut self,
        channel: u16,
        log_ns: u64,
        publish_ns: u64,
        json: &[u8],
    ) -> Result<(), Error> {
        // Closed before, not after: a full chunk closes even if this message then fails.
        let closed = if self.open_bytes >= CHUNK_BYTES {
            self.flush()
        } else {
            Ok(())
        };
        *self.open.entry(channel).or_default() += 1;
        closed?;
        self.sequence = self.sequence.wrapping_add(1);
        self.mcap.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: self.sequence,
                log_time: log_ns,
                publish_time: publish_ns,
            },
            json,
        )?;
        self.open_bytes += json.len() as u64;
        Ok(())
    }

    /// Closes the current chunk and flushes it to the file. With no message in it, there is
    /// nothing to close: a chunk of only schemas and channels would be indexed as spanning
    /// times 0 to 0, and viewers that take the earliest chunk as the log's start (Lichtblick)
    /// would put the run at the end of a timeline starting in 1970.
    pub fn flush(&mut self) -> Result<(), Error> {
        if self.open.is_empty() {
            return Ok(());
        }
        self.mcap.flush()?;
        self.open.clear();
        self.open_bytes = 0;
        self.closed_bytes = self.position.load(Ordering::Relaxed);
        Ok(())
    }

    /// Messages on `channel` given since the last chunk was closed: in no closed chunk, so
    /// lost if the file ends before the next [`Writer::flush`].
    pub fn unwritten(&self, channel: u16) -> u64 {
        self.open.get(&channel).copied().unwrap_or(0)
    }

    /// The file's length when its last chunk closed (0 before the first): everything up to
    /// here is in the file whatever happens next.
    pub fn closed_bytes(&self) -> u64 {
        self.closed_bytes
    }

    /// Gives up a file whose write failed (`path` is the file `W` writes). Dropped, the mcap
    /// writer ends it with whatever the disk still takes; then the file is read back from
    /// [`Writer::closed_bytes`] on, to count which messages of the open chunk it kept after
    /// all. A flush can fail after its chunk reached the disk whole (on the message indexes
    /// after it, or the buffer's last write): those messages are in the file, not lost.
    pub fn abandon(self, path: &Path) -> Abandoned {
        let (closed, mut lost) = (self.closed_bytes, self.open.clone());
        drop(self);
        match messages_after(path, closed) {
            Ok(kept) => {
                for (channel, n) in lost.iter_mut() {
                    *n = n.saturating_sub(kept.get(channel).copied().unwrap_or(0));
                }
                lost.retain(|_, n| *n > 0);
                Abandoned {
                    lost,
                    read_error: None,
                }
            }
            Err(e) => Abandoned {
                lost,
                read_error: Some(e),
            },
        }
    }

    /// Writes the summary of a clean stop, the MCAP summary section and footer.
    pub fn finish(mut self, topics: &[TopicStats]) -> Result<W, Error> {
        let mut metadata = BTreeMap::new();
        for t in topics {
            metadata.insert(
                t.topic.clone(),
                format!(
                    "{{\"messages\":{},\"gaps\":{},\"restarts\":{},\"unrecorded\":{}}}",
                    t.messages, t.gaps, t.restarts, t.unrecorded
                ),
            );
        }
        self.mcap.write_metadata(&mcap::records::Metadata {
            name: "pipesnake.summary".into(),
            metadata,
        })?;
        self.mcap.finish()?;
        Ok(self.mcap.into_inner().inner)
    }
}

/// Longest record the reader accepts, bytes (the writer's chunks are far smaller): a damaged
/// length field is an error at that record, not an allocation of whatever it claims.
pub const MAX_RECORD_BYTES: usize = 64 << 20;

/// The records of an MCAP file, chunks unpacked, every length bounded by [`MAX_RECORD_BYTES`]
/// (the mcap crate's own `ChunkFlattener` reserves what a damaged chunk header claims: a
/// fuzz case asked for 2·10¹⁷ bytes and aborted the process).
/// `mid_file`: `buf` starts at a record boundary after the file's start (no magic).
fn bounded_records(
    mut buf: &[u8],
    mid_file: bool,
) -> impl Iterator<Item = mcap::McapResult<mcap::records::Record<'static>>> + '_ {
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_record_length_limit(MAX_RECORD_BYTES)
            .with_skip_start_magic(mid_file),
    );
    let mut done = false;
    std::iter::from_fn(move || {
        if done {
            return None;
        }
        while let Some(event) = reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let len = need.min(buf.len());
                    reader.insert(len).copy_from_slice(&buf[..len]);
                    reader.notify_read(len);
                    buf = &buf[len..];
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    if opcode == mcap::records::op::ATTACHMENT && !attachment_fits(data) {
                        done = true;
                        return Some(Err(mcap::McapError::UnexpectedEoc));
                    }
                    return Some(mcap::parse_record(opcode, data).map(|r| r.into_owned()));
                }
                Err(e) => {
                    done = true;
                    return Some(Err(e));
                }
            }
        }
        None
    })
}

/// Whether an attachment record's fields fit its body: the mcap crate slices the body by the
/// lengths it claims and panics when they do not (a damaged log, found by tests/fuzz.rs).
fn attachment_fits(body: &[u8]) -> bool {
    let u32_at = |at: usize| {
        body.get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    // log_time, create_time (16 bytes), name and media type (u32 length + bytes each), the data
    // length (u64), the data, the CRC (u32).
    let Some(name) = u32_at(16) else { return false };
    let media_at = 20usize.saturating_add(name);
    let Some(media) = u32_at(media_at) else {
        return false;
    };
    let data_len_at = media_at.saturating_add(4).saturating_add(media);
    let Some(len) = body.get(data_len_at..data_len_at.saturating_add(8)) else {
        return false;
    };
    let data = u64::from_le_bytes(len.try_into().unwrap_or([0xff; 8]));
    (data_len_at as u64 + 8)
        .checked_add(data)
        .and_then(|v| v.checked_add(4))
        .is_some_and(|end| end <= body.len() as u64)
}

/// Messages per channel in the whole records of `path` from byte `offset` on (a record
/// boundary: [`Writer::closed_bytes`]), read as [`read`] reads them.
pub fn messages_after(path: &Path, offset: u64) -> std::io::Result<HashMap<u16, u64>> {
    let mut file = std::fs::File::open(path)?;
    file.seek(SeekFrom::Start(offset))?;
    let mut bytes = Vec::new();
    file.read_to_end(&mut bytes)?;
    let mut kept: HashMap<u16, u64> = HashMap::new();
    for rec in bounded_records(&bytes, offset > 0) {
        match rec {
            Ok(mcap::records::Record::Message { header, .. }) => {
                *kept.entry(header.channel_id).or_default() += 1
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    Ok(kept)
}

/// Reads every complete record of a log. A file cut short (a killed logger) yields everything
/// up to its last complete chunk, with where it was torn as the second element.
pub fn read(path: &Path) -> std::io::Result<(Vec<Record>, Option<String>)> {
    let bytes = std::fs::read(path)?;
    let mut out = Vec::new();
    let mut topics: HashMap<u16, String> = HashMap::new();
    // Channels of another encoding (the Foxglove scene): their messages are skipped.
    let mut foreign: std::collections::HashSet<u16> = std::collections::HashSet::new();
    let (mut prefix, mut config, mut scenario) = (String::new(), String::new(), String::new());
    let mut meta_at = None;
    let mut torn = None;
    let mut footer = false;
    for rec in bounded_records(&bytes, false) {
        match rec {
            Ok(mcap::records::Record::Channel(c)) => {
                if c.message_encoding != "json" {
                    foreign.insert(c.id);
                }
                topics.insert(c.id, c.topic);
            }
            Ok(mcap::records::Record::Message { header, .. })
                if foreign.contains(&header.channel_id) => {}
            Ok(mcap::records::Record::Message { header, data }) => {
                let Some(topic) = topics.get(&header.channel_id) else {
                    torn = Some(format!(
                        "{}: a message on undeclared channel {}",
                        path.display(),
                        header.channel_id
                    ));
                    break;
                };
                match serde_json::from_slice::<Box<RawValue>>(&data) {
                    Ok(msg) => out.push(Record::Message {
                        topic: topic.clone(),
                        log_ns: header.log_time,
                        msg,
                    }),
                    Err(e) => {
                        torn = Some(format!(
                            "{}: message {} on {topic}: {e}",
                            path.display(),
                            header.sequence
                        ));
                        break;
                    }
                }
            }
            Ok(mcap::records::Record::Metadata(m)) if m.name == "pipesnake" => {
                prefix = m.metadata.get("prefix").cloned().unwrap_or_default();
                meta_at.get_or_insert(out.len());
            }
            Ok(mcap::records::Record::Metadata(m)) if m.name == "pipesnake.summary" => {
                // `unrecorded` is absent from logs written before it existed.
                #[derive(Deserialize)]
                struct Counts {
                    messages: u64,
                    gaps: u64,
                    restarts: u64,
                    #[serde(default)]
                    unrecorded: u64,
                }
                let topics: Result<Vec<TopicStats>, String> = m
                    .metadata
                    .iter()
                    .map(|(t, v)| {
                        let c: Counts = serde_json::from_str(v).map_err(|e| {
                            format!("{}: the summary of topic {t}: {e}", path.display())
                        })?;
                        Ok(TopicStats {
                            topic: t.clone(),
                            messages: c.messages,
                            gaps: c.gaps,
                            restarts: c.restarts,
                            unrecorded: c.unrecorded,
                        })
                    })
                    .collect();
                match topics {
                    Ok(topics) => out.push(Record::Summary { topics }),
                    Err(e) => {
                        torn = Some(e);
                        break;
                    }
                }
            }
            Ok(mcap::records::Record::Attachment { header, data, .. }) => {
                let text = String::from_utf8_lossy(&data).into_owned();
                match header.name.as_str() {
                    "stack.toml" => config = text,
                    "scenario.toml" => scenario = text,
                    _ => {}
                }
            }
            Ok(mcap::records::Record::Footer(_)) => footer = true,
            Ok(_) => {}
            Err(e) => {
                torn = Some(format!(
                    "{}: torn after {} records: {e}",
                    path.display(),
                    out.len()
                ));
                break;
            }
        }
    }
    if torn.is_none() && !footer {
        torn = Some(format!(
            "{}: ends after {} records without the MCAP footer (the logger was killed; everything up to its last synced chunk is here)",
            path.display(),
            out.len()
        ));
    }
    if let Some(at) = meta_at {
        out.insert(
            at,
            Record::Meta {
                prefix,
                config,
                scenario,
            },
        );
    }
    Ok((out, torn))
}

/// One channel of a log, whatever its encoding.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChannelInfo {
    /// Its topic.
    pub topic: String,
    /// Its schema's name (`pipesnake/Plan/v3`, `foxglove.FrameTransforms`).
    pub schema: String,
    /// Its schema's encoding (`jsonschema`, `protobuf`).
    pub schema_encoding: String,
    /// Its messages' encoding (`json`, `protobuf`).
    pub message_encoding: String,
    /// Messages on it (in the file as far as it reads).
    pub messages: u64,
}

/// Every channel of a log with its schema and message count, in the order declared (a torn
/// file: as far as it reads).
pub fn channels(path: &Path) -> std::io::Result<Vec<ChannelInfo>> {
    let bytes = std::fs::read(path)?;
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut out: Vec<ChannelInfo> = Vec::new();
    let mut index: HashMap<u16, usize> = HashMap::new();
    for rec in bounded_records(&bytes, false) {
        match rec {
            Ok(mcap::records::Record::Schema { header, .. }) => {
                schemas.insert(header.id, (header.name, header.encoding));
            }
            Ok(mcap::records::Record::Channel(c)) => {
                let (schema, schema_encoding) =
                    schemas.get(&c.schema_id).cloned().unwrap_or_default();
                index.entry(c.id).or_insert_with(|| {
                    out.push(ChannelInfo {
                        topic: c.topic,
                        schema,
                        schema_encoding,
                        message_encoding: c.message_encoding,
                        messages: 0,
                    });
                    out.len() - 1
                });
            }
            Ok(mcap::records::Record::Message { header, .. }) => {
                if let Some(&i) = index.get(&header.channel_id) {
                    out[i].messages += 1;
                }
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    Ok(out)
}

/// Writes `records` as a new log at `path` (for tools that derive a log from another, and tests
/// that tamper with one). Schemas are not carried by [`Record`]: each channel gets an empty one.
pub fn write(path: &Path, records: &[Record]) -> Result<(), Error> {
    let (prefix, config, scenario) = records
        .iter()
        .find_map(|r| match r {
            Record::Meta {
                prefix,
                config,
                scenario,
            } => Some((prefix.as_str(), config.as_str(), scenario.as_str())),
            _ => None,
        })
        .unwrap_or(("", "", ""));
    let file = std::fs::File::create(path)?;
    let mut w = Writer::new(std::io::BufWriter::new(file), prefix, config, scenario)?;
    let mut summary = vec![];
    for r in records {
        match r {
            Record::Message { topic, log_ns, msg } => {
                let ch = match w.channels.get(topic) {
                    Some(&c) => c,
                    None => {
                        w.channel(topic, &format!("pipesnake/{topic}"), &serde_json::json!({}))?
                    }
                };
                let stamp = header_of(msg).map(|h| h.0.stamp_ns).unwrap_or(0);
                w.message(ch, *log_ns, stamp, msg.get().as_bytes())?;
            }
            Record::Summary { topics } => summary.clone_from(topics),
            Record::Meta { .. } => {}
        }
    }
    w.finish(&summary)?.flush()?;
    Ok(())
}

/// The messages of one topic in a log, decoded and checked ([`Checked`]): the first that
/// does not decode or is out of range is an error naming the topic, its place in the log, its
/// tick and the field — nothing is skipped silently.
pub fn decode<T: serde::de::DeserializeOwned + Checked>(
    records: &[Record],
    topic: &str,
) -> Result<Vec<T>, String> {
    let mut out = Vec::new();
    for r in records {
        let Record::Message { topic: t, msg, .. } = r else {
            continue;
        };
        if t != topic {
            continue;
        }
        let at = || {
            let tick = header_of(msg).map(|(h, _)| h.tick);
            format!(
                "{topic} message {} (tick {})",
                out.len() + 1,
                tick.map_or("?".to_string(), |t| t.to_string())
            )
        };
        let m: T = serde_json::from_str(msg.get()).map_err(|e| format!("{}: {e}", at()))?;
        m.check().map_err(|e| format!("{}: {e}", at()))?;
        out.push(m);
    }
    Ok(out)
}

/// [`decode`] for tests and for logs this stack just wrote: panics with the error.
pub fn messages<T: serde::de::DeserializeOwned + Checked>(
    records: &[Record],
    topic: &str,
) -> Vec<T> {
    decode(records, topic).unwrap_or_else(|e| panic!("{e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipesnake_types::messages::Plan;

    fn plan(seq: u64, s: f64) -> Plan {
        let mut p = Plan::default();
        p.head_s_m = s;
        p.header.seq = seq;
        p
    }

    #[test]
    fn channels_of_another_encoding_are_listed_not_read_as_the_stacks() {
        let dir = std::env::temp_dir().join(format!("pipesnake-log-raw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("log.mcap");
        let f = std::fs::File::create(&path).unwrap();
        let mut w = Writer::new(std::io::BufWriter::new(f), "p", "", "").unwrap();
        let plan_ch = w
            .channel("plan", "pipesnake/Plan/v3", &serde_json::json!({}))
            .unwrap();
        let tf = w
            .raw_channel(
                "/tf",
                "foxglove.FrameTransforms",
                "protobuf",
                b"\x0a\x00",
                "protobuf",
            )
            .unwrap();
        // Not JSON: read as the stack's, it would tear the log here.
        w.message(tf, 1, 1, &[0x0a, 0x02, 0xff, 0x00]).unwrap();
        w.message(plan_ch, 2, 2, &serde_json::to_vec(&plan(1, 0.5)).unwrap())
            .unwrap();
        w.message(tf, 3, 3, &[0x0a, 0x00]).unwrap();
        w.finish(&[]).unwrap();
        let (records, torn) = read(&path).unwrap();
        assert_eq!(torn, None);
        assert_eq!(messages::<Plan>(&records, "plan"), vec![plan(1, 0.5)]);
        assert_eq!(
            records
                .iter()
                .filter(|r| matches!(r, Record::Message { .. }))
                .count(),
            1
        );
        let chans = channels(&path).unwrap();
        assert_eq!(
            chans
                .iter()
                .map(|c| (
                    c.topic.as_str(),
                    c.schema.as_str(),
                    c.message_encoding.as_str(),
                    c.messages
                ))
                .collect::<Vec<_>>(),
            vec![
                ("plan", "pipesnake/Plan/v3", "json", 1),
                ("/tf", "foxglove.FrameTransforms", "protobuf", 2)
            ]
        );
    }

    /// A viewer that takes the earliest chunk or attachment as the log's start (Lichtblick)
    /// must find the run's own time there: no chunk without messages (indexed as 0..0), no
    /// attachment at 0.
    #[test]
    fn every_indexed_time_is_the_runs() {
        let mut w = Writer::new(std::io::Cursor::new(Vec::new()), "p", "a = 1", "b = 2").unwrap();
        let ch = w
            .channel("plan", "pipesnake/Plan/v3", &serde_json::json!({}))
            .unwrap();
        // As the logger does: declare, flush (nothing to close yet), then messages and syncs.
        w.flush().unwrap();
        let t0 = 5_000_000_000;
        for k in 0..3 {
            let json = serde_json::to_vec(&plan(k + 1, 0.1)).unwrap();
            w.message(ch, t0 + k, t0 + k, &json).unwrap();
            w.flush().unwrap();
        }
        let bytes = w.finish(&[]).unwrap().into_inner();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(
            summary.chunk_indexes.len(),
            3,
            "one chunk per flush with messages"
        );
        for c in &summary.chunk_indexes {
            assert!(c.message_start_time >= t0, "{c:?}");
        }
        for a in &summary.attachment_indexes {
            assert!(a.log_time > 0, "{a:?}");
        }
    }

    #[test]
    fn round_trip_summary_and_a_torn_tail() {
        let dir = std::env::temp_dir().join(format!("pipesnake-logger-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("log.mcap");
        let f = std::fs::File::create(&path).unwrap();
        let mut w = Writer::new(
            std::io::BufWriter::new(f),
            "p",
            "rate_hz = 100.0",
            "name = 'x'",
        )
        .unwrap();
        let ch = w
            .channel(
                "plan",
                "pipesnake/Plan/v3",
                &serde_json::json!({"type": "object"}),
            )
            .unwrap();
        for k in 1..=3 {
            let json = serde_json::to_vec(&plan(k, k as f64 * 0.25)).unwrap();
            w.message(ch, 10 + k, k, &json).unwrap();
        }
        w.flush().unwrap();
        let json = serde_json::to_vec(&plan(4, 1.0)).unwrap();
        w.message(ch, 14, 4, &json).unwrap();
        w.finish(&[TopicStats {
            topic: "plan".into(),
            messages: 4,
            gaps: 0,
            restarts: 0,
            unrecorded: 7,
        }])
        .unwrap();
        let (records, torn) = read(&path).unwrap();
        assert_eq!(torn, None);
        assert_eq!(
            records[0],
            Record::Meta {
                prefix: "p".into(),
                config: "rate_hz = 100.0".into(),
                scenario: "name = 'x'".into()
            }
        );
        let plans: Vec<Plan> = messages(&records, "plan");
        assert_eq!(
            plans,
            (1..=4)
                .map(|k| plan(k, k as f64 * 0.25))
                .collect::<Vec<_>>()
        );
        assert_eq!(
            records.last(),
            Some(&Record::Summary {
                topics: vec![TopicStats {
                    topic: "plan".into(),
                    messages: 4,
                    gaps: 0,
                    restarts: 0,
                    unrecorded: 7
                }]
            })
        );

        // Cut inside the last chunk: the first chunk's three plans remain, and the cut is named.
        let bytes = std::fs::read(&path).unwrap();
        let first_end = bytes.len() - 40; // inside the summary section
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..first_end]).unwrap();
        let (records, torn) = read(&cut).unwrap();
        assert!(torn.is_some(), "a cut file is reported torn");
        let plans: Vec<Plan> = messages(&records, "plan");
        assert!(plans.len() >= 3 && plans[..3] == [plan(1, 0.25), plan(2, 0.5), plan(3, 0.75)]);
    }

    /// A file with room for `limit` bytes: what lies beyond is refused as a full disk would
    /// (a write across the limit is cut at it, the next one fails).
    struct Room {
        file: std::fs::File,
        limit: std::rc::Rc<std::cell::Cell<u64>>,
    }

    impl Write for Room {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let at = self.file.stream_position()?;
            let room = self.limit.get().saturating_sub(at).min(buf.len() as u64) as usize;
            if room == 0 && !buf.is_empty() {
                return Err(std::io::ErrorKind::StorageFull.into());
            }
            self.file.write(&buf[..room])
        }
        fn flush(&mut self) -> std::io::Result<()> {
            self.file.flush()
        }
    }

    impl Seek for Room {
        fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
            self.file.seek(pos)
        }
    }

    /// Wherever the disk fills during a chunk (its data, its header rewritten, the message
    /// indexes after it, the buffer's last write), every message given to the writer is either
    /// in the file as [`read`] reads it or counted lost by [`Writer::abandon`]: never both,
    /// never neither. (A flush that failed on the indexes after a whole chunk once counted the
    /// chunk lost while the file kept it.)
    #[test]
    fn a_disk_full_anywhere_in_a_chunk_loses_exactly_what_the_file_lacks() {
        let dir = std::env::temp_dir().join(format!("pipesnake-log-full-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("log.mcap");
        let (mut torn_kept_some, mut torn_lost_some) = (false, false);
        for buffer in [64, 4096] {
            for extra in 0u64.. {
                let limit = std::rc::Rc::new(std::cell::Cell::new(u64::MAX));
                let file = std::fs::File::create(&path).unwrap();
                let out = std::io::BufWriter::with_capacity(
                    buffer,
                    Room {
                        file,
                        limit: limit.clone(),
                    },
                );
                let mut w = Writer::new(out, "p", "", "").unwrap();
                let ch = w
                    .channel("plan", "pipesnake/Plan/v3", &serde_json::json!({}))
                    .unwrap();
                let mut seq = 0;
                let mut give = |w: &mut Writer<_>| {
                    seq += 1;
                    let json = serde_json::to_vec(&plan(seq, seq as f64 * 1e-3)).unwrap();
                    w.message(ch, seq, seq, &json)
                };
                for _ in 0..20 {
                    give(&mut w).unwrap();
                }
                w.flush().unwrap();
                limit.set(w.closed_bytes() + extra);
                // The logger's way: the first error ends the file; the rest is not given.
                let mut given = 20;
                let mut failed = false;
                for _ in 0..20 {
                    given += 1;
                    if give(&mut w).is_err() {
                        failed = true;
                        break;
                    }
                }
                let failed = failed || w.flush().is_err();
                if !failed {
                    // Room for the whole second chunk: every tear point before it was tried.
                    assert!(extra > 100, "a chunk of 20 plans in {extra} bytes?");
                    break;
                }
                let ended = w.abandon(&path);
                assert!(ended.read_error.is_none(), "{:?}", ended.read_error);
                let lost = ended.lost.get(&ch).copied().unwrap_or(0);
                let (records, _) = read(&path).unwrap();
                let kept = messages::<Plan>(&records, "plan").len() as u64;
                assert_eq!(
                    kept + lost,
                    given,
                    "buffer {buffer}, room {extra} bytes past the first chunk: {kept} kept, {lost} lost"
                );
                assert!(kept >= 20, "the closed chunk is kept");
                torn_kept_some |= kept > 20;
                torn_lost_some |= lost > 0;
            }
        }
        // Both kinds of tear were met: the chunk lost, and the chunk kept by a failed flush.
        assert!(torn_lost_some && torn_kept_some);
    }
}
