//! `tagsight import reads-csv READS.csv [--poses POSES.csv] --out SESSION`: a reads log as most
//! RFID research data sets and Impinj's SDK examples write it, turned into a session directory
//! that replays through the same daemon (`docs/SESSIONS.md`).
//!
//! `READS.csv`: the header `time_us,epc,antenna,frequency_hz,phase_rad,rssi_dbm`, then one read
//! a line: `time_us` µs since the Unix epoch (UTC), `epc` hex (an even number of digits, at most
//! 496 bits), `antenna` 1..=65535, `frequency_hz` the carrier (Hz, a whole number of kHz),
//! `phase_rad` the reported phase (radians, finite; taken mod 2π), `rssi_dbm` (−128..127).
//! Every malformed row is reported by its line number (and column); if any is, nothing is
//! written: no read is silently dropped.
//!
//! `reader.pcap` is a genuine LLRP conversation written with the llrp crate's encoder and
//! capture writer: the client's GET_READER_CAPABILITIES, the reader's response (an R420's, its
//! hop table the log's distinct frequencies in ascending order, so each read's ChannelIndex
//! gives its frequency back), one RO_ACCESS_REPORT per read at the read's time (EPC, antenna,
//! ChannelIndex, PeakRSSI, FirstSeenTimestampUTC, Impinj RFPhaseAngle and PeakRSSI), and
//! CLOSE_CONNECTION. Phases come back to 2π/4096 rad (the Impinj field's step), RSSI to 0.01
//! dBm. `--poses` is checked (`docs/SESSIONS.md`) and copied as `poses.csv`.

use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use llrp::capture::{Direction, TcpCaptureWriter};
use llrp::emulator::{r420_capabilities, Region};
use llrp::message::{Message, MessageBody};
use llrp::params::capabilities::FrequencyHopTable;
use llrp::params::custom::CustomParam;
use llrp::params::report::{EpcParam, TagReportData};
use llrp::params::status::LlrpStatus;
use llrp::tagread::PHASE_RAD_PER_STEP;

use super::CliError;
use crate::model::Epc;
use crate::source::replay::manifest::Manifest;

/// The reads log's header.
pub const READS_HEADER: &str = "time_us,epc,antenna,frequency_hz,phase_rad,rssi_dbm";
/// Largest reads log read, bytes.
pub const MAX_READS_CSV_BYTES: u64 = 1 << 30;
/// Most bad rows listed in the error (all are counted).
pub const MAX_LISTED_PROBLEMS: usize = 50;
/// Where the imported capture says the client and the reader were.
pub const CLIENT: SocketAddrV4 = SocketAddrV4::new(Ipv4Addr::new(10, 0, 0, 1), 49152);
/// See [`CLIENT`].
pub const READER: SocketAddrV4 = SocketAddrV4::new(Ipv4Addr::new(10, 0, 0, 2), 5084);
/// Most distinct frequencies (an LLRP hop table holds them in one parameter).
pub const MAX_FREQUENCIES: usize = 1000;

/// `tagsight import`.
#[derive(Debug, Clone, clap::Args)]
pub struct ImportArgs {
    /// What to import.
    #[command(subcommand)]
    pub what: ImportWhat,
}

/// What `tagsight import` reads.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum ImportWhat {
    /// A reads log `time_us,epc,antenna,frequency_hz,phase_rad,rssi_dbm` into a session.
    ReadsCsv(ReadsCsvArgs),
}

/// `tagsight import reads-csv`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReadsCsvArgs {
    /// The reads log.
    #[arg(value_name = "READS.csv")]
    pub reads: PathBuf,
    /// A known path for the session (copied as poses.csv after checking).
    #[arg(long, value_name = "POSES.csv")]
    pub poses: Option<PathBuf>,
    /// The session directory to write (created; must not hold a session).
    #[arg(long, value_name = "SESSION")]
    pub out: PathBuf,
}

/// One row of the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsvRead {
    /// µs since the Unix epoch.
    pub time_us: u64,
    /// The tag.
    pub epc: Epc,
    /// Port.
    pub antenna: u16,
    /// Carrier, kHz.
    pub frequency_khz: u32,
    /// Reported phase, radians.
    pub phase_rad: f64,
    /// dBm.
    pub rssi_dbm: f64,
}

/// A bad row: 1-based line, 1-based column, what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RowProblem {
    /// Line.
    pub line: usize,
    /// Column of the field.
    pub column: usize,
    /// What is wrong.
    pub what: String,
}

fn fields(line: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut start = 0;
    for part in line.split(',') {
        let lead = part.len() - part.trim_start().len();
        out.push((line[..start + lead].chars().count() + 1, part.trim()));
        start += part.len() + 1;
    }
    out
}

/// Parses the log; every bad row is listed (the reads of good rows come back only when there
/// are none).
///
/// # Errors
/// The bad rows, in file order.
pub fn parse_reads_csv(text: &str) -> Result<Vec<CsvRead>, Vec<RowProblem>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    let mut problems = Vec::new();
    let p = |line, column, what: String| RowProblem { line, column, what };
    match lines.next() {
        Some((_, h)) if h.split(',').map(str::trim).eq(READS_HEADER.split(',')) => {}
        Some((_, h)) => {
            return Err(vec![p(
                1,
                1,
                format!("expected the header `{READS_HEADER}`, found `{}`", h.trim()),
            )])
        }
        None => {
            return Err(vec![p(
                1,
                1,
                format!("empty file; expected `{READS_HEADER}`"),
            )])
        }
    }
    let mut reads = Vec::new();
    let mut blank_at = None;
    for (n, line) in lines {
        if line.trim().is_empty() {
            blank_at.get_or_insert(n);
            continue;
        }
        if let Some(b) = blank_at.take() {
            problems.push(p(b, 1, "an empty line before the end of the file".into()));
        }
        let f = fields(line);
        if f.len() != 6 {
            problems.push(p(n, 1, format!("expected 6 fields, found {}", f.len())));
            continue;
        }
        let row = (|| -> Result<CsvRead, RowProblem> {
            let (c, v) = f[0];
            let time_us: u64 = v
                .parse()
                .map_err(|_| p(n, c, format!("time_us: expected µs >= 0, found `{v}`")))?;
            let (c, v) = f[1];
            let epc = Epc::from_hex(v)
                .filter(|e| !e.as_bytes().is_empty())
                .ok_or_else(|| {
                    p(
                        n,
                        c,
                        format!(
                            "epc: expected hex, an even number of digits up to 124, found `{v}`"
                        ),
                    )
                })?;
            let (c, v) = f[2];
            let antenna = v
                .parse::<u16>()
                .ok()
                .filter(|a| *a >= 1)
                .ok_or_else(|| p(n, c, format!("antenna: expected 1..=65535, found `{v}`")))?;
            let (c, v) = f[3];
            let hz: f64 = v.parse().map_err(|_| {
                p(
                    n,
                    c,
                    format!("frequency_hz: expected a number, found `{v}`"),
                )
            })?;
            let khz = hz / 1000.0;
            if !(hz.is_finite()
                && (1.0e6..=1.0e11).contains(&hz)
                && (khz - khz.round()).abs() < 1e-6)
            {
                return Err(p(
                    n,
                    c,
                    format!(
                        "frequency_hz: expected a whole number of kHz, 1 MHz..100 GHz, found `{v}`"
                    ),
                ));
            }
            let (c, v) = f[4];
            let phase_rad: f64 =
                v.parse()
                    .ok()
                    .filter(|x: &f64| x.is_finite())
                    .ok_or_else(|| {
                        p(
                            n,
                            c,
                            format!("phase_rad: expected a finite number, found `{v}`"),
                        )
                    })?;
            let (c, v) = f[5];
            let rssi_dbm: f64 = v
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite() && (-128.0..=127.0).contains(x))
                .ok_or_else(|| p(n, c, format!("rssi_dbm: expected -128..127, found `{v}`")))?;
            Ok(CsvRead {
                time_us,
                epc,
                antenna,
                frequency_khz: khz.round() as u32,
                phase_rad,
                rssi_dbm,
            })
        })();
        match row {
            Ok(r) => reads.push(r),
            Err(e) => problems.push(e),
        }
    }
    if problems.is_empty() {
        Ok(reads)
    } else {
        Err(problems)
    }
}

fn at(us: u64) -> SystemTime {
    UNIX_EPOCH + Duration::from_micros(us)
}

/// The capture of `reads` (sorted by time here), as pcap bytes.
///
/// # Errors
/// A capture writer error (as text), or too many distinct frequencies.
pub fn capture_bytes(reads: &[CsvRead]) -> Result<Vec<u8>, String> {
    let mut sorted = reads.to_vec();
    sorted.sort_by_key(|r| r.time_us);
    let mut freqs: Vec<u32> = sorted.iter().map(|r| r.frequency_khz).collect();
    freqs.sort_unstable();
    freqs.dedup();
    if freqs.len() > MAX_FREQUENCIES {
        return Err(format!(
            "{} distinct frequencies, a hop table holds at most {MAX_FREQUENCIES}",
            freqs.len()
        ));
    }
    let ports = sorted.iter().map(|r| r.antenna).max().unwrap_or(1);
    let mut caps = r420_capabilities(Region::China, ports.max(1));
    if let Some(band) = caps
        .regulatory
        .as_mut()
        .and_then(|r| r.uhf_band_capabilities.as_mut())
    {
        band.frequency_information.hopping = true;
        band.frequency_information.hop_tables = vec![FrequencyHopTable {
            hop_table_id: 1,
            frequencies_khz: freqs.clone(),
        }];
        band.frequency_information.fixed_frequency_table = None;
    }
    let t0 = sorted.first().map_or(0, |r| r.time_us);
    let t_end = sorted.last().map_or(0, |r| r.time_us);
    let e = |e: llrp::capture::CaptureError| e.to_string();
    let mut w = TcpCaptureWriter::new(Vec::new(), CLIENT, READER).map_err(e)?;
    w.handshake(at(t0)).map_err(e)?;
    let mut id = 1u32;
    let mut send = |w: &mut TcpCaptureWriter<Vec<u8>>, dir, t, body| {
        let m = Message::new(id, body);
        id += 1;
        w.record(dir, at(t), &m.encode()).map_err(e)
    };
    send(
        &mut w,
        Direction::ClientToServer,
        t0,
        MessageBody::GetReaderCapabilities {
            requested_data: 0,
            custom: Vec::new(),
        },
    )?;
    send(
        &mut w,
        Direction::ServerToClient,
        t0,
        MessageBody::GetReaderCapabilitiesResponse {
            status: LlrpStatus::success(),
            capabilities: caps,
        },
    )?;
    for r in &sorted {
        let epc = match <[u8; 12]>::try_from(r.epc.as_bytes()) {
            Ok(b) => EpcParam::Epc96(b),
            Err(_) => EpcParam::EpcData {
                bits: (r.epc.as_bytes().len() * 8) as u16,
                bytes: r.epc.as_bytes().to_vec(),
            },
        };
        let mut t = TagReportData::new(epc);
        t.antenna_id = Some(r.antenna);
        t.channel_index = freqs
            .binary_search(&r.frequency_khz)
            .ok()
            .and_then(|i| u16::try_from(i + 1).ok());
        t.peak_rssi = Some(r.rssi_dbm.round().clamp(-128.0, 127.0) as i8);
        t.first_seen_utc = Some(r.time_us);
        let steps = (r.phase_rad.rem_euclid(std::f64::consts::TAU) / PHASE_RAD_PER_STEP).round()
            as u32
            % 4096;
        t.custom.push(CustomParam::ImpinjRfPhaseAngle(steps as u16));
        t.custom.push(CustomParam::ImpinjPeakRssi(
            (r.rssi_dbm * 100.0).round().clamp(-32768.0, 32767.0) as i16,
        ));
        send(
            &mut w,
            Direction::ServerToClient,
            r.time_us,
            MessageBody::RoAccessReport {
                tag_reports: vec![t],
                rf_survey_reports: Vec::new(),
                custom: Vec::new(),
            },
        )?;
    }
    send(
        &mut w,
        Direction::ClientToServer,
        t_end,
        MessageBody::CloseConnection,
    )?;
    send(
        &mut w,
        Direction::ServerToClient,
        t_end,
        MessageBody::CloseConnectionResponse(LlrpStatus::success()),
    )?;
    w.close(at(t_end)).map_err(e)?;
    w.flush().map_err(e)?;
    Ok(w.into_inner())
}

/// What `import reads-csv` wrote.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ImportSummary {
    /// The session.
    pub dir: PathBuf,
    /// Reads written.
    pub reads: usize,
    /// Distinct frequencies (the hop table).
    pub frequencies: usize,
    /// Whether poses.csv was written.
    pub poses: bool,
}

/// Imports `args.reads` (and `args.poses`) into `args.out`.
///
/// # Errors
/// [`CliError::Import`] naming the file and every bad line.
pub fn import_reads_csv(args: &ReadsCsvArgs) -> Result<ImportSummary, CliError> {
    let bad = |why: String| CliError::Import(why);
    super::simulate::check_out_dir(&args.out, false).map_err(|e| bad(e.to_string()))?;
    let text = crate::bounded_read::read_text_capped(&args.reads, MAX_READS_CSV_BYTES).map_err(
        |error| CliError::Read {
            path: args.reads.clone(),
            error,
        },
    )?;
    let reads = parse_reads_csv(&text).map_err(|problems| {
        let listed: Vec<String> = problems
            .iter()
            .take(MAX_LISTED_PROBLEMS)
            .map(|p| {
                format!(
                    "{}: line {}, column {}: {}",
                    args.reads.display(),
                    p.line,
                    p.column,
                    p.what
                )
            })
            .collect();
        bad(format!(
            "{} bad row(s), nothing written:\n{}{}",
            problems.len(),
            listed.join("\n"),
            if problems.len() > MAX_LISTED_PROBLEMS {
                "\n..."
            } else {
                ""
            }
        ))
    })?;
    if reads.is_empty() {
        return Err(bad(format!("{}: no reads", args.reads.display())));
    }
    let poses = match &args.poses {
        Some(p) => {
            crate::source::replay::poses::read_poses(p).map_err(|e| bad(e.to_string()))?;
            Some(std::fs::read(p).map_err(|error| CliError::Read {
                path: p.clone(),
                error,
            })?)
        }
        None => None,
    };
    let pcap = capture_bytes(&reads).map_err(|e| bad(format!("writing the capture: {e}")))?;
    let out = &args.out;
    std::fs::create_dir_all(out).map_err(CliError::Output)?;
    let pcap_path = out.join("reader.pcap");
    std::fs::write(&pcap_path, &pcap).map_err(CliError::Output)?;
    if let Some(p) = &poses {
        std::fs::write(out.join(crate::source::replay::poses::POSES_CSV), p)
            .map_err(CliError::Output)?;
    }
    let first_ns = reads.iter().map(|r| r.time_us).min().unwrap_or(0) as i64 * 1000;
    let mut manifest = Manifest::new(None, None, first_ns);
    manifest.origin = Some(ORIGIN_IMPORTED.to_owned());
    manifest
        .bind_capture(&pcap_path)
        .map_err(CliError::Output)?;
    std::fs::write(out.join("manifest.toml"), manifest.to_toml()).map_err(CliError::Output)?;
    let mut freqs: Vec<u32> = reads.iter().map(|r| r.frequency_khz).collect();
    freqs.sort_unstable();
    freqs.dedup();
    Ok(ImportSummary {
        dir: out.clone(),
        reads: reads.len(),
        frequencies: freqs.len(),
        poses: poses.is_some(),
    })
}

/// The manifest's `origin` of an imported session.
pub const ORIGIN_IMPORTED: &str = "imported";

/// Runs `tagsight import`.
///
/// # Errors
/// As [`import_reads_csv`].
pub fn run(args: &ImportArgs) -> Result<(), CliError> {
    match &args.what {
        ImportWhat::ReadsCsv(a) => {
            let s = import_reads_csv(a)?;
            let line = serde_json::to_string(&s).map_err(|e| CliError::Output(e.into()))?;
            println!("{line}");
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_rows_are_listed_by_line_and_column() {
        let text = "time_us,epc,antenna,frequency_hz,phase_rad,rssi_dbm\n\
                    1,E280,1,920625000,1.0,-60\n\
                    x,E280,1,920625000,1.0,-60\n\
                    2,E28,1,920625000,1.0,-60\n\
                    3,E280,0,920625000,1.0,-60\n\
                    4,E280,1,920625500.5,1.0,-60\n\
                    5,E280,1,920625000,nan,-60\n\
                    6,E280,1,920625000,1.0,-200\n\
                    7,E280,1\n";
        let p = parse_reads_csv(text).unwrap_err();
        let got: Vec<(usize, usize)> = p.iter().map(|p| (p.line, p.column)).collect();
        assert_eq!(
            got,
            vec![(3, 1), (4, 3), (5, 8), (6, 10), (7, 20), (8, 24), (9, 1)],
            "{p:?}"
        );
        let ok = parse_reads_csv(
            "time_us,epc,antenna,frequency_hz,phase_rad,rssi_dbm\n5,e280,2,920875000,7.0,-55.25\n",
        )
        .unwrap();
        assert_eq!(ok[0].frequency_khz, 920_875);
        assert_eq!(ok[0].antenna, 2);
    }
}
