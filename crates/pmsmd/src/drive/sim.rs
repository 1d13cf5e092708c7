//! `--sim`: the embedded emulated drive (`pmsm_emu::Emulator`), lockstep,
//! served inline on the loop's own thread (`pmsm_emu::InlineBus`): each
//! Command the loop sends is handled by the emulator inside that send and
//! its Feedback is there for the loop's next receive, with the frames and
//! codec of a real bus and no thread hand-off per period. The drive
//! advances exactly one period per Command, so a session does not depend on
//! the host's load. The loop keeps the pace (`RtConfig::pace`): period k
//! starts at `t0 + k * period / pace` on its absolute grid, a late one at
//! once (it catches up), and it reports its lag; `--pace max` runs the
//! periods back to back, as fast as loop and drive compute.

use crate::config::Config;
use crate::error::DaemonError;
use pmsm_emu::{EmuConfig, EmuMode, Emulator, InlineBus, InlineDrive};
use pmsm_plant::PlantConfig;
use pmsm_protocol::NodeId;
use pmsm_rt::controller_filters;

/// The embedded drive; its bus belongs to the loop.
pub struct SimDrive {
    drive: InlineDrive,
}

/// The plant the embedded drive runs.
pub fn plant() -> PlantConfig {
    PlantConfig::default()
}

impl SimDrive {
    /// Builds the emulator; returns the loop's bus, which serves it.
    pub fn start(config: &Config) -> Result<(InlineBus, SimDrive), DaemonError> {
        let node = NodeId::new(config.drive.node).map_err(|_| {
            DaemonError::Config(format!(
                "config key drive.node: {} is not 1..=15",
                config.drive.node
            ))
        })?;
        let emu = Emulator::new(EmuConfig {
            node,
            mode: EmuMode::Lockstep,
            plant: plant(),
            ..EmuConfig::default()
        })
        .map_err(|e| DaemonError::Drive(format!("embedded drive: {e}")))?;
        let (bus, drive) = InlineBus::new(emu, &controller_filters(node))
            .map_err(|e| DaemonError::Drive(format!("embedded drive: {e}")))?;
        Ok((bus, SimDrive { drive }))
    }

    /// After the loop has ended (and dropped its bus): says how the drive
    /// ended if it failed.
    pub fn stop(&mut self) {
        if let Some(Err(e)) = self.drive.take_report() {
            tracing::warn!("embedded drive ended with an error: {e}");
        }
    }
}
