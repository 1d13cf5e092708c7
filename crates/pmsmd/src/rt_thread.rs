//! The real-time loop (`pmsm-rt`) on its own thread: built from the
//! configuration, started, and ended. The daemon talks to it only through
//! its bounded channels (`RtCommander`, the telemetry receiver) and its
//! atomics (the period counter); nothing here runs on the loop's thread.

use crate::config::{Config, DriveMode};
use crate::drive::counting::CountingBus;
use crate::error::DaemonError;
use pmsm_bus::CanBus;
use pmsm_control::{ControllerKind, DriveConfig, DriveController, TorqueLimit};
use pmsm_rt::{LoopState, LoopStats, RtCommander, RtConfig, RtHandle, RtLoop, Telemetry};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Samples the loop may queue for the telemetry thread (0.4 s at 20 kHz).
const TELEMETRY_CAPACITY: usize = 8192;

/// The running loop, as the daemon sees it.
pub struct LoopLink {
    handle: Mutex<Option<RtHandle>>,
    commander: RtCommander,
    telemetry: crossbeam_channel::Receiver<Telemetry>,
}

/// The drive controller the configuration asks for, with `kind` as its
/// speed controller.
pub fn drive_controller(
    config: &Config,
    kind: ControllerKind,
) -> Result<DriveController, DaemonError> {
    let drive = DriveConfig::default();
    let speed = config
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
        })?;
    DriveController::new(drive, speed)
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
        DriveMode::Sim => RtConfig::lockstep(),
        DriveMode::Can => RtConfig::default(),
    };
    let r = &config.realtime;
    Ok(RtConfig {
        priority: r.priority,
        cpu: r.cpu,
        lock_memory: r.lock_memory,
        require_realtime: r.require,
        node,
        max_speed_rpm: config.limits.max_speed_rpm,
        nominal_dc_bus_v: crate::drive::sim::plant().dc_bus_v,
        telemetry_capacity: TELEMETRY_CAPACITY,
        telemetry_decimation: 1,
        ..base
    })
}

impl LoopLink {
    /// Starts the loop on `bus` and waits until the drive answered (the
    /// first period ran) or the loop gave up.
    pub fn start<B: CanBus + 'static>(
        config: &Config,
        bus: CountingBus<B>,
    ) -> Result<LoopLink, DaemonError> {
        let rt = rt_config(config)?;
        let controller = drive_controller(config, config.controller.name)?;
        let lp = RtLoop::new(rt, bus, controller)?;
        let handle = lp.start()?;
        let deadline = Instant::now() + rt.startup_timeout + Duration::from_secs(1);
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
                    (rt.startup_timeout + Duration::from_secs(1)).as_millis()
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(LoopLink {
            commander: handle.commander().clone(),
            telemetry: handle.telemetry().clone(),
            handle: Mutex::new(Some(handle)),
        })
    }

    fn with_handle<T>(&self, f: impl FnOnce(&RtHandle) -> T) -> Option<T> {
        let h = self.handle.lock().unwrap_or_else(|p| p.into_inner());
        h.as_ref().map(f)
    }

    /// The checked way into the loop.
    pub fn commander(&self) -> &RtCommander {
        &self.commander
    }

    /// The loop's telemetry channel (every period).
    pub fn telemetry(&self) -> crossbeam_channel::Receiver<Telemetry> {
        self.telemetry.clone()
    }

    /// Periods run: the loop's heartbeat.
    pub fn periods(&self) -> u64 {
        self.with_handle(|h| h.periods_done()).unwrap_or(0)
    }

    /// The loop's state now.
    pub fn state(&self) -> Option<LoopState> {
        self.with_handle(|h| h.state())
    }

    /// Whether the loop thread still runs.
    pub fn is_running(&self) -> bool {
        self.with_handle(|h| !h.is_finished()).unwrap_or(false)
    }

    /// Tells the loop to stop and waits for it (once; later calls: None).
    pub fn stop_and_join(&self) -> Option<Result<LoopStats, DaemonError>> {
        let handle = self
            .handle
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()?;
        let _ = handle.commander().stop();
        Some(handle.join().map_err(DaemonError::Loop))
    }
}
