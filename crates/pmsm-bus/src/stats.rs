//! Counters every backend keeps.

use std::ops::AddAssign;

/// What an endpoint has carried and lost since it was opened.
///
/// Bits are the exact on-wire bit times (with stuffing) a real classical
/// CAN bus would spend on the frames: see [`crate::frame_bits`]. A bus
/// without a wire may leave them at 0 and say so (the emulated drive
/// served inline, `pmsm_emu::InlineBus`, does: it counts frames only).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames sent.
    pub frames_sent: u64,
    /// Bit times of the frames sent.
    pub bits_sent: u64,
    /// Frames received.
    pub frames_received: u64,
    /// Bit times of the frames received.
    pub bits_received: u64,
    /// Frames for this endpoint lost because its receive queue was full
    /// (SocketCAN: the socket's drop counter, from `SO_RXQ_OVFL`).
    pub rx_queue_full_drops: u64,
    /// Sends refused because the transmit queue was full.
    pub tx_queue_full: u64,
    /// Incoming frames that are not classical 11-bit data frames (extended,
    /// remote or error frames): skipped.
    pub rx_skipped_frames: u64,
    /// Frames a fault hook dropped.
    pub fault_drops: u64,
    /// Frames a fault hook changed (then delivered).
    pub fault_corruptions: u64,
    /// Frames a fault hook delayed.
    pub fault_delays: u64,
    /// Frames a fault hook delayed (or held back for a reorder) that were
    /// then lost: the delay line was full, or the bus refused them when
    /// they fell due.
    pub fault_delayed_lost: u64,
    /// Frames a fault hook sent twice (the second copies sent).
    pub fault_duplicates: u64,
    /// Frames a fault hook held back to send after the next one.
    pub fault_reorders: u64,
    /// Frames whose length (DLC) a fault hook changed (then delivered).
    pub fault_length_changes: u64,
    /// Frames with foreign ids a fault hook put on the bus (a flood).
    pub fault_flood_frames: u64,
    /// Operating-system errors on send or receive (the classified ones
    /// below included).
    pub io_errors: u64,
    /// Sends refused with ENOBUFS (the interface's transmit queue full).
    pub tx_overruns: u64,
    /// Sends or receives that found the interface down or gone.
    pub interface_down_errors: u64,
    /// CAN error frames received (bus-off, controller, restart classes).
    pub error_frames: u64,
    /// Bus-off reports.
    pub bus_off_events: u64,
    /// Error-passive reports.
    pub error_passive_events: u64,
    /// Error-warning reports.
    pub error_warning_events: u64,
    /// Controller restarts after bus-off.
    pub controller_restarts: u64,
    /// Reports of the CAN controller's own buffers overflowing.
    pub controller_overflows: u64,
}

impl AddAssign for BusStats {
    fn add_assign(&mut self, o: BusStats) {
        self.frames_sent += o.frames_sent;
        self.bits_sent += o.bits_sent;
        self.frames_received += o.frames_received;
        self.bits_received += o.bits_received;
        self.rx_queue_full_drops += o.rx_queue_full_drops;
        self.tx_queue_full += o.tx_queue_full;
        self.rx_skipped_frames += o.rx_skipped_frames;
        self.fault_drops += o.fault_drops;
        self.fault_corruptions += o.fault_corruptions;
        self.fault_delays += o.fault_delays;
        self.fault_delayed_lost += o.fault_delayed_lost;
        self.fault_duplicates += o.fault_duplicates;
        self.fault_reorders += o.fault_reorders;
        self.fault_length_changes += o.fault_length_changes;
        self.fault_flood_frames += o.fault_flood_frames;
        self.io_errors += o.io_errors;
        self.tx_overruns += o.tx_overruns;
        self.interface_down_errors += o.interface_down_errors;
        self.error_frames += o.error_frames;
        self.bus_off_events += o.bus_off_events;
        self.error_passive_events += o.error_passive_events;
        self.error_warning_events += o.error_warning_events;
        self.controller_restarts += o.controller_restarts;
        self.controller_overflows += o.controller_overflows;
    }
}
