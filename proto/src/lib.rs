//! # proto: the service's wire schema and key expressions
//!
//! Contract: [`v1`] holds the prost types generated from `proto/skillctl.proto` (the one schema,
//! also used by Python clients); [`keys`] is the one place that spells key expressions;
//! [`net`] is how every node joins zenoh (session settings and their precedence, control QoS,
//! the message clock); [`signing`] makes plans authentic end to end (Ed25519);
//! [`recording`] is the one MCAP writer and reader (feature `mcap`);
//! [`FILE_DESCRIPTOR_SET`] is the compiled schema, for recorders and reflection.

pub mod keys;
pub mod net;
#[cfg(feature = "mcap")]
pub mod recording;
pub mod signing;

/// Generated protobuf types, package `skillctl.v1`.
pub mod v1 {
    include!(concat!(env!("OUT_DIR"), "/skillctl.v1.rs"));
}

/// The compiled schema (`google.protobuf.FileDescriptorSet`, protobuf-encoded).
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/skillctl_descriptor.bin"));

/// The schema source, for tools that want the text.
pub const SCHEMA_SOURCE: &str = include_str!("../proto/skillctl.proto");

pub use prost::{DecodeError, Message};
