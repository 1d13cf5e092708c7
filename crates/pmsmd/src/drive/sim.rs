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
use pmsm_bus::{BusCondition, BusError, BusEvents, BusMedium, BusStats, CanBus};
use pmsm_emu::{EmuConfig, EmuMode, Emulator, InlineBus, InlineDrive};
use pmsm_plant::PlantConfig;
use pmsm_protocol::{can_id, Function, NodeId, RawFrame};
use pmsm_rt::controller_filters;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// The embedded drive; its bus belongs to the loop.
pub struct SimDrive {
    drive: InlineDrive,
    /// While set, the drive's heartbeat frames are dropped.
    heartbeat_muted: Arc<AtomicBool>,
}

/// The plant the embedded drive runs.
pub fn plant() -> PlantConfig {
    PlantConfig::default()
}

impl SimDrive {
    /// Builds the emulator; returns the loop's bus, which serves it.
    pub fn start(config: &Config) -> Result<(SimBus, SimDrive), DaemonError> {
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
        let heartbeat_muted = Arc::new(AtomicBool::new(false));
        let bus = SimBus {
            inner: bus,
            heartbeat_id: can_id(Function::Heartbeat, node),
            heartbeat_muted: Arc::clone(&heartbeat_muted),
        };
        Ok((
            bus,
            SimDrive {
                drive,
                heartbeat_muted,
            },
        ))
    }

    /// Drops (or again delivers) the drive's heartbeat frames: the loop
    /// trips `heartbeat-lost` after its heartbeat timeout.
    pub fn mute_heartbeat(&self, muted: bool) {
        self.heartbeat_muted.store(muted, Ordering::Relaxed);
    }

    /// After the loop has ended (and dropped its bus): says how the drive
    /// ended if it failed.
    pub fn stop(&mut self) {
        if let Some(Err(e)) = self.drive.take_report() {
            tracing::warn!("embedded drive ended with an error: {e}");
        }
    }
}

/// The loop's side of the embedded drive: the inline bus, whose received
/// heartbeats can be dropped (a drive that goes silent, for tests and
/// demonstrations of the fault path).
pub struct SimBus {
    inner: InlineBus,
    heartbeat_id: u16,
    heartbeat_muted: Arc<AtomicBool>,
}

impl SimBus {
    fn keep(&self, frame: &Option<RawFrame>) -> bool {
        !matches!(frame, Some(f) if f.id == self.heartbeat_id
            && self.heartbeat_muted.load(Ordering::Relaxed))
    }
}

impl CanBus for SimBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        self.inner.send(frame)
    }

    fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError> {
        loop {
            let frame = self.inner.try_recv()?;
            if self.keep(&frame) {
                return Ok(frame);
            }
        }
    }

    fn recv_deadline(&mut self, deadline: Instant) -> Result<Option<RawFrame>, BusError> {
        loop {
            let frame = self.inner.recv_deadline(deadline)?;
            if self.keep(&frame) {
                return Ok(frame);
            }
        }
    }

    fn stats(&self) -> BusStats {
        self.inner.stats()
    }

    fn medium(&self) -> BusMedium {
        self.inner.medium()
    }

    fn take_events(&mut self) -> BusEvents {
        self.inner.take_events()
    }

    fn condition(&self) -> BusCondition {
        self.inner.condition()
    }

    fn answers_inline(&self) -> bool {
        self.inner.answers_inline()
    }
}
