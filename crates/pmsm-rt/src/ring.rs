//! The loop's outgoing channels (telemetry, acks): a wait-free
//! single-producer, single-consumer ring (`rtrb`) whose one producer is the
//! loop. Readers share the ring's one consumer behind a mutex, which only
//! readers take.
//!
//! Why not a crossbeam bounded channel: its `try_send` into a full channel,
//! while a reader has claimed the oldest slot and is preempted before
//! emptying it, spins until that reader runs again; a reader preempted by
//! the loop itself on the same CPU runs again only when the kernel throttles
//! the real-time class. Here a full ring is a `Full` at once, and a reader
//! never makes the loop wait.
//!
//! Readers poll: a waiting reader sleeps [`POLL_INTERVAL`] between looks,
//! so the loop never pays for a wake-up.

use rtrb::{Consumer, Producer, RingBuffer};
use std::fmt;
use std::mem::MaybeUninit;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

/// How long a waiting reader sleeps between looks at an empty ring.
pub const POLL_INTERVAL: Duration = Duration::from_micros(500);

/// Why `try_send` did not send.
#[derive(Debug)]
pub(crate) enum TrySendError<T> {
    /// The ring is full; the value is handed back.
    Full(T),
    /// Every reader is gone; the value is handed back.
    Disconnected(T),
}

/// The loop's end of a ring. With a home (a [`KeptRing`]), its producer
/// goes back there when the loop ends, for the next loop.
pub(crate) struct RingSender<T> {
    producer: Option<Producer<T>>,
    home: Option<Arc<Mutex<Option<Producer<T>>>>>,
}

impl<T> RingSender<T> {
    /// Wait-free: never blocks, never spins.
    #[inline]
    pub(crate) fn try_send(&mut self, value: T) -> Result<(), TrySendError<T>> {
        let Some(producer) = self.producer.as_mut() else {
            return Err(TrySendError::Disconnected(value));
        };
        if producer.is_abandoned() {
            return Err(TrySendError::Disconnected(value));
        }
        producer
            .push(value)
            .map_err(|rtrb::PushError::Full(v)| TrySendError::Full(v))
    }

    /// Waits up to `hold` for room, looking every [`POLL_INTERVAL`]: for a
    /// lockstep loop only, which has no deadline to miss.
    pub(crate) fn send_timeout(&mut self, mut value: T, hold: Duration) -> Result<(), T> {
        let deadline = Instant::now() + hold;
        loop {
            match self.try_send(value) {
                Ok(()) => return Ok(()),
                Err(TrySendError::Disconnected(v)) => return Err(v),
                Err(TrySendError::Full(v)) => value = v,
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(value);
            }
            std::thread::sleep(POLL_INTERVAL.min(deadline - now));
        }
    }
}

impl<T> Drop for RingSender<T> {
    fn drop(&mut self) {
        if let (Some(producer), Some(home)) = (self.producer.take(), self.home.as_ref()) {
            *lock(home) = Some(producer);
        }
    }
}

/// Why `try_recv` returned nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TryRecvError {
    /// Nothing waiting now.
    Empty,
    /// Nothing waiting, and the loop is gone.
    Disconnected,
}

/// Why `recv_timeout` returned nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecvTimeoutError {
    /// Nothing came within the timeout.
    Timeout,
    /// Nothing waiting, and the loop is gone.
    Disconnected,
}

impl fmt::Display for TryRecvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TryRecvError::Empty => "nothing waiting",
            TryRecvError::Disconnected => "the loop is gone",
        })
    }
}

impl fmt::Display for RecvTimeoutError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            RecvTimeoutError::Timeout => "nothing came in time",
            RecvTimeoutError::Disconnected => "the loop is gone",
        })
    }
}

impl std::error::Error for TryRecvError {}
impl std::error::Error for RecvTimeoutError {}

/// A reader of one of the loop's rings. Clones share the one consumer:
/// each value goes to one reader.
pub struct RingReceiver<T> {
    consumer: Arc<Mutex<Consumer<T>>>,
    capacity: usize,
}

impl<T> Clone for RingReceiver<T> {
    fn clone(&self) -> Self {
        RingReceiver {
            consumer: Arc::clone(&self.consumer),
            capacity: self.capacity,
        }
    }
}

impl<T> fmt::Debug for RingReceiver<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RingReceiver")
            .field("capacity", &self.capacity)
            .field("len", &self.len())
            .finish()
    }
}

impl<T> RingReceiver<T> {
    /// The oldest value waiting, if any.
    pub fn try_recv(&self) -> Result<T, TryRecvError> {
        let mut consumer = lock(&self.consumer);
        if let Ok(v) = consumer.pop() {
            return Ok(v);
        }
        if consumer.is_abandoned() {
            // A value pushed just before the loop let go is still there.
            consumer.pop().map_err(|_| TryRecvError::Disconnected)
        } else {
            Err(TryRecvError::Empty)
        }
    }

    /// The oldest value, waiting up to `timeout` for one (polling).
    pub fn recv_timeout(&self, timeout: Duration) -> Result<T, RecvTimeoutError> {
        self.recv_deadline(Instant::now() + timeout)
    }

    /// The oldest value, waiting until `deadline` for one (polling).
    pub fn recv_deadline(&self, deadline: Instant) -> Result<T, RecvTimeoutError> {
        loop {
            match self.try_recv() {
                Ok(v) => return Ok(v),
                Err(TryRecvError::Disconnected) => return Err(RecvTimeoutError::Disconnected),
                Err(TryRecvError::Empty) => {}
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(RecvTimeoutError::Timeout);
            }
            std::thread::sleep(POLL_INTERVAL.min(deadline - now));
        }
    }

    /// Every value waiting, oldest first, until the ring is empty; other
    /// readers wait while it lasts (one lock for the lot).
    pub fn try_iter(&self) -> TryIter<'_, T> {
        TryIter {
            consumer: lock(&self.consumer),
        }
    }

    /// How many values are waiting.
    pub fn len(&self) -> usize {
        lock(&self.consumer).slots()
    }

    /// Whether nothing is waiting.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// How many values the ring holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Whether `other` reads the same ring.
    pub fn same_ring(&self, other: &RingReceiver<T>) -> bool {
        Arc::ptr_eq(&self.consumer, &other.consumer)
    }
}

/// [`RingReceiver::try_iter`]: the values waiting, under one lock.
pub struct TryIter<'a, T> {
    consumer: MutexGuard<'a, Consumer<T>>,
}

impl<T> Iterator for TryIter<'_, T> {
    type Item = T;

    fn next(&mut self) -> Option<T> {
        self.consumer.pop().ok()
    }
}

/// A ring of `capacity` slots (at least 1), its pages touched now. Setup
/// only: this allocates.
pub(crate) fn ring<T>(capacity: usize) -> (RingSender<T>, RingReceiver<T>) {
    let (producer, consumer) = new_ring(capacity);
    (
        RingSender {
            producer: Some(producer),
            home: None,
        },
        receiver(consumer),
    )
}

/// A ring kept across loops, one loop at a time: the loop takes its
/// producer ([`KeptRing::sender`]) and gives it back when it ends.
pub(crate) struct KeptRing<T> {
    home: Arc<Mutex<Option<Producer<T>>>>,
    rx: RingReceiver<T>,
}

impl<T> KeptRing<T> {
    pub(crate) fn new(capacity: usize) -> KeptRing<T> {
        let (producer, consumer) = new_ring(capacity);
        KeptRing {
            home: Arc::new(Mutex::new(Some(producer))),
            rx: receiver(consumer),
        }
    }

    /// The producer for one loop; `None` while another loop holds it.
    pub(crate) fn sender(&self) -> Option<RingSender<T>> {
        let producer = lock(&self.home).take()?;
        Some(RingSender {
            producer: Some(producer),
            home: Some(Arc::clone(&self.home)),
        })
    }

    pub(crate) fn receiver(&self) -> &RingReceiver<T> {
        &self.rx
    }
}

impl<T> fmt::Debug for KeptRing<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("KeptRing").field("rx", &self.rx).finish()
    }
}

fn new_ring<T>(capacity: usize) -> (Producer<T>, Consumer<T>) {
    let (mut producer, consumer) = RingBuffer::new(capacity.max(1));
    touch_pages(&mut producer);
    (producer, consumer)
}

/// Writes every slot once (uncommitted: they stay empty), so that the
/// loop's first lap does not take a page fault per few slots.
fn touch_pages<T>(producer: &mut Producer<T>) {
    let slots = producer.slots();
    if let Ok(mut chunk) = producer.write_chunk_uninit(slots) {
        let (first, second) = chunk.as_mut_slices();
        for slot in first.iter_mut().chain(second.iter_mut()) {
            *slot = MaybeUninit::zeroed();
        }
        // Dropped uncommitted: no value is published.
    }
}

fn receiver<T>(consumer: Consumer<T>) -> RingReceiver<T> {
    RingReceiver {
        capacity: consumer.buffer().capacity(),
        consumer: Arc::new(Mutex::new(consumer)),
    }
}

/// The lock of a ring's shared end (the readers' consumer, the commanders'
/// producer, a kept ring's home). A holder that panicked left nothing
/// half-done (rtrb's ends are consistent between calls): take it over.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_ring_refuses_at_once_and_hands_the_value_back() {
        let (mut tx, rx) = ring::<u32>(2);
        assert!(tx.try_send(1).is_ok());
        assert!(tx.try_send(2).is_ok());
        assert!(matches!(tx.try_send(3), Err(TrySendError::Full(3))));
        assert_eq!(rx.try_iter().collect::<Vec<_>>(), [1, 2]);
        assert_eq!(rx.try_recv(), Err(TryRecvError::Empty));
    }

    #[test]
    fn a_reader_holding_the_ring_does_not_hold_up_the_loop() {
        // A reader preempted inside try_recv holds the consumer's lock.
        let (mut tx, rx) = ring::<u32>(4);
        let guard = lock(&rx.consumer);
        assert!(tx.try_send(7).is_ok());
        for v in 8..11 {
            assert!(tx.try_send(v).is_ok());
        }
        assert!(matches!(tx.try_send(11), Err(TrySendError::Full(11))));
        drop(guard);
        assert_eq!(rx.len(), 4);
    }

    #[test]
    fn the_loop_gone_reads_as_disconnected_after_what_it_sent() {
        let (mut tx, rx) = ring::<u32>(4);
        assert!(tx.try_send(5).is_ok());
        drop(tx);
        assert_eq!(rx.try_recv(), Ok(5));
        assert_eq!(rx.try_recv(), Err(TryRecvError::Disconnected));
        assert_eq!(
            rx.recv_timeout(Duration::from_millis(1)),
            Err(RecvTimeoutError::Disconnected)
        );
    }

    #[test]
    fn every_reader_gone_reads_as_disconnected_to_the_loop() {
        let (mut tx, rx) = ring::<u32>(4);
        drop(rx);
        assert!(matches!(tx.try_send(1), Err(TrySendError::Disconnected(1))));
    }

    #[test]
    fn a_kept_ring_serves_one_loop_at_a_time_and_gets_its_producer_back() {
        let kept = KeptRing::<u32>::new(8);
        let mut tx = kept.sender().expect("free");
        assert!(kept.sender().is_none());
        assert!(tx.try_send(1).is_ok());
        drop(tx);
        assert_eq!(kept.receiver().try_recv(), Ok(1));
        // Kept: the producer is home, not gone.
        assert_eq!(kept.receiver().try_recv(), Err(TryRecvError::Empty));
        let mut tx = kept.sender().expect("back home");
        assert!(tx.try_send(2).is_ok());
        assert_eq!(kept.receiver().try_recv(), Ok(2));
    }

    #[test]
    fn a_hold_waits_for_room_and_gives_up_at_its_deadline() {
        let (mut tx, rx) = ring::<u32>(1);
        assert!(tx.try_send(1).is_ok());
        assert_eq!(tx.send_timeout(2, Duration::from_millis(2)), Err(2));
        let reader = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(5));
            let first = rx.try_recv();
            let second = rx.recv_timeout(Duration::from_secs(10));
            (first, second)
        });
        assert_eq!(tx.send_timeout(3, Duration::from_secs(10)), Ok(()));
        assert_eq!(reader.join().unwrap(), (Ok(1), Ok(3)));
    }
}
