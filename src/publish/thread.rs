//! [`PublisherThread`]: a dedicated OS thread that owns the (`!Send`) [`Publisher`] and is fed
//! through a bounded channel by [`PublishHandle`]s (`shared/docs/DESIGN.md`, "Actors": the
//! publisher drops, never the daemon). No thesis equation lives here.
//!
//! - [`PublishHandle::try_send`] never blocks: when the queue is full the result is dropped and
//!   counted ([`PublishCounters::dropped`]).
//! - The thread ends when the last handle is dropped (after publishing what was queued), and
//!   then its node and services are gone.
//! - A result the payload cannot carry (NaN, ±∞) is counted as rejected and logged; an iceoryx2
//!   send failure is counted as failed and logged; neither ends the thread.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use super::{PublishError, PublishSettings, Publisher};
use crate::results::{Status, TaskResult};

/// How often an idle publisher thread connects new subscribers (and hands them the history).
pub const CONNECTION_UPDATE_INTERVAL: Duration = Duration::from_millis(100);

/// What the publisher thread is asked to send.
#[derive(Debug)]
enum Message {
    Result(TaskResult),
    Status(Status),
}

/// What became of a [`PublishHandle::try_send`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SendOutcome {
    /// In the queue; the thread will publish it.
    Queued,
    /// Dropped: the queue was full (counted in [`PublishCounters::dropped`]).
    DroppedFull,
    /// Dropped: the thread has ended (counted in [`PublishCounters::dropped`] too).
    DroppedClosed,
}

/// Counters shared by the handles and the thread.
#[derive(Debug, Default)]
pub struct PublishCounters {
    dropped: AtomicU64,
    published: AtomicU64,
    statuses: AtomicU64,
    rejected: AtomicU64,
    failed: AtomicU64,
}

impl PublishCounters {
    /// Results and statuses dropped before the thread saw them (queue full or thread gone).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Samples sent on a service (whether or not a subscriber was there), statuses included.
    pub fn published(&self) -> u64 {
        self.published.load(Ordering::Relaxed)
    }

    /// Of those, status samples.
    pub fn statuses(&self) -> u64 {
        self.statuses.load(Ordering::Relaxed)
    }

    /// Results refused because a value is NaN or infinite.
    pub fn rejected(&self) -> u64 {
        self.rejected.load(Ordering::Relaxed)
    }

    /// Samples iceoryx2 could not loan or send.
    pub fn failed(&self) -> u64 {
        self.failed.load(Ordering::Relaxed)
    }
}

/// A cheap, cloneable, `Send` way into the publisher thread.
#[derive(Debug, Clone)]
pub struct PublishHandle {
    tx: SyncSender<Message>,
    counters: Arc<PublishCounters>,
}

impl PublishHandle {
    fn offer(&self, m: Message) -> SendOutcome {
        match self.tx.try_send(m) {
            Ok(()) => SendOutcome::Queued,
            Err(e) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                match e {
                    TrySendError::Full(_) => SendOutcome::DroppedFull,
                    TrySendError::Disconnected(_) => SendOutcome::DroppedClosed,
                }
            }
        }
    }

    /// Queues a result for publishing; never blocks.
    pub fn try_send(&self, r: TaskResult) -> SendOutcome {
        self.offer(Message::Result(r))
    }

    /// Queues a result for publishing, waiting for room (lossless: replay, where the data is a
    /// file and back-pressure is right). [`SendOutcome::DroppedClosed`] when the thread ended.
    pub fn send(&self, r: TaskResult) -> SendOutcome {
        match self.tx.send(Message::Result(r)) {
            Ok(()) => SendOutcome::Queued,
            Err(_) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                SendOutcome::DroppedClosed
            }
        }
    }

    /// Queues a status for publishing; never blocks.
    pub fn try_send_status(&self, s: Status) -> SendOutcome {
        self.offer(Message::Status(s))
    }

    /// The counters (dropped here; published, rejected, failed by the thread).
    pub fn counters(&self) -> &PublishCounters {
        &self.counters
    }

    /// Shortcut for `counters().dropped()`.
    pub fn dropped(&self) -> u64 {
        self.counters.dropped()
    }
}

// Handles go to every task actor, on any thread.
const _: fn() = || {
    fn shareable<T: Send + Sync + Clone>() {}
    shareable::<PublishHandle>();
};

/// What the thread did, returned when it ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PublishStats {
    /// Samples sent, statuses included.
    pub published: u64,
    /// Of those, status samples.
    pub statuses: u64,
    /// Results refused (NaN, ±∞).
    pub rejected: u64,
    /// Loan or send failures.
    pub failed: u64,
}

/// Starts the publisher thread.
#[derive(Debug)]
pub struct PublisherThread;

impl PublisherThread {
    /// Starts a thread named `tagsight-publish` that creates a [`Publisher`] with `settings`
    /// and publishes whatever the handles send, until every handle is dropped. Returns once
    /// the services exist (so a subscriber may open them right away).
    ///
    /// # Errors
    /// Whatever [`Publisher::new`] failed with (settings, node, a service by name), or
    /// [`PublishError::Spawn`] when no thread can be started.
    pub fn spawn(
        settings: PublishSettings,
    ) -> Result<(PublishHandle, JoinHandle<PublishStats>), PublishError> {
        let problems = settings.problems();
        if !problems.is_empty() {
            return Err(PublishError::Settings(problems));
        }
        let (tx, rx) = mpsc::sync_channel(settings.queue_capacity);
        let counters = Arc::new(PublishCounters::default());
        let (ready_tx, ready_rx) = mpsc::sync_channel::<Result<(), PublishError>>(1);
        let thread_counters = Arc::clone(&counters);
        let join = std::thread::Builder::new()
            .name("tagsight-publish".into())
            .spawn(move || {
                let publisher = match Publisher::new(&settings) {
                    Ok(p) => {
                        let _ = ready_tx.send(Ok(()));
                        p
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return PublishStats::default();
                    }
                };
                drop(ready_tx);
                run(publisher, &rx, &thread_counters)
            })
            .map_err(PublishError::Spawn)?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok((PublishHandle { tx, counters }, join)),
            Ok(Err(e)) => {
                let _ = join.join();
                Err(e)
            }
            Err(_) => {
                let _ = join.join();
                Err(PublishError::ThreadGone)
            }
        }
    }
}

/// The thread's loop: publish each message; when idle, connect new subscribers; end when every
/// sender is gone. The publisher (node, services) is dropped on return.
fn run(
    mut publisher: Publisher,
    rx: &Receiver<Message>,
    counters: &PublishCounters,
) -> PublishStats {
    tracing::debug!(services = ?publisher.service_names(), "publisher thread started");
    loop {
        let outcome = match rx.recv_timeout(CONNECTION_UPDATE_INTERVAL) {
            Ok(Message::Result(r)) => publisher.publish(&r),
            Ok(Message::Status(s)) => {
                let sent = publisher.publish_status(&s);
                if sent.is_ok() {
                    counters.statuses.fetch_add(1, Ordering::Relaxed);
                }
                sent
            }
            Err(RecvTimeoutError::Timeout) => {
                publisher.update_connections();
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => break,
        };
        match outcome {
            Ok(_) => {
                counters.published.fetch_add(1, Ordering::Relaxed);
            }
            Err(e @ PublishError::Rejected { .. }) => {
                let n = counters.rejected.fetch_add(1, Ordering::Relaxed);
                log_sparsely(n, &e);
            }
            Err(e) => {
                let n = counters.failed.fetch_add(1, Ordering::Relaxed);
                log_sparsely(n, &e);
            }
        }
    }
    let stats = PublishStats {
        published: counters.published(),
        statuses: counters.statuses(),
        rejected: counters.rejected(),
        failed: counters.failed(),
    };
    tracing::debug!(?stats, "publisher thread ends: every handle is gone");
    drop(publisher);
    stats
}

/// Logs the 1st, 10th, 100th, ... failure of a kind: a flood of identical failures must not
/// become a flood of log lines. The counters carry the exact numbers.
fn log_sparsely(previous: u64, e: &PublishError) {
    let n = previous.saturating_add(1);
    if is_power_of_ten(n) {
        tracing::warn!(count = n, "not published: {e}");
    }
}

fn is_power_of_ten(mut n: u64) -> bool {
    while n >= 10 && n.is_multiple_of(10) {
        n /= 10;
    }
    n == 1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Epc, TagRead};
    use crate::results::SyncedRead;

    fn read(i: u16) -> TaskResult {
        TaskResult::Read(SyncedRead {
            task: 0,
            utc_ns: i64::from(i),
            read: TagRead {
                epc: Epc::from_hex("01").unwrap(),
                antenna: Some(i),
                channel_index: None,
                frequency_hz: None,
                phase_rad: None,
                rssi_dbm: None,
                doppler_hz: None,
                first_seen_utc_us: None,
                rospec_id: None,
                tag_seen_count: None,
            },
        })
    }

    #[test]
    fn a_full_queue_drops_and_counts_without_blocking() {
        // The receiving end is held here and never read: the queue fills after 2.
        let (tx, rx) = mpsc::sync_channel(2);
        let h = PublishHandle {
            tx,
            counters: Arc::default(),
        };
        let h2 = h.clone();
        let outcomes: Vec<SendOutcome> = (0..5).map(|i| h.try_send(read(i))).collect();
        assert_eq!(
            outcomes,
            [
                SendOutcome::Queued,
                SendOutcome::Queued,
                SendOutcome::DroppedFull,
                SendOutcome::DroppedFull,
                SendOutcome::DroppedFull
            ]
        );
        assert_eq!(
            h2.try_send_status(Status::default()),
            SendOutcome::DroppedFull
        );
        assert_eq!(h.dropped(), 4, "shared by the clones");
        // The queued ones are the first two, in order.
        for want in 0..2 {
            match rx.try_recv().unwrap() {
                Message::Result(TaskResult::Read(r)) => assert_eq!(r.utc_ns, want),
                other => panic!("{other:?}"),
            }
        }
        drop(rx);
        assert_eq!(h.try_send(read(9)), SendOutcome::DroppedClosed);
        assert_eq!(h2.dropped(), 5);
    }

    #[test]
    fn sparse_logging_picks_powers_of_ten() {
        let logged: Vec<u64> = (0..=10_000).filter(|n| is_power_of_ten(*n)).collect();
        assert_eq!(logged, [1, 10, 100, 1000, 10_000]);
    }

    #[test]
    fn unusable_settings_fail_before_a_thread_starts() {
        let s = PublishSettings {
            max_subscribers: 0,
            ..PublishSettings::default()
        };
        match PublisherThread::spawn(s) {
            Err(PublishError::Settings(p)) => assert_eq!(p.len(), 1),
            other => panic!("{other:?}"),
        }
    }
}
