//! Configuration of the emulated drive.

use crate::drive::{FaultInjection, ProtectionConfig};
use crate::error::EmuError;
use pmsm_plant::PlantConfig;
use pmsm_protocol::NodeId;
use std::path::PathBuf;

/// Default watchdog: 200 periods = 10 ms at 20 kHz. A real drive would use
/// 2 to 4 periods (100 to 200 us); the emulator runs on shared machines and
/// under qemu TCG, where a sleeping 20 kHz loop wakes up to ~7 ms late now
/// and then (see docs/protocol.md), and a watchdog that trips on every such
/// hiccup would say nothing about the loop.
pub const DEFAULT_WATCHDOG_PERIODS: u32 = 200;

/// Most rows of true-state trace a run may reserve: 20 million rows
/// (1000 s at 20 kHz, about 1 GB). Beyond it the buffer would not fit in
/// the memory of the machines the emulator runs on, and an overcommitting
/// kernel would grant it only to kill the process once it fills.
pub const MAX_TRACE_CAPACITY: usize = 20_000_000;

/// How the model advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EmuMode {
    /// Like hardware: on each Command the model advances by the wall-clock
    /// time since the previous one; the watchdog runs on the wall clock.
    FreeRunning,
    /// Exactly one period per Command, whatever the wall clock says; the
    /// watchdog counts Command frames that fail to decode.
    #[default]
    Lockstep,
}

/// Everything an [`crate::Emulator`] is built from.
#[derive(Debug, Clone, PartialEq)]
pub struct EmuConfig {
    /// The drive's node id, 1..=15.
    pub node: NodeId,
    /// Free-running or lockstep.
    pub mode: EmuMode,
    /// Motor, DC bus, sensors, integration; `plant.dc_bus_v` is the bus the
    /// drive reports.
    pub plant: PlantConfig,
    /// Periods without a valid Command before the drive trips (its command
    /// timeout): the configured safe reaction and the watchdog fault,
    /// latched until a Command with the fault-reset bit.
    pub watchdog_periods: u32,
    /// Rows of true-state trace reserved per run (0: no trace; at most
    /// [`MAX_TRACE_CAPACITY`]). Recording
    /// stops, counted, when a run outgrows it: the per-period path never
    /// allocates.
    pub trace_capacity: usize,
    /// Every finished run's true-state trace in one CSV: started (header
    /// only) by [`crate::Emulator::new`], each run appended at its end
    /// (and at exit), fsync'd, before its end is acknowledged.
    pub trace_path: Option<PathBuf>,
    /// Each finished run's true-state trace in a file of its own,
    /// `run-<id>.csv` in this directory, headed by its run id, complete on
    /// disk before the run's end is acknowledged
    /// ([`crate::trace::write_run_file`]). [`crate::Emulator::new`]
    /// checks that a file can be created there.
    pub trace_dir: Option<PathBuf>,
    /// DriveStatus every this many periods (20 ms).
    pub status_every_periods: u32,
    /// LoadFeedback every this many periods (1 ms).
    pub load_feedback_every_periods: u32,
    /// Heartbeat every this many periods (100 ms).
    pub heartbeat_every_periods: u32,
    /// Run the serving thread SCHED_FIFO at this priority (a drive answers
    /// within microseconds; a normal thread waits for the scheduler).
    /// Refused: said once on stderr, and it runs on.
    pub rt_priority: Option<u8>,
    /// Pin the serving thread to this CPU.
    pub cpu: Option<usize>,
    /// Free-running: poll the socket without blocking, in a spin, instead
    /// of sleeping in poll(2) until a frame arrives. A hardware drive
    /// reacts at once; a thread blocked in poll is woken by the scheduler,
    /// which under qemu TCG takes tens of microseconds. Costs a whole core.
    pub busy_poll: bool,
    /// Free-running: periods a Command's vector acts without a newer
    /// Command before the drive falls back to V0 (default
    /// `VECTOR_LIFETIME_PERIODS`, one period plus a quarter).
    pub vector_lifetime_periods: f64,
    /// Free-running: periods the drive applies V0 after a vector expired,
    /// before it puts its gates off (default `ZERO_VECTOR_GRACE_PERIODS`:
    /// none, straight to gates off).
    pub zero_vector_grace_periods: f64,
    /// The drive's trip levels and its command-timeout reaction.
    pub protection: ProtectionConfig,
    /// Faults injected into every run (tests, `--inject-*`).
    pub inject: FaultInjection,
}

impl Default for EmuConfig {
    fn default() -> Self {
        EmuConfig {
            node: match NodeId::new(1) {
                Ok(n) => n,
                Err(_) => NodeId::CONTROLLER,
            },
            mode: EmuMode::default(),
            plant: PlantConfig::default(),
            watchdog_periods: DEFAULT_WATCHDOG_PERIODS,
            trace_capacity: 0,
            trace_path: None,
            trace_dir: None,
            status_every_periods: 400,
            load_feedback_every_periods: 20,
            heartbeat_every_periods: 2000,
            rt_priority: None,
            cpu: None,
            busy_poll: false,
            vector_lifetime_periods: crate::drive::VECTOR_LIFETIME_PERIODS,
            zero_vector_grace_periods: crate::drive::ZERO_VECTOR_GRACE_PERIODS,
            protection: ProtectionConfig::default(),
            inject: FaultInjection::default(),
        }
    }
}

impl EmuConfig {
    /// Checks every value against its range; the first one out of range
    /// is the error.
    pub fn validate(&self) -> Result<(), EmuError> {
        if self.node == NodeId::CONTROLLER {
            return Err(EmuError::Config("the drive node must be 1..=15"));
        }
        if self.watchdog_periods == 0 {
            return Err(EmuError::Config("watchdog_periods must be at least 1"));
        }
        if self.status_every_periods == 0
            || self.load_feedback_every_periods == 0
            || self.heartbeat_every_periods == 0
        {
            return Err(EmuError::Config("slow-frame intervals must be at least 1"));
        }
        if !(self.vector_lifetime_periods >= 1.0 && self.vector_lifetime_periods.is_finite()) {
            return Err(EmuError::Config(
                "vector_lifetime_periods must be at least 1 (a vector acts for its period)",
            ));
        }
        if !(self.zero_vector_grace_periods >= 0.0 && self.zero_vector_grace_periods.is_finite()) {
            return Err(EmuError::Config(
                "zero_vector_grace_periods must be finite and not negative",
            ));
        }
        if self.trace_capacity > MAX_TRACE_CAPACITY {
            return Err(EmuError::Config(
                "trace_capacity must be at most 20 000 000 rows (MAX_TRACE_CAPACITY)",
            ));
        }
        if self.rt_priority.is_some_and(|p| !(1..=99).contains(&p)) {
            return Err(EmuError::Config("rt_priority must be 1..=99"));
        }
        if self.cpu.is_some_and(|c| c >= libc::CPU_SETSIZE as usize) {
            return Err(EmuError::Config("cpu index beyond CPU_SETSIZE"));
        }
        self.protection.validate().map_err(EmuError::Config)?;
        self.inject.validate().map_err(EmuError::Config)?;
        self.plant.validate().map_err(EmuError::Plant)
    }
}
