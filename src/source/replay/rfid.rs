//! The RFID side of a replay: a pcap/pcapng of LLRP conversation(s) to [`ReplayRead`]s.
//!
//! Every TCP connection in the capture is reassembled ([`llrp::capture::read_tcp_capture`]);
//! several LLRP connections in one file are reconnects, and their reads are all kept. Each
//! direction is framed by [`super::stream`] (resynchronising after capture gaps, counting the
//! bytes skipped). A connection that yields no LLRP message in either direction (other traffic
//! on the same capture) is ignored and counted.
//!
//! Frequencies: the hop table is taken from the connection's GET_READER_CAPABILITIES_RESPONSE
//! (the first that decodes), and which of its tables from `RFTransmitter.HopTableID` of the
//! ROSpec in the client's ADD_ROSPEC: the latest one captured before the report (for the
//! read's ROSpecID when it carries one), failing that the connection's first. Without an
//! ADD_ROSPEC, or when it names no table, the capabilities' first table is used (what the
//! client does when told none); without capabilities the frequency stays `None` (counted).
//! RO_ACCESS_REPORTs are decoded by the fast path ([`llrp::fast`]); one that does not decode is
//! counted, logged and skipped, as the live client does.
//!
//! Order and time: reads are ordered by `FirstSeenTimestampUTC` (reader clock,
//! [`ReplayRead::utc_ns`]); a read without one is placed at its capture (arrival) time. The
//! sort is stable, so reads with equal times keep their capture order.
//!
//! A capture cut short in the middle of a packet record (a recorder killed mid-write) ends
//! cleanly, not with an error: everything before the cut is replayed, and [`RfidStats`] says
//! where the file was cut, how many bytes of the record were lost and how many bytes of LLRP
//! message were left incomplete by it.

use std::path::Path;

use llrp::capture::{read_tcp_capture, TcpStream, MAX_CAPTURE_BYTES};
use llrp::fast::decode_ro_access_report;
use llrp::framer::{Frame, FrameError};
use llrp::message::{msg_type, MessageBody};
use llrp::params::capabilities::ReaderCapabilities;
use llrp::params::rospec::{RoSpec, SpecParameter};
use llrp::tagread::channel_frequency_hz;
use serde::Serialize;

use super::error::ReplayError;
use super::stream::{self, Event};
use crate::model::{TagRead, Timestamp};

/// Most [`Problem`]s kept in [`RfidStats::problems`]; the counters count them all.
pub const MAX_PROBLEMS: usize = 100;

/// A tag read with the capture time of the packet that brought it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReplayRead {
    /// The read, `frequency_hz` set from the connection's hop table.
    pub read: TagRead,
    /// When the report carrying it was captured (host clock), ns since the Unix epoch.
    pub arrival_ns: Timestamp,
}

impl ReplayRead {
    /// Where the read sits on the replay timeline: `FirstSeenTimestampUTC` in ns (reader
    /// clock), or the arrival time when the reader did not report it (or reported one past
    /// the year 2262).
    pub fn utc_ns(&self) -> Timestamp {
        self.read
            .first_seen_utc_us
            .and_then(|us| i64::try_from(us).ok()?.checked_mul(1000))
            .unwrap_or(self.arrival_ns)
    }
}

/// Something lost or skipped, and where.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Problem {
    /// Index of the connection in the capture (order of first packet).
    pub connection: usize,
    /// `"to_reader"` or `"from_reader"`.
    pub direction: &'static str,
    /// Byte offset among the bytes captured in that direction.
    pub offset: usize,
    /// Capture time.
    pub ts_ns: Timestamp,
    /// What happened.
    pub what: String,
}

/// One LLRP connection of the capture.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ConnectionStats {
    /// Index among the capture's TCP connections (order of first packet).
    pub index: usize,
    /// The reader's address.
    pub reader: String,
    /// The client's address.
    pub client: String,
    /// 0-based number of the connection's first packet in the capture.
    pub first_packet: usize,
    /// The hop table used for frequencies of reads without a matching ADD_ROSPEC entry.
    pub hop_table_id: Option<u8>,
    /// Where that table came from: `"rospec"`, `"capabilities"` (the first table), `"none"`.
    pub hop_table_source: &'static str,
    /// RO_ACCESS_REPORTs decoded.
    pub reports: u64,
    /// Reads decoded.
    pub reads: u64,
    /// Capture gaps (both directions).
    pub gaps: u32,
}

/// What reading the capture found, beyond the reads themselves.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct RfidStats {
    /// Packet records read.
    pub packets: usize,
    /// TCP connections in the capture.
    pub tcp_connections: usize,
    /// Those that carried no LLRP message (ignored).
    pub non_llrp_connections: usize,
    /// LLRP connections after the first.
    pub reconnects: usize,
    /// RO_ACCESS_REPORTs decoded.
    pub reports: u64,
    /// Reads decoded.
    pub reads: u64,
    /// RO_ACCESS_REPORTs that did not decode (skipped).
    pub undecodable_reports: u64,
    /// Capture gaps (bytes never captured), both directions of every LLRP connection.
    pub gaps: u64,
    /// Bytes discarded: resynchronising after gaps, messages cut short, and everything after a
    /// header that could not start a message.
    pub skipped_bytes: u64,
    /// Messages cut short by a gap or by the end of the capture.
    pub cut_messages: u64,
    /// Headers that could not start a message (a bad version or length field): the bytes to
    /// the next plausible header were skipped, and framing resumed there.
    pub framing_lost: u64,
    /// Damaged packet records of the capture file, skipped to the next plausible record
    /// (their TCP bytes then count among the gaps).
    pub corrupt_records: u64,
    /// Bytes of the capture file skipped with them.
    pub corrupt_record_bytes: u64,
    /// Reads without FirstSeenTimestampUTC (placed at their arrival time).
    pub reads_without_first_seen: u64,
    /// Reads whose frequency could not be found (no hop table, or a channel outside it).
    pub reads_without_frequency: u64,
    /// Byte offset where the capture file was cut in the middle of a packet record.
    pub truncated_at: Option<usize>,
    /// Bytes of that incomplete record (lost).
    pub truncated_bytes: u64,
    /// The LLRP connections.
    pub connections: Vec<ConnectionStats>,
    /// The first [`MAX_PROBLEMS`] problems, in capture order per connection.
    pub problems: Vec<Problem>,
}

impl RfidStats {
    /// What the capture lost, one phrase per kind of loss; empty when every byte of every
    /// LLRP connection was read and decoded.
    pub fn losses(&self) -> Vec<String> {
        let mut out = Vec::new();
        let mut say = |n: u64, what: &str| {
            if n > 0 {
                out.push(format!("{n} {what}"));
            }
        };
        say(self.corrupt_records, "damaged packet record(s) skipped");
        say(self.gaps, "capture gap(s)");
        say(self.cut_messages, "message(s) cut short");
        say(self.framing_lost, "bad message header(s) skipped");
        say(self.undecodable_reports, "undecodable RO_ACCESS_REPORT(s)");
        say(self.skipped_bytes, "LLRP byte(s) skipped");
        if let Some(at) = self.truncated_at {
            out.push(format!(
                "the file ends inside a packet record at byte {at} ({} bytes lost)",
                self.truncated_bytes
            ));
        }
        out
    }

    /// Logs and keeps the first [`MAX_PROBLEMS`] problems; later ones are only logged at
    /// debug level (the counters still count them).
    fn problem(&mut self, p: Problem) {
        if self.problems.len() < MAX_PROBLEMS {
            tracing::warn!(
                connection = p.connection,
                direction = p.direction,
                offset = p.offset,
                ts_ns = p.ts_ns,
                "{}",
                p.what
            );
            self.problems.push(p);
        } else {
            tracing::debug!(
                connection = p.connection,
                direction = p.direction,
                offset = p.offset,
                "{}",
                p.what
            );
        }
    }
}

/// The reads of a capture and what was found on the way.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RfidCapture {
    /// Every read, in timeline order ([`ReplayRead::utc_ns`]).
    pub reads: Vec<ReplayRead>,
    /// The capture file's length and CRC-32 (checked against the manifest's).
    pub digest: super::manifest::CaptureDigest,
    /// Counters and problems.
    pub stats: RfidStats,
}

/// Reads the capture file at `path` (see the module docs).
///
/// # Errors
/// [`ReplayError::Io`] when it cannot be read, [`ReplayError::TooLarge`] beyond
/// [`MAX_CAPTURE_BYTES`], [`ReplayError::Capture`] when it is not a readable capture (naming
/// the packet and byte offset).
pub fn read_capture_file(path: &Path) -> Result<RfidCapture, ReplayError> {
    let io = |error| ReplayError::Io {
        path: path.to_path_buf(),
        error,
    };
    let data = crate::bounded_read::read_capped(path, MAX_CAPTURE_BYTES)
        .map_err(io)?
        .map_err(|t| ReplayError::TooLarge {
            path: path.to_path_buf(),
            size: t.size,
            limit: MAX_CAPTURE_BYTES,
        })?;
    decode_capture(&data).map_err(|error| ReplayError::Capture {
        path: path.to_path_buf(),
        error,
    })
}

/// Decodes a capture held in memory (see the module docs).
///
/// # Errors
/// Those of [`read_tcp_capture`].
pub fn decode_capture(data: &[u8]) -> Result<RfidCapture, llrp::capture::CaptureError> {
    let cap = read_tcp_capture(data)?;
    let mut stats = RfidStats {
        packets: cap.stats.packets,
        tcp_connections: cap.streams.len(),
        truncated_at: cap.stats.truncated_at,
        truncated_bytes: cap
            .stats
            .truncated_at
            .map_or(0, |at| data.len().saturating_sub(at) as u64),
        corrupt_records: cap.stats.corrupt_records.len() as u64,
        corrupt_record_bytes: cap
            .stats
            .corrupt_records
            .iter()
            .map(|c| c.skipped as u64)
            .sum(),
        ..RfidStats::default()
    };
    for c in &cap.stats.corrupt_records {
        tracing::warn!(
            offset = c.offset,
            skipped = c.skipped,
            "damaged packet record in the capture; skipped to the next plausible record"
        );
    }
    if let Some(at) = cap.stats.truncated_at {
        tracing::warn!(
            offset = at,
            bytes = stats.truncated_bytes,
            "capture ends in the middle of a packet record; replaying what came before"
        );
    }
    let mut reads = Vec::new();
    for (index, s) in cap.streams.iter().enumerate() {
        connection(index, s, &mut reads, &mut stats);
    }
    stats.reconnects = stats.connections.len().saturating_sub(1);
    reads.sort_by_key(ReplayRead::utc_ns);
    Ok(RfidCapture {
        reads,
        stats,
        digest: super::manifest::CaptureDigest::of(data),
    })
}

/// An ADD_ROSPEC the client sent: when, which ROSpec, which hop table it names.
struct AddedRoSpec {
    ts_ns: Timestamp,
    rospec_id: u32,
    hop_table_id: Option<u16>,
}

/// The first `RFTransmitter.HopTableID` in a ROSpec's AISpecs.
fn rospec_hop_table_id(r: &RoSpec) -> Option<u16> {
    r.spec
        .iter()
        .filter_map(|s| match s {
            SpecParameter::AiSpec(a) => Some(a),
            _ => None,
        })
        .flat_map(|a| &a.inventory_parameter_specs)
        .flat_map(|i| &i.antenna_configurations)
        .find_map(|c| c.rf_transmitter.as_ref().map(|t| t.hop_table_id))
}

/// Counts a walked direction's gaps and losses; returns its whole messages.
fn losses(
    events: Vec<Event>,
    index: usize,
    direction: &'static str,
    stats: &mut RfidStats,
) -> Vec<(Frame, usize, Timestamp)> {
    let mut frames = Vec::new();
    for ev in events {
        match ev {
            Event::Message {
                frame,
                offset,
                ts_ns,
            } => frames.push((frame, offset, ts_ns)),
            Event::Gap {
                offset,
                skipped,
                found,
                ts_ns,
            } => {
                stats.skipped_bytes += skipped as u64;
                let what = if found {
                    format!("bytes missing from the capture; resynchronised after skipping {skipped} bytes")
                } else {
                    format!("bytes missing from the capture; no message header in the {skipped} bytes after it")
                };
                stats.problem(Problem {
                    connection: index,
                    direction,
                    offset,
                    ts_ns,
                    what,
                });
            }
            Event::Broken {
                offset,
                error,
                cut,
                lost,
                ts_ns,
            } => {
                stats.skipped_bytes += lost as u64;
                let why = match error {
                    FrameError::BadHeader(e) => e.to_string(),
                    FrameError::Io(e) => e.to_string(),
                };
                let what = if cut {
                    stats.cut_messages += 1;
                    format!(
                        "message cut short by a capture gap or the end ({lost} bytes lost): {why}"
                    )
                } else {
                    stats.framing_lost += 1;
                    format!("a header that cannot start a message ({lost} bytes skipped to the next plausible header): {why}")
                };
                stats.problem(Problem {
                    connection: index,
                    direction,
                    offset,
                    ts_ns,
                    what,
                });
            }
        }
    }
    frames
}

/// Decodes one TCP connection, appending its reads; ignores it when it carries no LLRP.
fn connection(index: usize, s: &TcpStream, reads: &mut Vec<ReplayRead>, stats: &mut RfidStats) {
    let sides = stream::sides(s);
    let to_events = stream::walk_chunks(sides.to_reader);
    let from_events = stream::walk_chunks(sides.from_reader);
    let is_llrp = |evs: &[Event]| evs.iter().any(|e| matches!(e, Event::Message { .. }));
    if !is_llrp(&to_events) && !is_llrp(&from_events) {
        stats.non_llrp_connections += 1;
        return;
    }
    stats.gaps += u64::from(s.gaps);
    let to_reader = losses(to_events, index, "to_reader", stats);
    let from_reader = losses(from_events, index, "from_reader", stats);

    let added: Vec<AddedRoSpec> = to_reader
        .iter()
        .filter(|(f, _, _)| f.header.ty == msg_type::ADD_ROSPEC)
        .filter_map(|(f, _, ts_ns)| match f.decode() {
            Ok(m) => match m.body {
                MessageBody::AddRoSpec(r) => Some(AddedRoSpec {
                    ts_ns: *ts_ns,
                    rospec_id: r.ro_spec_id,
                    hop_table_id: rospec_hop_table_id(&r),
                }),
                _ => None,
            },
            Err(_) => None,
        })
        .collect();
    let caps: Option<ReaderCapabilities> = from_reader
        .iter()
        .filter(|(f, _, _)| f.header.ty == msg_type::GET_READER_CAPABILITIES_RESPONSE)
        .find_map(|(f, _, _)| match f.decode().ok()?.body {
            MessageBody::GetReaderCapabilitiesResponse { capabilities, .. } => Some(capabilities),
            _ => None,
        });
    let table_of = |id: u16| -> Option<&[u32]> {
        let t = caps
            .as_ref()?
            .regulatory
            .as_ref()?
            .hop_table(u8::try_from(id).ok()?)?;
        Some(t.frequencies_khz.as_slice())
    };
    let first_table = caps
        .as_ref()
        .and_then(|c| c.regulatory.as_ref()?.uhf_band_capabilities.as_ref())
        .and_then(|b| b.frequency_information.hop_tables.first());
    let default_id = added.first().and_then(|a| a.hop_table_id);
    let (hop_table_id, hop_table_source) = match (default_id, first_table) {
        (Some(id), _) if table_of(id).is_some() => (u8::try_from(id).ok(), "rospec"),
        (_, Some(t)) => (Some(t.hop_table_id), "capabilities"),
        (_, None) => (None, "none"),
    };
    let fallback: &[u32] = first_table.map_or(&[], |t| t.frequencies_khz.as_slice());
    // The table for a read of ROSpec `rospec_id` in a report captured at `ts_ns`.
    let table_for = |rospec_id: Option<u32>, ts_ns: Timestamp| -> &[u32] {
        let matches = |a: &&AddedRoSpec| rospec_id.is_none_or(|id| a.rospec_id == id);
        let entry = added
            .iter()
            .rev()
            .filter(|a| a.ts_ns <= ts_ns)
            .find(matches)
            .or_else(|| added.iter().find(matches))
            .or_else(|| added.first());
        entry
            .and_then(|a| a.hop_table_id)
            .and_then(table_of)
            .unwrap_or(fallback)
    };

    let (reader, client) = if sides.reader_is_client {
        (s.client, s.server)
    } else {
        (s.server, s.client)
    };
    let mut conn = ConnectionStats {
        index,
        reader: reader.to_string(),
        client: client.to_string(),
        first_packet: s.first_packet,
        hop_table_id,
        hop_table_source,
        reports: 0,
        reads: 0,
        gaps: s.gaps,
    };
    let mut buf: Vec<TagRead> = Vec::new();
    for (f, offset, ts_ns) in &from_reader {
        if f.header.ty != msg_type::RO_ACCESS_REPORT {
            continue;
        }
        buf.clear();
        match decode_ro_access_report(&f.bytes, &[], &mut buf) {
            Ok(_) => {
                conn.reports += 1;
                for mut read in buf.drain(..) {
                    let table = table_for(read.rospec_id, *ts_ns);
                    read.frequency_hz = read
                        .channel_index
                        .and_then(|c| channel_frequency_hz(table, c));
                    if read.frequency_hz.is_none() {
                        stats.reads_without_frequency += 1;
                    }
                    if read.first_seen_utc_us.is_none() {
                        stats.reads_without_first_seen += 1;
                    }
                    conn.reads += 1;
                    reads.push(ReplayRead {
                        read,
                        arrival_ns: *ts_ns,
                    });
                }
            }
            Err(e) => {
                stats.undecodable_reports += 1;
                stats.problem(Problem {
                    connection: index,
                    direction: "from_reader",
                    offset: *offset,
                    ts_ns: *ts_ns,
                    what: format!("RO_ACCESS_REPORT id {} skipped: {e}", f.header.id),
                });
            }
        }
    }
    stats.reports += conn.reports;
    stats.reads += conn.reads;
    stats.connections.push(conn);
}
