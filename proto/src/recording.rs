//! Session recordings: the one MCAP writer and the one reader of the service's streams.
//!
//! A recording is an MCAP file whose channels are named by key expression and whose schemas
//! are embedded, protobuf with [`crate::FILE_DESCRIPTOR_SET`] unless the writer's encoding
//! table says otherwise (the service's views write Foxglove's schemas and one JSON channel).
//! Times are whole nanoseconds since the UNIX epoch on the wire and `f64` seconds in the
//! code, converted by [`secs_to_ns`] and [`ns_to_secs`] so that a replay reads back exactly
//! the receive times the node took in.
//!
//! Contract: [`Writer`] writes every record it is given, in order; [`read`] yields every
//! message of a recording in file order, and a damaged file or an undecodable message is a
//! [`RecordingError`] naming where, never a panic.

use std::collections::HashMap;
use std::io::{Seek, Write};
use std::path::Path;

/// One message to record.
#[derive(Clone, Debug)]
pub struct Record {
    /// Channel topic: the key expression it travelled on.
    pub topic: String,
    /// Fully qualified message name (`skillctl.v1.JoystickSample`, or a Foxglove schema's
    /// such as `foxglove.SceneUpdate`).
    pub message_name: &'static str,
    /// When it was received or sent here, ns since the UNIX epoch.
    pub log_time_ns: u64,
    /// The sender's stamp, ns since the UNIX epoch (its clock), or the log time if unknown.
    pub publish_time_ns: u64,
    /// The encoded payload.
    pub data: Vec<u8>,
}

/// How the messages of one schema are encoded in a recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Encoding {
    /// The schema's encoding (`protobuf`, `jsonschema`).
    pub schema_encoding: &'static str,
    /// The schema data: a protobuf descriptor set, or a JSON schema.
    pub schema: &'static [u8],
    /// The messages' encoding (`protobuf`, `json`).
    pub message_encoding: &'static str,
}

/// This crate's messages: protobuf with the compiled descriptor set.
pub const PROTOBUF: Encoding = Encoding {
    schema_encoding: "protobuf",
    schema: crate::FILE_DESCRIPTOR_SET,
    message_encoding: "protobuf",
};

/// Maps a message name to its encoding.
pub type EncodingTable = fn(&str) -> Encoding;

/// Every message is one of this crate's ([`PROTOBUF`]).
pub fn protobuf_only(_message_name: &str) -> Encoding {
    PROTOBUF
}

/// Writes records to an MCAP stream.
pub struct Writer<W: Write + Seek> {
    writer: mcap::Writer<W>,
    encodings: EncodingTable,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, (u16, u32)>,
    written: u64,
}

impl<W: Write + Seek> Writer<W> {
    /// Starts an MCAP stream on `w` whose schemas are all this crate's.
    pub fn new(w: W) -> Result<Self, RecordingError> {
        Self::with_encodings(w, protobuf_only)
    }

    /// Starts an MCAP stream on `w`; `encodings` names each message's schema.
    pub fn with_encodings(w: W, encodings: EncodingTable) -> Result<Self, RecordingError> {
        let opts = mcap::WriteOptions::new().profile("protobuf");
        Ok(Self {
            writer: opts.create(w).map_err(RecordingError::write)?,
            encodings,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            written: 0,
        })
    }

    /// Writes one record.
    pub fn record(&mut self, rec: &Record) -> Result<(), RecordingError> {
        let encoding = (self.encodings)(rec.message_name);
        let schema_id = match self.schemas.get(rec.message_name) {
            Some(&id) => id,
            None => {
                let id = self
                    .writer
                    .add_schema(rec.message_name, encoding.schema_encoding, encoding.schema)
                    .map_err(RecordingError::write)?;
                self.schemas.insert(rec.message_name, id);
                id
            }
        };
        let (channel_id, sequence) = match self.channels.get_mut(&rec.topic) {
            Some(entry) => {
                entry.1 = entry.1.wrapping_add(1);
                *entry
            }
            None => {
                let id = self
                    .writer
                    .add_channel(
                        schema_id,
                        &rec.topic,
                        encoding.message_encoding,
                        &Default::default(),
                    )
                    .map_err(RecordingError::write)?;
                self.channels.insert(rec.topic.clone(), (id, 0));
                (id, 0)
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time: rec.log_time_ns,
            publish_time: rec.publish_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, &rec.data)
            .map_err(RecordingError::write)?;
        self.written += 1;
        Ok(())
    }

    /// Records written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Writes the summary and footer; the records written.
    pub fn finish(mut self) -> Result<u64, RecordingError> {
        self.writer.finish().map_err(RecordingError::write)?;
        Ok(self.written)
    }
}

/// A recording file being written.
pub type FileWriter = Writer<std::io::BufWriter<std::fs::File>>;

/// Creates the recording file at `path` and starts its MCAP stream.
pub fn create_file(path: &Path, encodings: EncodingTable) -> Result<FileWriter, String> {
    let file = std::fs::File::create(path)
        .map_err(|e| format!("cannot create recording {}: {e}", path.display()))?;
    Writer::with_encodings(std::io::BufWriter::new(file), encodings)
        .map_err(|e| format!("cannot start recording {}: {e}", path.display()))
}

/// Why a recording could not be written or read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RecordingError {
    #[error("cannot write the recording: {0}")]
    Write(String),
    #[error("not an MCAP file: {0}")]
    NotMcap(String),
    #[error("damaged MCAP at message {index}: {message}")]
    Damaged { index: usize, message: String },
    #[error("a message on {topic} does not decode: {message}")]
    Undecodable { topic: String, message: String },
}

impl RecordingError {
    fn write(e: mcap::McapError) -> Self {
        Self::Write(e.to_string())
    }
}

/// One recorded message.
#[derive(Clone, Debug)]
pub struct Recorded<'a> {
    message: mcap::Message<'a>,
}

impl Recorded<'_> {
    /// The channel's topic (a key expression).
    pub fn topic(&self) -> &str {
        &self.message.channel.topic
    }

    /// The schema's name, if the channel has one.
    pub fn schema_name(&self) -> Option<&str> {
        self.message
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.as_str())
    }

    /// The schema's encoding (`protobuf`, `jsonschema`), if the channel has one.
    pub fn schema_encoding(&self) -> Option<&str> {
        self.message
            .channel
            .schema
            .as_ref()
            .map(|s| s.encoding.as_str())
    }

    /// The messages' encoding on this channel.
    pub fn message_encoding(&self) -> &str {
        &self.message.channel.message_encoding
    }

    /// The message's sequence number on its channel.
    pub fn sequence(&self) -> u32 {
        self.message.sequence
    }

    /// The payload.
    pub fn data(&self) -> &[u8] {
        &self.message.data
    }

    /// The log time (receipt or sending here), ns since the UNIX epoch.
    pub fn log_time_ns(&self) -> u64 {
        self.message.log_time
    }

    /// The sender's stamp, ns since the UNIX epoch.
    pub fn publish_time_ns(&self) -> u64 {
        self.message.publish_time
    }

    /// The payload decoded as `M`; an error names the topic.
    pub fn decode<M: prost::Message + Default>(&self) -> Result<M, RecordingError> {
        M::decode(self.data()).map_err(|e| RecordingError::Undecodable {
            topic: self.topic().to_owned(),
            message: e.to_string(),
        })
    }
}

/// The messages of a recording, in file order.
pub struct Messages<'a> {
    stream: mcap::MessageStream<'a>,
    index: usize,
    failed: bool,
}

impl<'a> Iterator for Messages<'a> {
    type Item = Result<Recorded<'a>, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let item = self.stream.next()?;
        let index = self.index;
        self.index += 1;
        Some(match item {
            Ok(message) => Ok(Recorded { message }),
            Err(e) => {
                // The stream cannot resume after damage; one error, then the end.
                self.failed = true;
                Err(RecordingError::Damaged {
                    index,
                    message: e.to_string(),
                })
            }
        })
    }
}

/// Reads the messages of the MCAP recording `bytes`.
pub fn read(bytes: &[u8]) -> Result<Messages<'_>, RecordingError> {
    // The stream itself only notices a foreign file at its first message.
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(RecordingError::NotMcap(
            "it does not start with the MCAP magic".into(),
        ));
    }
    let stream =
        mcap::MessageStream::new(bytes).map_err(|e| RecordingError::NotMcap(e.to_string()))?;
    Ok(Messages {
        stream,
        index: 0,
        failed: false,
    })
}

/// The recording was closed cleanly: it ends with its summary.
pub fn is_finished(bytes: &[u8]) -> bool {
    matches!(mcap::Summary::read(bytes), Ok(Some(_)))
}

/// Seconds (f64) to whole nanoseconds, saturating at the ends of `u64`.
pub fn secs_to_ns(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).min(u64::MAX as f64) as u64
    } else {
        0
    }
}

/// Whole nanoseconds since the UNIX epoch back to seconds (f64): the receive times the node
/// takes in, and a replay reads from the recording's log times, are this of the same integer.
pub fn ns_to_secs(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

#[cfg(test)]
mod tests;
