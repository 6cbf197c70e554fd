//! A bounded queue between two actors, with the edge's policy when it is full chosen by the
//! sender (`shared/docs/DESIGN.md`, "Actors"):
//!
//! - [`Inbox::push_drop_oldest`]: never waits; when full, the oldest item is dropped to make
//!   room and the drop is reported, so a live source never blocks its socket or device and the
//!   consumer always sees the freshest data.
//! - [`Inbox::send`]: waits for room (lossless), for replay, where the data is a file and
//!   back-pressure is the right answer.
//!
//! The bound is a number of items and, for queues that carry frames, a number of bytes
//! ([`Inbox::with_byte_limit`]: each item weighed by a function of the queue's): a frame is
//! hundreds of kilobytes to megabytes, so a count alone lets a lagging task hold gigabytes.
//! One item is always let in, however heavy, so that nothing is refused for its size.
//!
//! Blocking (Mutex + Condvar): the consumers are OS threads. [`Inbox::push_drop_oldest`] holds
//! the lock only to move one item, so it may be called from an async task.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// What [`Inbox::recv_timeout`] got.
#[derive(Debug, PartialEq, Eq)]
pub enum Recv<T> {
    /// An item.
    Item(T),
    /// Nothing arrived within the timeout.
    Timeout,
    /// Closed and drained: nothing more will come.
    Closed,
}

/// The sending side went away or the queue was closed: the item is handed back.
#[derive(Debug, PartialEq, Eq)]
pub struct Closed<T>(pub T);

struct State<T> {
    items: VecDeque<T>,
    /// The weight of `items`, by [`Shared::weigh`].
    bytes: usize,
    closed: bool,
}

struct Shared<T> {
    state: Mutex<State<T>>,
    /// Signalled when an item arrives or the queue closes.
    not_empty: Condvar,
    /// Signalled when an item leaves or the queue closes.
    not_full: Condvar,
    capacity: usize,
    /// Most bytes queued at once (`usize::MAX`: no byte bound).
    max_bytes: usize,
    /// An item's weight in bytes.
    weigh: fn(&T) -> usize,
}

impl<T> Shared<T> {
    /// Whether `s` has room for one more item weighing `w`: under the item count, and under
    /// the byte bound unless the queue is empty (one item always fits).
    fn has_room(&self, s: &State<T>, w: usize) -> bool {
        s.items.len() < self.capacity
            && (s.items.is_empty() || s.bytes.saturating_add(w) <= self.max_bytes)
    }
}

/// A bounded multi-producer, single-consumer queue. Clones share the queue.
pub struct Inbox<T> {
    shared: Arc<Shared<T>>,
}

impl<T> Clone for Inbox<T> {
    fn clone(&self) -> Self {
        Self {
            shared: Arc::clone(&self.shared),
        }
    }
}

impl<T> std::fmt::Debug for Inbox<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Inbox")
            .field("capacity", &self.shared.capacity)
            .field("len", &self.len())
            .finish()
    }
}

impl<T> Inbox<T> {
    /// A queue holding at most `capacity` items (at least 1).
    pub fn new(capacity: usize) -> Self {
        Self::with_byte_limit(capacity, usize::MAX, |_| 0)
    }

    /// A queue holding at most `capacity` items (at least 1) and at most `max_bytes` bytes of
    /// them by `weigh` (except that one item always fits).
    pub fn with_byte_limit(capacity: usize, max_bytes: usize, weigh: fn(&T) -> usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            shared: Arc::new(Shared {
                state: Mutex::new(State {
                    items: VecDeque::with_capacity(capacity.min(4096)),
                    bytes: 0,
                    closed: false,
                }),
                not_empty: Condvar::new(),
                not_full: Condvar::new(),
                capacity,
                max_bytes,
                weigh,
            }),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State<T>> {
        // A panic while holding this lock cannot leave the deque inconsistent (every critical
        // section is a single push/pop), so a poisoned lock is still usable.
        self.shared
            .state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Appends `item`; when the queue is full (items or bytes), first takes out the oldest
    /// items until it fits, which are returned (so the caller can count what kind of item was
    /// lost; empty, without allocating, when nothing was).
    ///
    /// # Errors
    /// [`Closed`] with the item when the queue was closed.
    pub fn push_drop_oldest(&self, item: T) -> Result<Vec<T>, Closed<T>> {
        let w = (self.shared.weigh)(&item);
        let mut s = self.lock();
        if s.closed {
            return Err(Closed(item));
        }
        let mut dropped = Vec::new();
        while !self.shared.has_room(&s, w) {
            match s.items.pop_front() {
                Some(old) => {
                    s.bytes = s.bytes.saturating_sub((self.shared.weigh)(&old));
                    dropped.push(old);
                }
                None => break,
            }
        }
        s.bytes = s.bytes.saturating_add(w);
        s.items.push_back(item);
        drop(s);
        self.shared.not_empty.notify_one();
        // The dropped items are dropped here, outside the lock.
        Ok(dropped)
    }

    /// Appends `item`, waiting for room.
    ///
    /// # Errors
    /// [`Closed`] when the queue is (or becomes, while waiting) closed.
    pub fn send(&self, item: T) -> Result<(), Closed<T>> {
        let w = (self.shared.weigh)(&item);
        let mut s = self.lock();
        loop {
            if s.closed {
                return Err(Closed(item));
            }
            if self.shared.has_room(&s, w) {
                s.bytes = s.bytes.saturating_add(w);
                s.items.push_back(item);
                drop(s);
                self.shared.not_empty.notify_one();
                return Ok(());
            }
            s = self
                .shared
                .not_full
                .wait(s)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
        }
    }

    /// Takes the oldest item, waiting at most `timeout` for one.
    pub fn recv_timeout(&self, timeout: Duration) -> Recv<T> {
        let mut s = self.lock();
        loop {
            if let Some(item) = s.items.pop_front() {
                s.bytes = s.bytes.saturating_sub((self.shared.weigh)(&item));
                drop(s);
                self.shared.not_full.notify_one();
                return Recv::Item(item);
            }
            if s.closed {
                return Recv::Closed;
            }
            let (guard, result) = self
                .shared
                .not_empty
                .wait_timeout(s, timeout)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            s = guard;
            if result.timed_out() && s.items.is_empty() {
                return if s.closed {
                    Recv::Closed
                } else {
                    Recv::Timeout
                };
            }
        }
    }

    /// Takes the oldest item, waiting as long as it takes; `None` once closed and drained.
    pub fn recv(&self) -> Option<T> {
        loop {
            match self.recv_timeout(Duration::from_secs(3600)) {
                Recv::Item(item) => return Some(item),
                Recv::Closed => return None,
                Recv::Timeout => {}
            }
        }
    }

    /// Closes the queue: sends fail from now on; the consumer still drains what is queued.
    pub fn close(&self) {
        self.lock().closed = true;
        self.shared.not_empty.notify_all();
        self.shared.not_full.notify_all();
    }

    /// Whether [`close`](Self::close) was called.
    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Items queued now.
    pub fn len(&self) -> usize {
        self.lock().items.len()
    }

    /// Nothing queued now.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The capacity.
    pub fn capacity(&self) -> usize {
        self.shared.capacity
    }

    /// Bytes queued now, by the queue's weight function (0 for a queue without a byte bound).
    pub fn bytes(&self) -> usize {
        self.lock().bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drop_oldest_keeps_the_newest() {
        let q = Inbox::new(3);
        let mut dropped = Vec::new();
        for i in 0..5 {
            dropped.extend(q.push_drop_oldest(i).unwrap());
        }
        assert_eq!(q.bytes(), 0, "no byte bound: nothing weighed");
        assert_eq!(dropped, vec![0, 1]);
        let got: Vec<i32> = std::iter::from_fn(|| match q.recv_timeout(Duration::ZERO) {
            Recv::Item(i) => Some(i),
            _ => None,
        })
        .collect();
        assert_eq!(got, vec![2, 3, 4]);
    }

    #[test]
    fn send_waits_for_room_and_loses_nothing() {
        let q = Inbox::new(2);
        let producer = {
            let q = q.clone();
            std::thread::spawn(move || {
                for i in 0..1000 {
                    q.send(i).unwrap();
                }
                q.close();
            })
        };
        let mut got = Vec::new();
        while let Some(i) = q.recv() {
            got.push(i);
        }
        producer.join().unwrap();
        assert_eq!(got, (0..1000).collect::<Vec<_>>());
    }

    #[test]
    fn close_drains_then_ends_and_refuses_sends() {
        let q = Inbox::new(4);
        q.send(1).unwrap();
        q.close();
        assert_eq!(q.send(2), Err(Closed(2)));
        assert_eq!(q.push_drop_oldest(3), Err(Closed(3)));
        assert_eq!(q.recv_timeout(Duration::ZERO), Recv::Item(1));
        assert_eq!(q.recv_timeout(Duration::from_millis(1)), Recv::Closed);
    }

    #[test]
    fn close_wakes_a_blocked_sender() {
        let q = Inbox::new(1);
        q.send(0).unwrap();
        let sender = {
            let q = q.clone();
            std::thread::spawn(move || q.send(1))
        };
        std::thread::sleep(Duration::from_millis(20));
        q.close();
        assert_eq!(sender.join().unwrap(), Err(Closed(1)));
    }

    #[test]
    fn the_byte_bound_drops_as_many_old_items_as_a_heavy_one_needs() {
        // Items weigh their value in bytes; at most 10 bytes queued.
        let q = Inbox::with_byte_limit(100, 10, |w: &usize| *w);
        for w in [3, 3, 3] {
            assert!(q.push_drop_oldest(w).unwrap().is_empty());
        }
        assert_eq!(q.bytes(), 9);
        assert_eq!(
            q.push_drop_oldest(7).unwrap(),
            vec![3, 3],
            "9 + 7 > 10: two go"
        );
        assert_eq!(q.bytes(), 10);
        // One item heavier than the whole bound still goes in, alone.
        assert_eq!(q.push_drop_oldest(50).unwrap(), vec![3, 7]);
        assert_eq!((q.len(), q.bytes()), (1, 50));
        assert_eq!(q.recv_timeout(Duration::ZERO), Recv::Item(50));
        assert_eq!(q.bytes(), 0);
    }

    #[test]
    fn send_waits_for_bytes_to_leave_and_loses_nothing() {
        let q = Inbox::with_byte_limit(1000, 8, |w: &usize| *w);
        let producer = {
            let q = q.clone();
            std::thread::spawn(move || {
                for _ in 0..200 {
                    q.send(5).unwrap();
                }
                q.close();
            })
        };
        let mut got = 0;
        while let Some(w) = q.recv() {
            assert!(q.bytes() <= 8);
            got += w;
        }
        producer.join().unwrap();
        assert_eq!(got, 1000);
    }

    #[test]
    fn timeout_when_idle() {
        let q: Inbox<u8> = Inbox::new(1);
        assert_eq!(q.recv_timeout(Duration::from_millis(1)), Recv::Timeout);
    }
}
