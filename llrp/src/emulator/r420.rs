//! What the emulated reader says about itself: the capabilities of the Impinj R420 in
//! `llrp/tests/data/r420-edgex/` (vendor 25882, model 2001002, firmware 5.14.0.240,
//! 4 antennas, its receive-sensitivity, power and mode tables), with the hop table of the
//! region the emulator is set to: China 920–925 MHz (16 channels in sequence) or FCC (50
//! channels in the pseudo-random order recovered from a real R420, see
//! `shared/docs/impinj-llrp-notes.md`, "Hopping (FCC)").

use crate::params::capabilities::{
    C1G2LlrpCapabilities, FrequencyHopTable, FrequencyInformation, GeneralDeviceCapabilities,
    GpioCapabilities, LlrpCapabilities, PerAntennaAirProtocol, ReaderCapabilities,
    ReceiveSensitivityTableEntry, RegulatoryCapabilities, TransmitPowerLevelTableEntry,
    UhfBandCapabilities, UhfC1G2RfModeTable, UhfC1G2RfModeTableEntry,
};
use crate::params::custom::IMPINJ_VENDOR_ID;

/// Impinj's model number of the Speedway R420.
pub const R420_MODEL: u32 = 2_001_002;
/// Firmware version string of the captured reader.
pub const R420_FIRMWARE: &str = "5.14.0.240";

/// First China channel, kHz (thesis Sec. 3.3.1: "920.625~924.375 MHz with 250kHz frequency
/// spacing"; R420 notes "Frequencies").
pub const CHINA_FIRST_KHZ: u32 = 920_625;
/// China channel spacing, kHz (thesis Sec. 3.3.1).
pub const CHINA_SPACING_KHZ: u32 = 250;
/// Number of China channels (thesis Sec. 3.3.1: "16 frequency channels").
pub const CHINA_CHANNELS: usize = 16;
/// China dwell per channel, µs (thesis Sec. 3.3.1: "about 2 seconds", hopping in sequence).
pub const CHINA_DWELL_US: u64 = 2_000_000;
/// FCC dwell per channel, µs (R420 notes, "Hopping (FCC)": 0.204 s).
pub const FCC_DWELL_US: u64 = 204_000;

/// The regulatory region, which fixes the hop table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Region {
    /// China 920–925 MHz: 16 channels 920.625–924.375 MHz, 250 kHz apart, hopped in sequence
    /// with ~2 s dwell (the thesis' setup).
    #[default]
    China,
    /// FCC part 15.247: 50 channels 902.75–927.25 MHz, pseudo-random order, ~0.2 s dwell.
    Fcc,
    /// One fixed frequency, kHz (the thesis' orientation experiments use 920.625 MHz, Sec. 5.7).
    Fixed {
        /// The frequency, kHz.
        khz: u32,
    },
}

impl Region {
    /// The hop table, kHz, in ChannelIndex order.
    pub fn hop_table_khz(self) -> Vec<u32> {
        match self {
            Region::China => (0..CHINA_CHANNELS as u32)
                .map(|i| CHINA_FIRST_KHZ + CHINA_SPACING_KHZ * i)
                .collect(),
            Region::Fcc => FCC_HOP_ORDER_KHZ.to_vec(),
            Region::Fixed { khz } => vec![khz],
        }
    }

    /// Channel dwell time, µs: ~2 s in China (thesis Sec. 3.3.1 observation), 0.204 s in the
    /// FCC region (measured on a real R420, R420 notes).
    pub fn dwell_us(self) -> u64 {
        match self {
            Region::China => CHINA_DWELL_US,
            Region::Fcc => FCC_DWELL_US,
            Region::Fixed { .. } => u64::MAX,
        }
    }

    /// ISO 3166 numeric country code reported in RegulatoryCapabilities.
    pub fn country_code(self) -> u16 {
        match self {
            Region::China | Region::Fixed { .. } => 156,
            Region::Fcc => 840,
        }
    }

    /// LLRP CommunicationsStandard: 1 = US FCC Part 15; LLRP 1.0.1 has no value for China,
    /// so 0 (unspecified).
    pub fn communications_standard(self) -> u16 {
        match self {
            Region::China | Region::Fixed { .. } => 0,
            Region::Fcc => 1,
        }
    }
}

/// FCC hop order recovered from a real R420's reads (R420 notes, "Hopping (FCC)"), kHz.
pub const FCC_HOP_ORDER_KHZ: [u32; 50] = [
    919_250, 912_250, 924_250, 907_750, 904_750, 926_250, 923_750, 913_250, 905_750, 910_750,
    909_750, 902_750, 905_250, 924_750, 915_750, 916_250, 922_750, 906_750, 926_750, 916_750,
    908_250, 917_750, 910_250, 921_750, 920_250, 903_750, 917_250, 920_750, 911_750, 907_250,
    914_750, 906_250, 925_750, 913_750, 918_250, 927_250, 921_250, 903_250, 904_250, 919_750,
    911_250, 912_750, 909_250, 914_250, 925_250, 908_750, 922_250, 918_750, 923_250, 915_250,
];

/// The R420's UHF C1G2 mode table as the captured reader reports it:
/// (ModeIdentifier, DR 64/3, M, forward modulation, spectral mask, BDR, PIE, min/max Tari).
type ModeRow = (u32, bool, u8, u8, u8, u32, u32, u32);
const MODES: [ModeRow; 10] = [
    (0, true, 0, 2, 2, 640_000, 1500, 6250),    // Max Throughput
    (1, true, 1, 2, 2, 640_000, 1500, 6250),    // Hybrid
    (2, true, 2, 0, 3, 274_000, 2000, 20000),   // Dense Reader M4
    (3, true, 3, 0, 3, 170_600, 2000, 20000),   // Dense Reader M8
    (4, true, 2, 0, 2, 640_000, 1500, 7140),    // Max Miller
    (1000, false, 0, 0, 0, 40_000, 1500, 6250), // AutoSet Dense Reader
    (1002, false, 0, 0, 0, 40_000, 1500, 6250), // AutoSet Static
    (1003, false, 0, 0, 0, 40_000, 1500, 6250), // AutoSet Static Fast
    (1004, false, 0, 0, 0, 40_000, 1500, 6250), // AutoSet Static DRM
    (1005, false, 0, 0, 0, 40_000, 1500, 6250),
];

/// The capabilities an R420 with `antennas` ports in `region` reports.
pub fn r420_capabilities(region: Region, antennas: u16) -> ReaderCapabilities {
    // Receive sensitivity table: index 1 = 0 dB, then 10..=50 dB (42 entries, as captured).
    let mut receive_sensitivity_table = vec![ReceiveSensitivityTableEntry {
        index: 1,
        receive_sensitivity_value: 0,
    }];
    receive_sensitivity_table.extend((2u16..=42).map(|i| ReceiveSensitivityTableEntry {
        index: i,
        receive_sensitivity_value: (i + 8) as i16,
    }));
    let general = GeneralDeviceCapabilities {
        max_number_of_antenna_supported: antennas,
        can_set_antenna_properties: false,
        has_utc_clock_capability: true,
        device_manufacturer_name: IMPINJ_VENDOR_ID,
        model_name: R420_MODEL,
        firmware_version: R420_FIRMWARE.to_owned(),
        receive_sensitivity_table,
        gpio_capabilities: GpioCapabilities {
            num_gpis: 4,
            num_gpos: 4,
        },
        per_antenna_air_protocols: (1..=antennas)
            .map(|a| PerAntennaAirProtocol {
                antenna_id: a,
                protocol_ids: vec![1],
            })
            .collect(),
        ..Default::default()
    };
    let llrp = LlrpCapabilities {
        can_do_rf_survey: false,
        can_report_buffer_fill_warning: true,
        supports_client_request_op_spec: false,
        can_do_tag_inventory_state_aware_singulation: false,
        supports_event_and_report_holding: true,
        max_priority_level_supported: 1,
        client_request_op_spec_timeout_ms: 0,
        max_num_ro_specs: 1,
        max_num_specs_per_ro_spec: 32,
        max_num_inventory_parameter_specs_per_ai_spec: 1,
        max_num_access_specs: 1508,
        max_num_op_specs_per_access_spec: 8,
    };
    // Transmit power: 10.00 to 30.00 dBm in 0.25 dB steps, indices 1..=81 (as captured).
    let transmit_power_levels = (1u16..=81)
        .map(|i| TransmitPowerLevelTableEntry {
            index: i,
            transmit_power_value: 1000 + 25 * (i as i16 - 1),
        })
        .collect();
    let entries = MODES
        .iter()
        .map(
            |&(id, dr, m, fwd, mask, bdr, pie, tari)| UhfC1G2RfModeTableEntry {
                mode_identifier: id,
                divide_ratio_64_3: dr,
                epc_hag_tc_conformance: false,
                m_value: m,
                forward_link_modulation: fwd,
                spectral_mask_indicator: mask,
                bdr_value: bdr,
                pie_value: pie,
                min_tari_ns: tari,
                max_tari_ns: tari,
                step_tari_ns: 0,
            },
        )
        .collect();
    let band = UhfBandCapabilities {
        transmit_power_levels,
        frequency_information: FrequencyInformation {
            hopping: true,
            hop_tables: vec![FrequencyHopTable {
                hop_table_id: 1,
                frequencies_khz: region.hop_table_khz(),
            }],
            ..Default::default()
        },
        c1g2_rf_mode_table: UhfC1G2RfModeTable {
            entries,
            ..Default::default()
        },
        ..Default::default()
    };
    ReaderCapabilities {
        general: Some(general),
        llrp: Some(llrp),
        regulatory: Some(RegulatoryCapabilities {
            country_code: region.country_code(),
            communications_standard: region.communications_standard(),
            uhf_band_capabilities: Some(band),
            ..Default::default()
        }),
        c1g2: Some(C1G2LlrpCapabilities {
            can_support_block_erase: false,
            can_support_block_write: true,
            max_num_select_filters_per_query: 2,
        }),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn china_table_is_the_thesis_band() {
        let t = Region::China.hop_table_khz();
        assert_eq!(t.len(), 16);
        assert_eq!(t[0], 920_625);
        assert_eq!(t[15], 924_375);
    }

    #[test]
    fn fcc_table_holds_each_channel_once() {
        let mut t = Region::Fcc.hop_table_khz();
        t.sort_unstable();
        let expected: Vec<u32> = (0..50).map(|i| 902_750 + 500 * i).collect();
        assert_eq!(t, expected);
    }
}
