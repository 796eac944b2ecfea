//! hatnd's messages in MCAP files: what `hatn record` and `hatn demo --record` write and
//! `hatn replay --mcap` reads.
//!
//! A recording has one channel per wire type, its topic the iceoryx2 type name
//! (`hatn.PerceptionSnapshot.v4`, `hatn.PredictionFrame.v4`, `hatn.Heartbeat.v4`), each message
//! the type's whole `#[repr(C)]` struct as it lay in shared memory (message encoding
//! [`WIRE_MESSAGE_ENCODING`]; the schema is the generated C header, whose struct the channel's
//! `c_struct` metadata names), beside the Foxglove channels of `hatn view`
//! ([`crate::foxglove_scene`]). Times are Unix nanoseconds: `log_time` when the recorder
//! received the message, `publish_time` when hatnd published it.

pub mod reader;
pub mod session;
pub mod tap;
pub mod wire;
pub mod writer;

/// Message encoding of the wire channels: the raw bytes of a `#[repr(C)]` struct.
pub const WIRE_MESSAGE_ENCODING: &str = "hatn-repr-c";
/// Schema encoding of the wire channels: a C header declaring the struct.
pub const WIRE_SCHEMA_ENCODING: &str = "c-header";
/// Name of the metadata record with what was recorded (prefix, map, versions).
pub const METADATA_NAME: &str = "hatn";
