//! The bounded frame queue between capture and processing.
//!
//! [`Policy::NewestWins`] (live): a push into a full queue drops the oldest
//! frame and counts it, so capture never waits on inference.
//! [`Policy::Block`] (replay): a push into a full queue waits, so no frame
//! is lost. Either side may close the queue: pushes then return `false` at
//! once (a producer waiting on a full queue included), pops drain what is
//! left. So a producer learns that its consumer is gone, and a consumer
//! that its producer is done.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    NewestWins,
    Block,
}

#[derive(Debug)]
struct Inner<T> {
    items: VecDeque<T>,
    closed: bool,
    dropped: u64,
}

/// A bounded multi-producer, multi-consumer queue.
#[derive(Debug)]
pub struct FrameQueue<T> {
    inner: Mutex<Inner<T>>,
    changed: Condvar,
    capacity: usize,
    policy: Policy,
}

impl<T> FrameQueue<T> {
    pub fn new(capacity: usize, policy: Policy) -> Self {
        Self {
            inner: Mutex::new(Inner {
                items: VecDeque::with_capacity(capacity.max(1)),
                closed: false,
                dropped: 0,
            }),
            changed: Condvar::new(),
            capacity: capacity.max(1),
            policy,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner<T>> {
        // A panic while holding this lock leaves plain data behind: go on.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Adds an item; `false` when the queue is closed (the item is dropped).
    pub fn push(&self, item: T) -> bool {
        let mut g = self.lock();
        loop {
            if g.closed {
                return false;
            }
            if g.items.len() < self.capacity {
                break;
            }
            match self.policy {
                Policy::NewestWins => {
                    g.items.pop_front();
                    g.dropped += 1;
                    break;
                }
                Policy::Block => {
                    g = self.changed.wait(g).unwrap_or_else(|e| e.into_inner());
                }
            }
        }
        g.items.push_back(item);
        self.changed.notify_all();
        true
    }

    /// The oldest item; waits while the queue is empty and open. `None`
    /// once it is closed and drained.
    pub fn pop(&self) -> Option<T> {
        let mut g = self.lock();
        loop {
            if let Some(x) = g.items.pop_front() {
                self.changed.notify_all();
                return Some(x);
            }
            if g.closed {
                return None;
            }
            g = self.changed.wait(g).unwrap_or_else(|e| e.into_inner());
        }
    }

    /// No more pushes; pops drain what is left. Wakes every waiter.
    pub fn close(&self) {
        self.lock().closed = true;
        self.changed.notify_all();
    }

    /// Whether the queue was closed.
    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Waits up to `timeout` for the queue to be closed; returns whether it
    /// is.
    pub fn wait_closed(&self, timeout: std::time::Duration) -> bool {
        let deadline = std::time::Instant::now() + timeout;
        let mut g = self.lock();
        while !g.closed {
            let now = std::time::Instant::now();
            if now >= deadline {
                break;
            }
            g = self
                .changed
                .wait_timeout(g, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        g.closed
    }

    pub fn len(&self) -> usize {
        self.lock().items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn dropped(&self) -> u64 {
        self.lock().dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn newest_wins_drops_the_oldest_and_counts() {
        let q = FrameQueue::new(2, Policy::NewestWins);
        for i in 0..5 {
            assert!(q.push(i));
        }
        assert_eq!(q.dropped(), 3);
        q.close();
        assert_eq!((q.pop(), q.pop(), q.pop()), (Some(3), Some(4), None));
        assert!(!q.push(9));
    }

    #[test]
    fn closing_releases_a_producer_waiting_on_a_full_queue() {
        let q = Arc::new(FrameQueue::new(1, Policy::Block));
        assert!(q.push(0));
        let p = q.clone();
        let producer = std::thread::spawn(move || p.push(1));
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert!(!q.wait_closed(std::time::Duration::from_millis(10)));
        q.close();
        assert!(!producer.join().expect("producer"), "the push fails");
        assert!(q.wait_closed(std::time::Duration::ZERO));
        assert_eq!((q.pop(), q.pop()), (Some(0), None));
    }

    #[test]
    fn block_loses_nothing() {
        let q = Arc::new(FrameQueue::new(1, Policy::Block));
        let p = q.clone();
        let producer = std::thread::spawn(move || {
            for i in 0..100 {
                p.push(i);
            }
            p.close();
        });
        let mut got = Vec::new();
        while let Some(x) = q.pop() {
            got.push(x);
        }
        producer.join().expect("producer");
        assert_eq!(got, (0..100).collect::<Vec<_>>());
        assert_eq!(q.dropped(), 0);
    }
}
