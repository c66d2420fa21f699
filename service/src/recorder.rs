//! Session recording to MCAP, with the protobuf schemas embedded.
//!
//! Contract: every message handed to [`Recorder::record`] is written, in order, to an MCAP file
//! whose channels are named by key expression and whose schemas are the protobuf descriptors of
//! `proto`, or of Foxglove's well-known schemas for the views (`foxglove.*`, [`crate::viz`];
//! the URDF is one JSON channel), so Foxglove/Lichtblick, Rerun and the Python `mcap` +
//! `mcap-protobuf-support` packages can open it. The node writes it off the control loop, from
//! its outlet's thread (`crate::outlet`); `finish` flushes and closes the file.

use std::collections::HashMap;
use std::io::{Seek, Write};
use std::path::Path;

/// One message to record.
#[derive(Clone, Debug)]
pub struct Record {
    /// Channel topic: the key expression it travelled on.
    pub topic: String,
    /// Fully qualified protobuf message name (`skillctl.v1.JoystickSample`, or a Foxglove
    /// schema's such as `foxglove.SceneUpdate`).
    pub message_name: &'static str,
    /// When it was received or sent here, ns since the UNIX epoch.
    pub log_time_ns: u64,
    /// The sender's stamp, ns since the UNIX epoch (its clock), or the log time if unknown.
    pub publish_time_ns: u64,
    /// Protobuf-encoded payload.
    pub data: Vec<u8>,
}

/// Writes records to an MCAP stream.
pub struct Recorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, (u16, u32)>,
    written: u64,
}

impl<W: Write + Seek> Recorder<W> {
    /// Starts an MCAP stream on `w`.
    pub fn new(w: W) -> Result<Self, mcap::McapError> {
        let opts = mcap::WriteOptions::new().profile("protobuf");
        Ok(Self {
            writer: opts.create(w)?,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            written: 0,
        })
    }

    /// Writes one record.
    pub fn record(&mut self, rec: &Record) -> Result<(), mcap::McapError> {
        let schema_id = match self.schemas.get(rec.message_name) {
            Some(&id) => id,
            None => {
                let e = encoding(rec.message_name);
                let id = self
                    .writer
                    .add_schema(rec.message_name, e.schema_encoding, e.schema)?;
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
                let id = self.writer.add_channel(
                    schema_id,
                    &rec.topic,
                    encoding(rec.message_name).message_encoding,
                    &Default::default(),
                )?;
                self.channels.insert(rec.topic.clone(), (id, 0));
                (id, 0)
            }
        };
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence,
                log_time: rec.log_time_ns,
                publish_time: rec.publish_time_ns,
            },
            &rec.data,
        )?;
        self.written += 1;
        Ok(())
    }

    /// Records written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Writes the summary and footer.
    pub fn finish(mut self) -> Result<u64, mcap::McapError> {
        self.writer.finish()?;
        Ok(self.written)
    }
}

/// How messages named `message_name` are encoded: the views' own ([`crate::viz::encoding`]),
/// else protobuf with our descriptor set.
pub fn encoding(message_name: &str) -> crate::viz::Encoding {
    crate::viz::encoding(message_name).unwrap_or(crate::viz::Encoding {
        schema_encoding: "protobuf",
        schema: proto::FILE_DESCRIPTOR_SET,
        message_encoding: "protobuf",
    })
}

/// A recording file being written.
pub type FileRecorder = Recorder<std::io::BufWriter<std::fs::File>>;

/// Creates the recording file at `path` and starts its MCAP stream.
pub fn create_file(path: &Path) -> Result<FileRecorder, String> {
    let file = std::fs::File::create(path)
        .map_err(|e| format!("cannot create recording {}: {e}", path.display()))?;
    Recorder::new(std::io::BufWriter::new(file))
        .map_err(|e| format!("cannot start recording {}: {e}", path.display()))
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
mod tests {
    use super::*;
    use proto::v1::{Header, JoystickSample, Vec2};
    use proto::Message;

    #[test]
    fn writes_a_readable_mcap_with_schemas() {
        let mut buf = std::io::Cursor::new(Vec::new());
        let mut rec = Recorder::new(&mut buf).unwrap();
        for k in 0..10u64 {
            let msg = JoystickSample {
                header: Some(Header {
                    stamp_s: k as f64 * 0.02,
                    seq: k,
                    sender: "op".into(),
                }),
                velocity: Some(Vec2 { x: 0.1, y: 0.0 }),
                deadman: true,
                ..Default::default()
            };
            rec.record(&Record {
                topic: "skillctl/lwr/joystick".into(),
                message_name: "skillctl.v1.JoystickSample",
                log_time_ns: 1_000 + k,
                publish_time_ns: 1_000 + k,
                data: msg.encode_to_vec(),
            })
            .unwrap();
        }
        assert_eq!(rec.finish().unwrap(), 10);
        let bytes = buf.into_inner();
        let messages: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(messages.len(), 10);
        let first = &messages[0];
        assert_eq!(first.channel.topic, "skillctl/lwr/joystick");
        let schema = first.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "protobuf");
        assert_eq!(schema.name, "skillctl.v1.JoystickSample");
        let decoded = JoystickSample::decode(&first.data[..]).unwrap();
        assert_eq!(decoded.header.unwrap().seq, 0);
        assert!(messages
            .windows(2)
            .all(|w| w[0].sequence + 1 == w[1].sequence));
    }
}
