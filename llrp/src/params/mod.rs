//! LLRP parameters (LLRP 1.0.1 section 16.2), one file per family. Every TLV parameter type
//! implements [`crate::wire::TlvParam`]; TV parameters are plain fields of their parent.
//!
//! Children a decoder does not know are kept verbatim in an `extra` list of [`RawParam`]s and
//! re-encoded after the known ones, so a message from newer firmware survives a round trip.

pub mod access;
pub mod capabilities;
pub mod config;
pub mod custom;
pub mod report;
pub mod rospec;
pub mod status;

pub use crate::wire::RawParam;
pub use custom::{CustomParam, IMPINJ_VENDOR_ID};
pub use status::{
    status_code, FieldError, LlrpStatus, ParameterError, Timestamp, Uptime, UtcTimestamp,
};
