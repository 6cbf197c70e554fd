//! `capture`: pcap files of an LLRP TCP conversation.
//!
//! LLRP runs over TCP (port 5084 by default, but any port works here). This
//! module does two things:
//!
//! * [`TcpCaptureWriter`] writes a classic pcap file (LINKTYPE_ETHERNET,
//!   microsecond timestamps, snaplen 65535) that Wireshark/tshark opens as a
//!   genuine IPv4 TCP conversation: three-way handshake, data segments of at
//!   most [`MSS`] bytes with consistent sequence/acknowledgement numbers,
//!   delayed ACKs, correct IPv4 and TCP checksums, FIN handshake. The output is
//!   deterministic: the same calls give the same bytes.
//! * [`read_tcp_streams`] (and [`read_tcp_capture`], which also returns
//!   statistics) reads classic pcap (either byte order, micro- or nanosecond
//!   timestamps) or pcapng and reassembles every TCP connection into the byte
//!   streams each side sent, ready for an LLRP message decoder.
//!
//! Everything read from a file is untrusted: the reader is bounds-checked,
//! refuses absurd sizes ([`MAX_CAPTURE_BYTES`], [`MAX_PACKETS`],
//! [`MAX_PACKET_BYTES`]) and reports problems as [`CaptureError`] values that
//! name the packet and byte offset. It never panics, whatever the input.
//!
//! # Reassembly rules
//!
//! * Connections are keyed by their 4-tuple. A SYN (without ACK) with a new
//!   initial sequence number on a tuple already seen starts a new connection.
//! * The client is the side that sent the SYN (without ACK); failing that the
//!   side that did not send a SYN-ACK; failing that the side with the higher
//!   port number (LLRP readers listen on 5084); on a tie, the sender of the
//!   connection's first captured packet.
//! * Each direction is ordered by sequence number (32-bit wraparound handled),
//!   starting at the SYN's ISN + 1, or, when that SYN was not captured, at the
//!   lowest sequence number seen. Duplicate and overlapping bytes are kept
//!   once (from the segment with the lowest sequence number; the first captured
//!   copy among equals). Payloads of RST segments are ignored.
//! * Bytes that were never captured form a gap: the data before it is returned,
//!   [`TcpStream::gaps`] is incremented, and the data after it starts a new
//!   [`Chunk`] with [`Chunk::after_gap`] set. **A consumer must resynchronise
//!   there** (an LLRP decoder must discard any partial message and look for the
//!   next valid message header), because the stream's framing is lost.
//! * Every [`Chunk`] holds the new bytes one packet delivered, stamped with the
//!   capture time of that packet. Bytes that arrived out of order are stamped
//!   with the time at which they became contiguous (the later packet that
//!   filled the hole), so timestamps within a direction never decrease.

use std::collections::HashMap;
use std::io::Write;
use std::net::{IpAddr, SocketAddr, SocketAddrV4};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use byteorder::LittleEndian;
use etherparse::{
    EtherType, Ethernet2Header, IpNumber, Ipv4Header, LaxNetSlice, LaxSlicedPacket, TcpHeader,
    TcpOptionElement, TransportSlice,
};
use pcap_file::pcap::{PcapHeader, PcapPacket, PcapParser};
use pcap_file::pcapng::blocks::interface_description::{
    InterfaceDescriptionBlock, InterfaceDescriptionOption,
};
use pcap_file::pcapng::{Block, PcapNgParser};
use pcap_file::{DataLink, Endianness, PcapError, TsResolution};

/// Largest capture accepted by the reader, in bytes (1 GiB).
pub const MAX_CAPTURE_BYTES: u64 = 1 << 30;
/// Largest number of packets accepted in one capture.
pub const MAX_PACKETS: usize = 10_000_000;
/// Largest captured length of a single packet (256 KiB); a larger one is an error.
pub const MAX_PACKET_BYTES: usize = 256 * 1024;
/// TCP maximum segment size used by the writer: payloads are split at this size.
pub const MSS: usize = 1460;

/// MAC address the writer gives the client (locally administered).
pub const CLIENT_MAC: [u8; 6] = [0x02, 0, 0, 0, 0, 0x01];
/// MAC address the writer gives the server (locally administered).
pub const SERVER_MAC: [u8; 6] = [0x02, 0, 0, 0, 0, 0x02];

const TTL: u8 = 64;
const SNAPLEN: u32 = 65535;
const WINDOW: u16 = 64240;
const FIN: u8 = 0x01;
const SYN: u8 = 0x02;
const PSH: u8 = 0x08;
const ACK: u8 = 0x10;

/// Errors of the capture writer and reader.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CaptureError {
    /// Writing to (or flushing) the output failed.
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// A capture file could not be opened or read.
    #[error("cannot read {path}: {source}", path = path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The input is not a pcap or pcapng capture at all.
    #[error("not a pcap or pcapng capture: {reason}")]
    NotACapture {
        /// What is wrong.
        reason: String,
    },
    /// The capture's structure (file header, pcapng block) is malformed.
    #[error("malformed capture at byte offset {offset}: {reason}")]
    BadFile {
        /// Byte offset of the bad header or block.
        offset: usize,
        /// What is wrong.
        reason: String,
    },
    /// A packet record is unacceptable.
    #[error("bad packet #{packet} at byte offset {offset}: {reason}")]
    BadPacket {
        /// Zero-based index of the packet in the capture.
        packet: usize,
        /// Byte offset of the packet's record or block.
        offset: usize,
        /// What is wrong.
        reason: String,
    },
    /// The capture exceeds one of the reader's limits.
    #[error("capture too large: {what} {actual} exceeds the limit of {limit}")]
    TooLarge {
        /// Which quantity is too large.
        what: &'static str,
        /// Its value (or the value reached when reading stopped).
        actual: u64,
        /// The limit.
        limit: u64,
    },
    /// A timestamp given to the writer cannot be stored in a pcap file.
    #[error("timestamp cannot be written: {reason}")]
    Timestamp {
        /// What is wrong.
        reason: &'static str,
    },
    /// A writer method was called in the wrong state (e.g. after `close`).
    #[error("invalid writer state: {reason}")]
    State {
        /// What is wrong.
        reason: &'static str,
    },
    /// A packet could not be built or encoded.
    #[error("cannot write packet: {reason}")]
    Write {
        /// What is wrong.
        reason: String,
    },
}

fn write_err(e: PcapError) -> CaptureError {
    match e {
        PcapError::IoError(io) => CaptureError::Io(io),
        other => CaptureError::Write {
            reason: other.to_string(),
        },
    }
}

fn build_err(e: impl std::fmt::Display) -> CaptureError {
    CaptureError::Write {
        reason: e.to_string(),
    }
}

// ---------------------------------------------------------------------------
// Writer
// ---------------------------------------------------------------------------

/// Direction of a payload in a TCP conversation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// From the client (the side that opened the connection) to the server.
    ClientToServer,
    /// From the server to the client.
    ServerToClient,
}

impl Direction {
    /// The opposite direction.
    #[must_use]
    pub fn reverse(self) -> Self {
        match self {
            Self::ClientToServer => Self::ServerToClient,
            Self::ServerToClient => Self::ClientToServer,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum WriterState {
    Fresh,
    Open,
    Closed,
}

#[derive(Debug)]
struct Host {
    addr: SocketAddrV4,
    mac: [u8; 6],
    next_seq: u32,
    ip_id: u16,
    unacked: usize,
}

/// Writes one IPv4 TCP conversation as a classic pcap file (see the module docs).
///
/// Call [`handshake`](Self::handshake), then [`record`](Self::record) for each
/// payload, then [`close`](Self::close). The writer has no buffer of its own:
/// every packet goes straight to `W` (wrap a file in a `BufWriter` and call
/// [`flush`](Self::flush) at the end).
#[derive(Debug)]
pub struct TcpCaptureWriter<W: Write> {
    out: W,
    client: Host,
    server: Host,
    last_ts: Duration,
    state: WriterState,
}

/// FNV-1a over the endpoints and a salt, then a SplitMix64 finaliser: a fixed,
/// portable, random-looking function (no RNG, so output is reproducible).
fn derive(client: SocketAddrV4, server: SocketAddrV4, salt: u8) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let bytes = client
        .ip()
        .octets()
        .into_iter()
        .chain(client.port().to_be_bytes())
        .chain(server.ip().octets())
        .chain(server.port().to_be_bytes())
        .chain([salt]);
    for b in bytes {
        h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^ (h >> 31)
}

impl<W: Write> TcpCaptureWriter<W> {
    /// Creates the writer and writes the pcap global header (little-endian,
    /// microsecond timestamps, LINKTYPE_ETHERNET, snaplen 65535).
    ///
    /// Initial sequence numbers and IPv4 identification counters are derived
    /// from the two addresses, so the same inputs always give the same bytes.
    ///
    /// # Errors
    /// [`CaptureError::Io`] if writing the header fails.
    pub fn new(
        mut out: W,
        client: SocketAddrV4,
        server: SocketAddrV4,
    ) -> Result<Self, CaptureError> {
        PcapHeader {
            snaplen: SNAPLEN,
            datalink: DataLink::ETHERNET,
            ts_resolution: TsResolution::MicroSecond,
            endianness: Endianness::Little,
            ..PcapHeader::default()
        }
        .write_to(&mut out)
        .map_err(write_err)?;
        let host = |addr, mac, salt| {
            let h = derive(client, server, salt);
            // Truncations are intended: pieces of a 64-bit hash.
            Host {
                addr,
                mac,
                next_seq: h as u32,
                ip_id: (h >> 48) as u16,
                unacked: 0,
            }
        };
        Ok(Self {
            out,
            client: host(client, CLIENT_MAC, 1),
            server: host(server, SERVER_MAC, 2),
            last_ts: Duration::ZERO,
            state: WriterState::Fresh,
        })
    }

    /// Writes the three-way handshake (SYN, SYN-ACK, ACK; SYN and SYN-ACK carry
    /// an MSS option of 1460), all stamped `ts`.
    ///
    /// # Errors
    /// [`CaptureError::State`] if the handshake was already written (or implied
    /// by an earlier `record`/`close`); [`CaptureError::Timestamp`] for a time
    /// before 1970 or after 2106; [`CaptureError::Io`] if writing fails.
    pub fn handshake(&mut self, ts: SystemTime) -> Result<(), CaptureError> {
        if self.state != WriterState::Fresh {
            return Err(CaptureError::State {
                reason: "handshake already written",
            });
        }
        let ts = self.stamp(ts)?;
        self.segment(Direction::ClientToServer, SYN, &[], ts)?;
        self.segment(Direction::ServerToClient, SYN | ACK, &[], ts)?;
        self.segment(Direction::ClientToServer, ACK, &[], ts)?;
        self.state = WriterState::Open;
        Ok(())
    }

    /// Writes `payload` sent in direction `dir` at time `ts`, as PSH|ACK
    /// segments of at most [`MSS`] bytes. Like a real receiver, the other side
    /// sends a pure ACK once two full segments are unacknowledged. An empty
    /// payload writes nothing. If no handshake was written yet, one is written
    /// first (stamped `ts`). A `ts` earlier than the previous packet's time is
    /// clamped to it, so timestamps never decrease.
    ///
    /// # Errors
    /// [`CaptureError::State`] after [`close`](Self::close);
    /// [`CaptureError::Timestamp`] for a time before 1970 or after 2106;
    /// [`CaptureError::Io`] if writing fails.
    pub fn record(
        &mut self,
        dir: Direction,
        ts: SystemTime,
        payload: &[u8],
    ) -> Result<(), CaptureError> {
        self.ensure_open(ts)?;
        let ts = self.stamp(ts)?;
        for piece in payload.chunks(MSS) {
            self.segment(dir, PSH | ACK, piece, ts)?;
            if self.host(dir).unacked >= 2 * MSS {
                self.segment(dir.reverse(), ACK, &[], ts)?;
            }
        }
        Ok(())
    }

    /// Closes the connection: FIN/ACK from the client, FIN/ACK from the
    /// server, final ACK from the client, all stamped `ts`. Writes the
    /// handshake first if none was written.
    ///
    /// # Errors
    /// [`CaptureError::State`] if already closed; [`CaptureError::Timestamp`]
    /// for a time before 1970 or after 2106; [`CaptureError::Io`] if writing fails.
    pub fn close(&mut self, ts: SystemTime) -> Result<(), CaptureError> {
        self.ensure_open(ts)?;
        let ts = self.stamp(ts)?;
        self.segment(Direction::ClientToServer, FIN | ACK, &[], ts)?;
        self.segment(Direction::ServerToClient, FIN | ACK, &[], ts)?;
        self.segment(Direction::ClientToServer, ACK, &[], ts)?;
        self.state = WriterState::Closed;
        Ok(())
    }

    /// Flushes the underlying writer.
    ///
    /// # Errors
    /// [`CaptureError::Io`] if flushing fails.
    pub fn flush(&mut self) -> Result<(), CaptureError> {
        Ok(self.out.flush()?)
    }

    /// Returns the underlying writer. Every packet has already been handed to
    /// it; if it buffers, flush it (or call [`flush`](Self::flush) before).
    pub fn into_inner(self) -> W {
        self.out
    }

    fn ensure_open(&mut self, ts: SystemTime) -> Result<(), CaptureError> {
        match self.state {
            WriterState::Fresh => self.handshake(ts),
            WriterState::Open => Ok(()),
            WriterState::Closed => Err(CaptureError::State {
                reason: "connection already closed",
            }),
        }
    }

    fn stamp(&mut self, ts: SystemTime) -> Result<Duration, CaptureError> {
        let d = ts
            .duration_since(UNIX_EPOCH)
            .map_err(|_| CaptureError::Timestamp {
                reason: "before the Unix epoch",
            })?;
        if d.as_secs() > u64::from(u32::MAX) {
            return Err(CaptureError::Timestamp {
                reason: "seconds do not fit in 32 bits",
            });
        }
        self.last_ts = self.last_ts.max(d);
        Ok(self.last_ts)
    }

    fn host(&self, dir: Direction) -> &Host {
        match dir {
            Direction::ClientToServer => &self.client,
            Direction::ServerToClient => &self.server,
        }
    }

    /// Builds and writes one Ethernet/IPv4/TCP frame sent in direction `dir`.
    fn segment(
        &mut self,
        dir: Direction,
        flags: u8,
        payload: &[u8],
        ts: Duration,
    ) -> Result<(), CaptureError> {
        let (src, dst) = match dir {
            Direction::ClientToServer => (&mut self.client, &mut self.server),
            Direction::ServerToClient => (&mut self.server, &mut self.client),
        };
        let mut tcp = TcpHeader::new(src.addr.port(), dst.addr.port(), src.next_seq, WINDOW);
        tcp.syn = flags & SYN != 0;
        tcp.fin = flags & FIN != 0;
        tcp.psh = flags & PSH != 0;
        tcp.ack = flags & ACK != 0;
        if tcp.ack {
            tcp.acknowledgment_number = dst.next_seq;
        }
        if tcp.syn {
            tcp.set_options(&[TcpOptionElement::MaximumSegmentSize(MSS as u16)])
                .map_err(build_err)?;
        }
        let tcp_len = u16::try_from(tcp.header_len() + payload.len()).map_err(build_err)?;
        let mut ip = Ipv4Header::new(
            tcp_len,
            TTL,
            IpNumber::TCP,
            src.addr.ip().octets(),
            dst.addr.ip().octets(),
        )
        .map_err(build_err)?;
        ip.identification = src.ip_id;
        ip.dont_fragment = true;
        ip.header_checksum = ip.calc_header_checksum();
        tcp.checksum = tcp.calc_checksum_ipv4(&ip, payload).map_err(build_err)?;
        let eth = Ethernet2Header {
            source: src.mac,
            destination: dst.mac,
            ether_type: EtherType::IPV4,
        };

        let mut frame =
            Vec::with_capacity(Ethernet2Header::LEN + ip.header_len() + usize::from(tcp_len));
        eth.write(&mut frame)?;
        ip.write(&mut frame)?;
        tcp.write(&mut frame)?;
        frame.extend_from_slice(payload);

        let consumed = u32::try_from(payload.len()).map_err(build_err)?
            + u32::from(tcp.syn)
            + u32::from(tcp.fin);
        src.next_seq = src.next_seq.wrapping_add(consumed);
        src.ip_id = src.ip_id.wrapping_add(1);
        src.unacked += payload.len();
        if tcp.ack {
            dst.unacked = 0;
        }
        let len = u32::try_from(frame.len()).map_err(build_err)?;
        PcapPacket::new(ts, len, &frame)
            .write_to::<_, LittleEndian>(&mut self.out, TsResolution::MicroSecond, SNAPLEN)
            .map_err(write_err)?;
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// Reader
// ---------------------------------------------------------------------------

/// Bytes one captured packet contributed to a direction of a stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Chunk {
    /// Capture time, UTC nanoseconds since the Unix epoch (see the module docs
    /// for out-of-order data).
    pub ts_ns: i64,
    /// The bytes, in stream order, without duplicates.
    pub data: Vec<u8>,
    /// True if bytes before this chunk are missing: after a gap, or on the
    /// first chunk of a direction whose SYN (or SYN-ACK) was not captured. The
    /// consumer must resynchronise its message framing here.
    pub after_gap: bool,
}

/// One reassembled TCP connection.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TcpStream {
    /// The side that opened the connection (see the module docs for how it is chosen).
    pub client: SocketAddr,
    /// The other side.
    pub server: SocketAddr,
    /// Data sent by the client, in stream order.
    pub client_to_server: Vec<Chunk>,
    /// Data sent by the server, in stream order.
    pub server_to_client: Vec<Chunk>,
    /// Zero-based index of the connection's first packet in the capture
    /// (Wireshark's frame number minus one).
    pub first_packet: usize,
    /// Number of holes (bytes never captured) in both directions together;
    /// each is marked by a chunk with [`Chunk::after_gap`] set.
    pub gaps: u32,
}

/// Counters describing what the reader saw.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadStats {
    /// Packet records read.
    pub packets: usize,
    /// Packets that were decoded as TCP segments.
    pub tcp_packets: usize,
    /// Packets skipped because their link type is not supported.
    pub unsupported_link_type: usize,
    /// Packets skipped because they are not (decodable, unfragmented) TCP.
    pub non_tcp: usize,
    /// Byte offset of an incomplete final record, if the file was cut short
    /// (the packets before it are used).
    pub truncated_at: Option<usize>,
    /// Damaged packet records in the middle of a classic pcap (a record header whose length
    /// cannot be, e.g. `incl_len` 0xFFFFFFF0): each is skipped up to the next plausible record
    /// ([`resync_pcap_record`]), and reading goes on. Their TCP bytes are then missing, which
    /// the reassembly reports as a gap.
    pub corrupt_records: Vec<CorruptRecord>,
}

/// A damaged stretch of a classic pcap that was skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CorruptRecord {
    /// Byte offset of the bad record header in the file.
    pub offset: usize,
    /// Bytes skipped from there to the next plausible record (to the end of the file when
    /// none was found).
    pub skipped: usize,
}

/// How a classic pcap's records look, to tell a record header from packet bytes.
#[derive(Debug, Clone, Copy)]
pub struct RecordShape {
    /// The file's byte order.
    pub big_endian: bool,
    /// The file header's snapshot length.
    pub snaplen: u32,
    /// Units of the sub-second field per second (10^6 or 10^9).
    pub frac_per_s: u32,
    /// The seconds field of the last good record: a resumed record must lie within a day of
    /// it (a run of zero bytes in a packet is a "record" of length 0 at time 0).
    pub last_ts_sec: u32,
}

/// Whether a classic pcap record header could start at `data[i..]`: a captured length of at
/// least one byte, within the snapshot length and [`MAX_PACKET_BYTES`], no larger than the
/// original length, a sub-second field below one second, a time within a day of the last good
/// record, and the whole record inside `data`. Returns the record's total length (header
/// included).
fn plausible_pcap_record(data: &[u8], i: usize, shape: RecordShape) -> Option<usize> {
    let RecordShape {
        big_endian,
        snaplen,
        frac_per_s,
        last_ts_sec,
    } = shape;
    let h = data.get(i..i.checked_add(16)?)?;
    let word = |k: usize| -> Option<u32> {
        let b: [u8; 4] = h.get(k..k + 4)?.try_into().ok()?;
        Some(if big_endian {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    };
    let (sec, frac, incl, orig) = (word(0)?, word(4)?, word(8)?, word(12)?);
    let max = snaplen.clamp(1, MAX_PACKET_BYTES as u32);
    let ok = frac < frac_per_s
        && (1..=max).contains(&incl)
        && incl <= orig
        && sec.abs_diff(last_ts_sec) <= 86_400;
    let len = 16 + incl as usize;
    (ok && i.checked_add(len)? <= data.len()).then_some(len)
}

/// The first offset at or after `from` where a classic pcap record can resume: a plausible
/// record header ([`plausible_pcap_record`]) followed by two more plausible records, or by
/// fewer that end exactly at the end of the data. `None` when there is none.
pub fn resync_pcap_record(data: &[u8], from: usize, shape: RecordShape) -> Option<usize> {
    let chain = |mut i: usize| {
        for _ in 0..3 {
            if i == data.len() {
                return true;
            }
            match plausible_pcap_record(data, i, shape) {
                Some(len) => i += len,
                None => return false,
            }
        }
        true
    };
    (from..data.len()).find(|&i| plausible_pcap_record(data, i, shape).is_some() && chain(i))
}

/// Result of [`read_tcp_capture`]: the streams and reading statistics.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TcpCapture {
    /// Connections, in order of their first packet.
    pub streams: Vec<TcpStream>,
    /// What was read and skipped.
    pub stats: ReadStats,
}

/// Reads a pcap or pcapng capture and reassembles its TCP connections.
///
/// Supported link types: Ethernet (1, with VLAN tags), BSD loopback NULL (0)
/// and LOOP (108), raw IP (101, 12, 14, 228, 229), Linux cooked SLL (113) and
/// SLL2 (276). Packets of other link types, and non-TCP packets, are skipped
/// (see [`read_tcp_capture`] for the counts). A final record cut short is
/// ignored. See the module docs for the reassembly rules.
///
/// # Errors
/// [`CaptureError::NotACapture`] if the magic number is unknown,
/// [`CaptureError::BadFile`] for a malformed header or pcapng block,
/// [`CaptureError::BadPacket`] for a packet larger than [`MAX_PACKET_BYTES`],
/// with an undeclared interface or an unrepresentable timestamp,
/// [`CaptureError::TooLarge`] beyond [`MAX_CAPTURE_BYTES`] or [`MAX_PACKETS`].
pub fn read_tcp_streams(data: &[u8]) -> Result<Vec<TcpStream>, CaptureError> {
    read_tcp_capture(data).map(|c| c.streams)
}

/// Reads the capture file at `path` like [`read_tcp_streams`].
///
/// # Errors
/// [`CaptureError::File`] if the file cannot be read,
/// [`CaptureError::TooLarge`] if it holds more than [`MAX_CAPTURE_BYTES`]
/// (read no further than one byte past that), and every error of [`read_tcp_streams`].
pub fn read_tcp_streams_from_path(path: &Path) -> Result<Vec<TcpStream>, CaptureError> {
    let file_err = |source| CaptureError::File {
        path: path.to_path_buf(),
        source,
    };
    // Read through a cap, not by the file's length: a FIFO or a device reports length 0.
    let file = std::fs::File::open(path).map_err(file_err)?;
    let mut data = Vec::new();
    std::io::Read::read_to_end(
        &mut std::io::Read::take(file, MAX_CAPTURE_BYTES + 1),
        &mut data,
    )
    .map_err(file_err)?;
    if data.len() as u64 > MAX_CAPTURE_BYTES {
        return Err(CaptureError::TooLarge {
            what: "file size",
            actual: data.len() as u64,
            limit: MAX_CAPTURE_BYTES,
        });
    }
    read_tcp_streams(&data)
}

/// Like [`read_tcp_streams`], but also returns [`ReadStats`].
///
/// # Errors
/// The same as [`read_tcp_streams`].
pub fn read_tcp_capture(data: &[u8]) -> Result<TcpCapture, CaptureError> {
    let size = data.len() as u64;
    if size > MAX_CAPTURE_BYTES {
        return Err(CaptureError::TooLarge {
            what: "capture size",
            actual: size,
            limit: MAX_CAPTURE_BYTES,
        });
    }
    let magic = data
        .get(..4)
        .and_then(|m| <[u8; 4]>::try_from(m).ok())
        .ok_or_else(|| CaptureError::NotACapture {
            reason: format!("only {} bytes long", data.len()),
        })?;
    let mut asm = Assembler::default();
    match u32::from_be_bytes(magic) {
        0xA1B2_C3D4 | 0xD4C3_B2A1 | 0xA1B2_3C4D | 0x4D3C_B2A1 => read_classic(data, &mut asm)?,
        0x0A0D_0D0A => read_pcapng(data, &mut asm)?,
        m => {
            return Err(CaptureError::NotACapture {
                reason: format!("unknown magic number {m:#010x}"),
            });
        }
    }
    Ok(asm.finish())
}

fn read_classic(data: &[u8], asm: &mut Assembler) -> Result<(), CaptureError> {
    let (mut rem, parser) = PcapParser::new(data).map_err(|e| CaptureError::BadFile {
        offset: 0,
        reason: format!("pcap header: {e}"),
    })?;
    let header = parser.header();
    // The upper bits of the link-type field carry FCS information.
    let link = u32::from(header.datalink) & 0xFFFF;
    let frac_ns: i64 = if header.ts_resolution == TsResolution::NanoSecond {
        1
    } else {
        1000
    };
    let mut shape = RecordShape {
        big_endian: header.endianness == Endianness::Big,
        snaplen: header.snaplen,
        frac_per_s: if frac_ns == 1 {
            1_000_000_000
        } else {
            1_000_000
        },
        last_ts_sec: 0,
    };
    while !rem.is_empty() {
        let offset = data.len() - rem.len();
        let (next, raw) = match parser.next_raw_packet(rem) {
            Ok(v) => v,
            Err(e) => {
                // A damaged record header with plausible records after it: skip to them and
                // go on (the lost TCP bytes become a gap). Otherwise a record running past the
                // end means the file was cut there.
                let resumed = (rem.len() >= 16 && asm.stats.packets > 0)
                    .then(|| resync_pcap_record(data, offset + 1, shape))
                    .flatten();
                if let Some(at) = resumed {
                    asm.stats.corrupt_records.push(CorruptRecord {
                        offset,
                        skipped: at - offset,
                    });
                    rem = data.get(at..).unwrap_or(&[]);
                    continue;
                }
                if matches!(e, PcapError::IncompleteBuffer) {
                    asm.stats.truncated_at = Some(offset);
                    break;
                }
                let packet = asm.stats.packets;
                return Err(CaptureError::BadPacket {
                    packet,
                    offset,
                    reason: e.to_string(),
                });
            }
        };
        rem = next;
        shape.last_ts_sec = raw.ts_sec;
        let packet = asm.next_packet()?;
        // Cannot overflow: < 2^32 * 10^9 + 2^32 * 1000 < 2^63.
        let ts_ns = i64::from(raw.ts_sec) * 1_000_000_000 + i64::from(raw.ts_frac) * frac_ns;
        asm.packet(packet, offset, link, ts_ns, &raw.data)?;
    }
    Ok(())
}

/// Timestamp of a pcapng packet in nanoseconds, from the interface's
/// `if_tsresol` (default 10^-6 s) and `if_tsoffset` (seconds).
fn pcapng_ts_ns(raw: u64, iface: &InterfaceDescriptionBlock) -> Option<i64> {
    let mut resol = 6u8;
    let mut offset_s = 0i64;
    for opt in &iface.options {
        match opt {
            InterfaceDescriptionOption::IfTsResol(r) => resol = *r,
            // The field is a signed 64-bit integer in the pcapng specification.
            InterfaceDescriptionOption::IfTsOffset(o) => offset_s = *o as i64,
            _ => {}
        }
    }
    let raw = u128::from(raw);
    let ns = if resol & 0x80 != 0 {
        (raw * 1_000_000_000) >> (resol & 0x7F)
    } else if resol <= 9 {
        raw * 10u128.pow(9 - u32::from(resol))
    } else {
        10u128
            .checked_pow(u32::from(resol) - 9)
            .map_or(0, |d| raw / d)
    };
    i64::try_from(ns)
        .ok()?
        .checked_add(offset_s.checked_mul(1_000_000_000)?)
}

fn read_pcapng(data: &[u8], asm: &mut Assembler) -> Result<(), CaptureError> {
    const SHB: u32 = 0x0A0D_0D0A;
    const IDB: u32 = 1;
    const PB: u32 = 2;
    const SPB: u32 = 3;
    const EPB: u32 = 6;
    let (mut rem, mut parser) = PcapNgParser::new(data).map_err(|e| CaptureError::BadFile {
        offset: 0,
        reason: format!("pcapng section header: {e}"),
    })?;
    let mut last_ts = 0i64;
    while !rem.is_empty() {
        let offset = data.len() - rem.len();
        let block_type =
            rem.get(..4)
                .and_then(|b| <[u8; 4]>::try_from(b).ok())
                .map(|b| match parser.section().endianness {
                    Endianness::Big => u32::from_be_bytes(b),
                    Endianness::Little => u32::from_le_bytes(b),
                });
        // Only the blocks needed are decoded; others (name resolution,
        // statistics, ...) are skipped as raw blocks.
        let parsed = match block_type {
            Some(SHB | IDB | PB | SPB | EPB) => parser.next_block(rem).map(|(r, b)| (r, Some(b))),
            _ => parser.next_raw_block(rem).map(|(r, _)| (r, None)),
        };
        let block = match parsed {
            Ok((next, block)) => {
                rem = next;
                block
            }
            Err(PcapError::IncompleteBuffer) => {
                asm.stats.truncated_at = Some(offset);
                break;
            }
            Err(e) => {
                return Err(CaptureError::BadFile {
                    offset,
                    reason: e.to_string(),
                });
            }
        };
        let (iface_id, raw_ts, frame) = match &block {
            Some(Block::EnhancedPacket(b)) => (
                b.interface_id,
                Some(u64::try_from(b.timestamp.as_nanos()).unwrap_or(u64::MAX)),
                b.data.as_ref(),
            ),
            Some(Block::Packet(b)) => (
                u32::from(b.interface_id),
                Some(b.timestamp),
                b.data.as_ref(),
            ),
            Some(Block::SimplePacket(b)) => (0, None, b.data.as_ref()),
            _ => continue,
        };
        let packet = asm.next_packet()?;
        let bad = |reason: String| CaptureError::BadPacket {
            packet,
            offset,
            reason,
        };
        let iface = usize::try_from(iface_id)
            .ok()
            .and_then(|i| parser.interfaces().get(i))
            .ok_or_else(|| bad(format!("interface {iface_id} was not described")))?;
        let ts_ns = match raw_ts {
            Some(raw) => {
                pcapng_ts_ns(raw, iface).ok_or_else(|| bad("timestamp out of range".into()))?
            }
            None => last_ts, // Simple packet blocks carry no timestamp.
        };
        let frame = match &block {
            // A simple packet block's data is padded: cut it to the packet length and snaplen.
            Some(Block::SimplePacket(b)) => {
                let snap = if iface.snaplen == 0 {
                    u32::MAX
                } else {
                    iface.snaplen
                };
                let len = usize::try_from(b.original_len.min(snap)).unwrap_or(usize::MAX);
                frame.get(..len).unwrap_or(frame)
            }
            _ => frame,
        };
        last_ts = ts_ns;
        asm.packet(packet, offset, u32::from(iface.linktype), ts_ns, frame)?;
    }
    Ok(())
}

/// Decodes a frame of the given link type. `None`: unsupported link type;
/// `Some(None)`: not decodable as IP.
fn decode(link: u32, frame: &[u8]) -> Option<Option<LaxSlicedPacket<'_>>> {
    let be16 = |at: usize| {
        frame
            .get(at..at + 2)
            .and_then(|b| <[u8; 2]>::try_from(b).ok())
            .map(u16::from_be_bytes)
    };
    let cooked = |proto: Option<u16>, header_len: usize| {
        Some(LaxSlicedPacket::from_ether_type(
            EtherType(proto?),
            frame.get(header_len..)?,
        ))
    };
    Some(match link {
        1 => LaxSlicedPacket::from_ethernet(frame).ok(),
        12 | 14 | 101 | 228 | 229 => LaxSlicedPacket::from_ip(frame).ok(),
        113 => cooked(be16(14), 16),
        276 => cooked(be16(0), 20),
        0 | 108 => {
            let fam = frame.get(..4).and_then(|b| <[u8; 4]>::try_from(b).ok());
            // NULL uses the capturing host's byte order, LOOP network order.
            let fam = fam.map(|b| match (link, u32::from_le_bytes(b)) {
                (0, le) if le <= 0xFFFF => le,
                _ => u32::from_be_bytes(b),
            });
            match (fam, frame.get(4..)) {
                (Some(2 | 10 | 24 | 28 | 30), Some(ip)) => LaxSlicedPacket::from_ip(ip).ok(),
                _ => None,
            }
        }
        _ => return None,
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    A,
    B,
}

impl Side {
    fn other(self) -> Self {
        match self {
            Self::A => Self::B,
            Self::B => Self::A,
        }
    }
}

#[derive(Debug)]
struct Segment {
    off: i64,
    ts_ns: i64,
    data: Vec<u8>,
}

#[derive(Debug, Default)]
struct DirState {
    /// Last sequence number seen and its unwrapped 64-bit offset.
    reference: Option<(u32, i64)>,
    /// Initial sequence number (from SYN or SYN-ACK).
    isn: Option<u32>,
    /// Unwrapped offset of ISN + 1.
    start: Option<i64>,
    segments: Vec<Segment>,
}

impl DirState {
    /// Maps a sequence number onto a 64-bit offset, relative to the previous
    /// one, which handles 32-bit wraparound.
    fn unwrap_seq(&mut self, seq: u32) -> i64 {
        let off = match self.reference {
            // The signed 32-bit distance is intended.
            Some((r_seq, r_off)) => r_off + i64::from(seq.wrapping_sub(r_seq) as i32),
            None => 0,
        };
        self.reference = Some((seq, off));
        off
    }

    /// Orders the segments and cuts them into chunks; returns the number of gaps.
    fn reassemble(mut self) -> (Vec<Chunk>, u32) {
        self.segments.sort_by_key(|s| s.off); // Stable: first captured copy first.
        let Some(first) = self.segments.first() else {
            return (Vec::new(), 0);
        };
        let (mut cursor, mut resync) = match self.start {
            Some(start) => (start, false),
            None => (first.off, true),
        };
        let (mut chunks, mut gaps, mut ts_ns) = (Vec::new(), 0u32, i64::MIN);
        for seg in self.segments {
            let end = seg.off + seg.data.len() as i64;
            if end <= cursor {
                continue; // Duplicate or before the stream's start.
            }
            if seg.off > cursor {
                gaps = gaps.saturating_add(1);
                resync = true;
                cursor = seg.off;
            }
            let mut data = seg.data;
            data.drain(
                ..usize::try_from(cursor - seg.off)
                    .unwrap_or(0)
                    .min(data.len()),
            );
            ts_ns = ts_ns.max(seg.ts_ns);
            chunks.push(Chunk {
                ts_ns,
                data,
                after_gap: resync,
            });
            resync = false;
            cursor = end;
        }
        (chunks, gaps)
    }
}

#[derive(Debug)]
struct Conn {
    a: SocketAddr,
    b: SocketAddr,
    first_packet: usize,
    dir_a: DirState,
    dir_b: DirState,
    syn_from: Option<Side>,
    synack_from: Option<Side>,
}

impl Conn {
    fn side(&self, src: SocketAddr) -> Side {
        if src == self.a {
            Side::A
        } else {
            Side::B
        }
    }

    fn dir(&mut self, side: Side) -> &mut DirState {
        match side {
            Side::A => &mut self.dir_a,
            Side::B => &mut self.dir_b,
        }
    }

    fn dir_ref(&self, side: Side) -> &DirState {
        match side {
            Side::A => &self.dir_a,
            Side::B => &self.dir_b,
        }
    }

    fn has_data(&self) -> bool {
        !self.dir_a.segments.is_empty() || !self.dir_b.segments.is_empty()
    }

    fn finish(self) -> TcpStream {
        let client = self
            .syn_from
            .or(self.synack_from.map(Side::other))
            .unwrap_or(if self.b.port() > self.a.port() {
                Side::B
            } else {
                Side::A
            });
        let (a, b) = (self.dir_a.reassemble(), self.dir_b.reassemble());
        let ((c2s, g1), (s2c, g2), client, server) = match client {
            Side::A => (a, b, self.a, self.b),
            Side::B => (b, a, self.b, self.a),
        };
        TcpStream {
            client,
            server,
            client_to_server: c2s,
            server_to_client: s2c,
            first_packet: self.first_packet,
            gaps: g1.saturating_add(g2),
        }
    }
}

#[derive(Debug, Default)]
struct Assembler {
    stats: ReadStats,
    open: HashMap<(SocketAddr, SocketAddr), Conn>,
    done: Vec<Conn>,
}

impl Assembler {
    /// Counts a packet record, enforcing [`MAX_PACKETS`]; returns its index.
    fn next_packet(&mut self) -> Result<usize, CaptureError> {
        if self.stats.packets >= MAX_PACKETS {
            return Err(CaptureError::TooLarge {
                what: "packet count",
                actual: self.stats.packets as u64 + 1,
                limit: MAX_PACKETS as u64,
            });
        }
        self.stats.packets += 1;
        Ok(self.stats.packets - 1)
    }

    fn packet(
        &mut self,
        packet: usize,
        offset: usize,
        link: u32,
        ts_ns: i64,
        frame: &[u8],
    ) -> Result<(), CaptureError> {
        if frame.len() > MAX_PACKET_BYTES {
            return Err(CaptureError::BadPacket {
                packet,
                offset,
                reason: format!(
                    "captured length {} exceeds {MAX_PACKET_BYTES} bytes",
                    frame.len()
                ),
            });
        }
        let Some(sliced) = decode(link, frame) else {
            self.stats.unsupported_link_type += 1;
            return Ok(());
        };
        let (src_ip, dst_ip): (IpAddr, IpAddr) = match sliced.as_ref().and_then(|s| s.net.as_ref())
        {
            Some(LaxNetSlice::Ipv4(ip)) => (
                ip.header().source_addr().into(),
                ip.header().destination_addr().into(),
            ),
            Some(LaxNetSlice::Ipv6(ip)) => (
                ip.header().source_addr().into(),
                ip.header().destination_addr().into(),
            ),
            _ => (IpAddr::from([0u8; 4]), IpAddr::from([0u8; 4])),
        };
        let Some(TransportSlice::Tcp(tcp)) = sliced.and_then(|s| s.transport) else {
            self.stats.non_tcp += 1;
            return Ok(());
        };
        self.stats.tcp_packets += 1;
        let src = SocketAddr::new(src_ip, tcp.source_port());
        let dst = SocketAddr::new(dst_ip, tcp.destination_port());
        let key = if src <= dst { (src, dst) } else { (dst, src) };
        let seq = tcp.sequence_number();

        // A new SYN on a tuple already in use starts a new connection.
        let reused = tcp.syn()
            && !tcp.ack()
            && self
                .open
                .get(&key)
                .is_some_and(|conn| match conn.dir_ref(conn.side(src)).isn {
                    Some(isn) => isn != seq,
                    None => conn.has_data(),
                });
        if reused {
            self.done.extend(self.open.remove(&key));
        }
        let conn = self.open.entry(key).or_insert_with(|| Conn {
            a: src,
            b: dst,
            first_packet: packet,
            dir_a: DirState::default(),
            dir_b: DirState::default(),
            syn_from: None,
            synack_from: None,
        });
        let side = conn.side(src);
        if tcp.syn() {
            if tcp.ack() {
                conn.synack_from.get_or_insert(side);
            } else {
                conn.syn_from.get_or_insert(side);
            }
        }
        let dir = conn.dir(side);
        if tcp.syn() {
            dir.isn = Some(seq);
            dir.start = Some(dir.unwrap_seq(seq.wrapping_add(1)));
        }
        let payload = tcp.payload();
        if !payload.is_empty() && !tcp.rst() {
            let off = dir.unwrap_seq(seq.wrapping_add(u32::from(tcp.syn())));
            dir.segments.push(Segment {
                off,
                ts_ns,
                data: payload.to_vec(),
            });
        }
        Ok(())
    }

    fn finish(self) -> TcpCapture {
        let mut conns = self.done;
        conns.extend(self.open.into_values());
        conns.sort_by_key(|c| c.first_packet);
        TcpCapture {
            streams: conns.into_iter().map(Conn::finish).collect(),
            stats: self.stats,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use etherparse::{PacketBuilder, SlicedPacket};
    use pcap_file::pcap::PcapWriter;
    use pcap_file::pcapng::blocks::enhanced_packet::EnhancedPacketBlock;
    use pcap_file::pcapng::PcapNgWriter;
    use proptest::prelude::*;
    use std::borrow::Cow;

    const T0_US: u64 = 1_700_000_000_123_456;

    fn at(us: u64) -> SystemTime {
        UNIX_EPOCH + Duration::from_micros(us)
    }

    fn addr(s: &str) -> SocketAddrV4 {
        s.parse().unwrap()
    }

    /// An LLRP message: 10-byte header (version 1) and body.
    fn llrp(msg_type: u16, id: u32, body: &[u8]) -> Vec<u8> {
        let mut m = ((1u16 << 10) | msg_type).to_be_bytes().to_vec();
        m.extend_from_slice(&(10 + body.len() as u32).to_be_bytes());
        m.extend_from_slice(&id.to_be_bytes());
        m.extend_from_slice(body);
        m
    }

    /// READER_EVENT_NOTIFICATION: ReaderEventNotificationData(UTCTimestamp,
    /// ConnectionAttemptEvent(success)).
    fn reader_event_notification() -> Vec<u8> {
        let mut body = vec![0x00, 0xF6, 0, 22, 0x00, 0x80, 0, 12];
        body.extend(T0_US.to_be_bytes());
        body.extend([0x01, 0x00, 0, 6, 0, 0]);
        llrp(63, 0, &body)
    }

    /// A 5000-byte RO_ACCESS_REPORT: 249 TagReportData parameters, each with
    /// an EPC-96 and an AntennaID (one also with ROSpecID, PeakRSSI, ChannelIndex).
    fn big_message() -> Vec<u8> {
        let mut body = Vec::new();
        for i in 0..249u16 {
            let extra = if i == 0 { 10 } else { 0 };
            body.extend([0x00, 0xF0, 0, 20 + extra, 0x8D]);
            body.extend((0..12).map(|b| (i as u8) ^ (b * 17)));
            if i == 0 {
                body.extend([0x89, 0, 0, 0, 1]);
            }
            body.extend([0x81, 0, (i % 4 + 1) as u8]);
            if i == 0 {
                body.extend([0x86, 0xC4, 0x87, 0, 3]);
            }
        }
        llrp(61, 9, &body)
    }

    /// `(direction, ts_ns, bytes)` of one written record.
    type Record = (Direction, i64, Vec<u8>);

    /// Writes a conversation; returns the capture and the expected records
    /// `(direction, ts_ns, bytes)`.
    fn conversation(server_port: u16) -> (Vec<u8>, Vec<Record>) {
        let (c, s) = (
            addr("192.168.7.10:40123"),
            SocketAddrV4::new([192, 168, 7, 20].into(), server_port),
        );
        let records = [
            (Direction::ServerToClient, reader_event_notification()),
            (Direction::ClientToServer, llrp(62, 1, &[])),
            (Direction::ServerToClient, llrp(72, 1, &[])),
            (Direction::ServerToClient, big_message()),
            (Direction::ClientToServer, big_message()),
            (Direction::ClientToServer, llrp(62, 2, &[])),
            (Direction::ServerToClient, llrp(72, 2, &[])),
        ];
        let mut w = TcpCaptureWriter::new(Vec::new(), c, s).unwrap();
        w.handshake(at(T0_US)).unwrap();
        let mut expected = Vec::new();
        for (i, (dir, bytes)) in records.into_iter().enumerate() {
            let ts = T0_US + 1000 * (i as u64 + 1);
            w.record(dir, at(ts), &bytes).unwrap();
            expected.push((dir, ts as i64 * 1000, bytes));
        }
        w.close(at(T0_US + 100_000)).unwrap();
        w.flush().unwrap();
        (w.into_inner(), expected)
    }

    /// Merges adjacent chunks with equal timestamps: one entry per record.
    fn merged(chunks: &[Chunk]) -> Vec<(i64, Vec<u8>)> {
        let mut out: Vec<(i64, Vec<u8>)> = Vec::new();
        for c in chunks {
            assert!(!c.after_gap);
            match out.last_mut() {
                Some((ts, data)) if *ts == c.ts_ns => data.extend_from_slice(&c.data),
                _ => out.push((c.ts_ns, c.data.clone())),
            }
        }
        out
    }

    #[test]
    fn writer_round_trip() {
        let (pcap, expected) = conversation(5084);
        let streams = read_tcp_streams(&pcap).unwrap();
        assert_eq!(streams.len(), 1);
        let st = &streams[0];
        assert_eq!(st.client, "192.168.7.10:40123".parse().unwrap());
        assert_eq!(st.server, "192.168.7.20:5084".parse().unwrap());
        assert_eq!((st.first_packet, st.gaps), (0, 0));
        let want = |d| {
            expected
                .iter()
                .filter(|r| r.0 == d)
                .map(|r| (r.1, r.2.clone()))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            merged(&st.client_to_server),
            want(Direction::ClientToServer)
        );
        assert_eq!(
            merged(&st.server_to_client),
            want(Direction::ServerToClient)
        );
        // The 5000-byte records were split at the MSS: 4 segments each.
        let big = big_message();
        assert_eq!(big.len(), 5000);
        assert_eq!(
            st.client_to_server
                .iter()
                .filter(|c| c.data.len() == MSS)
                .count(),
            big.len() / MSS
        );
        assert!(st
            .client_to_server
            .iter()
            .chain(&st.server_to_client)
            .all(|c| c.data.len() <= MSS));
    }

    #[test]
    fn writer_packets_are_valid_tcp() {
        let (pcap, _) = conversation(5084);
        let (mut rem, parser) = PcapParser::new(&pcap).unwrap();
        assert_eq!(parser.header().datalink, DataLink::ETHERNET);
        assert_eq!(parser.header().snaplen, 65535);
        let (mut ids, mut next_seq) = (HashMap::new(), HashMap::new());
        let mut count = 0;
        while !rem.is_empty() {
            let (r, pkt) = parser.next_packet(rem).unwrap();
            rem = r;
            count += 1;
            let p = SlicedPacket::from_ethernet(&pkt.data).unwrap();
            let Some(etherparse::NetSlice::Ipv4(ip)) = p.net else {
                panic!("not IPv4")
            };
            let Some(TransportSlice::Tcp(tcp)) = p.transport else {
                panic!("not TCP")
            };
            let h = ip.header().to_header();
            assert_eq!(h.header_checksum, h.calc_header_checksum());
            assert!(h.dont_fragment && h.time_to_live == 64);
            assert_eq!(
                tcp.checksum(),
                tcp.calc_checksum_ipv4(h.source, h.destination).unwrap()
            );
            assert!(tcp.payload().len() <= MSS);
            // IPv4 identification counts up per sender.
            if let Some(prev) = ids.insert(h.source, h.identification) {
                assert_eq!(h.identification, u16::wrapping_add(prev, 1));
            }
            // Sequence numbers continue where the previous segment ended, and
            // ACKs acknowledge everything the peer has sent.
            let (src, dst) = (tcp.source_port(), tcp.destination_port());
            if let Some(&n) = next_seq.get(&src) {
                assert_eq!(tcp.sequence_number(), n);
            }
            if tcp.ack() {
                assert_eq!(Some(&tcp.acknowledgment_number()), next_seq.get(&dst));
            }
            let used = tcp.payload().len() as u32 + u32::from(tcp.syn()) + u32::from(tcp.fin());
            next_seq.insert(src, tcp.sequence_number().wrapping_add(used));
        }
        // 3 handshake + 7 records (two of them 4 segments) + delayed ACKs + 3 closing.
        assert!(count > 3 + 13 + 3, "{count} packets");
    }

    #[test]
    fn writer_is_deterministic_and_clamps_time() {
        assert_eq!(conversation(5084).0, conversation(5084).0);
        assert_ne!(conversation(5084).0, conversation(5085).0);
        let (c, s) = (addr("10.1.1.1:33000"), addr("10.1.1.2:5084"));
        let mut w = TcpCaptureWriter::new(Vec::new(), c, s).unwrap();
        w.record(Direction::ClientToServer, at(T0_US + 50), b"first")
            .unwrap(); // implicit handshake
        w.record(Direction::ServerToClient, at(T0_US), b"earlier")
            .unwrap();
        w.record(Direction::ServerToClient, at(T0_US + 10), &[])
            .unwrap();
        w.close(at(T0_US + 100)).unwrap();
        assert!(matches!(
            w.record(Direction::ClientToServer, at(T0_US + 200), b"x"),
            Err(CaptureError::State { .. })
        ));
        assert!(matches!(
            w.handshake(at(T0_US + 200)),
            Err(CaptureError::State { .. })
        ));
        let streams = read_tcp_streams(&w.into_inner()).unwrap();
        let ts = (T0_US + 50) as i64 * 1000;
        assert_eq!(
            streams[0].client_to_server,
            vec![Chunk {
                ts_ns: ts,
                data: b"first".to_vec(),
                after_gap: false
            }]
        );
        assert_eq!(
            streams[0].server_to_client,
            vec![Chunk {
                ts_ns: ts,
                data: b"earlier".to_vec(),
                after_gap: false
            }]
        );
        let mut w = TcpCaptureWriter::new(Vec::new(), c, s).unwrap();
        assert!(matches!(
            w.handshake(UNIX_EPOCH - Duration::from_secs(1)),
            Err(CaptureError::Timestamp { .. })
        ));
    }

    // ----- hand-built captures -----

    const CLIENT: &str = "10.0.0.1:50000";
    const SERVER: &str = "10.0.0.2:5084";
    const CLIENT_ISN: u32 = 0xFFFF_FFF0; // the client's data wraps past 2^32
    const SERVER_ISN: u32 = 0x1234_5678;
    const REPLY: &[u8] = b"reply from the reader";

    fn message() -> Vec<u8> {
        (0..3000u32).map(|i| (i * 7 + i / 251) as u8).collect()
    }

    /// An IPv4 packet carrying a TCP segment.
    fn ip_tcp(
        src: &str,
        dst: &str,
        seq: u32,
        ack: Option<u32>,
        syn: bool,
        payload: &[u8],
    ) -> Vec<u8> {
        let (src, dst) = (addr(src), addr(dst));
        let mut h = TcpHeader::new(src.port(), dst.port(), seq, 64240);
        h.syn = syn;
        h.psh = !payload.is_empty();
        if let Some(a) = ack {
            h.ack = true;
            h.acknowledgment_number = a;
        }
        let mut v = Vec::new();
        PacketBuilder::ipv4(src.ip().octets(), dst.ip().octets(), 64)
            .tcp_header(h)
            .write(&mut v, payload)
            .unwrap();
        v
    }

    /// `(timestamp µs, IP packet)` list: handshake (optional), the message in
    /// six 500-byte segments sent out of order, with a duplicate and an
    /// overlapping retransmission, optionally one segment lost, then a reply.
    fn scenario(with_syn: bool, lost: Option<usize>) -> Vec<(u64, Vec<u8>)> {
        let msg = message();
        let (cs, ss) = (CLIENT_ISN.wrapping_add(1), SERVER_ISN.wrapping_add(1));
        let seg = |i: usize| {
            let seq = cs.wrapping_add(500 * i as u32);
            ip_tcp(
                CLIENT,
                SERVER,
                seq,
                Some(ss),
                false,
                &msg[500 * i..500 * (i + 1)],
            )
        };
        let mut pkts = Vec::new();
        if with_syn {
            pkts.push(ip_tcp(CLIENT, SERVER, CLIENT_ISN, None, true, &[]));
            pkts.push(ip_tcp(SERVER, CLIENT, SERVER_ISN, Some(cs), true, &[]));
            pkts.push(ip_tcp(CLIENT, SERVER, cs, Some(ss), false, &[]));
        }
        for i in [0, 2, 1, 1, 3] {
            if Some(i) != lost {
                pkts.push(seg(i));
            }
        }
        pkts.push(ip_tcp(
            CLIENT,
            SERVER,
            cs.wrapping_add(1750),
            Some(ss),
            false,
            &msg[1750..2250],
        ));
        pkts.extend([seg(4), seg(5)]);
        pkts.push(ip_tcp(
            SERVER,
            CLIENT,
            ss,
            Some(cs.wrapping_add(3000)),
            false,
            REPLY,
        ));
        pkts.into_iter()
            .enumerate()
            .map(|(i, p)| (T0_US + 1000 * i as u64, p))
            .collect()
    }

    /// Link-layer headers (for an IPv4 payload) of each supported link type.
    fn link_header(link: u32) -> Vec<u8> {
        let mut eth = SERVER_MAC.to_vec();
        eth.extend(CLIENT_MAC);
        match link {
            1 => [eth, vec![0x08, 0x00]].concat(),
            10001 => [eth, vec![0x81, 0x00, 0x00, 0x2A, 0x08, 0x00]].concat(), // VLAN 42
            113 => vec![0, 0, 0, 1, 0, 6, 2, 0, 0, 0, 0, 1, 0, 0, 0x08, 0x00],
            276 => vec![
                0x08, 0x00, 0, 0, 0, 0, 0, 1, 0, 1, 0, 6, 2, 0, 0, 0, 0, 1, 0, 0,
            ],
            0 => 2u32.to_le_bytes().to_vec(),
            10000 => 2u32.to_be_bytes().to_vec(), // NULL written on a big-endian host
            108 => 2u32.to_be_bytes().to_vec(),
            _ => Vec::new(),
        }
    }

    fn file_link(link: u32) -> u32 {
        match link {
            10001 => 1,
            10000 => 0,
            l => l,
        }
    }

    fn frames(link: u32, pkts: &[(u64, Vec<u8>)]) -> Vec<(u64, Vec<u8>)> {
        pkts.iter()
            .map(|(t, p)| (*t, [link_header(link), p.clone()].concat()))
            .collect()
    }

    fn pcap(
        link: u32,
        pkts: &[(u64, Vec<u8>)],
        endianness: Endianness,
        res: TsResolution,
    ) -> Vec<u8> {
        let header = PcapHeader {
            datalink: DataLink::from(file_link(link)),
            endianness,
            ts_resolution: res,
            ..Default::default()
        };
        let mut w = PcapWriter::with_header(Vec::new(), header).unwrap();
        for (ts, f) in frames(link, pkts) {
            w.write_packet(&PcapPacket::new(
                Duration::from_micros(ts),
                f.len() as u32,
                &f,
            ))
            .unwrap();
        }
        w.into_writer()
    }

    fn pcapng(
        link: u32,
        pkts: &[(u64, Vec<u8>)],
        tsresol: Option<u8>,
        endianness: Endianness,
    ) -> Vec<u8> {
        let mut w = PcapNgWriter::with_endianness(Vec::new(), endianness).unwrap();
        let options = tsresol
            .map(|r| vec![InterfaceDescriptionOption::IfTsResol(r)])
            .unwrap_or_default();
        w.write_pcapng_block(InterfaceDescriptionBlock {
            linktype: DataLink::from(file_link(link)),
            snaplen: 65535,
            options,
        })
        .unwrap();
        for (ts, f) in frames(link, pkts) {
            // pcap-file writes the raw value: nanoseconds for tsresol 9, microseconds by default.
            let raw = if tsresol == Some(9) { ts * 1000 } else { ts };
            let data = Cow::Borrowed(&f[..]);
            let epb = EnhancedPacketBlock {
                interface_id: 0,
                timestamp: Duration::from_nanos(raw),
                original_len: f.len() as u32,
                data,
                options: vec![],
            };
            w.write_pcapng_block(epb).unwrap();
        }
        w.into_inner()
    }

    fn classic(link: u32, pkts: &[(u64, Vec<u8>)]) -> Vec<u8> {
        pcap(link, pkts, Endianness::Little, TsResolution::MicroSecond)
    }

    fn concat(chunks: &[Chunk]) -> Vec<u8> {
        chunks.iter().flat_map(|c| c.data.clone()).collect()
    }

    fn check_scenario(streams: &[TcpStream]) {
        assert_eq!(streams.len(), 1);
        let st = &streams[0];
        assert_eq!(
            (st.client, st.server),
            (CLIENT.parse().unwrap(), SERVER.parse().unwrap())
        );
        assert_eq!(concat(&st.client_to_server), message());
        assert_eq!(concat(&st.server_to_client), REPLY);
        assert_eq!(st.gaps, 0);
        assert!(st
            .client_to_server
            .iter()
            .chain(&st.server_to_client)
            .all(|c| !c.after_gap));
        // First segment at packet 3 (t0 + 3 ms); segment 2 (packet 4) became
        // contiguous only with segment 1 (packet 5).
        let ts: Vec<i64> = st.client_to_server.iter().map(|c| c.ts_ns).collect();
        let ms = |i: i64| (T0_US as i64 + 1000 * i) * 1000;
        assert_eq!(ts[..3], [ms(3), ms(5), ms(5)]);
        assert!(ts.windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn reorder_duplicates_overlap_and_wraparound_on_every_link_type() {
        let pkts = scenario(true, None);
        for link in [1, 10001, 113, 276, 101, 228, 0, 10000, 108] {
            let cap = read_tcp_capture(&classic(link, &pkts)).unwrap();
            check_scenario(&cap.streams);
            assert_eq!(
                (cap.stats.packets, cap.stats.tcp_packets),
                (pkts.len(), pkts.len()),
                "link {link}"
            );
        }
    }

    #[test]
    fn pcapng_and_other_pcap_variants_read_identically() {
        let pkts = scenario(true, None);
        let reference = read_tcp_streams(&classic(1, &pkts)).unwrap();
        let variants = [
            pcapng(1, &pkts, Some(9), Endianness::Little),
            pcapng(1, &pkts, None, Endianness::Big),
            pcapng(113, &pkts, Some(6), Endianness::Little),
            pcap(1, &pkts, Endianness::Big, TsResolution::NanoSecond),
            pcap(1, &pkts, Endianness::Little, TsResolution::NanoSecond),
            pcap(1, &pkts, Endianness::Big, TsResolution::MicroSecond),
        ];
        for v in variants {
            assert_eq!(read_tcp_streams(&v).unwrap(), reference);
        }
        // The writer's own output as pcapng.
        let (written, _) = conversation(5084);
        let (mut rem, parser) = PcapParser::new(&written).unwrap();
        let mut pkts = Vec::new();
        while !rem.is_empty() {
            let (r, p) = parser.next_packet(rem).unwrap();
            rem = r;
            pkts.push((p.timestamp.as_micros() as u64, p.data[14..].to_vec()));
        }
        assert_eq!(
            read_tcp_streams(&pcapng(1, &pkts, Some(9), Endianness::Little)).unwrap(),
            read_tcp_streams(&written).unwrap()
        );
    }

    #[test]
    fn lost_segment_is_a_gap() {
        let st = &read_tcp_streams(&classic(1, &scenario(true, Some(2)))).unwrap()[0];
        let msg = message();
        assert_eq!(st.gaps, 1);
        assert_eq!(
            concat(&st.client_to_server),
            [&msg[..1000], &msg[1500..]].concat()
        );
        let flagged: Vec<usize> = st
            .client_to_server
            .iter()
            .map(|c| c.data.len())
            .scan(0, |pos, len| {
                *pos += len;
                Some(*pos - len)
            })
            .zip(&st.client_to_server)
            .filter(|(_, c)| c.after_gap)
            .map(|(p, _)| p)
            .collect();
        assert_eq!(
            flagged,
            [1000],
            "one resync point, where byte 1500 of the message starts"
        );
    }

    #[test]
    fn missing_handshake_uses_ports_and_lowest_sequence() {
        let pkts = scenario(false, None);
        let st = &read_tcp_streams(&classic(1, &pkts)).unwrap()[0];
        assert_eq!(st.client, CLIENT.parse().unwrap());
        assert_eq!(
            (concat(&st.client_to_server), concat(&st.server_to_client)),
            (message(), REPLY.to_vec())
        );
        assert!(st.client_to_server[0].after_gap && st.server_to_client[0].after_gap);
        assert_eq!(st.gaps, 0);
        // Server speaks first, from the higher port: the port rule still picks 50000.
        let st = &read_tcp_streams(&classic(1, &pkts[pkts.len() - 1..])).unwrap()[0];
        assert_eq!(st.client, CLIENT.parse().unwrap());
    }

    #[test]
    fn several_connections_port_reuse_and_skipped_packets() {
        let mut pkts = scenario(true, None);
        // A second connection interleaved, on another client port.
        let other = ip_tcp("10.0.0.3:41000", SERVER, 99, None, true, &[]);
        let other_data = ip_tcp("10.0.0.3:41000", SERVER, 100, Some(1), false, b"second");
        pkts.insert(1, (T0_US + 500, other));
        pkts.push((T0_US + 20_000, other_data));
        // The first tuple reused with a new ISN: a third connection.
        pkts.push((T0_US + 30_000, ip_tcp(CLIENT, SERVER, 5, None, true, &[])));
        pkts.push((
            T0_US + 31_000,
            ip_tcp(CLIENT, SERVER, 6, Some(0), false, b"third"),
        ));
        // Non-TCP: a UDP datagram.
        let mut udp = Vec::new();
        PacketBuilder::ipv4([10, 0, 0, 1], [10, 0, 0, 2], 64)
            .udp(5000, 5001)
            .write(&mut udp, b"udp")
            .unwrap();
        pkts.push((T0_US + 40_000, udp));
        let cap = read_tcp_capture(&classic(1, &pkts)).unwrap();
        assert_eq!(cap.stats.non_tcp, 1);
        let firsts: Vec<usize> = cap.streams.iter().map(|s| s.first_packet).collect();
        assert_eq!(firsts, [0, 1, pkts.len() - 3]);
        check_scenario(&cap.streams[..1]);
        assert_eq!(concat(&cap.streams[1].client_to_server), b"second");
        assert_eq!(concat(&cap.streams[2].client_to_server), b"third");
        // An unsupported link type is skipped and counted.
        let cap = read_tcp_capture(&classic(147, &pkts)).unwrap();
        assert_eq!(
            (cap.streams.len(), cap.stats.unsupported_link_type),
            (0, pkts.len())
        );
    }

    #[test]
    fn ipv6_connection() {
        let (c, s) = (
            "[2001:db8::1]:45000".parse::<SocketAddr>().unwrap(),
            "[2001:db8::2]:5084".parse::<SocketAddr>().unwrap(),
        );
        let seg = |from: SocketAddr, to: SocketAddr, seq, syn, payload: &[u8]| {
            let (SocketAddr::V6(from), SocketAddr::V6(to)) = (from, to) else {
                unreachable!()
            };
            let mut h = TcpHeader::new(from.port(), to.port(), seq, 1000);
            h.syn = syn;
            let mut v = Vec::new();
            PacketBuilder::ipv6(from.ip().octets(), to.ip().octets(), 64)
                .tcp_header(h)
                .write(&mut v, payload)
                .unwrap();
            (T0_US, v)
        };
        let pkts = [
            seg(c, s, 7, true, &[]),
            seg(c, s, 13, false, b"world"),
            seg(c, s, 8, false, b"hello"),
        ];
        let st = &read_tcp_streams(&classic(229, &pkts)).unwrap()[0];
        assert_eq!((st.client, st.server, st.gaps), (c, s, 0));
        assert_eq!(concat(&st.client_to_server), b"helloworld");
    }

    /// A record header in the middle whose captured length cannot be (0xFFFFFFF0): that record
    /// is skipped to the next plausible one and every later packet is still read; the missing
    /// TCP bytes are a gap, and nothing is called truncated.
    #[test]
    fn a_damaged_record_in_the_middle_is_skipped_and_reading_goes_on() {
        let pkts = scenario(true, None);
        let good = classic(1, &pkts);
        let whole = read_tcp_capture(&good).unwrap();
        // Record 7 carries bytes 1500..2000 of the client's message (seg(3) of the scenario):
        // its offset is the file header, then seven records (16-byte header, Ethernet frame).
        let third = 24 + pkts[..7].iter().map(|p| 16 + 14 + p.1.len()).sum::<usize>();
        let mut bad = good.clone();
        bad[third + 8..third + 12].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
        let cap = read_tcp_capture(&bad).unwrap();
        assert_eq!(cap.stats.truncated_at, None);
        assert_eq!(cap.stats.corrupt_records.len(), 1, "{:?}", cap.stats);
        assert_eq!(cap.stats.corrupt_records[0].offset, third);
        assert_eq!(cap.stats.packets, whole.stats.packets - 1);
        assert_eq!(whole.streams[0].gaps, 0);
        assert_eq!(
            cap.streams[0].gaps, 1,
            "the skipped packet's bytes are a gap"
        );
        // A cut at the end stays a truncation, not a damaged record.
        let cut = read_tcp_capture(&good[..good.len() - 5]).unwrap();
        assert!(cut.stats.corrupt_records.is_empty());
        assert!(cut.stats.truncated_at.is_some());
    }

    #[test]
    fn errors_say_what_and_where() {
        assert!(matches!(
            read_tcp_streams(b""),
            Err(CaptureError::NotACapture { .. })
        ));
        assert!(matches!(
            read_tcp_streams(b"GIF89a......................"),
            Err(CaptureError::NotACapture { .. })
        ));
        assert!(matches!(
            read_tcp_streams(&[0xD4, 0xC3, 0xB2, 0xA1, 2, 0]),
            Err(CaptureError::BadFile { offset: 0, .. })
        ));
        // A final record cut short is ignored and reported.
        let full = classic(1, &scenario(true, None));
        let cap = read_tcp_capture(&full[..full.len() - 5]).unwrap();
        assert_eq!(
            cap.stats.truncated_at,
            Some(full.len() - 16 - 14 - 20 - 20 - REPLY.len())
        );
        assert_eq!(concat(&cap.streams[0].server_to_client), b"");
        // A packet larger than the limit.
        let header = PcapHeader {
            snaplen: 1 << 20,
            endianness: Endianness::Little,
            ..Default::default()
        };
        let mut w = PcapWriter::with_header(Vec::new(), header).unwrap();
        let small = ip_tcp(CLIENT, SERVER, 1, None, true, &[]);
        w.write_packet(&PcapPacket::new(Duration::ZERO, small.len() as u32, &small))
            .unwrap();
        let huge = vec![0u8; MAX_PACKET_BYTES + 1];
        w.write_packet(&PcapPacket::new(Duration::ZERO, huge.len() as u32, &huge))
            .unwrap();
        let err = read_tcp_streams(&w.into_writer()).unwrap_err();
        let offset = 24 + 16 + small.len();
        assert!(
            matches!(err, CaptureError::BadPacket { packet: 1, offset: o, .. } if o == offset),
            "{err}"
        );
        assert!(err.to_string().contains("packet #1"), "{err}");
        // A pcapng packet on an interface that was never described.
        let mut w = PcapNgWriter::new(Vec::new()).unwrap();
        let data = Cow::Borrowed(&small[..]);
        let epb = EnhancedPacketBlock {
            interface_id: 3,
            timestamp: Duration::ZERO,
            original_len: small.len() as u32,
            data,
            options: vec![],
        };
        w.write_block(&Block::EnhancedPacket(epb)).unwrap_err(); // pcap-file refuses; write it raw
        let mut file = w.into_inner();
        let mut body = 3u32.to_le_bytes().to_vec();
        body.extend([0u8; 8]);
        body.extend((small.len() as u32).to_le_bytes());
        body.extend((small.len() as u32).to_le_bytes());
        body.extend(&small);
        body.resize(body.len().div_ceil(4) * 4, 0);
        let len = (body.len() as u32 + 12).to_le_bytes();
        let shb_len = file.len();
        file.extend([6, 0, 0, 0].iter().chain(&len).chain(&body).chain(&len));
        let err = read_tcp_streams(&file).unwrap_err();
        assert!(
            matches!(err, CaptureError::BadPacket { packet: 0, offset, .. } if offset == shb_len),
            "{err}"
        );
    }

    #[test]
    fn reads_from_path() {
        let path =
            std::env::temp_dir().join(format!("tagsight-capture-path-{}.pcap", std::process::id()));
        std::fs::write(&path, classic(1, &scenario(true, None))).unwrap();
        let streams = read_tcp_streams_from_path(&path);
        std::fs::remove_file(&path).unwrap();
        check_scenario(&streams.unwrap());
        assert!(matches!(
            read_tcp_streams_from_path(&path),
            Err(CaptureError::File { .. })
        ));
    }

    #[test]
    fn tshark_finds_no_tcp_problems() {
        let Ok(out) = std::process::Command::new("tshark")
            .arg("--version")
            .output()
        else {
            println!("tshark is not installed: skipping the tshark check");
            return;
        };
        assert!(out.status.success());
        let (pcap, _) = conversation(5084);
        let path = std::env::temp_dir().join(format!(
            "tagsight-capture-tshark-{}.pcap",
            std::process::id()
        ));
        std::fs::write(&path, &pcap).unwrap();
        let out = std::process::Command::new("tshark")
            .arg("-r")
            .arg(&path)
            .args([
                "-o",
                "tcp.check_checksum:TRUE",
                "-o",
                "ip.check_checksum:TRUE",
            ])
            .args([
                "-T",
                "fields",
                "-E",
                "separator=|",
                "-e",
                "frame.number",
                "-e",
                "tcp.analysis.flags",
            ])
            .args([
                "-e",
                "_ws.expert.severity",
                "-e",
                "_ws.expert.message",
                "-e",
                "_ws.col.Protocol",
                "-e",
                "_ws.col.Info",
            ])
            .output()
            .unwrap();
        std::fs::remove_file(&path).unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "tshark failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines.len() > 19, "{text}");
        for line in &lines {
            let fields: Vec<&str> = line.split('|').collect();
            assert_eq!(fields.get(1), Some(&""), "TCP analysis flag: {line}");
            // Warnings (0x00600000) and errors (bad checksums, malformed
            // packets); notes are benign here ("initiates the connection
            // closing") and retransmissions are caught by tcp.analysis.flags.
            let severities = fields.get(2).copied().unwrap_or("");
            for sev in severities.split(',').filter(|s| !s.is_empty()) {
                assert!(
                    sev.parse::<u32>().unwrap_or(u32::MAX) < 0x0060_0000,
                    "expert info: {line}"
                );
            }
        }
        assert!(
            lines.iter().any(|l| l.contains("LLRP")),
            "LLRP not dissected:\n{text}"
        );
        println!("{text}");
    }

    // ----- robustness -----

    fn samples() -> Vec<Vec<u8>> {
        let pkts = scenario(true, None);
        let few = &pkts[..6];
        vec![
            classic(1, few),
            classic(276, few),
            classic(0, few),
            pcapng(1, few, Some(9), Endianness::Little),
            pcapng(113, few, None, Endianness::Big),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn random_bytes_never_panic(data in proptest::collection::vec(any::<u8>(), 0..2048), magic in 0usize..5) {
            let mut data = data;
            let magics: [&[u8]; 5] = [&[], &[0xD4, 0xC3, 0xB2, 0xA1], &[0xA1, 0xB2, 0x3C, 0x4D], &[0x0A, 0x0D, 0x0D, 0x0A], &[0x0A, 0x0D, 0x0D, 0x0A, 0x1C, 0, 0, 0, 0x4D, 0x3C, 0x2B, 0x1A]];
            data.splice(0..0, magics[magic].iter().copied());
            let _ = read_tcp_capture(&data);
        }

        #[test]
        fn mutated_captures_never_panic(
            which in 0usize..5,
            edits in proptest::collection::vec((any::<u16>(), any::<u8>(), any::<bool>()), 1..12),
            cut in any::<u16>(),
        ) {
            let mut data = samples().swap_remove(which);
            for (pos, byte, near_start) in edits {
                // Half the edits hit the headers near the start of the file.
                let len = if near_start { data.len().min(160) } else { data.len() };
                let at = usize::from(pos) % len;
                data[at] = byte;
            }
            let _ = read_tcp_capture(&data);
            data.truncate(usize::from(cut) % (data.len() + 1));
            let _ = read_tcp_capture(&data);
        }
    }
}
