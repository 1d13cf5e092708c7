//! `--sim`: the embedded emulated drive (`pmsm_emu::Emulator`) on an
//! in-process bus, in lockstep: the drive advances exactly one period per
//! Command, so a session does not depend on the host's load. The loop keeps
//! the pace (`RtConfig::pace`): period k starts at `t0 + k * period / pace`,
//! a late one at once (it catches up), and it reports its lag.

use crate::config::Config;
use crate::error::DaemonError;
use pmsm_bus::{InProcessBus, InProcessConfig, InProcessEndpoint};
use pmsm_emu::{EmuConfig, EmuHandle, EmuLimits, EmuMode, Emulator};
use pmsm_plant::PlantConfig;
use pmsm_protocol::NodeId;
use pmsm_rt::controller_filters;

/// The embedded drive, running.
pub struct SimDrive {
    bus: InProcessBus,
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
        let emu_endpoint = bus.endpoint(&emu.rx_filters());
        let loop_endpoint = bus.endpoint(&controller_filters(node));
        let handle = emu
            .spawn(emu_endpoint, EmuLimits::default())
            .map_err(|e| DaemonError::Drive(format!("embedded drive: {e}")))?;
        Ok((
            loop_endpoint,
            SimDrive {
                bus,
                emulator: Some(handle),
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
