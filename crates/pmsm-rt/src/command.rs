//! Commands into the loop. Validated here, at the API boundary, so the loop
//! body only ever sees values it can use.

use crate::state::{DriveCommand, Refusal};
use pmsm_control::AnySpeedController;
use pmsm_core::scaling::TORQUE_LSB_NM;
pub use pmsm_protocol::LoadInstant;
use std::sync::{Arc, Mutex};

/// Most commands the loop takes off its channel in one period; the rest
/// wait for the next period (bounded work per period).
pub const MAX_COMMANDS_PER_PERIOD: usize = 8;

/// Largest load-torque magnitude a LoadCommand frame carries (i16 mN m).
const MAX_LOAD_TORQUE_NM: f64 = i16::MAX as f64 * TORQUE_LSB_NM;
/// Longest rise time a LoadCommand frame carries (u16 ms).
const MAX_RISE_TIME_S: f64 = u16::MAX as f64 * 1e-3;

/// A client's tag for a command: the loop reports its outcome under it
/// ([`crate::Ack`]) and records the last one applied. 0 = none (no ack).
pub type CommandId = u64;

/// What a client asks of the loop; checked by [`RtCommander::send`]. A
/// controller travels by value: the loop must not free a box.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Request {
    /// A new speed set-point, rpm. The reference moves to it at
    /// `ramp_rpm_s` (rpm/s), or at `RtConfig::max_acceleration_rpm_s` if
    /// `None`, or at once if that is `None` too.
    SetSpeed {
        /// Set-point, rpm.
        speed_rpm: f64,
        /// Ramp rate, rpm/s.
        ramp_rpm_s: Option<f64>,
    },
    /// Command the load stand: `torque_nm` reached after `rise_time_s`
    /// (0: a step), sent just before Command `at_period` (`None`: the next
    /// period), acting `instant` after that period's boundary.
    Load {
        /// Load torque, N m.
        torque_nm: f64,
        /// Rise time, s (travels in whole milliseconds).
        rise_time_s: f64,
        /// Period to send it in.
        at_period: Option<u64>,
        /// Where after the boundary it acts (the frame's 500 ns grid).
        instant: LoadInstant,
    },
    /// Start the drive (state machine: docs/faults.md, `state.rs`).
    Enable,
    /// Turn the drive's gates off.
    Disable,
    /// Ramp the speed to zero at `RtConfig::quick_stop_decel_rpm_s`, then
    /// turn the gates off.
    QuickStop,
    /// Leave Fault for Disabled.
    ClearFaults,
    /// Replace the speed controller without a bump
    /// (`DriveController::switch_speed_controller`). Built by the caller
    /// (`pmsm_control::SpeedGains::build`); it holds no heap, so the loop
    /// drops the old one without freeing anything.
    SwitchController(AnySpeedController),
    /// End the loop after this period.
    Stop,
}

/// What became of a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The loop applied it.
    Applied,
    /// The loop refused it; nothing changed.
    Refused(Refusal),
}

/// The loop's report on a command that carried an id, sent on the ack
/// channel (`RtLoop::acks`) in the period that took it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack {
    /// The command's id.
    pub id: CommandId,
    /// The period it was taken in.
    pub period: u64,
    /// Applied, or refused with a reason.
    pub outcome: Outcome,
}

/// A checked command as the loop takes it. A controller travels by value:
/// the loop must not free a box.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub(crate) enum RtCommand {
    SetSpeed {
        speed_rpm: f64,
        ramp_rpm_s: Option<f64>,
    },
    LoadStep {
        torque_nm: f64,
        rise_time_ms: u16,
        at_period: Option<u64>,
        instant: LoadInstant,
    },
    Drive(DriveCommand),
    SwitchController(AnySpeedController),
    Stop,
}

/// What travels on the command ring.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Envelope {
    pub(crate) id: CommandId,
    pub(crate) command: RtCommand,
}

/// A command the API refused; nothing was sent.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CommandError {
    /// The speed set-point is outside the configured limit or not finite.
    #[error("speed set-point {speed_rpm} rpm is outside +-{max_rpm} rpm (or not finite)")]
    SpeedOutOfRange {
        /// What was asked, rpm.
        speed_rpm: f64,
        /// The limit, rpm.
        max_rpm: f64,
    },
    /// The ramp rate is not finite and positive, or above the configured
    /// acceleration limit.
    #[error("ramp {ramp_rpm_s} rpm/s is outside (0, {max_rpm_s}] rpm/s (or not finite)")]
    RampOutOfRange {
        /// What was asked, rpm/s.
        ramp_rpm_s: f64,
        /// The limit, rpm/s (infinite: none configured).
        max_rpm_s: f64,
    },
    /// The load torque does not fit a LoadCommand frame.
    #[error("load torque {torque_nm} N m is outside +-32.767 N m (or not finite)")]
    LoadTorqueOutOfRange {
        /// What was asked, N m.
        torque_nm: f64,
    },
    /// The rise time does not fit a LoadCommand frame.
    #[error("load rise time {rise_time_s} s is outside 0 ..= 65.535 s (or not finite)")]
    RiseTimeOutOfRange {
        /// What was asked, s.
        rise_time_s: f64,
    },
    /// The command channel is full (the loop takes at most
    /// `MAX_COMMANDS_PER_PERIOD` a period).
    #[error("the loop's command queue is full; command not sent")]
    QueueFull,
    /// The loop has ended.
    #[error("the loop has ended; command not sent")]
    LoopEnded,
}

/// The limits the commander enforces (from `RtConfig`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CommandLimits {
    pub(crate) max_speed_rpm: f64,
    pub(crate) max_acceleration_rpm_s: Option<f64>,
}

/// The commands' way into the loop: a wait-free single-producer,
/// single-consumer ring ([`rtrb`]) whose one producer every commander
/// shares behind a mutex, taken only on the senders' side.
///
/// Not a crossbeam channel: its bounded channel is lock-free but not
/// wait-free for the receiver. A sender that has claimed a slot and is
/// preempted before filling it makes `try_recv` spin until that sender
/// runs again; on the loop's CPU that sender, of lower priority, runs
/// again only when the kernel throttles the real-time class. The loop then
/// spun for over a second (seen on a one-vCPU guest: a speed command from
/// the daemon's tokio thread, preempted by the loop's wake-up). The ring's
/// consumer sees a slot only once it is written, and never waits.
pub(crate) fn command_queue(capacity: usize) -> (CommandQueue, rtrb::Consumer<Envelope>) {
    let (producer, consumer) = rtrb::RingBuffer::new(capacity);
    (CommandQueue(Arc::new(Mutex::new(producer))), consumer)
}

/// The senders' end of [`command_queue`]. Cheap to clone.
#[derive(Debug, Clone)]
pub(crate) struct CommandQueue(Arc<Mutex<rtrb::Producer<Envelope>>>);

impl CommandQueue {
    fn push(&self, envelope: Envelope) -> Result<(), CommandError> {
        let mut producer = crate::ring::lock(&self.0);
        if producer.is_abandoned() {
            return Err(CommandError::LoopEnded);
        }
        producer.push(envelope).map_err(|_| CommandError::QueueFull)
    }
}

/// The checked way into the loop. Cheap to clone.
#[derive(Debug, Clone)]
pub struct RtCommander {
    queue: CommandQueue,
    limits: CommandLimits,
}

impl RtCommander {
    pub(crate) fn new(queue: CommandQueue, limits: CommandLimits) -> RtCommander {
        RtCommander { queue, limits }
    }

    /// Checks `request` and queues it under `id` (0: no ack). Refused
    /// (nothing queued) outside the configured limits.
    pub fn send(&self, id: CommandId, request: Request) -> Result<(), CommandError> {
        let command = self.check(request)?;
        self.queue.push(Envelope { id, command })
    }

    fn check(&self, request: Request) -> Result<RtCommand, CommandError> {
        Ok(match request {
            Request::SetSpeed {
                speed_rpm,
                ramp_rpm_s,
            } => {
                self.check_speed(speed_rpm)?;
                if let Some(ramp_rpm_s) = ramp_rpm_s {
                    self.check_ramp(ramp_rpm_s)?;
                }
                RtCommand::SetSpeed {
                    speed_rpm,
                    ramp_rpm_s,
                }
            }
            Request::Load {
                torque_nm,
                rise_time_s,
                at_period,
                instant,
            } => check_load(torque_nm, rise_time_s, at_period, instant)?,
            Request::Enable => RtCommand::Drive(DriveCommand::Enable),
            Request::Disable => RtCommand::Drive(DriveCommand::Disable),
            Request::QuickStop => RtCommand::Drive(DriveCommand::QuickStop),
            Request::ClearFaults => RtCommand::Drive(DriveCommand::ClearFaults),
            Request::SwitchController(c) => RtCommand::SwitchController(c),
            Request::Stop => RtCommand::Stop,
        })
    }

    fn check_speed(&self, speed_rpm: f64) -> Result<(), CommandError> {
        let max_rpm = self.limits.max_speed_rpm;
        if !(speed_rpm.is_finite() && speed_rpm.abs() <= max_rpm) {
            return Err(CommandError::SpeedOutOfRange { speed_rpm, max_rpm });
        }
        Ok(())
    }

    fn check_ramp(&self, ramp_rpm_s: f64) -> Result<(), CommandError> {
        let max_rpm_s = self.limits.max_acceleration_rpm_s.unwrap_or(f64::INFINITY);
        if !(ramp_rpm_s.is_finite() && ramp_rpm_s > 0.0 && ramp_rpm_s <= max_rpm_s) {
            return Err(CommandError::RampOutOfRange {
                ramp_rpm_s,
                max_rpm_s,
            });
        }
        Ok(())
    }

    /// A new speed set-point, rpm; refused outside `+-max_speed_rpm`.
    pub fn set_speed(&self, speed_rpm: f64) -> Result<(), CommandError> {
        self.send(
            0,
            Request::SetSpeed {
                speed_rpm,
                ramp_rpm_s: None,
            },
        )
    }

    /// A load step (rise 0) or ramp, at the next period.
    pub fn load_step(&self, torque_nm: f64, rise_time_s: f64) -> Result<(), CommandError> {
        self.load_step_at(torque_nm, rise_time_s, None)
    }

    /// A load step or ramp sent just before Command `at_period` (`None`: the
    /// next period), so it acts from that period's boundary on. The rise
    /// time travels in whole milliseconds (rounded).
    pub fn load_step_at(
        &self,
        torque_nm: f64,
        rise_time_s: f64,
        at_period: Option<u64>,
    ) -> Result<(), CommandError> {
        self.load_step_within(torque_nm, rise_time_s, at_period, LoadInstant::BOUNDARY)
    }

    /// [`RtCommander::load_step_at`] acting `instant` after the boundary
    /// of period `at_period` (docs/protocol.md, "When a LoadCommand takes
    /// effect"): the load lands at `at_period * Ts + instant`.
    pub fn load_step_within(
        &self,
        torque_nm: f64,
        rise_time_s: f64,
        at_period: Option<u64>,
        instant: LoadInstant,
    ) -> Result<(), CommandError> {
        self.send(
            0,
            Request::Load {
                torque_nm,
                rise_time_s,
                at_period,
                instant,
            },
        )
    }

    /// Start the drive.
    pub fn enable(&self) -> Result<(), CommandError> {
        self.send(0, Request::Enable)
    }

    /// Turn the drive's gates off.
    pub fn disable(&self) -> Result<(), CommandError> {
        self.send(0, Request::Disable)
    }

    /// Ramp to zero, then gates off.
    pub fn quick_stop(&self) -> Result<(), CommandError> {
        self.send(0, Request::QuickStop)
    }

    /// Leave Fault for Disabled.
    pub fn clear_faults(&self) -> Result<(), CommandError> {
        self.send(0, Request::ClearFaults)
    }

    /// End the loop after this period.
    pub fn stop(&self) -> Result<(), CommandError> {
        self.send(0, Request::Stop)
    }
}

fn check_load(
    torque_nm: f64,
    rise_time_s: f64,
    at_period: Option<u64>,
    instant: LoadInstant,
) -> Result<RtCommand, CommandError> {
    // Half an LSB of slack: the frame rounds to the 1 mN m grid.
    if !(torque_nm.is_finite() && torque_nm.abs() <= MAX_LOAD_TORQUE_NM + 0.5 * TORQUE_LSB_NM) {
        return Err(CommandError::LoadTorqueOutOfRange { torque_nm });
    }
    if !(rise_time_s.is_finite() && (0.0..=MAX_RISE_TIME_S).contains(&rise_time_s)) {
        return Err(CommandError::RiseTimeOutOfRange { rise_time_s });
    }
    Ok(RtCommand::LoadStep {
        torque_nm,
        rise_time_ms: (rise_time_s * 1e3).round() as u16,
        at_period,
        instant,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn commander(capacity: usize) -> (RtCommander, rtrb::Consumer<Envelope>) {
        let (tx, rx) = command_queue(capacity);
        let limits = CommandLimits {
            max_speed_rpm: 3000.0,
            max_acceleration_rpm_s: Some(5000.0),
        };
        (RtCommander::new(tx, limits), rx)
    }

    fn command(e: Envelope) -> RtCommand {
        e.command
    }

    #[test]
    fn a_sender_stopped_in_the_middle_of_a_send_does_not_hold_up_the_loop() {
        // A sender holding the queue (as one preempted inside `send`
        // would): the loop's side takes what is queued and finds the rest
        // empty at once; it takes no lock.
        let (c, mut rx) = commander(4);
        c.enable().unwrap();
        let held = c.queue.0.lock().unwrap();
        assert_eq!(
            rx.pop().map(command),
            Ok(RtCommand::Drive(DriveCommand::Enable))
        );
        assert!(rx.pop().is_err());
        drop(held);
        c.disable().unwrap();
        assert_eq!(
            rx.pop().map(command),
            Ok(RtCommand::Drive(DriveCommand::Disable))
        );
    }

    #[test]
    fn out_of_range_commands_are_refused_and_nothing_is_queued() {
        let (c, rx) = commander(4);
        for bad in [3000.5, -4000.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                c.set_speed(bad),
                Err(CommandError::SpeedOutOfRange { .. })
            ));
        }
        for bad in [0.0, -1.0, 5000.5, f64::NAN, f64::INFINITY] {
            let r = c.send(
                1,
                Request::SetSpeed {
                    speed_rpm: 100.0,
                    ramp_rpm_s: Some(bad),
                },
            );
            assert!(
                matches!(r, Err(CommandError::RampOutOfRange { .. })),
                "{bad}"
            );
        }
        assert!(matches!(
            c.load_step(40.0, 0.0),
            Err(CommandError::LoadTorqueOutOfRange { .. })
        ));
        assert!(matches!(
            c.load_step(1.0, -0.1),
            Err(CommandError::RiseTimeOutOfRange { .. })
        ));
        assert!(matches!(
            c.load_step(1.0, 70.0),
            Err(CommandError::RiseTimeOutOfRange { .. })
        ));
        assert!(rx.is_empty());
        let mut rx = rx;
        c.send(
            7,
            Request::SetSpeed {
                speed_rpm: -3000.0,
                ramp_rpm_s: Some(5000.0),
            },
        )
        .unwrap();
        c.load_step_at(2.0, 0.0105, Some(7)).unwrap();
        let instant = LoadInstant::from_ns(18_500).unwrap();
        c.load_step_within(2.0, 0.0, Some(8), instant).unwrap();
        let first = rx.pop().unwrap();
        assert_eq!(first.id, 7);
        assert_eq!(
            first.command,
            RtCommand::SetSpeed {
                speed_rpm: -3000.0,
                ramp_rpm_s: Some(5000.0)
            }
        );
        assert_eq!(
            command(rx.pop().unwrap()),
            RtCommand::LoadStep {
                torque_nm: 2.0,
                rise_time_ms: 11,
                at_period: Some(7),
                instant: LoadInstant::BOUNDARY,
            }
        );
        assert_eq!(
            command(rx.pop().unwrap()),
            RtCommand::LoadStep {
                torque_nm: 2.0,
                rise_time_ms: 0,
                at_period: Some(8),
                instant,
            }
        );
        c.stop().unwrap();
        c.enable().unwrap();
        c.quick_stop().unwrap();
        c.clear_faults().unwrap();
        assert_eq!(c.stop(), Err(CommandError::QueueFull));
        drop(rx);
        assert_eq!(c.enable(), Err(CommandError::LoopEnded));
    }
}
