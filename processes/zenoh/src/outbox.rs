//! The bounded hand-over between the two sides of the gateway. The side that offers never
//! waits: when the queue is full the sample is dropped and counted, so a Zenoh link that
//! stalls (a slow peer, a full TCP window) never holds up the iceoryx2 side, and a flood from
//! Zenoh never holds up Zenoh's own threads.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::Duration;

/// Counters of one outbox, shared by its two ends.
#[derive(Debug, Default)]
pub struct Counters {
    pub offered: AtomicU64,
    pub dropped: AtomicU64,
}

impl Counters {
    pub fn offered(&self) -> u64 {
        self.offered.load(Ordering::Relaxed)
    }
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// The offering end (cloneable: one per Zenoh subscriber callback).
#[derive(Debug)]
pub struct Sender<T> {
    tx: SyncSender<T>,
    counters: Arc<Counters>,
}

impl<T> Clone for Sender<T> {
    fn clone(&self) -> Self {
        Sender {
            tx: self.tx.clone(),
            counters: self.counters.clone(),
        }
    }
}

/// What became of an offer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offered {
    Queued,
    /// The queue was full: dropped and counted.
    Dropped,
    /// The taking end has gone (the gateway is ending).
    Closed,
}

impl<T> Sender<T> {
    /// Queues `item` if there is room; never blocks.
    pub fn offer(&self, item: T) -> Offered {
        self.counters.offered.fetch_add(1, Ordering::Relaxed);
        match self.tx.try_send(item) {
            Ok(()) => Offered::Queued,
            Err(TrySendError::Full(_)) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                Offered::Dropped
            }
            Err(TrySendError::Disconnected(_)) => Offered::Closed,
        }
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }
}

/// The taking end.
pub struct Taker<T> {
    rx: Receiver<T>,
}

impl<T> Taker<T> {
    /// The next item, waiting up to `timeout`; `None` on timeout, `Err` once every sender has
    /// gone and the queue is empty.
    pub fn take(&self, timeout: Duration) -> Result<Option<T>, Closed> {
        match self.rx.recv_timeout(timeout) {
            Ok(x) => Ok(Some(x)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(Closed),
        }
    }

    /// The next item if one is queued.
    pub fn try_take(&self) -> Option<T> {
        self.rx.try_recv().ok()
    }
}

/// Every sender has gone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Closed;

/// An outbox holding at most `capacity` items (at least 1).
pub fn bounded<T>(capacity: usize) -> (Sender<T>, Taker<T>) {
    let (tx, rx) = mpsc::sync_channel(capacity.max(1));
    (
        Sender {
            tx,
            counters: Arc::new(Counters::default()),
        },
        Taker { rx },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn a_full_outbox_drops_and_counts_without_blocking() {
        let (tx, rx) = bounded::<u64>(8);
        // Nobody takes: the first 8 are queued, the rest dropped, and no offer waits.
        let start = Instant::now();
        let results: Vec<Offered> = (0..1000).map(|i| tx.offer(i)).collect();
        let took = start.elapsed();
        assert!(took < Duration::from_millis(200), "offers took {took:?}");
        assert!(results[..8].iter().all(|r| *r == Offered::Queued));
        assert!(results[8..].iter().all(|r| *r == Offered::Dropped));
        assert_eq!(tx.counters().offered(), 1000);
        assert_eq!(tx.counters().dropped(), 992);
        // What was queued comes out in order, and there is room again.
        let got: Vec<u64> = std::iter::from_fn(|| rx.try_take()).collect();
        assert_eq!(got, (0..8).collect::<Vec<_>>());
        assert_eq!(tx.offer(5000), Offered::Queued);
        assert_eq!(rx.take(Duration::from_millis(10)), Ok(Some(5000)));
        assert_eq!(rx.take(Duration::from_millis(1)), Ok(None));
    }

    #[test]
    fn a_slow_taker_loses_samples_but_never_stalls_the_offering_side() {
        let (tx, rx) = bounded::<u64>(4);
        let taker = std::thread::spawn(move || {
            let mut got = Vec::new();
            while let Ok(x) = rx.take(Duration::from_millis(500)) {
                match x {
                    Some(x) => {
                        got.push(x);
                        std::thread::sleep(Duration::from_millis(2)); // a stalled link
                    }
                    None => break,
                }
            }
            got
        });
        let mut worst = Duration::ZERO;
        for i in 0..300 {
            let t = Instant::now();
            tx.offer(i);
            worst = worst.max(t.elapsed());
            std::thread::sleep(Duration::from_micros(50));
        }
        let dropped = tx.counters().dropped();
        drop(tx);
        let got = taker.join().unwrap();
        assert!(dropped > 0, "the taker kept up: the test shows nothing");
        assert_eq!(got.len() as u64 + dropped, 300);
        assert!(got.windows(2).all(|w| w[0] < w[1]), "in order");
        assert!(
            worst < Duration::from_millis(20),
            "an offer waited {worst:?}"
        );
        assert_eq!(rx_closed_after_senders_go(), Err(Closed));
    }

    fn rx_closed_after_senders_go() -> Result<Option<u8>, Closed> {
        let (tx, rx) = bounded::<u8>(1);
        drop(tx);
        rx.take(Duration::from_millis(1))
    }
}
