//! `--sim`: the embedded emulated drive (`pmsm_emu::Emulator`) on an
//! in-process bus, in lockstep: the drive advances exactly one period per
//! Command, so a session does not depend on the host's load. The loop keeps
//! the pace (`RtConfig::pace`): period k starts at `t0 + k * period / pace`,
//! a late one at once (it catches up), and it reports its lag.

use crate::config::Config;
use crate::error::DaemonError;
use pmsm_bus::{FaultAction, FaultyBus, InProcessBus, InProcessConfig, InProcessEndpoint};
use pmsm_emu::{EmuConfig, EmuHandle, EmuLimits, EmuMode, Emulator};
use pmsm_plant::PlantConfig;
use pmsm_protocol::NodeId;
use pmsm_protocol::{can_id, Function, RawFrame};
use pmsm_rt::controller_filters;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The embedded drive, running.
pub struct SimDrive {
    bus: InProcessBus,
    /// While set, the drive's heartbeat frames are dropped.
    heartbeat_muted: Arc<AtomicBool>,
    emulator: Option<EmuHandle>,
}

/// The plant the embedded drive runs.
pub fn plant() -> PlantConfig {
    PlantConfig::default()
}

impl SimDrive {
    /// Starts the emulator thread; returns the loop's endpoint.
    pub fn start(config: &Config) -> Result<(InProcessEndpoint, SimDrive), DaemonError> {
        let node = NodeId::new(config.drive.node).map_err(|_| {
            DaemonError::Config(format!(
                "config key drive.node: {} is not 1..=15",
                config.drive.node
            ))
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
        let heartbeat_muted = Arc::new(AtomicBool::new(false));
        let heartbeat_id = can_id(Function::Heartbeat, node);
        let muted = Arc::clone(&heartbeat_muted);
        let emu_endpoint = FaultyBus::new(
            bus.endpoint(&emu.rx_filters()),
            move |frame: &mut RawFrame| {
                if frame.id == heartbeat_id && muted.load(Ordering::Relaxed) {
                    FaultAction::Drop
                } else {
                    FaultAction::Deliver
                }
            },
        );
        let loop_endpoint = bus.endpoint(&controller_filters(node));
        let handle = emu
            .spawn(emu_endpoint, EmuLimits::default())
            .map_err(|e| DaemonError::Drive(format!("embedded drive: {e}")))?;
        Ok((
            loop_endpoint,
            SimDrive {
                bus,
                heartbeat_muted,
                emulator: Some(handle),
            },
        ))
    }

    /// Drops (or again delivers) the drive's heartbeat frames: the loop
    /// trips `heartbeat-lost` after its heartbeat timeout.
    pub fn mute_heartbeat(&self, muted: bool) {
        self.heartbeat_muted.store(muted, Ordering::Relaxed);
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
