//! What every connection shares: the configuration, the loop, the
//! telemetry fan-out, the drive's description, and the daemon-side state
//! the status reports.

use crate::config::Config;
use crate::drive::counting::BusCounters;
use crate::drive::sim::PaceLag;
use crate::rt_thread::LoopLink;
use crate::state::DriveState;
use crate::telemetry::Fanout;
use pmsm_api::{ErrorCode, RequestError};
use pmsm_control::ControllerKind;
use pmsm_rt::{CommandError, RtCommander};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{watch, Notify};

/// How long a command may take to reach the loop before it is reported
/// unavailable.
const APPLY_TIMEOUT: Duration = Duration::from_secs(2);

/// The drive as status describes it.
pub struct BusInfo {
    /// Interface name, `in-process` for `--sim`.
    pub interface: String,
    /// Worst-case bus load, percent.
    pub load_percent: Option<f64>,
    /// Live counters of the loop's endpoint.
    pub counters: Arc<BusCounters>,
}

/// Set-points as last commanded.
#[derive(Debug, Clone, Copy, Default)]
pub struct Setpoints {
    /// Speed set-point, rpm.
    pub speed_rpm: f64,
    /// Load torque commanded, N m.
    pub load_nm: f64,
}

/// State shared by the server's tasks.
pub struct Shared {
    /// The effective configuration.
    pub config: Config,
    /// The loop.
    pub link: LoopLink,
    /// Its telemetry, fanned out.
    pub fanout: Fanout,
    /// The bus.
    pub bus: BusInfo,
    /// The paced simulation's lag (`--sim`).
    pub sim_lag: Option<Arc<PaceLag>>,
    /// The speed controller running.
    pub controller: Mutex<ControllerKind>,
    /// Set-points as last commanded.
    pub setpoints: Mutex<Setpoints>,
    /// A daemon-side state shown instead of the loop's (a quick stop in
    /// progress).
    pub state_override: Mutex<Option<DriveState>>,
    /// Id of the last command applied, and whether there was one.
    last_command_id: AtomicU64,
    has_command_id: AtomicBool,
    /// Faults seen latched since start.
    pub fault_count: AtomicU64,
    /// When the daemon started.
    pub started: Instant,
    /// Set to true when the daemon shuts down.
    pub shutdown: watch::Sender<bool>,
    /// Recordings in progress, and a wake-up when one ends.
    pub recordings: AtomicUsize,
    /// Woken when a recording ends.
    pub recording_done: Notify,
    /// Commands to the loop, one at a time (a quick stop holds it).
    pub command_lock: tokio::sync::Mutex<()>,
}

impl Shared {
    /// Assembles the shared state.
    pub fn new(
        config: Config,
        link: LoopLink,
        fanout: Fanout,
        bus: BusInfo,
        sim_lag: Option<Arc<PaceLag>>,
    ) -> Shared {
        let controller = config.controller.name;
        Shared {
            config,
            link,
            fanout,
            bus,
            sim_lag,
            controller: Mutex::new(controller),
            setpoints: Mutex::new(Setpoints::default()),
            state_override: Mutex::new(None),
            last_command_id: AtomicU64::new(0),
            has_command_id: AtomicBool::new(false),
            fault_count: AtomicU64::new(0),
            started: Instant::now(),
            shutdown: watch::channel(false).0,
            recordings: AtomicUsize::new(0),
            recording_done: Notify::new(),
            command_lock: tokio::sync::Mutex::new(()),
        }
    }

    /// Whether the daemon is shutting down.
    pub fn is_shutting_down(&self) -> bool {
        *self.shutdown.borrow()
    }

    /// The id of the last command the loop applied.
    pub fn last_command_id(&self) -> Option<u64> {
        self.has_command_id
            .load(Ordering::Acquire)
            .then(|| self.last_command_id.load(Ordering::Relaxed))
    }

    /// The drive state now.
    pub fn drive_state(&self) -> DriveState {
        if let Some(s) = *lock(&self.state_override) {
            return s;
        }
        match self.link.state() {
            Some(s) => DriveState::from_loop(s),
            None => DriveState::Disabled,
        }
    }

    /// Sends a command to the loop and waits until the loop has taken it
    /// (it drains its queue at the start of each period, so two more
    /// periods guarantee it). Returns the period by which it was applied.
    pub async fn loop_command(
        self: &Arc<Self>,
        id: Option<u64>,
        send: impl FnOnce(&RtCommander) -> Result<(), CommandError>,
    ) -> Result<u64, RequestError> {
        if self.is_shutting_down() {
            return Err(RequestError::new(
                ErrorCode::ShuttingDown,
                "the daemon is shutting down",
            ));
        }
        let p0 = self.link.periods();
        send(self.link.commander()).map_err(command_error)?;
        let applied = self.wait_for_period(p0 + 2, APPLY_TIMEOUT).await?;
        if let Some(id) = id {
            self.last_command_id.store(id, Ordering::Relaxed);
            self.has_command_id.store(true, Ordering::Release);
        }
        Ok(applied)
    }

    /// Waits until the loop has run `target` periods; fails after
    /// `timeout` or when the loop ends.
    pub async fn wait_for_period(
        self: &Arc<Self>,
        target: u64,
        timeout: Duration,
    ) -> Result<u64, RequestError> {
        let me = Arc::clone(self);
        // Polled on a blocking thread: tokio's timer has millisecond steps,
        // a period is 50 us.
        let r = tokio::task::spawn_blocking(move || {
            let until = Instant::now() + timeout;
            loop {
                let p = me.link.periods();
                if p >= target {
                    return Ok(p);
                }
                if !me.link.is_running() {
                    return Err(RequestError::new(
                        ErrorCode::LoopUnavailable,
                        "the real-time loop has ended",
                    ));
                }
                if Instant::now() >= until {
                    return Err(RequestError::new(
                        ErrorCode::LoopUnavailable,
                        format!(
                            "the real-time loop did not reach period {target} within {} ms",
                            timeout.as_millis()
                        ),
                    ));
                }
                std::thread::sleep(Duration::from_micros(20));
            }
        })
        .await;
        r.unwrap_or_else(|e| {
            Err(RequestError::new(
                ErrorCode::LoopUnavailable,
                format!("waiting for the loop failed: {e}"),
            ))
        })
    }
}

/// The reply's view of a refused loop command.
pub fn command_error(e: CommandError) -> RequestError {
    let code = match e {
        CommandError::QueueFull | CommandError::LoopEnded => ErrorCode::LoopUnavailable,
        _ => ErrorCode::OutOfRange,
    };
    RequestError::new(code, e.to_string())
}

/// Locks a std mutex, poisoned or not (the data are plain values).
pub fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
