//! What a reader reports: TagReportData with its EPC (EPCData or EPC-96) and every TV field
//! (LLRP 1.0.1 section 16.2.7.3), and ReaderEventNotificationData with its event parameters
//! (16.2.7.6).

use crate::params::custom::{put_customs, CustomParam, CUSTOM_TYPE};
use crate::params::status::{Timestamp, Uptime, UtcTimestamp};
use crate::wire::{
    put_raw, put_tv_type, required, set_once, DecodeErrorKind, DecodeResult, ParamHeader, RawParam,
    Reader, TlvParam, WriteExt,
};

/// TV parameter type numbers (LLRP 1.0.1 section 16.2, LLRP 1.1 for the XPC words).
#[allow(missing_docs)]
pub mod tv {
    pub const ANTENNA_ID: u8 = 1;
    pub const FIRST_SEEN_UTC: u8 = 2;
    pub const FIRST_SEEN_UPTIME: u8 = 3;
    pub const LAST_SEEN_UTC: u8 = 4;
    pub const LAST_SEEN_UPTIME: u8 = 5;
    pub const PEAK_RSSI: u8 = 6;
    pub const CHANNEL_INDEX: u8 = 7;
    pub const TAG_SEEN_COUNT: u8 = 8;
    pub const ROSPEC_ID: u8 = 9;
    pub const INVENTORY_PARAMETER_SPEC_ID: u8 = 10;
    pub const C1G2_CRC: u8 = 11;
    pub const C1G2_PC: u8 = 12;
    pub const EPC_96: u8 = 13;
    pub const SPEC_INDEX: u8 = 14;
    pub const CLIENT_REQUEST_OP_SPEC_RESULT: u8 = 15;
    pub const ACCESS_SPEC_ID: u8 = 16;
    pub const OP_SPEC_ID: u8 = 17;
    pub const C1G2_SINGULATION_DETAILS: u8 = 18;
    pub const C1G2_XPCW1: u8 = 19;
    pub const C1G2_XPCW2: u8 = 20;
}

/// TLV type of EPCData.
pub const EPC_DATA_TYPE: u16 = 241;

/// A tag's EPC as the reader sent it.
#[derive(Debug, Clone, PartialEq, Eq, Hash, serde::Serialize)]
pub enum EpcParam {
    /// EPC-96 (TV type 13): the common 96-bit EPC (hex in serde output).
    Epc96(#[serde(serialize_with = "crate::wire::serialize_hex")] [u8; 12]),
    /// EPCData (TLV type 241): any length, in bits, padded to whole bytes.
    EpcData {
        /// EPC length in bits.
        bits: u16,
        /// The EPC, most significant bit first, padded to whole bytes (hex in serde output).
        #[serde(serialize_with = "crate::wire::serialize_hex")]
        bytes: Vec<u8>,
    },
}

impl EpcParam {
    /// The EPC bytes.
    pub fn bytes(&self) -> &[u8] {
        match self {
            EpcParam::Epc96(b) => b,
            EpcParam::EpcData { bytes, .. } => bytes,
        }
    }

    fn encode(&self, w: &mut Vec<u8>) {
        match self {
            EpcParam::Epc96(b) => {
                put_tv_type(w, tv::EPC_96);
                w.put_slice(b);
            }
            EpcParam::EpcData { bits, bytes } => {
                crate::wire::put_tlv(w, EPC_DATA_TYPE, |w| w.put_bitv(*bits, bytes));
            }
        }
    }
}

/// TagReportData (type 240): one tag's report. TV fields are `Option`s, absent when the
/// ROReportSpec did not ask for them.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct TagReportData {
    /// The tag's EPC.
    pub epc: EpcParam,
    /// ROSpecID (TV 9).
    pub rospec_id: Option<u32>,
    /// SpecIndex (TV 14).
    pub spec_index: Option<u16>,
    /// InventoryParameterSpecID (TV 10).
    pub inventory_parameter_spec_id: Option<u16>,
    /// AntennaID (TV 1).
    pub antenna_id: Option<u16>,
    /// PeakRSSI (TV 6), whole dBm.
    pub peak_rssi: Option<i8>,
    /// ChannelIndex (TV 7), 1-based into the hop table in use.
    pub channel_index: Option<u16>,
    /// FirstSeenTimestampUTC (TV 2), µs since the Unix epoch.
    pub first_seen_utc: Option<u64>,
    /// FirstSeenTimestampUptime (TV 3), µs.
    pub first_seen_uptime: Option<u64>,
    /// LastSeenTimestampUTC (TV 4), µs since the Unix epoch.
    pub last_seen_utc: Option<u64>,
    /// LastSeenTimestampUptime (TV 5), µs.
    pub last_seen_uptime: Option<u64>,
    /// TagSeenCount (TV 8).
    pub tag_seen_count: Option<u16>,
    /// C1G2-PC (TV 12).
    pub c1g2_pc: Option<u16>,
    /// C1G2-XPC-W1 (TV 19, LLRP 1.1).
    pub c1g2_xpc_w1: Option<u16>,
    /// C1G2-XPC-W2 (TV 20, LLRP 1.1).
    pub c1g2_xpc_w2: Option<u16>,
    /// C1G2-CRC (TV 11).
    pub c1g2_crc: Option<u16>,
    /// AccessSpecID (TV 16).
    pub access_spec_id: Option<u32>,
    /// OpSpec results (TLV 349..) and ClientRequestOpSpecResult, kept verbatim: this project
    /// runs no access specs.
    pub op_spec_results: Vec<RawParam>,
    /// Custom parameters: the Impinj phase, peak RSSI and Doppler among them.
    pub custom: Vec<CustomParam>,
    /// Other parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TagReportData {
    /// A report with only an EPC.
    pub fn new(epc: EpcParam) -> Self {
        Self {
            epc,
            rospec_id: None,
            spec_index: None,
            inventory_parameter_spec_id: None,
            antenna_id: None,
            peak_rssi: None,
            channel_index: None,
            first_seen_utc: None,
            first_seen_uptime: None,
            last_seen_utc: None,
            last_seen_uptime: None,
            tag_seen_count: None,
            c1g2_pc: None,
            c1g2_xpc_w1: None,
            c1g2_xpc_w2: None,
            c1g2_crc: None,
            access_spec_id: None,
            op_spec_results: Vec::new(),
            custom: Vec::new(),
            extra: Vec::new(),
        }
    }

    /// ImpinjRFPhaseAngle, raw 0..4095.
    pub fn impinj_phase(&self) -> Option<u16> {
        self.custom.iter().find_map(|c| match c {
            CustomParam::ImpinjRfPhaseAngle(v) => Some(*v),
            _ => None,
        })
    }

    /// ImpinjPeakRSSI in hundredths of a dBm.
    pub fn impinj_peak_rssi(&self) -> Option<i16> {
        self.custom.iter().find_map(|c| match c {
            CustomParam::ImpinjPeakRssi(v) => Some(*v),
            _ => None,
        })
    }

    /// ImpinjRFDopplerFrequency in 1/16 Hz.
    pub fn impinj_doppler(&self) -> Option<i16> {
        self.custom.iter().find_map(|c| match c {
            CustomParam::ImpinjRfDopplerFrequency(v) => Some(*v),
            _ => None,
        })
    }
}

fn tv_u16(r: &mut Reader<'_>) -> DecodeResult<u16> {
    r.tv()?.u16()
}
fn tv_u32(r: &mut Reader<'_>) -> DecodeResult<u32> {
    r.tv()?.u32()
}
fn tv_u64(r: &mut Reader<'_>) -> DecodeResult<u64> {
    r.tv()?.u64()
}

fn put_tv_u16(w: &mut Vec<u8>, ty: u8, v: Option<u16>) {
    if let Some(v) = v {
        put_tv_type(w, ty);
        w.put_u16(v);
    }
}
fn put_tv_u32(w: &mut Vec<u8>, ty: u8, v: Option<u32>) {
    if let Some(v) = v {
        put_tv_type(w, ty);
        w.put_u32(v);
    }
}
fn put_tv_u64(w: &mut Vec<u8>, ty: u8, v: Option<u64>) {
    if let Some(v) = v {
        put_tv_type(w, ty);
        w.put_u64(v);
    }
}

impl TlvParam for TagReportData {
    const TYPE: u16 = 240;
    const NAME: &'static str = "TagReportData";

    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let at = r.offset();
        let mut epc = None;
        let mut t = Self::new(EpcParam::Epc96([0; 12]));
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h {
                ParamHeader::Tv { ty, .. } => match ty {
                    tv::EPC_96 => {
                        set_once(&mut epc, EpcParam::Epc96(r.tv()?.array()?), "EPC-96", at)?
                    }
                    tv::ROSPEC_ID => set_once(&mut t.rospec_id, tv_u32(r)?, "ROSpecID", at)?,
                    tv::SPEC_INDEX => set_once(&mut t.spec_index, tv_u16(r)?, "SpecIndex", at)?,
                    tv::INVENTORY_PARAMETER_SPEC_ID => set_once(
                        &mut t.inventory_parameter_spec_id,
                        tv_u16(r)?,
                        "InventoryParameterSpecID",
                        at,
                    )?,
                    tv::ANTENNA_ID => set_once(&mut t.antenna_id, tv_u16(r)?, "AntennaID", at)?,
                    tv::PEAK_RSSI => set_once(&mut t.peak_rssi, r.tv()?.i8()?, "PeakRSSI", at)?,
                    tv::CHANNEL_INDEX => {
                        set_once(&mut t.channel_index, tv_u16(r)?, "ChannelIndex", at)?
                    }
                    tv::FIRST_SEEN_UTC => set_once(
                        &mut t.first_seen_utc,
                        tv_u64(r)?,
                        "FirstSeenTimestampUTC",
                        at,
                    )?,
                    tv::FIRST_SEEN_UPTIME => set_once(
                        &mut t.first_seen_uptime,
                        tv_u64(r)?,
                        "FirstSeenTimestampUptime",
                        at,
                    )?,
                    tv::LAST_SEEN_UTC => {
                        set_once(&mut t.last_seen_utc, tv_u64(r)?, "LastSeenTimestampUTC", at)?
                    }
                    tv::LAST_SEEN_UPTIME => set_once(
                        &mut t.last_seen_uptime,
                        tv_u64(r)?,
                        "LastSeenTimestampUptime",
                        at,
                    )?,
                    tv::TAG_SEEN_COUNT => {
                        set_once(&mut t.tag_seen_count, tv_u16(r)?, "TagSeenCount", at)?
                    }
                    tv::C1G2_PC => set_once(&mut t.c1g2_pc, tv_u16(r)?, "C1G2-PC", at)?,
                    tv::C1G2_XPCW1 => set_once(&mut t.c1g2_xpc_w1, tv_u16(r)?, "C1G2-XPC-W1", at)?,
                    tv::C1G2_XPCW2 => set_once(&mut t.c1g2_xpc_w2, tv_u16(r)?, "C1G2-XPC-W2", at)?,
                    tv::C1G2_CRC => set_once(&mut t.c1g2_crc, tv_u16(r)?, "C1G2-CRC", at)?,
                    tv::ACCESS_SPEC_ID => {
                        set_once(&mut t.access_spec_id, tv_u32(r)?, "AccessSpecID", at)?
                    }
                    tv::CLIENT_REQUEST_OP_SPEC_RESULT => t.op_spec_results.push(r.raw_param()?),
                    _ => t.extra.push(r.raw_param()?),
                },
                ParamHeader::Tlv { ty, .. } => match ty {
                    EPC_DATA_TYPE => {
                        let (_, mut body) = r.enter()?;
                        let (bits, bytes) = body.bitv().map_err(|e| e.within("EPCData"))?;
                        body.finish().map_err(|e| e.within("EPCData"))?;
                        set_once(&mut epc, EpcParam::EpcData { bits, bytes }, "EPCData", at)?
                    }
                    CUSTOM_TYPE => t.custom.push(r.custom()?),
                    349..=360 => t.op_spec_results.push(r.raw_param()?),
                    _ => t.extra.push(r.raw_param()?),
                },
            }
        }
        t.epc = required(epc, "EPCData or EPC-96", at)?;
        Ok(t)
    }

    fn encode_body(&self, w: &mut Vec<u8>) {
        self.epc.encode(w);
        put_tv_u32(w, tv::ROSPEC_ID, self.rospec_id);
        put_tv_u16(w, tv::SPEC_INDEX, self.spec_index);
        put_tv_u16(
            w,
            tv::INVENTORY_PARAMETER_SPEC_ID,
            self.inventory_parameter_spec_id,
        );
        put_tv_u16(w, tv::ANTENNA_ID, self.antenna_id);
        if let Some(v) = self.peak_rssi {
            put_tv_type(w, tv::PEAK_RSSI);
            w.put_i8(v);
        }
        put_tv_u16(w, tv::CHANNEL_INDEX, self.channel_index);
        put_tv_u64(w, tv::FIRST_SEEN_UTC, self.first_seen_utc);
        put_tv_u64(w, tv::FIRST_SEEN_UPTIME, self.first_seen_uptime);
        put_tv_u64(w, tv::LAST_SEEN_UTC, self.last_seen_utc);
        put_tv_u64(w, tv::LAST_SEEN_UPTIME, self.last_seen_uptime);
        put_tv_u16(w, tv::TAG_SEEN_COUNT, self.tag_seen_count);
        put_tv_u16(w, tv::C1G2_PC, self.c1g2_pc);
        put_tv_u16(w, tv::C1G2_XPCW1, self.c1g2_xpc_w1);
        put_tv_u16(w, tv::C1G2_XPCW2, self.c1g2_xpc_w2);
        put_tv_u16(w, tv::C1G2_CRC, self.c1g2_crc);
        put_tv_u32(w, tv::ACCESS_SPEC_ID, self.access_spec_id);
        put_raw(w, &self.op_spec_results);
        put_customs(w, &self.custom);
        put_raw(w, &self.extra);
    }
}

/// HoppingEvent (type 247): the reader hopped.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct HoppingEvent {
    /// Hop table in use.
    pub hop_table_id: u16,
    /// 1-based index of the next channel.
    pub next_channel_index: u16,
}

impl TlvParam for HoppingEvent {
    const TYPE: u16 = 247;
    const NAME: &'static str = "HoppingEvent";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            hop_table_id: r.u16()?,
            next_channel_index: r.u16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.hop_table_id);
        w.put_u16(self.next_channel_index);
    }
}

/// GPIEvent (type 248): a general-purpose input changed.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct GpiEvent {
    /// Port number.
    pub port: u16,
    /// New state (high = true).
    pub state: bool,
}

impl TlvParam for GpiEvent {
    const TYPE: u16 = 248;
    const NAME: &'static str = "GPIEvent";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            port: r.u16()?,
            state: r.u8()? & 0x80 != 0,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.port);
        w.put_u8(if self.state { 0x80 } else { 0 });
    }
}

/// ROSpecEvent (type 249): an ROSpec started (0), ended (1) or was preempted (2).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RoSpecEvent {
    /// 0 start of ROSpec, 1 end of ROSpec, 2 preemption.
    pub event_type: u8,
    /// The ROSpec.
    pub rospec_id: u32,
    /// The preempting ROSpec (preemption only).
    pub preempting_rospec_id: u32,
}

impl TlvParam for RoSpecEvent {
    const TYPE: u16 = 249;
    const NAME: &'static str = "ROSpecEvent";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            event_type: r.u8()?,
            rospec_id: r.u32()?,
            preempting_rospec_id: r.u32()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.event_type);
        w.put_u32(self.rospec_id);
        w.put_u32(self.preempting_rospec_id);
    }
}

/// ReportBufferLevelWarningEvent (type 250).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct ReportBufferLevelWarningEvent {
    /// How full the report buffer is, in percent.
    pub percentage_full: u8,
}

impl TlvParam for ReportBufferLevelWarningEvent {
    const TYPE: u16 = 250;
    const NAME: &'static str = "ReportBufferLevelWarningEvent";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            percentage_full: r.u8()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.percentage_full);
    }
}

/// ReaderExceptionEvent (type 252): the reader reports a failure in words.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct ReaderExceptionEvent {
    /// The reader's description.
    pub message: String,
    /// Context as TV parameters (ROSpecID, SpecIndex, ...) and Custom ones, kept verbatim.
    pub context: Vec<RawParam>,
}

impl TlvParam for ReaderExceptionEvent {
    const TYPE: u16 = 252;
    const NAME: &'static str = "ReaderExceptionEvent";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let message = r.utf8v()?;
        let mut context = Vec::new();
        while r.peek_param()?.is_some() {
            context.push(r.raw_param()?);
        }
        Ok(Self { message, context })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_utf8v(&self.message);
        put_raw(w, &self.context);
    }
}

/// RFSurveyEvent (type 253).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RfSurveyEvent {
    /// 0 start, 1 end.
    pub event_type: u8,
    /// The ROSpec.
    pub rospec_id: u32,
    /// The spec's index in the ROSpec.
    pub spec_index: u16,
}

impl TlvParam for RfSurveyEvent {
    const TYPE: u16 = 253;
    const NAME: &'static str = "RFSurveyEvent";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            event_type: r.u8()?,
            rospec_id: r.u32()?,
            spec_index: r.u16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.event_type);
        w.put_u32(self.rospec_id);
        w.put_u16(self.spec_index);
    }
}

/// AISpecEvent (type 254): an AISpec ended.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct AiSpecEvent {
    /// 0 end of AISpec.
    pub event_type: u8,
    /// The ROSpec.
    pub rospec_id: u32,
    /// The AISpec's index in the ROSpec.
    pub spec_index: u16,
    /// Air-protocol singulation details (C1G2SingulationDetails), kept verbatim.
    pub details: Vec<RawParam>,
}

impl TlvParam for AiSpecEvent {
    const TYPE: u16 = 254;
    const NAME: &'static str = "AISpecEvent";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut e = Self {
            event_type: r.u8()?,
            rospec_id: r.u32()?,
            spec_index: r.u16()?,
            details: Vec::new(),
        };
        while r.peek_param()?.is_some() {
            e.details.push(r.raw_param()?);
        }
        Ok(e)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.event_type);
        w.put_u32(self.rospec_id);
        w.put_u16(self.spec_index);
        put_raw(w, &self.details);
    }
}

/// AntennaEvent (type 255): an antenna was disconnected (0) or connected (1).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct AntennaEvent {
    /// 0 disconnected, 1 connected.
    pub event_type: u8,
    /// The antenna.
    pub antenna_id: u16,
}

impl TlvParam for AntennaEvent {
    const TYPE: u16 = 255;
    const NAME: &'static str = "AntennaEvent";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            event_type: r.u8()?,
            antenna_id: r.u16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.event_type);
        w.put_u16(self.antenna_id);
    }
}

/// ConnectionAttemptEvent status values (LLRP 1.0.1 section 13.2.6.11).
#[allow(missing_docs)]
pub mod connection_status {
    pub const SUCCESS: u16 = 0;
    pub const FAILED_READER_INITIATED_CONNECTION_EXISTS: u16 = 1;
    pub const FAILED_CLIENT_INITIATED_CONNECTION_EXISTS: u16 = 2;
    pub const FAILED_OTHER: u16 = 3;
    pub const ANOTHER_CONNECTION_ATTEMPTED: u16 = 4;
}

/// ConnectionAttemptEvent (type 256): the outcome of the client's connection.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct ConnectionAttemptEvent {
    /// See [`connection_status`].
    pub status: u16,
}

impl TlvParam for ConnectionAttemptEvent {
    const TYPE: u16 = 256;
    const NAME: &'static str = "ConnectionAttemptEvent";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self { status: r.u16()? })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.status);
    }
}

/// An event parameter without fields (ReportBufferOverflowErrorEvent 251, ConnectionCloseEvent
/// 257).
macro_rules! empty_event {
    ($name:ident, $ty:expr, $llrp:expr) => {
        #[doc = concat!($llrp, " (type ", stringify!($ty), "): carries no fields.")]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
        pub struct $name;
        impl TlvParam for $name {
            const TYPE: u16 = $ty;
            const NAME: &'static str = $llrp;
            fn decode_body(_r: &mut Reader<'_>) -> DecodeResult<Self> {
                Ok(Self)
            }
            fn encode_body(&self, _w: &mut Vec<u8>) {}
        }
    };
}
empty_event!(
    ReportBufferOverflowErrorEvent,
    251,
    "ReportBufferOverflowErrorEvent"
);
empty_event!(ConnectionCloseEvent, 257, "ConnectionCloseEvent");

/// ReaderEventNotificationData (type 246): a timestamp and the events that happened.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ReaderEventNotificationData {
    /// When (reader clock).
    pub timestamp: Timestamp,
    #[allow(missing_docs)]
    pub hopping: Option<HoppingEvent>,
    #[allow(missing_docs)]
    pub gpi: Option<GpiEvent>,
    #[allow(missing_docs)]
    pub rospec: Option<RoSpecEvent>,
    #[allow(missing_docs)]
    pub report_buffer_level_warning: Option<ReportBufferLevelWarningEvent>,
    #[allow(missing_docs)]
    pub report_buffer_overflow_error: Option<ReportBufferOverflowErrorEvent>,
    #[allow(missing_docs)]
    pub reader_exception: Option<ReaderExceptionEvent>,
    #[allow(missing_docs)]
    pub rf_survey: Option<RfSurveyEvent>,
    #[allow(missing_docs)]
    pub aispec: Option<AiSpecEvent>,
    #[allow(missing_docs)]
    pub antenna: Option<AntennaEvent>,
    #[allow(missing_docs)]
    pub connection_attempt: Option<ConnectionAttemptEvent>,
    #[allow(missing_docs)]
    pub connection_close: Option<ConnectionCloseEvent>,
    /// Custom parameters.
    pub custom: Vec<CustomParam>,
    /// Parameters this codec does not know (e.g. LLRP 1.1's SpecLoopEvent), kept verbatim.
    pub extra: Vec<RawParam>,
}

impl ReaderEventNotificationData {
    /// A notification with only a timestamp.
    pub fn new(timestamp: Timestamp) -> Self {
        Self {
            timestamp,
            hopping: None,
            gpi: None,
            rospec: None,
            report_buffer_level_warning: None,
            report_buffer_overflow_error: None,
            reader_exception: None,
            rf_survey: None,
            aispec: None,
            antenna: None,
            connection_attempt: None,
            connection_close: None,
            custom: Vec::new(),
            extra: Vec::new(),
        }
    }
}

impl TlvParam for ReaderEventNotificationData {
    const TYPE: u16 = 246;
    const NAME: &'static str = "ReaderEventNotificationData";

    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let start = r.offset();
        let mut ts = None;
        let mut d = Self::new(Timestamp::Utc(0));
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                UtcTimestamp::TYPE => set_once(
                    &mut ts,
                    Timestamp::Utc(r.param::<UtcTimestamp>()?.0),
                    "Timestamp",
                    at,
                )?,
                Uptime::TYPE => set_once(
                    &mut ts,
                    Timestamp::Uptime(r.param::<Uptime>()?.0),
                    "Timestamp",
                    at,
                )?,
                HoppingEvent::TYPE => set_once(&mut d.hopping, r.param()?, "HoppingEvent", at)?,
                GpiEvent::TYPE => set_once(&mut d.gpi, r.param()?, "GPIEvent", at)?,
                RoSpecEvent::TYPE => set_once(&mut d.rospec, r.param()?, "ROSpecEvent", at)?,
                ReportBufferLevelWarningEvent::TYPE => set_once(
                    &mut d.report_buffer_level_warning,
                    r.param()?,
                    "ReportBufferLevelWarningEvent",
                    at,
                )?,
                ReportBufferOverflowErrorEvent::TYPE => set_once(
                    &mut d.report_buffer_overflow_error,
                    r.param()?,
                    "ReportBufferOverflowErrorEvent",
                    at,
                )?,
                ReaderExceptionEvent::TYPE => set_once(
                    &mut d.reader_exception,
                    r.param()?,
                    "ReaderExceptionEvent",
                    at,
                )?,
                RfSurveyEvent::TYPE => set_once(&mut d.rf_survey, r.param()?, "RFSurveyEvent", at)?,
                AiSpecEvent::TYPE => set_once(&mut d.aispec, r.param()?, "AISpecEvent", at)?,
                AntennaEvent::TYPE => set_once(&mut d.antenna, r.param()?, "AntennaEvent", at)?,
                ConnectionAttemptEvent::TYPE => set_once(
                    &mut d.connection_attempt,
                    r.param()?,
                    "ConnectionAttemptEvent",
                    at,
                )?,
                ConnectionCloseEvent::TYPE => set_once(
                    &mut d.connection_close,
                    r.param()?,
                    "ConnectionCloseEvent",
                    at,
                )?,
                CUSTOM_TYPE => d.custom.push(r.custom()?),
                _ => d.extra.push(r.raw_param()?),
            }
        }
        d.timestamp = ts.ok_or_else(|| {
            crate::error::DecodeError::new(DecodeErrorKind::MissingParameter("Timestamp"), start)
        })?;
        Ok(d)
    }

    fn encode_body(&self, w: &mut Vec<u8>) {
        self.timestamp.encode(w);
        fn opt<P: TlvParam>(w: &mut Vec<u8>, p: &Option<P>) {
            if let Some(p) = p {
                p.encode(w);
            }
        }
        opt(w, &self.hopping);
        opt(w, &self.gpi);
        opt(w, &self.rospec);
        opt(w, &self.report_buffer_level_warning);
        opt(w, &self.report_buffer_overflow_error);
        opt(w, &self.reader_exception);
        opt(w, &self.rf_survey);
        opt(w, &self.aispec);
        opt(w, &self.antenna);
        opt(w, &self.connection_attempt);
        opt(w, &self.connection_close);
        put_customs(w, &self.custom);
        put_raw(w, &self.extra);
    }
}

#[cfg(test)]
pub(crate) mod strategies {
    //! proptest strategies for the report parameters.
    use super::*;
    use proptest::prelude::*;

    pub fn custom() -> impl Strategy<Value = CustomParam> {
        prop_oneof![
            any::<u16>().prop_map(CustomParam::ImpinjRfPhaseAngle),
            any::<i16>().prop_map(CustomParam::ImpinjPeakRssi),
            any::<i16>().prop_map(CustomParam::ImpinjRfDopplerFrequency),
            any::<u16>().prop_map(CustomParam::ImpinjInventorySearchMode),
            (any::<bool>(), any::<bool>(), any::<bool>())
                .prop_map(|(a, b, c)| CustomParam::impinj_selector(a, b, c)),
            (
                0u32..25000,
                any::<u32>(),
                proptest::collection::vec(any::<u8>(), 0..16)
            )
                .prop_map(|(vendor, subtype, data)| CustomParam::Other {
                    vendor,
                    subtype,
                    data
                }),
        ]
    }

    pub fn epc() -> impl Strategy<Value = EpcParam> {
        prop_oneof![
            any::<[u8; 12]>().prop_map(EpcParam::Epc96),
            proptest::collection::vec(any::<u8>(), 0..62).prop_map(|bytes| EpcParam::EpcData {
                bits: (bytes.len() * 8) as u16,
                bytes
            }),
        ]
    }

    prop_compose! {
        pub fn tag_report_data()(
            epc in epc(),
            a in proptest::option::of(any::<u32>()),
            b in proptest::option::of(any::<u16>()),
            c in proptest::option::of(any::<u16>()),
            antenna in proptest::option::of(any::<u16>()),
            rssi in proptest::option::of(any::<i8>()),
            channel in proptest::option::of(any::<u16>()),
            ts in proptest::collection::vec(proptest::option::of(any::<u64>()), 4),
            seen in proptest::option::of(any::<u16>()),
            air in proptest::collection::vec(proptest::option::of(any::<u16>()), 4),
            access in proptest::option::of(any::<u32>()),
            custom in proptest::collection::vec(custom(), 0..4),
        ) -> TagReportData {
            TagReportData {
                rospec_id: a, spec_index: b, inventory_parameter_spec_id: c, antenna_id: antenna,
                peak_rssi: rssi, channel_index: channel, first_seen_utc: ts[0],
                first_seen_uptime: ts[1], last_seen_utc: ts[2], last_seen_uptime: ts[3],
                tag_seen_count: seen, c1g2_pc: air[0], c1g2_xpc_w1: air[1], c1g2_xpc_w2: air[2],
                c1g2_crc: air[3], access_spec_id: access, custom,
                ..TagReportData::new(epc)
            }
        }
    }

    prop_compose! {
        pub fn reader_event_notification_data()(
            utc in any::<bool>(), t in any::<u64>(),
            hop in proptest::option::of((any::<u16>(), any::<u16>())),
            gpi in proptest::option::of((any::<u16>(), any::<bool>())),
            ro in proptest::option::of((any::<u8>(), any::<u32>(), any::<u32>())),
            lvl in proptest::option::of(any::<u8>()),
            ovf in any::<bool>(),
            exc in proptest::option::of("[a-z ]{0,20}"),
            rfs in proptest::option::of((any::<u8>(), any::<u32>(), any::<u16>())),
            ai in proptest::option::of((any::<u8>(), any::<u32>(), any::<u16>())),
            ant in proptest::option::of((any::<u8>(), any::<u16>())),
            conn in proptest::option::of(0u16..5),
            close in any::<bool>(),
            custom in proptest::collection::vec(custom(), 0..2),
        ) -> ReaderEventNotificationData {
            let ts = if utc { Timestamp::Utc(t) } else { Timestamp::Uptime(t) };
            ReaderEventNotificationData {
                hopping: hop.map(|(hop_table_id, next_channel_index)| HoppingEvent { hop_table_id, next_channel_index }),
                gpi: gpi.map(|(port, state)| GpiEvent { port, state }),
                rospec: ro.map(|(event_type, rospec_id, preempting_rospec_id)| RoSpecEvent { event_type, rospec_id, preempting_rospec_id }),
                report_buffer_level_warning: lvl.map(|percentage_full| ReportBufferLevelWarningEvent { percentage_full }),
                report_buffer_overflow_error: ovf.then_some(ReportBufferOverflowErrorEvent),
                reader_exception: exc.map(|message| ReaderExceptionEvent { message, context: Vec::new() }),
                rf_survey: rfs.map(|(event_type, rospec_id, spec_index)| RfSurveyEvent { event_type, rospec_id, spec_index }),
                aispec: ai.map(|(event_type, rospec_id, spec_index)| AiSpecEvent { event_type, rospec_id, spec_index, details: Vec::new() }),
                antenna: ant.map(|(event_type, antenna_id)| AntennaEvent { event_type, antenna_id }),
                connection_attempt: conn.map(|status| ConnectionAttemptEvent { status }),
                connection_close: close.then_some(ConnectionCloseEvent),
                custom,
                ..ReaderEventNotificationData::new(ts)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{decode_param, encode_param};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn tag_report_data_round_trips(t in strategies::tag_report_data()) {
            let bytes = encode_param(&t);
            prop_assert_eq!(decode_param::<TagReportData>(&bytes).unwrap(), t);
        }

        #[test]
        fn reader_event_notification_data_round_trips(d in strategies::reader_event_notification_data()) {
            let bytes = encode_param(&d);
            prop_assert_eq!(decode_param::<ReaderEventNotificationData>(&bytes).unwrap(), d);
        }

        #[test]
        fn decoding_arbitrary_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = decode_param::<TagReportData>(&bytes);
            let _ = decode_param::<ReaderEventNotificationData>(&bytes);
        }
    }

    #[test]
    fn missing_epc_names_the_parameter() {
        // TagReportData holding only an AntennaID.
        let bytes = [0x00, 0xf0, 0x00, 0x07, 0x81, 0x00, 0x01];
        let e = decode_param::<TagReportData>(&bytes).unwrap_err();
        assert_eq!(
            e.kind,
            DecodeErrorKind::MissingParameter("EPCData or EPC-96")
        );
        assert_eq!(e.path, vec!["TagReportData"]);
    }

    #[test]
    fn connection_close_event_from_a_real_r420_decodes() {
        let body = include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/r420-edgex/ReaderEventNotification-000.bytes"
        ));
        let d = decode_param::<ReaderEventNotificationData>(body).unwrap();
        // Values from ReaderEventNotification-000.json.
        assert_eq!(d.timestamp, Timestamp::Utc(1_596_721_689_842_138));
        assert_eq!(d.connection_close, Some(ConnectionCloseEvent));
        assert_eq!(d.connection_attempt, None);
        assert_eq!(encode_param(&d), body.to_vec());
    }

    #[test]
    fn serde_output_spells_bytes_as_hex() {
        let epc = [
            0x30, 0x08, 0x33, 0xb2, 0xdd, 0xd9, 0x01, 0x40, 0, 0, 0, 0x01,
        ];
        let mut t = TagReportData::new(EpcParam::Epc96(epc));
        t.antenna_id = Some(2);
        t.custom.push(CustomParam::ImpinjRfPhaseAngle(1024));
        t.custom.push(CustomParam::Other {
            vendor: 1,
            subtype: 2,
            data: vec![0xde, 0xad],
        });
        t.extra.push(RawParam {
            ty: 999,
            bytes: vec![0x03, 0xe7, 0x00, 0x04],
        });
        let v = serde_json::to_value(&t).unwrap();
        assert_eq!(v["epc"]["Epc96"], "300833b2ddd9014000000001");
        assert_eq!(v["antenna_id"], 2);
        assert_eq!(v["custom"][0]["ImpinjRfPhaseAngle"], 1024);
        assert_eq!(v["custom"][1]["Other"]["data"], "dead");
        assert_eq!(v["extra"][0]["bytes"], "03e70004");
        let long = EpcParam::EpcData {
            bits: 16,
            bytes: vec![0xab, 0x01],
        };
        assert_eq!(
            serde_json::to_value(&long).unwrap()["EpcData"]["bytes"],
            "ab01"
        );
    }
}
