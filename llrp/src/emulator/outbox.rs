//! What the emulator has to write to its client: whole messages in order, written as the
//! socket takes them, so that the session loop never waits on a client that reads slowly (or
//! not at all) and keeps answering, ticking and watching for SIGTERM meanwhile.

use std::collections::VecDeque;

use bytes::Bytes;
use tokio::time::Instant;

/// What to do once a chunk is fully written.
pub(super) enum Notice {
    /// The reports of the manual tick to this reader time are on the socket: echo it.
    Done(u64),
    /// The ConnectionAttemptEvent that told the established client of the momentary
    /// connection with this number is on the socket: the established connection works, so the
    /// momentary one is refused (LLRP 1.0.1 section 18.1).
    Probe(u64),
}

/// Reports are the part of the output a slow client can make grow; control messages
/// (responses, events, keepalives) are few and never dropped.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    Control,
    Reports,
}

struct Chunk {
    bytes: Bytes,
    kind: Kind,
    notice: Option<Notice>,
}

/// The queue of chunks (each one or more whole messages) and how far the first is written.
pub(super) struct Outbox {
    chunks: VecDeque<Chunk>,
    /// Bytes of the first chunk already written.
    pos: usize,
    /// Report bytes queued and not yet fully written (a chunk counts until it is).
    report_bytes: usize,
    /// Bytes queued and not yet written.
    unwritten: usize,
    /// When the socket last took bytes, or when output started waiting on an idle socket.
    last_progress: Instant,
}

impl Outbox {
    pub(super) fn new() -> Self {
        Self {
            chunks: VecDeque::new(),
            pos: 0,
            report_bytes: 0,
            unwritten: 0,
            last_progress: Instant::now(),
        }
    }

    /// Whether bytes wait to be written.
    pub(super) fn has_bytes(&self) -> bool {
        self.unwritten > 0
    }

    /// Whether nothing at all is queued (markers included).
    #[cfg(test)]
    pub(super) fn is_empty(&self) -> bool {
        self.chunks.is_empty()
    }

    /// Report bytes queued and not yet written.
    pub(super) fn report_bytes(&self) -> usize {
        self.report_bytes
    }

    /// When the socket last made progress (or output began to wait).
    pub(super) fn last_progress(&self) -> Instant {
        self.last_progress
    }

    /// Appends a chunk at the end; `notice` fires once it (and everything before it) is
    /// written. An empty chunk is a marker.
    pub(super) fn push(&mut self, bytes: Bytes, kind: Kind, notice: Option<Notice>) {
        if !self.has_bytes() {
            self.last_progress = Instant::now();
        }
        if kind == Kind::Reports {
            self.report_bytes += bytes.len();
        }
        self.unwritten += bytes.len();
        self.chunks.push_back(Chunk {
            bytes,
            kind,
            notice,
        });
    }

    /// Puts a control chunk ahead of everything not yet begun (after the partly written first
    /// chunk, if any): an unsolicited event need not wait behind a backlog of reports.
    pub(super) fn push_next(&mut self, bytes: Bytes, notice: Option<Notice>) {
        if !self.has_bytes() {
            self.last_progress = Instant::now();
        }
        self.unwritten += bytes.len();
        let at = usize::from(self.pos > 0).min(self.chunks.len());
        self.chunks.insert(
            at,
            Chunk {
                bytes,
                kind: Kind::Control,
                notice,
            },
        );
    }

    /// The unwritten rest of the first chunk. After [`settle`](Self::settle) the first chunk,
    /// if any, has bytes left whenever [`has_bytes`](Self::has_bytes) is true.
    pub(super) fn front(&self) -> &[u8] {
        match self.chunks.front() {
            Some(c) => &c.bytes[self.pos..],
            None => &[],
        }
    }

    /// Records that the socket took `n` bytes of [`front`](Self::front).
    pub(super) fn advance(&mut self, n: usize) {
        if n > 0 {
            self.last_progress = Instant::now();
        }
        self.pos += n;
        self.unwritten -= n;
    }

    /// Pops every chunk that is fully written (markers at the front included) and returns
    /// their notices in order.
    pub(super) fn settle(&mut self, notices: &mut Vec<Notice>) {
        while let Some(c) = self.chunks.front() {
            if self.pos < c.bytes.len() {
                break;
            }
            let c = self.chunks.pop_front().expect("front exists");
            self.pos = 0;
            if c.kind == Kind::Reports {
                self.report_bytes -= c.bytes.len();
            }
            if let Some(n) = c.notice {
                notices.push(n);
            }
        }
    }

    /// Drops everything not yet begun, keeping the partly written first chunk (so that the
    /// wire ends on a whole message), its notice dropped.
    pub(super) fn truncate(&mut self) {
        let keep = usize::from(self.pos > 0).min(self.chunks.len());
        self.chunks.truncate(keep);
        if let Some(c) = self.chunks.front_mut() {
            c.notice = None;
        }
        self.unwritten = self.chunks.front().map_or(0, |c| c.bytes.len() - self.pos);
        self.report_bytes = self
            .chunks
            .iter()
            .filter(|c| c.kind == Kind::Reports)
            .map(|c| c.bytes.len())
            .sum();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drain(o: &mut Outbox, max_write: usize) -> (Vec<u8>, Vec<u64>) {
        let (mut wire, mut done, mut notices) = (Vec::new(), Vec::new(), Vec::new());
        o.settle(&mut notices);
        while o.has_bytes() {
            let f = o.front();
            let n = f.len().min(max_write);
            wire.extend_from_slice(&f[..n]);
            o.advance(n);
            o.settle(&mut notices);
        }
        for n in notices {
            match n {
                Notice::Done(t) | Notice::Probe(t) => done.push(t),
            }
        }
        (wire, done)
    }

    #[test]
    fn chunks_go_out_in_order_and_markers_fire_after_what_precedes_them() {
        let mut o = Outbox::new();
        o.push(Bytes::from_static(b"abc"), Kind::Reports, None);
        o.push(Bytes::new(), Kind::Control, Some(Notice::Done(1)));
        o.push(
            Bytes::from_static(b"de"),
            Kind::Control,
            Some(Notice::Done(2)),
        );
        assert_eq!(o.report_bytes(), 3);
        let (wire, done) = drain(&mut o, 2);
        assert_eq!(wire, b"abcde");
        assert_eq!(done, [1, 2]);
        assert!(o.is_empty() && !o.has_bytes());
        assert_eq!(o.report_bytes(), 0);
    }

    #[test]
    fn an_urgent_chunk_waits_only_for_the_message_being_written() {
        let mut o = Outbox::new();
        o.push(Bytes::from_static(b"1111"), Kind::Reports, None);
        o.push(Bytes::from_static(b"2222"), Kind::Reports, None);
        o.advance(2); // half of the first chunk is on the wire
        o.push_next(Bytes::from_static(b"E"), Some(Notice::Probe(7)));
        let (wire, done) = drain(&mut o, 3);
        assert_eq!(wire, b"11E2222");
        assert_eq!(done, [7]);
    }

    #[test]
    fn truncate_keeps_the_partly_written_message_only() {
        let mut o = Outbox::new();
        o.push(
            Bytes::from_static(b"1111"),
            Kind::Reports,
            Some(Notice::Done(1)),
        );
        o.push(Bytes::from_static(b"2222"), Kind::Reports, None);
        o.advance(1);
        o.truncate();
        assert_eq!(o.report_bytes(), 4);
        o.push(Bytes::from_static(b"Z"), Kind::Control, None);
        let (wire, done) = drain(&mut o, 10);
        assert_eq!(wire, b"111Z");
        assert!(done.is_empty());
        assert_eq!(o.report_bytes(), 0);
    }
}
