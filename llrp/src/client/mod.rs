//! The async LLRP client for an Impinj R420 (tokio).
//!
//! A [`Session`] is one connection: connect with a timeout, wait for the reader's
//! ConnectionAttemptEvent, read the capabilities, configure (optionally from factory defaults;
//! keepalives; event notifications), enable the Impinj extensions, ADD / ENABLE / START the
//! ROSpec built from [`InventorySettings`], then yield [`TagRead`]s with their channel mapped
//! to a frequency through the hop table, until [`Session::stop`] (STOP_ROSPEC, DELETE_ROSPEC,
//! CLOSE_CONNECTION). A keepalive watchdog declares the link dead after missed keepalives.
//!
//! [`run`] supervises sessions: on any failure it reconnects with exponential backoff and
//! jitter and re-applies the whole configuration, reporting what happened as [`ClientEvent`]s.
//!
//! [`PcapTap`] records a session as a pcap file (`tagsight inventory --pcap`).

mod connection;
mod pcap_tap;
mod settings;

use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use crate::error::DecodeError;
use crate::fast::decode_ro_access_report;
use crate::message::{msg_type, MessageBody};
use crate::params::capabilities::ReaderCapabilities;
use crate::params::report::connection_status;
use crate::params::status::LlrpStatus;
use crate::tagread::TagRead;

pub use connection::{describe_status, Connection, Direction, Tap};
pub use pcap_tap::PcapTap;
pub use settings::{build_reader_config, build_rospec, InventorySettings, ReportFields};

/// What can go wrong talking to a reader.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// TCP connect failed or timed out.
    #[error("connect failed: {0}")]
    Connect(String),
    /// The TLS handshake failed (the reader's certificate refused, the peer does not speak TLS,
    /// a client certificate wanted...) or timed out: what and why.
    #[error("{0}")]
    Tls(String),
    /// The reader refused the connection in its ConnectionAttemptEvent.
    #[error("reader refused the connection (ConnectionAttemptEvent status {0}: another client is connected)")]
    Refused(u16),
    /// The socket failed.
    #[error("i/o: {0}")]
    Io(String),
    /// The reader closed the connection.
    #[error("connection closed by the reader")]
    Closed,
    /// The byte stream cannot be resynchronised.
    #[error("unrecoverable framing error: {0}")]
    Frame(DecodeError),
    /// A response did not decode.
    #[error("{request}: response did not decode: {error}")]
    Decode {
        request: &'static str,
        error: DecodeError,
    },
    /// No response in time.
    #[error("{request}: no response within {after:?}")]
    Timeout {
        request: &'static str,
        after: Duration,
    },
    /// The reader answered with a failed LLRPStatus.
    #[error("{request} rejected: {}", describe_status(status))]
    Rejected {
        request: &'static str,
        status: Box<LlrpStatus>,
    },
    /// A plaintext connection got no ConnectionAttemptEvent: a reader sends one at once, a
    /// TLS port waits for the client's handshake and sends nothing.
    #[error(
        "no ConnectionAttemptEvent within {0:?} of connecting: a reader sends one at once, \
         a port that speaks LLRP over TLS (5085 by default) sends nothing to a plaintext client \
         (configure TLS for it)"
    )]
    NoConnectionEvent(Duration),
    /// No keepalive from the reader for too long.
    #[error("link dead: no message for {0:?}")]
    LinkDead(Duration),
    /// The reader sent an unexpected message during setup.
    #[error("protocol: {0}")]
    Protocol(String),
    /// The requested settings cannot be applied to this reader.
    #[error("settings: {0}")]
    Settings(String),
}

/// How to reach and drive the reader.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// `host:port` (LLRP's port is 5084; LLRP over TLS, 5085).
    pub addr: String,
    /// TCP connect timeout.
    pub connect_timeout: Duration,
    /// How long to wait for each response.
    pub response_timeout: Duration,
    /// Keepalive period asked of the reader (KeepaliveSpec); zero disables keepalives.
    pub keepalive_interval: Duration,
    /// Missed keepalive periods after which the link is declared dead.
    pub keepalive_misses: u32,
    /// Send SET_READER_CONFIG with ResetToFactoryDefault first.
    pub reset_to_factory_defaults: bool,
    /// What to inventory and report.
    pub inventory: InventorySettings,
    /// Largest accepted message.
    pub max_message_len: usize,
    /// Reconnection backoff: first delay.
    pub backoff_initial: Duration,
    /// Reconnection backoff: largest delay.
    pub backoff_max: Duration,
    /// LLRP over TLS: `None` is plain TCP. Never a fallback from one to the other.
    pub tls: Option<crate::tls::TlsClient>,
}

impl ClientConfig {
    /// Defaults for a reader at `addr`: 5 s timeouts, keepalive every 2 s, 3 misses allowed,
    /// backoff 0.5 s doubling to 30 s.
    pub fn new(addr: impl Into<String>) -> Self {
        Self {
            addr: addr.into(),
            connect_timeout: Duration::from_secs(5),
            response_timeout: Duration::from_secs(5),
            keepalive_interval: Duration::from_secs(2),
            keepalive_misses: 3,
            reset_to_factory_defaults: false,
            inventory: InventorySettings::default(),
            max_message_len: crate::framer::DEFAULT_MAX_MESSAGE_LEN,
            backoff_initial: Duration::from_millis(500),
            backoff_max: Duration::from_secs(30),
            tls: None,
        }
    }
}

/// What the reader told us about itself, in the form the client uses.
#[derive(Debug, Clone, PartialEq)]
pub struct ReaderInfo {
    /// Full capabilities as decoded.
    pub capabilities: ReaderCapabilities,
    /// The hop table the ROSpec uses, kHz, in ChannelIndex order.
    pub hop_table_khz: Vec<u32>,
}

/// One configured, inventorying connection.
pub struct Session {
    conn: Connection,
    info: ReaderInfo,
    rospec_id: u32,
    last_heard: Instant,
    dead_after: Option<Duration>,
    /// Reader event notifications received (decoded), for the caller to inspect.
    pub events: Vec<crate::params::report::ReaderEventNotificationData>,
}

impl Session {
    /// Connects and configures; inventory runs when this returns.
    ///
    /// # Errors
    /// Any [`ClientError`] of the setup sequence.
    pub async fn start(cfg: &ClientConfig, tap: Option<Box<dyn Tap>>) -> Result<Self, ClientError> {
        let mut conn = Connection::connect(
            &cfg.addr,
            cfg.connect_timeout,
            cfg.response_timeout,
            cfg.max_message_len,
            cfg.tls.as_ref(),
            tap,
        )
        .await?;
        wait_for_connection_event(&mut conn, cfg.response_timeout, cfg.tls.is_some()).await?;
        let caps = conn
            .request(MessageBody::GetReaderCapabilities {
                requested_data: 0,
                custom: Vec::new(),
            })
            .await?;
        let MessageBody::GetReaderCapabilitiesResponse { capabilities, .. } = caps.body else {
            return Err(ClientError::Protocol(
                "capabilities response of the wrong type".into(),
            ));
        };
        let rospec = build_rospec(&cfg.inventory, &capabilities)?;
        let hop_table_khz = settings::hop_table_for(&cfg.inventory, &capabilities)?;
        if cfg.reset_to_factory_defaults {
            conn.request(MessageBody::SetReaderConfig {
                reset_to_factory_default: true,
                config: Default::default(),
            })
            .await?;
        }
        conn.request(MessageBody::ImpinjEnableExtensions).await?;
        conn.request(MessageBody::SetReaderConfig {
            reset_to_factory_default: false,
            config: build_reader_config(cfg.keepalive_interval),
        })
        .await?;
        // A clean slate: our ROSpec ID may survive from an earlier session.
        conn.request(MessageBody::DeleteRoSpec { rospec_id: 0 })
            .await?;
        let rospec_id = cfg.inventory.rospec_id;
        conn.request(MessageBody::AddRoSpec(rospec)).await?;
        conn.request(MessageBody::EnableRoSpec { rospec_id })
            .await?;
        conn.request(MessageBody::StartRoSpec { rospec_id }).await?;
        // ENABLE_EVENTS_AND_REPORTS has no response (LLRP 1.0.1 section 14.1.5).
        conn.send(MessageBody::EnableEventsAndReports).await?;
        let dead_after = (!cfg.keepalive_interval.is_zero())
            .then(|| cfg.keepalive_interval * cfg.keepalive_misses.max(1));
        Ok(Self {
            conn,
            info: ReaderInfo {
                capabilities,
                hop_table_khz,
            },
            rospec_id,
            last_heard: Instant::now(),
            dead_after,
            events: Vec::new(),
        })
    }

    /// What the reader reported about itself.
    pub fn info(&self) -> &ReaderInfo {
        &self.info
    }

    /// Messages that failed to decode and were skipped.
    pub fn decode_errors(&self) -> u64 {
        self.conn.decode_errors
    }

    /// Waits for the next RO_ACCESS_REPORT and appends its reads to `out`; returns how many.
    /// Keepalives are answered, events collected, undecodable messages counted and skipped.
    ///
    /// # Errors
    /// [`ClientError::LinkDead`] when the watchdog fires; I/O and framing errors.
    pub async fn next_reads(&mut self, out: &mut Vec<TagRead>) -> Result<usize, ClientError> {
        loop {
            let frame = match self.dead_after {
                Some(d) => tokio::time::timeout_at(self.last_heard + d, self.conn.next_frame())
                    .await
                    .map_err(|_| ClientError::LinkDead(d))??,
                None => self.conn.next_frame().await?,
            };
            self.last_heard = Instant::now();
            match frame.header.ty {
                msg_type::RO_ACCESS_REPORT => {
                    match decode_ro_access_report(&frame.bytes, &self.info.hop_table_khz, out) {
                        Ok(n) => return Ok(n),
                        Err(e) => {
                            self.conn.decode_errors += 1;
                            tracing::warn!(error = %e, "skipping undecodable RO_ACCESS_REPORT");
                        }
                    }
                }
                msg_type::READER_EVENT_NOTIFICATION => match frame.decode() {
                    Ok(m) => {
                        if let MessageBody::ReaderEventNotification(d) = m.body {
                            self.events.push(d);
                        }
                    }
                    Err(e) => {
                        self.conn.decode_errors += 1;
                        tracing::warn!(error = %e, "skipping undecodable event notification");
                    }
                },
                msg_type::ERROR_MESSAGE => {
                    if let Ok(m) = frame.decode() {
                        if let Some(s) = m.body.status() {
                            tracing::warn!(status = %describe_status(s), "reader sent ERROR_MESSAGE");
                        }
                    } else {
                        self.conn.decode_errors += 1;
                    }
                }
                _ => {} // KEEPALIVE (acknowledged by the connection), stray responses
            }
        }
    }

    /// Stops cleanly: STOP_ROSPEC, DELETE_ROSPEC, CLOSE_CONNECTION, then closes the socket.
    ///
    /// # Errors
    /// The first failing request (the socket is closed regardless).
    pub async fn stop(mut self) -> Result<(), ClientError> {
        let r = async {
            self.conn
                .request(MessageBody::StopRoSpec {
                    rospec_id: self.rospec_id,
                })
                .await?;
            self.conn
                .request(MessageBody::DeleteRoSpec {
                    rospec_id: self.rospec_id,
                })
                .await?;
            self.conn.request(MessageBody::CloseConnection).await?;
            Ok(())
        }
        .await;
        self.conn.close().await;
        r
    }
}

async fn wait_for_connection_event(
    conn: &mut Connection,
    timeout: Duration,
    tls: bool,
) -> Result<(), ClientError> {
    let deadline = Instant::now() + timeout;
    loop {
        let f = tokio::time::timeout_at(deadline, conn.next_frame())
            .await
            .map_err(|_| match tls {
                false => ClientError::NoConnectionEvent(timeout),
                true => ClientError::Timeout {
                    request: "ConnectionAttemptEvent",
                    after: timeout,
                },
            })??;
        if f.header.ty != msg_type::READER_EVENT_NOTIFICATION {
            continue;
        }
        let m = f.decode().map_err(|e| ClientError::Decode {
            request: "ConnectionAttemptEvent",
            error: e,
        })?;
        if let MessageBody::ReaderEventNotification(d) = m.body {
            if let Some(ev) = d.connection_attempt {
                return if ev.status == connection_status::SUCCESS {
                    Ok(())
                } else {
                    Err(ClientError::Refused(ev.status))
                };
            }
        }
    }
}

/// What a supervised client reports.
#[derive(Debug, Clone)]
pub enum ClientEvent {
    /// A session is configured and inventorying.
    Connected(Box<ReaderInfo>),
    /// Reads from one report.
    Reads(Vec<TagRead>),
    /// The session ended; a reconnect follows after `retry_in`.
    Disconnected {
        /// Why.
        reason: String,
        /// Delay before the next attempt.
        retry_in: Duration,
    },
    /// The client stopped (asked to, or the consumer went away).
    Stopped,
}

/// Exponential backoff with jitter: the delay before attempt `attempt` (0-based), uniformly
/// drawn from [d/2, d] with d = min(initial·2^attempt, max). `unit` in [0, 1) supplies the
/// randomness so the function stays pure and testable.
pub fn backoff_delay(initial: Duration, max: Duration, attempt: u32, unit: f64) -> Duration {
    let factor = 2f64.powi(attempt.min(30) as i32);
    let d = (initial.as_secs_f64() * factor).min(max.as_secs_f64());
    Duration::from_secs_f64(d * (0.5 + 0.5 * unit.clamp(0.0, 1.0)))
}

/// Runs sessions until `stop` turns true or the receiver of `events` is dropped, reconnecting
/// with [`backoff_delay`] after every failure. On stop the ROSpec is stopped and deleted and
/// the connection closed. `tap` makes one tap per connection (for pcap capture).
pub async fn run(
    cfg: ClientConfig,
    events: mpsc::Sender<ClientEvent>,
    mut stop: watch::Receiver<bool>,
    mut tap: impl FnMut() -> Option<Box<dyn Tap>> + Send,
) {
    let mut attempt = 0u32;
    loop {
        if *stop.borrow() {
            break;
        }
        let reason = tokio::select! {
            r = Session::start(&cfg, tap()) => match r {
                Ok(mut s) => {
                    attempt = 0;
                    if events.send(ClientEvent::Connected(Box::new(s.info().clone()))).await.is_err() {
                        let _ = s.stop().await;
                        return;
                    }
                    match stream_until_stopped(&mut s, &events, &mut stop).await {
                        Ok(()) => {
                            if let Err(e) = s.stop().await {
                                tracing::warn!(error = %e, "clean stop failed");
                            }
                            break;
                        }
                        Err(e) => e.to_string(),
                    }
                }
                Err(e) => e.to_string(),
            },
            _ = stop.changed() => break,
        };
        let retry_in = backoff_delay(
            cfg.backoff_initial,
            cfg.backoff_max,
            attempt,
            rand::random(),
        );
        attempt = attempt.saturating_add(1);
        tracing::warn!(%reason, ?retry_in, "reader session ended; reconnecting");
        if events
            .send(ClientEvent::Disconnected { reason, retry_in })
            .await
            .is_err()
        {
            return;
        }
        tokio::select! {
            _ = tokio::time::sleep(retry_in) => {}
            _ = stop.changed() => break,
        }
    }
    let _ = events.send(ClientEvent::Stopped).await;
}

/// Streams reads to `events` until `stop` (Ok) or a session failure (Err).
async fn stream_until_stopped(
    s: &mut Session,
    events: &mpsc::Sender<ClientEvent>,
    stop: &mut watch::Receiver<bool>,
) -> Result<(), ClientError> {
    let mut buf = Vec::new();
    loop {
        tokio::select! {
            r = s.next_reads(&mut buf) => {
                r?;
                if events.send(ClientEvent::Reads(std::mem::take(&mut buf))).await.is_err() {
                    return Ok(());
                }
            }
            _ = stop.changed() => return Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_and_is_capped() {
        let i = Duration::from_millis(500);
        let m = Duration::from_secs(30);
        assert_eq!(backoff_delay(i, m, 0, 1.0), Duration::from_millis(500));
        assert_eq!(backoff_delay(i, m, 1, 1.0), Duration::from_secs(1));
        assert_eq!(backoff_delay(i, m, 3, 0.0), Duration::from_secs(2));
        assert_eq!(backoff_delay(i, m, 20, 1.0), m);
        assert_eq!(backoff_delay(i, m, u32::MAX, 0.0), m / 2);
    }
}
