//! `tagsight decode` on real captured bytes, on its own pcaps, and on garbage.

mod common;

use std::f64::consts::TAU;

use common::*;
use serde_json::Value;

#[test]
fn decode_prints_45_reports_of_the_sllurp_stream() {
    let path = llrp_test_data("sllurp-ro-access-report-stream.bin");
    let out = tagsight(&["decode", path.to_str().unwrap()]);
    assert_success(&out, "tagsight decode");
    let lines = json_lines(&out);
    assert_eq!(lines.len(), 45);
    for (i, m) in lines.iter().enumerate() {
        assert_eq!(m["type"], "RO_ACCESS_REPORT", "message {i}: {m}");
        assert_eq!(m["type_num"], 61);
        assert_eq!(m["version"], 1);
        let reports = m["body"]["tag_reports"].as_array().unwrap();
        assert_eq!(reports.len(), 1, "message {i}");
        // EPC-96 mostly; one report carries its EPC as EPCData. Either way, hex.
        let epc = &reports[0]["epc"];
        let (hex, bits) = match epc.get("Epc96") {
            Some(e) => (e.as_str().unwrap(), 96),
            None => (
                epc["EpcData"]["bytes"].as_str().unwrap(),
                epc["EpcData"]["bits"].as_u64().unwrap(),
            ),
        };
        assert_eq!(hex.len() as u64, bits.div_ceil(8) * 2, "message {i}: {epc}");
        assert!(hex.bytes().all(|b| b.is_ascii_hexdigit()), "{hex}");
    }
    // The whole file, message lengths back to back.
    let total: u64 = lines.iter().map(|m| m["len"].as_u64().unwrap()).sum();
    assert_eq!(total, std::fs::metadata(&path).unwrap().len());
}

/// The Impinj custom parameter `name` of a decoded TagReportData.
fn custom(tag: &Value, name: &str) -> Option<i64> {
    tag["custom"]
        .as_array()?
        .iter()
        .find_map(|c| c.get(name).and_then(Value::as_i64))
}

#[test]
fn decode_of_the_inventory_pcap_yields_the_reads_inventory_printed() {
    let dir = tempfile::tempdir().unwrap();
    let run = inventory_with_pcap(dir.path(), 40);
    let out = tagsight(&["decode", run.pcap.to_str().unwrap()]);
    assert_success(&out, "tagsight decode");
    let lines = json_lines(&out);
    assert!(
        lines.iter().all(|l| l.get("error").is_none()),
        "error lines"
    );
    assert!(lines
        .iter()
        .all(|l| l["stream"] == 0 && l["ts_ns"].is_i64()));
    let first = &lines[0];
    assert_eq!(first["type"], "READER_EVENT_NOTIFICATION");
    assert_eq!(first["direction"], "from_reader");
    let tags: Vec<&Value> = lines
        .iter()
        .filter(|l| l["type"] == "RO_ACCESS_REPORT")
        .inspect(|l| assert_eq!(l["direction"], "from_reader"))
        .flat_map(|l| l["body"]["tag_reports"].as_array().unwrap())
        .collect();
    assert!(tags.len() >= 40, "{} tag reports", tags.len());
    for (i, (r, t)) in run.reads.iter().zip(&tags).enumerate() {
        assert_eq!(r["epc"], t["epc"]["Epc96"], "read {i}");
        assert_eq!(r["antenna"], t["antenna_id"], "read {i}");
        assert_eq!(r["channel_index"], t["channel_index"], "read {i}");
        assert_eq!(r["first_seen_utc_us"], t["first_seen_utc"], "read {i}");
        let phase_raw = custom(t, "ImpinjRfPhaseAngle").unwrap();
        let phase = r["phase_rad"].as_f64().unwrap();
        assert_eq!((phase * 4096.0 / TAU).round() as i64, phase_raw, "read {i}");
        let rssi = custom(t, "ImpinjPeakRssi").unwrap();
        assert_eq!(
            (r["rssi_dbm"].as_f64().unwrap() * 100.0).round() as i64,
            rssi
        );
        let doppler = custom(t, "ImpinjRfDopplerFrequency").unwrap();
        assert_eq!(r["doppler_hz"].as_f64().unwrap(), doppler as f64 / 16.0);
    }
}

/// Deterministic noise (xorshift64), so a failure can be reproduced.
fn noise(seed: u64, n: usize) -> Vec<u8> {
    let mut x = seed;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect()
}

/// Runs decode on `bytes`; checks it did not panic and that whatever it printed is JSON.
fn decode_bytes(bytes: &[u8]) -> (Option<i32>, Vec<Value>, String) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("input.bin");
    std::fs::write(&path, bytes).unwrap();
    let out = tagsight(&["decode", path.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_ne!(out.status.code(), Some(101), "panicked:\n{stderr}");
    assert!(out.status.code().is_some(), "killed by a signal:\n{stderr}");
    (out.status.code(), json_lines(&out), stderr)
}

#[test]
fn decode_of_random_bytes_gives_an_error_line_not_a_panic() {
    for seed in 1..=20 {
        let (code, lines, stderr) = decode_bytes(&noise(seed, 4096));
        assert_eq!(code, Some(0), "seed {seed}: {stderr}");
        // Noise cannot frame for long: the output ends with an error line.
        let last = lines
            .last()
            .unwrap_or_else(|| panic!("seed {seed}: no output"));
        assert!(last["error"].is_string(), "seed {seed}: {last}");
        assert!(last["offset"].is_u64() && last["path"].is_array());
    }
}

#[test]
fn decode_of_a_capture_header_then_noise_fails_cleanly() {
    for (seed, magic) in [
        [0xd4, 0xc3, 0xb2, 0xa1],
        [0xa1, 0xb2, 0xc3, 0xd4],
        [0x0a, 0x0d, 0x0d, 0x0a],
    ]
    .into_iter()
    .enumerate()
    {
        let mut bytes = magic.to_vec();
        bytes.extend(noise(seed as u64 + 100, 2048));
        let (code, _, stderr) = decode_bytes(&bytes);
        // Either a clean error naming the file, or decoded lines (all JSON, checked above).
        if code != Some(0) {
            assert_eq!(code, Some(1));
            assert!(stderr.contains("tagsight: error:"), "{stderr}");
        }
    }
}

#[test]
fn decode_of_a_cut_stream_ends_with_a_truncation_line() {
    let path = llrp_test_data("sllurp-ro-access-report-stream.bin");
    let bytes = std::fs::read(path).unwrap();
    let (code, lines, _) = decode_bytes(&bytes[..1000]);
    assert_eq!(code, Some(0));
    let (last, messages) = lines.split_last().unwrap();
    assert!(messages.iter().all(|m| m["type"] == "RO_ACCESS_REPORT"));
    assert!(
        last["error"].as_str().unwrap().contains("truncated"),
        "{last}"
    );
    let consumed: u64 = messages.iter().map(|m| m["len"].as_u64().unwrap()).sum();
    assert_eq!(last["stream_offset"].as_u64(), Some(consumed));
}

#[test]
fn decode_of_a_missing_file_fails_cleanly() {
    let out = tagsight(&["decode", "/nonexistent/tagsight-input"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cannot read /nonexistent/tagsight-input"),
        "{err}"
    );
}

/// A path whose length reads 0 (a device, a FIFO) is read through the size cap, not by its
/// length: `/dev/zero` is refused as too large instead of growing without bound.
#[test]
fn an_endless_input_is_refused_at_the_size_cap() {
    let out = tagsight(&["decode", "/dev/zero"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("/dev/zero"), "{err}");
    assert!(out.stdout.is_empty());
}
