//! The reader capabilities tree (LLRP 1.0.1 sections 9.2 and 15.2.1.1, binary encoding in
//! 16.2.3 and 16.3.1.1): what a GET_READER_CAPABILITIES_RESPONSE carries after its LLRPStatus.
//!
//! - [`GeneralDeviceCapabilities`] (137): identity, firmware, antennas, receive sensitivity
//!   table ([`ReceiveSensitivityTableEntry`], 139; [`PerAntennaReceiveSensitivityRange`], 149),
//!   GPIO ([`GpioCapabilities`], 141) and air protocols per antenna ([`PerAntennaAirProtocol`],
//!   140).
//! - [`LlrpCapabilities`] (142): optional LLRP features and the capacity limits.
//! - [`RegulatoryCapabilities`] (143) with [`UhfBandCapabilities`] (144): the transmit power
//!   table ([`TransmitPowerLevelTableEntry`], 145), [`FrequencyInformation`] (146) with its
//!   [`FrequencyHopTable`]s (147) or [`FixedFrequencyTable`] (148), and the C1G2 RF mode table
//!   ([`UhfC1G2RfModeTable`], 328, of [`UhfC1G2RfModeTableEntry`], 329).
//! - [`C1G2LlrpCapabilities`] (327): the C1G2 AirProtocolLLRPCapabilities.
//! - [`ReaderCapabilities`]: the response's parameters after the LLRPStatus.
//!
//! Bit-packed flags are `bool` fields. Reserved bits are sent as 0 (LLRP 1.0.1 section 16.2:
//! "All reserved bits SHALL be set to 0") and ignored when decoding. Children the grammar
//! marks 1 or 1-n are enforced: their absence is a [`DecodeErrorKind::MissingParameter`]
//! error. Unknown children are kept verbatim in `extra`.

use crate::params::custom::{put_customs, CustomParam, CUSTOM_TYPE};
use crate::wire::{
    put_raw, required, set_once, DecodeError, DecodeErrorKind, DecodeResult, RawParam, Reader,
    TlvParam, WriteExt,
};

/// Air protocol identifiers (LLRP 1.0.1 section 8.2, table 3), as listed in
/// [`PerAntennaAirProtocol::protocol_ids`].
pub mod air_protocol {
    /// Unspecified air protocol.
    pub const UNSPECIFIED: u8 = 0;
    /// EPCglobal Class 1 Gen 2 (ISO 18000-63).
    pub const EPCGLOBAL_CLASS1_GEN2: u8 = 1;
}

/// [`RegulatoryCapabilities::communications_standard`] values (LLRP 1.0.1 section 9.2.4).
pub mod communications_standard {
    /// Unspecified.
    pub const UNSPECIFIED: u16 = 0;
    /// US FCC Part 15.
    pub const US_FCC_PART_15: u16 = 1;
    /// ETSI 302-208.
    pub const ETSI_302_208: u16 = 2;
    /// ETSI 300-220.
    pub const ETSI_300_220: u16 = 3;
    /// Australia LIPD 1 W.
    pub const AUSTRALIA_LIPD_1W: u16 = 4;
    /// Australia LIPD 4 W.
    pub const AUSTRALIA_LIPD_4W: u16 = 5;
    /// Japan ARIB STD T89.
    pub const JAPAN_ARIB_STD_T89: u16 = 6;
    /// Hong Kong OFTA 1049.
    pub const HONG_KONG_OFTA_1049: u16 = 7;
    /// Taiwan DGT LP0002.
    pub const TAIWAN_DGT_LP0002: u16 = 8;
    /// Korea MIC Article 5-2.
    pub const KOREA_MIC_ARTICLE_5_2: u16 = 9;
}

/// [`UhfC1G2RfModeTableEntry::m_value`] values: the tag's backscatter encoding.
pub mod m_value {
    /// FM0 baseband.
    pub const FM0: u8 = 0;
    /// Miller, M = 2.
    pub const MILLER_2: u8 = 1;
    /// Miller, M = 4.
    pub const MILLER_4: u8 = 2;
    /// Miller, M = 8.
    pub const MILLER_8: u8 = 3;
}

/// [`UhfC1G2RfModeTableEntry::forward_link_modulation`] values.
pub mod forward_link_modulation {
    /// Phase-reversal ASK.
    pub const PR_ASK: u8 = 0;
    /// Single-sideband ASK.
    pub const SSB_ASK: u8 = 1;
    /// Double-sideband ASK.
    pub const DSB_ASK: u8 = 2;
}

/// [`UhfC1G2RfModeTableEntry::spectral_mask_indicator`] values.
pub mod spectral_mask {
    /// Unknown.
    pub const UNKNOWN: u8 = 0;
    /// Meets the C1G2 single-interrogator mode mask.
    pub const SINGLE_INTERROGATOR: u8 = 1;
    /// Meets the C1G2 multi-interrogator mode mask.
    pub const MULTI_INTERROGATOR: u8 = 2;
    /// Meets the C1G2 dense-interrogator mode mask.
    pub const DENSE_INTERROGATOR: u8 = 3;
}

/// Fails with `MissingParameter(name)` at `offset` when a 1-n list came out empty.
fn one_or_more<T>(v: Vec<T>, name: &'static str, offset: usize) -> DecodeResult<Vec<T>> {
    if v.is_empty() {
        Err(DecodeError::new(
            DecodeErrorKind::MissingParameter(name),
            offset,
        ))
    } else {
        Ok(v)
    }
}

fn put_all<P: TlvParam>(w: &mut Vec<u8>, ps: &[P]) {
    for p in ps {
        p.encode(w);
    }
}

/// ReceiveSensitivityTableEntry (type 139): one entry of the receive sensitivity table.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct ReceiveSensitivityTableEntry {
    /// Index of the entry (what `ReceiverSensitivity` in the antenna configuration refers to).
    pub index: u16,
    /// Receive sensitivity in dB relative to the maximum sensitivity (0..=128 per the
    /// standard).
    pub receive_sensitivity_value: i16,
}

impl TlvParam for ReceiveSensitivityTableEntry {
    const TYPE: u16 = 139;
    const NAME: &'static str = "ReceiveSensitivityTableEntry";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            index: r.u16()?,
            receive_sensitivity_value: r.i16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.index);
        w.put_i16(self.receive_sensitivity_value);
    }
}

/// PerAntennaReceiveSensitivityRange (type 149): the range of receive sensitivity table
/// indices valid for one antenna.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct PerAntennaReceiveSensitivityRange {
    /// Antenna, 1..=N.
    pub antenna_id: u16,
    /// Lowest valid index into the receive sensitivity table.
    pub receive_sensitivity_index_min: u16,
    /// Highest valid index into the receive sensitivity table.
    pub receive_sensitivity_index_max: u16,
}

impl TlvParam for PerAntennaReceiveSensitivityRange {
    const TYPE: u16 = 149;
    const NAME: &'static str = "PerAntennaReceiveSensitivityRange";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            antenna_id: r.u16()?,
            receive_sensitivity_index_min: r.u16()?,
            receive_sensitivity_index_max: r.u16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.antenna_id);
        w.put_u16(self.receive_sensitivity_index_min);
        w.put_u16(self.receive_sensitivity_index_max);
    }
}

/// PerAntennaAirProtocol (type 140): the air protocols one antenna supports.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct PerAntennaAirProtocol {
    /// Antenna, 1..=N.
    pub antenna_id: u16,
    /// Protocol identifiers, see [`air_protocol`].
    pub protocol_ids: Vec<u8>,
}

impl TlvParam for PerAntennaAirProtocol {
    const TYPE: u16 = 140;
    const NAME: &'static str = "PerAntennaAirProtocol";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            antenna_id: r.u16()?,
            protocol_ids: r.u8v()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.antenna_id);
        w.put_u8v(&self.protocol_ids);
    }
}

/// GPIOCapabilities (type 141): how many general purpose inputs and outputs the reader has.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct GpioCapabilities {
    /// Number of general purpose inputs (0: none).
    pub num_gpis: u16,
    /// Number of general purpose outputs (0: none).
    pub num_gpos: u16,
}

impl TlvParam for GpioCapabilities {
    const TYPE: u16 = 141;
    const NAME: &'static str = "GPIOCapabilities";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            num_gpis: r.u16()?,
            num_gpos: r.u16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.num_gpis);
        w.put_u16(self.num_gpos);
    }
}

/// GeneralDeviceCapabilities (type 137): identity, firmware, antennas, receive sensitivity,
/// GPIO and air protocols of the reader.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct GeneralDeviceCapabilities {
    /// Maximum number of antennas supported.
    pub max_number_of_antenna_supported: u16,
    /// Whether the client may set antenna properties (else it can only query them).
    pub can_set_antenna_properties: bool,
    /// Whether the reader reports UTC timestamps (else Uptime).
    pub has_utc_clock_capability: bool,
    /// Device manufacturer: its IANA private enterprise number (25882 for Impinj).
    pub device_manufacturer_name: u32,
    /// Model number (2001002 for an Impinj Speedway R420).
    pub model_name: u32,
    /// Firmware version string.
    pub firmware_version: String,
    /// The receive sensitivity table (1-n).
    pub receive_sensitivity_table: Vec<ReceiveSensitivityTableEntry>,
    /// Per-antenna valid ranges into the receive sensitivity table (0-n).
    pub per_antenna_receive_sensitivity_ranges: Vec<PerAntennaReceiveSensitivityRange>,
    /// GPIO capabilities (mandatory).
    pub gpio_capabilities: GpioCapabilities,
    /// Air protocols per antenna (1-n, one per antenna).
    pub per_antenna_air_protocols: Vec<PerAntennaAirProtocol>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl TlvParam for GeneralDeviceCapabilities {
    const TYPE: u16 = 137;
    const NAME: &'static str = "GeneralDeviceCapabilities";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let max_number_of_antenna_supported = r.u16()?;
        let flags = r.u16()?;
        let device_manufacturer_name = r.u32()?;
        let model_name = r.u32()?;
        let firmware_version = r.utf8v()?;
        let mut sensitivity = Vec::new();
        let mut ranges = Vec::new();
        let mut gpio = None;
        let mut air = Vec::new();
        let mut extra = Vec::new();
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                ReceiveSensitivityTableEntry::TYPE => sensitivity.push(r.param()?),
                PerAntennaReceiveSensitivityRange::TYPE => ranges.push(r.param()?),
                GpioCapabilities::TYPE => set_once(&mut gpio, r.param()?, "GPIOCapabilities", at)?,
                PerAntennaAirProtocol::TYPE => air.push(r.param()?),
                _ => extra.push(r.raw_param()?),
            }
        }
        let end = r.offset();
        Ok(Self {
            max_number_of_antenna_supported,
            can_set_antenna_properties: flags & 0x8000 != 0,
            has_utc_clock_capability: flags & 0x4000 != 0,
            device_manufacturer_name,
            model_name,
            firmware_version,
            receive_sensitivity_table: one_or_more(
                sensitivity,
                ReceiveSensitivityTableEntry::NAME,
                end,
            )?,
            per_antenna_receive_sensitivity_ranges: ranges,
            gpio_capabilities: required(gpio, GpioCapabilities::NAME, end)?,
            per_antenna_air_protocols: one_or_more(air, PerAntennaAirProtocol::NAME, end)?,
            extra,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.max_number_of_antenna_supported);
        let mut flags = 0u16;
        if self.can_set_antenna_properties {
            flags |= 0x8000;
        }
        if self.has_utc_clock_capability {
            flags |= 0x4000;
        }
        w.put_u16(flags);
        w.put_u32(self.device_manufacturer_name);
        w.put_u32(self.model_name);
        w.put_utf8v(&self.firmware_version);
        put_all(w, &self.receive_sensitivity_table);
        put_all(w, &self.per_antenna_receive_sensitivity_ranges);
        self.gpio_capabilities.encode(w);
        put_all(w, &self.per_antenna_air_protocols);
        put_raw(w, &self.extra);
    }
}

/// LLRPCapabilities (type 142): optional LLRP features and the reader's capacity limits.
/// A limit of 0 means "no limit".
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct LlrpCapabilities {
    /// The reader can perform RFSurvey operations.
    pub can_do_rf_survey: bool,
    /// The reader can report buffer fill warnings in reader event notifications.
    pub can_report_buffer_fill_warning: bool,
    /// The reader supports client request OpSpecs.
    pub supports_client_request_op_spec: bool,
    /// The reader supports tag inventory state aware singulation.
    pub can_do_tag_inventory_state_aware_singulation: bool,
    /// The reader supports EventsAndReports and ENABLE_EVENTS_AND_REPORTS.
    pub supports_event_and_report_holding: bool,
    /// Highest ROSpec priority supported (≤ 1: no preemption).
    pub max_priority_level_supported: u8,
    /// How long the reader waits for a CLIENT_REQUEST_OP_RESPONSE, in ms (0: no limit).
    pub client_request_op_spec_timeout_ms: u16,
    /// Maximum number of ROSpecs.
    pub max_num_ro_specs: u32,
    /// Maximum number of specs (AISpec, RFSurveySpec) per ROSpec.
    pub max_num_specs_per_ro_spec: u32,
    /// Maximum number of InventoryParameterSpecs per AISpec.
    pub max_num_inventory_parameter_specs_per_ai_spec: u32,
    /// Maximum number of AccessSpecs.
    pub max_num_access_specs: u32,
    /// Maximum number of OpSpecs per AccessSpec.
    pub max_num_op_specs_per_access_spec: u32,
}

impl TlvParam for LlrpCapabilities {
    const TYPE: u16 = 142;
    const NAME: &'static str = "LLRPCapabilities";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let flags = r.u8()?;
        Ok(Self {
            can_do_rf_survey: flags & 0x80 != 0,
            can_report_buffer_fill_warning: flags & 0x40 != 0,
            supports_client_request_op_spec: flags & 0x20 != 0,
            can_do_tag_inventory_state_aware_singulation: flags & 0x10 != 0,
            supports_event_and_report_holding: flags & 0x08 != 0,
            max_priority_level_supported: r.u8()?,
            client_request_op_spec_timeout_ms: r.u16()?,
            max_num_ro_specs: r.u32()?,
            max_num_specs_per_ro_spec: r.u32()?,
            max_num_inventory_parameter_specs_per_ai_spec: r.u32()?,
            max_num_access_specs: r.u32()?,
            max_num_op_specs_per_access_spec: r.u32()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        let mut flags = 0u8;
        for (set, bit) in [
            (self.can_do_rf_survey, 0x80),
            (self.can_report_buffer_fill_warning, 0x40),
            (self.supports_client_request_op_spec, 0x20),
            (self.can_do_tag_inventory_state_aware_singulation, 0x10),
            (self.supports_event_and_report_holding, 0x08),
        ] {
            if set {
                flags |= bit;
            }
        }
        w.put_u8(flags);
        w.put_u8(self.max_priority_level_supported);
        w.put_u16(self.client_request_op_spec_timeout_ms);
        w.put_u32(self.max_num_ro_specs);
        w.put_u32(self.max_num_specs_per_ro_spec);
        w.put_u32(self.max_num_inventory_parameter_specs_per_ai_spec);
        w.put_u32(self.max_num_access_specs);
        w.put_u32(self.max_num_op_specs_per_access_spec);
    }
}

/// TransmitPowerLevelTableEntry (type 145): one entry of the transmit power table.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct TransmitPowerLevelTableEntry {
    /// Index of the entry (what `TransmitPower` in `RFTransmitter` refers to).
    pub index: u16,
    /// Conducted power at the connector, in hundredths of a dBm (3000 = 30.00 dBm).
    pub transmit_power_value: i16,
}

impl TransmitPowerLevelTableEntry {
    /// The power in dBm.
    pub fn dbm(&self) -> f64 {
        f64::from(self.transmit_power_value) / 100.0
    }
}

impl TlvParam for TransmitPowerLevelTableEntry {
    const TYPE: u16 = 145;
    const NAME: &'static str = "TransmitPowerLevelTableEntry";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            index: r.u16()?,
            transmit_power_value: r.i16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.index);
        w.put_i16(self.transmit_power_value);
    }
}

/// FrequencyHopTable (type 147): one hop table; a frequency's one-based position in
/// [`FrequencyHopTable::frequencies_khz`] is its ChannelIndex.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct FrequencyHopTable {
    /// Identifier of the table (what `HopTableID` in `RFTransmitter` refers to).
    pub hop_table_id: u8,
    /// Frequencies in kHz, in hop order.
    pub frequencies_khz: Vec<u32>,
}

impl FrequencyHopTable {
    /// The frequency in kHz of a one-based ChannelIndex, as a tag report carries it.
    pub fn channel_khz(&self, channel_index: u16) -> Option<u32> {
        let i = usize::from(channel_index).checked_sub(1)?;
        self.frequencies_khz.get(i).copied()
    }
}

impl TlvParam for FrequencyHopTable {
    const TYPE: u16 = 147;
    const NAME: &'static str = "FrequencyHopTable";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let hop_table_id = r.u8()?;
        let _reserved = r.u8()?;
        Ok(Self {
            hop_table_id,
            frequencies_khz: r.u32v()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(self.hop_table_id);
        w.put_u8(0);
        w.put_u32v(&self.frequencies_khz);
    }
}

/// FixedFrequencyTable (type 148): the frequencies of a non-hopping reader; a frequency's
/// one-based position is its ChannelIndex.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct FixedFrequencyTable {
    /// Frequencies in kHz.
    pub frequencies_khz: Vec<u32>,
}

impl FixedFrequencyTable {
    /// The frequency in kHz of a one-based ChannelIndex.
    pub fn channel_khz(&self, channel_index: u16) -> Option<u32> {
        let i = usize::from(channel_index).checked_sub(1)?;
        self.frequencies_khz.get(i).copied()
    }
}

impl TlvParam for FixedFrequencyTable {
    const TYPE: u16 = 148;
    const NAME: &'static str = "FixedFrequencyTable";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Self {
            frequencies_khz: r.u32v()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u32v(&self.frequencies_khz);
    }
}

/// FrequencyInformation (type 146): whether the reader hops, and its hop tables or its fixed
/// frequency table.
///
/// The standard sends hop tables only when `hopping` and the fixed table only when not; the
/// decoder accepts either combination as sent.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct FrequencyInformation {
    /// Whether the reader operates in a frequency hopping regulatory region.
    pub hopping: bool,
    /// The hop tables (0-n).
    pub hop_tables: Vec<FrequencyHopTable>,
    /// The fixed frequency table (0-1).
    pub fixed_frequency_table: Option<FixedFrequencyTable>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl FrequencyInformation {
    /// The hop table with this `HopTableID`.
    pub fn hop_table(&self, id: u8) -> Option<&FrequencyHopTable> {
        self.hop_tables.iter().find(|t| t.hop_table_id == id)
    }
}

impl TlvParam for FrequencyInformation {
    const TYPE: u16 = 146;
    const NAME: &'static str = "FrequencyInformation";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self {
            hopping: r.u8()? & 0x80 != 0,
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                FrequencyHopTable::TYPE => p.hop_tables.push(r.param()?),
                FixedFrequencyTable::TYPE => set_once(
                    &mut p.fixed_frequency_table,
                    r.param()?,
                    FixedFrequencyTable::NAME,
                    at,
                )?,
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u8(if self.hopping { 0x80 } else { 0 });
        put_all(w, &self.hop_tables);
        if let Some(t) = &self.fixed_frequency_table {
            t.encode(w);
        }
        put_raw(w, &self.extra);
    }
}

/// UHFC1G2RFModeTableEntry (type 329): one C1G2 RF mode the reader can operate in.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct UhfC1G2RfModeTableEntry {
    /// Reader-defined mode identifier. The R420 expects this value (not a table position) in
    /// `C1G2RFControl.ModeIndex`.
    pub mode_identifier: u32,
    /// DR (divide ratio) bit: `true` for DR = 64/3, `false` for DR = 8.
    pub divide_ratio_64_3: bool,
    /// The mode was tested for conformance by the EPCglobal HAG T&C group.
    pub epc_hag_tc_conformance: bool,
    /// Backscatter encoding, see [`m_value`].
    pub m_value: u8,
    /// Forward link modulation, see [`forward_link_modulation`].
    pub forward_link_modulation: u8,
    /// Spectral mask, see [`spectral_mask`].
    pub spectral_mask_indicator: u8,
    /// Backscatter data rate in bps per the standard (40000..=640000). The R420 sends the
    /// backscatter link frequency (BLF) in Hz instead: its Miller-2 and Miller-4 modes say
    /// 640000, a data rate that needs a BLF of 1.28 or 2.56 MHz, beyond Gen2's 640 kHz.
    pub bdr_value: u32,
    /// PIE ratio × 1000 (1500..=2000).
    pub pie_value: u32,
    /// Minimum Tari in ns.
    pub min_tari_ns: u32,
    /// Maximum Tari in ns.
    pub max_tari_ns: u32,
    /// Tari step in ns.
    pub step_tari_ns: u32,
}

impl UhfC1G2RfModeTableEntry {
    /// The divide ratio as a number: 64/3 or 8.
    pub fn divide_ratio(&self) -> f64 {
        if self.divide_ratio_64_3 {
            64.0 / 3.0
        } else {
            8.0
        }
    }
}

impl TlvParam for UhfC1G2RfModeTableEntry {
    const TYPE: u16 = 329;
    const NAME: &'static str = "UHFC1G2RFModeTableEntry";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mode_identifier = r.u32()?;
        let flags = r.u8()?;
        Ok(Self {
            mode_identifier,
            divide_ratio_64_3: flags & 0x80 != 0,
            epc_hag_tc_conformance: flags & 0x40 != 0,
            m_value: r.u8()?,
            forward_link_modulation: r.u8()?,
            spectral_mask_indicator: r.u8()?,
            bdr_value: r.u32()?,
            pie_value: r.u32()?,
            min_tari_ns: r.u32()?,
            max_tari_ns: r.u32()?,
            step_tari_ns: r.u32()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u32(self.mode_identifier);
        let mut flags = 0u8;
        if self.divide_ratio_64_3 {
            flags |= 0x80;
        }
        if self.epc_hag_tc_conformance {
            flags |= 0x40;
        }
        w.put_u8(flags);
        w.put_u8(self.m_value);
        w.put_u8(self.forward_link_modulation);
        w.put_u8(self.spectral_mask_indicator);
        w.put_u32(self.bdr_value);
        w.put_u32(self.pie_value);
        w.put_u32(self.min_tari_ns);
        w.put_u32(self.max_tari_ns);
        w.put_u32(self.step_tari_ns);
    }
}

/// UHFC1G2RFModeTable (type 328): the C1G2 RF modes the reader supports.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct UhfC1G2RfModeTable {
    /// The modes (1-n), in the reader's order.
    pub entries: Vec<UhfC1G2RfModeTableEntry>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl UhfC1G2RfModeTable {
    /// The entry with this mode identifier.
    pub fn mode(&self, mode_identifier: u32) -> Option<&UhfC1G2RfModeTableEntry> {
        self.entries
            .iter()
            .find(|e| e.mode_identifier == mode_identifier)
    }
}

impl TlvParam for UhfC1G2RfModeTable {
    const TYPE: u16 = 328;
    const NAME: &'static str = "UHFC1G2RFModeTable";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut entries = Vec::new();
        let mut extra = Vec::new();
        while let Some(h) = r.peek_param()? {
            match h.ty() {
                UhfC1G2RfModeTableEntry::TYPE => entries.push(r.param()?),
                _ => extra.push(r.raw_param()?),
            }
        }
        Ok(Self {
            entries: one_or_more(entries, UhfC1G2RfModeTableEntry::NAME, r.offset())?,
            extra,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        put_all(w, &self.entries);
        put_raw(w, &self.extra);
    }
}

/// UHFBandCapabilities (type 144): transmit power table, frequencies and RF modes.
///
/// The grammar's "UHF RF mode table (1-n)" holds one table per air protocol; LLRP 1.0.1
/// defines only the C1G2 one, so that one is mandatory here and any other lands in `extra`.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct UhfBandCapabilities {
    /// The transmit power table (1-n).
    pub transmit_power_levels: Vec<TransmitPowerLevelTableEntry>,
    /// Hopping flag and frequency tables (mandatory).
    pub frequency_information: FrequencyInformation,
    /// The C1G2 RF mode table (mandatory, at most one).
    pub c1g2_rf_mode_table: UhfC1G2RfModeTable,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl UhfBandCapabilities {
    /// The hop table with this `HopTableID`.
    pub fn hop_table(&self, id: u8) -> Option<&FrequencyHopTable> {
        self.frequency_information.hop_table(id)
    }

    /// The power in dBm of the transmit power table entry with this index.
    pub fn power_dbm(&self, index: u16) -> Option<f64> {
        self.transmit_power_levels
            .iter()
            .find(|e| e.index == index)
            .map(TransmitPowerLevelTableEntry::dbm)
    }

    /// The index of the table entry with the highest power not above `dbm`: the nearest
    /// setting that does not exceed the request (of equal powers, the first in the table).
    /// `None` when every entry is above `dbm`, or `dbm` is NaN.
    pub fn power_index_for_dbm(&self, dbm: f64) -> Option<u16> {
        let mut best: Option<&TransmitPowerLevelTableEntry> = None;
        for e in &self.transmit_power_levels {
            let higher = match best {
                None => true,
                Some(b) => e.transmit_power_value > b.transmit_power_value,
            };
            if e.dbm() <= dbm && higher {
                best = Some(e);
            }
        }
        best.map(|e| e.index)
    }

    /// The C1G2 RF mode with this mode identifier.
    pub fn mode(&self, mode_identifier: u32) -> Option<&UhfC1G2RfModeTableEntry> {
        self.c1g2_rf_mode_table.mode(mode_identifier)
    }

    /// Every mode identifier in the mode table, in table order (for error messages).
    pub fn mode_identifiers(&self) -> Vec<u32> {
        self.c1g2_rf_mode_table
            .entries
            .iter()
            .map(|e| e.mode_identifier)
            .collect()
    }
}

impl TlvParam for UhfBandCapabilities {
    const TYPE: u16 = 144;
    const NAME: &'static str = "UHFBandCapabilities";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut power = Vec::new();
        let mut freq = None;
        let mut modes = None;
        let mut extra = Vec::new();
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                TransmitPowerLevelTableEntry::TYPE => power.push(r.param()?),
                FrequencyInformation::TYPE => {
                    set_once(&mut freq, r.param()?, FrequencyInformation::NAME, at)?
                }
                UhfC1G2RfModeTable::TYPE => {
                    set_once(&mut modes, r.param()?, UhfC1G2RfModeTable::NAME, at)?
                }
                _ => extra.push(r.raw_param()?),
            }
        }
        let end = r.offset();
        Ok(Self {
            transmit_power_levels: one_or_more(power, TransmitPowerLevelTableEntry::NAME, end)?,
            frequency_information: required(freq, FrequencyInformation::NAME, end)?,
            c1g2_rf_mode_table: required(modes, UhfC1G2RfModeTable::NAME, end)?,
            extra,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        put_all(w, &self.transmit_power_levels);
        self.frequency_information.encode(w);
        self.c1g2_rf_mode_table.encode(w);
        put_raw(w, &self.extra);
    }
}

/// RegulatoryCapabilities (type 143): the regulatory region the reader operates in and its
/// UHF band capabilities.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct RegulatoryCapabilities {
    /// ISO 3166 numeric country code (0: unspecified; 840: USA).
    pub country_code: u16,
    /// See [`communications_standard`].
    pub communications_standard: u16,
    /// Power table, frequencies and RF modes (0-1).
    pub uhf_band_capabilities: Option<UhfBandCapabilities>,
    /// Custom extension parameters.
    pub custom: Vec<CustomParam>,
    /// Sub-parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl RegulatoryCapabilities {
    /// The hop table with this `HopTableID`, see [`UhfBandCapabilities::hop_table`].
    pub fn hop_table(&self, id: u8) -> Option<&FrequencyHopTable> {
        self.uhf_band_capabilities.as_ref()?.hop_table(id)
    }

    /// The power in dBm of a transmit power index, see [`UhfBandCapabilities::power_dbm`].
    pub fn power_dbm(&self, index: u16) -> Option<f64> {
        self.uhf_band_capabilities.as_ref()?.power_dbm(index)
    }

    /// The highest-power index not above `dbm`, see
    /// [`UhfBandCapabilities::power_index_for_dbm`].
    pub fn power_index_for_dbm(&self, dbm: f64) -> Option<u16> {
        self.uhf_band_capabilities
            .as_ref()?
            .power_index_for_dbm(dbm)
    }

    /// The C1G2 RF mode with this identifier, see [`UhfBandCapabilities::mode`].
    pub fn mode(&self, mode_identifier: u32) -> Option<&UhfC1G2RfModeTableEntry> {
        self.uhf_band_capabilities.as_ref()?.mode(mode_identifier)
    }
}

impl TlvParam for RegulatoryCapabilities {
    const TYPE: u16 = 143;
    const NAME: &'static str = "RegulatoryCapabilities";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self {
            country_code: r.u16()?,
            communications_standard: r.u16()?,
            ..Self::default()
        };
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                UhfBandCapabilities::TYPE => set_once(
                    &mut p.uhf_band_capabilities,
                    r.param()?,
                    UhfBandCapabilities::NAME,
                    at,
                )?,
                CUSTOM_TYPE => p.custom.push(r.custom()?),
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        w.put_u16(self.country_code);
        w.put_u16(self.communications_standard);
        if let Some(u) = &self.uhf_band_capabilities {
            u.encode(w);
        }
        put_customs(w, &self.custom);
        put_raw(w, &self.extra);
    }
}

/// C1G2LLRPCapabilities (type 327): the Class 1 Gen 2 AirProtocolLLRPCapabilities.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct C1G2LlrpCapabilities {
    /// The reader supports the C1G2 BlockErase command.
    pub can_support_block_erase: bool,
    /// The reader supports the C1G2 BlockWrite command.
    pub can_support_block_write: bool,
    /// Maximum number of select filters per query (0: no limit).
    pub max_num_select_filters_per_query: u16,
}

impl TlvParam for C1G2LlrpCapabilities {
    const TYPE: u16 = 327;
    const NAME: &'static str = "C1G2LLRPCapabilities";
    fn decode_body(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let flags = r.u8()?;
        Ok(Self {
            can_support_block_erase: flags & 0x80 != 0,
            can_support_block_write: flags & 0x40 != 0,
            max_num_select_filters_per_query: r.u16()?,
        })
    }
    fn encode_body(&self, w: &mut Vec<u8>) {
        let mut flags = 0u8;
        if self.can_support_block_erase {
            flags |= 0x80;
        }
        if self.can_support_block_write {
            flags |= 0x40;
        }
        w.put_u8(flags);
        w.put_u16(self.max_num_select_filters_per_query);
    }
}

/// The parameters of a GET_READER_CAPABILITIES_RESPONSE after its LLRPStatus (LLRP 1.0.1
/// section 16.1.2). Which ones are present depends on the request's `RequestedData`.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct ReaderCapabilities {
    /// GeneralDeviceCapabilities (0-1).
    pub general: Option<GeneralDeviceCapabilities>,
    /// LLRPCapabilities (0-1).
    pub llrp: Option<LlrpCapabilities>,
    /// RegulatoryCapabilities (0-1).
    pub regulatory: Option<RegulatoryCapabilities>,
    /// The AirProtocolLLRPCapabilities for C1G2 (0-1).
    pub c1g2: Option<C1G2LlrpCapabilities>,
    /// Custom extension parameters.
    pub custom: Vec<CustomParam>,
    /// Parameters this codec does not know, kept verbatim.
    pub extra: Vec<RawParam>,
}

impl ReaderCapabilities {
    /// Decodes every parameter from the reader's position to the end of its scope: the
    /// response body after the LLRPStatus.
    ///
    /// # Errors
    /// A malformed or duplicated parameter.
    pub fn decode_params(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut p = Self::default();
        while let Some(h) = r.peek_param()? {
            let at = r.offset();
            match h.ty() {
                GeneralDeviceCapabilities::TYPE => set_once(
                    &mut p.general,
                    r.param()?,
                    GeneralDeviceCapabilities::NAME,
                    at,
                )?,
                LlrpCapabilities::TYPE => {
                    set_once(&mut p.llrp, r.param()?, LlrpCapabilities::NAME, at)?
                }
                RegulatoryCapabilities::TYPE => set_once(
                    &mut p.regulatory,
                    r.param()?,
                    RegulatoryCapabilities::NAME,
                    at,
                )?,
                C1G2LlrpCapabilities::TYPE => {
                    set_once(&mut p.c1g2, r.param()?, C1G2LlrpCapabilities::NAME, at)?
                }
                CUSTOM_TYPE => p.custom.push(r.custom()?),
                _ => p.extra.push(r.raw_param()?),
            }
        }
        Ok(p)
    }

    /// Appends the parameters in the standard's order (to follow an LLRPStatus).
    pub fn encode_params(&self, w: &mut Vec<u8>) {
        if let Some(g) = &self.general {
            g.encode(w);
        }
        if let Some(l) = &self.llrp {
            l.encode(w);
        }
        if let Some(rc) = &self.regulatory {
            rc.encode(w);
        }
        if let Some(c) = &self.c1g2 {
            c.encode(w);
        }
        put_customs(w, &self.custom);
        put_raw(w, &self.extra);
    }
}

/// proptest strategies for every parameter of this module (and for the Custom and raw
/// parameters they may carry), for reuse by other modules' tests.
#[cfg(test)]
pub(crate) mod strategies {
    use super::*;
    use crate::params::custom::{impinj_subtype, IMPINJ_VENDOR_ID};
    use proptest::collection::vec;
    use proptest::prelude::*;

    /// An unknown TLV parameter (type 400..1000, none of which this crate decodes here).
    pub(crate) fn raw_param() -> impl Strategy<Value = RawParam> {
        (400u16..1000, vec(any::<u8>(), 0..12)).prop_map(|(ty, body)| {
            let mut bytes = Vec::new();
            crate::wire::put_tlv(&mut bytes, ty, |w| w.put_slice(&body));
            RawParam { ty, bytes }
        })
    }

    /// A Custom parameter that decodes back to itself.
    pub(crate) fn custom_param() -> impl Strategy<Value = CustomParam> {
        let known = [
            impinj_subtype::SUB_REGULATORY_REGION,
            impinj_subtype::INVENTORY_SEARCH_MODE,
            impinj_subtype::TAG_REPORT_CONTENT_SELECTOR,
            impinj_subtype::ENABLE_SERIALIZED_TID,
            impinj_subtype::ENABLE_RF_PHASE_ANGLE,
            impinj_subtype::ENABLE_PEAK_RSSI,
            impinj_subtype::RF_PHASE_ANGLE,
            impinj_subtype::PEAK_RSSI,
            impinj_subtype::ENABLE_RF_DOPPLER_FREQUENCY,
            impinj_subtype::RF_DOPPLER_FREQUENCY,
        ];
        prop_oneof![
            any::<u16>().prop_map(CustomParam::ImpinjSubRegulatoryRegion),
            any::<u16>().prop_map(CustomParam::ImpinjInventorySearchMode),
            (
                any::<u32>().prop_filter("not Impinj", |v| *v != IMPINJ_VENDOR_ID),
                any::<u32>(),
                vec(any::<u8>(), 0..12)
            )
                .prop_map(|(vendor, subtype, data)| CustomParam::Other {
                    vendor,
                    subtype,
                    data
                }),
            (
                any::<u32>().prop_filter("unknown subtype", move |s| !known.contains(s)),
                vec(any::<u8>(), 0..12)
            )
                .prop_map(|(subtype, data)| CustomParam::Other {
                    vendor: IMPINJ_VENDOR_ID,
                    subtype,
                    data
                }),
        ]
    }

    pub(crate) fn receive_sensitivity_table_entry(
    ) -> impl Strategy<Value = ReceiveSensitivityTableEntry> {
        (any::<u16>(), any::<i16>()).prop_map(|(index, receive_sensitivity_value)| {
            ReceiveSensitivityTableEntry {
                index,
                receive_sensitivity_value,
            }
        })
    }

    pub(crate) fn per_antenna_receive_sensitivity_range(
    ) -> impl Strategy<Value = PerAntennaReceiveSensitivityRange> {
        any::<(u16, u16, u16)>().prop_map(|(a, min, max)| PerAntennaReceiveSensitivityRange {
            antenna_id: a,
            receive_sensitivity_index_min: min,
            receive_sensitivity_index_max: max,
        })
    }

    pub(crate) fn per_antenna_air_protocol() -> impl Strategy<Value = PerAntennaAirProtocol> {
        (any::<u16>(), vec(any::<u8>(), 0..4)).prop_map(|(antenna_id, protocol_ids)| {
            PerAntennaAirProtocol {
                antenna_id,
                protocol_ids,
            }
        })
    }

    pub(crate) fn gpio_capabilities() -> impl Strategy<Value = GpioCapabilities> {
        any::<(u16, u16)>().prop_map(|(num_gpis, num_gpos)| GpioCapabilities { num_gpis, num_gpos })
    }

    pub(crate) fn general_device_capabilities() -> impl Strategy<Value = GeneralDeviceCapabilities>
    {
        (
            (
                any::<u16>(),
                any::<bool>(),
                any::<bool>(),
                any::<u32>(),
                any::<u32>(),
            ),
            ".{0,20}",
            vec(receive_sensitivity_table_entry(), 1..5),
            vec(per_antenna_receive_sensitivity_range(), 0..3),
            gpio_capabilities(),
            vec(per_antenna_air_protocol(), 1..5),
            vec(raw_param(), 0..2),
        )
            .prop_map(
                |((antennas, c, t, manufacturer, model), fw, rs, ranges, gpio, air, extra)| {
                    GeneralDeviceCapabilities {
                        max_number_of_antenna_supported: antennas,
                        can_set_antenna_properties: c,
                        has_utc_clock_capability: t,
                        device_manufacturer_name: manufacturer,
                        model_name: model,
                        firmware_version: fw,
                        receive_sensitivity_table: rs,
                        per_antenna_receive_sensitivity_ranges: ranges,
                        gpio_capabilities: gpio,
                        per_antenna_air_protocols: air,
                        extra,
                    }
                },
            )
    }

    pub(crate) fn llrp_capabilities() -> impl Strategy<Value = LlrpCapabilities> {
        (
            any::<[bool; 5]>(),
            any::<u8>(),
            any::<u16>(),
            any::<[u32; 5]>(),
        )
            .prop_map(|(f, prio, timeout, m)| LlrpCapabilities {
                can_do_rf_survey: f[0],
                can_report_buffer_fill_warning: f[1],
                supports_client_request_op_spec: f[2],
                can_do_tag_inventory_state_aware_singulation: f[3],
                supports_event_and_report_holding: f[4],
                max_priority_level_supported: prio,
                client_request_op_spec_timeout_ms: timeout,
                max_num_ro_specs: m[0],
                max_num_specs_per_ro_spec: m[1],
                max_num_inventory_parameter_specs_per_ai_spec: m[2],
                max_num_access_specs: m[3],
                max_num_op_specs_per_access_spec: m[4],
            })
    }

    pub(crate) fn transmit_power_level_table_entry(
    ) -> impl Strategy<Value = TransmitPowerLevelTableEntry> {
        (any::<u16>(), any::<i16>()).prop_map(|(index, transmit_power_value)| {
            TransmitPowerLevelTableEntry {
                index,
                transmit_power_value,
            }
        })
    }

    pub(crate) fn frequency_hop_table() -> impl Strategy<Value = FrequencyHopTable> {
        (any::<u8>(), vec(any::<u32>(), 0..8)).prop_map(|(hop_table_id, frequencies_khz)| {
            FrequencyHopTable {
                hop_table_id,
                frequencies_khz,
            }
        })
    }

    pub(crate) fn fixed_frequency_table() -> impl Strategy<Value = FixedFrequencyTable> {
        vec(any::<u32>(), 0..8).prop_map(|frequencies_khz| FixedFrequencyTable { frequencies_khz })
    }

    pub(crate) fn frequency_information() -> impl Strategy<Value = FrequencyInformation> {
        (
            any::<bool>(),
            vec(frequency_hop_table(), 0..3),
            proptest::option::of(fixed_frequency_table()),
            vec(raw_param(), 0..2),
        )
            .prop_map(|(hopping, hop_tables, fixed_frequency_table, extra)| {
                FrequencyInformation {
                    hopping,
                    hop_tables,
                    fixed_frequency_table,
                    extra,
                }
            })
    }

    pub(crate) fn uhf_c1g2_rf_mode_table_entry() -> impl Strategy<Value = UhfC1G2RfModeTableEntry> {
        (
            any::<u32>(),
            any::<(bool, bool)>(),
            any::<(u8, u8, u8)>(),
            any::<[u32; 5]>(),
        )
            .prop_map(|(id, (dr, c), (m, flm, mask), v)| UhfC1G2RfModeTableEntry {
                mode_identifier: id,
                divide_ratio_64_3: dr,
                epc_hag_tc_conformance: c,
                m_value: m,
                forward_link_modulation: flm,
                spectral_mask_indicator: mask,
                bdr_value: v[0],
                pie_value: v[1],
                min_tari_ns: v[2],
                max_tari_ns: v[3],
                step_tari_ns: v[4],
            })
    }

    pub(crate) fn uhf_c1g2_rf_mode_table() -> impl Strategy<Value = UhfC1G2RfModeTable> {
        (
            vec(uhf_c1g2_rf_mode_table_entry(), 1..5),
            vec(raw_param(), 0..2),
        )
            .prop_map(|(entries, extra)| UhfC1G2RfModeTable { entries, extra })
    }

    pub(crate) fn uhf_band_capabilities() -> impl Strategy<Value = UhfBandCapabilities> {
        (
            vec(transmit_power_level_table_entry(), 1..6),
            frequency_information(),
            uhf_c1g2_rf_mode_table(),
            vec(raw_param(), 0..2),
        )
            .prop_map(
                |(transmit_power_levels, frequency_information, c1g2_rf_mode_table, extra)| {
                    UhfBandCapabilities {
                        transmit_power_levels,
                        frequency_information,
                        c1g2_rf_mode_table,
                        extra,
                    }
                },
            )
    }

    pub(crate) fn regulatory_capabilities() -> impl Strategy<Value = RegulatoryCapabilities> {
        (
            any::<(u16, u16)>(),
            proptest::option::of(uhf_band_capabilities()),
            vec(custom_param(), 0..3),
            vec(raw_param(), 0..2),
        )
            .prop_map(
                |((country_code, communications_standard), uhf, custom, extra)| {
                    RegulatoryCapabilities {
                        country_code,
                        communications_standard,
                        uhf_band_capabilities: uhf,
                        custom,
                        extra,
                    }
                },
            )
    }

    pub(crate) fn c1g2_llrp_capabilities() -> impl Strategy<Value = C1G2LlrpCapabilities> {
        any::<(bool, bool, u16)>().prop_map(|(e, w, n)| C1G2LlrpCapabilities {
            can_support_block_erase: e,
            can_support_block_write: w,
            max_num_select_filters_per_query: n,
        })
    }

    pub(crate) fn reader_capabilities() -> impl Strategy<Value = ReaderCapabilities> {
        (
            proptest::option::of(general_device_capabilities()),
            proptest::option::of(llrp_capabilities()),
            proptest::option::of(regulatory_capabilities()),
            proptest::option::of(c1g2_llrp_capabilities()),
            vec(custom_param(), 0..3),
            vec(raw_param(), 0..2),
        )
            .prop_map(|(general, llrp, regulatory, c1g2, custom, extra)| {
                ReaderCapabilities {
                    general,
                    llrp,
                    regulatory,
                    c1g2,
                    custom,
                    extra,
                }
            })
    }
}

#[cfg(test)]
mod tests {
    use super::strategies::*;
    use super::*;
    use crate::params::status::LlrpStatus;
    use crate::wire::{decode_param, encode_param};
    use proptest::prelude::*;
    use serde_json::Value;

    const BYTES: &[u8] = include_bytes!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/r420-edgex/GetReaderCapabilitiesResponse-000.bytes"
    ));
    const JSON: &str = include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/r420-edgex/GetReaderCapabilitiesResponse-000.json"
    ));

    fn decode(bytes: &[u8]) -> DecodeResult<(LlrpStatus, ReaderCapabilities)> {
        let mut r = Reader::new(bytes, 0);
        let status = r.param::<LlrpStatus>()?;
        let caps = ReaderCapabilities::decode_params(&mut r)?;
        r.finish()?;
        Ok((status, caps))
    }

    /// The JSON object's keys are exactly `keys` (so that no expected value goes unchecked).
    fn keys(v: &Value, expected: &[&str]) {
        let mut got: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        let mut want = expected.to_vec();
        got.sort_unstable();
        want.sort_unstable();
        assert_eq!(got, want);
    }

    fn n(v: &Value, key: &str) -> i64 {
        v[key]
            .as_i64()
            .unwrap_or_else(|| panic!("{key} is not a number: {}", v[key]))
    }

    fn b(v: &Value, key: &str) -> bool {
        v[key]
            .as_bool()
            .unwrap_or_else(|| panic!("{key} is not a bool"))
    }

    fn arr<'v>(v: &'v Value, key: &str) -> &'v Vec<Value> {
        v[key]
            .as_array()
            .unwrap_or_else(|| panic!("{key} is not an array"))
    }

    fn base64(bytes: &[u8]) -> String {
        const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut s = String::new();
        for c in bytes.chunks(3) {
            let x = (u32::from(c[0]) << 16)
                | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
                | u32::from(*c.get(2).unwrap_or(&0));
            for i in 0..4 {
                if i <= c.len() {
                    s.push(char::from(A[((x >> (18 - 6 * i)) & 63) as usize]));
                } else {
                    s.push('=');
                }
            }
        }
        s
    }

    #[test]
    fn r420_capture_matches_json_field_by_field() {
        let (status, caps) = decode(BYTES).unwrap();
        let j: Value = serde_json::from_str(JSON).unwrap();
        keys(
            &j,
            &[
                "LLRPStatus",
                "GeneralDeviceCapabilities",
                "LLRPCapabilities",
                "RegulatoryCapabilities",
                "C1G2LLRPCapabilities",
                "Custom",
            ],
        );

        // LLRPStatus
        let js = &j["LLRPStatus"];
        keys(
            js,
            &["Status", "ErrorDescription", "FieldError", "ParameterError"],
        );
        assert_eq!(i64::from(status.status_code), n(js, "Status"));
        assert_eq!(status.error_description, js["ErrorDescription"]);
        assert!(js["FieldError"].is_null() && status.field_error.is_none());
        assert!(js["ParameterError"].is_null() && status.parameter_error.is_none());
        assert!(status.extra.is_empty());

        // GeneralDeviceCapabilities
        let g = caps.general.as_ref().unwrap();
        let jg = &j["GeneralDeviceCapabilities"];
        keys(
            jg,
            &[
                "MaxSupportedAntennas",
                "CanSetAntennaProperties",
                "HasUTCClock",
                "DeviceManufacturer",
                "Model",
                "FirmwareVersion",
                "ReceiveSensitivities",
                "PerAntennaReceiveSensitivityRanges",
                "GPIOCapabilities",
                "PerAntennaAirProtocols",
                "MaximumReceiveSensitivity",
            ],
        );
        assert_eq!(g.device_manufacturer_name, 25882);
        assert_eq!(g.model_name, 2001002);
        assert_eq!(g.firmware_version, "5.14.0.240");
        assert_eq!(g.max_number_of_antenna_supported, 4);
        assert_eq!(
            i64::from(g.max_number_of_antenna_supported),
            n(jg, "MaxSupportedAntennas")
        );
        assert_eq!(
            g.can_set_antenna_properties,
            b(jg, "CanSetAntennaProperties")
        );
        assert_eq!(g.has_utc_clock_capability, b(jg, "HasUTCClock"));
        assert_eq!(
            i64::from(g.device_manufacturer_name),
            n(jg, "DeviceManufacturer")
        );
        assert_eq!(i64::from(g.model_name), n(jg, "Model"));
        assert_eq!(g.firmware_version, jg["FirmwareVersion"]);
        let jrs = arr(jg, "ReceiveSensitivities");
        assert_eq!(g.receive_sensitivity_table.len(), jrs.len());
        assert_eq!(jrs.len(), 42);
        for (e, je) in g.receive_sensitivity_table.iter().zip(jrs) {
            keys(je, &["Index", "ReceiveSensitivity"]);
            assert_eq!(i64::from(e.index), n(je, "Index"));
            assert_eq!(
                i64::from(e.receive_sensitivity_value),
                n(je, "ReceiveSensitivity")
            );
        }
        assert!(jg["PerAntennaReceiveSensitivityRanges"].is_null());
        assert!(g.per_antenna_receive_sensitivity_ranges.is_empty());
        let jgpio = &jg["GPIOCapabilities"];
        keys(jgpio, &["NumGPIs", "NumGPOs"]);
        assert_eq!(i64::from(g.gpio_capabilities.num_gpis), n(jgpio, "NumGPIs"));
        assert_eq!(i64::from(g.gpio_capabilities.num_gpos), n(jgpio, "NumGPOs"));
        let jair = arr(jg, "PerAntennaAirProtocols");
        assert_eq!(g.per_antenna_air_protocols.len(), jair.len());
        assert_eq!(jair.len(), 4);
        for (a, ja) in g.per_antenna_air_protocols.iter().zip(jair) {
            keys(ja, &["AntennaID", "AirProtocolIDs"]);
            assert_eq!(i64::from(a.antenna_id), n(ja, "AntennaID"));
            // The JSON carries the u8v of protocol IDs base64-encoded.
            assert_eq!(base64(&a.protocol_ids), ja["AirProtocolIDs"]);
            assert_eq!(a.protocol_ids, [air_protocol::EPCGLOBAL_CLASS1_GEN2]);
        }
        // MaximumReceiveSensitivity is an LLRP 1.1 parameter (type 363); LLRP 1.0.1 has no
        // such child, and the R420 sent none.
        assert!(jg["MaximumReceiveSensitivity"].is_null());
        assert!(g.extra.is_empty());

        // LLRPCapabilities
        let l = caps.llrp.as_ref().unwrap();
        let jl = &j["LLRPCapabilities"];
        keys(
            jl,
            &[
                "CanDoRFSurvey",
                "CanReportBufferFillWarning",
                "SupportsClientRequestOpSpec",
                "CanDoTagInventoryStateAwareSingulation",
                "SupportsEventsAndReportHolding",
                "MaxPriorityLevelSupported",
                "ClientRequestedOpSpecTimeout",
                "MaxROSpecs",
                "MaxSpecsPerROSpec",
                "MaxInventoryParameterSpecsPerAISpec",
                "MaxAccessSpecs",
                "MaxOpSpecsPerAccessSpec",
            ],
        );
        assert_eq!(l.can_do_rf_survey, b(jl, "CanDoRFSurvey"));
        assert_eq!(
            l.can_report_buffer_fill_warning,
            b(jl, "CanReportBufferFillWarning")
        );
        assert_eq!(
            l.supports_client_request_op_spec,
            b(jl, "SupportsClientRequestOpSpec")
        );
        assert_eq!(
            l.can_do_tag_inventory_state_aware_singulation,
            b(jl, "CanDoTagInventoryStateAwareSingulation")
        );
        assert_eq!(
            l.supports_event_and_report_holding,
            b(jl, "SupportsEventsAndReportHolding")
        );
        assert_eq!(
            i64::from(l.max_priority_level_supported),
            n(jl, "MaxPriorityLevelSupported")
        );
        assert_eq!(
            i64::from(l.client_request_op_spec_timeout_ms),
            n(jl, "ClientRequestedOpSpecTimeout")
        );
        assert_eq!(i64::from(l.max_num_ro_specs), n(jl, "MaxROSpecs"));
        assert_eq!(
            i64::from(l.max_num_specs_per_ro_spec),
            n(jl, "MaxSpecsPerROSpec")
        );
        assert_eq!(
            i64::from(l.max_num_inventory_parameter_specs_per_ai_spec),
            n(jl, "MaxInventoryParameterSpecsPerAISpec")
        );
        assert_eq!(i64::from(l.max_num_access_specs), n(jl, "MaxAccessSpecs"));
        assert_eq!(
            i64::from(l.max_num_op_specs_per_access_spec),
            n(jl, "MaxOpSpecsPerAccessSpec")
        );

        // RegulatoryCapabilities
        let rc = caps.regulatory.as_ref().unwrap();
        let jr = &j["RegulatoryCapabilities"];
        keys(
            jr,
            &[
                "CountryCode",
                "CommunicationsStandard",
                "UHFBandCapabilities",
                "Custom",
            ],
        );
        assert_eq!(i64::from(rc.country_code), n(jr, "CountryCode"));
        assert_eq!(
            i64::from(rc.communications_standard),
            n(jr, "CommunicationsStandard")
        );
        assert_eq!(
            rc.communications_standard,
            communications_standard::US_FCC_PART_15
        );
        assert!(jr["Custom"].is_null() && rc.custom.is_empty() && rc.extra.is_empty());
        let u = rc.uhf_band_capabilities.as_ref().unwrap();
        let ju = &jr["UHFBandCapabilities"];
        keys(
            ju,
            &[
                "TransmitPowerLevels",
                "FrequencyInformation",
                "C1G2RFModes",
                "RFSurveyFrequencyCapabilities",
            ],
        );
        // RFSurveyFrequencyCapabilities is an LLRP 1.1 parameter (type 365); absent here.
        assert!(ju["RFSurveyFrequencyCapabilities"].is_null());
        assert!(u.extra.is_empty());
        let jp = arr(ju, "TransmitPowerLevels");
        assert_eq!(u.transmit_power_levels.len(), jp.len());
        assert_eq!(jp.len(), 81);
        for (e, je) in u.transmit_power_levels.iter().zip(jp) {
            keys(je, &["Index", "TransmitPowerValue"]);
            assert_eq!(i64::from(e.index), n(je, "Index"));
            assert_eq!(
                i64::from(e.transmit_power_value),
                n(je, "TransmitPowerValue")
            );
        }
        let f = &u.frequency_information;
        let jf = &ju["FrequencyInformation"];
        keys(
            jf,
            &["Hopping", "FrequencyHopTables", "FixedFrequencyTable"],
        );
        assert_eq!(f.hopping, b(jf, "Hopping"));
        assert!(jf["FixedFrequencyTable"].is_null() && f.fixed_frequency_table.is_none());
        assert!(f.extra.is_empty());
        let jh = arr(jf, "FrequencyHopTables");
        assert_eq!(f.hop_tables.len(), jh.len());
        for (t, jt) in f.hop_tables.iter().zip(jh) {
            keys(jt, &["HopTableID", "Frequencies"]);
            assert_eq!(i64::from(t.hop_table_id), n(jt, "HopTableID"));
            let jfreq: Vec<i64> = arr(jt, "Frequencies")
                .iter()
                .map(|v| v.as_i64().unwrap())
                .collect();
            let freq: Vec<i64> = t.frequencies_khz.iter().map(|&k| i64::from(k)).collect();
            assert_eq!(freq, jfreq);
        }
        let jm = &ju["C1G2RFModes"];
        keys(jm, &["UHFC1G2RFModeTableEntries"]);
        let jm = arr(jm, "UHFC1G2RFModeTableEntries");
        let modes = &u.c1g2_rf_mode_table;
        assert!(modes.extra.is_empty());
        assert_eq!(modes.entries.len(), jm.len());
        for (m, je) in modes.entries.iter().zip(jm) {
            keys(
                je,
                &[
                    "ModeID",
                    "DivideRatio",
                    "IsEPCHagConformant",
                    "Modulation",
                    "ForwardLinkModulation",
                    "SpectralMask",
                    "BackscatterDataRate",
                    "PIERatio",
                    "MinTariTime",
                    "MaxTariTime",
                    "StepTariTime",
                ],
            );
            assert_eq!(i64::from(m.mode_identifier), n(je, "ModeID"));
            // The JSON gives the DR bit's value: 1 = DR 64/3, 0 = DR 8.
            assert_eq!(i64::from(m.divide_ratio_64_3), n(je, "DivideRatio"));
            assert_eq!(m.epc_hag_tc_conformance, b(je, "IsEPCHagConformant"));
            assert_eq!(i64::from(m.m_value), n(je, "Modulation"));
            assert_eq!(
                i64::from(m.forward_link_modulation),
                n(je, "ForwardLinkModulation")
            );
            assert_eq!(i64::from(m.spectral_mask_indicator), n(je, "SpectralMask"));
            // The standard calls this the backscatter data rate in bps; the R420's values are
            // the backscatter link frequency (see the field's doc). Compared raw.
            assert_eq!(i64::from(m.bdr_value), n(je, "BackscatterDataRate"));
            assert_eq!(i64::from(m.pie_value), n(je, "PIERatio"));
            assert_eq!(i64::from(m.min_tari_ns), n(je, "MinTariTime"));
            assert_eq!(i64::from(m.max_tari_ns), n(je, "MaxTariTime"));
            assert_eq!(i64::from(m.step_tari_ns), n(je, "StepTariTime"));
        }

        // C1G2LLRPCapabilities
        let c = caps.c1g2.as_ref().unwrap();
        let jc = &j["C1G2LLRPCapabilities"];
        keys(
            jc,
            &[
                "SupportsBlockErase",
                "SupportsBlockWrite",
                "SupportsBlockPermalock",
                "SupportsTagRecommissioning",
                "SupportsUMIMethod2",
                "SupportsXPC",
                "MaxSelectFiltersPerQuery",
            ],
        );
        assert_eq!(c.can_support_block_erase, b(jc, "SupportsBlockErase"));
        assert_eq!(c.can_support_block_write, b(jc, "SupportsBlockWrite"));
        assert_eq!(
            i64::from(c.max_num_select_filters_per_query),
            n(jc, "MaxSelectFiltersPerQuery")
        );
        // The JSON follows LLRP 1.1, where the next four bits of the flag byte are
        // BlockPermalock, TagRecommissioning, UMIMethod2 and XPC. In LLRP 1.0.1 (what the R420
        // speaks, and what this codec follows) they are reserved, so they are not fields here;
        // the R420 sent them as 0, which the byte-exact re-encoding test confirms.
        for k in [
            "SupportsBlockPermalock",
            "SupportsTagRecommissioning",
            "SupportsUMIMethod2",
            "SupportsXPC",
        ] {
            assert!(!b(jc, k), "{k}");
        }

        assert!(j["Custom"].is_null() && caps.custom.is_empty() && caps.extra.is_empty());
    }

    #[test]
    fn r420_capture_values_for_the_emulator() {
        let (_, caps) = decode(BYTES).unwrap();
        let rc = caps.regulatory.unwrap();
        assert_eq!(rc.country_code, 840);
        let hop = rc.hop_table(1).unwrap();
        assert_eq!(hop.frequencies_khz.len(), 50);
        assert_eq!(hop.channel_khz(1), Some(909_250));
        assert_eq!(hop.channel_khz(50), Some(904_750));
        assert_eq!(hop.channel_khz(0), None);
        assert_eq!(hop.channel_khz(51), None);
        assert!(rc.hop_table(2).is_none());
        assert_eq!(rc.power_dbm(1), Some(10.0));
        assert_eq!(rc.power_dbm(81), Some(30.0));
        assert_eq!(rc.power_dbm(82), None);
        assert_eq!(rc.power_index_for_dbm(30.0), Some(81));
        assert_eq!(rc.power_index_for_dbm(99.0), Some(81));
        assert_eq!(rc.power_index_for_dbm(17.6), Some(31)); // 17.50 dBm
        assert_eq!(rc.power_index_for_dbm(20.1), Some(41)); // 20.00 dBm
        assert_eq!(rc.power_index_for_dbm(10.0), Some(1));
        assert_eq!(rc.power_index_for_dbm(9.99), None);
        assert_eq!(rc.power_index_for_dbm(f64::NAN), None);
        let ids: Vec<u32> = rc
            .uhf_band_capabilities
            .as_ref()
            .unwrap()
            .c1g2_rf_mode_table
            .entries
            .iter()
            .map(|m| m.mode_identifier)
            .collect();
        assert_eq!(ids, [0, 1, 2, 3, 4, 1000, 1002, 1003, 1004, 1005]);
        let m2 = rc.mode(2).unwrap();
        assert_eq!(m2.m_value, m_value::MILLER_4);
        assert_eq!(m2.forward_link_modulation, forward_link_modulation::PR_ASK);
        assert_eq!(
            m2.spectral_mask_indicator,
            spectral_mask::DENSE_INTERROGATOR
        );
        assert!((m2.divide_ratio() - 64.0 / 3.0).abs() < 1e-12);
        assert!(rc.mode(5).is_none());
    }

    #[test]
    fn r420_capture_reencodes_byte_for_byte() {
        let (status, caps) = decode(BYTES).unwrap();
        let mut w = Vec::new();
        status.encode(&mut w);
        caps.encode_params(&mut w);
        assert_eq!(w, BYTES);
    }

    /// Offsets at which the capture's top-level parameters end: a prefix cut there is a
    /// complete, valid body with fewer capabilities (each is 0-1), so it must decode.
    fn top_level_boundaries() -> Vec<usize> {
        let mut r = Reader::new(BYTES, 0);
        let mut ends = Vec::new();
        while !r.is_empty() {
            r.raw_param().unwrap();
            ends.push(r.offset());
        }
        ends
    }

    #[test]
    fn every_strict_prefix_fails_or_is_a_shorter_valid_body() {
        let boundaries = top_level_boundaries();
        assert_eq!(boundaries.len(), 5); // LLRPStatus + 4 capabilities
        for len in 0..BYTES.len() {
            let prefix = &BYTES[..len];
            let res = decode(prefix);
            if boundaries.contains(&len) {
                let (status, caps) = res.unwrap_or_else(|e| panic!("prefix {len}: {e}"));
                let mut w = Vec::new();
                status.encode(&mut w);
                caps.encode_params(&mut w);
                assert_eq!(w, prefix);
            } else {
                assert!(res.is_err(), "prefix of {len} bytes decoded");
            }
        }
    }

    #[test]
    fn missing_mandatory_children_are_errors() {
        // A UHFC1G2RFModeTable with no entries.
        let e = decode_param::<UhfC1G2RfModeTable>(&[0x01, 0x48, 0x00, 0x04]).unwrap_err();
        assert_eq!(
            e.kind,
            DecodeErrorKind::MissingParameter("UHFC1G2RFModeTableEntry")
        );
        assert_eq!(e.path, ["UHFC1G2RFModeTable"]);
        // A GeneralDeviceCapabilities without GPIOCapabilities.
        let g = GeneralDeviceCapabilities {
            receive_sensitivity_table: vec![ReceiveSensitivityTableEntry::default()],
            per_antenna_air_protocols: vec![PerAntennaAirProtocol::default()],
            ..Default::default()
        };
        let mut w = encode_param(&g);
        let gpio = encode_param(&g.gpio_capabilities);
        let at = w.windows(gpio.len()).position(|s| s == gpio).unwrap();
        w.drain(at..at + gpio.len());
        let len = w.len() as u16;
        w[2..4].copy_from_slice(&len.to_be_bytes());
        let e = decode_param::<GeneralDeviceCapabilities>(&w).unwrap_err();
        assert_eq!(
            e.kind,
            DecodeErrorKind::MissingParameter("GPIOCapabilities")
        );
        // Duplicate C1G2LLRPCapabilities at top level.
        let c = encode_param(&C1G2LlrpCapabilities::default());
        let twice = [c.clone(), c].concat();
        let e = ReaderCapabilities::decode_params(&mut Reader::new(&twice, 0)).unwrap_err();
        assert_eq!(
            e.kind,
            DecodeErrorKind::DuplicateParameter("C1G2LLRPCapabilities")
        );
        assert_eq!(e.offset, 7);
    }

    #[test]
    fn reserved_bits_are_ignored() {
        // C1G2LLRPCapabilities with every reserved bit set decodes, and re-encodes them as 0.
        let p =
            decode_param::<C1G2LlrpCapabilities>(&[0x01, 0x47, 0x00, 0x07, 0x7f, 0, 2]).unwrap();
        assert_eq!(
            p,
            C1G2LlrpCapabilities {
                can_support_block_erase: false,
                can_support_block_write: true,
                max_num_select_filters_per_query: 2,
            }
        );
        assert_eq!(encode_param(&p), [0x01, 0x47, 0x00, 0x07, 0x40, 0, 2]);
    }

    fn round_trip<P: TlvParam + PartialEq + std::fmt::Debug>(p: &P) -> Result<(), TestCaseError> {
        let bytes = encode_param(p);
        let back = decode_param::<P>(&bytes).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(&back, p);
        Ok(())
    }

    proptest! {
        #[test]
        fn receive_sensitivity_table_entry_round_trips(p in receive_sensitivity_table_entry()) {
            round_trip(&p)?;
        }
        #[test]
        fn per_antenna_receive_sensitivity_range_round_trips(
            p in per_antenna_receive_sensitivity_range()
        ) {
            round_trip(&p)?;
        }
        #[test]
        fn per_antenna_air_protocol_round_trips(p in per_antenna_air_protocol()) {
            round_trip(&p)?;
        }
        #[test]
        fn gpio_capabilities_round_trips(p in gpio_capabilities()) {
            round_trip(&p)?;
        }
        #[test]
        fn general_device_capabilities_round_trips(p in general_device_capabilities()) {
            round_trip(&p)?;
        }
        #[test]
        fn llrp_capabilities_round_trips(p in llrp_capabilities()) {
            round_trip(&p)?;
        }
        #[test]
        fn transmit_power_level_table_entry_round_trips(p in transmit_power_level_table_entry()) {
            round_trip(&p)?;
        }
        #[test]
        fn frequency_hop_table_round_trips(p in frequency_hop_table()) {
            round_trip(&p)?;
        }
        #[test]
        fn fixed_frequency_table_round_trips(p in fixed_frequency_table()) {
            round_trip(&p)?;
        }
        #[test]
        fn frequency_information_round_trips(p in frequency_information()) {
            round_trip(&p)?;
        }
        #[test]
        fn uhf_c1g2_rf_mode_table_entry_round_trips(p in uhf_c1g2_rf_mode_table_entry()) {
            round_trip(&p)?;
        }
        #[test]
        fn uhf_c1g2_rf_mode_table_round_trips(p in uhf_c1g2_rf_mode_table()) {
            round_trip(&p)?;
        }
        #[test]
        fn uhf_band_capabilities_round_trips(p in uhf_band_capabilities()) {
            round_trip(&p)?;
        }
        #[test]
        fn regulatory_capabilities_round_trips(p in regulatory_capabilities()) {
            round_trip(&p)?;
        }
        #[test]
        fn c1g2_llrp_capabilities_round_trips(p in c1g2_llrp_capabilities()) {
            round_trip(&p)?;
        }
        #[test]
        fn reader_capabilities_round_trips(p in reader_capabilities()) {
            let mut w = Vec::new();
            p.encode_params(&mut w);
            let mut r = Reader::new(&w, 0);
            let back = ReaderCapabilities::decode_params(&mut r)
                .map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(r.is_empty());
            prop_assert_eq!(back, p);
        }
        #[test]
        fn power_index_for_dbm_is_the_highest_not_above(
            mut u in uhf_band_capabilities(), dbm in -400.0f64..400.0
        ) {
            for (k, e) in u.transmit_power_levels.iter_mut().enumerate() {
                e.index = k as u16 + 1; // unique indices, so power_dbm finds the chosen entry
            }
            match u.power_index_for_dbm(dbm) {
                Some(i) => {
                    let got = u.power_dbm(i).unwrap();
                    prop_assert!(got <= dbm);
                    prop_assert!(u.transmit_power_levels.iter().all(|e| e.dbm() > dbm || e.dbm() <= got));
                }
                None => prop_assert!(u.transmit_power_levels.iter().all(|e| e.dbm() > dbm)),
            }
        }
    }
}
