//! LLRP messages (LLRP 1.0.1 section 16.1): the 10-byte header and every message of an
//! inventory session, plus the Impinj custom messages. A message type this codec does not know
//! is kept as [`MessageBody::Unknown`] with its body bytes; parameters left after a message's
//! known fields are kept in [`Message::extra`]. Re-encoding a decoded message reproduces its
//! bytes whenever the sender followed the standard's parameter order.

use crate::error::{DecodeError, DecodeErrorKind, DecodeResult};
use crate::params::access::AccessSpec;
use crate::params::capabilities::ReaderCapabilities;
use crate::params::config::ReaderConfig;
use crate::params::custom::{put_customs, CustomParam, CUSTOM_TYPE, IMPINJ_VENDOR_ID};
use crate::params::report::{ReaderEventNotificationData, TagReportData};
use crate::params::rospec::RoSpec;
use crate::params::status::LlrpStatus;
use crate::wire::{put_raw, required, RawParam, Reader, TlvParam, WriteExt};

/// Length of the message header: version/type, length, message ID.
pub const HEADER_LEN: usize = 10;
/// The LLRP version this codec speaks (LLRP 1.0.1 encodes it as 1).
pub const LLRP_VERSION: u8 = 1;

/// Message type numbers (LLRP 1.0.1 section 16.1).
#[allow(missing_docs)]
pub mod msg_type {
    pub const GET_READER_CAPABILITIES: u16 = 1;
    pub const GET_READER_CONFIG: u16 = 2;
    pub const SET_READER_CONFIG: u16 = 3;
    pub const CLOSE_CONNECTION_RESPONSE: u16 = 4;
    pub const GET_READER_CAPABILITIES_RESPONSE: u16 = 11;
    pub const GET_READER_CONFIG_RESPONSE: u16 = 12;
    pub const SET_READER_CONFIG_RESPONSE: u16 = 13;
    pub const CLOSE_CONNECTION: u16 = 14;
    pub const ADD_ROSPEC: u16 = 20;
    pub const DELETE_ROSPEC: u16 = 21;
    pub const START_ROSPEC: u16 = 22;
    pub const STOP_ROSPEC: u16 = 23;
    pub const ENABLE_ROSPEC: u16 = 24;
    pub const DISABLE_ROSPEC: u16 = 25;
    pub const GET_ROSPECS: u16 = 26;
    pub const ADD_ROSPEC_RESPONSE: u16 = 30;
    pub const DELETE_ROSPEC_RESPONSE: u16 = 31;
    pub const START_ROSPEC_RESPONSE: u16 = 32;
    pub const STOP_ROSPEC_RESPONSE: u16 = 33;
    pub const ENABLE_ROSPEC_RESPONSE: u16 = 34;
    pub const DISABLE_ROSPEC_RESPONSE: u16 = 35;
    pub const GET_ROSPECS_RESPONSE: u16 = 36;
    pub const ADD_ACCESSSPEC: u16 = 40;
    pub const DELETE_ACCESSSPEC: u16 = 41;
    pub const ENABLE_ACCESSSPEC: u16 = 42;
    pub const DISABLE_ACCESSSPEC: u16 = 43;
    pub const GET_ACCESSSPECS: u16 = 44;
    pub const ADD_ACCESSSPEC_RESPONSE: u16 = 50;
    pub const DELETE_ACCESSSPEC_RESPONSE: u16 = 51;
    pub const ENABLE_ACCESSSPEC_RESPONSE: u16 = 52;
    pub const DISABLE_ACCESSSPEC_RESPONSE: u16 = 53;
    pub const GET_ACCESSSPECS_RESPONSE: u16 = 54;
    pub const GET_REPORT: u16 = 60;
    pub const RO_ACCESS_REPORT: u16 = 61;
    pub const KEEPALIVE: u16 = 62;
    pub const READER_EVENT_NOTIFICATION: u16 = 63;
    pub const ENABLE_EVENTS_AND_REPORTS: u16 = 64;
    pub const KEEPALIVE_ACK: u16 = 72;
    pub const ERROR_MESSAGE: u16 = 100;
    pub const CUSTOM_MESSAGE: u16 = 1023;
}

/// Impinj custom message subtypes (vendor 25882).
#[allow(missing_docs)]
pub mod impinj_msg {
    pub const ENABLE_EXTENSIONS: u8 = 21;
    pub const ENABLE_EXTENSIONS_RESPONSE: u8 = 22;
    pub const SAVE_SETTINGS: u8 = 23;
    pub const SAVE_SETTINGS_RESPONSE: u8 = 24;
}

/// The body of a message, by type.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[allow(missing_docs)]
pub enum MessageBody {
    /// GET_READER_CAPABILITIES (1): 0 all, 1 general, 2 LLRP, 3 regulatory, 4 air protocol.
    GetReaderCapabilities {
        requested_data: u8,
        custom: Vec<CustomParam>,
    },
    /// GET_READER_CAPABILITIES_RESPONSE (11).
    GetReaderCapabilitiesResponse {
        status: LlrpStatus,
        capabilities: ReaderCapabilities,
    },
    /// GET_READER_CONFIG (2).
    GetReaderConfig {
        antenna_id: u16,
        requested_data: u8,
        gpi_port: u16,
        gpo_port: u16,
        custom: Vec<CustomParam>,
    },
    /// GET_READER_CONFIG_RESPONSE (12).
    GetReaderConfigResponse {
        status: LlrpStatus,
        config: ReaderConfig,
    },
    /// SET_READER_CONFIG (3).
    SetReaderConfig {
        reset_to_factory_default: bool,
        config: ReaderConfig,
    },
    /// SET_READER_CONFIG_RESPONSE (13).
    SetReaderConfigResponse(LlrpStatus),
    /// CLOSE_CONNECTION (14).
    CloseConnection,
    /// CLOSE_CONNECTION_RESPONSE (4).
    CloseConnectionResponse(LlrpStatus),
    /// ADD_ROSPEC (20).
    AddRoSpec(RoSpec),
    /// ADD_ROSPEC_RESPONSE (30).
    AddRoSpecResponse(LlrpStatus),
    /// DELETE_ROSPEC (21); ROSpecID 0 means all.
    DeleteRoSpec { rospec_id: u32 },
    /// DELETE_ROSPEC_RESPONSE (31).
    DeleteRoSpecResponse(LlrpStatus),
    /// START_ROSPEC (22).
    StartRoSpec { rospec_id: u32 },
    /// START_ROSPEC_RESPONSE (32).
    StartRoSpecResponse(LlrpStatus),
    /// STOP_ROSPEC (23).
    StopRoSpec { rospec_id: u32 },
    /// STOP_ROSPEC_RESPONSE (33).
    StopRoSpecResponse(LlrpStatus),
    /// ENABLE_ROSPEC (24).
    EnableRoSpec { rospec_id: u32 },
    /// ENABLE_ROSPEC_RESPONSE (34).
    EnableRoSpecResponse(LlrpStatus),
    /// DISABLE_ROSPEC (25).
    DisableRoSpec { rospec_id: u32 },
    /// DISABLE_ROSPEC_RESPONSE (35).
    DisableRoSpecResponse(LlrpStatus),
    /// GET_ROSPECS (26).
    GetRoSpecs,
    /// GET_ROSPECS_RESPONSE (36).
    GetRoSpecsResponse {
        status: LlrpStatus,
        rospecs: Vec<RoSpec>,
    },
    /// ADD_ACCESSSPEC (40).
    AddAccessSpec(AccessSpec),
    /// ADD_ACCESSSPEC_RESPONSE (50).
    AddAccessSpecResponse(LlrpStatus),
    /// DELETE_ACCESSSPEC (41); AccessSpecID 0 means all.
    DeleteAccessSpec { access_spec_id: u32 },
    /// DELETE_ACCESSSPEC_RESPONSE (51).
    DeleteAccessSpecResponse(LlrpStatus),
    /// ENABLE_ACCESSSPEC (42); AccessSpecID 0 means all.
    EnableAccessSpec { access_spec_id: u32 },
    /// ENABLE_ACCESSSPEC_RESPONSE (52).
    EnableAccessSpecResponse(LlrpStatus),
    /// DISABLE_ACCESSSPEC (43); AccessSpecID 0 means all.
    DisableAccessSpec { access_spec_id: u32 },
    /// DISABLE_ACCESSSPEC_RESPONSE (53).
    DisableAccessSpecResponse(LlrpStatus),
    /// GET_ACCESSSPECS (44).
    GetAccessSpecs,
    /// GET_ACCESSSPECS_RESPONSE (54): the AccessSpecs in the order they were added.
    GetAccessSpecsResponse {
        status: LlrpStatus,
        access_specs: Vec<AccessSpec>,
    },
    /// GET_REPORT (60).
    GetReport,
    /// RO_ACCESS_REPORT (61).
    RoAccessReport {
        tag_reports: Vec<TagReportData>,
        /// RFSurveyReportData parameters, kept verbatim.
        rf_survey_reports: Vec<RawParam>,
        custom: Vec<CustomParam>,
    },
    /// KEEPALIVE (62).
    Keepalive,
    /// KEEPALIVE_ACK (72).
    KeepaliveAck,
    /// READER_EVENT_NOTIFICATION (63).
    ReaderEventNotification(ReaderEventNotificationData),
    /// ENABLE_EVENTS_AND_REPORTS (64).
    EnableEventsAndReports,
    /// ERROR_MESSAGE (100).
    ErrorMessage(LlrpStatus),
    /// IMPINJ_ENABLE_EXTENSIONS (custom message, Impinj subtype 21).
    ImpinjEnableExtensions,
    /// IMPINJ_ENABLE_EXTENSIONS_RESPONSE (custom message, Impinj subtype 22).
    ImpinjEnableExtensionsResponse(LlrpStatus),
    /// Any other CUSTOM_MESSAGE (1023), payload verbatim (hex in serde output).
    CustomMessage {
        vendor: u32,
        subtype: u8,
        #[serde(serialize_with = "crate::wire::serialize_hex")]
        data: Vec<u8>,
    },
    /// A message type this codec does not know, body verbatim (hex in serde output).
    Unknown {
        msg_type: u16,
        #[serde(serialize_with = "crate::wire::serialize_hex")]
        data: Vec<u8>,
    },
}

/// One LLRP message.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Message {
    /// The version field of the header (1 for LLRP 1.0.1).
    pub version: u8,
    /// Message ID: a response carries the ID of its request.
    pub id: u32,
    /// The body.
    pub body: MessageBody,
    /// Parameters after the body's known fields that this codec does not know, verbatim.
    pub extra: Vec<RawParam>,
}

/// A decoded message header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Header {
    /// Message type.
    pub ty: u16,
    /// Version field.
    pub version: u8,
    /// Total message length, header included.
    pub len: u32,
    /// Message ID.
    pub id: u32,
}

impl Header {
    /// Parses the 10 header bytes without checking the length against anything.
    pub fn parse(h: &[u8; HEADER_LEN]) -> Self {
        Self {
            ty: u16::from_be_bytes([h[0], h[1]]) & 0x03ff,
            version: (h[0] >> 2) & 0x07,
            len: u32::from_be_bytes([h[2], h[3], h[4], h[5]]),
            id: u32::from_be_bytes([h[6], h[7], h[8], h[9]]),
        }
    }
}

/// Checks a message header against the bytes available: returns the header.
/// `available` is how many bytes of the message are at hand (the whole message for
/// [`Message::decode`]).
///
/// # Errors
/// Truncated header, a length field that disagrees with `available` or is below 10, a version
/// other than 1 or 2.
pub fn check_header(msg: &[u8], available: usize) -> DecodeResult<Header> {
    let h: [u8; HEADER_LEN] = msg
        .get(..HEADER_LEN)
        .and_then(|s| s.try_into().ok())
        .ok_or_else(|| {
            DecodeError::new(
                DecodeErrorKind::Truncated {
                    needed: HEADER_LEN,
                    available: msg.len(),
                },
                0,
            )
        })?;
    let header = Header::parse(&h);
    let len = header.len;
    if !(1..=2).contains(&header.version) {
        return Err(DecodeError::new(
            DecodeErrorKind::BadVersion(header.version),
            0,
        ));
    }
    if (len as usize) != available || (len as usize) < HEADER_LEN {
        return Err(DecodeError::new(
            DecodeErrorKind::BadMessageLength {
                length: u64::from(len),
                min: HEADER_LEN as u64,
                max: available as u64,
            },
            2,
        ));
    }
    Ok(header)
}

/// The standard's name of a message type.
pub fn type_name(ty: u16) -> &'static str {
    use msg_type as t;
    match ty {
        t::GET_READER_CAPABILITIES => "GET_READER_CAPABILITIES",
        t::GET_READER_CONFIG => "GET_READER_CONFIG",
        t::SET_READER_CONFIG => "SET_READER_CONFIG",
        t::CLOSE_CONNECTION_RESPONSE => "CLOSE_CONNECTION_RESPONSE",
        t::GET_READER_CAPABILITIES_RESPONSE => "GET_READER_CAPABILITIES_RESPONSE",
        t::GET_READER_CONFIG_RESPONSE => "GET_READER_CONFIG_RESPONSE",
        t::SET_READER_CONFIG_RESPONSE => "SET_READER_CONFIG_RESPONSE",
        t::CLOSE_CONNECTION => "CLOSE_CONNECTION",
        t::ADD_ROSPEC => "ADD_ROSPEC",
        t::DELETE_ROSPEC => "DELETE_ROSPEC",
        t::START_ROSPEC => "START_ROSPEC",
        t::STOP_ROSPEC => "STOP_ROSPEC",
        t::ENABLE_ROSPEC => "ENABLE_ROSPEC",
        t::DISABLE_ROSPEC => "DISABLE_ROSPEC",
        t::GET_ROSPECS => "GET_ROSPECS",
        t::ADD_ROSPEC_RESPONSE => "ADD_ROSPEC_RESPONSE",
        t::DELETE_ROSPEC_RESPONSE => "DELETE_ROSPEC_RESPONSE",
        t::START_ROSPEC_RESPONSE => "START_ROSPEC_RESPONSE",
        t::STOP_ROSPEC_RESPONSE => "STOP_ROSPEC_RESPONSE",
        t::ENABLE_ROSPEC_RESPONSE => "ENABLE_ROSPEC_RESPONSE",
        t::DISABLE_ROSPEC_RESPONSE => "DISABLE_ROSPEC_RESPONSE",
        t::GET_ROSPECS_RESPONSE => "GET_ROSPECS_RESPONSE",
        t::ADD_ACCESSSPEC => "ADD_ACCESSSPEC",
        t::DELETE_ACCESSSPEC => "DELETE_ACCESSSPEC",
        t::ENABLE_ACCESSSPEC => "ENABLE_ACCESSSPEC",
        t::DISABLE_ACCESSSPEC => "DISABLE_ACCESSSPEC",
        t::GET_ACCESSSPECS => "GET_ACCESSSPECS",
        t::ADD_ACCESSSPEC_RESPONSE => "ADD_ACCESSSPEC_RESPONSE",
        t::DELETE_ACCESSSPEC_RESPONSE => "DELETE_ACCESSSPEC_RESPONSE",
        t::ENABLE_ACCESSSPEC_RESPONSE => "ENABLE_ACCESSSPEC_RESPONSE",
        t::DISABLE_ACCESSSPEC_RESPONSE => "DISABLE_ACCESSSPEC_RESPONSE",
        t::GET_ACCESSSPECS_RESPONSE => "GET_ACCESSSPECS_RESPONSE",
        t::GET_REPORT => "GET_REPORT",
        t::RO_ACCESS_REPORT => "RO_ACCESS_REPORT",
        t::KEEPALIVE => "KEEPALIVE",
        t::READER_EVENT_NOTIFICATION => "READER_EVENT_NOTIFICATION",
        t::ENABLE_EVENTS_AND_REPORTS => "ENABLE_EVENTS_AND_REPORTS",
        t::KEEPALIVE_ACK => "KEEPALIVE_ACK",
        t::ERROR_MESSAGE => "ERROR_MESSAGE",
        t::CUSTOM_MESSAGE => "CUSTOM_MESSAGE",
        _ => "UNKNOWN",
    }
}

fn status(r: &mut Reader<'_>) -> DecodeResult<LlrpStatus> {
    let at = r.offset();
    match r.peek_param()? {
        Some(h) if h.ty() == LlrpStatus::TYPE => r.param(),
        _ => Err(DecodeError::new(
            DecodeErrorKind::MissingParameter("LLRPStatus"),
            at,
        )),
    }
}

fn customs(r: &mut Reader<'_>) -> DecodeResult<Vec<CustomParam>> {
    let mut v = Vec::new();
    while let Some(h) = r.peek_param()? {
        if h.ty() != CUSTOM_TYPE {
            break;
        }
        v.push(r.custom()?);
    }
    Ok(v)
}

impl MessageBody {
    /// The message type number of this body.
    pub fn msg_type(&self) -> u16 {
        use msg_type as t;
        use MessageBody as B;
        match self {
            B::GetReaderCapabilities { .. } => t::GET_READER_CAPABILITIES,
            B::GetReaderCapabilitiesResponse { .. } => t::GET_READER_CAPABILITIES_RESPONSE,
            B::GetReaderConfig { .. } => t::GET_READER_CONFIG,
            B::GetReaderConfigResponse { .. } => t::GET_READER_CONFIG_RESPONSE,
            B::SetReaderConfig { .. } => t::SET_READER_CONFIG,
            B::SetReaderConfigResponse(_) => t::SET_READER_CONFIG_RESPONSE,
            B::CloseConnection => t::CLOSE_CONNECTION,
            B::CloseConnectionResponse(_) => t::CLOSE_CONNECTION_RESPONSE,
            B::AddRoSpec(_) => t::ADD_ROSPEC,
            B::AddRoSpecResponse(_) => t::ADD_ROSPEC_RESPONSE,
            B::DeleteRoSpec { .. } => t::DELETE_ROSPEC,
            B::DeleteRoSpecResponse(_) => t::DELETE_ROSPEC_RESPONSE,
            B::StartRoSpec { .. } => t::START_ROSPEC,
            B::StartRoSpecResponse(_) => t::START_ROSPEC_RESPONSE,
            B::StopRoSpec { .. } => t::STOP_ROSPEC,
            B::StopRoSpecResponse(_) => t::STOP_ROSPEC_RESPONSE,
            B::EnableRoSpec { .. } => t::ENABLE_ROSPEC,
            B::EnableRoSpecResponse(_) => t::ENABLE_ROSPEC_RESPONSE,
            B::DisableRoSpec { .. } => t::DISABLE_ROSPEC,
            B::DisableRoSpecResponse(_) => t::DISABLE_ROSPEC_RESPONSE,
            B::GetRoSpecs => t::GET_ROSPECS,
            B::GetRoSpecsResponse { .. } => t::GET_ROSPECS_RESPONSE,
            B::AddAccessSpec(_) => t::ADD_ACCESSSPEC,
            B::AddAccessSpecResponse(_) => t::ADD_ACCESSSPEC_RESPONSE,
            B::DeleteAccessSpec { .. } => t::DELETE_ACCESSSPEC,
            B::DeleteAccessSpecResponse(_) => t::DELETE_ACCESSSPEC_RESPONSE,
            B::EnableAccessSpec { .. } => t::ENABLE_ACCESSSPEC,
            B::EnableAccessSpecResponse(_) => t::ENABLE_ACCESSSPEC_RESPONSE,
            B::DisableAccessSpec { .. } => t::DISABLE_ACCESSSPEC,
            B::DisableAccessSpecResponse(_) => t::DISABLE_ACCESSSPEC_RESPONSE,
            B::GetAccessSpecs => t::GET_ACCESSSPECS,
            B::GetAccessSpecsResponse { .. } => t::GET_ACCESSSPECS_RESPONSE,
            B::GetReport => t::GET_REPORT,
            B::RoAccessReport { .. } => t::RO_ACCESS_REPORT,
            B::Keepalive => t::KEEPALIVE,
            B::KeepaliveAck => t::KEEPALIVE_ACK,
            B::ReaderEventNotification(_) => t::READER_EVENT_NOTIFICATION,
            B::EnableEventsAndReports => t::ENABLE_EVENTS_AND_REPORTS,
            B::ErrorMessage(_) => t::ERROR_MESSAGE,
            B::ImpinjEnableExtensions
            | B::ImpinjEnableExtensionsResponse(_)
            | B::CustomMessage { .. } => t::CUSTOM_MESSAGE,
            B::Unknown { msg_type, .. } => *msg_type,
        }
    }

    /// The LLRPStatus of a response or ERROR_MESSAGE.
    pub fn status(&self) -> Option<&LlrpStatus> {
        use MessageBody as B;
        match self {
            B::GetReaderCapabilitiesResponse { status, .. }
            | B::GetReaderConfigResponse { status, .. }
            | B::GetRoSpecsResponse { status, .. }
            | B::GetAccessSpecsResponse { status, .. }
            | B::SetReaderConfigResponse(status)
            | B::CloseConnectionResponse(status)
            | B::AddRoSpecResponse(status)
            | B::DeleteRoSpecResponse(status)
            | B::StartRoSpecResponse(status)
            | B::StopRoSpecResponse(status)
            | B::EnableRoSpecResponse(status)
            | B::DisableRoSpecResponse(status)
            | B::AddAccessSpecResponse(status)
            | B::DeleteAccessSpecResponse(status)
            | B::EnableAccessSpecResponse(status)
            | B::DisableAccessSpecResponse(status)
            | B::ErrorMessage(status)
            | B::ImpinjEnableExtensionsResponse(status) => Some(status),
            _ => None,
        }
    }

    /// Decodes the body of a message of type `ty` from `r` (positioned after the header).
    /// Parameters the body does not know may be pushed to `extra` (the caller collects the
    /// rest after the body's known fields).
    ///
    /// # Errors
    /// Any [`DecodeError`] of the body's fields and parameters.
    pub fn decode(ty: u16, r: &mut Reader<'_>, extra: &mut Vec<RawParam>) -> DecodeResult<Self> {
        use msg_type as t;
        use MessageBody as B;
        let at = r.offset();
        Ok(match ty {
            t::GET_READER_CAPABILITIES => B::GetReaderCapabilities {
                requested_data: r.u8()?,
                custom: customs(r)?,
            },
            t::GET_READER_CAPABILITIES_RESPONSE => B::GetReaderCapabilitiesResponse {
                status: status(r)?,
                capabilities: ReaderCapabilities::decode_params(r)?,
            },
            t::GET_READER_CONFIG => B::GetReaderConfig {
                antenna_id: r.u16()?,
                requested_data: r.u8()?,
                gpi_port: r.u16()?,
                gpo_port: r.u16()?,
                custom: customs(r)?,
            },
            t::GET_READER_CONFIG_RESPONSE => B::GetReaderConfigResponse {
                status: status(r)?,
                config: ReaderConfig::decode_params(r)?,
            },
            t::SET_READER_CONFIG => B::SetReaderConfig {
                reset_to_factory_default: r.u8()? & 0x80 != 0,
                config: ReaderConfig::decode_params(r)?,
            },
            t::SET_READER_CONFIG_RESPONSE => B::SetReaderConfigResponse(status(r)?),
            t::CLOSE_CONNECTION => B::CloseConnection,
            t::CLOSE_CONNECTION_RESPONSE => B::CloseConnectionResponse(status(r)?),
            t::ADD_ROSPEC => {
                let spec = match r.peek_param()? {
                    Some(h) if h.ty() == RoSpec::TYPE => Some(r.param()?),
                    _ => None,
                };
                B::AddRoSpec(required(spec, "ROSpec", at)?)
            }
            t::ADD_ROSPEC_RESPONSE => B::AddRoSpecResponse(status(r)?),
            t::DELETE_ROSPEC => B::DeleteRoSpec {
                rospec_id: r.u32()?,
            },
            t::DELETE_ROSPEC_RESPONSE => B::DeleteRoSpecResponse(status(r)?),
            t::START_ROSPEC => B::StartRoSpec {
                rospec_id: r.u32()?,
            },
            t::START_ROSPEC_RESPONSE => B::StartRoSpecResponse(status(r)?),
            t::STOP_ROSPEC => B::StopRoSpec {
                rospec_id: r.u32()?,
            },
            t::STOP_ROSPEC_RESPONSE => B::StopRoSpecResponse(status(r)?),
            t::ENABLE_ROSPEC => B::EnableRoSpec {
                rospec_id: r.u32()?,
            },
            t::ENABLE_ROSPEC_RESPONSE => B::EnableRoSpecResponse(status(r)?),
            t::DISABLE_ROSPEC => B::DisableRoSpec {
                rospec_id: r.u32()?,
            },
            t::DISABLE_ROSPEC_RESPONSE => B::DisableRoSpecResponse(status(r)?),
            t::GET_ROSPECS => B::GetRoSpecs,
            t::GET_ROSPECS_RESPONSE => {
                let status = status(r)?;
                let mut rospecs = Vec::new();
                while let Some(h) = r.peek_param()? {
                    if h.ty() != RoSpec::TYPE {
                        break;
                    }
                    rospecs.push(r.param()?);
                }
                B::GetRoSpecsResponse { status, rospecs }
            }
            t::ADD_ACCESSSPEC => {
                let spec = match r.peek_param()? {
                    Some(h) if h.ty() == AccessSpec::TYPE => Some(r.param()?),
                    _ => None,
                };
                B::AddAccessSpec(required(spec, "AccessSpec", at)?)
            }
            t::ADD_ACCESSSPEC_RESPONSE => B::AddAccessSpecResponse(status(r)?),
            t::DELETE_ACCESSSPEC => B::DeleteAccessSpec {
                access_spec_id: r.u32()?,
            },
            t::DELETE_ACCESSSPEC_RESPONSE => B::DeleteAccessSpecResponse(status(r)?),
            t::ENABLE_ACCESSSPEC => B::EnableAccessSpec {
                access_spec_id: r.u32()?,
            },
            t::ENABLE_ACCESSSPEC_RESPONSE => B::EnableAccessSpecResponse(status(r)?),
            t::DISABLE_ACCESSSPEC => B::DisableAccessSpec {
                access_spec_id: r.u32()?,
            },
            t::DISABLE_ACCESSSPEC_RESPONSE => B::DisableAccessSpecResponse(status(r)?),
            t::GET_ACCESSSPECS => B::GetAccessSpecs,
            t::GET_ACCESSSPECS_RESPONSE => {
                let status = status(r)?;
                let mut access_specs = Vec::new();
                while let Some(h) = r.peek_param()? {
                    if h.ty() != AccessSpec::TYPE {
                        break;
                    }
                    access_specs.push(r.param()?);
                }
                B::GetAccessSpecsResponse {
                    status,
                    access_specs,
                }
            }
            t::GET_REPORT => B::GetReport,
            t::RO_ACCESS_REPORT => {
                // Liberal in order: a report parameter after an unknown one is still decoded
                // (the fast path does the same), unknown ones go to the message's extras.
                let mut tag_reports = Vec::new();
                let mut rf_survey_reports = Vec::new();
                let mut custom = Vec::new();
                while let Some(h) = r.peek_param()? {
                    match h.ty() {
                        TagReportData::TYPE => tag_reports.push(r.param()?),
                        242 => rf_survey_reports.push(r.raw_param()?),
                        CUSTOM_TYPE => custom.push(r.custom()?),
                        _ => extra.push(r.raw_param()?),
                    }
                }
                B::RoAccessReport {
                    tag_reports,
                    rf_survey_reports,
                    custom,
                }
            }
            t::KEEPALIVE => B::Keepalive,
            t::KEEPALIVE_ACK => B::KeepaliveAck,
            t::READER_EVENT_NOTIFICATION => {
                let d = match r.peek_param()? {
                    Some(h) if h.ty() == ReaderEventNotificationData::TYPE => Some(r.param()?),
                    _ => None,
                };
                B::ReaderEventNotification(required(d, "ReaderEventNotificationData", at)?)
            }
            t::ENABLE_EVENTS_AND_REPORTS => B::EnableEventsAndReports,
            t::ERROR_MESSAGE => B::ErrorMessage(status(r)?),
            t::CUSTOM_MESSAGE => {
                let vendor = r.u32()?;
                let subtype = r.u8()?;
                match (vendor, subtype) {
                    (IMPINJ_VENDOR_ID, impinj_msg::ENABLE_EXTENSIONS) if r.remaining() == 4 => {
                        r.u32()?;
                        B::ImpinjEnableExtensions
                    }
                    (IMPINJ_VENDOR_ID, impinj_msg::ENABLE_EXTENSIONS_RESPONSE) => {
                        B::ImpinjEnableExtensionsResponse(status(r)?)
                    }
                    _ => B::CustomMessage {
                        vendor,
                        subtype,
                        data: r.rest().to_vec(),
                    },
                }
            }
            _ => B::Unknown {
                msg_type: ty,
                data: r.rest().to_vec(),
            },
        })
    }

    /// Appends the body (everything after the header).
    pub fn encode(&self, w: &mut Vec<u8>) {
        use MessageBody as B;
        match self {
            B::GetReaderCapabilities {
                requested_data,
                custom,
            } => {
                w.put_u8(*requested_data);
                put_customs(w, custom);
            }
            B::GetReaderCapabilitiesResponse {
                status,
                capabilities,
            } => {
                status.encode(w);
                capabilities.encode_params(w);
            }
            B::GetReaderConfig {
                antenna_id,
                requested_data,
                gpi_port,
                gpo_port,
                custom,
            } => {
                w.put_u16(*antenna_id);
                w.put_u8(*requested_data);
                w.put_u16(*gpi_port);
                w.put_u16(*gpo_port);
                put_customs(w, custom);
            }
            B::GetReaderConfigResponse { status, config } => {
                status.encode(w);
                config.encode_params(w);
            }
            B::SetReaderConfig {
                reset_to_factory_default,
                config,
            } => {
                w.put_u8(if *reset_to_factory_default { 0x80 } else { 0 });
                config.encode_set_params(w);
            }
            B::SetReaderConfigResponse(s)
            | B::CloseConnectionResponse(s)
            | B::AddRoSpecResponse(s)
            | B::DeleteRoSpecResponse(s)
            | B::StartRoSpecResponse(s)
            | B::StopRoSpecResponse(s)
            | B::EnableRoSpecResponse(s)
            | B::DisableRoSpecResponse(s)
            | B::AddAccessSpecResponse(s)
            | B::DeleteAccessSpecResponse(s)
            | B::EnableAccessSpecResponse(s)
            | B::DisableAccessSpecResponse(s)
            | B::ErrorMessage(s) => s.encode(w),
            B::CloseConnection
            | B::GetRoSpecs
            | B::GetAccessSpecs
            | B::GetReport
            | B::Keepalive
            | B::KeepaliveAck
            | B::EnableEventsAndReports => {}
            B::AddRoSpec(spec) => spec.encode(w),
            B::DeleteRoSpec { rospec_id }
            | B::StartRoSpec { rospec_id }
            | B::StopRoSpec { rospec_id }
            | B::EnableRoSpec { rospec_id }
            | B::DisableRoSpec { rospec_id } => w.put_u32(*rospec_id),
            B::AddAccessSpec(spec) => spec.encode(w),
            B::DeleteAccessSpec { access_spec_id }
            | B::EnableAccessSpec { access_spec_id }
            | B::DisableAccessSpec { access_spec_id } => w.put_u32(*access_spec_id),
            B::GetRoSpecsResponse { status, rospecs } => {
                status.encode(w);
                for s in rospecs {
                    s.encode(w);
                }
            }
            B::GetAccessSpecsResponse {
                status,
                access_specs,
            } => {
                status.encode(w);
                for s in access_specs {
                    s.encode(w);
                }
            }
            B::RoAccessReport {
                tag_reports,
                rf_survey_reports,
                custom,
            } => {
                for t in tag_reports {
                    t.encode(w);
                }
                put_raw(w, rf_survey_reports);
                put_customs(w, custom);
            }
            B::ReaderEventNotification(d) => d.encode(w),
            B::ImpinjEnableExtensions => {
                w.put_u32(IMPINJ_VENDOR_ID);
                w.put_u8(impinj_msg::ENABLE_EXTENSIONS);
                w.put_u32(0);
            }
            B::ImpinjEnableExtensionsResponse(s) => {
                w.put_u32(IMPINJ_VENDOR_ID);
                w.put_u8(impinj_msg::ENABLE_EXTENSIONS_RESPONSE);
                s.encode(w);
            }
            B::CustomMessage {
                vendor,
                subtype,
                data,
            } => {
                w.put_u32(*vendor);
                w.put_u8(*subtype);
                w.put_slice(data);
            }
            B::Unknown { data, .. } => w.put_slice(data),
        }
    }
}

impl Message {
    /// A version-1 message with no extra parameters.
    pub fn new(id: u32, body: MessageBody) -> Self {
        Self {
            version: LLRP_VERSION,
            id,
            body,
            extra: Vec::new(),
        }
    }

    /// Decodes one complete message, header included; `msg` must hold exactly that message.
    ///
    /// # Errors
    /// A [`DecodeError`] whose offset counts from the first header byte and whose path starts
    /// with the message type's name.
    pub fn decode(msg: &[u8]) -> DecodeResult<Self> {
        let Header {
            ty, version, id, ..
        } = check_header(msg, msg.len())?;
        let mut r = Reader::new(msg, HEADER_LEN);
        let name = type_name(ty);
        let mut extra = Vec::new();
        let body = MessageBody::decode(ty, &mut r, &mut extra).map_err(|e| e.within(name))?;
        while r.peek_param().map_err(|e| e.within(name))?.is_some() {
            extra.push(r.raw_param().map_err(|e| e.within(name))?);
        }
        Ok(Self {
            version,
            id,
            body,
            extra,
        })
    }

    /// Appends the encoded message, header included.
    pub fn encode_into(&self, w: &mut Vec<u8>) {
        let start = w.len();
        let ty = self.body.msg_type() & 0x03ff;
        w.put_u16((u16::from(self.version & 0x07) << 10) | ty);
        w.put_u32(0);
        w.put_u32(self.id);
        self.body.encode(w);
        put_raw(w, &self.extra);
        let len = (w.len() - start) as u32;
        w[start + 2..start + 6].copy_from_slice(&len.to_be_bytes());
    }

    /// The encoded message, header included.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Vec::new();
        self.encode_into(&mut w);
        w
    }
}

/// Builds a full message from a body captured without its header (the conformance files), for
/// tests and tools: version 1, the given type and ID.
pub fn with_header(ty: u16, id: u32, body: &[u8]) -> Vec<u8> {
    let mut w = Vec::with_capacity(HEADER_LEN + body.len());
    w.put_u16((u16::from(LLRP_VERSION) << 10) | (ty & 0x03ff));
    w.put_u32((HEADER_LEN + body.len()) as u32);
    w.put_u32(id);
    w.put_slice(body);
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::access::strategies as access;
    use crate::params::capabilities::strategies as caps;
    use crate::params::config::strategies as config;
    use crate::params::report::strategies as report;
    use crate::params::rospec::strategies as rospec;
    use proptest::prelude::*;

    fn status() -> impl Strategy<Value = LlrpStatus> {
        (any::<u16>(), "[ -~]{0,24}").prop_map(|(c, d)| LlrpStatus::error(c, d))
    }

    fn customs() -> impl Strategy<Value = Vec<CustomParam>> {
        proptest::collection::vec(report::custom(), 0..3)
    }

    fn raws(ty: u16) -> impl Strategy<Value = Vec<RawParam>> {
        proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..8), 0..3).prop_map(
            move |v| {
                v.into_iter()
                    .map(|body| {
                        let mut bytes = Vec::new();
                        crate::wire::put_tlv(&mut bytes, ty, |w| w.extend_from_slice(&body));
                        RawParam { ty, bytes }
                    })
                    .collect()
            },
        )
    }

    /// Every message body this codec knows.
    fn body() -> impl Strategy<Value = MessageBody> {
        use MessageBody as B;
        let id = any::<u32>();
        prop_oneof![
            (any::<u8>(), customs()).prop_map(|(requested_data, custom)| {
                B::GetReaderCapabilities {
                    requested_data,
                    custom,
                }
            }),
            (status(), caps::reader_capabilities()).prop_map(|(status, capabilities)| {
                B::GetReaderCapabilitiesResponse {
                    status,
                    capabilities,
                }
            }),
            (
                any::<u16>(),
                any::<u8>(),
                any::<u16>(),
                any::<u16>(),
                customs()
            )
                .prop_map(
                    |(antenna_id, requested_data, gpi_port, gpo_port, custom)| B::GetReaderConfig {
                        antenna_id,
                        requested_data,
                        gpi_port,
                        gpo_port,
                        custom
                    }
                ),
            (status(), config::reader_config())
                .prop_map(|(status, config)| B::GetReaderConfigResponse { status, config }),
            // SET_READER_CONFIG carries neither Identification nor LLRPConfigurationStateValue.
            (any::<bool>(), config::reader_config()).prop_map(
                |(reset_to_factory_default, mut config)| {
                    config.identification = None;
                    config.llrp_configuration_state_value = None;
                    B::SetReaderConfig {
                        reset_to_factory_default,
                        config,
                    }
                }
            ),
            status().prop_map(B::SetReaderConfigResponse),
            Just(B::CloseConnection),
            status().prop_map(B::CloseConnectionResponse),
            rospec::ro_spec().prop_map(B::AddRoSpec),
            status().prop_map(B::AddRoSpecResponse),
            id.prop_map(|rospec_id| B::DeleteRoSpec { rospec_id }),
            status().prop_map(B::DeleteRoSpecResponse),
            id.prop_map(|rospec_id| B::StartRoSpec { rospec_id }),
            status().prop_map(B::StartRoSpecResponse),
            id.prop_map(|rospec_id| B::StopRoSpec { rospec_id }),
            status().prop_map(B::StopRoSpecResponse),
            id.prop_map(|rospec_id| B::EnableRoSpec { rospec_id }),
            status().prop_map(B::EnableRoSpecResponse),
            id.prop_map(|rospec_id| B::DisableRoSpec { rospec_id }),
            status().prop_map(B::DisableRoSpecResponse),
            Just(B::GetRoSpecs),
            (status(), proptest::collection::vec(rospec::ro_spec(), 0..2))
                .prop_map(|(status, rospecs)| B::GetRoSpecsResponse { status, rospecs }),
            access::access_spec().prop_map(B::AddAccessSpec),
            status().prop_map(B::AddAccessSpecResponse),
            id.prop_map(|access_spec_id| B::DeleteAccessSpec { access_spec_id }),
            status().prop_map(B::DeleteAccessSpecResponse),
            id.prop_map(|access_spec_id| B::EnableAccessSpec { access_spec_id }),
            status().prop_map(B::EnableAccessSpecResponse),
            id.prop_map(|access_spec_id| B::DisableAccessSpec { access_spec_id }),
            status().prop_map(B::DisableAccessSpecResponse),
            Just(B::GetAccessSpecs),
            (
                status(),
                proptest::collection::vec(access::access_spec(), 0..3)
            )
                .prop_map(|(status, access_specs)| B::GetAccessSpecsResponse {
                    status,
                    access_specs
                }),
            Just(B::GetReport),
            (
                proptest::collection::vec(report::tag_report_data(), 0..4),
                raws(242),
                customs()
            )
                .prop_map(|(tag_reports, rf_survey_reports, custom)| {
                    B::RoAccessReport {
                        tag_reports,
                        rf_survey_reports,
                        custom,
                    }
                }),
            Just(B::Keepalive),
            Just(B::KeepaliveAck),
            report::reader_event_notification_data().prop_map(B::ReaderEventNotification),
            Just(B::EnableEventsAndReports),
            status().prop_map(B::ErrorMessage),
            Just(B::ImpinjEnableExtensions),
            status().prop_map(B::ImpinjEnableExtensionsResponse),
            (
                0u32..25882,
                any::<u8>(),
                proptest::collection::vec(any::<u8>(), 0..16)
            )
                .prop_map(|(vendor, subtype, data)| B::CustomMessage {
                    vendor,
                    subtype,
                    data
                }),
            (
                prop_oneof![5u16..=10, 45u16..=49, 55u16..=59, 65u16..=71, 101u16..=1022],
                proptest::collection::vec(any::<u8>(), 0..16)
            )
                .prop_map(|(msg_type, data)| B::Unknown { msg_type, data }),
        ]
    }

    proptest! {
        #[test]
        fn every_message_round_trips(id in any::<u32>(), body in body()) {
            let m = Message::new(id, body);
            let bytes = m.encode();
            let back = Message::decode(&bytes).unwrap();
            prop_assert_eq!(&back, &m);
            // Re-encoding a decoded message yields the same bytes.
            prop_assert_eq!(back.encode(), bytes);
        }

        #[test]
        fn truncated_messages_are_errors_not_panics(id in any::<u32>(), body in body(), cut in any::<proptest::sample::Index>()) {
            let bytes = Message::new(id, body).encode();
            let n = cut.index(bytes.len());
            prop_assert!(Message::decode(&bytes[..n]).is_err());
            // With the length field patched to the cut, the header no longer gives the cut
            // away: the body decoder itself meets the truncation. It may succeed (a cut between
            // optional parameters is a valid shorter message) but must never panic.
            if n >= HEADER_LEN {
                let mut cut_bytes = bytes[..n].to_vec();
                cut_bytes[2..6].copy_from_slice(&(n as u32).to_be_bytes());
                let _ = Message::decode(&cut_bytes);
            }
        }
    }

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    /// The AccessSpec messages as sllurp 3.0.5 serializes them (`LLRPMessage(msgdict=...)
    /// .msgbytes`; the ADD_ACCESSSPEC is what its `startAccess` builds for a C1G2Read, the
    /// DELETE_ACCESSSPEC of ID 0 is what it sends on connecting and disconnecting) decode to
    /// the bodies they mean and re-encode to the same bytes.
    #[test]
    fn sllurps_access_spec_messages_round_trip() {
        use MessageBody as B;
        let add = hex(
            "0428000000480000000700cf003e00000001000001000000000000d0000701000100d100220152000f\
             0153000b200000000000000155000f000100000000800000000200ef000501",
        );
        let cases = [
            (add, msg_type::ADD_ACCESSSPEC, 7),
            (
                hex("04290000000e0000000800000000"),
                msg_type::DELETE_ACCESSSPEC,
                8,
            ),
            (
                hex("042a0000000e0000000800000001"),
                msg_type::ENABLE_ACCESSSPEC,
                8,
            ),
            (
                hex("042b0000000e0000000800000001"),
                msg_type::DISABLE_ACCESSSPEC,
                8,
            ),
        ];
        for (bytes, ty, id) in cases {
            let m = Message::decode(&bytes).unwrap();
            assert_eq!((m.body.msg_type(), m.id), (ty, id), "{}", type_name(ty));
            assert!(m.extra.is_empty());
            assert_eq!(m.encode(), bytes, "{}", type_name(ty));
            match m.body {
                B::AddAccessSpec(s) => {
                    assert_eq!((s.access_spec_id, s.current_state), (1, false));
                    assert_eq!(s.params.len(), 3);
                }
                B::DeleteAccessSpec { access_spec_id } => assert_eq!(access_spec_id, 0),
                B::EnableAccessSpec { access_spec_id }
                | B::DisableAccessSpec { access_spec_id } => {
                    assert_eq!(access_spec_id, 1)
                }
                other => panic!("decoded as {other:?}"),
            }
        }
        // GET_ACCESSSPECS (which sllurp cannot encode) and the responses, built here.
        let status_only = |ty: u16| {
            let mut body = Vec::new();
            LlrpStatus::success().encode(&mut body);
            with_header(ty, 9, &body)
        };
        for ty in [
            msg_type::ADD_ACCESSSPEC_RESPONSE,
            msg_type::DELETE_ACCESSSPEC_RESPONSE,
            msg_type::ENABLE_ACCESSSPEC_RESPONSE,
            msg_type::DISABLE_ACCESSSPEC_RESPONSE,
            msg_type::GET_ACCESSSPECS_RESPONSE,
        ] {
            let bytes = status_only(ty);
            let m = Message::decode(&bytes).unwrap();
            assert_eq!(m.body.msg_type(), ty);
            assert_eq!(m.body.status(), Some(&LlrpStatus::success()));
            assert_eq!(m.encode(), bytes);
        }
        let get = with_header(msg_type::GET_ACCESSSPECS, 3, &[]);
        assert_eq!(Message::decode(&get).unwrap().body, B::GetAccessSpecs);
    }

    #[test]
    fn an_add_accessspec_without_its_accessspec_is_an_error() {
        let bytes = with_header(msg_type::ADD_ACCESSSPEC, 1, &[]);
        let e = Message::decode(&bytes).unwrap_err();
        assert!(
            matches!(e.kind, DecodeErrorKind::MissingParameter("AccessSpec")),
            "{e}"
        );
    }

    #[test]
    fn unknown_trailing_parameters_are_kept() {
        let mut bytes = Message::new(3, MessageBody::Keepalive).encode();
        bytes.extend_from_slice(&[0x03, 0x00, 0x00, 0x06, 0xab, 0xcd]); // TLV type 768
        bytes[5] = bytes.len() as u8;
        let m = Message::decode(&bytes).unwrap();
        assert_eq!(m.extra.len(), 1);
        assert_eq!(m.extra[0].ty, 768);
        assert_eq!(m.encode(), bytes);
    }

    #[test]
    fn length_field_disagreeing_with_the_bytes_is_an_error_at_offset_2() {
        let mut bytes = Message::new(3, MessageBody::Keepalive).encode();
        bytes[5] = 11;
        let e = Message::decode(&bytes).unwrap_err();
        assert_eq!(e.offset, 2);
        assert!(matches!(
            e.kind,
            DecodeErrorKind::BadMessageLength { length: 11, .. }
        ));
    }

    #[test]
    fn error_path_names_message_and_parameters() {
        // RO_ACCESS_REPORT with a TagReportData whose AntennaID is cut short.
        let body = [0x00, 0xf0, 0x00, 0x06, 0x81, 0x00];
        let bytes = with_header(msg_type::RO_ACCESS_REPORT, 1, &body);
        let e = Message::decode(&bytes).unwrap_err();
        assert_eq!(e.path, vec!["RO_ACCESS_REPORT", "TagReportData"]);
        assert!(matches!(
            e.kind,
            DecodeErrorKind::ParamOverrunsParent { .. }
        ));
        assert_eq!(e.offset, 14);
    }
}
