//! Reading recordings: one careful scan of the top-level records behind both
//! [`Recording::read`] (finished files; any damage is an error) and [`Recording::salvage`]
//! (whatever a crash or a truncation left, up to the damage, with its byte offset). Other
//! layouts (the legacy bags of [`crate::legacy`]) plug their own [`Sink`] into the same scan.

use super::info::{RIG_METADATA, TRIAL_METADATA};
use super::msg::{self, decode};
use super::{Recording, Salvage, topic};
use crate::{DatasetError, Result};
use scensory_labeling::Timestamp;
use std::borrow::Cow;
use std::path::Path;

/// Opcode and record length in front of every MCAP record.
const RECORD_HEAD: usize = 1 + 8;

/// The largest chunk (compressed or not) a reader will take. The recorder closes chunks at
/// 4 MiB; a header claiming far more is damage, and the reader would otherwise allocate it.
const MAX_CHUNK_BYTES: usize = 256 << 20;

/// Where a scan stopped before the end of a finished file.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum Damage {
    /// The file ends at byte `at`, inside a record or before the end of the file's structure.
    Truncated {
        /// Byte offset: everything before it is intact.
        at: u64,
        /// What was cut short.
        what: String,
    },
    /// The record at byte `at` is not valid MCAP.
    Broken {
        /// Byte offset of the record.
        at: u64,
        /// What is wrong with it.
        what: String,
    },
    /// The file ends properly but its footer (at byte `at`) points at no summary section.
    NoSummary {
        /// Byte offset of the footer.
        at: u64,
    },
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Damage::Truncated { at, what } => write!(f, "truncated at byte {at}: {what}"),
            Damage::Broken { at, what } => write!(f, "damaged at byte {at}: {what}"),
            Damage::NoSummary { at } => write!(f, "no summary section (footer at byte {at})"),
        }
    }
}

/// Why a scan stopped early: damage, which [`Recording::salvage`] stops at, or a hard error
/// (an intact record that does not decode), which no reader gets past.
enum Fault {
    Damage(Damage),
    Error(DatasetError),
}

impl From<Damage> for Fault {
    fn from(d: Damage) -> Self {
        Fault::Damage(d)
    }
}

fn broken(at: usize, what: impl std::fmt::Display) -> Fault {
    Fault::Damage(Damage::Broken {
        at: at as u64,
        what: what.to_string(),
    })
}

fn truncated(at: usize, what: impl std::fmt::Display) -> Fault {
    Fault::Damage(Damage::Truncated {
        at: at as u64,
        what: what.to_string(),
    })
}

/// `mcap::parse_record`, except that an attachment body too short for its own header is
/// rejected first: the parser slices such a body without checking and would panic.
fn parse_record(opcode: u8, body: &[u8]) -> Result<mcap::records::Record<'_>, String> {
    if opcode == mcap::records::op::ATTACHMENT {
        let u32_at = |i: usize| {
            let b = body.get(i..i + 4)?;
            Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
        };
        // log_time, create_time (8 bytes each), name and media type (u32 length + bytes each),
        // the data length (u64); the data and a u32 CRC follow.
        let need = || {
            let media_at = 20 + u32_at(16)?;
            Some(media_at + 4 + u32_at(media_at)? + 8 + 4)
        };
        if need().is_none_or(|need| need > body.len()) {
            return Err("attachment record shorter than its header".into());
        }
    }
    mcap::parse_record(opcode, body).map_err(|e| e.to_string())
}

/// One message as a scan hands it to its [`Sink`].
pub(crate) struct ScannedMessage<'a> {
    /// The file (for errors).
    pub file: &'a Path,
    /// The channel it came on.
    pub channel: &'a mcap::Channel<'static>,
    /// Its log time (ns).
    pub log_time: u64,
    /// Its bytes (CDR for our channels).
    pub data: &'a [u8],
    /// Index of the message in the file, counting from 0.
    pub index: usize,
    /// Byte offset of the top-level record holding it.
    pub at: usize,
}

/// What a [`Scanner`] does with the channels and messages it reads: our own recordings decode
/// our topics ([`Ours`]); other layouts (the legacy bags of [`crate::legacy`]) bring their own,
/// so that every MCAP file is read by the one scan that is careful with damaged input.
pub(crate) trait Sink {
    /// A channel record from the data section (the summary's repeats are not read; a channel
    /// may be announced more than once).
    fn channel(&mut self, _channel: &mcap::Channel<'static>) -> Result<()> {
        Ok(())
    }

    /// One message, in file order; it is already counted in `rec.counts`.
    fn message(&mut self, rec: &mut Recording, m: &ScannedMessage<'_>) -> Result<()>;
}

/// The sink of our own recordings: decodes our topics into the recording.
struct Ours;

impl Sink for Ours {
    fn message(&mut self, rec: &mut Recording, m: &ScannedMessage<'_>) -> Result<()> {
        decode_into(
            rec,
            m.file,
            &m.channel.topic,
            m.log_time,
            m.data,
            m.index,
            m.at,
        )
    }
}

/// Decodes one message into its place in `rec` (topics we do not know are only counted).
fn decode_into(
    rec: &mut Recording,
    path: &Path,
    topic: &str,
    log_time: u64,
    data: &[u8],
    index: usize,
    at: usize,
) -> Result<()> {
    let t = Timestamp::from_ns(log_time);
    if topic.starts_with(topic::ARRAY_PREFIX) {
        rec.samples.push((t, decode(data, path, topic, index, at)?));
    } else if topic == topic::EVENTS {
        rec.events.push((t, decode(data, path, topic, index, at)?));
    } else if topic == topic::SOURCE_POSE {
        let p: msg::PoseStamped = decode(data, path, topic, index, at)?;
        rec.poses
            .push((t, [p.position.x, p.position.y, p.position.z]));
    } else if topic == topic::JOINT_STATES {
        let j: msg::JointState = decode(data, path, topic, index, at)?;
        rec.joints.push((t, j.position));
    } else if topic == topic::FAN {
        let f: msg::FanState = decode(data, path, topic, index, at)?;
        rec.fan.push((t, f.on));
    }
    Ok(())
}

/// Reads one recording's records in file order into a [`Recording`]: the one scan behind both
/// [`Recording::read`] (which fails at any damage) and [`Recording::salvage`] (which stops
/// there), so the two cannot disagree on what an intact file holds.
struct Scanner<'p> {
    path: &'p Path,
    rec: Recording,
    channels: mcap::read::ChannelAccumulator<'static>,
    /// Messages seen so far (the index errors report).
    messages: usize,
    /// Where channels and messages go.
    sink: &'p mut dyn Sink,
}

impl<'p> Scanner<'p> {
    /// Scans `bytes` (the whole of `path`, starting with the MCAP magic) up to the end magic,
    /// then checks the summary is there. `Err` is a hard error; damage comes back beside what
    /// was read before it.
    fn scan(
        path: &'p Path,
        bytes: &[u8],
        sink: &'p mut dyn Sink,
    ) -> Result<(Recording, Option<Damage>)> {
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(DatasetError::Format {
                file: path.to_path_buf(),
                message: "not an MCAP file (no MCAP magic at byte 0)".into(),
            });
        }
        let mut s = Scanner {
            path,
            rec: Recording::default(),
            channels: mcap::read::ChannelAccumulator::default(),
            messages: 0,
            sink,
        };
        let damage = match s.file(bytes) {
            Ok(()) => None,
            Err(Fault::Damage(d)) => Some(d),
            Err(Fault::Error(e)) => return Err(e),
        };
        Ok((s.rec, damage))
    }

    /// Walks the top-level records ourselves (rather than through `mcap`'s readers) so that
    /// damage has a byte offset: everything before `at` is intact.
    fn file(&mut self, bytes: &[u8]) -> Result<(), Fault> {
        use mcap::records::op;
        let mut at = mcap::MAGIC.len();
        let mut data_end = false;
        loop {
            let rest = bytes.get(at..).unwrap_or_default();
            if rest.len() < RECORD_HEAD {
                return Err(truncated(
                    at,
                    if data_end {
                        "the file ends before its footer"
                    } else {
                        "the file ends before its data end record (an unfinished recording?)"
                    },
                ));
            }
            let opcode = rest[0];
            let mut len = [0u8; 8];
            len.copy_from_slice(&rest[1..RECORD_HEAD]);
            let len = u64::from_le_bytes(len);
            let left = rest.len() - RECORD_HEAD;
            let Some(len) = usize::try_from(len).ok().filter(|&l| l <= left) else {
                // The writer leaves an all-ones length in a chunk's header until it closes it.
                let what = if opcode == op::CHUNK && len == u64::MAX {
                    "a chunk that was never closed".to_string()
                } else {
                    format!("a record (opcode {opcode:#04x}) of {len} bytes with {left} left")
                };
                return Err(truncated(at, what));
            };
            let body = &rest[RECORD_HEAD..RECORD_HEAD + len];
            let next = at + RECORD_HEAD + len;
            if opcode == op::FOOTER {
                if !data_end {
                    return Err(broken(at, "a footer before the data end record"));
                }
                let tail = &bytes[next..];
                if tail != mcap::MAGIC {
                    return Err(if mcap::MAGIC.starts_with(tail) {
                        truncated(next, "the end magic is cut short")
                    } else {
                        broken(next, "no end magic after the footer")
                    });
                }
                return match mcap::Summary::read(bytes) {
                    Ok(Some(summary)) => self.check_counts(at, summary.stats.as_ref()),
                    Ok(None) => Err(Damage::NoSummary { at: at as u64 }.into()),
                    Err(e) => Err(broken(at, format_args!("summary: {e}"))),
                };
            }
            // The summary repeats schemas and channels and indexes the data: nothing to read.
            if !data_end {
                if opcode == op::DATA_END {
                    data_end = true;
                } else if opcode == op::CHUNK {
                    self.chunk(at, &rest[..RECORD_HEAD + len])?;
                } else {
                    let record = parse_record(opcode, body).map_err(|e| broken(at, e))?;
                    self.record(at, record)?;
                }
            }
            at = next;
        }
    }

    /// A finished file's statistics (in its footer's summary at `at`) must count what the scan
    /// found: unknown opcodes are skipped by the format's rules, so a damaged opcode would
    /// otherwise drop a whole chunk from a file that reads as complete.
    fn check_counts(
        &self,
        at: usize,
        stats: Option<&mcap::records::Statistics>,
    ) -> Result<(), Fault> {
        let Some(stats) = stats else { return Ok(()) };
        let found = (self.messages as u64, self.rec.attachments.len() as u64);
        let counted = (stats.message_count, u64::from(stats.attachment_count));
        if found == counted {
            Ok(())
        } else {
            Err(broken(
                at,
                format_args!(
                    "the summary counts {} messages and {} attachments, the data section holds \
                     {} and {}",
                    counted.0, counted.1, found.0, found.1
                ),
            ))
        }
    }

    fn record(&mut self, at: usize, record: mcap::records::Record<'_>) -> Result<(), Fault> {
        use mcap::records::Record;
        match record {
            Record::Schema { header, data } => self
                .channels
                .add_schema(header, Cow::Owned(data.into_owned()))
                .map_err(|e| broken(at, e)),
            Record::Channel(c) => {
                let id = c.id;
                self.channels.add_channel(c).map_err(|e| broken(at, e))?;
                match self.channels.get(id) {
                    Some(channel) => self.sink.channel(&channel).map_err(Fault::Error),
                    None => Ok(()),
                }
            }
            Record::Message { header, data } => self.message(at, &header, &data),
            Record::Chunk { .. } => Err(broken(at, "a chunk inside a chunk")),
            Record::Metadata(m) => self.metadata(at, &m),
            Record::Attachment { header, .. } => {
                self.rec.attachments.push(header.name);
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// The records of the chunk record at `at` (`record` is the whole of it, opcode and length
    /// included). A chunk with a CRC (ours all have one) is decompressed and checked whole
    /// before any record is taken from it, so a damaged chunk contributes nothing.
    fn chunk(&mut self, at: usize, record: &[u8]) -> Result<(), Fault> {
        use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_skip_end_magic(true)
                .with_prevalidate_chunk_crcs(true)
                .with_record_length_limit(MAX_CHUNK_BYTES),
        );
        let mut rest = record;
        while let Some(event) = reader.next_event() {
            match event.map_err(|e| broken(at, format_args!("chunk: {e}")))? {
                LinearReadEvent::ReadRequest(need) => {
                    let n = need.min(rest.len());
                    reader.insert(n).copy_from_slice(&rest[..n]);
                    reader.notify_read(n);
                    rest = &rest[n..];
                }
                LinearReadEvent::Record { opcode, data } => {
                    let inner = parse_record(opcode, data)
                        .map_err(|e| broken(at, format_args!("chunk: {e}")))?;
                    self.record(at, inner)?;
                }
            }
        }
        Ok(())
    }

    fn message(
        &mut self,
        at: usize,
        header: &mcap::records::MessageHeader,
        data: &[u8],
    ) -> Result<(), Fault> {
        let channel = self.channels.get(header.channel_id).ok_or_else(|| {
            broken(
                at,
                mcap::McapError::UnknownChannel(header.sequence, header.channel_id),
            )
        })?;
        let index = self.messages;
        self.messages += 1;
        *self.rec.counts.entry(channel.topic.clone()).or_default() += 1;
        let m = ScannedMessage {
            file: self.path,
            channel: &channel,
            log_time: header.log_time,
            data,
            index,
            at,
        };
        self.sink.message(&mut self.rec, &m).map_err(Fault::Error)
    }

    fn metadata(&mut self, at: usize, meta: &mcap::records::Metadata) -> Result<(), Fault> {
        let format = |message: String| {
            Fault::Error(DatasetError::Format {
                file: self.path.to_path_buf(),
                message: format!("metadata {} at byte {at}: {message}", meta.name),
            })
        };
        // Other metadata (e.g. the `rosbag2` record of a ROS 2 bag) is not ours to read.
        let json = || meta.metadata.get("json").map_or("", String::as_str);
        match meta.name.as_str() {
            TRIAL_METADATA => {
                self.rec.trial =
                    Some(serde_json::from_str(json()).map_err(|e| format(e.to_string()))?);
            }
            RIG_METADATA => {
                self.rec.rig =
                    Some(serde_json::from_str(json()).map_err(|e| format(e.to_string()))?);
            }
            _ => {}
        }
        Ok(())
    }
}

impl Recording {
    /// Reads a finished recording; any damage, or a missing summary, is an error.
    pub fn read(path: &Path) -> Result<Recording> {
        read_with(path, &mut Ours)
    }

    /// Reads a recording that may be unfinished (a `.part` file left by a crash) or truncated:
    /// every message of every intact chunk in file order, and the metadata and attachment names,
    /// up to the first damage. A finished file reads as [`Recording::read`] reads it, with
    /// `complete` set.
    ///
    /// Damage is reported in [`Salvage::damage`], not as an error; the errors are I/O, a file
    /// that does not start with the MCAP magic, and an intact record that does not decode (a
    /// message's CDR, a metadata record's JSON), which truncation cannot cause.
    pub fn salvage(path: &Path) -> Result<Salvage> {
        let bytes = read_file(path)?;
        let (recording, damage) = Scanner::scan(path, &bytes, &mut Ours)?;
        Ok(Salvage {
            recording,
            complete: damage.is_none(),
            damage: damage.map(|d| d.to_string()),
        })
    }

    /// The body of the attachment `name` of a finished recording (every one of ours carries
    /// the campaign and rig files it was recorded with), `None` if it has none by that name.
    pub fn attachment(path: &Path, name: &str) -> Result<Option<Vec<u8>>> {
        let bytes = read_file(path)?;
        let broken = |e: mcap::McapError| DatasetError::Format {
            file: path.to_path_buf(),
            message: format!("attachment `{name}`: {e}"),
        };
        let Some(summary) = mcap::Summary::read(&bytes).map_err(broken)? else {
            return Err(DatasetError::Format {
                file: path.to_path_buf(),
                message: "no summary section (an unfinished recording?)".into(),
            });
        };
        match summary.attachment_indexes.iter().find(|a| a.name == name) {
            Some(index) => Ok(Some(
                mcap::read::attachment(&bytes, index)
                    .map_err(broken)?
                    .data
                    .into_owned(),
            )),
            None => Ok(None),
        }
    }
}

/// Reads a finished MCAP file, of any layout, through `sink`; any damage, or a missing summary,
/// is an error (as for [`Recording::read`]). The recording holds the metadata, attachment names
/// and message counts; what else it holds is up to the sink.
pub(crate) fn read_with(path: &Path, sink: &mut dyn Sink) -> Result<Recording> {
    let bytes = read_file(path)?;
    match Scanner::scan(path, &bytes, sink)? {
        (rec, None) => Ok(rec),
        (_, Some(Damage::NoSummary { .. })) => Err(DatasetError::Format {
            file: path.to_path_buf(),
            message: "no summary section (an unfinished recording?)".into(),
        }),
        (_, Some(damage)) => Err(DatasetError::Damaged {
            file: path.to_path_buf(),
            damage,
        }),
    }
}

fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|error| DatasetError::Io {
        file: path.to_path_buf(),
        error,
    })
}
