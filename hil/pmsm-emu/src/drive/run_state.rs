//! The state of the present run, from the controller's boot-up heartbeat
//! to its "stopped": what a new run starts afresh (the node's lifetime
//! counters, such as watchdog trips and the heartbeat counter, live on).

use pmsm_protocol::{FaultFlags, FreshnessFilter, LoadCommand};

/// What a drive keeps per run.
#[derive(Debug, Clone)]
pub(crate) struct RunState {
    /// Commands handled in this run.
    pub(crate) commands: u64,
    /// Following Commands (enable = 1 and no fault latched).
    pub(crate) enabled: bool,
    /// Fault bits DriveStatus reports.
    pub(crate) faults: FaultFlags,
    /// The controller's boot-up heartbeat opened this run: only then are
    /// Commands acted on.
    pub(crate) booted: bool,
    /// Sequence of the Commands: only fresh ones (ahead of the last one
    /// acted on) are acted on.
    pub(crate) command_sequence: FreshnessFilter,
    /// Lockstep: Command frames in a row that failed to decode.
    pub(crate) consecutive_invalid: u32,
    /// The LoadCommand received since the last Command, acting from the
    /// next Command's boundary.
    pub(crate) pending_load: Option<LoadCommand>,
    /// The stand refused the last LoadCommand.
    pub(crate) load_refused: bool,
    /// Free-running: CLOCK time (ns) the plant is at.
    pub(crate) plant_at_ns: Option<u64>,
    /// Free-running: CLOCK time (ns) of the last valid Command.
    pub(crate) last_valid_ns: Option<u64>,
    /// Free-running: CLOCK time (ns) of the run's tick 0 (slow frames).
    pub(crate) epoch_ns: Option<u64>,
}

impl RunState {
    /// Before a run's first Command: disabled, no faults.
    pub(crate) fn new() -> RunState {
        RunState {
            commands: 0,
            enabled: false,
            faults: FaultFlags::NONE,
            booted: false,
            command_sequence: FreshnessFilter::new(),
            consecutive_invalid: 0,
            pending_load: None,
            load_refused: false,
            plant_at_ns: None,
            last_valid_ns: None,
            epoch_ns: None,
        }
    }
}
