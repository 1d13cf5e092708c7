//! Bus-condition faults for the in-process bus: what a SocketCAN node
//! would learn from error frames and errno (bus-off, error-passive,
//! restarts, interface down, ENOBUFS), injected from a test or a fault
//! scenario into one endpoint.

use crate::BusEvents;
use std::sync::atomic::{AtomicBool, AtomicU16, Ordering};
use std::sync::Arc;

#[derive(Debug, Default)]
pub(crate) struct InjectorState {
    /// Events to raise at the endpoint's next call, as error frames would.
    pending: AtomicU16,
    interface_down: AtomicBool,
    bus_off: AtomicBool,
    tx_overrun: AtomicBool,
}

impl InjectorState {
    pub(crate) fn take_pending(&self) -> BusEvents {
        if self.pending.load(Ordering::Relaxed) == 0 {
            return BusEvents::NONE;
        }
        BusEvents::from_bits_truncate(self.pending.swap(0, Ordering::AcqRel))
    }

    pub(crate) fn interface_down(&self) -> bool {
        self.interface_down.load(Ordering::Acquire)
    }

    pub(crate) fn bus_off(&self) -> bool {
        self.bus_off.load(Ordering::Acquire)
    }

    pub(crate) fn tx_overrun(&self) -> bool {
        self.tx_overrun.load(Ordering::Acquire)
    }

    /// The endpoint takes no frames: its interface is down or its
    /// controller off the bus.
    pub(crate) fn deaf(&self) -> bool {
        self.interface_down() || self.bus_off()
    }
}

/// Injects bus conditions into one in-process endpoint
/// ([`InProcessEndpoint::fault_injector`](crate::InProcessEndpoint::fault_injector)).
/// Cheap to clone, usable from any thread; the endpoint notices at its next
/// send or receive (a receiver blocked in `recv_deadline` when nothing
/// arrives notices at its next call).
///
/// - [`set_bus_off`](Self::set_bus_off)`(true)`: raises
///   [`BusEvents::BUS_OFF`]; sends fail with
///   [`BusError::TxOverrun`](crate::BusError::TxOverrun) (as a SocketCAN
///   queue that no longer drains) and nothing is received, until
///   `set_bus_off(false)` raises [`BusEvents::RESTARTED`].
/// - [`set_interface_down`](Self::set_interface_down)`(true)`: raises
///   [`BusEvents::INTERFACE_DOWN`]; sends fail with
///   [`BusError::InterfaceDown`](crate::BusError::InterfaceDown), the next
///   receive fails once with it (as a socket's pending ENETDOWN), then
///   nothing is received until it is up again.
/// - [`set_tx_overrun`](Self::set_tx_overrun)`(true)`: sends fail with
///   `TxOverrun` (ENOBUFS), frames are still received.
/// - [`raise`](Self::raise): reports events without changing behaviour,
///   e.g. [`BusEvents::ERROR_PASSIVE`] or [`BusEvents::ERROR_WARNING`].
#[derive(Debug, Clone, Default)]
pub struct BusFaultInjector {
    pub(crate) state: Arc<InjectorState>,
}

impl BusFaultInjector {
    /// Reports `events` at the endpoint's next call, as error frames would.
    pub fn raise(&self, events: BusEvents) {
        self.state.pending.fetch_or(events.bits(), Ordering::AcqRel);
    }

    /// Takes the endpoint's interface down (or brings it back up).
    pub fn set_interface_down(&self, down: bool) {
        let was = self.state.interface_down.swap(down, Ordering::AcqRel);
        if down && !was {
            self.raise(BusEvents::INTERFACE_DOWN);
        }
    }

    /// Puts the endpoint's controller bus-off (or restarts it).
    pub fn set_bus_off(&self, off: bool) {
        let was = self.state.bus_off.swap(off, Ordering::AcqRel);
        match (was, off) {
            (false, true) => self.raise(BusEvents::BUS_OFF),
            (true, false) => self.raise(BusEvents::RESTARTED),
            _ => {}
        }
    }

    /// Makes every send fail with ENOBUFS (or stops doing so).
    pub fn set_tx_overrun(&self, overrun: bool) {
        self.state.tx_overrun.store(overrun, Ordering::Release);
    }
}
