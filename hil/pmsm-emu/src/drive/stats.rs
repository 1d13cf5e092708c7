//! Counters of an emulator since it was built.

/// Counters of an emulator since it was built.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmuStats {
    /// Commands to this node that decoded.
    pub commands: u64,
    /// Frames to this node that failed to decode (counted, ignored).
    pub bad_frames: u64,
    /// Frames not addressed to this node, or of functions a drive ignores.
    pub ignored_frames: u64,
    /// Commands that arrived out of sequence.
    pub sequence_gaps: u64,
    /// Commands that repeated the sequence of the last one acted on (a
    /// duplicate or a replay): rejected, nothing acted on.
    pub repeated_commands: u64,
    /// Commands whose sequence lay behind the last one acted on (stale or
    /// replayed): rejected, nothing acted on.
    pub stale_sequence_commands: u64,
    /// Commands that came before the controller's boot-up heartbeat opened
    /// a run (or after its "stopped" closed it): ignored.
    pub commands_outside_run: u64,
    /// Times the watchdog put the gates off.
    pub watchdog_trips: u64,
    /// LoadCommands received.
    pub load_commands: u64,
    /// LoadCommands the stand refused (beyond its rating).
    pub load_commands_refused: u64,
    /// Runs begun (controller heartbeat "boot-up").
    pub runs_started: u64,
    /// Runs ended, each with its trace.
    pub runs_finished: u64,
    /// Controller heartbeats "stopped" whose run id was not the run's
    /// (another run's, stale or forged): ignored, the run went on.
    pub foreign_stops: u64,
    /// Controller heartbeats "stopped" for the run that had just ended
    /// (its acknowledgement not heard): acknowledged again.
    pub repeated_stops: u64,
    /// Boot-up heartbeats of the open run's own id: answered again,
    /// nothing reset.
    pub repeated_boot_ups: u64,
    /// Frames put on the bus.
    pub frames_sent: u64,
    /// Sends the bus refused (queue full).
    pub send_failures: u64,
    /// Free-running advances longer than the plant takes in one call
    /// (a stall of over 1 s): the gap was cut to 1 s.
    pub resyncs: u64,
    /// Free-running: Commands found queued behind a newer one and skipped
    /// (the drive acts on the newest SYNC, like a CAN mailbox that a new
    /// frame overwrites; an old one would apply a stale vector late).
    pub stale_commands: u64,
    /// Trace rows not recorded (trace full).
    pub trace_dropped: u64,
    /// Free-running: periods where no new Command came within
    /// `EmuConfig::vector_lifetime_periods`, so the drive fell back to V0.
    pub vector_expiries: u64,
    /// Free-running: of those, the ones where no Command came within the
    /// further `EmuConfig::zero_vector_grace_periods` either, so the drive
    /// put its gates off.
    pub gates_off_expiries: u64,
    /// Advances the plant refused (its clock at its end, an out-of-range
    /// step): the model did not move, and the frame's handling failed.
    pub plant_errors: u64,
    /// Trips of the drive's protection (over-current, DC bus, over-speed).
    pub protection_trips: u64,
    /// Commands with the fault-reset bit that found a fault latched.
    pub fault_resets: u64,
    /// Receives that said the interface is down or gone (ENETDOWN, ENXIO,
    /// ENODEV): the drive waits for it to come back, as a drive does when
    /// its cable is pulled, and its watchdog puts the gates off meanwhile.
    pub interface_down_events: u64,
}
