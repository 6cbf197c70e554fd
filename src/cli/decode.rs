//! `tagsight decode FILE`: every LLRP message in a file as one JSON line on stdout.
//!
//! FILE is either a raw LLRP byte stream (messages back to back, as they came off the socket)
//! or a pcap/pcapng capture of LLRP traffic, told apart by the magic number. A capture's TCP
//! connections are reassembled ([`llrp::capture::read_tcp_capture`]) and each direction framed
//! on its own; where bytes are missing from the capture (a gap) the framing restarts at the
//! next plausible message header. The stream walking is shared with the replay source
//! ([`crate::source::replay::stream`]).
//!
//! A message line: `{"type": "RO_ACCESS_REPORT", "type_num": 61, "id": 12, "version": 1,
//! "len": 86, "body": {...}}`, with `"custom_message"` (the body's variant, e.g.
//! `ImpinjEnableExtensions`) for CUSTOM_MESSAGE. For captures also `"stream"` (connection
//! index, in order of first packet), `"direction"` (`"to_reader"`/`"from_reader"`) and
//! `"ts_ns"` (capture time of the packet that completed the message,
//! [`crate::model::Timestamp`]); a connection's lines come in time order. The body holds the
//! decoded parameters under their field names (the `llrp` types' serde form, bytes as hex);
//! parameters the codec does not know come as `"extra"`, raw, in hex.
//!
//! A message that does not decode gives `{"error": "...", "offset": N, "path": [...]}` (the
//! offset counted from the message's first byte, the path of enclosing parameters), with
//! `"stream_offset"` (where the message starts among the bytes captured in its direction),
//! `"type"` and `"id"` to find it, and decoding goes on with the next message. A header that
//! cannot start a message gets such a line (`offset` then counts from the bad header) and
//! decoding resumes at the next plausible header; a message cut short by the end of the data
//! or a capture gap, each gap, and each damaged packet record of a pcap (`"file_offset"`,
//! skipped to the next plausible record) also get an error line. The command succeeds whenever
//! the file could be read, whatever its content.

use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use llrp::capture::{read_tcp_capture, MAX_CAPTURE_BYTES};
use llrp::error::DecodeError;
use llrp::framer::{Frame, FrameError};
use llrp::message::{msg_type, type_name};
use llrp::params::RawParam;
use serde::Serialize;
use serde_json::Value;

use super::CliError;
use crate::model::Timestamp;
use crate::source::replay::stream::{self, Event};

/// Arguments of `tagsight decode`.
#[derive(Debug, Clone, clap::Args)]
pub struct DecodeArgs {
    /// A raw LLRP byte stream, or a pcap/pcapng capture of LLRP traffic.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
}

/// Runs the command: decodes `args.file` to stdout.
///
/// # Errors
/// [`CliError::Read`] / [`CliError::TooLarge`] when the file cannot be read,
/// [`CliError::Capture`] when it has a capture's magic number but is not a readable capture,
/// [`CliError::Output`] when stdout fails (a closed pipe ends quietly).
pub fn run(args: &DecodeArgs) -> Result<(), CliError> {
    let data = read_input(&args.file)?;
    let mut out = BufWriter::new(io::stdout().lock());
    match decode(&data, &mut out).and_then(|()| out.flush().map_err(Failure::Output)) {
        Ok(()) => Ok(()),
        Err(Failure::Output(e)) if e.kind() == io::ErrorKind::BrokenPipe => Ok(()),
        Err(Failure::Output(e)) => Err(CliError::Output(e)),
        Err(Failure::Capture(error)) => Err(CliError::Capture {
            path: args.file.clone(),
            error,
        }),
    }
}

fn read_input(path: &Path) -> Result<Vec<u8>, CliError> {
    let read_err = |error| CliError::Read {
        path: path.to_path_buf(),
        error,
    };
    crate::bounded_read::read_capped(path, MAX_CAPTURE_BYTES)
        .map_err(read_err)?
        .map_err(|t| CliError::TooLarge {
            path: path.to_path_buf(),
            size: t.size,
            limit: MAX_CAPTURE_BYTES,
        })
}

/// What can stop [`decode`].
#[derive(Debug)]
pub enum Failure {
    /// Writing the output failed.
    Output(io::Error),
    /// The input has a capture's magic number but is not a readable capture.
    Capture(llrp::capture::CaptureError),
}

/// True when `data` starts with a pcap (either byte order, µs or ns) or pcapng magic number.
pub fn is_capture(data: &[u8]) -> bool {
    data.get(..4)
        .and_then(|m| <[u8; 4]>::try_from(m).ok())
        .is_some_and(|m| {
            matches!(
                u32::from_be_bytes(m),
                0xA1B2_C3D4 | 0xD4C3_B2A1 | 0xA1B2_3C4D | 0x4D3C_B2A1 | 0x0A0D_0D0A
            )
        })
}

/// Decodes `data` (a raw stream or a capture) to JSON lines on `out`.
///
/// # Errors
/// See [`Failure`].
pub fn decode<W: Write>(data: &[u8], out: &mut W) -> Result<(), Failure> {
    if is_capture(data) {
        decode_capture(data, out)
    } else {
        let mut lines = Vec::new();
        push_lines(stream::walk_bytes(data), None, &mut lines);
        lines.into_iter().try_for_each(|l| write_line(out, &l.line))
    }
}

/// Where in a capture a line comes from.
#[derive(Debug, Clone, Copy, Serialize)]
struct Place {
    stream: usize,
    direction: &'static str,
    ts_ns: Timestamp,
}

#[derive(Debug, Serialize)]
struct MessageLine {
    #[serde(rename = "type")]
    ty: &'static str,
    type_num: u16,
    id: u32,
    version: u8,
    len: u32,
    /// For CUSTOM_MESSAGE, which one (`ImpinjEnableExtensions`, ..., `CustomMessage` for a
    /// vendor or subtype the codec does not know): the type number alone does not say.
    #[serde(skip_serializing_if = "Option::is_none")]
    custom_message: Option<String>,
    #[serde(flatten)]
    place: Option<Place>,
    body: Value,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    extra: Vec<RawParam>,
}

#[derive(Debug, Serialize)]
struct ErrorLine {
    error: String,
    offset: usize,
    path: Vec<&'static str>,
    /// Where the message (or bad header) starts in its byte stream.
    stream_offset: usize,
    #[serde(rename = "type", skip_serializing_if = "Option::is_none")]
    ty: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    id: Option<u32>,
    #[serde(flatten)]
    place: Option<Place>,
}

#[derive(Debug, Serialize)]
#[serde(untagged)]
enum Line {
    Message(MessageLine),
    Error(ErrorLine),
}

/// A line with the capture time and direction rank it sorts by.
struct Timed {
    ts_ns: Timestamp,
    rank: u8,
    line: Line,
}

fn write_line<W: Write>(out: &mut W, line: &Line) -> Result<(), Failure> {
    // Serializing these types cannot fail (no maps with non-string keys); should it ever, the
    // line says so rather than vanishing.
    let text = serde_json::to_string(line).unwrap_or_else(|e| {
        serde_json::json!({ "error": format!("cannot serialize: {e}") }).to_string()
    });
    writeln!(out, "{text}").map_err(Failure::Output)
}

/// The body's variant name and content without serde's variant wrapper:
/// `{"RoAccessReport": {...}}` becomes `{...}` (the line's `"type"` already names it) and a
/// body without fields (`"Keepalive"`) becomes `{}`.
fn body_json(body: &llrp::MessageBody) -> (String, Value) {
    let empty = || Value::Object(serde_json::Map::new());
    match serde_json::to_value(body) {
        Ok(Value::Object(m)) if m.len() == 1 => match m.into_iter().next() {
            Some((variant, content)) => (variant, content),
            None => (String::new(), empty()),
        },
        Ok(Value::String(variant)) => (variant, empty()),
        Ok(other) => (String::new(), other),
        Err(e) => (
            String::new(),
            serde_json::json!({ "serialize_error": e.to_string() }),
        ),
    }
}

/// The line for one whole frame.
fn frame_line(f: &Frame, stream_offset: usize, place: Option<Place>) -> Line {
    match f.decode() {
        Ok(m) => {
            let (variant, body) = body_json(&m.body);
            Line::Message(MessageLine {
                ty: type_name(f.header.ty),
                type_num: f.header.ty,
                id: f.header.id,
                version: f.header.version,
                len: f.header.len,
                custom_message: (f.header.ty == msg_type::CUSTOM_MESSAGE).then_some(variant),
                place,
                body,
                extra: m.extra,
            })
        }
        Err(e) => Line::Error(error_line(
            &e,
            stream_offset,
            Some((f.header.ty, f.header.id)),
            place,
        )),
    }
}

fn error_line(
    e: &DecodeError,
    stream_offset: usize,
    msg: Option<(u16, u32)>,
    place: Option<Place>,
) -> ErrorLine {
    ErrorLine {
        error: e.kind.to_string(),
        offset: e.offset,
        path: e.path.clone(),
        stream_offset,
        ty: msg.map(|(ty, _)| type_name(ty)),
        id: msg.map(|(_, id)| id),
        place,
    }
}

fn dir(stream: usize, name: &'static str, rank: u8) -> Dir {
    Dir { stream, name, rank }
}

/// A direction of a capture's connection, for the lines it yields.
#[derive(Debug, Clone, Copy)]
struct Dir {
    stream: usize,
    name: &'static str,
    /// Sort rank among lines of equal time: a request goes before its response.
    rank: u8,
}

/// The lines of one byte stream's events ([`stream`]); `dir` is `None` for a raw stream.
fn push_lines(events: Vec<Event>, dir: Option<Dir>, lines: &mut Vec<Timed>) {
    for ev in events {
        let ts_ns = ev.ts_ns();
        let place = dir.map(|d| Place {
            stream: d.stream,
            direction: d.name,
            ts_ns,
        });
        let line = match ev {
            Event::Message { frame, offset, .. } => frame_line(&frame, offset, place),
            Event::Gap {
                offset,
                skipped,
                found,
                ..
            } => {
                let what = if found {
                    format!(
                        "bytes missing from the capture before here; resynchronised at the next \
                         message header after skipping {skipped} bytes"
                    )
                } else {
                    format!(
                        "bytes missing from the capture before here; no message header in the \
                         {skipped} bytes that follow"
                    )
                };
                Line::Error(ErrorLine {
                    error: what,
                    offset: 0,
                    path: Vec::new(),
                    stream_offset: offset,
                    ty: None,
                    id: None,
                    place,
                })
            }
            Event::Broken { offset, error, .. } => Line::Error(match error {
                FrameError::BadHeader(e) => error_line(&e, offset, None, place),
                // The stream walker works in memory and meets no I/O error; report it should
                // it ever.
                FrameError::Io(io) => ErrorLine {
                    error: io.to_string(),
                    offset: 0,
                    path: Vec::new(),
                    stream_offset: offset,
                    ty: None,
                    id: None,
                    place,
                },
            }),
        };
        lines.push(Timed {
            ts_ns: place.map_or(0, |p| p.ts_ns),
            rank: dir.map_or(0, |d| d.rank),
            line,
        });
    }
}

fn decode_capture<W: Write>(data: &[u8], out: &mut W) -> Result<(), Failure> {
    let cap = read_tcp_capture(data).map_err(Failure::Capture)?;
    let st = &cap.stats;
    tracing::info!(
        packets = st.packets,
        tcp_packets = st.tcp_packets,
        non_tcp = st.non_tcp,
        unsupported_link_type = st.unsupported_link_type,
        connections = cap.streams.len(),
        "capture read"
    );
    if let Some(at) = st.truncated_at {
        tracing::warn!(offset = at, "capture ends in the middle of a packet record");
    }
    // Damaged records were skipped to the next plausible one: each gets a line of its own
    // (before the messages; the TCP bytes they held show as gaps in their stream).
    for c in &st.corrupt_records {
        let line = serde_json::json!({
            "error": format!(
                "damaged packet record: skipped {} bytes to the next plausible record",
                c.skipped
            ),
            "file_offset": c.offset,
        });
        writeln!(out, "{line}").map_err(Failure::Output)?;
    }
    for (i, s) in cap.streams.iter().enumerate() {
        let sides = stream::sides(s);
        let mut lines = Vec::new();
        let to_reader = stream::walk_chunks(sides.to_reader);
        push_lines(to_reader, Some(dir(i, "to_reader", 0)), &mut lines);
        let from_reader = stream::walk_chunks(sides.from_reader);
        push_lines(from_reader, Some(dir(i, "from_reader", 1)), &mut lines);
        // One conversation in time order; at equal times a request before its response (the
        // sort is stable, so each direction keeps its own order).
        lines.sort_by_key(|l| (l.ts_ns, l.rank));
        for l in &lines {
            write_line(out, &l.line)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use llrp::message::{Message, MessageBody};

    fn lines(data: &[u8]) -> Vec<Value> {
        let mut out = Vec::new();
        decode(data, &mut out).unwrap();
        String::from_utf8(out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    }

    #[test]
    fn raw_stream_gives_one_line_per_message_with_an_unwrapped_body() {
        let mut data = Message::new(7, MessageBody::Keepalive).encode();
        data.extend(Message::new(8, MessageBody::StartRoSpec { rospec_id: 3 }).encode());
        let v = lines(&data);
        assert_eq!(v.len(), 2);
        assert_eq!(v[0]["type"], "KEEPALIVE");
        assert_eq!(v[0]["type_num"], 62);
        assert_eq!(v[0]["id"], 7);
        assert_eq!(v[0]["len"], 10);
        assert_eq!(v[0]["body"], serde_json::json!({}));
        assert_eq!(v[1]["body"]["rospec_id"], 3);
        assert!(v[0].get("stream").is_none());
    }

    #[test]
    fn undecodable_message_is_an_error_line_and_decoding_goes_on() {
        // START_ROSPEC whose body is one byte short of its ROSpecID.
        let bad = [0x04, 0x16, 0, 0, 0, 13, 0, 0, 0, 5, 0, 0, 1];
        let mut data = bad.to_vec();
        data.extend(Message::new(6, MessageBody::Keepalive).encode());
        let v = lines(&data);
        assert_eq!(v.len(), 2);
        assert!(v[0]["error"].as_str().unwrap().contains("truncated"));
        assert_eq!(v[0]["type"], "START_ROSPEC");
        assert_eq!(v[0]["id"], 5);
        assert_eq!(v[0]["stream_offset"], 0);
        assert!(v[0]["path"].is_array());
        assert_eq!(v[1]["type"], "KEEPALIVE");
    }

    #[test]
    fn bad_header_ends_the_stream_with_an_error_line() {
        let mut data = Message::new(6, MessageBody::Keepalive).encode();
        data.extend([0xff; 12]);
        let v = lines(&data);
        assert_eq!(v.len(), 2);
        assert_eq!(v[1]["stream_offset"], 10);
        assert!(v[1]["error"].as_str().unwrap().contains("version"));
    }

    /// A pcap of one connection: 6 KEEPALIVEs (ids 1..=6, 10 bytes each) sent to the reader in
    /// 7-byte TCP segments, 1 ms apart, with packet `drop` (0-based among the data packets)
    /// removed from the file, as if the capture had missed it.
    fn pcap_with_a_lost_segment(drop: usize) -> Vec<u8> {
        use llrp::capture::{Direction, TcpCaptureWriter};
        use std::time::{Duration, UNIX_EPOCH};
        let stream: Vec<u8> = (1..=6)
            .flat_map(|id| Message::new(id, MessageBody::Keepalive).encode())
            .collect();
        let client = "10.0.0.2:40000".parse().unwrap();
        let server = "10.0.0.1:5084".parse().unwrap();
        let mut w = TcpCaptureWriter::new(Vec::new(), client, server).unwrap();
        let t0 = UNIX_EPOCH + Duration::from_secs(1_700_000_000);
        w.handshake(t0).unwrap();
        for (i, piece) in stream.chunks(7).enumerate() {
            let t = t0 + Duration::from_millis(i as u64 + 1);
            w.record(Direction::ClientToServer, t, piece).unwrap();
        }
        let pcap = w.into_inner();
        // Copy the records, leaving out the chosen data packet (after the 3 handshake ones).
        let mut out = pcap[..24].to_vec();
        let mut at = 24;
        let mut n = 0;
        while at < pcap.len() {
            let incl = u32::from_le_bytes(pcap[at + 8..at + 12].try_into().unwrap()) as usize;
            if n != 3 + drop {
                out.extend_from_slice(&pcap[at..at + 16 + incl]);
            }
            at += 16 + incl;
            n += 1;
        }
        out
    }

    #[test]
    fn capture_gap_is_reported_and_framing_resumes_at_the_next_message() {
        // Segment 3 holds bytes 21..28: message 2 (bytes 20..30) loses its middle, so the
        // stream before the gap ends with one byte of it and the one after starts two bytes
        // before message 3.
        let v = lines(&pcap_with_a_lost_segment(3));
        let summary: Vec<String> = v
            .iter()
            .map(|l| match l["id"].as_u64() {
                Some(id) if l.get("error").is_none() => format!("K{id}"),
                _ => "error".to_owned(),
            })
            .collect();
        assert_eq!(
            summary,
            ["K1", "K2", "error", "error", "K4", "K5", "K6"],
            "{v:?}"
        );
        assert!(v[2]["error"].as_str().unwrap().contains("truncated"));
        assert!(v[3]["error"].as_str().unwrap().contains("skipping 2 bytes"));
        assert!(v
            .iter()
            .all(|l| l["direction"] == "to_reader" && l["stream"] == 0));
        let ts: Vec<i64> = v.iter().map(|l| l["ts_ns"].as_i64().unwrap()).collect();
        assert!(ts.windows(2).all(|w| w[0] <= w[1]), "{ts:?}");
        // K2 (bytes 10..20) was completed by the third data packet (bytes 14..21), 3 ms in.
        assert_eq!(ts[1], 1_700_000_000_003_000_000);
    }

    #[test]
    fn capture_magic_numbers_are_recognised() {
        for m in [
            [0xa1, 0xb2, 0xc3, 0xd4],
            [0xd4, 0xc3, 0xb2, 0xa1],
            [0xa1, 0xb2, 0x3c, 0x4d],
            [0x4d, 0x3c, 0xb2, 0xa1],
            [0x0a, 0x0d, 0x0d, 0x0a],
        ] {
            assert!(is_capture(&m));
        }
        assert!(!is_capture(&[0x04, 0x3e, 0, 0]));
        assert!(!is_capture(&[0xa1]));
    }
}
