//! Session recording to MCAP, with the schemas embedded: `proto::recording`'s writer with the
//! service's encoding table.
//!
//! Contract: every record handed to the recorder is written, in order, to an MCAP file whose
//! channels are named by key expression and whose schemas are the protobuf descriptors of
//! `proto`, or of Foxglove's well-known schemas for the views (`foxglove.*`, [`crate::viz`];
//! the URDF is one JSON channel), so Foxglove/Lichtblick, Rerun and the Python `mcap` +
//! `mcap-protobuf-support` packages can open it. The node writes it off the control loop, from
//! its outlet's thread (`crate::outlet`); `finish` flushes and closes the file.

use std::io::{Seek, Write};
use std::path::Path;

pub use proto::recording::{ns_to_secs, secs_to_ns, Encoding, FileWriter as FileRecorder, Record};
use proto::recording::{RecordingError, Writer};

/// Starts a recorder of the service's streams and views on `w`: the one writer with the
/// service's encodings ([`encoding`]).
pub fn recorder<W: Write + Seek>(w: W) -> Result<Writer<W>, RecordingError> {
    Writer::with_encodings(w, encoding)
}

/// How messages named `message_name` are encoded: the views' own ([`crate::viz::encoding`]),
/// else protobuf with our descriptor set.
pub fn encoding(message_name: &str) -> Encoding {
    crate::viz::encoding(message_name).unwrap_or(proto::recording::PROTOBUF)
}

/// Creates the recording file at `path` and starts its MCAP stream.
pub fn create_file(path: &Path) -> Result<FileRecorder, String> {
    proto::recording::create_file(path, encoding)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::viz::DESCRIPTION_SCHEMA;

    #[test]
    fn the_service_streams_are_protobuf_and_the_robot_description_json() {
        let mut buf = std::io::Cursor::new(Vec::new());
        let mut rec = recorder(&mut buf).unwrap();
        for (topic, message_name, data) in [
            (
                "skillctl/lwr/joystick",
                "skillctl.v1.JoystickSample",
                vec![],
            ),
            (
                "skillctl/lwr/viz/urdf",
                DESCRIPTION_SCHEMA,
                br#"{"data":""}"#.to_vec(),
            ),
        ] {
            rec.record(&Record {
                topic: topic.into(),
                message_name,
                log_time_ns: 1_000,
                publish_time_ns: 1_000,
                data,
            })
            .unwrap();
        }
        assert_eq!(rec.finish().unwrap(), 2);
        let bytes = buf.into_inner();
        let read: Vec<_> = proto::recording::read(&bytes)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        let encodings: Vec<_> = read
            .iter()
            .map(|m| (m.schema_encoding().unwrap(), m.message_encoding()))
            .collect();
        assert_eq!(
            encodings,
            [("protobuf", "protobuf"), ("jsonschema", "json")]
        );
        for m in &read {
            let want = encoding(m.schema_name().unwrap());
            assert_eq!(m.schema_encoding(), Some(want.schema_encoding));
        }
    }
}
