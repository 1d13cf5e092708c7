//! What every connection shares: the configuration, the loop, the
//! telemetry fan-out, the drive's description, and what the daemon
//! tracks itself (the set-points and command id last applied, known at
//! once from the loop's acks).

use crate::config::Config;
use crate::drive::counting::BusCounters;
use crate::flight::FlightService;
use crate::rt_thread::LoopLink;
use crate::state::DriveState;
use crate::telemetry::Fanout;
use pmsm_api::{ErrorCode, RequestError};
use pmsm_control::ControllerKind;
use pmsm_rt::Request;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{watch, Notify};

/// The drive as status describes it.
pub struct BusInfo {
    /// Interface name, `in-process` for `--sim`.
    pub interface: String,
    /// Worst-case bus load, percent.
    pub load_percent: Option<f64>,
    /// Live counters of the loop's endpoint.
    pub counters: Arc<BusCounters>,
}

/// Set-points as last applied.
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
    /// Its flight recorder and the dumps.
    pub flight: FlightService,
    /// The bus.
    pub bus: BusInfo,
    /// The speed controller running.
    pub controller: Mutex<ControllerKind>,
    /// Set-points as last applied.
    pub setpoints: Mutex<Setpoints>,
    /// Id of the last command applied, and whether it had one.
    last_command_id: AtomicU64,
    has_command_id: AtomicBool,
    /// When the daemon started.
    pub started: Instant,
    /// Set to true when the daemon shuts down.
    pub shutdown: watch::Sender<bool>,
    /// Recordings in progress.
    pub recordings: AtomicUsize,
    /// Woken when a recording ends.
    pub recording_done: Notify,
    /// Commands to the loop, one at a time (a quick stop holds it).
    pub command_lock: tokio::sync::Mutex<()>,
}

impl Shared {
    /// Assembles the shared state.
    pub fn new(config: Config, link: LoopLink, fanout: Fanout, bus: BusInfo) -> Shared {
        let controller = config.controller.name;
        let flight = FlightService::new(link.flight().clone(), config.flight_recorder.clone());
        Shared {
            config,
            link,
            fanout,
            flight,
            bus,
            controller: Mutex::new(controller),
            setpoints: Mutex::new(Setpoints::default()),
            last_command_id: AtomicU64::new(0),
            has_command_id: AtomicBool::new(false),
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

    /// The id of the last command the loop applied, if it had one.
    pub fn last_command_id(&self) -> Option<u64> {
        self.has_command_id
            .load(Ordering::Acquire)
            .then(|| self.last_command_id.load(Ordering::Relaxed))
    }

    /// The drive state and the period it is of: from the newer of the
    /// latest telemetry sample (every period, but it may lag on a loaded
    /// host) and the loop's status snapshot (every 10 ms of loop time).
    pub fn drive_state_at(&self) -> (DriveState, u64) {
        let snapshot = self.link.status().status();
        match self.fanout.view().latest {
            Some(s) if s.period >= snapshot.period => (s.state, s.period),
            _ => (snapshot.state, snapshot.period),
        }
    }

    /// Sends a request to the loop and waits until it applied it (its
    /// ack); returns the period it took it in.
    pub async fn loop_command(
        &self,
        id: Option<u64>,
        request: Request,
    ) -> Result<u64, RequestError> {
        if self.is_shutting_down() {
            return Err(RequestError::new(
                ErrorCode::ShuttingDown,
                "the daemon is shutting down",
            ));
        }
        self.loop_command_unchecked(id, request).await
    }

    /// [`Shared::loop_command`], also while shutting down (the shutdown's
    /// own quick stop).
    pub async fn loop_command_unchecked(
        &self,
        id: Option<u64>,
        request: Request,
    ) -> Result<u64, RequestError> {
        let period = self.link.send(id, request).await?;
        self.last_command_id
            .store(id.unwrap_or(0), Ordering::Relaxed);
        self.has_command_id.store(id.is_some(), Ordering::Release);
        self.wait_visible(period).await;
        Ok(period)
    }

    /// Waits (at most 5 s) until the telemetry or the status snapshot
    /// shows period `period`, so that a status asked after a reply
    /// reflects the command.
    async fn wait_visible(&self, period: u64) {
        let until = Instant::now() + Duration::from_secs(5);
        while self.drive_state_at().1 < period && Instant::now() < until && self.link.is_running() {
            // A period is 50 us and tokio's timer steps by 1 ms: sleep
            // briefly off the runtime instead.
            let _ =
                tokio::task::spawn_blocking(|| std::thread::sleep(Duration::from_micros(20))).await;
        }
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

/// Locks a std mutex, poisoned or not (the data are plain values).
pub fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
