//! One LLRP TCP connection from the client side: framed I/O, message IDs, request/response
//! matching with timeouts, keepalive acknowledgement, and a tap that sees every byte (for
//! `--pcap` capture). Messages that arrive while a response is awaited are queued, not lost.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::time::Duration;

use bytes::Bytes;
use futures::{SinkExt, StreamExt};
use tokio::net::TcpStream;
use tokio_util::codec::Framed;

use crate::framer::{Frame, FrameError, LlrpCodec};
use crate::message::{msg_type, type_name, Message, MessageBody};
use crate::params::status::LlrpStatus;
use crate::tls::{describe_handshake_error, describe_session_error, LlrpStream, TlsClient};

use super::ClientError;

/// Which way bytes travelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Client to reader.
    ToReader,
    /// Reader to client.
    FromReader,
}

/// Sees the conversation: connection, every message in each direction, close. Used to write
/// a pcap of a live session.
pub trait Tap: Send {
    /// The TCP connection was established.
    fn connected(&mut self, local: SocketAddr, peer: SocketAddr);
    /// A whole message went `dir`.
    fn message(&mut self, dir: Direction, bytes: &[u8]);
    /// The connection was closed.
    fn closed(&mut self);
}

/// A framed connection to a reader: plain TCP, or TLS over TCP.
pub struct Connection {
    framed: Framed<LlrpStream, LlrpCodec>,
    /// The reader's address as given (for errors).
    addr: String,
    next_id: u32,
    pending: VecDeque<Frame>,
    tap: Option<Box<dyn Tap>>,
    response_timeout: Duration,
    /// Messages that failed to decode (counted, skipped).
    pub decode_errors: u64,
    /// Unsolicited messages dropped because too many queued while a response was awaited.
    pub dropped_while_waiting: u64,
}

/// Most unsolicited messages kept while a response is awaited.
const MAX_PENDING: usize = 4096;

impl Connection {
    /// Connects within `timeout`; with `tls`, then runs the TLS handshake within `timeout`
    /// again. There is no plaintext fallback: a failed handshake is an error.
    ///
    /// The tap sees the LLRP messages as they are before encryption and after decryption, on
    /// the TCP connection's addresses.
    ///
    /// # Errors
    /// [`ClientError::Connect`] on refusal or timeout, [`ClientError::Tls`] when the handshake
    /// fails or times out.
    pub async fn connect(
        addr: &str,
        timeout: Duration,
        response_timeout: Duration,
        max_message_len: usize,
        tls: Option<&TlsClient>,
        mut tap: Option<Box<dyn Tap>>,
    ) -> Result<Self, ClientError> {
        let tcp = tokio::time::timeout(timeout, TcpStream::connect(addr))
            .await
            .map_err(|_| ClientError::Connect(format!("{addr}: no answer within {timeout:?}")))?
            .map_err(|e| ClientError::Connect(format!("{addr}: {e}")))?;
        tcp.set_nodelay(true).ok();
        let (local, peer) = (tcp.local_addr(), tcp.peer_addr());
        let stream = match tls {
            None => LlrpStream::Tcp(tcp),
            Some(tls) => tokio::time::timeout(timeout, tls.handshake(tcp))
                .await
                .map_err(|_| {
                    ClientError::Tls(format!(
                        "{addr}: TLS handshake not done within {timeout:?} (is LLRP over TLS \
                         enabled on this port?)"
                    ))
                })?
                .map_err(|e| ClientError::Tls(describe_handshake_error(addr, &e)))?,
        };
        if let (Some(tap), Ok(l), Ok(p)) = (tap.as_mut(), local, peer) {
            tap.connected(l, p);
        }
        Ok(Self {
            framed: Framed::new(stream, LlrpCodec::new(max_message_len)),
            addr: addr.to_owned(),
            next_id: 1,
            pending: VecDeque::new(),
            tap,
            response_timeout,
            decode_errors: 0,
            dropped_while_waiting: 0,
        })
    }

    /// Sends a message with a fresh ID; returns the ID.
    ///
    /// # Errors
    /// [`ClientError::Io`].
    pub async fn send(&mut self, body: MessageBody) -> Result<u32, ClientError> {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1).max(1);
        self.send_with_id(id, body).await?;
        Ok(id)
    }

    /// Sends a message with the given ID (replies such as KEEPALIVE_ACK).
    ///
    /// # Errors
    /// [`ClientError::Io`].
    pub async fn send_with_id(&mut self, id: u32, body: MessageBody) -> Result<(), ClientError> {
        let bytes = Bytes::from(Message::new(id, body).encode());
        if let Some(tap) = self.tap.as_mut() {
            tap.message(Direction::ToReader, &bytes);
        }
        let r = self.framed.send(bytes).await;
        r.map_err(|e| frame_err(&self.addr, e))
    }

    /// The next frame from the reader: a queued one first, else from the socket.
    /// KEEPALIVEs are acknowledged here and still returned (the watchdog feeds on them).
    ///
    /// # Errors
    /// [`ClientError::Closed`] at end of stream, [`ClientError::Io`], or
    /// [`ClientError::Frame`] when the stream cannot be resynchronised.
    pub async fn next_frame(&mut self) -> Result<Frame, ClientError> {
        if let Some(f) = self.pending.pop_front() {
            return Ok(f);
        }
        self.read_frame().await
    }

    async fn read_frame(&mut self) -> Result<Frame, ClientError> {
        let f = match self.framed.next().await {
            Some(Ok(f)) => f,
            Some(Err(e)) => return Err(frame_err(&self.addr, e)),
            None => return Err(ClientError::Closed),
        };
        if let Some(tap) = self.tap.as_mut() {
            tap.message(Direction::FromReader, &f.bytes);
        }
        if f.header.ty == msg_type::KEEPALIVE {
            self.send_with_id(f.header.id, MessageBody::KeepaliveAck)
                .await?;
        }
        Ok(f)
    }

    /// Sends a request and waits for the response with the same ID, queueing whatever else
    /// arrives meanwhile. A response with a failed LLRPStatus, or an ERROR_MESSAGE, is
    /// [`ClientError::Rejected`].
    ///
    /// # Errors
    /// [`ClientError::Timeout`], [`ClientError::Rejected`], I/O and decoding errors.
    pub async fn request(&mut self, body: MessageBody) -> Result<Message, ClientError> {
        let request = type_name(body.msg_type());
        let id = self.send(body).await?;
        let deadline = tokio::time::Instant::now() + self.response_timeout;
        loop {
            let f = tokio::time::timeout_at(deadline, self.read_frame())
                .await
                .map_err(|_| ClientError::Timeout {
                    request,
                    after: self.response_timeout,
                })??;
            let is_reply = f.header.id == id
                && !matches!(
                    f.header.ty,
                    msg_type::KEEPALIVE
                        | msg_type::RO_ACCESS_REPORT
                        | msg_type::READER_EVENT_NOTIFICATION
                );
            if !is_reply {
                // Bounded: a reader still inventorying from an earlier session can push reports
                // faster than setup completes; the oldest are dropped and counted.
                if self.pending.len() >= MAX_PENDING {
                    self.pending.pop_front();
                    self.dropped_while_waiting += 1;
                }
                self.pending.push_back(f);
                continue;
            }
            let m = f
                .decode()
                .map_err(|e| ClientError::Decode { request, error: e })?;
            if let Some(status) = m.body.status() {
                if !status.is_success() {
                    return Err(ClientError::Rejected {
                        request,
                        status: Box::new(status.clone()),
                    });
                }
            }
            return Ok(m);
        }
    }

    /// Shuts the socket down and tells the tap.
    pub async fn close(mut self) {
        let _ = SinkExt::<Bytes>::close(&mut self.framed).await;
        if let Some(mut tap) = self.tap.take() {
            tap.closed();
        }
    }
}

impl Drop for Connection {
    fn drop(&mut self) {
        if let Some(mut tap) = self.tap.take() {
            tap.closed();
        }
    }
}

fn frame_err(addr: &str, e: FrameError) -> ClientError {
    match e {
        FrameError::Io(e) => match describe_session_error(addr, &e) {
            Some(tls) => ClientError::Tls(tls),
            None => ClientError::Io(e.to_string()),
        },
        FrameError::BadHeader(e) => ClientError::Frame(e),
    }
}

/// Describes a failed LLRPStatus for humans: code name, description and the offending
/// parameter and field.
pub fn describe_status(s: &LlrpStatus) -> String {
    use crate::params::status::status_code::name;
    let mut out = format!("{} ({})", name(s.status_code), s.status_code);
    if !s.error_description.is_empty() {
        out.push_str(&format!(": {}", s.error_description));
    }
    if let Some(f) = &s.field_error {
        out.push_str(&format!("; field {} {}", f.field_num, name(f.error_code)));
    }
    let mut p = s.parameter_error.as_ref();
    while let Some(pe) = p {
        out.push_str(&format!(
            "; in parameter type {} {}",
            pe.parameter_type,
            name(pe.error_code)
        ));
        if let Some(f) = &pe.field_error {
            out.push_str(&format!(", field {} {}", f.field_num, name(f.error_code)));
        }
        p = pe.parameter_error.as_deref();
    }
    out
}
