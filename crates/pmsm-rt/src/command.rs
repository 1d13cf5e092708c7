//! Commands into the loop. Validated here, at the API boundary, so the loop
//! body only ever sees values it can use.

use crossbeam_channel::{Sender, TrySendError};
use pmsm_core::scaling::TORQUE_LSB_NM;

/// Most commands the loop takes off its channel in one period; the rest
/// wait for the next period (bounded work per period).
pub const MAX_COMMANDS_PER_PERIOD: usize = 8;

/// Largest load-torque magnitude a LoadCommand frame carries (i16 mN m).
const MAX_LOAD_TORQUE_NM: f64 = i16::MAX as f64 * TORQUE_LSB_NM;
/// Longest rise time a LoadCommand frame carries (u16 ms).
const MAX_RISE_TIME_S: f64 = u16::MAX as f64 * 1e-3;

/// What the loop can be told. Built only through [`RtCommander`]'s checked
/// methods.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RtCommand {
    /// New speed set-point (already range-checked).
    SetSpeed {
        /// rpm, within `+-max_speed_rpm`.
        speed_rpm: f64,
    },
    /// Command the load stand: `torque_nm` reached after `rise_time_ms`
    /// (0: a step). `at_period`: send it just before Command `at_period`
    /// (the drive applies it from that period's boundary on); `None`: at the
    /// next period.
    LoadStep {
        /// Load torque to reach, N m.
        torque_nm: f64,
        /// Rise time, ms (0: a step).
        rise_time_ms: u16,
        /// Send it just before this Command (`None`: next period).
        at_period: Option<u64>,
    },
    /// Follow the controller (after a Disable or a safe-state trip).
    Enable,
    /// Commands with enable = 0: the drive turns its gates off.
    Disable,
    /// End the loop after this period.
    Stop,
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

/// The checked way into the loop. Cheap to clone.
#[derive(Debug, Clone)]
pub struct RtCommander {
    tx: Sender<RtCommand>,
    max_speed_rpm: f64,
}

impl RtCommander {
    pub(crate) fn new(tx: Sender<RtCommand>, max_speed_rpm: f64) -> RtCommander {
        RtCommander { tx, max_speed_rpm }
    }

    /// A new speed set-point, rpm; refused outside `+-max_speed_rpm`.
    pub fn set_speed(&self, speed_rpm: f64) -> Result<(), CommandError> {
        if !(speed_rpm.is_finite() && speed_rpm.abs() <= self.max_speed_rpm) {
            return Err(CommandError::SpeedOutOfRange {
                speed_rpm,
                max_rpm: self.max_speed_rpm,
            });
        }
        self.send(RtCommand::SetSpeed { speed_rpm })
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
        // Half an LSB of slack: the frame rounds to the 1 mN m grid.
        if !(torque_nm.is_finite() && torque_nm.abs() <= MAX_LOAD_TORQUE_NM + 0.5 * TORQUE_LSB_NM) {
            return Err(CommandError::LoadTorqueOutOfRange { torque_nm });
        }
        if !(rise_time_s.is_finite() && (0.0..=MAX_RISE_TIME_S).contains(&rise_time_s)) {
            return Err(CommandError::RiseTimeOutOfRange { rise_time_s });
        }
        let rise_time_ms = (rise_time_s * 1e3).round() as u16;
        self.send(RtCommand::LoadStep {
            torque_nm,
            rise_time_ms,
            at_period,
        })
    }

    /// Follow the controller (from a fresh start if it was stopped).
    pub fn enable(&self) -> Result<(), CommandError> {
        self.send(RtCommand::Enable)
    }

    /// Commands with enable = 0: the drive turns its gates off.
    pub fn disable(&self) -> Result<(), CommandError> {
        self.send(RtCommand::Disable)
    }

    /// End the loop after this period.
    pub fn stop(&self) -> Result<(), CommandError> {
        self.send(RtCommand::Stop)
    }

    fn send(&self, c: RtCommand) -> Result<(), CommandError> {
        self.tx.try_send(c).map_err(|e| match e {
            TrySendError::Full(_) => CommandError::QueueFull,
            TrySendError::Disconnected(_) => CommandError::LoopEnded,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_range_commands_are_refused_and_nothing_is_queued() {
        let (tx, rx) = crossbeam_channel::bounded(4);
        let c = RtCommander::new(tx, 3000.0);
        for bad in [3000.5, -4000.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                c.set_speed(bad),
                Err(CommandError::SpeedOutOfRange { .. })
            ));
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
        c.set_speed(-3000.0).unwrap();
        c.load_step_at(2.0, 0.0105, Some(7)).unwrap();
        assert_eq!(
            rx.try_recv(),
            Ok(RtCommand::SetSpeed { speed_rpm: -3000.0 })
        );
        assert_eq!(
            rx.try_recv(),
            Ok(RtCommand::LoadStep {
                torque_nm: 2.0,
                rise_time_ms: 11,
                at_period: Some(7)
            })
        );
        c.stop().unwrap();
        c.enable().unwrap();
        c.disable().unwrap();
        c.stop().unwrap();
        assert_eq!(c.stop(), Err(CommandError::QueueFull));
        drop(rx);
        assert_eq!(c.enable(), Err(CommandError::LoopEnded));
    }
}
