//! The replay source end to end: session directories built here, from a live emulator session
//! captured by the client's pcap tap, from hand-crafted captures and from a small MJPG video,
//! replayed through `tagsight::source::replay` and through `tagsight replay`.

mod common;

use std::net::SocketAddrV4;
use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use common::*;
use llrp::capture::{Direction, TcpCaptureWriter};
use llrp::client::{build_rospec, ClientConfig, InventorySettings, PcapTap, Session as Client};
use llrp::emulator::{
    r420_capabilities, EmulatorConfig, FieldContext, FieldRead, Region, SimpleField, TagField,
};
use llrp::message::{Message, MessageBody};
use llrp::params::capabilities::FrequencyHopTable;
use llrp::params::report::{EpcParam, TagReportData};
use llrp::params::status::LlrpStatus;
use llrp::TagRead;
use opencv::core::{Mat, Scalar, Size, CV_8UC3};
use opencv::prelude::*;
use opencv::videoio::VideoWriter;
use serde_json::Value;
use tagsight::source::replay::{
    pacing_sleep_ns, Manifest, ManualClock, Paced, ReplayError, ReplayOptions, Sample, Session,
    StopSignal, VideoMode,
};

// ---------------------------------------------------------------------------------------------
// Building sessions
// ---------------------------------------------------------------------------------------------

/// A [`SimpleField`] that produces only as many reads as its budget allows, so that a client
/// which reads exactly the budget has seen every read the capture holds.
struct Budgeted {
    inner: SimpleField,
    budget: Arc<AtomicUsize>,
}

impl TagField for Budgeted {
    fn advance(&mut self, ctx: &FieldContext<'_>, from: u64, to: u64, out: &mut Vec<FieldRead>) {
        let mut reads = Vec::new();
        self.inner.advance(ctx, from, to, &mut reads);
        let left = self.budget.load(Ordering::SeqCst);
        let n = reads.len().min(left);
        self.budget.store(left - n, Ordering::SeqCst);
        out.extend(reads.into_iter().take(n));
    }
}

/// The pcap of each connection, and the reads the client got on it.
struct Recorded {
    pcaps: Vec<Vec<u8>>,
    reads: Vec<Vec<TagRead>>,
}

/// Runs one client session per entry of `budgets` against an in-process emulator (5 tags),
/// each recorded by its own [`PcapTap`]; each session reads exactly its budget, then stops.
fn record(budgets: &[usize]) -> Recorded {
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let budget = Arc::new(AtomicUsize::new(0));
        let field = Budgeted {
            inner: SimpleField::new(5, 1, 2_800),
            budget: Arc::clone(&budget),
        };
        let emu = llrp::emulator::spawn("127.0.0.1:0", EmulatorConfig::default(), Box::new(field))
            .await
            .unwrap();
        let cfg = ClientConfig::new(emu.addr.to_string());
        let mut out = Recorded {
            pcaps: Vec::new(),
            reads: Vec::new(),
        };
        for &n in budgets {
            let tap = PcapTap::new(Vec::new());
            let mut client = Client::start(&cfg, Some(Box::new(tap.clone())))
                .await
                .unwrap();
            budget.store(n, Ordering::SeqCst);
            let mut reads = Vec::new();
            while reads.len() < n {
                client.next_reads(&mut reads).await.unwrap();
            }
            client.stop().await.unwrap();
            out.pcaps.push(tap.finish().unwrap().unwrap());
            out.reads.push(reads);
        }
        emu.shutdown().await;
        out
    })
}

/// The packet records of a classic pcap (after its 24-byte header), each with its 16-byte
/// record header.
fn records(pcap: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut at = 24;
    while at + 16 <= pcap.len() {
        let incl = u32::from_le_bytes(pcap[at + 8..at + 12].try_into().unwrap()) as usize;
        out.push(pcap[at..at + 16 + incl].to_vec());
        at += 16 + incl;
    }
    out
}

/// A classic pcap of `header`'s file header and `records`.
fn join_records(header: &[u8], records: &[Vec<u8>]) -> Vec<u8> {
    let mut out = header[..24].to_vec();
    for r in records {
        out.extend_from_slice(r);
    }
    out
}

/// TCP payload length of an Ethernet/IPv4 record written by `TcpCaptureWriter`.
fn payload_len(record: &[u8]) -> usize {
    let f = &record[16..];
    let ihl = usize::from(f[14] & 0x0f) * 4;
    let total = usize::from(u16::from_be_bytes([f[16], f[17]]));
    let doff = usize::from(f[14 + ihl + 12] >> 4) * 4;
    total - ihl - doff
}

/// A record with its capture time replaced.
fn retimed(record: &[u8], like: &[u8]) -> Vec<u8> {
    let mut r = record.to_vec();
    r[..8].copy_from_slice(&like[..8]);
    r
}

fn write_manifest(dir: &Path) {
    let m = Manifest::new(Some("test".into()), Some(1), 1_700_000_000_000_000_000);
    std::fs::write(dir.join("manifest.toml"), m.to_toml()).unwrap();
}

/// A session directory holding `pcap` as reader.pcap and a current manifest.
fn session_dir(pcap: &[u8]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("reader.pcap"), pcap).unwrap();
    write_manifest(dir.path());
    dir
}

fn reads_of(s: &Session) -> Vec<TagRead> {
    s.reads().iter().map(|r| r.read).collect()
}

const T0_S: u64 = 1_700_000_000;

fn at_ms(ms: u64) -> SystemTime {
    UNIX_EPOCH + Duration::from_secs(T0_S) + Duration::from_millis(ms)
}

fn tag(n: u8, antenna: u16, channel: u16, first_seen_ms: Option<u64>) -> TagReportData {
    let mut epc = [0x30, 0x08, 0x33, 0xb2, 0xdd, 0xd9, 0x01, 0x40, 0, 0, 0, 0];
    epc[11] = n;
    let mut t = TagReportData::new(EpcParam::Epc96(epc));
    t.antenna_id = Some(antenna);
    t.channel_index = Some(channel);
    t.rospec_id = Some(1);
    t.first_seen_utc = first_seen_ms.map(|ms| (T0_S * 1000 + ms) * 1000);
    t
}

fn report(tags: Vec<TagReportData>) -> Vec<u8> {
    Message::new(
        9,
        MessageBody::RoAccessReport {
            tag_reports: tags,
            rf_survey_reports: Vec::new(),
            custom: Vec::new(),
        },
    )
    .encode()
}

/// A capture crafted message by message: the capabilities (China table 1, plus a table 2 of
/// made-up frequencies when `two_tables`), an ADD_ROSPEC selecting `hop_table` (none: no
/// ADD_ROSPEC), then one RO_ACCESS_REPORT per entry of `reports` at its time (ms after T0).
fn crafted_pcap(two_tables: bool, hop_table: Option<u16>, reports: &[(u64, Vec<u8>)]) -> Vec<u8> {
    let client: SocketAddrV4 = "10.0.0.2:40000".parse().unwrap();
    let server: SocketAddrV4 = "10.0.0.1:5084".parse().unwrap();
    let mut caps = r420_capabilities(Region::China, 4);
    if two_tables {
        let tables = &mut caps
            .regulatory
            .as_mut()
            .unwrap()
            .uhf_band_capabilities
            .as_mut()
            .unwrap()
            .frequency_information
            .hop_tables;
        tables.push(FrequencyHopTable {
            hop_table_id: 2,
            frequencies_khz: (0..16).map(|i| 902_750 + 500 * i).collect(),
        });
    }
    let mut w = TcpCaptureWriter::new(Vec::new(), client, server).unwrap();
    w.handshake(at_ms(0)).unwrap();
    let caps_msg = Message::new(
        1,
        MessageBody::GetReaderCapabilitiesResponse {
            status: LlrpStatus::success(),
            capabilities: caps.clone(),
        },
    );
    w.record(Direction::ServerToClient, at_ms(1), &caps_msg.encode())
        .unwrap();
    if let Some(id) = hop_table {
        let settings = InventorySettings {
            hop_table_id: Some(id),
            ..InventorySettings::default()
        };
        let rospec = build_rospec(&settings, &caps).unwrap();
        let add = Message::new(2, MessageBody::AddRoSpec(rospec)).encode();
        w.record(Direction::ClientToServer, at_ms(2), &add).unwrap();
    }
    for (ms, bytes) in reports {
        w.record(Direction::ServerToClient, at_ms(*ms), bytes)
            .unwrap();
    }
    w.close(at_ms(10_000)).unwrap();
    w.into_inner()
}

// ---------------------------------------------------------------------------------------------
// (a)-(d): the RFID side
// ---------------------------------------------------------------------------------------------

#[test]
fn replay_of_a_captured_session_gives_exactly_the_reads_the_client_got() {
    let rec = record(&[40]);
    let dir = session_dir(&rec.pcaps[0]);
    let s = Session::open(dir.path()).unwrap();
    assert_eq!(reads_of(&s), rec.reads[0]);
    let st = s.rfid_stats();
    assert_eq!(
        (
            st.connections.len(),
            st.reconnects,
            st.gaps,
            st.skipped_bytes
        ),
        (1, 0, 0, 0)
    );
    assert_eq!(st.connections[0].hop_table_source, "rospec");
    assert!(s.reads().iter().all(|r| r.read.frequency_hz.is_some()));
    // Arrival is the capture time of the report: after the reader saw the tag, same clock here.
    for r in s.reads() {
        assert!(r.arrival_ns >= r.utc_ns() - 1_000_000_000, "{r:?}");
    }
}

#[test]
fn retransmissions_and_swapped_segments_decode_to_the_same_reads() {
    let rec = record(&[40]);
    let pcap = &rec.pcaps[0];
    let recs = records(pcap);
    let data: Vec<usize> = (0..recs.len())
        .filter(|&i| payload_len(&recs[i]) > 0)
        .collect();
    assert!(data.len() > 10, "{} data packets", data.len());
    let mut mutated = recs.clone();
    // Swap every other pair of neighbouring data packets.
    for pair in data.windows(2).step_by(4) {
        mutated.swap(pair[0], pair[1]);
    }
    // Retransmit every third data packet: a copy, captured later, after the next packet.
    let mut out = Vec::new();
    for (i, r) in mutated.iter().enumerate() {
        out.push(r.clone());
        if i >= 1 && data.contains(&(i - 1)) && (i - 1) % 3 == 0 {
            out.push(retimed(&mutated[i - 1], r));
        }
    }
    assert!(out.len() > recs.len());
    let dir = session_dir(&join_records(pcap, &out));
    let s = Session::open(dir.path()).unwrap();
    assert_eq!(reads_of(&s), rec.reads[0]);
    assert_eq!(s.rfid_stats().gaps, 0);
    assert_eq!(s.rfid_stats().skipped_bytes, 0);
}

#[test]
fn two_connections_in_one_pcap_are_a_reconnect_and_both_give_their_reads() {
    let rec = record(&[15, 10]);
    let mut recs = records(&rec.pcaps[0]);
    recs.extend(records(&rec.pcaps[1]));
    let dir = session_dir(&join_records(&rec.pcaps[0], &recs));
    let s = Session::open(dir.path()).unwrap();
    let expected: Vec<TagRead> = rec.reads.concat();
    assert_eq!(reads_of(&s), expected);
    let st = s.rfid_stats();
    assert_eq!(st.reconnects, 1);
    let per: Vec<u64> = st.connections.iter().map(|c| c.reads).collect();
    assert_eq!(per, [15, 10]);

    // The command's summary says the same.
    let out = tagsight(&["replay", dir.path().to_str().unwrap()]);
    assert_success(&out, "tagsight replay");
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["reads"], 25);
    assert_eq!(v["frames"], 0);
    assert_eq!(v["complete"], true);
    assert_eq!(v["rfid"]["reconnects"], 1);
    assert_eq!(v["rfid"]["gaps"], 0);
    assert_eq!(v["rfid"]["skipped_bytes"], 0);
    let by_epc = v["reads_by_epc"].as_object().unwrap();
    let total: u64 = by_epc.values().map(|e| e["reads"].as_u64().unwrap()).sum();
    assert_eq!(total, 25);
    for (epc, e) in by_epc {
        assert!(epc.starts_with("300833b2ddd90140"), "{epc}");
        let per_antenna: u64 = e["by_antenna"]
            .as_object()
            .unwrap()
            .values()
            .map(|n| n.as_u64().unwrap())
            .sum();
        assert_eq!(per_antenna, e["reads"].as_u64().unwrap());
    }
    let first = expected
        .iter()
        .filter_map(|r| r.first_seen_utc_us)
        .min()
        .unwrap();
    assert_eq!(
        v["time_span"]["first_ns"].as_i64(),
        Some(first as i64 * 1000)
    );
}

#[test]
fn a_pcap_cut_mid_record_ends_cleanly_with_a_count_of_what_was_lost() {
    let rec = record(&[40]);
    let pcap = &rec.pcaps[0];
    // Cut in the middle of the record of the last report-carrying data packet.
    let recs = records(pcap);
    let last_data = (0..recs.len())
        .rev()
        .find(|&i| payload_len(&recs[i]) > 60)
        .unwrap();
    let start: usize = 24 + recs[..last_data].iter().map(Vec::len).sum::<usize>();
    let cut = &pcap[..start + 16 + 40];
    let dir = session_dir(cut);
    let s = Session::open(dir.path()).unwrap();
    let got = reads_of(&s);
    assert!(got.len() < rec.reads[0].len());
    assert_eq!(got, rec.reads[0][..got.len()]);
    let st = s.rfid_stats();
    assert_eq!(st.truncated_at, Some(start));
    assert_eq!(st.truncated_bytes, 56);
}

#[test]
fn a_message_cut_by_the_end_of_the_capture_is_counted_not_fatal() {
    // One report of 200 reads (several TCP segments), the file cut after its second segment.
    let big = report((0..200).map(|i| tag(1, 1, 1, Some(100 + i))).collect());
    let small = report(vec![tag(2, 1, 1, Some(50))]);
    assert!(big.len() > 3 * llrp::capture::MSS);
    let pcap = crafted_pcap(false, Some(1), &[(50, small), (300, big.clone())]);
    let recs = records(&pcap);
    let first_big = recs
        .iter()
        .position(|r| r.windows(16).any(|w| w == &big[..16]))
        .unwrap();
    let cut = join_records(&pcap, &recs[..first_big + 2]);
    let s = Session::open(session_dir(&cut).path()).unwrap();
    assert_eq!(s.reads().len(), 1, "only the small report survives");
    let st = s.rfid_stats();
    assert_eq!(st.cut_messages, 1);
    assert_eq!(st.skipped_bytes, 2 * llrp::capture::MSS as u64);
    assert_eq!(st.truncated_at, None);
    assert!(
        st.problems[0].what.contains("cut short"),
        "{:?}",
        st.problems
    );
}

#[test]
fn frequencies_come_from_the_hop_table_the_rospec_selected() {
    let reports = [(100, report(vec![tag(1, 1, 3, Some(100))]))];
    let china_ch3 = 920_625_000 + 2 * 250_000;
    for (two, table, source, hz) in [
        (true, Some(2), "rospec", Some(902_750_000 + 2 * 500_000)),
        (true, Some(1), "rospec", Some(china_ch3)),
        (false, None, "capabilities", Some(china_ch3)),
    ] {
        let s = Session::open(session_dir(&crafted_pcap(two, table, &reports)).path()).unwrap();
        assert_eq!(s.reads()[0].read.frequency_hz, hz, "table {table:?}");
        assert_eq!(s.rfid_stats().connections[0].hop_table_source, source);
    }
}

#[test]
fn reads_are_ordered_by_first_seen_and_fall_back_to_arrival() {
    // Report at 100 ms holds a tag seen at 90 ms and one without a first-seen time; report at
    // 200 ms holds one seen at 80 ms (buffered by the reader).
    let pcap = crafted_pcap(
        false,
        Some(1),
        &[
            (
                100,
                report(vec![tag(1, 1, 1, Some(90)), tag(2, 1, 1, None)]),
            ),
            (200, report(vec![tag(3, 2, 1, Some(80))])),
        ],
    );
    let s = Session::open(session_dir(&pcap).path()).unwrap();
    let order: Vec<u8> = s
        .reads()
        .iter()
        .map(|r| r.read.epc.as_bytes()[11])
        .collect();
    assert_eq!(order, [3, 1, 2]);
    let ms = |ms: i64| (T0_S as i64 * 1000 + ms) * 1_000_000;
    assert_eq!(s.reads()[2].utc_ns(), ms(100), "arrival time");
    assert_eq!(s.reads()[2].arrival_ns, ms(100));
    assert_eq!(s.rfid_stats().reads_without_first_seen, 1);
}

// ---------------------------------------------------------------------------------------------
// Session layout, manifest and frames.csv errors
// ---------------------------------------------------------------------------------------------

fn open_err(dir: &Path) -> ReplayError {
    Session::open(dir).expect_err("open must fail")
}

#[test]
fn a_newer_manifest_format_is_refused_naming_the_key() {
    let dir = session_dir(&crafted_pcap(false, Some(1), &[]));
    let text = Manifest::new(None, None, 0).to_toml();
    let text = text.replace(
        &format!(
            "format_version = {}\nmin_reader_version = 1",
            tagsight::source::replay::manifest::FORMAT_VERSION
        ),
        "format_version = 9\nmin_reader_version = 9",
    );
    assert!(text.starts_with("format_version = 9\n"), "{text}");
    std::fs::write(dir.path().join("manifest.toml"), text).unwrap();
    let e = open_err(dir.path());
    assert!(
        matches!(
            e,
            ReplayError::UnsupportedFormat {
                key: "min_reader_version",
                found: 9,
                ..
            }
        ),
        "{e}"
    );
    let out = tagsight(&["replay", dir.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("manifest.toml: key `min_reader_version`"),
        "{err}"
    );
}

#[test]
fn a_missing_manifest_or_capture_is_a_layout_error() {
    let dir = tempfile::tempdir().unwrap();
    assert!(matches!(open_err(dir.path()), ReplayError::Layout { .. }));
    write_manifest(dir.path());
    let e = open_err(dir.path());
    assert!(e.to_string().contains("no capture"), "{e}");
    // Any *.pcapng works when it is the only capture.
    let pcap = crafted_pcap(false, Some(1), &[(5, report(vec![tag(1, 1, 1, Some(5))]))]);
    std::fs::write(dir.path().join("run-7.pcap"), &pcap).unwrap();
    assert_eq!(Session::open(dir.path()).unwrap().reads().len(), 1);
    std::fs::write(dir.path().join("other.pcapng"), &pcap).unwrap();
    assert!(open_err(dir.path())
        .to_string()
        .contains("several captures"));
}

#[test]
fn a_bad_capture_names_the_file() {
    let dir = session_dir(b"this is not a capture at all");
    let e = open_err(dir.path());
    assert!(matches!(e, ReplayError::Capture { .. }), "{e}");
    assert!(e.to_string().contains("reader.pcap"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// (e): video and frames.csv
// ---------------------------------------------------------------------------------------------

/// Writes `n` 64×48 MJPG frames (frame i a flat grey of 20·i) at 10 fps to `path`.
fn write_video(path: &Path, n: u32) {
    let fourcc = VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut w = VideoWriter::new(
        path.to_str().unwrap(),
        fourcc,
        10.0,
        Size::new(64, 48),
        true,
    )
    .unwrap();
    assert!(w.is_opened().unwrap(), "OpenCV cannot write MJPG AVI");
    for i in 0..n {
        let img = Mat::new_rows_cols_with_default(48, 64, CV_8UC3, Scalar::all(f64::from(20 * i)))
            .unwrap();
        w.write(&img).unwrap();
    }
    w.release().unwrap();
}

/// `frames.csv` text for frames at the given ms after T0.
fn frames_csv(ms: &[u64]) -> String {
    let mut s = String::from("frame_index,utc_ns\n");
    for (i, m) in ms.iter().enumerate() {
        s += &format!("{i},{}\n", (T0_S * 1000 + m) * 1_000_000);
    }
    s
}

/// A session with reads at 5, 15, ..., 95 ms (10 reads, one per report) and a 10-frame video
/// with frames at 0, 10, ..., 90 ms.
fn av_session() -> tempfile::TempDir {
    let reports: Vec<(u64, Vec<u8>)> = (0..10)
        .map(|i| (10 * i + 5, report(vec![tag(1, 1, 1, Some(10 * i + 5))])))
        .collect();
    let dir = session_dir(&crafted_pcap(false, Some(1), &reports));
    write_video(&dir.path().join("video.avi"), 10);
    let ms: Vec<u64> = (0..10).map(|i| 10 * i).collect();
    std::fs::write(dir.path().join("frames.csv"), frames_csv(&ms)).unwrap();
    dir
}

/// (kind, ms after T0, frame index or 0) of every sample.
fn timeline(s: &Session, opts: &ReplayOptions) -> Vec<(char, i64, u64)> {
    s.samples(opts)
        .unwrap()
        .map(|r| {
            let sample = r.unwrap();
            let ms = sample.utc_ns() / 1_000_000 - T0_S as i64 * 1000;
            match sample {
                Sample::Read(_) => ('r', ms, 0),
                Sample::Frame(f) => ('f', ms, f.index),
            }
        })
        .collect()
}

#[test]
fn reads_and_frames_come_out_interleaved_in_timestamp_order() {
    let dir = av_session();
    let s = Session::open(dir.path()).unwrap();
    assert_eq!(s.expected_frames(), Some(10));
    let got = timeline(&s, &ReplayOptions::default());
    let expected: Vec<(char, i64, u64)> = (0..10)
        .flat_map(|i| [('f', 10 * i as i64, i), ('r', 10 * i as i64 + 5, 0)])
        .collect();
    assert_eq!(got, expected);

    // Decoded frames carry their pixels; a summary's frames do not.
    let mut greys = Vec::new();
    for sample in s.samples(&ReplayOptions::default()).unwrap() {
        if let Sample::Frame(f) = sample.unwrap() {
            let img = f.image.expect("decoded");
            assert_eq!((img.cols(), img.rows()), (64, 48));
            greys.push(img.at_2d::<opencv::core::Vec3b>(24, 32).unwrap()[0]);
        }
    }
    for (i, g) in greys.iter().enumerate() {
        assert!((i32::from(*g) - 20 * i as i32).abs() <= 3, "frame {i}: {g}");
    }
    let opts = ReplayOptions {
        video: VideoMode::TimesOnly,
        fps: None,
    };
    for sample in s.samples(&opts).unwrap() {
        if let Sample::Frame(f) = sample.unwrap() {
            assert!(f.image.is_none());
        }
    }
    let skip = ReplayOptions {
        video: VideoMode::Skip,
        fps: None,
    };
    assert!(timeline(&s, &skip).iter().all(|(k, _, _)| *k == 'r'));
    assert_eq!(timeline(&s, &skip).len(), 10);
}

#[test]
fn without_frames_csv_frames_are_timed_by_the_frame_rate_from_the_first_read() {
    let dir = av_session();
    std::fs::remove_file(dir.path().join("frames.csv")).unwrap();
    let s = Session::open(dir.path()).unwrap();
    let frames = |fps| -> Vec<i64> {
        let opts = ReplayOptions {
            video: VideoMode::TimesOnly,
            fps,
        };
        timeline(&s, &opts)
            .into_iter()
            .filter(|(k, _, _)| *k == 'f')
            .map(|(_, ms, _)| ms)
            .collect()
    };
    // The video's 10 fps from the first read at 5 ms: 5, 105, ..., 905 ms.
    assert_eq!(
        frames(None),
        (0..10).map(|i| 5 + 100 * i).collect::<Vec<_>>()
    );
    assert_eq!(
        frames(Some(100.0)),
        (0..10).map(|i| 5 + 10 * i).collect::<Vec<_>>()
    );
}

/// The error replaying `dir` ends with.
fn replay_err(dir: &Path) -> ReplayError {
    let s = match Session::open(dir) {
        Ok(s) => s,
        Err(e) => return e,
    };
    let opts = ReplayOptions {
        video: VideoMode::TimesOnly,
        fps: None,
    };
    let r: Result<Vec<Sample>, ReplayError> = s.samples(&opts).unwrap().collect();
    r.expect_err("replay must fail")
}

#[test]
fn frames_csv_that_disagrees_with_the_video_is_an_error_naming_the_line() {
    let dir = av_session();
    let csv = dir.path().join("frames.csv");
    let cases: [(String, usize, &str); 4] = [
        (
            frames_csv(&(0..9).map(|i| 10 * i).collect::<Vec<_>>()),
            11,
            "no line for video frame 9",
        ),
        (
            frames_csv(&(0..11).map(|i| 10 * i).collect::<Vec<_>>()),
            12,
            "the video ends after 10",
        ),
        (frames_csv(&[0, 10, 10]), 4, "not after"),
        ("frame_index,utc_ns\n0,12x\n".into(), 2, "not an integer"),
    ];
    for (text, line, what) in cases {
        std::fs::write(&csv, &text).unwrap();
        match replay_err(dir.path()) {
            ReplayError::FramesCsv {
                line: l,
                expected,
                path,
            } => {
                assert_eq!(l, line, "{expected}");
                assert!(expected.contains(what), "{expected}");
                assert!(path.ends_with("frames.csv"));
            }
            other => panic!("{text:?}: {other}"),
        }
    }
    // Through the command: exit status 1, the file and line on stderr.
    std::fs::write(&csv, frames_csv(&[0, 10, 10])).unwrap();
    let out = tagsight(&["replay", dir.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("frames.csv: line 4:"), "{err}");
}

#[test]
fn a_truncated_video_is_an_error_naming_the_frame() {
    let dir = av_session();
    let video = dir.path().join("video.avi");
    let bytes = std::fs::read(&video).unwrap();
    // The last tenth (the index and the last frames) lost; the header still declares 10.
    std::fs::write(&video, &bytes[..bytes.len() * 9 / 10]).unwrap();
    match replay_err(dir.path()) {
        ReplayError::Video {
            frame,
            expected,
            path,
        } => {
            assert!((1..10).contains(&frame), "frame {frame}: {expected}");
            assert!(expected.contains("declares 10 frames"), "{expected}");
            assert!(path.ends_with("video.avi"));
        }
        other => panic!("{other}"),
    }
    // Half of it: not a video any more.
    std::fs::write(&video, &bytes[..bytes.len() / 2]).unwrap();
    assert!(matches!(
        open_err(dir.path()),
        ReplayError::Video { frame: 0, .. }
    ));
}

#[test]
fn frames_csv_without_a_video_is_a_layout_error() {
    let dir = av_session();
    std::fs::remove_file(dir.path().join("video.avi")).unwrap();
    assert!(matches!(open_err(dir.path()), ReplayError::Layout { .. }));
}

/// A `frames.csv` that is a dangling symbolic link or a FIFO is refused naming it (it was
/// passed over, and the frames re-timed from the frame rate, in silence); frame times a
/// century away from the reads are refused as another session's.
#[test]
fn a_frames_csv_that_is_no_file_or_far_from_the_reads_is_refused_naming_it() {
    let dir = av_session();
    let csv = dir.path().join("frames.csv");
    std::fs::remove_file(&csv).unwrap();
    std::os::unix::fs::symlink(dir.path().join("gone.csv"), &csv).unwrap();
    let e = open_err(dir.path()).to_string();
    assert!(e.contains("frames.csv is a symbolic link"), "{e}");
    std::fs::remove_file(&csv).unwrap();
    let st = Command::new("mkfifo").arg(&csv).status().unwrap();
    assert!(st.success());
    let e = open_err(dir.path()).to_string();
    assert!(e.contains("frames.csv is not a regular file"), "{e}");
    std::fs::remove_file(&csv).unwrap();
    // 100 years (in ms) after the reads.
    let century_ms = 100 * 365 * 86_400 * 1000;
    let ms: Vec<u64> = (0..10).map(|i| century_ms + 10 * i).collect();
    std::fs::write(&csv, frames_csv(&ms)).unwrap();
    let e = open_err(dir.path()).to_string();
    assert!(e.contains("away from the reads' arrival"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// (f): pacing and determinism
// ---------------------------------------------------------------------------------------------

#[test]
fn speed_two_waits_half_the_gaps_on_an_injected_clock() {
    let dir = av_session();
    let s = Session::open(dir.path()).unwrap();
    let clock = Arc::new(ManualClock::new(1_000));
    let paced = Paced::new(
        s.samples(&ReplayOptions::default()).unwrap(),
        Some(2.0),
        clock.clone(),
        StopSignal::new(),
    );
    let n = paced.map(Result::unwrap).count();
    assert_eq!(n, 20);
    // 20 samples 5 ms apart: the first at once, then 2.5 ms of wall time before each other.
    let sleeps = clock.sleeps();
    assert_eq!(sleeps, vec![2_500_000; 19]);
    assert_eq!(pacing_sleep_ns(0, 5_000_000, 0, 0, 0, 2.0), 2_500_000);
}

#[test]
fn a_raised_stop_ends_a_paced_replay() {
    let dir = av_session();
    let s = Session::open(dir.path()).unwrap();
    let stop = StopSignal::new();
    let clock = Arc::new(ManualClock::new(0));
    let mut paced = Paced::new(
        s.samples(&ReplayOptions::default()).unwrap(),
        Some(1.0),
        clock,
        Arc::clone(&stop),
    );
    assert!(paced.next().is_some());
    assert!(paced.next().is_some());
    stop.raise();
    assert!(paced.next().is_none());
    assert!(paced.was_stopped());
}

#[test]
fn replaying_twice_gives_identical_output() {
    let dir = av_session();
    let s = Session::open(dir.path()).unwrap();
    let opts = ReplayOptions::default();
    assert_eq!(timeline(&s, &opts), timeline(&s, &opts));
    let again = Session::open(dir.path()).unwrap();
    assert_eq!(s.reads(), again.reads());

    let run = || tagsight(&["replay", dir.path().to_str().unwrap()]);
    let (a, b) = (run(), run());
    assert_success(&a, "tagsight replay");
    assert_eq!(a.stdout, b.stdout);
    let v: Value = serde_json::from_slice(&a.stdout).unwrap();
    assert_eq!(
        (v["reads"].as_u64(), v["frames"].as_u64()),
        (Some(10), Some(10))
    );
    assert_eq!(v["video"]["frames_csv"], true);
    let span = &v["time_span"];
    assert_eq!(
        span["last_ns"].as_i64().unwrap() - span["first_ns"].as_i64().unwrap(),
        95_000_000
    );
    // --no-video, and a paced run (10 × faster than the 95 ms session).
    let out = tagsight(&[
        "replay",
        dir.path().to_str().unwrap(),
        "--no-video",
        "--speed",
        "10",
    ]);
    assert_success(&out, "tagsight replay --no-video --speed 10");
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (v["reads"].as_u64(), v["frames"].as_u64()),
        (Some(10), Some(0))
    );
    assert!(v["video"].is_null());
}

/// One damaged packet record in the middle of the capture (its `incl_len` made 0xFFFFFFF0)
/// loses that record only: `decode` and `replay` skip to the next plausible record and read
/// on. `replay` says `"complete": false` with what was lost and exits 1 after its summary;
/// `decode` prints an error line with the record's file offset and every later message.
#[test]
fn a_damaged_record_loses_only_itself_and_replay_says_the_data_is_incomplete() {
    let rec = record(&[60]);
    let mut recs = records(&rec.pcaps[0]);
    let data: Vec<usize> = (0..recs.len())
        .filter(|&i| payload_len(&recs[i]) > 0)
        .collect();
    // A quarter in: reading stopped there would lose about three quarters of the reads.
    let victim = data[data.len() / 4];
    recs[victim][8..12].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
    let dir = session_dir(&join_records(&rec.pcaps[0], &recs));

    let out = tagsight(&["replay", dir.path().to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("the capture lost data"), "{err}");
    assert!(err.contains("damaged packet record"), "{err}");
    let v: Value = serde_json::from_slice(&out.stdout).expect("the summary is still printed");
    assert_eq!(v["complete"], false);
    assert_eq!(v["rfid"]["corrupt_records"], 1);
    assert!(!v["losses"].as_array().unwrap().is_empty());
    // Only the reads that one TCP segment held are lost, not the rest of the capture.
    let reads = v["reads"].as_u64().unwrap();
    assert!(reads > 45 && reads < 60, "{reads} of 60 reads");

    let pcap = dir.path().join("reader.pcap");
    let out = tagsight(&["decode", pcap.to_str().unwrap()]);
    assert_success(&out, "decode");
    let lines = json_lines(&out);
    assert!(
        lines.iter().any(|l| l["error"]
            .as_str()
            .is_some_and(|e| e.contains("damaged packet record"))
            && l["file_offset"].is_u64()),
        "no damaged-record line"
    );
    let reports = lines
        .iter()
        .filter(|l| l["type"] == "RO_ACCESS_REPORT")
        .count();
    let whole = json_lines(&tagsight(&[
        "decode",
        session_dir(&rec.pcaps[0])
            .path()
            .join("reader.pcap")
            .to_str()
            .unwrap(),
    ]))
    .iter()
    .filter(|l| l["type"] == "RO_ACCESS_REPORT")
    .count();
    assert!(
        reports < whole && reports * 4 > whole * 3,
        "{reports} of {whole} reports"
    );
}
