//! An LLRP server that behaves like the Impinj R420 of the conformance captures, for tests,
//! the demo and the scene simulator.
//!
//! It keeps one established connection at a time, as LLRP 1.0.1 section 18.1 asks: a second
//! (momentary) connection makes the emulator tell the established client so
//! (ConnectionAttemptEvent `Another_Connection_Attempted`); if that works, the newcomer gets
//! a ConnectionAttemptEvent `Failed_Client_Connection_Exists` and is closed, and if the
//! established connection is broken (the event cannot be written: a client that stopped
//! reading for [`EmulatorConfig::takeover_after`], or a socket error) the established
//! connection is closed and the newcomer becomes the established one. It answers every message
//! of an inventory session; validates ROSpecs ([`validate`]); holds AccessSpecs without
//! executing them (no access operations are emulated); sends keepalives per the client's
//! KeepaliveSpec; and while a ROSpec is active streams RO_ACCESS_REPORTs of the reads a
//! [`TagField`] produces, with the fields the ROReportSpec selects and the Impinj phase, peak
//! RSSI and Doppler once IMPINJ_ENABLE_EXTENSIONS succeeded.
//!
//! Output is queued and written as the socket takes it, so the emulator keeps answering,
//! ticking and watching for shutdown whatever the client does: a client that reads slower than
//! the field produces loses the reads beyond [`EmulatorConfig::report_backlog_bytes`] (counted,
//! and reported with a ReportBufferOverflowErrorEvent, as a reader whose report buffer is full
//! does); one whose socket takes nothing for [`EmulatorConfig::write_timeout`] is given up.
//! [`Faults`] switches and a [`FaultPlan`] inject the failures a client must survive.

pub mod field;
mod outbox;
pub mod r420;
pub mod validate;

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use bytes::Bytes;
use futures::StreamExt;
use tokio::io::{AsyncWriteExt, WriteHalf};
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch, Mutex};
use tokio::task::JoinHandle;
use tokio::time::Instant;
use tokio_util::codec::FramedRead;

use crate::framer::{Frame, LlrpCodec};
use crate::message::{msg_type, Message, MessageBody};
use crate::params::access::{AccessSpec, ACCESS_COMMAND_TYPE, ACCESS_SPEC_STOP_TRIGGER_TYPE};
use crate::params::capabilities::ReaderCapabilities;
use crate::params::config::{
    AccessReportSpec, AntennaProperties, EventsAndReports, GpiPortCurrentState, GpoWriteData,
    Identification, KeepaliveSpec, LlrpConfigurationStateValue, ReaderConfig,
};
use crate::params::custom::CustomParam;
use crate::params::report::{
    connection_status, ConnectionAttemptEvent, ConnectionCloseEvent, EpcParam,
    ReaderEventNotificationData, ReportBufferOverflowErrorEvent, RoSpecEvent, TagReportData,
};
use crate::params::rospec::ro_report_trigger;
use crate::params::rospec::{RoReportSpec, RoSpec, SpecParameter, TagReportContentSelector};
use crate::params::status::{status_code as sc, LlrpStatus, Timestamp};
use crate::tls::{LlrpStream, TlsServer};
use outbox::{Kind, Notice, Outbox};

pub use field::{FieldContext, FieldRead, SimpleField, TagField};
pub use r420::{r420_capabilities, Region};

pub use crate::clock::{Clock, SystemClock, VirtualClock};

/// Default [`EmulatorConfig::write_timeout`].
pub const DEFAULT_WRITE_TIMEOUT: Duration = Duration::from_secs(10);
/// Default [`EmulatorConfig::takeover_after`].
pub const DEFAULT_TAKEOVER_AFTER: Duration = Duration::from_secs(1);
/// Default [`EmulatorConfig::report_backlog_bytes`]: 4 MiB, about 50,000 single-read
/// RO_ACCESS_REPORTs with the Impinj fields (80 bytes each), or 50 ms of the fastest
/// [`SimpleField`] the CLI runs (10,000 tags, one read per µs).
pub const DEFAULT_REPORT_BACKLOG_BYTES: usize = 4 << 20;
/// With timer ticks, the most reader time one tick generates reads for, in tick periods: a
/// late tick leaves the rest to the next ones (which catch up at up to this many times real
/// time), so that the work of one tick stays bounded and the emulator keeps answering
/// whatever the load.
pub const MAX_TICK_SPAN_PERIODS: u32 = 4;
/// With timer ticks, how far the field may lag real time (a machine that cannot keep up with
/// the field's rate) before the oldest reads are skipped, counted in [`Stats::reads_skipped`].
pub const MAX_FIELD_LAG: Duration = Duration::from_secs(1);
/// Reports are queued in chunks of about this many bytes (whole messages): what an urgent
/// event (a ConnectionAttemptEvent, a shutdown's ConnectionCloseEvent) may wait behind.
const REPORT_CHUNK_BYTES: usize = 64 << 10;
/// How long a shutdown waits for the ConnectionCloseEvent to reach the client.
pub const CLOSE_GRACE: Duration = Duration::from_millis(250);
/// How long a refused connection's ConnectionAttemptEvent may take to write.
const REFUSE_GRACE: Duration = Duration::from_secs(1);
/// Momentary connections queued for the session to judge; more at once are refused outright.
const MOMENTARY_QUEUE: usize = 16;
/// With TLS, how long a new connection's handshake may take before it is dropped.
pub const TLS_HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);
/// With TLS, the most handshakes under way at once; connections beyond are closed at once.
const MAX_PENDING_HANDSHAKES: usize = 32;

/// What advances the tag field and sends the reports due.
#[derive(Clone)]
pub enum Ticks {
    /// A timer: every period of real (tokio) time.
    Every(Duration),
    /// The simulator: each new value (a reader-clock time, µs) advances the field to the
    /// clock's time; once every report due by then has been written to the socket, the
    /// emulator echoes that value on the `done` channel, so the driver knows it may collect.
    Manual {
        /// Times to advance to.
        advance: watch::Receiver<u64>,
        /// Echo of the last time fully reported.
        done: Arc<watch::Sender<u64>>,
    },
}

/// Emulator settings.
#[derive(Clone)]
pub struct EmulatorConfig {
    /// Region, which fixes the hop table.
    pub region: Region,
    /// Antenna ports.
    pub antennas: u16,
    /// What advances the field.
    pub ticks: Ticks,
    /// The reader clock.
    pub clock: Arc<dyn Clock>,
    /// How long output may wait on a client socket that takes no bytes before the emulator
    /// gives the client up and closes the connection (a client that stopped reading).
    pub write_timeout: Duration,
    /// How long the established client's socket must have taken no bytes, when a second
    /// connection arrives, for the emulator to judge the established connection broken and
    /// hand the reader to the newcomer (LLRP 1.0.1 section 18.1: the notice to the established
    /// connection "results in a TCP error").
    pub takeover_after: Duration,
    /// Most bytes of RO_ACCESS_REPORTs queued for a client that reads slower than the field
    /// produces, with timer ticks (manual ticks wait for the client instead). The reads beyond
    /// are dropped, counted in [`Stats::reads_dropped`] and announced with a
    /// ReportBufferOverflowErrorEvent.
    pub report_backlog_bytes: usize,
    /// Faults every session suffers at set times after its client connected.
    pub fault_plan: FaultPlan,
    /// LLRP over TLS: every connection is a TLS server handshake first (within
    /// [`TLS_HANDSHAKE_TIMEOUT`]); one that fails is closed and counted in
    /// [`Stats::tls_handshakes_failed`]. `None`: plain TCP.
    pub tls: Option<TlsServer>,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            region: Region::China,
            antennas: 4,
            ticks: Ticks::Every(Duration::from_millis(10)),
            clock: Arc::new(SystemClock),
            write_timeout: DEFAULT_WRITE_TIMEOUT,
            takeover_after: DEFAULT_TAKEOVER_AFTER,
            report_backlog_bytes: DEFAULT_REPORT_BACKLOG_BYTES,
            fault_plan: FaultPlan::default(),
            tls: None,
        }
    }
}

/// The next tick: a timer tick, or the next manual advance (its value).
async fn next_tick(timer: &mut Option<tokio::time::Interval>, ticks: &mut Ticks) -> Option<u64> {
    match (timer, ticks) {
        (Some(t), _) => {
            t.tick().await;
            None
        }
        (None, Ticks::Manual { advance, .. }) => {
            if advance.changed().await.is_err() {
                std::future::pending::<()>().await;
            }
            Some(*advance.borrow_and_update())
        }
        (None, Ticks::Every(_)) => std::future::pending().await,
    }
}

/// Failure injection, switchable while the emulator runs.
#[derive(Debug, Default)]
pub struct Faults {
    drop_connection: AtomicBool,
    stop_keepalives: AtomicBool,
    send_malformed: AtomicBool,
    send_error_message: AtomicBool,
    response_delay_ms: AtomicU64,
}

impl Faults {
    /// Drops the current client's TCP connection at the next tick, without a goodbye.
    pub fn drop_connection(&self) {
        self.drop_connection.store(true, Ordering::SeqCst);
    }
    /// Stops (true) or resumes (false) sending keepalives.
    pub fn stop_keepalives(&self, on: bool) {
        self.stop_keepalives.store(on, Ordering::SeqCst);
    }
    /// Sends one malformed RO_ACCESS_REPORT (a parameter longer than its message) at the next
    /// tick.
    pub fn send_malformed_frame(&self) {
        self.send_malformed.store(true, Ordering::SeqCst);
    }
    /// Sends one ERROR_MESSAGE (R_DeviceError) at the next tick.
    pub fn send_error_message(&self) {
        self.send_error_message.store(true, Ordering::SeqCst);
    }
    /// Delays every response by `d` (zero: no delay): each request is handled `d` after it
    /// arrived, in order, while reports, keepalives and shutdown go on.
    pub fn delay_responses(&self, d: Duration) {
        self.response_delay_ms
            .store(d.as_millis() as u64, Ordering::SeqCst);
    }
    fn take(flag: &AtomicBool) -> bool {
        flag.swap(false, Ordering::SeqCst)
    }
}

/// Faults each session suffers at set times after its client connected (checked at each
/// tick), for runs that cannot switch [`Faults`] by hand: `tagsight emulate`'s switches.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FaultPlan {
    /// Drop the connection, without a goodbye, this long after the client connected.
    pub drop_connection_after: Option<Duration>,
    /// Send no keepalives from this long after the client connected (zero: none at all).
    pub stop_keepalives_after: Option<Duration>,
    /// Send one malformed RO_ACCESS_REPORT this long after the client connected.
    pub malformed_report_after: Option<Duration>,
    /// Send one ERROR_MESSAGE (R_DeviceError) this long after the client connected.
    pub error_message_after: Option<Duration>,
}

/// Counters of what the emulator did.
#[derive(Debug, Default)]
pub struct Stats {
    /// Clients served (established connections).
    pub sessions: AtomicU64,
    /// Clients refused because one was connected.
    pub refused: AtomicU64,
    /// Momentary connections that became the established one because the established
    /// connection was broken (LLRP 1.0.1 section 18.1).
    pub takeovers: AtomicU64,
    /// Clients given up because their socket took no bytes for the write timeout.
    pub stalled_clients: AtomicU64,
    /// KEEPALIVE_ACKs received.
    pub keepalive_acks: AtomicU64,
    /// KEEPALIVEs sent.
    pub keepalives_sent: AtomicU64,
    /// Tag reads sent (queued for the client).
    pub reads_sent: AtomicU64,
    /// Tag reads dropped because the client's report backlog was full (it reads slower than
    /// the field produces).
    pub reads_dropped: AtomicU64,
    /// Tag reads skipped because the field lagged real time by more than [`MAX_FIELD_LAG`]
    /// (the emulator itself could not keep up with the field's rate on this machine).
    pub reads_skipped: AtomicU64,
    /// Messages received that did not decode.
    pub bad_messages: AtomicU64,
    /// TLS handshakes that failed or timed out (the client refused the certificate, spoke
    /// plaintext, sent nothing), or were not started because too many were under way.
    pub tls_handshakes_failed: AtomicU64,
}

/// A running emulator.
pub struct EmulatorHandle {
    /// Where it listens.
    pub addr: std::net::SocketAddr,
    /// Its fault switches.
    pub faults: Arc<Faults>,
    /// Its counters.
    pub stats: Arc<Stats>,
    shutdown: watch::Sender<bool>,
    task: JoinHandle<()>,
}

impl EmulatorHandle {
    /// Stops listening, closes the client (a ConnectionCloseEvent first, for at most
    /// [`CLOSE_GRACE`]) and waits for the tasks to end.
    pub async fn shutdown(self) {
        let _ = self.shutdown.send(true);
        let _ = self.task.await;
    }
}

/// Starts an emulator listening on `listen` (e.g. `127.0.0.1:0`) over `field`.
///
/// # Errors
/// When the address cannot be bound.
pub async fn spawn(
    listen: &str,
    cfg: EmulatorConfig,
    field: Box<dyn TagField>,
) -> std::io::Result<EmulatorHandle> {
    let listener = TcpListener::bind(listen).await?;
    let addr = listener.local_addr()?;
    let faults = Arc::new(Faults::default());
    let stats = Arc::new(Stats::default());
    let (shutdown, rx) = watch::channel(false);
    let shared = Arc::new(Shared {
        cfg,
        faults: faults.clone(),
        stats: stats.clone(),
        field: Mutex::new(field),
    });
    let task = tokio::spawn(accept_loop(listener, shared, rx));
    Ok(EmulatorHandle {
        addr,
        faults,
        stats,
        shutdown,
        task,
    })
}

struct Shared {
    cfg: EmulatorConfig,
    faults: Arc<Faults>,
    stats: Arc<Stats>,
    field: Mutex<Box<dyn TagField>>,
}

/// The task serving the established connection, and where it takes momentary ones.
struct Established {
    task: JoinHandle<()>,
    momentary: mpsc::Sender<LlrpStream>,
}

async fn accept_loop(
    listener: TcpListener,
    shared: Arc<Shared>,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut current: Option<Established> = None;
    // TLS connections whose handshake is done (each handshake runs in a task of its own, so a
    // client that never finishes one holds up nobody).
    let (handshaken_tx, mut handshaken) = mpsc::channel::<LlrpStream>(MOMENTARY_QUEUE);
    let handshakes = Arc::new(tokio::sync::Semaphore::new(MAX_PENDING_HANDSHAKES));
    loop {
        let stream = tokio::select! {
            r = listener.accept() => {
                let (tcp, peer) = match r {
                    Ok(s) => s,
                    Err(e) => {
                        // Out of file descriptors and the like: try again shortly.
                        tracing::debug!(error = %e, "emulator accept failed");
                        tokio::time::sleep(Duration::from_millis(10)).await;
                        continue;
                    }
                };
                tcp.set_nodelay(true).ok();
                let Some(tls) = shared.cfg.tls.clone() else {
                    take_connection(&mut current, LlrpStream::Tcp(tcp), &shared, &shutdown).await;
                    continue;
                };
                let Ok(permit) = Arc::clone(&handshakes).try_acquire_owned() else {
                    shared.stats.tls_handshakes_failed.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(%peer, "emulator: too many TLS handshakes under way; closing");
                    continue;
                };
                let (tx, stats) = (handshaken_tx.clone(), shared.stats.clone());
                tokio::spawn(async move {
                    let _permit = permit;
                    match tokio::time::timeout(TLS_HANDSHAKE_TIMEOUT, tls.handshake(tcp)).await {
                        Ok(Ok(s)) => {
                            let _ = tx.send(s).await;
                        }
                        Ok(Err(e)) => {
                            stats.tls_handshakes_failed.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!(%peer, error = %e, "emulator: TLS handshake failed");
                        }
                        Err(_) => {
                            stats.tls_handshakes_failed.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!(%peer, ?TLS_HANDSHAKE_TIMEOUT, "emulator: TLS handshake timed out");
                        }
                    }
                });
                continue;
            }
            Some(s) = handshaken.recv() => s,
            _ = shutdown.changed() => break,
        };
        take_connection(&mut current, stream, &shared, &shutdown).await;
    }
    if let Some(c) = current {
        let _ = c.task.await;
    }
}

/// A new connection (TLS handshake done, if any): the established one when there is none,
/// else a momentary one for the established session to judge.
async fn take_connection(
    current: &mut Option<Established>,
    stream: LlrpStream,
    shared: &Arc<Shared>,
    shutdown: &watch::Receiver<bool>,
) {
    let stream = match current.as_ref() {
        Some(c) if !c.task.is_finished() => match c.momentary.try_send(stream) {
            Ok(()) => return, // the session judges it
            Err(mpsc::error::TrySendError::Full(s)) => {
                shared.stats.refused.fetch_add(1, Ordering::Relaxed);
                tokio::spawn(refuse(s, shared.cfg.clock.now_utc_us()));
                return;
            }
            // The session is ending: this connection follows it.
            Err(mpsc::error::TrySendError::Closed(s)) => s,
        },
        _ => stream,
    };
    if let Some(c) = current.take() {
        let _ = c.task.await;
    }
    *current = Some(establish(shared.clone(), stream, shutdown.clone()));
}

/// Serves `stream` as the established connection, then each momentary connection that takes
/// over from it, until one ends with none waiting.
fn establish(
    shared: Arc<Shared>,
    stream: LlrpStream,
    shutdown: watch::Receiver<bool>,
) -> Established {
    let (tx, mut rx) = mpsc::channel(MOMENTARY_QUEUE);
    let task = tokio::spawn(async move {
        let mut next = Some(stream);
        let mut first = true;
        while let Some(stream) = next.take() {
            shared.stats.sessions.fetch_add(1, Ordering::Relaxed);
            if !first {
                shared.stats.takeovers.fetch_add(1, Ordering::Relaxed);
            }
            first = false;
            next = Session::new(shared.clone())
                .run(stream, shutdown.clone(), &mut rx)
                .await;
            if next.is_none() && !*shutdown.borrow() {
                // A connection that arrived as this one ended follows it.
                next = rx.try_recv().ok();
            }
        }
        rx.close();
        while let Ok(s) = rx.try_recv() {
            if !*shutdown.borrow() {
                shared.stats.refused.fetch_add(1, Ordering::Relaxed);
                tokio::spawn(refuse(s, shared.cfg.clock.now_utc_us()));
            }
        }
    });
    Established {
        task,
        momentary: tx,
    }
}

fn connection_event(now_us: u64, status: u16) -> Message {
    let mut d = ReaderEventNotificationData::new(Timestamp::Utc(now_us));
    d.connection_attempt = Some(ConnectionAttemptEvent { status });
    Message::new(0, MessageBody::ReaderEventNotification(d))
}

fn encoded(m: &Message) -> Bytes {
    Bytes::from(m.encode())
}

/// Tells a momentary connection that a client is connected, and closes it (LLRP 1.0.1
/// section 18.1), giving up after [`REFUSE_GRACE`].
async fn refuse(mut stream: LlrpStream, now_us: u64) {
    let m = connection_event(
        now_us,
        connection_status::FAILED_CLIENT_INITIATED_CONNECTION_EXISTS,
    );
    let _ = tokio::time::timeout(REFUSE_GRACE, async {
        stream.write_all(&m.encode()).await?;
        stream.shutdown().await
    })
    .await;
}

/// Maps a request type number to its response type number, for requests that failed to
/// decode.
fn response_type_for(ty: u16) -> Option<u16> {
    use msg_type as t;
    Some(match ty {
        t::GET_READER_CAPABILITIES => t::GET_READER_CAPABILITIES_RESPONSE,
        t::GET_READER_CONFIG => t::GET_READER_CONFIG_RESPONSE,
        t::SET_READER_CONFIG => t::SET_READER_CONFIG_RESPONSE,
        t::ADD_ROSPEC => t::ADD_ROSPEC_RESPONSE,
        t::DELETE_ROSPEC => t::DELETE_ROSPEC_RESPONSE,
        t::START_ROSPEC => t::START_ROSPEC_RESPONSE,
        t::STOP_ROSPEC => t::STOP_ROSPEC_RESPONSE,
        t::ENABLE_ROSPEC => t::ENABLE_ROSPEC_RESPONSE,
        t::DISABLE_ROSPEC => t::DISABLE_ROSPEC_RESPONSE,
        t::GET_ROSPECS => t::GET_ROSPECS_RESPONSE,
        t::ADD_ACCESSSPEC => t::ADD_ACCESSSPEC_RESPONSE,
        t::DELETE_ACCESSSPEC => t::DELETE_ACCESSSPEC_RESPONSE,
        t::ENABLE_ACCESSSPEC => t::ENABLE_ACCESSSPEC_RESPONSE,
        t::DISABLE_ACCESSSPEC => t::DISABLE_ACCESSSPEC_RESPONSE,
        t::GET_ACCESSSPECS => t::GET_ACCESSSPECS_RESPONSE,
        t::CLOSE_CONNECTION => t::CLOSE_CONNECTION_RESPONSE,
        _ => return None,
    })
}

/// The active ROSpec's inventory, flattened for the report loop.
struct Active {
    rospec_id: u32,
    antennas: Vec<u16>,
    mode_identifier: u32,
    session: u8,
    report: RoReportSpec,
    stop_at: Option<Instant>,
}

/// How timer ticks bound their work (manual ticks have none of this: they wait for the
/// client and never skip).
#[derive(Clone, Copy)]
struct Pacing {
    /// [`EmulatorConfig::report_backlog_bytes`].
    backlog_limit: usize,
    /// The most reader time, µs, one tick generates reads for.
    max_span_us: u64,
    /// [`MAX_FIELD_LAG`], µs.
    max_lag_us: u64,
}

/// Why a session's loop ended.
enum End {
    /// The emulator shuts down: say goodbye (ConnectionCloseEvent) and close.
    Shutdown,
    /// The connection is over (closed by either side, broken, given up, dropped by a fault).
    Over,
}

/// Whether a planned fault at `after` is due `elapsed` into the session (once).
fn plan_due(fired: &mut bool, after: Option<Duration>, elapsed: Duration) -> bool {
    match after {
        Some(a) if !*fired && elapsed >= a => {
            *fired = true;
            true
        }
        _ => false,
    }
}

struct Session {
    shared: Arc<Shared>,
    caps: ReaderCapabilities,
    hop_table_khz: Vec<u32>,
    rospecs: BTreeMap<u32, RoSpec>,
    /// AccessSpecs in the order they were added (held, not executed).
    access_specs: Vec<AccessSpec>,
    active: Option<Active>,
    keepalive: Option<Duration>,
    extensions: bool,
    default_report: RoReportSpec,
    events: BTreeMap<u16, bool>,
    next_id: u32,
    pending_reports: Vec<TagReportData>,
    field_time_us: u64,
    reads: Vec<FieldRead>,
    /// Reads are being dropped for a full backlog (until it drains to half).
    overflowing: bool,
}

impl Session {
    fn new(shared: Arc<Shared>) -> Self {
        let caps = r420_capabilities(shared.cfg.region, shared.cfg.antennas);
        let hop_table_khz = shared.cfg.region.hop_table_khz();
        Self {
            shared,
            caps,
            hop_table_khz,
            rospecs: BTreeMap::new(),
            access_specs: Vec::new(),
            active: None,
            keepalive: None,
            extensions: false,
            default_report: default_report_spec(),
            events: BTreeMap::new(),
            next_id: 1,
            pending_reports: Vec::new(),
            field_time_us: 0,
            reads: Vec::new(),
            overflowing: false,
        }
    }

    fn now_us(&self) -> u64 {
        self.shared.cfg.clock.now_utc_us()
    }

    fn next_id(&mut self) -> u32 {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1).max(1);
        id
    }

    /// Serves one established connection until it ends. Returns the momentary connection
    /// that takes over, if one was waiting when the connection ended other than by shutdown
    /// (the others waiting are refused).
    async fn run(
        mut self,
        stream: LlrpStream,
        mut shutdown: watch::Receiver<bool>,
        momentary: &mut mpsc::Receiver<LlrpStream>,
    ) -> Option<LlrpStream> {
        let shared = self.shared.clone();
        let cfg = &shared.cfg;
        let faults = shared.faults.clone();
        let stats = shared.stats.clone();
        let tls = stream.is_tls();
        // Whether the TLS layer may hold bytes not yet on the socket.
        let mut unflushed = false;
        let (rd, mut wr) = tokio::io::split(stream);
        let mut frames = FramedRead::new(rd, LlrpCodec::default());
        let mut out = Outbox::new();
        let mut notices = Vec::new();
        // Momentary connections whose ConnectionAttemptEvent is queued here, oldest first.
        let mut waiting: VecDeque<(u64, LlrpStream)> = VecDeque::new();
        let mut next_probe = 0u64;
        let mut momentary_open = true;
        out.push(
            encoded(&connection_event(self.now_us(), connection_status::SUCCESS)),
            Kind::Control,
            None,
        );
        let connected_at = Instant::now();
        let plan = cfg.fault_plan.clone();
        let (mut drop_fired, mut malformed_fired, mut error_fired) = (false, false, false);
        let mut ticks = cfg.ticks.clone();
        let mut timer = match &ticks {
            Ticks::Every(d) => {
                let mut t = tokio::time::interval(*d);
                t.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                Some(t)
            }
            Ticks::Manual { .. } => None,
        };
        let manual = matches!(ticks, Ticks::Manual { .. });
        let pacing = match &ticks {
            Ticks::Every(d) => Some(Pacing {
                backlog_limit: cfg.report_backlog_bytes,
                max_span_us: (*d * MAX_TICK_SPAN_PERIODS).as_micros().max(1) as u64,
                max_lag_us: MAX_FIELD_LAG.as_micros() as u64,
            }),
            Ticks::Manual { .. } => None,
        };
        let mut next_keepalive: Option<Instant> = None;
        // Requests waiting out the response delay fault, in order.
        let mut inbox: VecDeque<(Instant, Frame)> = VecDeque::new();
        // CLOSE_CONNECTION answered: nothing more is read; close once the answer is out.
        let mut closing = false;
        let mut field = shared.field.lock().await;
        let end = loop {
            if closing && !out.has_bytes() {
                break End::Over;
            }
            let stall_limit = if waiting.is_empty() {
                cfg.write_timeout
            } else {
                cfg.takeover_after.min(cfg.write_timeout)
            };
            // TLS keeps what it could not write yet in its own buffer: that counts as unwritten.
            let stall_at =
                (out.has_bytes() || unflushed).then(|| out.last_progress() + stall_limit);
            let inbox_due = inbox.front().map(|(t, _)| *t);
            let keepalive_due = next_keepalive;
            let mut answered = false;
            let mut ticked = false;
            if *shutdown.borrow() {
                break End::Shutdown;
            }
            tokio::select! {
                _ = shutdown.changed() => break End::Shutdown,
                f = frames.next(), if !closing => match f {
                    Some(Ok(f)) => {
                        let delay = faults.response_delay_ms.load(Ordering::SeqCst);
                        if delay == 0 && inbox.is_empty() {
                            closing = self.answer(&f, &mut out);
                            answered = true;
                        } else {
                            inbox.push_back((Instant::now() + Duration::from_millis(delay), f));
                        }
                    }
                    Some(Err(e)) => {
                        tracing::debug!(error = %e, "emulator session: unreadable stream");
                        break End::Over;
                    }
                    None => break End::Over,
                },
                _ = sleep_until_opt(inbox_due), if !closing => {
                    if let Some((_, f)) = inbox.pop_front() {
                        closing = self.answer(&f, &mut out);
                        answered = true;
                    }
                }
                // The queue's front, or (TLS, queue empty) what the TLS layer still holds: it
                // writes records as the socket takes them and keeps the rest until flushed.
                r = write_or_flush(&mut wr, out.front()), if out.has_bytes() || unflushed => {
                    match r {
                        Ok(Written::Bytes(n)) if n > 0 => {
                            out.advance(n);
                            unflushed = tls;
                        }
                        Ok(Written::Flushed) => unflushed = false,
                        Ok(Written::Bytes(_)) => break End::Over,
                        Err(e) => {
                            tracing::debug!(error = %e, "emulator session: write failed");
                            break End::Over;
                        }
                    }
                }
                t = next_tick(&mut timer, &mut ticks) => {
                    let elapsed = connected_at.elapsed();
                    if Faults::take(&faults.drop_connection)
                        || plan_due(&mut drop_fired, plan.drop_connection_after, elapsed)
                    {
                        break End::Over; // dropping the socket closes it without a goodbye
                    }
                    if Faults::take(&faults.send_malformed)
                        || plan_due(&mut malformed_fired, plan.malformed_report_after, elapsed)
                    {
                        out.push(Bytes::from_static(MALFORMED_REPORT), Kind::Control, None);
                    }
                    if Faults::take(&faults.send_error_message)
                        || plan_due(&mut error_fired, plan.error_message_after, elapsed)
                    {
                        let id = self.next_id();
                        let m = Message::new(id, MessageBody::ErrorMessage(LlrpStatus::error(
                            sc::R_DEVICE_ERROR,
                            "emulated device fault",
                        )));
                        out.push(encoded(&m), Kind::Control, None);
                    }
                    self.produce_reports(field.as_mut(), pacing, &mut out);
                    ticked = true;
                    if let (Some(t), true) = (t, manual) {
                        out.push(Bytes::new(), Kind::Control, Some(Notice::Done(t)));
                    }
                }
                _ = sleep_until_opt(keepalive_due) => {
                    if let Some(p) = self.keepalive {
                        let planned_stop = plan
                            .stop_keepalives_after
                            .is_some_and(|a| connected_at.elapsed() >= a);
                        if !faults.stop_keepalives.load(Ordering::SeqCst) && !planned_stop {
                            let id = self.next_id();
                            let m = Message::new(id, MessageBody::Keepalive);
                            out.push(encoded(&m), Kind::Control, None);
                            stats.keepalives_sent.fetch_add(1, Ordering::Relaxed);
                        }
                        next_keepalive = Some(Instant::now() + p);
                    } else {
                        next_keepalive = None;
                    }
                }
                s = momentary.recv(), if momentary_open => match s {
                    Some(s) => {
                        let id = next_probe;
                        next_probe += 1;
                        waiting.push_back((id, s));
                        let m = connection_event(
                            self.now_us(),
                            connection_status::ANOTHER_CONNECTION_ATTEMPTED,
                        );
                        out.push_next(encoded(&m), Some(Notice::Probe(id)));
                    }
                    None => momentary_open = false,
                },
                _ = sleep_until_opt(stall_at) => {
                    let stalled = out.last_progress().elapsed();
                    if waiting.is_empty() {
                        stats.stalled_clients.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(
                            ?stalled,
                            "emulator: the client has read nothing for the write timeout; \
                             closing its connection"
                        );
                    } else {
                        tracing::warn!(
                            ?stalled,
                            "emulator: another client is connecting and the established one \
                             reads nothing; the newcomer takes over (LLRP 1.0.1 section 18.1)"
                        );
                    }
                    break End::Over;
                }
            }
            if ticked {
                // A tick may be the heavy part of the loop (10,000 reads): let the runtime
                // poll its drivers (signals, timers, sockets) before the next one.
                tokio::task::yield_now().await;
            }
            if answered {
                next_keepalive = match (self.keepalive, next_keepalive) {
                    (Some(p), None) => Some(Instant::now() + p),
                    (Some(_), k) => k,
                    (None, _) => None,
                };
            }
            out.settle(&mut notices);
            for n in notices.drain(..) {
                match n {
                    Notice::Done(t) => {
                        if let Ticks::Manual { done, .. } = &ticks {
                            done.send_replace(t);
                        }
                    }
                    Notice::Probe(id) => {
                        if let Some(i) = waiting.iter().position(|(w, _)| *w == id) {
                            if let Some((_, s)) = waiting.remove(i) {
                                stats.refused.fetch_add(1, Ordering::Relaxed);
                                tokio::spawn(refuse(s, self.now_us()));
                            }
                        }
                    }
                }
            }
        };
        drop(field);
        match end {
            End::Shutdown => {
                goodbye(&mut wr, &mut out, self.now_us()).await;
                None
            }
            End::Over => {
                let mut rest = waiting.into_iter().map(|(_, s)| s);
                let next = rest.next();
                for s in rest {
                    stats.refused.fetch_add(1, Ordering::Relaxed);
                    tokio::spawn(refuse(s, self.now_us()));
                }
                next
            }
        }
    }

    /// Answers one request into `out`; returns whether the connection closes after it.
    fn answer(&mut self, f: &Frame, out: &mut Outbox) -> bool {
        let (replies, close) = self.handle(f);
        if !replies.is_empty() {
            let mut w = Vec::new();
            for m in &replies {
                m.encode_into(&mut w);
            }
            out.push(Bytes::from(w), Kind::Control, None);
        }
        close
    }

    /// Answers one message: the replies to send and whether to close afterwards.
    fn handle(&mut self, f: &Frame) -> (Vec<Message>, bool) {
        let id = f.header.id;
        if f.header.version != 1 {
            let s = LlrpStatus::error(sc::M_UNSUPPORTED_VERSION, "this reader speaks LLRP 1.0.1");
            return (vec![Message::new(id, MessageBody::ErrorMessage(s))], false);
        }
        let m = match f.decode() {
            Ok(m) => m,
            Err(e) => {
                self.shared
                    .stats
                    .bad_messages
                    .fetch_add(1, Ordering::Relaxed);
                let status = LlrpStatus::error(sc::M_PARAMETER_ERROR, e.to_string());
                let body = match response_type_for(f.header.ty) {
                    Some(ty) => {
                        // Answer in kind with an empty body apart from the status.
                        let mut w = Vec::new();
                        crate::wire::TlvParam::encode(&status, &mut w);
                        MessageBody::Unknown {
                            msg_type: ty,
                            data: w,
                        }
                    }
                    None => MessageBody::ErrorMessage(status),
                };
                return (vec![Message::new(id, body)], false);
            }
        };
        let reply = |body| (vec![Message::new(id, body)], false);
        use MessageBody as B;
        match m.body {
            B::GetReaderCapabilities { .. } => reply(B::GetReaderCapabilitiesResponse {
                status: LlrpStatus::success(),
                capabilities: self.caps.clone(),
            }),
            B::GetReaderConfig { antenna_id, .. } => reply(B::GetReaderConfigResponse {
                status: LlrpStatus::success(),
                config: self.reader_config(antenna_id),
            }),
            B::SetReaderConfig {
                reset_to_factory_default,
                config,
            } => reply(B::SetReaderConfigResponse(
                self.set_config(reset_to_factory_default, config),
            )),
            B::AddRoSpec(spec) => {
                let status = match validate::validate_rospec(&spec, &self.caps, &self.rospecs) {
                    Ok(()) => {
                        self.rospecs.insert(spec.ro_spec_id, spec);
                        LlrpStatus::success()
                    }
                    Err(s) => s,
                };
                reply(B::AddRoSpecResponse(status))
            }
            B::DeleteRoSpec { rospec_id } => {
                let status = if rospec_id == 0 {
                    self.rospecs.clear();
                    self.active = None;
                    LlrpStatus::success()
                } else if self.rospecs.remove(&rospec_id).is_some() {
                    if self
                        .active
                        .as_ref()
                        .is_some_and(|a| a.rospec_id == rospec_id)
                    {
                        self.active = None;
                    }
                    LlrpStatus::success()
                } else {
                    no_such_rospec(rospec_id)
                };
                reply(B::DeleteRoSpecResponse(status))
            }
            B::EnableRoSpec { rospec_id } => {
                let status = self.set_state(rospec_id, 1);
                let mut replies = vec![Message::new(id, B::EnableRoSpecResponse(status))];
                let immediate = self
                    .rospecs
                    .get(&rospec_id)
                    .is_some_and(|s| s.boundary_spec.start_trigger.trigger_type == 1);
                if immediate && self.active.is_none() && self.start(rospec_id).is_ok() {
                    replies.extend(self.rospec_event(0, rospec_id));
                }
                (replies, false)
            }
            B::DisableRoSpec { rospec_id } => {
                if self
                    .active
                    .as_ref()
                    .is_some_and(|a| a.rospec_id == rospec_id)
                {
                    self.active = None;
                }
                reply(B::DisableRoSpecResponse(self.set_state(rospec_id, 0)))
            }
            B::StartRoSpec { rospec_id } => match self.start(rospec_id) {
                Ok(()) => {
                    let mut r = vec![Message::new(
                        id,
                        B::StartRoSpecResponse(LlrpStatus::success()),
                    )];
                    r.extend(self.rospec_event(0, rospec_id));
                    (r, false)
                }
                Err(s) => reply(B::StartRoSpecResponse(s)),
            },
            B::StopRoSpec { rospec_id } => {
                if self
                    .active
                    .as_ref()
                    .is_some_and(|a| a.rospec_id == rospec_id)
                {
                    self.active = None;
                    self.set_state(rospec_id, 1);
                    let mut r = vec![Message::new(
                        id,
                        B::StopRoSpecResponse(LlrpStatus::success()),
                    )];
                    r.extend(self.rospec_event(1, rospec_id));
                    (r, false)
                } else if self.rospecs.contains_key(&rospec_id) {
                    reply(B::StopRoSpecResponse(LlrpStatus::success()))
                } else {
                    reply(B::StopRoSpecResponse(no_such_rospec(rospec_id)))
                }
            }
            B::GetRoSpecs => reply(B::GetRoSpecsResponse {
                status: LlrpStatus::success(),
                rospecs: self.rospecs.values().cloned().collect(),
            }),
            B::AddAccessSpec(spec) => reply(B::AddAccessSpecResponse(self.add_access_spec(spec))),
            B::DeleteAccessSpec { access_spec_id } => {
                let status = if access_spec_id == 0 {
                    self.access_specs.clear();
                    LlrpStatus::success()
                } else if let Some(i) = self.access_spec_index(access_spec_id) {
                    self.access_specs.remove(i);
                    LlrpStatus::success()
                } else {
                    no_such_access_spec(access_spec_id)
                };
                reply(B::DeleteAccessSpecResponse(status))
            }
            B::EnableAccessSpec { access_spec_id } => reply(B::EnableAccessSpecResponse(
                self.set_access_spec_state(access_spec_id, true),
            )),
            B::DisableAccessSpec { access_spec_id } => reply(B::DisableAccessSpecResponse(
                self.set_access_spec_state(access_spec_id, false),
            )),
            B::GetAccessSpecs => reply(B::GetAccessSpecsResponse {
                status: LlrpStatus::success(),
                access_specs: self.access_specs.clone(),
            }),
            B::ImpinjEnableExtensions => {
                self.extensions = true;
                reply(B::ImpinjEnableExtensionsResponse(LlrpStatus::success()))
            }
            B::CloseConnection => (
                vec![Message::new(
                    id,
                    B::CloseConnectionResponse(LlrpStatus::success()),
                )],
                true,
            ),
            B::KeepaliveAck => {
                self.shared
                    .stats
                    .keepalive_acks
                    .fetch_add(1, Ordering::Relaxed);
                (Vec::new(), false)
            }
            B::EnableEventsAndReports | B::GetReport => (Vec::new(), false),
            other => {
                // Reader-to-client messages, other vendors' custom messages, unknown types.
                let s = LlrpStatus::error(
                    sc::M_UNSUPPORTED_MESSAGE,
                    format!("message type {} not supported", other.msg_type()),
                );
                reply(B::ErrorMessage(s))
            }
        }
    }

    /// Checks and holds an ADD_ACCESSSPEC's AccessSpec (LLRP 1.0.1 section 11.1.1: it must
    /// arrive disabled; its AccessSpecID is the client's, not 0, and unique). No access
    /// operation is ever executed: the spec is held, enabled and disabled, reported by
    /// GET_ACCESSSPECS and deleted, as a reader does, and tag reports carry no OpSpec results.
    fn add_access_spec(&mut self, spec: AccessSpec) -> LlrpStatus {
        use validate::{field_error_at, missing_at};
        const ACCESS_SPEC: u16 = <AccessSpec as crate::wire::TlvParam>::TYPE;
        let id = spec.access_spec_id;
        let max = self
            .caps
            .llrp
            .as_ref()
            .map_or(0, |l| l.max_num_access_specs);
        if id == 0 {
            return field_error_at(
                &[ACCESS_SPEC],
                0,
                sc::A_INVALID,
                "AccessSpecID 0 is illegal".into(),
            );
        }
        if self.access_spec_index(id).is_some() {
            return field_error_at(
                &[ACCESS_SPEC],
                0,
                sc::A_INVALID,
                format!("AccessSpec {id} exists; DELETE_ACCESSSPEC it first"),
            );
        }
        if spec.antenna_id > self.shared.cfg.antennas {
            return field_error_at(
                &[ACCESS_SPEC],
                1,
                sc::A_OUT_OF_RANGE,
                format!(
                    "AntennaID {} out of range 0..={}",
                    spec.antenna_id, self.shared.cfg.antennas
                ),
            );
        }
        if spec.protocol_id != 1 {
            return field_error_at(
                &[ACCESS_SPEC],
                2,
                sc::A_OUT_OF_RANGE,
                format!(
                    "ProtocolID {} not supported (1: EPCGlobal Class 1 Gen 2)",
                    spec.protocol_id
                ),
            );
        }
        if spec.current_state {
            return field_error_at(
                &[ACCESS_SPEC],
                3,
                sc::A_INVALID,
                "an AccessSpec must be added disabled (CurrentState false); ENABLE_ACCESSSPEC it"
                    .into(),
            );
        }
        for (ty, name) in [
            (ACCESS_SPEC_STOP_TRIGGER_TYPE, "AccessSpecStopTrigger"),
            (ACCESS_COMMAND_TYPE, "AccessCommand"),
        ] {
            if !spec.has_param(ty) {
                return missing_at(&[ACCESS_SPEC], ty, format!("AccessSpec {id} has no {name}"));
            }
        }
        if self.access_specs.len() >= max as usize {
            return LlrpStatus::error(
                sc::M_OVERFLOW_PARAMETER,
                format!("the reader holds at most {max} AccessSpecs"),
            );
        }
        self.access_specs.push(spec);
        LlrpStatus::success()
    }

    fn access_spec_index(&self, id: u32) -> Option<usize> {
        self.access_specs
            .iter()
            .position(|s| s.access_spec_id == id)
    }

    /// ENABLE_ACCESSSPEC (true) or DISABLE_ACCESSSPEC (false) of one AccessSpec, or of all
    /// with ID 0.
    fn set_access_spec_state(&mut self, id: u32, active: bool) -> LlrpStatus {
        if id == 0 {
            for s in &mut self.access_specs {
                s.current_state = active;
            }
            return LlrpStatus::success();
        }
        match self.access_spec_index(id) {
            Some(i) => {
                self.access_specs[i].current_state = active;
                LlrpStatus::success()
            }
            None => no_such_access_spec(id),
        }
    }

    fn set_state(&mut self, rospec_id: u32, state: u8) -> LlrpStatus {
        match self.rospecs.get_mut(&rospec_id) {
            Some(s) => {
                s.current_state = state;
                LlrpStatus::success()
            }
            None => no_such_rospec(rospec_id),
        }
    }

    fn start(&mut self, rospec_id: u32) -> Result<(), LlrpStatus> {
        let spec = self
            .rospecs
            .get_mut(&rospec_id)
            .ok_or_else(|| no_such_rospec(rospec_id))?;
        if spec.current_state == 0 {
            return Err(LlrpStatus::error(
                sc::M_FIELD_ERROR,
                format!("ROSpec {rospec_id} is disabled; ENABLE_ROSPEC it first"),
            ));
        }
        spec.current_state = 2;
        let ai = spec.spec.iter().find_map(|s| match s {
            SpecParameter::AiSpec(a) => Some(a),
            _ => None,
        });
        let all: Vec<u16> = (1..=self.shared.cfg.antennas).collect();
        let antennas = match ai {
            Some(a) if !a.antenna_ids.is_empty() && !a.antenna_ids.contains(&0) => {
                a.antenna_ids.clone()
            }
            _ => all,
        };
        let cmd = ai
            .and_then(|a| a.inventory_parameter_specs.first())
            .and_then(|ips| ips.antenna_configurations.first())
            .and_then(|ac| ac.c1g2_inventory_commands.first());
        let stop = &spec.boundary_spec.stop_trigger;
        self.active = Some(Active {
            rospec_id,
            antennas,
            mode_identifier: cmd
                .and_then(|c| c.rf_control.as_ref())
                .map_or(1000, |rf| u32::from(rf.mode_index)),
            session: cmd
                .and_then(|c| c.singulation_control.as_ref())
                .map_or(2, |s| s.session),
            report: spec
                .ro_report_spec
                .clone()
                .unwrap_or_else(|| self.default_report.clone()),
            stop_at: (stop.trigger_type == 1).then(|| {
                Instant::now() + Duration::from_millis(u64::from(stop.duration_trigger_value))
            }),
        });
        self.field_time_us = self.now_us();
        Ok(())
    }

    fn rospec_event(&mut self, event_type: u8, rospec_id: u32) -> Option<Message> {
        if !self.events.get(&2).copied().unwrap_or(false) {
            return None;
        }
        let mut d = ReaderEventNotificationData::new(Timestamp::Utc(self.now_us()));
        d.rospec = Some(RoSpecEvent {
            event_type,
            rospec_id,
            preempting_rospec_id: 0,
        });
        let id = self.next_id();
        Some(Message::new(id, MessageBody::ReaderEventNotification(d)))
    }

    fn set_config(&mut self, reset: bool, config: ReaderConfig) -> LlrpStatus {
        let antennas = self.shared.cfg.antennas;
        for ac in &config.antenna_configurations {
            if let Err(s) = validate::validate_antenna_configuration(ac, &self.caps, antennas) {
                return s;
            }
        }
        if reset {
            self.rospecs.clear();
            self.access_specs.clear();
            self.active = None;
            self.keepalive = None;
            self.events.clear();
            self.default_report = default_report_spec();
        }
        if let Some(k) = config.keepalive_spec {
            self.keepalive = (k.keepalive_trigger_type == 1 && k.time_interval > 0)
                .then(|| Duration::from_millis(u64::from(k.time_interval)));
        }
        if let Some(spec) = config.reader_event_notification_spec {
            for s in spec.event_notification_states {
                self.events.insert(s.event_type, s.notification_state);
            }
        }
        if let Some(r) = config.ro_report_spec {
            self.default_report = r;
        }
        LlrpStatus::success()
    }

    fn reader_config(&self, antenna_id: u16) -> ReaderConfig {
        let antennas: Vec<u16> = if antenna_id == 0 {
            (1..=self.shared.cfg.antennas).collect()
        } else {
            vec![antenna_id]
        };
        ReaderConfig {
            identification: Some(Identification {
                id_type: 0,
                reader_id: vec![0x00, 0x16, 0x25, 0xff, 0xff, 0x11, 0x25, 0xd6],
            }),
            antenna_properties: antennas
                .iter()
                .map(|&a| AntennaProperties {
                    antenna_connected: true,
                    antenna_id: a,
                    antenna_gain: 0,
                })
                .collect(),
            reader_event_notification_spec: Some(
                crate::params::config::ReaderEventNotificationSpec {
                    event_notification_states: (0u16..=8)
                        .map(|t| crate::params::config::EventNotificationState {
                            event_type: t,
                            notification_state: self.events.get(&t).copied().unwrap_or(false),
                        })
                        .collect(),
                    ..Default::default()
                },
            ),
            ro_report_spec: Some(self.default_report.clone()),
            access_report_spec: Some(AccessReportSpec {
                access_report_trigger: 1,
            }),
            llrp_configuration_state_value: Some(LlrpConfigurationStateValue { value: 0 }),
            keepalive_spec: Some(KeepaliveSpec {
                keepalive_trigger_type: u8::from(self.keepalive.is_some()),
                time_interval: self.keepalive.map_or(0, |d| d.as_millis() as u32),
            }),
            gpi_port_current_state: (1..=4)
                .map(|p| GpiPortCurrentState {
                    gpi_port_num: p,
                    gpi_config: true,
                    gpi_state: 0,
                })
                .collect(),
            gpo_write_data: (1..=4)
                .map(|p| GpoWriteData {
                    gpo_port_number: p,
                    gpo_data: false,
                })
                .collect(),
            events_and_reports: Some(EventsAndReports {
                hold_events_and_reports_upon_reconnect: false,
            }),
            ..Default::default()
        }
    }

    /// Advances the field to now and queues the RO_ACCESS_REPORTs due in `out`. With timer
    /// ticks (`pacing`), reads that find the backlog limit of report bytes already waiting for
    /// the client are dropped (skipped, not generated), counted, and announced once per
    /// episode with a ReportBufferOverflowErrorEvent (LLRP 1.0.1 section 13.2.6.6: a reader
    /// "SHALL report a buffer overflow event whenever report data is lost"); the episode ends
    /// when the backlog has drained to half the limit. A late tick generates reads for at
    /// most the pacing's span and leaves the rest to the next ticks; a field lagging real time
    /// by more than [`MAX_FIELD_LAG`] skips the oldest part.
    fn produce_reports(
        &mut self,
        field: &mut dyn TagField,
        pacing: Option<Pacing>,
        out: &mut Outbox,
    ) {
        let Some(active) = &self.active else {
            return;
        };
        if active.stop_at.is_some_and(|t| Instant::now() >= t) {
            let id = active.rospec_id;
            self.active = None;
            self.set_state(id, 1);
            self.flush_reports(true, out);
            if let Some(m) = self.rospec_event(1, id) {
                out.push(encoded(&m), Kind::Control, None);
            }
            return;
        }
        let now = self.now_us();
        let ctx = FieldContext {
            antennas: &active.antennas,
            hop_table_khz: &self.hop_table_khz,
            dwell_us: self.shared.cfg.region.dwell_us(),
            mode_identifier: active.mode_identifier,
            session: active.session,
        };
        let stats = &self.shared.stats;
        let mut from = self.field_time_us;
        let mut to = now;
        if let Some(p) = pacing {
            let too_late = now.saturating_sub(from).saturating_sub(p.max_lag_us);
            if too_late > 0 {
                let skipped = field.skip(&ctx, from, from + too_late);
                stats.reads_skipped.fetch_add(skipped, Ordering::Relaxed);
                from += too_late;
            }
            to = to.min(from.saturating_add(p.max_span_us));
        }
        self.field_time_us = to.max(self.field_time_us);
        let room = match pacing {
            None => true,
            Some(p) if self.overflowing => out.report_bytes() < p.backlog_limit / 2,
            Some(p) => out.report_bytes() < p.backlog_limit,
        };
        if !room {
            let dropped = field.skip(&ctx, from, to);
            stats.reads_dropped.fetch_add(dropped, Ordering::Relaxed);
            if !self.overflowing && dropped > 0 {
                self.overflowing = true;
                tracing::debug!(
                    backlog_bytes = out.report_bytes(),
                    "emulator: the client reads slower than the field; dropping reads"
                );
                let mut d = ReaderEventNotificationData::new(Timestamp::Utc(now));
                d.report_buffer_overflow_error = Some(ReportBufferOverflowErrorEvent);
                let id = self.next_id();
                let m = Message::new(id, MessageBody::ReaderEventNotification(d));
                out.push(encoded(&m), Kind::Control, None);
            }
            return;
        }
        self.overflowing = false;
        self.reads.clear();
        field.advance(&ctx, from, to, &mut self.reads);
        let selector = &active.report.tag_report_content_selector;
        let impinj = if self.extensions {
            impinj_enables(&active.report)
        } else {
            (false, false, false)
        };
        self.pending_reports.extend(
            self.reads
                .iter()
                .map(|r| tag_report(r, selector, impinj, active.rospec_id)),
        );
        stats
            .reads_sent
            .fetch_add(self.reads.len() as u64, Ordering::Relaxed);
        self.flush_reports(false, out);
    }

    /// Encodes the pending tag reports into RO_ACCESS_REPORTs of N each (the ROReportSpec's
    /// N; all in one when there is no trigger or no active ROSpec) and queues them in `out`,
    /// in chunks of about [`REPORT_CHUNK_BYTES`] (whole messages); with `all`, the rest too,
    /// else the rest (fewer than N) waits. Linear in the backlog.
    fn flush_reports(&mut self, all: bool, out: &mut Outbox) {
        let n = self.active.as_ref().map_or(0, |a| {
            if a.report.ro_report_trigger == 0 {
                0
            } else {
                usize::from(a.report.n)
            }
        });
        let len = self.pending_reports.len();
        let chunk = if n == 0 { len.max(1) } else { n };
        let take = if all { len } else { len - len % chunk };
        if take == 0 {
            return;
        }
        let mut due = std::mem::take(&mut self.pending_reports);
        self.pending_reports = due.split_off(take);
        let mut due = due.into_iter();
        let mut w = Vec::new();
        loop {
            let tag_reports: Vec<_> = due.by_ref().take(chunk).collect();
            if tag_reports.is_empty() {
                break;
            }
            let id = self.next_id();
            Message::new(
                id,
                MessageBody::RoAccessReport {
                    tag_reports,
                    rf_survey_reports: Vec::new(),
                    custom: Vec::new(),
                },
            )
            .encode_into(&mut w);
            if w.len() >= REPORT_CHUNK_BYTES {
                out.push(Bytes::from(std::mem::take(&mut w)), Kind::Reports, None);
            }
        }
        if !w.is_empty() {
            out.push(Bytes::from(w), Kind::Reports, None);
        }
    }
}

/// On shutdown: finishes the message being written, then tells the client the reader closes
/// the connection (a ConnectionCloseEvent, LLRP 1.0.1 section 13.2.6.12: "Before the Reader
/// closes a connection with the Client that is not solicited by the Client, the Reader SHALL
/// first attempt to send" it), giving up after [`CLOSE_GRACE`] on a client that does not read.
async fn goodbye(wr: &mut WriteHalf<LlrpStream>, out: &mut Outbox, now_us: u64) {
    out.truncate();
    let mut d = ReaderEventNotificationData::new(Timestamp::Utc(now_us));
    d.connection_close = Some(ConnectionCloseEvent);
    out.push(
        encoded(&Message::new(0, MessageBody::ReaderEventNotification(d))),
        Kind::Control,
        None,
    );
    let mut notices = Vec::new();
    let _ = tokio::time::timeout(CLOSE_GRACE, async {
        out.settle(&mut notices);
        while out.has_bytes() {
            let n = wr.write(out.front()).await?;
            if n == 0 {
                break;
            }
            out.advance(n);
            out.settle(&mut notices);
        }
        wr.shutdown().await
    })
    .await;
}

/// What [`write_or_flush`] did.
enum Written {
    /// Wrote this many bytes of the queue.
    Bytes(usize),
    /// The queue was empty: flushed the stream.
    Flushed,
}

/// Writes some of `bytes`, or flushes the stream when there are none.
async fn write_or_flush(wr: &mut WriteHalf<LlrpStream>, bytes: &[u8]) -> std::io::Result<Written> {
    if bytes.is_empty() {
        wr.flush().await.map(|()| Written::Flushed)
    } else {
        wr.write(bytes).await.map(Written::Bytes)
    }
}

async fn sleep_until_opt(t: Option<Instant>) {
    match t {
        Some(t) => tokio::time::sleep_until(t).await,
        None => std::future::pending().await,
    }
}

fn no_such_rospec(id: u32) -> LlrpStatus {
    let mut s = LlrpStatus::error(sc::M_FIELD_ERROR, format!("no ROSpec {id}"));
    s.field_error = Some(crate::params::status::FieldError {
        field_num: 0,
        error_code: sc::A_INVALID,
    });
    s
}

fn no_such_access_spec(id: u32) -> LlrpStatus {
    let mut s = LlrpStatus::error(sc::M_FIELD_ERROR, format!("no AccessSpec {id}"));
    s.field_error = Some(crate::params::status::FieldError {
        field_num: 0,
        error_code: sc::A_INVALID,
    });
    s
}

/// The ROReportSpec a fresh R420 applies when a ROSpec has none: a report per tag with the
/// EPC, antenna, peak RSSI and first-seen time.
fn default_report_spec() -> RoReportSpec {
    RoReportSpec {
        ro_report_trigger: ro_report_trigger::UPON_N_TAGS_OR_END_OF_AI_SPEC,
        n: 1,
        tag_report_content_selector: TagReportContentSelector {
            enable_antenna_id: true,
            enable_peak_rssi: true,
            enable_first_seen_timestamp: true,
            ..Default::default()
        },
        ..Default::default()
    }
}

/// Which Impinj report parameters the ROReportSpec's ImpinjTagReportContentSelector enables:
/// (phase, peak RSSI, Doppler).
fn impinj_enables(spec: &RoReportSpec) -> (bool, bool, bool) {
    let mut e = (false, false, false);
    for c in &spec.custom {
        if let CustomParam::ImpinjTagReportContentSelector(inner) = c {
            for p in inner {
                match p {
                    CustomParam::ImpinjEnableRfPhaseAngle(v) => e.0 = *v != 0,
                    CustomParam::ImpinjEnablePeakRssi(v) => e.1 = *v != 0,
                    CustomParam::ImpinjEnableRfDopplerFrequency(v) => e.2 = *v != 0,
                    _ => {}
                }
            }
        }
    }
    e
}

fn tag_report(
    r: &FieldRead,
    sel: &TagReportContentSelector,
    (phase, rssi, doppler): (bool, bool, bool),
    rospec_id: u32,
) -> TagReportData {
    let epc = match <[u8; 12]>::try_from(r.epc.as_slice()) {
        Ok(b) => EpcParam::Epc96(b),
        Err(_) => EpcParam::EpcData {
            bits: (r.epc.len() * 8) as u16,
            bytes: r.epc.clone(),
        },
    };
    let mut t = TagReportData::new(epc);
    t.rospec_id = sel.enable_ro_spec_id.then_some(rospec_id);
    t.spec_index = sel.enable_spec_index.then_some(1);
    t.inventory_parameter_spec_id = sel.enable_inventory_parameter_spec_id.then_some(1);
    t.antenna_id = sel.enable_antenna_id.then_some(r.antenna);
    // The standard PeakRSSI is whole dBm.
    t.peak_rssi = sel.enable_peak_rssi.then(|| {
        (f64::from(r.rssi_centi_dbm) / 100.0)
            .round()
            .clamp(-128.0, 127.0) as i8
    });
    t.channel_index = sel.enable_channel_index.then_some(r.channel_index);
    t.first_seen_utc = sel.enable_first_seen_timestamp.then_some(r.time_utc_us);
    t.last_seen_utc = sel.enable_last_seen_timestamp.then_some(r.time_utc_us);
    t.tag_seen_count = sel.enable_tag_seen_count.then_some(1);
    if phase {
        t.custom.push(CustomParam::ImpinjRfPhaseAngle(r.phase_raw));
    }
    if rssi {
        t.custom.push(CustomParam::ImpinjPeakRssi(r.rssi_centi_dbm));
    }
    if doppler {
        t.custom
            .push(CustomParam::ImpinjRfDopplerFrequency(r.doppler_raw));
    }
    t
}

/// An RO_ACCESS_REPORT whose TagReportData claims 200 bytes inside a 30-byte message: framing
/// stays intact, the body is inconsistent.
const MALFORMED_REPORT: &[u8] = &[
    0x04, 0x3d, 0, 0, 0, 30, 0, 0, 0, 0, // header: RO_ACCESS_REPORT, length 30, ID 0
    0x00, 0xf0, 0x00, 0xc8, // TagReportData, length 200
    0x8d, 0x30, 0x08, 0x33, 0xb2, 0xdd, 0xd9, 0x01, 0x40, 0, 0, 0, 1, // EPC-96
    0x81, 0x00, 0x01, // AntennaID
];
