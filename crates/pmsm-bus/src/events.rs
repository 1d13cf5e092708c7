//! Bus conditions beyond frames: what the CAN controller, the interface
//! and the socket report (bus-off, error-passive, restarts, interface down,
//! transmit overrun, receive-queue drops), as a flag set a node takes once
//! per period and a condition it can show.
//!
//! SocketCAN reports controller states as error frames (linux/can/error.h);
//! [`decode_error_frame`] turns one into [`BusEvents`]. The in-process bus
//! raises the same events from a [`BusFaultInjector`](crate::BusFaultInjector).

use crate::BusStats;
use std::fmt;

/// Error-frame class bits in the CAN id (linux/can/error.h; stable ABI).
pub(crate) mod err {
    /// Controller problem: details in data[1].
    pub const CRTL: u32 = 0x0000_0004;
    /// Bus-off.
    pub const BUSOFF: u32 = 0x0000_0040;
    /// The controller was restarted.
    pub const RESTARTED: u32 = 0x0000_0100;
    /// The classes this crate asks the kernel for (`CAN_RAW_ERR_FILTER`).
    pub const SUBSCRIBED: u32 = CRTL | BUSOFF | RESTARTED;
    /// data[1] of a CRTL error frame.
    pub const CRTL_RX_OVERFLOW: u8 = 0x01;
    pub const CRTL_TX_OVERFLOW: u8 = 0x02;
    pub const CRTL_RX_WARNING: u8 = 0x04;
    pub const CRTL_TX_WARNING: u8 = 0x08;
    pub const CRTL_RX_PASSIVE: u8 = 0x10;
    pub const CRTL_TX_PASSIVE: u8 = 0x20;
    pub const CRTL_ACTIVE: u8 = 0x40;
}

/// A set of bus events, raised since the node last took them
/// ([`CanBus::take_events`](crate::CanBus::take_events)).
#[derive(Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct BusEvents(u16);

impl BusEvents {
    /// Nothing happened.
    pub const NONE: BusEvents = BusEvents(0);
    /// The CAN controller went bus-off (transmit error counter > 255): it
    /// takes no part in the bus until restarted. `CAN_ERR_BUSOFF`.
    pub const BUS_OFF: BusEvents = BusEvents(1 << 0);
    /// An error counter passed 127: the controller is error-passive (it
    /// still sends, but its error flags no longer destroy frames).
    /// `CAN_ERR_CRTL_{RX,TX}_PASSIVE`.
    pub const ERROR_PASSIVE: BusEvents = BusEvents(1 << 1);
    /// An error counter passed 95. `CAN_ERR_CRTL_{RX,TX}_WARNING`.
    pub const ERROR_WARNING: BusEvents = BusEvents(1 << 2);
    /// The controller is back to error-active. `CAN_ERR_CRTL_ACTIVE`.
    pub const ERROR_ACTIVE: BusEvents = BusEvents(1 << 3);
    /// The controller was restarted after bus-off. `CAN_ERR_RESTARTED`.
    pub const RESTARTED: BusEvents = BusEvents(1 << 4);
    /// The controller's own receive or transmit buffer overflowed: frames
    /// were lost in hardware. `CAN_ERR_CRTL_{RX,TX}_OVERFLOW`.
    pub const CONTROLLER_OVERFLOW: BusEvents = BusEvents(1 << 5);
    /// The socket's receive queue was full and frames for this node were
    /// dropped (SocketCAN: the `SO_RXQ_OVFL` counter went up; in-process:
    /// the endpoint's queue was full). The count is in
    /// [`BusStats::rx_queue_full_drops`].
    pub const RX_QUEUE_OVERFLOW: BusEvents = BusEvents(1 << 6);
    /// The interface is down or gone (ENETDOWN, ENXIO, ENODEV on a bound
    /// socket).
    pub const INTERFACE_DOWN: BusEvents = BusEvents(1 << 7);
    /// A send was refused with ENOBUFS: the interface's transmit queue is
    /// full (nothing drains it: bus-off, no other node acknowledging, or
    /// more traffic than the bit rate).
    pub const TX_OVERRUN: BusEvents = BusEvents(1 << 8);

    const NAMED: [(BusEvents, &'static str); 9] = [
        (BusEvents::BUS_OFF, "bus-off"),
        (BusEvents::ERROR_PASSIVE, "error-passive"),
        (BusEvents::ERROR_WARNING, "error-warning"),
        (BusEvents::ERROR_ACTIVE, "error-active"),
        (BusEvents::RESTARTED, "restarted"),
        (BusEvents::CONTROLLER_OVERFLOW, "controller-overflow"),
        (BusEvents::RX_QUEUE_OVERFLOW, "rx-queue-overflow"),
        (BusEvents::INTERFACE_DOWN, "interface-down"),
        (BusEvents::TX_OVERRUN, "tx-overrun"),
    ];

    /// The raw bits (stable within this crate version only).
    pub const fn bits(self) -> u16 {
        self.0
    }

    /// A set from raw bits; unknown bits are dropped.
    pub const fn from_bits_truncate(bits: u16) -> BusEvents {
        BusEvents(bits & 0x01FF)
    }

    /// No event.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Every event of `other` is in `self`.
    pub const fn contains(self, other: BusEvents) -> bool {
        self.0 & other.0 == other.0 && other.0 != 0
    }

    /// Any event of `other` is in `self`.
    pub const fn intersects(self, other: BusEvents) -> bool {
        self.0 & other.0 != 0
    }

    /// Both sets.
    pub const fn union(self, other: BusEvents) -> BusEvents {
        BusEvents(self.0 | other.0)
    }

    /// Adds `other`.
    pub fn insert(&mut self, other: BusEvents) {
        self.0 |= other.0;
    }

    /// The names of the events in the set, in a fixed order.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        BusEvents::NAMED
            .into_iter()
            .filter(move |(e, _)| self.contains(*e))
            .map(|(_, name)| name)
    }
}

impl std::ops::BitOr for BusEvents {
    type Output = BusEvents;
    fn bitor(self, o: BusEvents) -> BusEvents {
        self.union(o)
    }
}

impl fmt::Debug for BusEvents {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_set().entries(self.names()).finish()
    }
}

impl fmt::Display for BusEvents {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return f.write_str("none");
        }
        for (i, name) in self.names().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            f.write_str(name)?;
        }
        Ok(())
    }
}

/// The last known state of a node's bus, from the events it saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BusCondition {
    /// Error-active: all well as far as the controller says.
    #[default]
    ErrorActive,
    /// An error counter above 95.
    ErrorWarning,
    /// An error counter above 127.
    ErrorPassive,
    /// Bus-off: the controller takes no part until restarted.
    BusOff,
    /// The interface is down or gone; a send or a frame received after it
    /// came back makes it error-active again.
    InterfaceDown,
}

impl BusCondition {
    /// Frames can be exchanged (error-warning and error-passive still do).
    pub fn can_communicate(self) -> bool {
        !matches!(self, BusCondition::BusOff | BusCondition::InterfaceDown)
    }
}

impl fmt::Display for BusCondition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BusCondition::ErrorActive => "error-active",
            BusCondition::ErrorWarning => "error-warning",
            BusCondition::ErrorPassive => "error-passive",
            BusCondition::BusOff => "bus-off",
            BusCondition::InterfaceDown => "interface-down",
        })
    }
}

/// The events of one SocketCAN error frame (`can_id` with `CAN_ERR_FLAG`,
/// its 8 data bytes).
pub fn decode_error_frame(can_id: u32, data: &[u8; 8]) -> BusEvents {
    let class = can_id & 0x1FFF_FFFF;
    let mut events = BusEvents::NONE;
    if class & err::BUSOFF != 0 {
        events.insert(BusEvents::BUS_OFF);
    }
    if class & err::RESTARTED != 0 {
        events.insert(BusEvents::RESTARTED);
    }
    if class & err::CRTL != 0 {
        let detail = data[1];
        if detail & (err::CRTL_RX_PASSIVE | err::CRTL_TX_PASSIVE) != 0 {
            events.insert(BusEvents::ERROR_PASSIVE);
        }
        if detail & (err::CRTL_RX_WARNING | err::CRTL_TX_WARNING) != 0 {
            events.insert(BusEvents::ERROR_WARNING);
        }
        if detail & err::CRTL_ACTIVE != 0 {
            events.insert(BusEvents::ERROR_ACTIVE);
        }
        if detail & (err::CRTL_RX_OVERFLOW | err::CRTL_TX_OVERFLOW) != 0 {
            events.insert(BusEvents::CONTROLLER_OVERFLOW);
        }
    }
    events
}

/// Events raised and not yet taken, the condition they imply, and their
/// counts in [`BusStats`]: one per endpoint, allocation-free.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct HealthTracker {
    pending: BusEvents,
    condition: BusCondition,
}

impl HealthTracker {
    /// Records `events`: pending for the next take, counted, condition
    /// updated (the worst state the set implies wins).
    pub(crate) fn raise(&mut self, events: BusEvents, stats: &mut BusStats) {
        if events.is_empty() {
            return;
        }
        self.pending.insert(events);
        let count = |e: BusEvents, n: &mut u64| {
            if events.contains(e) {
                *n += 1;
            }
        };
        count(BusEvents::BUS_OFF, &mut stats.bus_off_events);
        count(BusEvents::ERROR_PASSIVE, &mut stats.error_passive_events);
        count(BusEvents::ERROR_WARNING, &mut stats.error_warning_events);
        count(BusEvents::RESTARTED, &mut stats.controller_restarts);
        count(
            BusEvents::CONTROLLER_OVERFLOW,
            &mut stats.controller_overflows,
        );
        if events.intersects(BusEvents::RESTARTED | BusEvents::ERROR_ACTIVE) {
            self.condition = BusCondition::ErrorActive;
        }
        if events.contains(BusEvents::ERROR_WARNING) && self.condition == BusCondition::ErrorActive
        {
            self.condition = BusCondition::ErrorWarning;
        }
        if events.contains(BusEvents::ERROR_PASSIVE) && self.condition != BusCondition::BusOff {
            self.condition = BusCondition::ErrorPassive;
        }
        if events.contains(BusEvents::BUS_OFF) {
            self.condition = BusCondition::BusOff;
        }
        if events.contains(BusEvents::INTERFACE_DOWN) {
            self.condition = BusCondition::InterfaceDown;
        }
    }

    /// A send went through or a frame came in: the interface is up.
    pub(crate) fn traffic_ok(&mut self) {
        if self.condition == BusCondition::InterfaceDown {
            self.condition = BusCondition::ErrorActive;
        }
    }

    pub(crate) fn take(&mut self) -> BusEvents {
        std::mem::take(&mut self.pending)
    }

    pub(crate) fn condition(&self) -> BusCondition {
        self.condition
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_frames_decode_to_their_events() {
        let none = [0u8; 8];
        let flag = 0x2000_0000;
        assert_eq!(
            decode_error_frame(flag | err::BUSOFF, &none),
            BusEvents::BUS_OFF
        );
        assert_eq!(
            decode_error_frame(flag | err::RESTARTED, &none),
            BusEvents::RESTARTED
        );
        let mut passive = [0u8; 8];
        passive[1] = err::CRTL_TX_PASSIVE | err::CRTL_RX_WARNING;
        assert_eq!(
            decode_error_frame(flag | err::CRTL, &passive),
            BusEvents::ERROR_PASSIVE | BusEvents::ERROR_WARNING
        );
        let mut active = [0u8; 8];
        active[1] = err::CRTL_ACTIVE | err::CRTL_RX_OVERFLOW;
        assert_eq!(
            decode_error_frame(flag | err::CRTL, &active),
            BusEvents::ERROR_ACTIVE | BusEvents::CONTROLLER_OVERFLOW
        );
        // CRTL details count only with the CRTL class bit.
        assert_eq!(decode_error_frame(flag, &passive), BusEvents::NONE);
    }

    #[test]
    fn tracker_counts_and_follows_the_worst_state() {
        let mut t = HealthTracker::default();
        let mut s = BusStats::default();
        t.raise(BusEvents::ERROR_WARNING, &mut s);
        assert_eq!(t.condition(), BusCondition::ErrorWarning);
        t.raise(BusEvents::ERROR_PASSIVE, &mut s);
        assert_eq!(t.condition(), BusCondition::ErrorPassive);
        t.raise(BusEvents::BUS_OFF, &mut s);
        assert_eq!(t.condition(), BusCondition::BusOff);
        assert!(!t.condition().can_communicate());
        // Passive after bus-off does not hide the bus-off.
        t.raise(BusEvents::ERROR_PASSIVE, &mut s);
        assert_eq!(t.condition(), BusCondition::BusOff);
        t.raise(BusEvents::RESTARTED, &mut s);
        assert_eq!(t.condition(), BusCondition::ErrorActive);
        assert_eq!(
            t.take(),
            BusEvents::ERROR_WARNING
                | BusEvents::ERROR_PASSIVE
                | BusEvents::BUS_OFF
                | BusEvents::RESTARTED
        );
        assert_eq!(t.take(), BusEvents::NONE);
        assert_eq!(
            (
                s.error_warning_events,
                s.error_passive_events,
                s.bus_off_events,
                s.controller_restarts
            ),
            (1, 2, 1, 1)
        );
        t.raise(BusEvents::INTERFACE_DOWN, &mut s);
        assert_eq!(t.condition(), BusCondition::InterfaceDown);
        t.traffic_ok();
        assert_eq!(t.condition(), BusCondition::ErrorActive);
    }

    #[test]
    fn event_sets_print_their_names() {
        assert_eq!(BusEvents::NONE.to_string(), "none");
        assert_eq!(
            (BusEvents::BUS_OFF | BusEvents::TX_OVERRUN).to_string(),
            "bus-off,tx-overrun"
        );
        assert!(!BusEvents::NONE.contains(BusEvents::NONE));
        assert_eq!(BusEvents::from_bits_truncate(0xFFFF).names().count(), 9);
    }
}
