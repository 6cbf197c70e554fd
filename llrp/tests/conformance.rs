//! Bytes from real readers (`llrp/tests/data/`) decode, field by field, to the values
//! an independent decoder (the EdgeX LLRP device service) recorded beside them, and re-encode
//! to the same bytes. The sllurp stream yields exactly 45 reads whatever the TCP chunking.

use std::path::PathBuf;

use bytes::BytesMut;
use llrp::framer::LlrpCodec;
use llrp::message::{msg_type, with_header};
use llrp::params::report::{EpcParam, TagReportData};
use llrp::{Message, MessageBody};
use proptest::prelude::*;
use serde_json::Value;
use tokio_util::codec::Decoder;

/// A file of `llrp/tests/data/` (sources and licences in its README).
fn test_data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

fn read(rel: &str) -> Vec<u8> {
    std::fs::read(test_data(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn json(rel: &str) -> Value {
    serde_json::from_slice(&read(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// Decodes a header-less body from the capture as a message of type `ty`, and checks that
/// re-encoding reproduces it.
fn decode_body(ty: u16, rel: &str) -> Message {
    let body = read(rel);
    let bytes = with_header(ty, 77, &body);
    let m = Message::decode(&bytes).unwrap_or_else(|e| panic!("{rel}: {e}"));
    assert_eq!(m.id, 77);
    assert_eq!(m.encode(), bytes, "{rel}: re-encoding changed the bytes");
    m
}

fn base64(s: &str) -> Vec<u8> {
    const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = Vec::new();
    let (mut acc, mut bits) = (0u32, 0);
    for c in s.bytes().filter(|&c| c != b'=') {
        let v = ALPHABET.iter().position(|&a| a == c).expect("base64 digit") as u32;
        acc = (acc << 6) | v;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    out
}

fn opt_u64(v: &Value) -> Option<u64> {
    v.as_u64()
}

/// Checks one TagReportData against the EdgeX JSON: every field it names, null meaning absent.
fn check_tag_report(t: &TagReportData, j: &Value, what: &str) {
    match (&t.epc, &j["EPC96"]["EPC"], &j["EPCData"]) {
        (EpcParam::Epc96(b), Value::String(s), d) => {
            assert_eq!(b.to_vec(), base64(s), "{what}: EPC-96");
            assert!(d["EPC"].is_null(), "{what}: EPCData absent");
        }
        (EpcParam::EpcData { bits, bytes }, _, d) => {
            assert_eq!(
                u64::from(*bits),
                d["EPCNumBits"].as_u64().unwrap(),
                "{what}: EPC bits"
            );
            assert_eq!(
                *bytes,
                base64(d["EPC"].as_str().unwrap()),
                "{what}: EPCData"
            );
        }
        (e, j, _) => panic!("{what}: EPC {e:?} vs {j}"),
    }
    let pairs: [(&str, Option<u64>); 16] = [
        ("ROSpecID", t.rospec_id.map(u64::from)),
        ("SpecIndex", t.spec_index.map(u64::from)),
        (
            "InventoryParameterSpecID",
            t.inventory_parameter_spec_id.map(u64::from),
        ),
        ("AntennaID", t.antenna_id.map(u64::from)),
        ("ChannelIndex", t.channel_index.map(u64::from)),
        ("FirstSeenUTC", t.first_seen_utc),
        ("FirstSeenUptime", t.first_seen_uptime),
        ("LastSeenUTC", t.last_seen_utc),
        ("LastSeenUptime", t.last_seen_uptime),
        ("TagSeenCount", t.tag_seen_count.map(u64::from)),
        ("C1G2PC", t.c1g2_pc.map(u64::from)),
        ("C1G2XPCW1", t.c1g2_xpc_w1.map(u64::from)),
        ("C1G2XPCW2", t.c1g2_xpc_w2.map(u64::from)),
        ("C1G2CRC", t.c1g2_crc.map(u64::from)),
        ("AccessSpecID", t.access_spec_id.map(u64::from)),
        ("PeakRSSI", None), // signed: checked below
    ];
    for (key, ours) in pairs.iter().take(15) {
        assert_eq!(*ours, opt_u64(&j[*key]), "{what}: {key}");
    }
    assert_eq!(
        t.peak_rssi.map(i64::from),
        j["PeakRSSI"].as_i64(),
        "{what}: PeakRSSI"
    );
    // No access specs ran, no custom parameters were reported.
    for key in [
        "C1G2ReadOpSpecResult",
        "C1G2WriteOpSpecResult",
        "C1G2KillOpSpecResult",
        "C1G2LockOpSpecResult",
        "C1G2BlockEraseOpSpecResult",
        "C1G2BlockWriteOpSpecResult",
        "ClientRequestOpSpecResult",
        "Custom",
    ] {
        assert!(
            j[key].is_null(),
            "{what}: {key} expected null in the capture"
        );
    }
    assert!(t.op_spec_results.is_empty() && t.custom.is_empty() && t.extra.is_empty());
}

#[test]
fn r420_ro_access_reports_match_the_independent_decoder() {
    for n in 1..=9 {
        let rel = format!("r420-edgex/roAccessReports/ROAccessReport-{n:03}");
        let m = decode_body(msg_type::RO_ACCESS_REPORT, &format!("{rel}.bytes"));
        let j = json(&format!("{rel}.json"));
        let MessageBody::RoAccessReport {
            tag_reports,
            rf_survey_reports,
            custom,
        } = &m.body
        else {
            panic!("{rel}: {:?}", m.body)
        };
        let jt = j["TagReportData"].as_array().expect("TagReportData list");
        assert_eq!(tag_reports.len(), jt.len(), "{rel}");
        for (t, jt) in tag_reports.iter().zip(jt) {
            check_tag_report(t, jt, &rel);
        }
        assert!(j["RFSurveyReportData"].is_null() && rf_survey_reports.is_empty());
        assert!(j["Custom"].is_null() && custom.is_empty());
        // The fast path reads the same values.
        let bytes = m.encode();
        let mut reads = Vec::new();
        llrp::fast::decode_ro_access_report(&bytes, &[], &mut reads).unwrap();
        assert_eq!(reads.len(), 1);
        assert_eq!(reads[0].epc.as_bytes(), tag_reports[0].epc.bytes());
        assert_eq!(reads[0].rssi_dbm, tag_reports[0].peak_rssi.map(f64::from));
        assert_eq!(reads[0].first_seen_utc_us, tag_reports[0].first_seen_utc);
    }
}

fn check_status(status: &llrp::params::LlrpStatus, j: &Value, what: &str) {
    assert_eq!(
        u64::from(status.status_code),
        j["Status"].as_u64().unwrap(),
        "{what}"
    );
    assert_eq!(
        status.error_description,
        j["ErrorDescription"].as_str().unwrap(),
        "{what}"
    );
    assert_eq!(
        status.field_error.is_none(),
        j["FieldError"].is_null(),
        "{what}"
    );
    assert_eq!(
        status.parameter_error.is_none(),
        j["ParameterError"].is_null(),
        "{what}"
    );
}

#[test]
fn r420_simple_responses_match_the_independent_decoder() {
    let m = decode_body(
        msg_type::CLOSE_CONNECTION_RESPONSE,
        "r420-edgex/CloseConnectionResponse-000.bytes",
    );
    let j = json("r420-edgex/CloseConnectionResponse-000.json");
    let MessageBody::CloseConnectionResponse(s) = &m.body else {
        panic!("{:?}", m.body)
    };
    check_status(s, &j["LLRPStatus"], "CloseConnectionResponse");

    let m = decode_body(
        msg_type::GET_ACCESSSPECS_RESPONSE,
        "r420-edgex/GetAccessSpecsResponse-000.bytes",
    );
    let j = json("r420-edgex/GetAccessSpecsResponse-000.json");
    let MessageBody::GetAccessSpecsResponse {
        status,
        access_specs,
    } = &m.body
    else {
        panic!("{:?}", m.body)
    };
    check_status(status, &j["LLRPStatus"], "GetAccessSpecsResponse");
    assert!(j["AccessSpecs"].is_null() && access_specs.is_empty());

    let m = decode_body(
        msg_type::GET_ROSPECS_RESPONSE,
        "r420-edgex/GetROSpecsResponse-000.bytes",
    );
    let j = json("r420-edgex/GetROSpecsResponse-000.json");
    let MessageBody::GetRoSpecsResponse { status, rospecs } = &m.body else {
        panic!("{:?}", m.body)
    };
    check_status(status, &j["LLRPStatus"], "GetROSpecsResponse");
    assert!(j["ROSpecs"].is_null() && rospecs.is_empty());
}

#[test]
fn r420_connection_close_event_matches_the_independent_decoder() {
    let m = decode_body(
        msg_type::READER_EVENT_NOTIFICATION,
        "r420-edgex/ReaderEventNotification-000.bytes",
    );
    let j = &json("r420-edgex/ReaderEventNotification-000.json")["ReaderEventNotificationData"];
    let MessageBody::ReaderEventNotification(d) = &m.body else {
        panic!("{:?}", m.body)
    };
    assert_eq!(
        d.timestamp,
        llrp::params::Timestamp::Utc(j["UTCTimestamp"].as_u64().unwrap())
    );
    // The JSON's "Uptime": 0 is its zero value for an absent Uptime: the bytes carry a
    // UTCTimestamp only (the standard allows one or the other).
    assert_eq!(j["Uptime"].as_u64(), Some(0));
    let present = [
        ("HoppingEvent", d.hopping.is_some()),
        ("GPIEvent", d.gpi.is_some()),
        ("ROSpecEvent", d.rospec.is_some()),
        (
            "ReportBufferLevelWarningEvent",
            d.report_buffer_level_warning.is_some(),
        ),
        (
            "ReportBufferOverflowErrorEvent",
            d.report_buffer_overflow_error.is_some(),
        ),
        ("ReaderExceptionEvent", d.reader_exception.is_some()),
        ("RFSurveyEvent", d.rf_survey.is_some()),
        ("AISpecEvent", d.aispec.is_some()),
        ("AntennaEvent", d.antenna.is_some()),
        ("ConnectionAttemptEvent", d.connection_attempt.is_some()),
        ("ConnectionCloseEvent", d.connection_close.is_some()),
        ("Custom", !d.custom.is_empty()),
    ];
    for (key, ours) in present {
        assert_eq!(ours, !j[key].is_null(), "{key}");
    }
    assert!(j["SpecLoopEvent"].is_null() && d.extra.is_empty());
}

#[test]
fn r420_capabilities_and_config_responses_decode_as_messages() {
    // Field-by-field checks of these two live beside the parameter code (params/capabilities.rs
    // and params/config.rs); here: the whole message, and the values a client relies on.
    let m = decode_body(
        msg_type::GET_READER_CAPABILITIES_RESPONSE,
        "r420-edgex/GetReaderCapabilitiesResponse-000.bytes",
    );
    let j = json("r420-edgex/GetReaderCapabilitiesResponse-000.json");
    let MessageBody::GetReaderCapabilitiesResponse {
        status,
        capabilities,
    } = &m.body
    else {
        panic!("{:?}", m.body)
    };
    check_status(status, &j["LLRPStatus"], "capabilities");
    let g = capabilities.general.as_ref().unwrap();
    assert_eq!(
        u64::from(g.device_manufacturer_name),
        j["GeneralDeviceCapabilities"]["DeviceManufacturer"]
            .as_u64()
            .unwrap()
    );
    assert_eq!(
        u64::from(g.model_name),
        j["GeneralDeviceCapabilities"]["Model"].as_u64().unwrap()
    );
    let band = capabilities
        .regulatory
        .as_ref()
        .unwrap()
        .uhf_band_capabilities
        .as_ref()
        .unwrap();
    let jt = &j["RegulatoryCapabilities"]["UHFBandCapabilities"]["FrequencyInformation"]
        ["FrequencyHopTables"][0];
    let freqs: Vec<u64> = jt["Frequencies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let ours: Vec<u64> = band
        .hop_table(1)
        .unwrap()
        .frequencies_khz
        .iter()
        .map(|&f| u64::from(f))
        .collect();
    assert_eq!(ours, freqs);

    let m = decode_body(
        msg_type::GET_READER_CONFIG_RESPONSE,
        "r420-edgex/GetReaderConfigResponse-000.bytes",
    );
    let j = json("r420-edgex/GetReaderConfigResponse-000.json");
    let MessageBody::GetReaderConfigResponse { status, config } = &m.body else {
        panic!("{:?}", m.body)
    };
    check_status(status, &j["LLRPStatus"], "config");
    assert_eq!(config.antenna_configurations.len(), 4);
}

/// Feeds `data` to the framer in chunks of the given sizes (cycled) and returns the frames.
fn frame_in_chunks(data: &[u8], sizes: &[usize]) -> Vec<llrp::framer::Frame> {
    let mut codec = LlrpCodec::default();
    let mut buf = BytesMut::new();
    let mut frames = Vec::new();
    let mut at = 0;
    let mut i = 0;
    while at < data.len() {
        let n = sizes[i % sizes.len()].max(1).min(data.len() - at);
        buf.extend_from_slice(&data[at..at + n]);
        at += n;
        i += 1;
        while let Some(f) = codec.decode(&mut buf).unwrap() {
            frames.push(f);
        }
    }
    assert!(buf.is_empty(), "bytes left over");
    frames
}

fn reads_of(frames: &[llrp::framer::Frame]) -> Vec<llrp::TagRead> {
    let mut reads = Vec::new();
    for f in frames {
        llrp::fast::decode_ro_access_report(&f.bytes, &[], &mut reads).unwrap();
    }
    reads
}

#[test]
fn sllurp_stream_yields_45_reads_in_one_piece_and_byte_by_byte() {
    let data = read("sllurp-ro-access-report-stream.bin");
    assert_eq!(data.len(), 1991);
    for sizes in [vec![data.len()], vec![1]] {
        let frames = frame_in_chunks(&data, &sizes);
        assert_eq!(frames.len(), 45);
        let reads = reads_of(&frames);
        assert_eq!(reads.len(), 45);
        // Each holds an EPC, antenna, peak RSSI, first-seen timestamp and tag-seen count
        // (llrp/tests/data/README.md). The README says EPC-96, but one of the 45
        // carries a 144-bit EPC as EPCData (TLV 241): the bytes win.
        let lens: Vec<usize> = reads.iter().map(|r| r.epc.as_bytes().len()).collect();
        assert_eq!(lens.iter().filter(|&&n| n == 12).count(), 44);
        assert_eq!(lens.iter().filter(|&&n| n == 18).count(), 1);
        for r in &reads {
            assert!(r.antenna.is_some() && r.rssi_dbm.is_some());
            assert!(r.first_seen_utc_us.is_some() && r.tag_seen_count.is_some());
        }
        // And the full decoder agrees.
        for f in &frames {
            let m = f.decode().unwrap();
            assert!(
                matches!(&m.body, MessageBody::RoAccessReport { tag_reports, .. } if tag_reports.len() == 1)
            );
            assert_eq!(m.encode(), f.bytes.to_vec());
        }
    }
}

proptest! {
    #[test]
    fn sllurp_stream_yields_45_reads_whatever_the_chunking(
        sizes in proptest::collection::vec(1usize..300, 1..40)
    ) {
        let data = read("sllurp-ro-access-report-stream.bin");
        let whole = reads_of(&frame_in_chunks(&data, &[data.len()]));
        let chunked = reads_of(&frame_in_chunks(&data, &sizes));
        prop_assert_eq!(chunked.len(), 45);
        prop_assert_eq!(chunked, whole);
    }
}
