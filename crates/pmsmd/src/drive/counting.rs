//! A bus wrapper that counts frames and errors in relaxed atomics, so the
//! status can report the loop's bus while the loop runs (no lock, no
//! allocation on the frame path).

use pmsm_bus::{BusCondition, BusError, BusEvents, BusMedium, BusStats, CanBus, RawFrame};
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

    fn medium(&self) -> BusMedium {
        self.inner.medium()
    }

    // The loop learns of bus-off, error-passive, interface down and the
    // like through these: a wrapper that dropped them would hide them.
    fn take_events(&mut self) -> BusEvents {
        self.inner.take_events()
    }

    fn condition(&self) -> BusCondition {
        self.inner.condition()
    }

    fn last_arrival(&self) -> Option<std::time::Instant> {
        self.inner.last_arrival()
    }

    fn answers_inline(&self) -> bool {
        self.inner.answers_inline()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bus that has seen its interface go down.
    struct Down(BusEvents);

    impl CanBus for Down {
        fn send(&mut self, _: &RawFrame) -> Result<(), BusError> {
            Err(BusError::Closed)
        }
        fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError> {
            Ok(None)
        }
        fn recv_deadline(&mut self, _: Instant) -> Result<Option<RawFrame>, BusError> {
            Ok(None)
        }
        fn stats(&self) -> BusStats {
            BusStats::default()
        }
        fn medium(&self) -> BusMedium {
            BusMedium::SocketCan { bitrate_bps: None }
        }
        fn take_events(&mut self) -> BusEvents {
            std::mem::replace(&mut self.0, BusEvents::NONE)
        }
        fn condition(&self) -> BusCondition {
            BusCondition::BusOff
        }
    }

    #[test]
    fn the_loop_sees_the_bus_events_through_the_counters() {
        let mut bus = CountingBus::new(
            Down(BusEvents::INTERFACE_DOWN),
            Arc::new(BusCounters::default()),
        );
        assert_eq!(bus.take_events(), BusEvents::INTERFACE_DOWN);
        assert_eq!(bus.take_events(), BusEvents::NONE, "each reported once");
        assert_eq!(bus.condition(), BusCondition::BusOff);
        assert!(!bus.answers_inline());
    }
}
