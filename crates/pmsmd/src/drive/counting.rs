//! A bus wrapper that counts frames and errors in relaxed atomics, so the
//! status can report the loop's bus while the loop runs (no lock, no
//! allocation on the frame path).

use pmsm_bus::{BusError, BusStats, CanBus, RawFrame};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Live counters of one endpoint.
#[derive(Debug, Default)]
pub struct BusCounters {
    /// Frames sent.
    pub sent: AtomicU64,
    /// Frames received.
    pub received: AtomicU64,
    /// Send or receive errors (a closed bus excluded).
    pub errors: AtomicU64,
}

/// `inner`, counted.
pub struct CountingBus<B> {
    inner: B,
    counters: Arc<BusCounters>,
}

impl<B> CountingBus<B> {
    /// Wraps `inner`.
    pub fn new(inner: B, counters: Arc<BusCounters>) -> CountingBus<B> {
        CountingBus { inner, counters }
    }

    fn count_rx(&self, r: &Result<Option<RawFrame>, BusError>) {
        match r {
            Ok(Some(_)) => {
                self.counters.received.fetch_add(1, Ordering::Relaxed);
            }
            Ok(None) | Err(BusError::Closed) => {}
            Err(_) => {
                self.counters.errors.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl<B: CanBus> CanBus for CountingBus<B> {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        let r = self.inner.send(frame);
        match &r {
            Ok(()) => self.counters.sent.fetch_add(1, Ordering::Relaxed),
            Err(BusError::Closed) => 0,
            Err(_) => self.counters.errors.fetch_add(1, Ordering::Relaxed),
        };
        r
    }

    fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError> {
        let r = self.inner.try_recv();
        self.count_rx(&r);
        r
    }

    fn recv_deadline(&mut self, deadline: Instant) -> Result<Option<RawFrame>, BusError> {
        let r = self.inner.recv_deadline(deadline);
        self.count_rx(&r);
        r
    }

    fn stats(&self) -> BusStats {
        self.inner.stats()
    }
}
