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
//!
//! With `drive.inject` (a fault spec) the drive runs on its own thread
//! instead, on an in-process bus, its sends through a seeded
//! `pmsm_bus::FaultyBus`: frames can then be lost, late, doubled or out of
//! order, which a drive answering inside the loop's send cannot be. The
//! loop waits [`INJECTED_FEEDBACK_TIMEOUT`] for each Feedback there.

use crate::config::Config;
use crate::error::DaemonError;
use pmsm_bus::{
    BusCondition, BusError, BusEvents, BusMedium, BusStats, CanBus, FaultConfig, FaultyBus,
    InProcessBus, InProcessConfig, SeededFaults,
};
use pmsm_emu::{EmuConfig, EmuHandle, EmuLimits, EmuMode, Emulator, InlineBus, InlineDrive};
use pmsm_plant::PlantConfig;
use pmsm_protocol::{can_id, Function, NodeId, RawFrame};
use pmsm_rt::controller_filters;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long the loop waits for a Feedback from the embedded drive behind
/// injected faults (lockstep, the drive on its own thread): a lost one
/// costs this much wall time, a late one counts as lost.
pub const INJECTED_FEEDBACK_TIMEOUT: Duration = Duration::from_millis(2);

/// Frames the in-process bus of an injected drive queues per endpoint.
const INJECTED_QUEUE_CAPACITY: usize = 4096;

/// Where the embedded drive runs.
enum Embedded {
    /// Inside the loop's sends.
    Inline(InlineDrive),
    /// On its own thread, behind injected faults (`None` once stopped).
    Threaded {
        bus: InProcessBus,
        emu: Option<EmuHandle>,
    },
}

/// The embedded drive; its bus belongs to the loop.
pub struct SimDrive {
    drive: Embedded,
    /// While set, the drive's heartbeat frames are dropped.
    heartbeat_muted: Arc<AtomicBool>,
}

/// The plant the embedded drive runs.
pub fn plant() -> PlantConfig {
    PlantConfig::default()
}

impl SimDrive {
    /// Builds the emulator; returns the loop's bus, which serves it (or,
    /// with `drive.inject`, reaches it on its own thread).
    pub fn start(config: &Config) -> Result<(Box<dyn CanBus>, SimDrive), DaemonError> {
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
        let heartbeat_muted = Arc::new(AtomicBool::new(false));
        let heartbeat_id = can_id(Function::Heartbeat, node);
        let (bus, drive): (Box<dyn CanBus>, _) = match config.drive.inject {
            None => {
                let (bus, drive) = InlineBus::new(emu, &controller_filters(node))
                    .map_err(|e| DaemonError::Drive(format!("embedded drive: {e}")))?;
                let bus = SimBus {
                    inner: bus,
                    heartbeat_id,
                    heartbeat_muted: Arc::clone(&heartbeat_muted),
                };
                (Box::new(bus), Embedded::Inline(drive))
            }
            Some(spec) => {
                let (endpoint, bus, handle) = spawn_injected(emu, node, spec.0)?;
                let endpoint = SimBus {
                    inner: endpoint,
                    heartbeat_id,
                    heartbeat_muted: Arc::clone(&heartbeat_muted),
                };
                let drive = Embedded::Threaded {
                    bus,
                    emu: Some(handle),
                };
                (Box::new(endpoint), drive)
            }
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
        let failure = match &mut self.drive {
            Embedded::Inline(drive) => drive.take_report().and_then(Result::err),
            Embedded::Threaded { bus, emu } => {
                bus.close();
                emu.take().and_then(|e| e.finish().err())
            }
        };
        if let Some(e) = failure {
            tracing::warn!("embedded drive ended with an error: {e}");
        }
    }
}

/// The emulator on its own thread, on an in-process bus, its sends through
/// `faults`: the loop's endpoint, the bus, the drive's thread.
fn spawn_injected(
    emu: Emulator,
    node: NodeId,
    faults: FaultConfig,
) -> Result<(pmsm_bus::InProcessEndpoint, InProcessBus, EmuHandle), DaemonError> {
    let hook = SeededFaults::new(faults)
        .map_err(|e| DaemonError::Config(format!("config key drive.inject: {e}")))?;
    let bus = InProcessBus::new(InProcessConfig {
        queue_capacity: INJECTED_QUEUE_CAPACITY,
        ..InProcessConfig::default()
    });
    let drive_endpoint = FaultyBus::new(bus.endpoint(&emu.rx_filters()), hook);
    let loop_endpoint = bus.endpoint(&controller_filters(node));
    let handle = emu
        .spawn(drive_endpoint, EmuLimits::default())
        .map_err(|e| DaemonError::Drive(format!("embedded drive: {e}")))?;
    Ok((loop_endpoint, bus, handle))
}

/// The loop's side of the embedded drive (the inline bus, or with injected
/// faults its in-process endpoint), whose received heartbeats can be
/// dropped (a drive that goes silent, for tests and
/// demonstrations of the fault path).
pub struct SimBus<B> {
    inner: B,
    heartbeat_id: u16,
    heartbeat_muted: Arc<AtomicBool>,
}

impl<B> SimBus<B> {
    fn keep(&self, frame: &Option<RawFrame>) -> bool {
        !matches!(frame, Some(f) if f.id == self.heartbeat_id
            && self.heartbeat_muted.load(Ordering::Relaxed))
    }
}

impl<B: CanBus> CanBus for SimBus<B> {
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

    fn last_arrival(&self) -> Option<std::time::Instant> {
        self.inner.last_arrival()
    }

    fn answers_inline(&self) -> bool {
        self.inner.answers_inline()
    }
}
