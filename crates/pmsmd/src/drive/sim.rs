//! `--sim`: the embedded emulated drive (`pmsm_emu::Emulator`) on an
//! in-process bus, in lockstep: the drive advances exactly one period per
//! Command, so a session does not depend on the host's load. The pace is
//! kept on the drive's side: each Command is served at its slot on an
//! absolute wall-clock schedule (`t0 + n * period / pace`), so a late
//! Command is served at once and the schedule catches up; how far behind
//! it fell is reported as the lag.

use crate::config::{Config, Pace};
use crate::error::DaemonError;
use pmsm_bus::{
    BusError, BusStats, CanBus, InProcessBus, InProcessConfig, InProcessEndpoint, RawFrame,
};
use pmsm_emu::{EmuConfig, EmuHandle, EmuLimits, EmuMode, Emulator};
use pmsm_plant::PlantConfig;
use pmsm_protocol::{Function, NodeId};
use pmsm_rt::controller_filters;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How far the paced simulation is behind its schedule.
#[derive(Debug, Default)]
pub struct PaceLag {
    /// Lateness of the last Command served, ns.
    pub now_ns: AtomicU64,
    /// The most it was late, ns.
    pub max_ns: AtomicU64,
}

/// The embedded drive, running.
pub struct SimDrive {
    bus: InProcessBus,
    emulator: Option<EmuHandle>,
    /// The pace's lag (zero at `--pace max`).
    pub lag: Arc<PaceLag>,
}

/// The plant the embedded drive runs.
pub fn plant() -> PlantConfig {
    PlantConfig::default()
}

impl SimDrive {
    /// Starts the emulator thread; returns the loop's endpoint.
    pub fn start(config: &Config) -> Result<(InProcessEndpoint, SimDrive), DaemonError> {
        let node = NodeId::new(config.drive.node).map_err(|_| {
            DaemonError::Config(format!("drive.node {} is not 1..=15", config.drive.node))
        })?;
        let bus = InProcessBus::new(InProcessConfig {
            queue_capacity: 4096,
            ..InProcessConfig::default()
        });
        let emu = Emulator::new(EmuConfig {
            node,
            mode: EmuMode::Lockstep,
            plant: plant(),
            ..EmuConfig::default()
        })
        .map_err(|e| DaemonError::Drive(format!("embedded drive: {e}")))?;
        let emu_endpoint = bus.endpoint(&emu.rx_filters());
        let loop_endpoint = bus.endpoint(&controller_filters(node));
        let lag = Arc::new(PaceLag::default());
        let period = Duration::from_secs_f64(pmsm_core::SAMPLE_PERIOD_S);
        let handle = match config.drive.pace {
            Pace::Max => emu.spawn(emu_endpoint, EmuLimits::default()),
            Pace::Factor(x) => emu.spawn(
                PacedBus {
                    inner: emu_endpoint,
                    slot_ns: period.as_nanos() as f64 / x,
                    t0: None,
                    served: 0,
                    lag: Arc::clone(&lag),
                },
                EmuLimits::default(),
            ),
        }
        .map_err(|e| DaemonError::Drive(format!("embedded drive: {e}")))?;
        Ok((
            loop_endpoint,
            SimDrive {
                bus,
                emulator: Some(handle),
                lag,
            },
        ))
    }

    /// Stops the emulator and closes the bus.
    pub fn stop(&mut self) {
        self.bus.close();
        if let Some(emu) = self.emulator.take() {
            if let Err(e) = emu.finish() {
                tracing::warn!("embedded drive ended with an error: {e}");
            }
        }
    }
}

impl Drop for SimDrive {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The emulator's endpoint, holding each Command until its slot.
struct PacedBus<B> {
    inner: B,
    slot_ns: f64,
    t0: Option<Instant>,
    served: u64,
    lag: Arc<PaceLag>,
}

impl<B: CanBus> PacedBus<B> {
    fn pace(&mut self, frame: &Option<RawFrame>) {
        let Some(f) = frame else { return };
        if Function::of_id(f.id) != Some(Function::Command) {
            return;
        }
        let now = Instant::now();
        let t0 = *self.t0.get_or_insert(now);
        let due = t0 + Duration::from_nanos((self.served as f64 * self.slot_ns) as u64);
        self.served += 1;
        if due > now {
            std::thread::sleep(due - now);
            self.lag.now_ns.store(0, Ordering::Relaxed);
        } else {
            let late = (now - due).as_nanos() as u64;
            self.lag.now_ns.store(late, Ordering::Relaxed);
            self.lag.max_ns.fetch_max(late, Ordering::Relaxed);
        }
    }
}

impl<B: CanBus> CanBus for PacedBus<B> {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        self.inner.send(frame)
    }
    fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError> {
        let r = self.inner.try_recv()?;
        self.pace(&r);
        Ok(r)
    }
    fn recv_deadline(&mut self, deadline: Instant) -> Result<Option<RawFrame>, BusError> {
        let r = self.inner.recv_deadline(deadline)?;
        self.pace(&r);
        Ok(r)
    }
    fn stats(&self) -> BusStats {
        self.inner.stats()
    }
}
