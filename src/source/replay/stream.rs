//! Walking the LLRP byte streams of a capture: one direction of a reassembled TCP connection
//! (or a raw byte stream) split into whole messages, with what was lost said where it was lost.
//!
//! Shared by the replay source ([`super::rfid`]) and `tagsight decode` ([`crate::cli::decode`]):
//! both need the same framing, the same resynchronisation after capture gaps and the same
//! capture times, and neither should carry a near-copy of it.
//!
//! Rules:
//! - A direction is cut into segments at every [`Chunk::after_gap`] (bytes missing from the
//!   capture before it, [`llrp::capture`]'s reassembly rules). Each segment is framed on its own
//!   ([`split_stream`]); a segment that starts after a gap is first resynchronised at the next
//!   plausible message header ([`resync`]) and the bytes skipped are reported ([`Event::Gap`]).
//! - A message cut short (by a gap or by the end of the capture) loses only itself: framing
//!   resumes at the next gap. Any other header that cannot start a message (a bad version or
//!   length field) loses the bytes up to the next plausible message header after it, where
//!   framing resumes ([`resync`]; [`Event::Broken`] with `cut == false`, `lost` bytes).
//! - A message is stamped with the capture time of the packet that completed it ([`Event`]'s
//!   `ts_ns`); offsets count the bytes captured in that direction, from 0.

use llrp::capture::{Chunk, TcpStream};
use llrp::error::DecodeErrorKind;
use llrp::framer::{split_stream, Frame, FrameError, DEFAULT_MAX_MESSAGE_LEN};
use llrp::message::{type_name, Header, HEADER_LEN};

use crate::model::Timestamp;
use crate::source::LLRP_PORT;

/// What walking one direction yields, in stream order.
#[derive(Debug)]
pub enum Event {
    /// A whole message.
    Message {
        /// The message, header included.
        frame: Frame,
        /// Where it starts among the bytes captured in its direction.
        offset: usize,
        /// Capture time of the packet that completed it (0 for a raw stream).
        ts_ns: Timestamp,
    },
    /// Bytes were missing from the capture before `offset`; `skipped` bytes from there on were
    /// discarded to reach the next plausible message header (`found == false`: there was none
    /// in the segment, and all of it was discarded).
    Gap {
        /// Where the bytes after the gap start.
        offset: usize,
        /// Bytes discarded while resynchronising.
        skipped: usize,
        /// Whether a header was found to resume at.
        found: bool,
        /// Capture time of the first packet after the gap.
        ts_ns: Timestamp,
    },
    /// The framing stopped at `offset`.
    Broken {
        /// Where the message (or bad header) starts.
        offset: usize,
        /// Why: a truncated message, a bad version or length field.
        error: FrameError,
        /// True for a message cut short by a gap or the end of the data: framing resumes after
        /// the next gap. False for a header that cannot start a message: framing resumes at
        /// the next plausible header of the segment (or after the next gap, if none).
        cut: bool,
        /// Bytes lost from `offset` on: to the end of the segment when `cut`, to the next
        /// plausible header (or the end of the segment) otherwise.
        lost: usize,
        /// Capture time of the packet holding the byte at `offset`.
        ts_ns: Timestamp,
    },
}

impl Event {
    /// The event's capture time.
    pub fn ts_ns(&self) -> Timestamp {
        match self {
            Event::Message { ts_ns, .. }
            | Event::Gap { ts_ns, .. }
            | Event::Broken { ts_ns, .. } => *ts_ns,
        }
    }
}

/// The two directions of an LLRP connection, told apart by which side is the reader.
#[derive(Debug, Clone, Copy)]
pub struct Sides<'a> {
    /// What the client sent the reader.
    pub to_reader: &'a [Chunk],
    /// What the reader sent the client.
    pub from_reader: &'a [Chunk],
    /// True when the reader opened the connection (it is the TCP client).
    pub reader_is_client: bool,
}

/// Which side of a connection is the reader: the server, unless only the client uses the LLRP
/// port (a reader-initiated connection, LLRP 1.0.1 section 18.1).
pub fn sides(s: &TcpStream) -> Sides<'_> {
    let reader_is_client = s.client.port() == LLRP_PORT && s.server.port() != LLRP_PORT;
    if reader_is_client {
        Sides {
            to_reader: &s.server_to_client,
            from_reader: &s.client_to_server,
            reader_is_client,
        }
    } else {
        Sides {
            to_reader: &s.client_to_server,
            from_reader: &s.server_to_client,
            reader_is_client,
        }
    }
}

/// Frames a raw LLRP byte stream (messages back to back, as they came off the socket): no gaps,
/// capture times 0.
pub fn walk_bytes(data: &[u8]) -> Vec<Event> {
    let mut events = Vec::new();
    walk_segment(data, 0, &[], &mut events);
    events
}

/// Frames one direction of a reassembled connection (see the module docs).
pub fn walk_chunks(chunks: &[Chunk]) -> Vec<Event> {
    let mut events = Vec::new();
    let mut base = 0;
    let mut start = 0;
    while start < chunks.len() {
        let len = chunks
            .get(start + 1..)
            .and_then(|rest| rest.iter().position(|c| c.after_gap))
            .map_or(chunks.len() - start, |p| p + 1);
        let seg = chunks.get(start..start + len).unwrap_or(&[]);
        start += len;
        let mut data = Vec::new();
        let mut ends = Vec::with_capacity(seg.len());
        for c in seg {
            data.extend_from_slice(&c.data);
            ends.push((data.len(), c.ts_ns));
        }
        let seg_base = base;
        base += data.len();
        let mut skip = 0;
        if seg.first().is_some_and(|c| c.after_gap) {
            let found = resync(&data);
            skip = found.unwrap_or(data.len());
            events.push(Event::Gap {
                offset: seg_base,
                skipped: skip,
                found: found.is_some(),
                ts_ns: ends.first().map_or(0, |&(_, ts)| ts),
            });
        }
        let rest = data.get(skip..).unwrap_or(&[]);
        if rest.is_empty() {
            continue;
        }
        let shifted: Vec<(usize, Timestamp)> = ends
            .iter()
            .filter(|&&(e, _)| e > skip)
            .map(|&(e, ts)| (e - skip, ts))
            .collect();
        walk_segment(rest, seg_base + skip, &shifted, &mut events);
    }
    events
}

/// Chunk end offsets (relative to a segment) and capture times, to stamp a message with the
/// time of the packet that completed it.
struct Clock<'a> {
    ends: &'a [(usize, Timestamp)],
}

impl Clock<'_> {
    /// Time of the chunk holding byte `end - 1` (the last chunk if past the end, 0 if none).
    fn at(&self, end: usize) -> Timestamp {
        let i = self.ends.partition_point(|&(e, _)| e < end);
        self.ends
            .get(i)
            .or(self.ends.last())
            .map_or(0, |&(_, ts)| ts)
    }
}

/// Frames one contiguous segment starting at direction offset `base`, pushing its events: a
/// message cut short at the end loses the rest of the segment; a header that cannot start a
/// message loses the bytes up to the next plausible header ([`resync`]), where framing
/// resumes.
fn walk_segment(data: &[u8], base: usize, ends: &[(usize, Timestamp)], events: &mut Vec<Event>) {
    let clock = Clock { ends };
    let mut pos = 0;
    while pos < data.len() {
        let (frames, err) = split_stream(data.get(pos..).unwrap_or(&[]), DEFAULT_MAX_MESSAGE_LEN);
        let mut at = pos;
        for frame in frames {
            let end = at + frame.bytes.len();
            events.push(Event::Message {
                frame,
                offset: base + at,
                ts_ns: clock.at(end),
            });
            at = end;
        }
        let Some((rel, error)) = err else {
            return;
        };
        let off = pos + rel;
        // A message cut short (by the end of the capture or a gap) loses only itself. Any
        // other bad header loses the bytes to the next plausible header. split_stream works in
        // memory and cannot meet an I/O error; should it ever, it is treated as a bad header.
        let cut = matches!(&error, FrameError::BadHeader(e)
            if matches!(e.kind, DecodeErrorKind::Truncated { .. }));
        let resume = if cut {
            None
        } else {
            data.get(off + 1..).and_then(resync).map(|r| off + 1 + r)
        };
        let lost = resume.unwrap_or(data.len()) - off;
        events.push(Event::Broken {
            offset: base + off,
            error,
            cut,
            lost,
            ts_ns: clock.at(off + 1),
        });
        match resume {
            Some(next) => pos = next,
            None => return,
        }
    }
}

/// The length of the message whose header could start at `data[i..]`: reserved bits zero,
/// version 1 or 2, a message type this codec names, a length within bounds. Used only to
/// resynchronise after a capture gap, where a false positive costs an error or two.
fn plausible_header(data: &[u8], i: usize) -> Option<usize> {
    let h = data
        .get(i..i.checked_add(HEADER_LEN)?)
        .and_then(|s| <[u8; HEADER_LEN]>::try_from(s).ok())?;
    let header = Header::parse(&h);
    let len = usize::try_from(header.len).ok()?;
    let ok = h[0] >> 5 == 0
        && (1..=2).contains(&header.version)
        && type_name(header.ty) != "UNKNOWN"
        && (HEADER_LEN..=DEFAULT_MAX_MESSAGE_LEN).contains(&len);
    ok.then_some(len)
}

/// First offset where framing can restart after a gap: preferably a header whose message ends
/// exactly at the end of the data or is followed by another plausible header; failing that,
/// the first plausible header at all (its message may run past the data, cut by the next gap).
pub fn resync(data: &[u8]) -> Option<usize> {
    let confirmed = |i: usize| {
        plausible_header(data, i).is_some_and(|len| {
            let next = i + len;
            next == data.len() || plausible_header(data, next).is_some()
        })
    };
    (0..data.len())
        .find(|&i| confirmed(i))
        .or_else(|| (0..data.len()).find(|&i| plausible_header(data, i).is_some()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use llrp::message::{Message, MessageBody};

    #[test]
    fn resync_skips_to_a_header_followed_by_another() {
        let mut data = vec![0x04, 0x3e, 0, 0]; // tail of a lost message, looks header-ish
        let k = Message::new(6, MessageBody::Keepalive).encode();
        data.extend(&k);
        data.extend(&k);
        assert_eq!(resync(&data), Some(4));
        assert_eq!(resync(&[1, 2, 3]), None);
    }

    #[test]
    fn clock_stamps_a_message_with_the_chunk_that_completed_it() {
        let ends = [(10, 100), (25, 200), (30, 300)];
        let c = Clock { ends: &ends };
        assert_eq!(c.at(10), 100);
        assert_eq!(c.at(11), 200);
        assert_eq!(c.at(25), 200);
        assert_eq!(c.at(30), 300);
        assert_eq!(c.at(99), 300);
    }

    fn chunk(ts_ns: i64, data: Vec<u8>, after_gap: bool) -> Chunk {
        Chunk {
            ts_ns,
            data,
            after_gap,
        }
    }

    #[test]
    fn a_gap_resynchronises_and_counts_what_it_skipped() {
        let k = |id| Message::new(id, MessageBody::Keepalive).encode();
        let mut second = k(2)[7..].to_vec(); // the tail of message 2, its head lost
        second.extend(k(3));
        second.extend(k(4));
        let chunks = [chunk(1, k(1), false), chunk(2, second, true)];
        let ev = walk_chunks(&chunks);
        let kinds: Vec<String> = ev
            .iter()
            .map(|e| match e {
                Event::Message { frame, offset, .. } => format!("K{}@{offset}", frame.header.id),
                Event::Gap { skipped, found, .. } => format!("gap{skipped}{found}"),
                Event::Broken { .. } => "broken".into(),
            })
            .collect();
        assert_eq!(kinds, ["K1@0", "gap3true", "K3@13", "K4@23"]);
        assert_eq!(ev[2].ts_ns(), 2);
    }

    #[test]
    fn a_bad_header_loses_the_bytes_to_the_next_header_and_framing_resumes() {
        let k = |id| Message::new(id, MessageBody::Keepalive).encode();
        let mut data = k(6);
        data.extend([0xff; 12]);
        data.extend(k(7));
        data.extend(k(8));
        let chunks = [chunk(5, data, false), chunk(6, vec![0; 8], true)];
        let ev = walk_chunks(&chunks);
        let kinds: Vec<String> = ev
            .iter()
            .map(|e| match e {
                Event::Message { frame, offset, .. } => format!("K{}@{offset}", frame.header.id),
                Event::Gap { skipped, found, .. } => format!("gap{skipped}{found}"),
                Event::Broken {
                    offset, cut, lost, ..
                } => format!("broken@{offset}:{cut}:{lost}"),
            })
            .collect();
        assert_eq!(
            kinds,
            ["K6@0", "broken@10:false:12", "K7@22", "K8@32", "gap8false"],
            "the 12 bad bytes lost, the messages after them kept"
        );
        // With no header after the bad one, the rest of the segment is lost, and no more.
        let mut data = k(6);
        data.extend([0xff; 12]);
        let chunks = [chunk(5, data, false), chunk(6, k(9), true)];
        let ev = walk_chunks(&chunks);
        assert!(
            matches!(
                ev[1],
                Event::Broken {
                    offset: 10,
                    cut: false,
                    lost: 12,
                    ..
                }
            ),
            "{ev:?}"
        );
        assert!(
            matches!(&ev[3], Event::Message { frame, .. } if frame.header.id == 9),
            "{ev:?}"
        );
    }
}
