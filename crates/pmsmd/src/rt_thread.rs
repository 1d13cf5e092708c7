//! The real-time loop (`pmsm-rt`) on its own thread: built from the
//! configuration, started, commanded, and ended. The daemon talks to it
//! only through its bounded channels (commands in; telemetry and acks out)
//! and its lock-free status snapshot; nothing here runs on the loop's
//! thread. A plain thread hands each ack to the request waiting for it.

use crate::config::{Config, DriveMode, Pace};
use crate::drive::counting::CountingBus;
use crate::error::DaemonError;
use pmsm_api::{ErrorCode, RequestError};
use pmsm_bus::CanBus;
use pmsm_control::{AnySpeedController, ControllerKind, DriveConfig, DriveController, TorqueLimit};
use pmsm_rt::{
    Ack, AckReceiver, CommandError, CommandId, FlightReader, LoopStats, Outcome, RecvTimeoutError,
    Request, RtCommander, RtConfig, RtHandle, RtLoop, StatusReader, TelemetryReceiver,
};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

/// Samples the loop may queue for the telemetry thread (0.4 s at 20 kHz).
const TELEMETRY_CAPACITY: usize = 8192;
/// How long a command may take to reach the loop before it is reported
/// unavailable (wall clock: the loop takes commands every period).
const APPLY_TIMEOUT: Duration = Duration::from_secs(2);
/// Ids the daemon gives commands that came without one: the top bit set,
/// so they never collide with a client's (which are below 2^63).
const INTERNAL_ID: u64 = 1 << 63;

/// Ids waiting for their ack.
type Pending = Arc<Mutex<HashMap<CommandId, oneshot::Sender<Ack>>>>;

/// The running loop, as the daemon sees it.
pub struct LoopLink {
    handle: Mutex<Option<RtHandle>>,
    commander: RtCommander,
    status: StatusReader,
    flight: FlightReader,
    telemetry: TelemetryReceiver,
    pending: Pending,
    next_internal: AtomicU64,
    acks_stop: Arc<AtomicBool>,
    acks_thread: Mutex<Option<JoinHandle<()>>>,
    drive_heartbeat_timeout_periods: u64,
}

/// The speed controller `kind` with the configured gains and torque limit.
pub fn speed_controller(
    config: &Config,
    kind: ControllerKind,
) -> Result<AnySpeedController, DaemonError> {
    let drive = DriveConfig::for_actuation_delay(config.actuation_delay());
    config
        .gains
        .speed_gains()
        .build(
            kind,
            &drive.motor,
            drive.sample_period_s,
            TorqueLimit {
                max_nm: config.limits.max_torque_nm,
            },
        )
        .map_err(|e| {
            DaemonError::Config(format!(
                "config key gains.{}: {e}",
                crate::config::gains_key(kind)
            ))
        })
}

/// The drive controller the configuration asks for.
pub fn drive_controller(config: &Config) -> Result<DriveController, DaemonError> {
    let speed = speed_controller(config, config.controller.name)?;
    DriveController::new(
        DriveConfig::for_actuation_delay(config.actuation_delay()),
        speed,
    )
    .map_err(|e| DaemonError::Config(format!("drive controller: {e}")))
}

/// The loop's configuration for this daemon.
pub fn rt_config(config: &Config) -> Result<RtConfig, DaemonError> {
    let node = pmsm_protocol::NodeId::new(config.drive.node).map_err(|_| {
        DaemonError::Config(format!(
            "config key drive.node: {} is not 1..=15",
            config.drive.node
        ))
    })?;
    let base = match config.drive.mode {
        DriveMode::Sim => RtConfig {
            pace: match config.drive.pace {
                Pace::Factor(x) => Some(x),
                Pace::Max => None,
            },
            // Behind injected faults the drive is on its own thread, and a
            // lost Feedback costs the wait (lockstep's 1 s would stall the
            // pace on every loss).
            feedback_timeout: match config.drive.inject {
                Some(_) => crate::drive::sim::INJECTED_FEEDBACK_TIMEOUT,
                None => RtConfig::lockstep().feedback_timeout,
            },
            ..RtConfig::lockstep()
        },
        DriveMode::Can => RtConfig::default(),
    };
    let r = &config.realtime;
    let l = &config.limits;
    let rt = RtConfig {
        priority: r.priority,
        cpu: r.cpu,
        lock_memory: r.lock_memory,
        require_realtime: r.require,
        node,
        max_speed_rpm: l.max_speed_rpm,
        max_acceleration_rpm_s: Some(l.accel_rpm_s),
        quick_stop_decel_rpm_s: l.quick_stop_decel_rpm_s,
        nominal_dc_bus_v: crate::drive::sim::plant().dc_bus_v,
        telemetry_capacity: TELEMETRY_CAPACITY,
        telemetry_hold: config.telemetry_hold(),
        telemetry_decimation: 1,
        flight_recorder_periods: config.flight_recorder.ring_periods(),
        // The daemon never ends on a bus fault: a closed bus is
        // Fault(bus-closed) with the loop up (lockstep() would end it).
        end_on_bus_closed: false,
        ..base
    };
    rt.validate()
        .map_err(|e| DaemonError::Config(format!("real-time loop: {e}")))?;
    Ok(rt)
}

impl LoopLink {
    /// Starts the loop on `bus` and waits until the drive answered (the
    /// first period ran) or the loop gave up.
    pub fn start<B: CanBus + 'static>(
        config: &Config,
        bus: CountingBus<B>,
    ) -> Result<LoopLink, DaemonError> {
        let rt = rt_config(config)?;
        let lp = RtLoop::new(rt, bus, drive_controller(config)?)?;
        let handle = lp.start()?;
        let limit = rt.startup_timeout + Duration::from_secs(1);
        let deadline = Instant::now() + limit;
        while handle.periods_done() == 0 {
            if handle.is_finished() {
                return Err(match handle.join() {
                    Err(e) => DaemonError::Loop(e),
                    Ok(stats) => DaemonError::Drive(format!(
                        "the loop ended before its first period ({:?})",
                        stats.stop_reason
                    )),
                });
            }
            if Instant::now() >= deadline {
                let _ = handle.commander().stop();
                return Err(DaemonError::Drive(format!(
                    "the loop did not start within {} ms",
                    limit.as_millis()
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let pending: Pending = Arc::default();
        let acks_stop = Arc::new(AtomicBool::new(false));
        let acks_thread = {
            let (acks, pending, stop) = (
                handle.acks().clone(),
                Arc::clone(&pending),
                Arc::clone(&acks_stop),
            );
            let cpu = config.realtime.cpu;
            std::thread::Builder::new()
                .name("pmsmd-acks".into())
                .spawn(move || {
                    crate::affinity::exclude_cpu(cpu);
                    deliver_acks(&acks, &pending, &stop);
                })
                .map_err(|source| DaemonError::Runtime {
                    what: "ack thread",
                    source,
                })?
        };
        Ok(LoopLink {
            commander: handle.commander().clone(),
            status: handle.status_reader().clone(),
            flight: handle.flight_recorder().clone(),
            telemetry: handle.telemetry().clone(),
            handle: Mutex::new(Some(handle)),
            pending,
            next_internal: AtomicU64::new(1),
            acks_stop,
            acks_thread: Mutex::new(Some(acks_thread)),
            drive_heartbeat_timeout_periods: rt.drive_heartbeat_timeout_periods(),
        })
    }

    /// The loop's status snapshot (lock-free).
    pub fn status(&self) -> &StatusReader {
        &self.status
    }

    /// The loop's flight recorder (lock-free).
    pub fn flight(&self) -> &FlightReader {
        &self.flight
    }

    /// The loop's telemetry channel (every period).
    pub fn telemetry(&self) -> TelemetryReceiver {
        self.telemetry.clone()
    }

    /// The loop's drive heartbeat timeout, in periods.
    pub fn drive_heartbeat_timeout_periods(&self) -> u64 {
        self.drive_heartbeat_timeout_periods
    }

    /// Periods run: the loop's heartbeat.
    pub fn periods(&self) -> u64 {
        self.status.periods_done()
    }

    /// Whether the loop thread still runs.
    pub fn is_running(&self) -> bool {
        let h = self.handle.lock().unwrap_or_else(|p| p.into_inner());
        h.as_ref().is_some_and(|h| !h.is_finished())
    }

    /// Sends `request` and waits for the loop's ack: `Ok(period)` when it
    /// applied it, a refusal with the loop's reason otherwise.
    pub async fn send(
        &self,
        client_id: Option<u64>,
        request: Request,
    ) -> Result<u64, RequestError> {
        let id = match client_id {
            Some(id) if id != 0 && id < INTERNAL_ID => id,
            _ => INTERNAL_ID | self.next_internal.fetch_add(1, Ordering::Relaxed),
        };
        let (tx, rx) = oneshot::channel();
        lock(&self.pending).insert(id, tx);
        if let Err(e) = self.commander.send(id, request) {
            lock(&self.pending).remove(&id);
            return Err(command_error(e));
        }
        let ack = tokio::time::timeout(APPLY_TIMEOUT, rx).await;
        lock(&self.pending).remove(&id);
        match ack {
            Ok(Ok(Ack {
                outcome: Outcome::Applied,
                period,
                ..
            })) => Ok(period),
            Ok(Ok(Ack {
                outcome: Outcome::Refused(r),
                ..
            })) => Err(RequestError::new(ErrorCode::Refused, r.to_string())),
            Ok(Err(_)) => Err(RequestError::new(
                ErrorCode::LoopUnavailable,
                "the real-time loop has ended",
            )),
            Err(_) => Err(RequestError::new(
                ErrorCode::LoopUnavailable,
                format!(
                    "the real-time loop did not take the command within {} ms",
                    APPLY_TIMEOUT.as_millis()
                ),
            )),
        }
    }

    /// Tells the loop to stop and waits for it (once; later calls: None).
    pub fn stop_and_join(&self) -> Option<Result<LoopStats, DaemonError>> {
        let handle = self
            .handle
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()?;
        let _ = handle.commander().stop();
        let stats = handle.join().map_err(DaemonError::Loop);
        self.acks_stop.store(true, Ordering::Relaxed);
        if let Some(t) = lock(&self.acks_thread).take() {
            let _ = t.join();
        }
        Some(stats)
    }
}

/// The client's view of a command id: ids the daemon made up are none.
pub fn client_id(id: CommandId) -> Option<u64> {
    (id != 0 && id < INTERNAL_ID).then_some(id)
}

fn deliver_acks(acks: &AckReceiver, pending: &Pending, stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        match acks.recv_timeout(Duration::from_millis(50)) {
            Ok(ack) => {
                if let Some(tx) = lock(pending).remove(&ack.id) {
                    let _ = tx.send(ack);
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The reply's view of a command the loop's API refused.
pub fn command_error(e: CommandError) -> RequestError {
    let code = match e {
        CommandError::QueueFull | CommandError::LoopEnded => ErrorCode::LoopUnavailable,
        _ => ErrorCode::OutOfRange,
    };
    RequestError::new(code, e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_stays_up_on_a_closed_bus_in_either_mode() {
        for mode in [DriveMode::Sim, DriveMode::Can] {
            let mut config = Config::default();
            config.drive.mode = mode;
            let rt = rt_config(&config).expect("the default config runs");
            assert!(!rt.end_on_bus_closed, "{mode:?}");
        }
    }
}
