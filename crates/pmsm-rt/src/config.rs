//! How the loop runs: scheduling, period, deadlines, mode, channel sizes.

use crate::error::RtError;
use crate::supervisor::FaultLimits;
use pmsm_core::{DEFAULT_DC_BUS_V, SAMPLE_PERIOD_S};
use pmsm_protocol::NodeId;
use std::num::NonZeroU16;
use std::time::Duration;

/// How the loop paces itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RtMode {
    /// Real time: Command k leaves at the absolute deadline `t0 + k * period`
    /// (the drive advances with the wall clock); a feedback that misses its
    /// deadline is lost.
    #[default]
    FreeRunning,
    /// Slow motion of the same event sequence: the drive advances exactly
    /// one period per Command; results do not depend on the machine's
    /// speed. The next Command leaves as soon as the previous period is
    /// computed, or, with `RtConfig::pace`, at its time on a paced grid.
    Lockstep,
}

/// Configuration of one real-time loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RtConfig {
    /// SCHED_FIFO priority, 1..=99.
    pub priority: u8,
    /// Pin the loop thread to this CPU.
    pub cpu: Option<usize>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` before the loop starts.
    pub lock_memory: bool,
    /// Refuse to start (instead of warning once and running on) when
    /// SCHED_FIFO, the affinity or mlockall is refused.
    pub require_realtime: bool,
    /// Control period (50 us).
    pub period: Duration,
    /// Sleep until `deadline - spin_tail`, then spin on the clock: trades a
    /// core's time for less wake-up jitter.
    pub spin_tail: Option<Duration>,
    /// How long after sending Command k the loop waits for Feedback k.
    /// Free-running: must leave room for the computation before the next
    /// deadline (validated: `< period`). Lockstep: any positive duration.
    pub feedback_timeout: Duration,
    /// Real time or lockstep.
    pub mode: RtMode,
    /// Drive node on the bus (1..=15).
    pub node: NodeId,
    /// Consecutive lost feedbacks after which the loop trips into
    /// `Fault(LostFeedback)` (enable = 0: the drive turns its gates off),
    /// latched until `clear-faults`, or until feedback resumes if
    /// `auto_reenable` is on.
    pub max_consecutive_lost: u32,
    /// Leave a lost-feedback fault by itself on the first Feedback that
    /// arrives again (counted): the controller steps on it with its
    /// observers restarted if the fault was coasted through (at most
    /// `MAX_SAFE_COAST_PERIODS`), else after a resync; the drive's watchdog
    /// trips are counted, not faults. For tests and the VM test; off by
    /// default: a real drive that lost its controller waits for an
    /// operator.
    pub auto_reenable: bool,
    /// Longest gap the controller is bridged across: missed periods are
    /// coasted unpowered (the drive lets a vector expire, applies V0 for its
    /// zero-vector grace, if any, and turns its gates off), after which the
    /// flux observer restarts from the current model; lost samples are
    /// stepped on the model. A longer gap resyncs the controller (counted):
    /// predictions that long are guesses.
    pub max_coast: Duration,
    /// Wait for the Feedback by polling the socket without blocking (costs
    /// the loop's whole core; a blocked thread may be woken late, as under
    /// qemu TCG).
    pub feedback_busy_poll: bool,
    /// Publish every n-th period's telemetry (>= 1).
    pub telemetry_decimation: u32,
    /// Capacity of the telemetry channel (full => sample dropped, counted,
    /// unless `telemetry_hold` says to wait).
    pub telemetry_capacity: usize,
    /// Lockstep only: when the telemetry channel is full, wait up to this
    /// long for room before dropping the sample (counted). A simulation
    /// with no deadline to keep (`pace: None`) trades its speed for a
    /// complete stream; a real-time loop never waits (`None`).
    pub telemetry_hold: Option<Duration>,
    /// Capacity of the command channel.
    pub command_capacity: usize,
    /// Stop by itself after this many Commands (periods run).
    pub max_periods: Option<u64>,
    /// Setpoint limit the command API enforces, rpm (|speed| <= this).
    pub max_speed_rpm: f64,
    /// DC-bus voltage assumed until the drive's first DriveStatus, V.
    pub nominal_dc_bus_v: f64,
    /// Controller heartbeat interval, in periods (100 ms at 20 kHz).
    pub heartbeat_every_periods: u32,
    /// How long to wait for the drive before the first period.
    pub startup_timeout: Duration,
    /// How long to wait for the drive's acknowledgement at the end: this,
    /// plus `shutdown_timeout_per_period` for each period the run ran.
    pub shutdown_timeout: Duration,
    /// The part of the wait for the drive's acknowledgement that grows
    /// with the run: a drive that saves the run's trace (one row per
    /// period) before it acknowledges needs this per row. The wait is
    /// `shutdown_timeout + periods * shutdown_timeout_per_period`.
    pub shutdown_timeout_per_period: Duration,
    /// The run id the loop announces in its boot-up heartbeat and every
    /// heartbeat of the run; the drive's boot-up answer (lockstep) and its
    /// "stopped" acknowledgement must echo it (docs/protocol.md). `None`:
    /// the loop draws one when it is built.
    pub run_id: Option<NonZeroU16>,
    /// Bit rate of the bus the budget is printed for (classical CAN).
    pub bus_bitrate_bps: f64,
    /// Lockstep only: run at `pace` times real time (period k starts at
    /// `t0 + k * period / pace`; a late period is not skipped, the loop
    /// catches up and reports its lag). `None`: as fast as it computes.
    pub pace: Option<f64>,
    /// Fastest the speed reference moves, rpm/s: a set-point without a
    /// ramp moves at this rate, a faster ramp is refused. `None`: a
    /// set-point without a ramp is a step.
    pub max_acceleration_rpm_s: Option<f64>,
    /// Deceleration of a quick stop, rpm/s.
    pub quick_stop_decel_rpm_s: f64,
    /// A quick stop ends (Disabled) once its reference is zero and the
    /// speed estimate has stayed below this, rpm, ...
    pub standstill_rpm: f64,
    /// ... for this many periods in a row (>= 1).
    pub standstill_periods: u32,
    /// Capacity of the ack channel (full => ack dropped, counted).
    pub ack_capacity: usize,
    /// Publish the status snapshot every n-th period (>= 1).
    pub status_every_periods: u32,
    /// No drive heartbeat for this long is a fault (`HeartbeatLost`);
    /// counted in periods, so lockstep counts the drive's time.
    pub drive_heartbeat_timeout: Duration,
    /// Periods in a row with a bus error (a receive error or a refused
    /// send) that are a fault (`BusErrors`, or `TxOverrun` when every one
    /// was a full transmit queue).
    pub max_bus_error_periods: u32,
    /// Periods the flight recorder keeps (its ring is allocated before
    /// the loop starts: `FLIGHT_SLOT_BYTES` each; 0: no recorder). At most
    /// `MAX_FLIGHT_RECORDER_PERIODS`.
    pub flight_recorder_periods: usize,
    /// Where the fault supervisor trips (docs/faults.md).
    pub fault_limits: FaultLimits,
    /// End the loop when the bus is closed (`StopReason::BusClosed`), as
    /// tests and the offline experiment on an in-process bus want. Off
    /// (the default, and what a daemon needs): the loop stays up in
    /// `Fault(BusClosed)`, one period per period, until stopped.
    pub end_on_bus_closed: bool,
}

/// Default standstill threshold, rpm: above the speed estimate's ripple at
/// rest under load (a few rpm), far below any speed worth braking.
pub const STANDSTILL_RPM: f64 = 10.0;

/// Default periods at standstill before a quick stop ends: 10 ms.
pub const STANDSTILL_PERIODS: u32 = 200;

impl Default for RtConfig {
    fn default() -> Self {
        RtConfig {
            priority: 80,
            cpu: None,
            lock_memory: true,
            require_realtime: false,
            period: Duration::from_nanos((SAMPLE_PERIOD_S * 1e9) as u64),
            spin_tail: None,
            feedback_timeout: Duration::from_micros(35),
            mode: RtMode::FreeRunning,
            node: match NodeId::new(1) {
                Ok(n) => n,
                Err(_) => NodeId::CONTROLLER,
            },
            max_consecutive_lost: 20,
            auto_reenable: false,
            max_coast: Duration::from_millis(1),
            feedback_busy_poll: false,
            telemetry_decimation: 1,
            telemetry_capacity: 4096,
            telemetry_hold: None,
            command_capacity: 64,
            max_periods: None,
            max_speed_rpm: 3000.0,
            nominal_dc_bus_v: DEFAULT_DC_BUS_V,
            heartbeat_every_periods: 2000,
            startup_timeout: Duration::from_secs(2),
            shutdown_timeout: Duration::from_secs(1),
            shutdown_timeout_per_period: Duration::ZERO,
            run_id: None,
            bus_bitrate_bps: 1e6,
            pace: None,
            max_acceleration_rpm_s: None,
            quick_stop_decel_rpm_s: 2000.0,
            standstill_rpm: STANDSTILL_RPM,
            standstill_periods: STANDSTILL_PERIODS,
            ack_capacity: 256,
            status_every_periods: 200,
            drive_heartbeat_timeout: Duration::from_secs(1),
            max_bus_error_periods: 20,
            // 2.5 s at 20 kHz: a 2 s window plus time for its reader.
            flight_recorder_periods: 50_000,
            fault_limits: FaultLimits::default(),
            end_on_bus_closed: false,
        }
    }
}

impl RtConfig {
    /// The lockstep settings: no real-time pacing, a generous feedback
    /// timeout (an emulator under TCG can take milliseconds per period),
    /// and the end of the loop with its bus.
    pub fn lockstep() -> RtConfig {
        RtConfig {
            mode: RtMode::Lockstep,
            end_on_bus_closed: true,
            feedback_timeout: Duration::from_secs(1),
            lock_memory: false,
            ..RtConfig::default()
        }
    }

    /// Checks every field; the loop only ever runs a validated config.
    pub fn validate(&self) -> Result<(), RtError> {
        let bad = |reason: &'static str| Err(RtError::Config(reason));
        if !(1..=99).contains(&self.priority) {
            return bad("priority must be 1..=99 (SCHED_FIFO)");
        }
        if self.period < Duration::from_micros(10) || self.period > Duration::from_secs(1) {
            return bad("period must be 10 us ..= 1 s");
        }
        if self.feedback_timeout.is_zero() {
            return bad("feedback_timeout must be positive");
        }
        if self.mode == RtMode::FreeRunning && self.feedback_timeout >= self.period {
            return bad("free-running: feedback_timeout must be shorter than the period");
        }
        if self.spin_tail.is_some_and(|s| s >= self.period) {
            return bad("spin_tail must be shorter than the period");
        }
        if self.node == NodeId::CONTROLLER {
            return bad("the drive node must be 1..=15 (0 is the controller)");
        }
        if self.max_consecutive_lost == 0 {
            return bad("max_consecutive_lost must be at least 1");
        }
        if self.max_coast > Duration::from_secs(1) {
            return bad("max_coast must be at most 1 s");
        }
        if self.telemetry_decimation == 0 {
            return bad("telemetry_decimation must be at least 1");
        }
        if self.telemetry_capacity == 0 || self.command_capacity == 0 {
            return bad("channel capacities must be at least 1");
        }
        if !(self.max_speed_rpm.is_finite() && self.max_speed_rpm > 0.0) {
            return bad("max_speed_rpm must be finite and positive");
        }
        if !(self.nominal_dc_bus_v.is_finite() && (0.0..=6000.0).contains(&self.nominal_dc_bus_v)) {
            return bad("nominal_dc_bus_v must be 0 ..= 6000 V");
        }
        if self.heartbeat_every_periods == 0 {
            return bad("heartbeat_every_periods must be at least 1");
        }
        if !(self.bus_bitrate_bps.is_finite() && self.bus_bitrate_bps > 0.0) {
            return bad("bus_bitrate_bps must be finite and positive");
        }
        if self.telemetry_hold.is_some() && self.mode != RtMode::Lockstep {
            return bad("telemetry_hold is for lockstep only: a real-time loop never waits");
        }
        if self.pace.is_some_and(|p| !(p.is_finite() && p > 0.0)) {
            return bad("pace must be finite and positive (None: as fast as it computes)");
        }
        if self
            .max_acceleration_rpm_s
            .is_some_and(|a| !(a.is_finite() && a > 0.0))
        {
            return bad("max_acceleration_rpm_s must be finite and positive");
        }
        if !(self.quick_stop_decel_rpm_s.is_finite() && self.quick_stop_decel_rpm_s > 0.0) {
            return bad("quick_stop_decel_rpm_s must be finite and positive");
        }
        if !(self.standstill_rpm.is_finite() && self.standstill_rpm > 0.0) {
            return bad("standstill_rpm must be finite and positive");
        }
        if self.standstill_periods == 0 {
            return bad("standstill_periods must be at least 1");
        }
        if self.ack_capacity == 0 {
            return bad("channel capacities must be at least 1");
        }
        if self.status_every_periods == 0 || self.max_bus_error_periods == 0 {
            return bad("status_every_periods and max_bus_error_periods must be at least 1");
        }
        if self.flight_recorder_periods > crate::flight::MAX_FLIGHT_RECORDER_PERIODS {
            return bad("flight_recorder_periods must be at most MAX_FLIGHT_RECORDER_PERIODS");
        }
        if self.drive_heartbeat_timeout < self.period {
            return bad("drive_heartbeat_timeout must be at least one period");
        }
        self.fault_limits.validate().map_err(RtError::Config)?;
        if let Some(cpu) = self.cpu {
            if cpu >= libc::CPU_SETSIZE as usize {
                return bad("cpu index beyond CPU_SETSIZE");
            }
        }
        Ok(())
    }

    /// Period in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        self.period.as_nanos() as u64
    }

    /// Period in seconds.
    pub fn period_s(&self) -> f64 {
        self.period.as_secs_f64()
    }

    /// `drive_heartbeat_timeout` in whole periods: the silence of the
    /// drive after which the loop latches `heartbeat-lost`.
    pub fn drive_heartbeat_timeout_periods(&self) -> u64 {
        whole_periods(self.drive_heartbeat_timeout, self.period)
    }
}

/// How many whole periods of `period` fit in `d` (rounded down): how the
/// loop counts every time limit it is given as a duration.
pub(crate) fn whole_periods(d: Duration, period: Duration) -> u64 {
    u64::try_from(d.as_nanos() / period.as_nanos().max(1)).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_heartbeat_timeout_in_periods_is_whole_periods_of_it() {
        assert_eq!(
            RtConfig::default().drive_heartbeat_timeout_periods(),
            20_000
        );
        let odd = RtConfig {
            drive_heartbeat_timeout: Duration::from_micros(1_070),
            ..RtConfig::default()
        };
        assert_eq!(odd.drive_heartbeat_timeout_periods(), 21);
    }

    #[test]
    fn defaults_are_valid_and_bad_values_are_refused() {
        assert!(RtConfig::default().validate().is_ok());
        assert!(RtConfig::lockstep().validate().is_ok());
        let d = RtConfig::default();
        let bad = [
            RtConfig { priority: 0, ..d },
            RtConfig { priority: 100, ..d },
            RtConfig {
                feedback_timeout: d.period,
                ..d
            },
            RtConfig {
                spin_tail: Some(d.period),
                ..d
            },
            RtConfig {
                node: NodeId::CONTROLLER,
                ..d
            },
            RtConfig {
                telemetry_decimation: 0,
                ..d
            },
            RtConfig {
                max_speed_rpm: f64::NAN,
                ..d
            },
            RtConfig {
                cpu: Some(1 << 20),
                ..d
            },
            RtConfig {
                pace: Some(0.0),
                ..d
            },
            RtConfig {
                max_acceleration_rpm_s: Some(f64::INFINITY),
                ..d
            },
            RtConfig {
                quick_stop_decel_rpm_s: -1.0,
                ..d
            },
            RtConfig {
                drive_heartbeat_timeout: Duration::ZERO,
                ..d
            },
        ];
        for c in bad {
            let e = c.validate().unwrap_err();
            assert_eq!(e.fault_code(), Some(crate::FaultCode::ConfigInvalid));
        }
        let bad_limits = RtConfig {
            fault_limits: crate::FaultLimits {
                dc_bus_min_v: 1000.0,
                ..crate::FaultLimits::default()
            },
            ..d
        };
        assert!(bad_limits.validate().is_err());
        // A long feedback timeout is fine in lockstep.
        let ls = RtConfig {
            feedback_timeout: Duration::from_secs(5),
            ..RtConfig::lockstep()
        };
        assert!(ls.validate().is_ok());
    }
}
