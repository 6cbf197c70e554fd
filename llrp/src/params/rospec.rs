//! Reader-operation parameters (LLRP 1.0.1 sections 10.2, 12.2.6, 13.2.1, 15.2.1.2, and their
//! binary encodings in 16.2.4, 16.2.6.6-8, 16.2.7.1 and 16.3.1.2): the ROSpec with its boundary
//! spec and triggers, the AISpec and RFSurveySpec, the InventoryParameterSpec with its
//! AntennaConfigurations (RFReceiver, RFTransmitter, C1G2InventoryCommand and the C1G2 filter,
//! RF-control and singulation parameters), and the ROReportSpec with its
//! TagReportContentSelector and C1G2EPCMemorySelector.
//!
//! Enumerated fields are kept as the raw integer from the wire (see the constants modules such
//! as [`rospec_start_trigger`]), so an out-of-range value decodes without loss and re-encodes
//! unchanged. Fields narrower than a byte (C1G2 session, memory bank, truncate) are masked to
//! their width when encoded. Reserved bits are written as zero and ignored when read.
//!
//! Children a parameter does not know are kept verbatim in its `extra` list and re-encoded after
//! the known ones; Custom parameters go to `custom` where the grammar has a Custom extension
//! point, and to `extra` (raw) where it has none.

use crate::params::custom::{put_customs, CustomParam, CUSTOM_TYPE};
use crate::params::status::UtcTimestamp;
use crate::wire::{
    put_raw, required, set_once, DecodeError, DecodeErrorKind, DecodeResult, Reader, TlvParam,
    WriteExt,
};

pub use crate::wire::RawParam;

/// Fails with [`DecodeErrorKind::MissingParameter`] when a 1..n list came out empty.
pub(crate) fn non_empty<T>(list: &[T], name: &'static str, offset: usize) -> DecodeResult<()> {
    if list.is_empty() {
        Err(DecodeError::new(
            DecodeErrorKind::MissingParameter(name),
            offset,
        ))
    } else {
        Ok(())
    }
}

/// A bit of a flags byte, `n` counted from the most significant bit (0).
pub(crate) fn bit8(b: u8, n: u32) -> bool {
    b & (0x80 >> n) != 0
}

/// A flags byte with the most significant bit set from `v` and the rest zero.
pub(crate) fn flag8(v: bool) -> u8 {
    if v {
        0x80
    } else {
        0
    }
}

/// ROSpec CurrentState values (section 10.2.1).
pub mod rospec_state {
    /// Disabled.
    pub const DISABLED: u8 = 0;
    /// Inactive (enabled, waiting for its start trigger).
    pub const INACTIVE: u8 = 1;
    /// Active (executing).
    pub const ACTIVE: u8 = 2;
}

/// ROSpecStartTriggerType values (section 10.2.1.1.1).
pub mod rospec_start_trigger {
    /// No start trigger: only START_ROSPEC starts the ROSpec.
    pub const NULL: u8 = 0;
    /// Starts as soon as it is enabled.
    pub const IMMEDIATE: u8 = 1;
    /// Periodic, with a [`super::PeriodicTriggerValue`].
    pub const PERIODIC: u8 = 2;
    /// On a GPI event, with a [`super::GpiTriggerValue`].
    pub const GPI: u8 = 3;
}

/// ROSpecStopTriggerType values (section 10.2.1.1.2).
pub mod rospec_stop_trigger {
    /// Stops when all AISpecs are done, when preempted, or with STOP_ROSPEC.
    pub const NULL: u8 = 0;
    /// Stops after `duration_trigger_value` milliseconds.
    pub const DURATION: u8 = 1;
    /// Stops on a GPI event or its timeout, with a [`super::GpiTriggerValue`].
    pub const GPI_WITH_TIMEOUT: u8 = 2;
}

/// AISpecStopTriggerType values (section 10.2.2.1).
pub mod aispec_stop_trigger {
    /// Stops when the ROSpec is done.
    pub const NULL: u8 = 0;
    /// Stops after `duration_trigger` milliseconds.
    pub const DURATION: u8 = 1;
    /// Stops on a GPI event or its timeout, with a [`super::GpiTriggerValue`].
    pub const GPI_WITH_TIMEOUT: u8 = 2;
    /// Stops on a tag observation, with a [`super::TagObservationTrigger`].
    pub const TAG_OBSERVATION: u8 = 3;
}

/// TagObservationTrigger TriggerType values (section 10.2.2.1.1).
pub mod tag_observation_trigger {
    /// Upon seeing N tag observations, or timeout.
    pub const UPON_N_TAGS_OR_TIMEOUT: u8 = 0;
    /// Upon seeing no more new tag observations for T ms, or timeout.
    pub const UPON_NO_NEW_TAGS_FOR_T_OR_TIMEOUT: u8 = 1;
    /// N attempts to see all tags in the field of view, or timeout.
    pub const N_ATTEMPTS_OR_TIMEOUT: u8 = 2;
}

/// RFSurveySpecStopTrigger StopTriggerType values (section 10.2.3.1).
pub mod rf_survey_stop_trigger {
    /// No stop trigger.
    pub const NULL: u8 = 0;
    /// Stops after `duration` milliseconds.
    pub const DURATION: u8 = 1;
    /// Stops after `n` iterations through the frequency range.
    pub const N_ITERATIONS: u8 = 2;
}

/// Air protocol identifiers (LLRP 1.0.1 table 3).
pub mod protocol_id {
    /// Unspecified air protocol.
    pub const UNSPECIFIED: u8 = 0;
    /// EPCglobal Class 1 Gen 2.
    pub const EPC_GLOBAL_CLASS1_GEN2: u8 = 1;
}

/// ROReportTrigger values (section 13.2.1).
///
/// Note the standard's numbering: 1 is "upon N tags or end of AISpec", 2 is "upon N tags or end
/// of ROSpec".
pub mod ro_report_trigger {
    /// No report is sent on the reader's own initiative.
    pub const NONE: u8 = 0;
    /// Upon N TagReportData parameters or end of AISpec (or end of RFSurveySpec); N = 0 is
    /// unlimited.
    pub const UPON_N_TAGS_OR_END_OF_AI_SPEC: u8 = 1;
    /// Upon N TagReportData parameters or end of ROSpec; N = 0 is unlimited.
    pub const UPON_N_TAGS_OR_END_OF_RO_SPEC: u8 = 2;
}

/// C1G2 memory banks (C1G2TagInventoryMask MB, section 15.2.1.2.1.1.1).
pub mod c1g2_memory_bank {
    /// Reserved memory (not allowed in an inventory mask).
    pub const RESERVED: u8 = 0;
    /// EPC memory.
    pub const EPC: u8 = 1;
    /// TID memory.
    pub const TID: u8 = 2;
    /// User memory.
    pub const USER: u8 = 3;
}

/// C1G2Filter T (truncate) values (section 15.2.1.2.1.1).
pub mod c1g2_truncate {
    /// The reader decides.
    pub const UNSPECIFIED: u8 = 0;
    /// Do not truncate.
    pub const DO_NOT_TRUNCATE: u8 = 1;
    /// Truncate.
    pub const TRUNCATE: u8 = 2;
}

/// C1G2TagInventoryStateAwareFilterAction Target values (section 15.2.1.2.1.1.2).
pub mod c1g2_filter_target {
    /// The SL flag.
    pub const SL: u8 = 0;
    /// Inventoried state for session S0.
    pub const S0: u8 = 1;
    /// Inventoried state for session S1.
    pub const S1: u8 = 2;
    /// Inventoried state for session S2.
    pub const S2: u8 = 3;
    /// Inventoried state for session S3.
    pub const S3: u8 = 4;
}

/// C1G2TagInventoryStateUnawareFilterAction Action values (section 15.2.1.2.1.1.3), named
/// "matching tags _ non-matching tags".
pub mod c1g2_unaware_action {
    /// Matching: select; non-matching: unselect.
    pub const SELECT_UNSELECT: u8 = 0;
    /// Matching: select; non-matching: do nothing.
    pub const SELECT_DO_NOTHING: u8 = 1;
    /// Matching: do nothing; non-matching: unselect.
    pub const DO_NOTHING_UNSELECT: u8 = 2;
    /// Matching: unselect; non-matching: do nothing.
    pub const UNSELECT_DO_NOTHING: u8 = 3;
    /// Matching: unselect; non-matching: select.
    pub const UNSELECT_SELECT: u8 = 4;
    /// Matching: do nothing; non-matching: select.
    pub const DO_NOTHING_SELECT: u8 = 5;
}

// ---------------------------------------------------------------------------------------------
// ROSpec and its boundary
// ---------------------------------------------------------------------------------------------

/// One entry of a ROSpec's list of specs, in wire order.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub enum SpecParameter {
    /// An antenna inventory spec.
    AiSpec(AiSpec),
    /// An RF survey spec.
    RfSurveySpec(RfSurveySpec),
    /// A vendor extension.
    Custom(CustomParam),
}

impl SpecParameter {
    /// Appends the parameter, header included.
    pub fn encode(&self, w: &mut Vec<u8>) {
        match self {
            SpecParameter::AiSpec(p) => p.encode(w),
            SpecParameter::RfSurveySpec(p) => p.encode(w),
            SpecParameter::Custom(p) => p.encode(w),
        }
    }
}

/// ROSpec (type 177): a reader operation, its boundary, its specs and its report spec.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RoSpec {
    /// ROSpecID; 0 is illegal in a ROSpec.
    pub ro_spec_id: u32,
    /// Priority 0..7, lower is more important.
    pub priority: u8,
    /// See [`rospec_state`].
    pub current_state: u8,
    /// When the ROSpec starts and stops.
    pub boundary_spec: RoBoundarySpec,
    /// AISpecs, RFSurveySpecs and Custom parameters in wire order (at least one).
    pub spec: Vec<SpecParameter>,
    /// How results are reported (else the reader's default ROReportSpec applies).
    pub ro_report_spec: Option<RoReportSpec>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for RoSpec {
    const TYPE: u16 = 177;
    const NAME: &'static str = "ROSpec";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let ro_spec_id = r.u32()?;
        let priority = r.u8()?;
        let current_state = r.u8()?;
        let mut boundary_spec = None;
        let mut spec = Vec::new();
        let mut ro_report_spec = None;
        let mut extra = Vec::new();
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                RoBoundarySpec::TYPE => {
                    set_once(&mut boundary_spec, r.param()?, RoBoundarySpec::NAME, at)?
                }
                AiSpec::TYPE => spec.push(SpecParameter::AiSpec(r.param()?)),
                RfSurveySpec::TYPE => spec.push(SpecParameter::RfSurveySpec(r.param()?)),
                CUSTOM_TYPE => spec.push(SpecParameter::Custom(r.custom()?)),
                RoReportSpec::TYPE => {
                    set_once(&mut ro_report_spec, r.param()?, RoReportSpec::NAME, at)?
                }
                _ => extra.push(r.raw_param()?),
            }
        }
        let end = r.offset();
        non_empty(&spec, "SpecParameter", end)?;
        Ok(Self {
            ro_spec_id,
            priority,
            current_state,
            boundary_spec: required(boundary_spec, RoBoundarySpec::NAME, end)?,
            spec,
            ro_report_spec,
            extra,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u32(self.ro_spec_id);
        w.put_u8(self.priority);
        w.put_u8(self.current_state);
        self.boundary_spec.encode(w);
        for s in &self.spec {
            s.encode(w);
        }
        if let Some(p) = &self.ro_report_spec {
            p.encode(w);
        }
        put_raw(w, &self.extra);
    }
}

/// ROBoundarySpec (type 178): the start and stop triggers of a ROSpec.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RoBoundarySpec {
    /// When the ROSpec starts.
    pub start_trigger: RoSpecStartTrigger,
    /// When the ROSpec stops.
    pub stop_trigger: RoSpecStopTrigger,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for RoBoundarySpec {
    const TYPE: u16 = 178;
    const NAME: &'static str = "ROBoundarySpec";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut start = None;
        let mut stop = None;
        let mut extra = Vec::new();
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                RoSpecStartTrigger::TYPE => {
                    set_once(&mut start, r.param()?, RoSpecStartTrigger::NAME, at)?
                }
                RoSpecStopTrigger::TYPE => {
                    set_once(&mut stop, r.param()?, RoSpecStopTrigger::NAME, at)?
                }
                _ => extra.push(r.raw_param()?),
            }
        }
        let end = r.offset();
        Ok(Self {
            start_trigger: required(start, RoSpecStartTrigger::NAME, end)?,
            stop_trigger: required(stop, RoSpecStopTrigger::NAME, end)?,
            extra,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        self.start_trigger.encode(w);
        self.stop_trigger.encode(w);
        put_raw(w, &self.extra);
    }
}

/// ROSpecStartTrigger (type 179).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RoSpecStartTrigger {
    /// See [`rospec_start_trigger`].
    pub trigger_type: u8,
    /// Present when `trigger_type` is [`rospec_start_trigger::PERIODIC`].
    pub periodic: Option<PeriodicTriggerValue>,
    /// Present when `trigger_type` is [`rospec_start_trigger::GPI`].
    pub gpi: Option<GpiTriggerValue>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for RoSpecStartTrigger {
    const TYPE: u16 = 179;
    const NAME: &'static str = "ROSpecStartTrigger";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self {
            trigger_type: r.u8()?,
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                PeriodicTriggerValue::TYPE => {
                    set_once(&mut p.periodic, r.param()?, PeriodicTriggerValue::NAME, at)?
                }
                GpiTriggerValue::TYPE => {
                    set_once(&mut p.gpi, r.param()?, GpiTriggerValue::NAME, at)?
                }
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.trigger_type);
        if let Some(p) = &self.periodic {
            p.encode(w);
        }
        if let Some(p) = &self.gpi {
            p.encode(w);
        }
        put_raw(w, &self.extra);
    }
}

/// PeriodicTriggerValue (type 180): first start at (UTC time or receipt) + offset, then every
/// period.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct PeriodicTriggerValue {
    /// Offset in milliseconds.
    pub offset: u32,
    /// Period in milliseconds; 0 is one-shot.
    pub period: u32,
    /// Optional UTC start time.
    pub utc_timestamp: Option<UtcTimestamp>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for PeriodicTriggerValue {
    const TYPE: u16 = 180;
    const NAME: &'static str = "PeriodicTriggerValue";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self {
            offset: r.u32()?,
            period: r.u32()?,
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                UtcTimestamp::TYPE => {
                    set_once(&mut p.utc_timestamp, r.param()?, UtcTimestamp::NAME, at)?
                }
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u32(self.offset);
        w.put_u32(self.period);
        if let Some(t) = &self.utc_timestamp {
            t.encode(w);
        }
        put_raw(w, &self.extra);
    }
}

/// GPITriggerValue (type 181): a GPI event as a start or stop trigger.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct GpiTriggerValue {
    /// GPI port, 1..65535.
    pub gpi_port_num: u16,
    /// The GPI value that triggers.
    pub gpi_event: bool,
    /// Timeout in milliseconds (0: none; ignored for start triggers).
    pub timeout: u32,
}

impl TlvParam for GpiTriggerValue {
    const TYPE: u16 = 181;
    const NAME: &'static str = "GPITriggerValue";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            gpi_port_num: r.u16()?,
            gpi_event: bit8(r.u8()?, 0),
            timeout: r.u32()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.gpi_port_num);
        w.put_u8(flag8(self.gpi_event));
        w.put_u32(self.timeout);
    }
}

/// ROSpecStopTrigger (type 182).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RoSpecStopTrigger {
    /// See [`rospec_stop_trigger`].
    pub trigger_type: u8,
    /// Duration in milliseconds (used when `trigger_type` is DURATION).
    pub duration_trigger_value: u32,
    /// Present when `trigger_type` is [`rospec_stop_trigger::GPI_WITH_TIMEOUT`].
    pub gpi: Option<GpiTriggerValue>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for RoSpecStopTrigger {
    const TYPE: u16 = 182;
    const NAME: &'static str = "ROSpecStopTrigger";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self {
            trigger_type: r.u8()?,
            duration_trigger_value: r.u32()?,
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                GpiTriggerValue::TYPE => {
                    set_once(&mut p.gpi, r.param()?, GpiTriggerValue::NAME, at)?
                }
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.trigger_type);
        w.put_u32(self.duration_trigger_value);
        if let Some(p) = &self.gpi {
            p.encode(w);
        }
        put_raw(w, &self.extra);
    }
}

// ---------------------------------------------------------------------------------------------
// AISpec
// ---------------------------------------------------------------------------------------------

/// AISpec (type 183): an antenna inventory operation.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct AiSpec {
    /// Antennas to use; an ID of 0 means all antennas.
    pub antenna_ids: Vec<u16>,
    /// When the AISpec stops.
    pub stop_trigger: AiSpecStopTrigger,
    /// What to inventory and how (at least one).
    pub inventory_parameter_specs: Vec<InventoryParameterSpec>,
    /// Vendor extensions.
    pub custom: Vec<CustomParam>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for AiSpec {
    const TYPE: u16 = 183;
    const NAME: &'static str = "AISpec";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let antenna_ids = r.u16v()?;
        let mut stop = None;
        let mut inventory_parameter_specs = Vec::new();
        let mut custom = Vec::new();
        let mut extra = Vec::new();
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                AiSpecStopTrigger::TYPE => {
                    set_once(&mut stop, r.param()?, AiSpecStopTrigger::NAME, at)?
                }
                InventoryParameterSpec::TYPE => inventory_parameter_specs.push(r.param()?),
                CUSTOM_TYPE => custom.push(r.custom()?),
                _ => extra.push(r.raw_param()?),
            }
        }
        let end = r.offset();
        non_empty(
            &inventory_parameter_specs,
            InventoryParameterSpec::NAME,
            end,
        )?;
        Ok(Self {
            antenna_ids,
            stop_trigger: required(stop, AiSpecStopTrigger::NAME, end)?,
            inventory_parameter_specs,
            custom,
            extra,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16v(&self.antenna_ids);
        self.stop_trigger.encode(w);
        for p in &self.inventory_parameter_specs {
            p.encode(w);
        }
        put_customs(w, &self.custom);
        put_raw(w, &self.extra);
    }
}

/// AISpecStopTrigger (type 184).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct AiSpecStopTrigger {
    /// See [`aispec_stop_trigger`].
    pub trigger_type: u8,
    /// Duration in milliseconds (used when `trigger_type` is DURATION).
    pub duration_trigger: u32,
    /// Present when `trigger_type` is [`aispec_stop_trigger::GPI_WITH_TIMEOUT`].
    pub gpi: Option<GpiTriggerValue>,
    /// Present when `trigger_type` is [`aispec_stop_trigger::TAG_OBSERVATION`].
    pub tag_observation: Option<TagObservationTrigger>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for AiSpecStopTrigger {
    const TYPE: u16 = 184;
    const NAME: &'static str = "AISpecStopTrigger";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self {
            trigger_type: r.u8()?,
            duration_trigger: r.u32()?,
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                GpiTriggerValue::TYPE => {
                    set_once(&mut p.gpi, r.param()?, GpiTriggerValue::NAME, at)?
                }
                TagObservationTrigger::TYPE => set_once(
                    &mut p.tag_observation,
                    r.param()?,
                    TagObservationTrigger::NAME,
                    at,
                )?,
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.trigger_type);
        w.put_u32(self.duration_trigger);
        if let Some(p) = &self.gpi {
            p.encode(w);
        }
        if let Some(p) = &self.tag_observation {
            p.encode(w);
        }
        put_raw(w, &self.extra);
    }
}

/// TagObservationTrigger (type 185).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct TagObservationTrigger {
    /// See [`tag_observation_trigger`].
    pub trigger_type: u8,
    /// N tags (trigger type 0).
    pub number_of_tags: u16,
    /// N attempts (trigger type 2).
    pub number_of_attempts: u16,
    /// Idle time T between tag responses in milliseconds (trigger type 1).
    pub t: u16,
    /// Timeout in milliseconds (0: none).
    pub timeout: u32,
}

impl TlvParam for TagObservationTrigger {
    const TYPE: u16 = 185;
    const NAME: &'static str = "TagObservationTrigger";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let trigger_type = r.u8()?;
        let _reserved = r.u8()?;
        Ok(Self {
            trigger_type,
            number_of_tags: r.u16()?,
            number_of_attempts: r.u16()?,
            t: r.u16()?,
            timeout: r.u32()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.trigger_type);
        w.put_u8(0);
        w.put_u16(self.number_of_tags);
        w.put_u16(self.number_of_attempts);
        w.put_u16(self.t);
        w.put_u32(self.timeout);
    }
}

/// InventoryParameterSpec (type 186): the air protocol and antenna settings of an inventory.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct InventoryParameterSpec {
    /// InventoryParameterSpecID; 0 is illegal.
    pub inventory_parameter_spec_id: u16,
    /// See [`protocol_id`].
    pub protocol_id: u8,
    /// Per-antenna settings for this inventory.
    pub antenna_configurations: Vec<AntennaConfiguration>,
    /// Vendor extensions.
    pub custom: Vec<CustomParam>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for InventoryParameterSpec {
    const TYPE: u16 = 186;
    const NAME: &'static str = "InventoryParameterSpec";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self {
            inventory_parameter_spec_id: r.u16()?,
            protocol_id: r.u8()?,
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            match h.ty() {
                AntennaConfiguration::TYPE => p.antenna_configurations.push(r.param()?),
                CUSTOM_TYPE => p.custom.push(r.custom()?),
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.inventory_parameter_spec_id);
        w.put_u8(self.protocol_id);
        for a in &self.antenna_configurations {
            a.encode(w);
        }
        put_customs(w, &self.custom);
        put_raw(w, &self.extra);
    }
}

// ---------------------------------------------------------------------------------------------
// RFSurveySpec
// ---------------------------------------------------------------------------------------------

/// RFSurveySpec (type 187): a power scan over a frequency range at one antenna.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RfSurveySpec {
    /// Antenna to survey, 1..N.
    pub antenna_id: u16,
    /// Lower bound in kHz.
    pub start_frequency: u32,
    /// Upper bound in kHz.
    pub end_frequency: u32,
    /// When the survey stops.
    pub stop_trigger: RfSurveySpecStopTrigger,
    /// Vendor extensions.
    pub custom: Vec<CustomParam>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for RfSurveySpec {
    const TYPE: u16 = 187;
    const NAME: &'static str = "RFSurveySpec";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let antenna_id = r.u16()?;
        let start_frequency = r.u32()?;
        let end_frequency = r.u32()?;
        let mut stop = None;
        let mut custom = Vec::new();
        let mut extra = Vec::new();
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                RfSurveySpecStopTrigger::TYPE => {
                    set_once(&mut stop, r.param()?, RfSurveySpecStopTrigger::NAME, at)?
                }
                CUSTOM_TYPE => custom.push(r.custom()?),
                _ => extra.push(r.raw_param()?),
            }
        }
        let end = r.offset();
        Ok(Self {
            antenna_id,
            start_frequency,
            end_frequency,
            stop_trigger: required(stop, RfSurveySpecStopTrigger::NAME, end)?,
            custom,
            extra,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.antenna_id);
        w.put_u32(self.start_frequency);
        w.put_u32(self.end_frequency);
        self.stop_trigger.encode(w);
        put_customs(w, &self.custom);
        put_raw(w, &self.extra);
    }
}

/// RFSurveySpecStopTrigger (type 188).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RfSurveySpecStopTrigger {
    /// See [`rf_survey_stop_trigger`].
    pub stop_trigger_type: u8,
    /// Maximum duration in milliseconds (trigger type 1).
    pub duration: u32,
    /// Number of iterations through the range (trigger type 2).
    pub n: u32,
}

impl TlvParam for RfSurveySpecStopTrigger {
    const TYPE: u16 = 188;
    const NAME: &'static str = "RFSurveySpecStopTrigger";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            stop_trigger_type: r.u8()?,
            duration: r.u32()?,
            n: r.u32()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.stop_trigger_type);
        w.put_u32(self.duration);
        w.put_u32(self.n);
    }
}

// ---------------------------------------------------------------------------------------------
// AntennaConfiguration
// ---------------------------------------------------------------------------------------------

/// AntennaConfiguration (type 222): receiver, transmitter and air-protocol settings of one
/// antenna (or of all antennas when `antenna_id` is 0).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct AntennaConfiguration {
    /// Antenna, or 0 for all.
    pub antenna_id: u16,
    /// Receiver sensitivity.
    pub rf_receiver: Option<RfReceiver>,
    /// Transmit power and hop table / channel.
    pub rf_transmitter: Option<RfTransmitter>,
    /// The AirProtocolInventoryCommandSettings list (0..n), i.e. the C1G2 inventory commands.
    pub c1g2_inventory_commands: Vec<C1g2InventoryCommand>,
    /// Sub-parameters this codec does not know, kept verbatim. LLRP 1.0.1 gives this parameter
    /// no Custom extension point, so a Custom parameter here is kept raw too.
    pub extra: Vec<RawParam>,
}

impl TlvParam for AntennaConfiguration {
    const TYPE: u16 = 222;
    const NAME: &'static str = "AntennaConfiguration";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self {
            antenna_id: r.u16()?,
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                RfReceiver::TYPE => set_once(&mut p.rf_receiver, r.param()?, RfReceiver::NAME, at)?,
                RfTransmitter::TYPE => {
                    set_once(&mut p.rf_transmitter, r.param()?, RfTransmitter::NAME, at)?
                }
                C1g2InventoryCommand::TYPE => p.c1g2_inventory_commands.push(r.param()?),
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.antenna_id);
        if let Some(p) = &self.rf_receiver {
            p.encode(w);
        }
        if let Some(p) = &self.rf_transmitter {
            p.encode(w);
        }
        for c in &self.c1g2_inventory_commands {
            c.encode(w);
        }
        put_raw(w, &self.extra);
    }
}

/// RFReceiver (type 223).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RfReceiver {
    /// Index into the ReceiveSensitivityTable of the capabilities.
    pub receiver_sensitivity: u16,
}

impl TlvParam for RfReceiver {
    const TYPE: u16 = 223;
    const NAME: &'static str = "RFReceiver";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            receiver_sensitivity: r.u16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.receiver_sensitivity);
    }
}

/// RFTransmitter (type 224).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RfTransmitter {
    /// Frequency hop table to use (hopping regions).
    pub hop_table_id: u16,
    /// One-based index into the FixedFrequencyTable (non-hopping regions).
    pub channel_index: u16,
    /// Index into the TransmitPowerLevelTable of the capabilities.
    pub transmit_power: u16,
}

impl TlvParam for RfTransmitter {
    const TYPE: u16 = 224;
    const NAME: &'static str = "RFTransmitter";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            hop_table_id: r.u16()?,
            channel_index: r.u16()?,
            transmit_power: r.u16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.hop_table_id);
        w.put_u16(self.channel_index);
        w.put_u16(self.transmit_power);
    }
}

// ---------------------------------------------------------------------------------------------
// C1G2 inventory command
// ---------------------------------------------------------------------------------------------

/// C1G2InventoryCommand (type 330): Gen2 filters, RF mode and singulation for an inventory.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct C1g2InventoryCommand {
    /// Whether the client manages tag states (the state-aware actions apply).
    pub tag_inventory_state_aware: bool,
    /// Select filters, in the order the reader issues them.
    pub filters: Vec<C1g2Filter>,
    /// RF mode and Tari.
    pub rf_control: Option<C1g2RfControl>,
    /// Session, population and transit time.
    pub singulation_control: Option<C1g2SingulationControl>,
    /// Vendor extensions (e.g. ImpinjInventorySearchMode).
    pub custom: Vec<CustomParam>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for C1g2InventoryCommand {
    const TYPE: u16 = 330;
    const NAME: &'static str = "C1G2InventoryCommand";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self {
            tag_inventory_state_aware: bit8(r.u8()?, 0),
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                C1g2Filter::TYPE => p.filters.push(r.param()?),
                C1g2RfControl::TYPE => {
                    set_once(&mut p.rf_control, r.param()?, C1g2RfControl::NAME, at)?
                }
                C1g2SingulationControl::TYPE => set_once(
                    &mut p.singulation_control,
                    r.param()?,
                    C1g2SingulationControl::NAME,
                    at,
                )?,
                CUSTOM_TYPE => p.custom.push(r.custom()?),
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(flag8(self.tag_inventory_state_aware));
        for f in &self.filters {
            f.encode(w);
        }
        if let Some(p) = &self.rf_control {
            p.encode(w);
        }
        if let Some(p) = &self.singulation_control {
            p.encode(w);
        }
        put_customs(w, &self.custom);
        put_raw(w, &self.extra);
    }
}

/// C1G2Filter (type 331): one Gen2 Select.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct C1g2Filter {
    /// Truncate action, 2 bits; see [`c1g2_truncate`].
    pub truncate: u8,
    /// The memory pattern to match.
    pub tag_inventory_mask: C1g2TagInventoryMask,
    /// Used when the command is tag-inventory-state aware.
    pub state_aware_action: Option<C1g2TagInventoryStateAwareFilterAction>,
    /// Used when the command is not tag-inventory-state aware.
    pub state_unaware_action: Option<C1g2TagInventoryStateUnawareFilterAction>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for C1g2Filter {
    const TYPE: u16 = 331;
    const NAME: &'static str = "C1G2Filter";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let truncate = r.u8()? >> 6;
        let mut mask = None;
        let mut state_aware_action = None;
        let mut state_unaware_action = None;
        let mut extra = Vec::new();
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                C1g2TagInventoryMask::TYPE => {
                    set_once(&mut mask, r.param()?, C1g2TagInventoryMask::NAME, at)?
                }
                C1g2TagInventoryStateAwareFilterAction::TYPE => set_once(
                    &mut state_aware_action,
                    r.param()?,
                    C1g2TagInventoryStateAwareFilterAction::NAME,
                    at,
                )?,
                C1g2TagInventoryStateUnawareFilterAction::TYPE => set_once(
                    &mut state_unaware_action,
                    r.param()?,
                    C1g2TagInventoryStateUnawareFilterAction::NAME,
                    at,
                )?,
                _ => extra.push(r.raw_param()?),
            }
        }
        let end = r.offset();
        Ok(Self {
            truncate,
            tag_inventory_mask: required(mask, C1g2TagInventoryMask::NAME, end)?,
            state_aware_action,
            state_unaware_action,
            extra,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8((self.truncate & 0x03) << 6);
        self.tag_inventory_mask.encode(w);
        if let Some(p) = &self.state_aware_action {
            p.encode(w);
        }
        if let Some(p) = &self.state_unaware_action {
            p.encode(w);
        }
        put_raw(w, &self.extra);
    }
}

/// C1G2TagInventoryMask (type 332): memory bank, bit pointer and mask of a Select.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct C1g2TagInventoryMask {
    /// Memory bank, 2 bits; see [`c1g2_memory_bank`].
    pub mb: u8,
    /// First (most significant) bit of the bank to compare.
    pub pointer: u16,
    /// Number of bits in the mask.
    pub mask_bit_count: u16,
    /// The mask bits, most significant first, padded to whole bytes. When encoded, it is cut or
    /// zero-padded to `mask_bit_count.div_ceil(8)` bytes. Hex in serde output.
    #[serde(serialize_with = "crate::wire::serialize_hex")]
    pub tag_mask: Vec<u8>,
}

impl TlvParam for C1g2TagInventoryMask {
    const TYPE: u16 = 332;
    const NAME: &'static str = "C1G2TagInventoryMask";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mb = r.u8()? >> 6;
        let pointer = r.u16()?;
        let (mask_bit_count, tag_mask) = r.bitv()?;
        Ok(Self {
            mb,
            pointer,
            mask_bit_count,
            tag_mask,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8((self.mb & 0x03) << 6);
        w.put_u16(self.pointer);
        let n = usize::from(self.mask_bit_count).div_ceil(8);
        let mut bytes = self.tag_mask.clone();
        bytes.resize(n, 0);
        w.put_bitv(self.mask_bit_count, &bytes);
    }
}

/// C1G2TagInventoryStateAwareFilterAction (type 333).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct C1g2TagInventoryStateAwareFilterAction {
    /// Which flag to modify; see [`c1g2_filter_target`].
    pub target: u8,
    /// Action 0..7 for matching and non-matching tags (section 15.2.1.2.1.1.2).
    pub action: u8,
}

impl TlvParam for C1g2TagInventoryStateAwareFilterAction {
    const TYPE: u16 = 333;
    const NAME: &'static str = "C1G2TagInventoryStateAwareFilterAction";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            target: r.u8()?,
            action: r.u8()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.target);
        w.put_u8(self.action);
    }
}

/// C1G2TagInventoryStateUnawareFilterAction (type 334).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct C1g2TagInventoryStateUnawareFilterAction {
    /// See [`c1g2_unaware_action`].
    pub action: u8,
}

impl TlvParam for C1g2TagInventoryStateUnawareFilterAction {
    const TYPE: u16 = 334;
    const NAME: &'static str = "C1G2TagInventoryStateUnawareFilterAction";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self { action: r.u8()? })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.action);
    }
}

/// C1G2RFControl (type 335): the RF mode and Tari.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct C1g2RfControl {
    /// The mode: on the R420 the ModeIdentifier from the UHFC1G2RFModeTable (e.g. 1000,
    /// AutoSet Dense Reader), not a position in the table.
    pub mode_index: u16,
    /// Tari in nanoseconds, 0 (reader's choice) or 6250..25000.
    pub tari: u16,
}

impl TlvParam for C1g2RfControl {
    const TYPE: u16 = 335;
    const NAME: &'static str = "C1G2RFControl";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            mode_index: r.u16()?,
            tari: r.u16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.mode_index);
        w.put_u16(self.tari);
    }
}

/// C1G2SingulationControl (type 336).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct C1g2SingulationControl {
    /// Gen2 session 0..3 (2 bits).
    pub session: u8,
    /// Estimated tag population in the field.
    pub tag_population: u16,
    /// Estimated time a tag stays in the field, in milliseconds.
    pub tag_transit_time: u32,
    /// Used when the command is tag-inventory-state aware.
    pub state_aware_action: Option<C1g2TagInventoryStateAwareSingulationAction>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for C1g2SingulationControl {
    const TYPE: u16 = 336;
    const NAME: &'static str = "C1G2SingulationControl";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self {
            session: r.u8()? >> 6,
            tag_population: r.u16()?,
            tag_transit_time: r.u32()?,
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                C1g2TagInventoryStateAwareSingulationAction::TYPE => set_once(
                    &mut p.state_aware_action,
                    r.param()?,
                    C1g2TagInventoryStateAwareSingulationAction::NAME,
                    at,
                )?,
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8((self.session & 0x03) << 6);
        w.put_u16(self.tag_population);
        w.put_u32(self.tag_transit_time);
        if let Some(p) = &self.state_aware_action {
            p.encode(w);
        }
        put_raw(w, &self.extra);
    }
}

/// C1G2TagInventoryStateAwareSingulationAction (type 337): which tags take part in a round.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct C1g2TagInventoryStateAwareSingulationAction {
    /// I: inventoried state of the target population; false = state A, true = state B.
    pub i: bool,
    /// S: SL flag of the target population; false = SL, true = ~SL.
    pub s: bool,
}

impl TlvParam for C1g2TagInventoryStateAwareSingulationAction {
    const TYPE: u16 = 337;
    const NAME: &'static str = "C1G2TagInventoryStateAwareSingulationAction";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let b = r.u8()?;
        Ok(Self {
            i: bit8(b, 0),
            s: bit8(b, 1),
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(flag8(self.i) | (flag8(self.s) >> 1));
    }
}

// ---------------------------------------------------------------------------------------------
// ROReportSpec
// ---------------------------------------------------------------------------------------------

/// ROReportSpec (type 237): when to report and what each TagReportData holds.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RoReportSpec {
    /// See [`ro_report_trigger`].
    pub ro_report_trigger: u8,
    /// N TagReportData per report (0: unlimited).
    pub n: u16,
    /// Which fields each TagReportData carries.
    pub tag_report_content_selector: TagReportContentSelector,
    /// Vendor extensions (e.g. ImpinjTagReportContentSelector).
    pub custom: Vec<CustomParam>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for RoReportSpec {
    const TYPE: u16 = 237;
    const NAME: &'static str = "ROReportSpec";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let ro_report_trigger = r.u8()?;
        let n = r.u16()?;
        let mut selector = None;
        let mut custom = Vec::new();
        let mut extra = Vec::new();
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                TagReportContentSelector::TYPE => set_once(
                    &mut selector,
                    r.param()?,
                    TagReportContentSelector::NAME,
                    at,
                )?,
                CUSTOM_TYPE => custom.push(r.custom()?),
                _ => extra.push(r.raw_param()?),
            }
        }
        let end = r.offset();
        Ok(Self {
            ro_report_trigger,
            n,
            tag_report_content_selector: required(selector, TagReportContentSelector::NAME, end)?,
            custom,
            extra,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.ro_report_trigger);
        w.put_u16(self.n);
        self.tag_report_content_selector.encode(w);
        put_customs(w, &self.custom);
        put_raw(w, &self.extra);
    }
}

/// TagReportContentSelector (type 238): the standard per-tag fields to report.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct TagReportContentSelector {
    /// Report the ROSpecID.
    pub enable_ro_spec_id: bool,
    /// Report the SpecIndex.
    pub enable_spec_index: bool,
    /// Report the InventoryParameterSpecID.
    pub enable_inventory_parameter_spec_id: bool,
    /// Report the AntennaID.
    pub enable_antenna_id: bool,
    /// Report the ChannelIndex.
    pub enable_channel_index: bool,
    /// Report the PeakRSSI.
    pub enable_peak_rssi: bool,
    /// Report the FirstSeenTimestamp.
    pub enable_first_seen_timestamp: bool,
    /// Report the LastSeenTimestamp.
    pub enable_last_seen_timestamp: bool,
    /// Report the TagSeenCount.
    pub enable_tag_seen_count: bool,
    /// Report the AccessSpecID.
    pub enable_access_spec_id: bool,
    /// The AirProtocolSpecificEPCMemorySelector list (0..n): the C1G2 ones.
    pub c1g2_epc_memory_selectors: Vec<C1g2EpcMemorySelector>,
    /// Sub-parameters this codec does not know, kept verbatim. LLRP 1.0.1 gives this parameter
    /// no Custom extension point, so a Custom parameter here is kept raw too.
    pub extra: Vec<RawParam>,
}

impl TagReportContentSelector {
    /// The ten enable flags in wire order (bit 15 downwards).
    fn flags(&self) -> [bool; 10] {
        [
            self.enable_ro_spec_id,
            self.enable_spec_index,
            self.enable_inventory_parameter_spec_id,
            self.enable_antenna_id,
            self.enable_channel_index,
            self.enable_peak_rssi,
            self.enable_first_seen_timestamp,
            self.enable_last_seen_timestamp,
            self.enable_tag_seen_count,
            self.enable_access_spec_id,
        ]
    }
}

impl TlvParam for TagReportContentSelector {
    const TYPE: u16 = 238;
    const NAME: &'static str = "TagReportContentSelector";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let b = r.u16()?;
        let on = |n: u32| b & (0x8000 >> n) != 0;
        let mut p = Self {
            enable_ro_spec_id: on(0),
            enable_spec_index: on(1),
            enable_inventory_parameter_spec_id: on(2),
            enable_antenna_id: on(3),
            enable_channel_index: on(4),
            enable_peak_rssi: on(5),
            enable_first_seen_timestamp: on(6),
            enable_last_seen_timestamp: on(7),
            enable_tag_seen_count: on(8),
            enable_access_spec_id: on(9),
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            match h.ty() {
                C1g2EpcMemorySelector::TYPE => p.c1g2_epc_memory_selectors.push(r.param()?),
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        let bits = self
            .flags()
            .iter()
            .enumerate()
            .filter(|(_, on)| **on)
            .fold(0u16, |acc, (n, _)| acc | (0x8000 >> n));
        w.put_u16(bits);
        for s in &self.c1g2_epc_memory_selectors {
            s.encode(w);
        }
        put_raw(w, &self.extra);
    }
}

/// C1G2EPCMemorySelector (type 348): whether to report the CRC and PC bits with the EPC.
///
/// LLRP 1.0.1 defines two flags; the third bit (EnableXPCBits) is LLRP 1.1 and reserved here.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct C1g2EpcMemorySelector {
    /// Report the C1G2CRC.
    pub enable_crc: bool,
    /// Report the C1G2PC bits.
    pub enable_pc_bits: bool,
}

impl TlvParam for C1g2EpcMemorySelector {
    const TYPE: u16 = 348;
    const NAME: &'static str = "C1G2EPCMemorySelector";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let b = r.u8()?;
        Ok(Self {
            enable_crc: bit8(b, 0),
            enable_pc_bits: bit8(b, 1),
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(flag8(self.enable_crc) | (flag8(self.enable_pc_bits) >> 1));
    }
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

/// proptest strategies for every parameter of this module (and a few shared helpers), for
/// reuse by other modules' tests.
#[cfg(test)]
pub(crate) mod strategies {
    use super::*;
    use crate::params::custom::{search_mode, IMPINJ_VENDOR_ID};
    use proptest::collection::vec;
    use proptest::option;
    use proptest::prelude::*;

    /// A TLV parameter of a type no decoder here knows (800..1000), with a random body.
    pub(crate) fn raw_param() -> impl Strategy<Value = RawParam> {
        (800u16..1000, vec(any::<u8>(), 0..6)).prop_map(|(ty, body)| {
            let mut bytes = Vec::new();
            crate::wire::put_tlv(&mut bytes, ty, |w| w.put_slice(&body));
            RawParam { ty, bytes }
        })
    }

    /// Zero to two unknown parameters.
    pub(crate) fn extras() -> impl Strategy<Value = Vec<RawParam>> {
        vec(raw_param(), 0..2)
    }

    /// A Custom parameter: Impinj ones this codec types, or another vendor's.
    pub(crate) fn custom_param() -> impl Strategy<Value = CustomParam> {
        prop_oneof![
            (0u16..4).prop_map(CustomParam::ImpinjInventorySearchMode),
            Just(CustomParam::ImpinjInventorySearchMode(
                search_mode::DUAL_TARGET
            )),
            (any::<bool>(), any::<bool>(), any::<bool>())
                .prop_map(|(a, b, c)| CustomParam::impinj_selector(a, b, c)),
            (0u32..IMPINJ_VENDOR_ID, any::<u32>(), vec(any::<u8>(), 0..6)).prop_map(
                |(vendor, subtype, data)| CustomParam::Other {
                    vendor,
                    subtype,
                    data
                }
            ),
        ]
    }

    /// Zero to two Custom parameters.
    pub(crate) fn customs() -> impl Strategy<Value = Vec<CustomParam>> {
        vec(custom_param(), 0..2)
    }

    pub(crate) fn utc_timestamp() -> impl Strategy<Value = UtcTimestamp> {
        any::<u64>().prop_map(UtcTimestamp)
    }

    pub(crate) fn gpi_trigger_value() -> impl Strategy<Value = GpiTriggerValue> {
        (any::<u16>(), any::<bool>(), any::<u32>()).prop_map(
            |(gpi_port_num, gpi_event, timeout)| GpiTriggerValue {
                gpi_port_num,
                gpi_event,
                timeout,
            },
        )
    }

    pub(crate) fn periodic_trigger_value() -> impl Strategy<Value = PeriodicTriggerValue> {
        (
            any::<u32>(),
            any::<u32>(),
            option::of(utc_timestamp()),
            extras(),
        )
            .prop_map(
                |(offset, period, utc_timestamp, extra)| PeriodicTriggerValue {
                    offset,
                    period,
                    utc_timestamp,
                    extra,
                },
            )
    }

    pub(crate) fn ro_spec_start_trigger() -> impl Strategy<Value = RoSpecStartTrigger> {
        (
            any::<u8>(),
            option::of(periodic_trigger_value()),
            option::of(gpi_trigger_value()),
            extras(),
        )
            .prop_map(|(trigger_type, periodic, gpi, extra)| RoSpecStartTrigger {
                trigger_type,
                periodic,
                gpi,
                extra,
            })
    }

    pub(crate) fn ro_spec_stop_trigger() -> impl Strategy<Value = RoSpecStopTrigger> {
        (
            any::<u8>(),
            any::<u32>(),
            option::of(gpi_trigger_value()),
            extras(),
        )
            .prop_map(|(trigger_type, duration_trigger_value, gpi, extra)| {
                RoSpecStopTrigger {
                    trigger_type,
                    duration_trigger_value,
                    gpi,
                    extra,
                }
            })
    }

    pub(crate) fn ro_boundary_spec() -> impl Strategy<Value = RoBoundarySpec> {
        (ro_spec_start_trigger(), ro_spec_stop_trigger(), extras()).prop_map(
            |(start_trigger, stop_trigger, extra)| RoBoundarySpec {
                start_trigger,
                stop_trigger,
                extra,
            },
        )
    }

    pub(crate) fn tag_observation_trigger() -> impl Strategy<Value = TagObservationTrigger> {
        (
            any::<u8>(),
            any::<u16>(),
            any::<u16>(),
            any::<u16>(),
            any::<u32>(),
        )
            .prop_map(
                |(trigger_type, number_of_tags, number_of_attempts, t, timeout)| {
                    TagObservationTrigger {
                        trigger_type,
                        number_of_tags,
                        number_of_attempts,
                        t,
                        timeout,
                    }
                },
            )
    }

    pub(crate) fn ai_spec_stop_trigger() -> impl Strategy<Value = AiSpecStopTrigger> {
        (
            any::<u8>(),
            any::<u32>(),
            option::of(gpi_trigger_value()),
            option::of(tag_observation_trigger()),
            extras(),
        )
            .prop_map(
                |(trigger_type, duration_trigger, gpi, tag_observation, extra)| AiSpecStopTrigger {
                    trigger_type,
                    duration_trigger,
                    gpi,
                    tag_observation,
                    extra,
                },
            )
    }

    pub(crate) fn rf_receiver() -> impl Strategy<Value = RfReceiver> {
        any::<u16>().prop_map(|receiver_sensitivity| RfReceiver {
            receiver_sensitivity,
        })
    }

    pub(crate) fn rf_transmitter() -> impl Strategy<Value = RfTransmitter> {
        (any::<u16>(), any::<u16>(), any::<u16>()).prop_map(
            |(hop_table_id, channel_index, transmit_power)| RfTransmitter {
                hop_table_id,
                channel_index,
                transmit_power,
            },
        )
    }

    pub(crate) fn c1g2_tag_inventory_mask() -> impl Strategy<Value = C1g2TagInventoryMask> {
        (0u8..4, any::<u16>(), 0u16..80)
            .prop_flat_map(|(mb, pointer, bits)| {
                let n = usize::from(bits).div_ceil(8);
                (Just(mb), Just(pointer), Just(bits), vec(any::<u8>(), n..=n))
            })
            .prop_map(
                |(mb, pointer, mask_bit_count, tag_mask)| C1g2TagInventoryMask {
                    mb,
                    pointer,
                    mask_bit_count,
                    tag_mask,
                },
            )
    }

    pub(crate) fn c1g2_state_aware_filter_action(
    ) -> impl Strategy<Value = C1g2TagInventoryStateAwareFilterAction> {
        (any::<u8>(), any::<u8>())
            .prop_map(|(target, action)| C1g2TagInventoryStateAwareFilterAction { target, action })
    }

    pub(crate) fn c1g2_state_unaware_filter_action(
    ) -> impl Strategy<Value = C1g2TagInventoryStateUnawareFilterAction> {
        any::<u8>().prop_map(|action| C1g2TagInventoryStateUnawareFilterAction { action })
    }

    pub(crate) fn c1g2_filter() -> impl Strategy<Value = C1g2Filter> {
        (
            0u8..4,
            c1g2_tag_inventory_mask(),
            option::of(c1g2_state_aware_filter_action()),
            option::of(c1g2_state_unaware_filter_action()),
            extras(),
        )
            .prop_map(
                |(
                    truncate,
                    tag_inventory_mask,
                    state_aware_action,
                    state_unaware_action,
                    extra,
                )| {
                    C1g2Filter {
                        truncate,
                        tag_inventory_mask,
                        state_aware_action,
                        state_unaware_action,
                        extra,
                    }
                },
            )
    }

    pub(crate) fn c1g2_rf_control() -> impl Strategy<Value = C1g2RfControl> {
        (any::<u16>(), any::<u16>())
            .prop_map(|(mode_index, tari)| C1g2RfControl { mode_index, tari })
    }

    pub(crate) fn c1g2_state_aware_singulation_action(
    ) -> impl Strategy<Value = C1g2TagInventoryStateAwareSingulationAction> {
        (any::<bool>(), any::<bool>())
            .prop_map(|(i, s)| C1g2TagInventoryStateAwareSingulationAction { i, s })
    }

    pub(crate) fn c1g2_singulation_control() -> impl Strategy<Value = C1g2SingulationControl> {
        (
            0u8..4,
            any::<u16>(),
            any::<u32>(),
            option::of(c1g2_state_aware_singulation_action()),
            extras(),
        )
            .prop_map(
                |(session, tag_population, tag_transit_time, state_aware_action, extra)| {
                    C1g2SingulationControl {
                        session,
                        tag_population,
                        tag_transit_time,
                        state_aware_action,
                        extra,
                    }
                },
            )
    }

    pub(crate) fn c1g2_inventory_command() -> impl Strategy<Value = C1g2InventoryCommand> {
        (
            any::<bool>(),
            vec(c1g2_filter(), 0..2),
            option::of(c1g2_rf_control()),
            option::of(c1g2_singulation_control()),
            customs(),
            extras(),
        )
            .prop_map(
                |(
                    tag_inventory_state_aware,
                    filters,
                    rf_control,
                    singulation_control,
                    custom,
                    extra,
                )| {
                    C1g2InventoryCommand {
                        tag_inventory_state_aware,
                        filters,
                        rf_control,
                        singulation_control,
                        custom,
                        extra,
                    }
                },
            )
    }

    pub(crate) fn antenna_configuration() -> impl Strategy<Value = AntennaConfiguration> {
        (
            any::<u16>(),
            option::of(rf_receiver()),
            option::of(rf_transmitter()),
            vec(c1g2_inventory_command(), 0..2),
            extras(),
        )
            .prop_map(
                |(antenna_id, rf_receiver, rf_transmitter, c1g2_inventory_commands, extra)| {
                    AntennaConfiguration {
                        antenna_id,
                        rf_receiver,
                        rf_transmitter,
                        c1g2_inventory_commands,
                        extra,
                    }
                },
            )
    }

    pub(crate) fn inventory_parameter_spec() -> impl Strategy<Value = InventoryParameterSpec> {
        (
            any::<u16>(),
            any::<u8>(),
            vec(antenna_configuration(), 0..3),
            customs(),
            extras(),
        )
            .prop_map(
                |(
                    inventory_parameter_spec_id,
                    protocol_id,
                    antenna_configurations,
                    custom,
                    extra,
                )| {
                    InventoryParameterSpec {
                        inventory_parameter_spec_id,
                        protocol_id,
                        antenna_configurations,
                        custom,
                        extra,
                    }
                },
            )
    }

    pub(crate) fn ai_spec() -> impl Strategy<Value = AiSpec> {
        (
            vec(any::<u16>(), 0..5),
            ai_spec_stop_trigger(),
            vec(inventory_parameter_spec(), 1..3),
            customs(),
            extras(),
        )
            .prop_map(
                |(antenna_ids, stop_trigger, inventory_parameter_specs, custom, extra)| AiSpec {
                    antenna_ids,
                    stop_trigger,
                    inventory_parameter_specs,
                    custom,
                    extra,
                },
            )
    }

    pub(crate) fn rf_survey_spec_stop_trigger() -> impl Strategy<Value = RfSurveySpecStopTrigger> {
        (any::<u8>(), any::<u32>(), any::<u32>()).prop_map(|(stop_trigger_type, duration, n)| {
            RfSurveySpecStopTrigger {
                stop_trigger_type,
                duration,
                n,
            }
        })
    }

    pub(crate) fn rf_survey_spec() -> impl Strategy<Value = RfSurveySpec> {
        (
            any::<u16>(),
            any::<u32>(),
            any::<u32>(),
            rf_survey_spec_stop_trigger(),
            customs(),
            extras(),
        )
            .prop_map(
                |(antenna_id, start_frequency, end_frequency, stop_trigger, custom, extra)| {
                    RfSurveySpec {
                        antenna_id,
                        start_frequency,
                        end_frequency,
                        stop_trigger,
                        custom,
                        extra,
                    }
                },
            )
    }

    pub(crate) fn spec_parameter() -> impl Strategy<Value = SpecParameter> {
        prop_oneof![
            ai_spec().prop_map(SpecParameter::AiSpec),
            rf_survey_spec().prop_map(SpecParameter::RfSurveySpec),
            custom_param().prop_map(SpecParameter::Custom),
        ]
    }

    pub(crate) fn c1g2_epc_memory_selector() -> impl Strategy<Value = C1g2EpcMemorySelector> {
        (any::<bool>(), any::<bool>()).prop_map(|(enable_crc, enable_pc_bits)| {
            C1g2EpcMemorySelector {
                enable_crc,
                enable_pc_bits,
            }
        })
    }

    pub(crate) fn tag_report_content_selector() -> impl Strategy<Value = TagReportContentSelector> {
        (
            proptest::array::uniform10(any::<bool>()),
            vec(c1g2_epc_memory_selector(), 0..2),
            extras(),
        )
            .prop_map(
                |(f, c1g2_epc_memory_selectors, extra)| TagReportContentSelector {
                    enable_ro_spec_id: f[0],
                    enable_spec_index: f[1],
                    enable_inventory_parameter_spec_id: f[2],
                    enable_antenna_id: f[3],
                    enable_channel_index: f[4],
                    enable_peak_rssi: f[5],
                    enable_first_seen_timestamp: f[6],
                    enable_last_seen_timestamp: f[7],
                    enable_tag_seen_count: f[8],
                    enable_access_spec_id: f[9],
                    c1g2_epc_memory_selectors,
                    extra,
                },
            )
    }

    pub(crate) fn ro_report_spec() -> impl Strategy<Value = RoReportSpec> {
        (
            any::<u8>(),
            any::<u16>(),
            tag_report_content_selector(),
            customs(),
            extras(),
        )
            .prop_map(
                |(ro_report_trigger, n, tag_report_content_selector, custom, extra)| RoReportSpec {
                    ro_report_trigger,
                    n,
                    tag_report_content_selector,
                    custom,
                    extra,
                },
            )
    }

    pub(crate) fn ro_spec() -> impl Strategy<Value = RoSpec> {
        (
            any::<u32>(),
            any::<u8>(),
            any::<u8>(),
            ro_boundary_spec(),
            vec(spec_parameter(), 1..3),
            option::of(ro_report_spec()),
            extras(),
        )
            .prop_map(
                |(
                    ro_spec_id,
                    priority,
                    current_state,
                    boundary_spec,
                    spec,
                    ro_report_spec,
                    extra,
                )| {
                    RoSpec {
                        ro_spec_id,
                        priority,
                        current_state,
                        boundary_spec,
                        spec,
                        ro_report_spec,
                        extra,
                    }
                },
            )
    }
}

/// Loading the conformance vectors in `llrp/tests/data/` (sources and licences in its README).
#[cfg(test)]
pub(crate) mod testdata {
    use std::path::PathBuf;

    /// Reads `llrp/tests/data/<name>`. Panics when absent, so a missing vector fails the test
    /// instead of skipping it.
    pub(crate) fn conformance(name: &str) -> Vec<u8> {
        let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data")).join(name);
        std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    }

    /// As [`conformance`], as text.
    pub(crate) fn conformance_str(name: &str) -> String {
        String::from_utf8(conformance(name)).expect("UTF-8 conformance file")
    }
}

#[cfg(test)]
mod tests {
    use super::strategies::*;
    use super::testdata::{conformance, conformance_str};
    use super::*;
    use crate::params::custom::search_mode;
    use crate::params::status::LlrpStatus;
    use crate::wire::{decode_param, encode_param};
    use proptest::prelude::*;

    /// GET_ROSPECS_RESPONSE body: LLRPStatus, then zero or more ROSpec.
    fn decode_get_rospecs_response(bytes: &[u8]) -> DecodeResult<(LlrpStatus, Vec<RoSpec>)> {
        let mut r = Reader::new(bytes, 0);
        let status = r.param::<LlrpStatus>()?;
        let mut specs = Vec::new();
        while let Some(h) = r.peek_param()? {
            if h.ty() != RoSpec::TYPE {
                return Err(r.err(DecodeErrorKind::InvalidValue {
                    field: "GET_ROSPECS_RESPONSE parameter type",
                    value: u64::from(h.ty()),
                }));
            }
            specs.push(r.param::<RoSpec>()?);
        }
        Ok((status, specs))
    }

    #[test]
    fn conformance_get_rospecs_response() {
        let bytes = conformance("r420-edgex/GetROSpecsResponse-000.bytes");
        let json: serde_json::Value =
            serde_json::from_str(&conformance_str("r420-edgex/GetROSpecsResponse-000.json"))
                .unwrap();
        let obj = json.as_object().unwrap();
        assert_eq!(obj.len(), 2, "LLRPStatus and ROSpecs only: {obj:?}");
        let (status, specs) = decode_get_rospecs_response(&bytes).unwrap();

        let js = json["LLRPStatus"].as_object().unwrap();
        assert_eq!(js.len(), 4);
        assert_eq!(
            u64::from(status.status_code),
            js["Status"].as_u64().unwrap()
        );
        assert_eq!(
            status.error_description,
            js["ErrorDescription"].as_str().unwrap()
        );
        assert!(js["FieldError"].is_null());
        assert!(status.field_error.is_none());
        assert!(js["ParameterError"].is_null());
        assert!(status.parameter_error.is_none());
        assert!(status.extra.is_empty());

        // "ROSpecs": null: the reader holds no ROSpec.
        assert!(json["ROSpecs"].is_null());
        assert!(specs.is_empty());

        let mut w = Vec::new();
        status.encode(&mut w);
        for s in &specs {
            s.encode(&mut w);
        }
        assert_eq!(w, bytes);
    }

    #[test]
    fn get_rospecs_response_prefixes_are_errors() {
        // The body is a single LLRPStatus, so every strict prefix cuts a parameter.
        let bytes = conformance("r420-edgex/GetROSpecsResponse-000.bytes");
        assert!(!bytes.is_empty());
        for n in 0..bytes.len() {
            let prefix = &bytes[..n];
            assert!(
                decode_get_rospecs_response(prefix).is_err(),
                "prefix of {n} bytes decoded"
            );
        }
    }

    /// The ROSpec a tagsight client sends to an R420.
    fn r420_ro_spec() -> RoSpec {
        let antenna = |antenna_id| AntennaConfiguration {
            antenna_id,
            rf_receiver: Some(RfReceiver {
                receiver_sensitivity: 1,
            }),
            rf_transmitter: Some(RfTransmitter {
                hop_table_id: 1,
                channel_index: 0,
                transmit_power: 81,
            }),
            c1g2_inventory_commands: vec![C1g2InventoryCommand {
                tag_inventory_state_aware: false,
                filters: vec![],
                rf_control: Some(C1g2RfControl {
                    mode_index: 1000,
                    tari: 0,
                }),
                singulation_control: Some(C1g2SingulationControl {
                    session: 2,
                    tag_population: 32,
                    tag_transit_time: 0,
                    state_aware_action: None,
                    extra: vec![],
                }),
                custom: vec![CustomParam::ImpinjInventorySearchMode(
                    search_mode::DUAL_TARGET,
                )],
                extra: vec![],
            }],
            extra: vec![],
        };
        RoSpec {
            ro_spec_id: 1,
            priority: 0,
            current_state: rospec_state::DISABLED,
            boundary_spec: RoBoundarySpec {
                start_trigger: RoSpecStartTrigger {
                    trigger_type: rospec_start_trigger::IMMEDIATE,
                    ..Default::default()
                },
                stop_trigger: RoSpecStopTrigger {
                    trigger_type: rospec_stop_trigger::NULL,
                    ..Default::default()
                },
                extra: vec![],
            },
            spec: vec![SpecParameter::AiSpec(AiSpec {
                antenna_ids: vec![1, 2],
                stop_trigger: AiSpecStopTrigger {
                    trigger_type: aispec_stop_trigger::NULL,
                    ..Default::default()
                },
                inventory_parameter_specs: vec![InventoryParameterSpec {
                    inventory_parameter_spec_id: 1,
                    protocol_id: protocol_id::EPC_GLOBAL_CLASS1_GEN2,
                    antenna_configurations: vec![antenna(1), antenna(2)],
                    custom: vec![],
                    extra: vec![],
                }],
                custom: vec![],
                extra: vec![],
            })],
            ro_report_spec: Some(RoReportSpec {
                // The standard (13.2.1) numbers "Upon N tags or end of AISpec" 1, not 2 (2 is
                // "or end of ROSpec").
                ro_report_trigger: ro_report_trigger::UPON_N_TAGS_OR_END_OF_AI_SPEC,
                n: 1,
                tag_report_content_selector: TagReportContentSelector {
                    enable_antenna_id: true,
                    enable_channel_index: true,
                    enable_peak_rssi: true,
                    enable_first_seen_timestamp: true,
                    ..Default::default()
                },
                custom: vec![CustomParam::impinj_selector(true, true, true)],
                extra: vec![],
            }),
            extra: vec![],
        }
    }

    fn be16(b: &[u8], at: usize) -> u16 {
        u16::from_be_bytes([b[at], b[at + 1]])
    }

    fn be32(b: &[u8], at: usize) -> u32 {
        u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
    }

    #[test]
    fn r420_rospec_layout_matches_the_standard() {
        let spec = r420_ro_spec();
        let b = encode_param(&spec);
        // Lengths by hand (16.2.4, 16.2.6, 16.2.7, 16.3.1): ROBoundarySpec 4 + start 5 + stop 9
        // = 18; AISpecStopTrigger 9; RFReceiver 6; RFTransmitter 10; C1G2RFControl 8;
        // C1G2SingulationControl 11; Impinj search mode 14; C1G2InventoryCommand 4+1+8+11+14
        // = 38; AntennaConfiguration 4+2+6+10+38 = 60; InventoryParameterSpec 4+2+1+2*60 = 127;
        // AISpec 4+2+2*2+9+127 = 146; TagReportContentSelector 6; Impinj selector 12+4*14 = 68;
        // ROReportSpec 4+1+2+6+68 = 81; ROSpec 4+4+1+1+18+146+81 = 255.
        assert_eq!(b.len(), 255);
        assert_eq!(be16(&b, 0), 177);
        assert_eq!(be16(&b, 2), 255);
        assert_eq!(be32(&b, 4), 1); // ROSpecID
        assert_eq!(b[8], 0); // Priority
        assert_eq!(b[9], rospec_state::DISABLED);
        assert_eq!((be16(&b, 10), be16(&b, 12)), (178, 18)); // ROBoundarySpec
        assert_eq!((be16(&b, 14), be16(&b, 16), b[18]), (179, 5, 1)); // start: Immediate
        assert_eq!((be16(&b, 19), be16(&b, 21), b[23]), (182, 9, 0)); // stop: Null
        assert_eq!(be32(&b, 24), 0); // DurationTriggerValue
        assert_eq!((be16(&b, 28), be16(&b, 30)), (183, 146)); // AISpec
        assert_eq!((be16(&b, 32), be16(&b, 34), be16(&b, 36)), (2, 1, 2)); // antennas [1, 2]
        assert_eq!((be16(&b, 38), be16(&b, 40), b[42]), (184, 9, 0)); // AISpecStopTrigger Null
        assert_eq!((be16(&b, 47), be16(&b, 49)), (186, 127)); // InventoryParameterSpec
        assert_eq!((be16(&b, 51), b[53]), (1, 1)); // ID 1, EPCGlobalClass1Gen2
        assert_eq!((be16(&b, 54), be16(&b, 56), be16(&b, 58)), (222, 60, 1)); // antenna 1
        assert_eq!((be16(&b, 60), be16(&b, 62)), (223, 6)); // RFReceiver
        assert_eq!((be16(&b, 66), be16(&b, 68)), (224, 10)); // RFTransmitter
        assert_eq!(be16(&b, 74), 81); // TransmitPower
        assert_eq!((be16(&b, 76), be16(&b, 78), b[80]), (330, 38, 0)); // C1G2InventoryCommand
        assert_eq!((be16(&b, 81), be16(&b, 83), be16(&b, 85)), (335, 8, 1000)); // ModeIndex
        assert_eq!(be16(&b, 87), 0); // Tari
        assert_eq!((be16(&b, 89), be16(&b, 91)), (336, 11)); // C1G2SingulationControl
        assert_eq!(b[93], 0b1000_0000); // session 2 in the top two bits
        assert_eq!(be16(&b, 94), 32); // TagPopulation
        assert_eq!((be16(&b, 100), be16(&b, 102)), (1023, 14)); // Custom
        assert_eq!(
            (be32(&b, 104), be32(&b, 108), be16(&b, 112)),
            (25882, 23, 2)
        );
        assert_eq!((be16(&b, 114), be16(&b, 116), be16(&b, 118)), (222, 60, 2)); // antenna 2
        assert_eq!((be16(&b, 174), be16(&b, 176)), (237, 81)); // ROReportSpec
        assert_eq!((b[178], be16(&b, 179)), (1, 1)); // trigger, N
                                                     // TagReportContentSelector, then A (bit 3), C (4), R (5), F (6) of its flags word.
        assert_eq!((be16(&b, 181), be16(&b, 183)), (238, 6));
        assert_eq!(be16(&b, 185), 0b0001_1110_0000_0000);
        assert_eq!((be16(&b, 187), be16(&b, 189)), (1023, 68)); // ImpinjTagReportContentSelector
        assert_eq!((be32(&b, 191), be32(&b, 195)), (25882, 50));

        let back = decode_param::<RoSpec>(&b).unwrap();
        assert_eq!(back, spec);
    }

    #[test]
    fn r420_rospec_prefixes_are_errors() {
        let b = encode_param(&r420_ro_spec());
        for n in 0..b.len() {
            assert!(decode_param::<RoSpec>(&b[..n]).is_err(), "prefix {n}");
        }
    }

    #[test]
    fn missing_mandatory_children_are_errors() {
        // ROSpec with a boundary spec but no SpecParameter.
        let mut spec = r420_ro_spec();
        spec.spec.clear();
        let e = decode_param::<RoSpec>(&encode_param(&spec)).unwrap_err();
        assert_eq!(e.kind, DecodeErrorKind::MissingParameter("SpecParameter"));
        assert_eq!(e.path, vec!["ROSpec"]);

        // AISpec without an InventoryParameterSpec.
        let ai = AiSpec::default();
        let e = decode_param::<AiSpec>(&encode_param(&ai)).unwrap_err();
        assert_eq!(
            e.kind,
            DecodeErrorKind::MissingParameter("InventoryParameterSpec")
        );

        // ROBoundarySpec with only a start trigger.
        let mut w = Vec::new();
        crate::wire::put_tlv(&mut w, RoBoundarySpec::TYPE, |w| {
            RoSpecStartTrigger::default().encode(w)
        });
        let e = decode_param::<RoBoundarySpec>(&w).unwrap_err();
        assert_eq!(
            e.kind,
            DecodeErrorKind::MissingParameter("ROSpecStopTrigger")
        );
    }

    #[test]
    fn duplicate_singleton_child_is_an_error() {
        let mut w = Vec::new();
        crate::wire::put_tlv(&mut w, AntennaConfiguration::TYPE, |w| {
            w.put_u16(1);
            RfReceiver::default().encode(w);
            RfReceiver::default().encode(w);
        });
        let e = decode_param::<AntennaConfiguration>(&w).unwrap_err();
        assert_eq!(e.kind, DecodeErrorKind::DuplicateParameter("RFReceiver"));
        assert_eq!(e.offset, 12);
    }

    #[test]
    fn out_of_range_enumerations_survive() {
        let mut spec = r420_ro_spec();
        spec.current_state = 200;
        spec.boundary_spec.start_trigger.trigger_type = 99;
        let back = decode_param::<RoSpec>(&encode_param(&spec)).unwrap();
        assert_eq!(back, spec);
    }

    #[test]
    fn unknown_children_are_kept_in_order_after_known_ones() {
        let mut w = Vec::new();
        crate::wire::put_tlv(&mut w, 1000, |w| w.put_u16(7));
        let raw = RawParam { ty: 1000, bytes: w };
        let mut spec = r420_ro_spec();
        spec.extra.push(raw.clone());
        let back = decode_param::<RoSpec>(&encode_param(&spec)).unwrap();
        assert_eq!(back.extra, vec![raw]);
    }

    fn round_trip<P: TlvParam + PartialEq + std::fmt::Debug>(p: &P) {
        let bytes = encode_param(p);
        let back = decode_param::<P>(&bytes);
        assert_eq!(back.as_ref(), Ok(p), "bytes {bytes:02x?}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn rt_ro_spec(p in ro_spec()) { round_trip(&p) }
        #[test]
        fn rt_ro_boundary_spec(p in ro_boundary_spec()) { round_trip(&p) }
        #[test]
        fn rt_ro_spec_start_trigger(p in ro_spec_start_trigger()) { round_trip(&p) }
        #[test]
        fn rt_periodic_trigger_value(p in periodic_trigger_value()) { round_trip(&p) }
        #[test]
        fn rt_gpi_trigger_value(p in gpi_trigger_value()) { round_trip(&p) }
        #[test]
        fn rt_ro_spec_stop_trigger(p in ro_spec_stop_trigger()) { round_trip(&p) }
        #[test]
        fn rt_ai_spec(p in ai_spec()) { round_trip(&p) }
        #[test]
        fn rt_ai_spec_stop_trigger(p in ai_spec_stop_trigger()) { round_trip(&p) }
        #[test]
        fn rt_tag_observation_trigger(p in tag_observation_trigger()) { round_trip(&p) }
        #[test]
        fn rt_inventory_parameter_spec(p in inventory_parameter_spec()) { round_trip(&p) }
        #[test]
        fn rt_rf_survey_spec(p in rf_survey_spec()) { round_trip(&p) }
        #[test]
        fn rt_rf_survey_spec_stop_trigger(p in rf_survey_spec_stop_trigger()) { round_trip(&p) }
        #[test]
        fn rt_antenna_configuration(p in antenna_configuration()) { round_trip(&p) }
        #[test]
        fn rt_rf_receiver(p in rf_receiver()) { round_trip(&p) }
        #[test]
        fn rt_rf_transmitter(p in rf_transmitter()) { round_trip(&p) }
        #[test]
        fn rt_c1g2_inventory_command(p in c1g2_inventory_command()) { round_trip(&p) }
        #[test]
        fn rt_c1g2_filter(p in c1g2_filter()) { round_trip(&p) }
        #[test]
        fn rt_c1g2_tag_inventory_mask(p in c1g2_tag_inventory_mask()) { round_trip(&p) }
        #[test]
        fn rt_c1g2_state_aware_filter_action(p in c1g2_state_aware_filter_action()) {
            round_trip(&p)
        }
        #[test]
        fn rt_c1g2_state_unaware_filter_action(p in c1g2_state_unaware_filter_action()) {
            round_trip(&p)
        }
        #[test]
        fn rt_c1g2_rf_control(p in c1g2_rf_control()) { round_trip(&p) }
        #[test]
        fn rt_c1g2_singulation_control(p in c1g2_singulation_control()) { round_trip(&p) }
        #[test]
        fn rt_c1g2_state_aware_singulation_action(p in c1g2_state_aware_singulation_action()) {
            round_trip(&p)
        }
        #[test]
        fn rt_ro_report_spec(p in ro_report_spec()) { round_trip(&p) }
        #[test]
        fn rt_tag_report_content_selector(p in tag_report_content_selector()) { round_trip(&p) }
        #[test]
        fn rt_c1g2_epc_memory_selector(p in c1g2_epc_memory_selector()) { round_trip(&p) }

        /// Arbitrary bytes never panic the ROSpec decoder.
        #[test]
        fn ro_spec_decoder_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = decode_param::<RoSpec>(&bytes);
        }

        /// Flipping any byte of a valid ROSpec never panics the decoder.
        #[test]
        fn corrupted_ro_spec_never_panics(at in 0usize..255, v in any::<u8>()) {
            let mut b = encode_param(&r420_ro_spec());
            b[at] = v;
            let _ = decode_param::<RoSpec>(&b);
        }
    }
}
