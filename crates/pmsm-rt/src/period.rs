//! One period of the loop, step by step: wake and account, drain commands,
//! move the reference, send, wait, decide, supervise, publish.
//! Allocation-, lock- and log-free.

use crate::config::RtMode;
use crate::loop_core::{Core, Due};
use crate::policy::Event;
use crate::ring::TrySendError;
use crate::state::{on_quick_stop_done, FaultCode, LoopState};
use crate::stats::StopReason;
use crate::status::{BusCounters, LoopStatus};
use crate::supervisor::{OutputSignals, Signals};
use crate::telemetry::Telemetry;
use crate::wire::{Deadline, Wait};
use pmsm_bus::CanBus;
use pmsm_control::{ActuationDelay, DriveOutput};
use pmsm_core::{SensorSample, VoltageVector};
use pmsm_protocol::{Command, Frame, NodeState};

/// Where the loop is on its absolute grid `t_k = t0 + k * period`.
struct Grid {
    t0_ns: u64,
    period_ns: u64,
    /// The period running (skipped periods count).
    k: u64,
    /// Period and time of the last wake-up (for the jitter).
    last_wake: Option<(u64, u64)>,
    /// Two samples of delay: the last Command sent, whose Feedback the
    /// next period steps on.
    due: Option<Due>,
}

/// How period k began.
struct Wake {
    /// t_k, ns on the loop's clock (after skipping missed periods).
    deadline_ns: u64,
    /// How late the loop woke for t_k, ns (0 in lockstep).
    latency_ns: u64,
    /// Whole periods missed before this one (an overrun).
    missed: u64,
}

/// What Command k carried.
struct Sent {
    vector: VoltageVector,
    sequence: u8,
    /// When it left, ns; `None` for a lockstep Command on a bus that
    /// answers inside `send`: nothing travels, so neither its departure
    /// nor a round trip is timed (two clock reads a period less).
    sent_ns: Option<u64>,
}

/// The Feedback this period was due to step on, and what came of it.
struct Awaited {
    /// The period whose Feedback it is (`None`: none due).
    feedback_period: Option<u64>,
    /// `None`: none due.
    wait: Option<Wait>,
}

/// What the period decided.
struct Decided {
    sample: Option<SensorSample>,
    output: Option<DriveOutput>,
}

impl<B: CanBus> Core<'_, B> {
    fn two_sample(&self) -> bool {
        self.controller.config().actuation_delay == ActuationDelay::TwoSample
    }

    fn free_running(&self) -> bool {
        self.config.mode == RtMode::FreeRunning
    }

    /// The periodic body. Per period, one sample of delay: wait for t_k,
    /// drain commands, send (load command,) Command k (, heartbeat), wait
    /// for Feedback k, one controller step, telemetry. Two samples of delay
    /// (the controller's [`ActuationDelay`]): the same, but the step is on
    /// Feedback k-1 (period 0 has none: nothing to step), whose deadline
    /// is `feedback_timeout` after t_k, and its vector goes out with
    /// Command k+1.
    pub(crate) fn periodic(&mut self) {
        let period_ns = self.config.period_ns();
        let mut grid = Grid {
            t0_ns: self.clock.now_ns() + period_ns,
            period_ns,
            k: 0,
            last_wake: None,
            due: None,
        };
        loop {
            let wake = self.wake_and_account(&mut grid);
            self.period = grid.k;
            let missed_after_step = self.bridge_overrun(wake.missed);
            self.drain_commands();
            if self.stop_due() {
                self.unanswered_last = grid.due.map(|d| d.sequence);
                self.publish_status();
                return;
            }
            self.move_reference();
            let sent = self.send_period(grid.k);
            let awaited = self.wait(&mut grid, &wake, &sent);
            let decided = self.decide(awaited.wait, &sent);
            if missed_after_step > 0 {
                self.handle_event(
                    Event::Missed {
                        periods: missed_after_step,
                    },
                    VoltageVector::V0,
                );
            }
            self.supervise();
            self.publish(grid.k, &sent, &wake, awaited.feedback_period, decided);
            grid.k += 1;
        }
    }

    /// Sleeps until t_k (free-running) and accounts the wake-up: latency,
    /// jitter, and an overrun's missed periods, which are skipped (the grid
    /// stays absolute).
    fn wake_and_account(&mut self, grid: &mut Grid) -> Wake {
        let deadline_ns = grid.t0_ns + grid.k * grid.period_ns;
        if !self.free_running() {
            return self.wake_paced(grid, deadline_ns);
        }
        let spin_ns = self.config.spin_tail.map_or(0, |d| d.as_nanos() as u64);
        let woke = self.clock.sleep_until(deadline_ns, spin_ns);
        let mut latency_ns = woke - deadline_ns;
        self.stats.wake_latency.record(latency_ns);
        if let Some((prev_k, prev_woke)) = grid.last_wake {
            let expected = (grid.k - prev_k) * grid.period_ns;
            self.stats
                .period_jitter
                .record((woke - prev_woke).abs_diff(expected));
        }
        let mut missed = 0;
        if latency_ns >= grid.period_ns {
            missed = latency_ns / grid.period_ns;
            self.stats.overruns += 1;
            self.overrun_now = true;
            self.stats.missed_periods += missed;
            grid.k += missed;
            latency_ns -= missed * grid.period_ns;
        }
        grid.last_wake = Some((grid.k, woke));
        Wake {
            deadline_ns: deadline_ns + missed * grid.period_ns,
            latency_ns,
            missed,
        }
    }

    /// Lockstep: with a pace, sleeps until period k's time on the paced grid
    /// `t0 + k * period / pace`; a late period starts at once (nothing is
    /// skipped: the drive advances one period per Command) and its lag is
    /// recorded. Without a pace, starts at once.
    fn wake_paced(&mut self, grid: &Grid, unpaced_deadline_ns: u64) -> Wake {
        let Some(pace) = self.config.pace else {
            if self.bus_closed {
                // Nothing answers on a closed bus: a period per period
                // instead of a spin.
                let now = self.clock.now_ns();
                self.clock.sleep_until(now + grid.period_ns, 0);
            }
            return Wake {
                deadline_ns: unpaced_deadline_ns,
                latency_ns: 0,
                missed: 0,
            };
        };
        let offset_ns = (grid.k as f64 * grid.period_ns as f64 / pace) as u64;
        let deadline_ns = grid.t0_ns + offset_ns;
        let woke = self.clock.sleep_until(deadline_ns, 0);
        let latency_ns = woke.saturating_sub(deadline_ns);
        self.stats.wake_latency.record(latency_ns);
        self.lag_ns = latency_ns;
        self.stats.max_lag_ns = self.stats.max_lag_ns.max(latency_ns);
        Wake {
            deadline_ns,
            latency_ns,
            missed: 0,
        }
    }

    /// Moves the speed reference towards its set-point at its rate (a step
    /// without one) while the gates are on, and ends a quick stop once its
    /// reference is at zero and the motor at standstill.
    fn move_reference(&mut self) {
        if !self.state.gates_on() {
            self.reference.slope_rpm_s = 0.0;
            return;
        }
        let r = &mut self.reference;
        let delta = r.setpoint_rpm - r.now_rpm;
        let period_s = self.period_s;
        match r.rate_rpm_s {
            Some(rate) if delta.abs() > rate * period_s => {
                r.now_rpm += (rate * period_s).copysign(delta);
                r.slope_rpm_s = rate.copysign(delta);
            }
            Some(_) => {
                r.slope_rpm_s = delta / period_s;
                r.now_rpm = r.setpoint_rpm;
            }
            None => {
                r.slope_rpm_s = 0.0;
                r.now_rpm = r.setpoint_rpm;
            }
        }
        if self.state == LoopState::QuickStop && self.reference.now_rpm == 0.0 {
            self.reference.slope_rpm_s = 0.0;
            let omega_rad_s = self.controller.last_output().omega_est_rad_s;
            if self.standstill.observe(omega_rad_s) {
                self.set_state(on_quick_stop_done(self.state));
            }
        }
    }

    /// An overrun skipped `missed` periods: no Command went out, the drive
    /// let the last vector expire and turned its gates off
    /// (docs/protocol.md, "Watchdog and safe state"), and the last decision
    /// is stale. One sample of delay: the policy bridges them now. Two: the
    /// due Feedback is older than them, so they are bridged after the step
    /// on it; returns how many.
    fn bridge_overrun(&mut self, missed: u64) -> u64 {
        if missed == 0 {
            return 0;
        }
        if self.two_sample() {
            self.next_vector = VoltageVector::V0;
            return missed;
        }
        self.handle_event(Event::Missed { periods: missed }, VoltageVector::V0);
        0
    }

    /// The period limit or a stop asked for ends the loop before Command k.
    fn stop_due(&mut self) -> bool {
        if self
            .config
            .max_periods
            .is_some_and(|n| self.stats.periods >= n)
        {
            self.stop.get_or_insert(StopReason::PeriodLimit);
        }
        self.stop.is_some()
    }

    /// The fault supervisor's period (docs/faults.md): this period's
    /// signals to [`crate::Supervisor::check`], its active set and
    /// warnings recorded, a trip on each active fault (the policy's lost
    /// feedback trips in the step itself; the drive's watchdog trips are
    /// events of its DriveStatus).
    fn supervise(&mut self) {
        self.take_bus_events();
        let timeout_periods = self.drive_heartbeat_timeout_periods;
        if std::mem::take(&mut self.health.bus_error) {
            self.health.bus_error_periods += 1;
        } else {
            self.health.bus_error_periods = 0;
        }
        if std::mem::take(&mut self.health.tx_full) {
            self.health.tx_full_periods += 1;
        } else {
            self.health.tx_full_periods = 0;
        }
        let output = self.period_output.map(|o| OutputSignals {
            speed_rpm: pmsm_core::units::rad_s_to_rpm(o.omega_est_rad_s),
            torque_nm: o.torque_est_nm,
            torque_ref_nm: o.torque_ref_nm,
            flux_wb: o.flux_est_wb,
            omega_e_rad_s: o.omega_est_rad_s * self.controller.config().motor.np(),
        });
        let signals = Signals {
            gates_on: self.state.gates_on(),
            dc_bus_v: self.dc_bus_v,
            currents_a: self.period_sample.map(|s| (s.i_a_a, s.i_b_a)),
            output,
            speed_ref_rpm: self.reference.now_rpm,
            setpoint_at_limit: self.reference.setpoint_rpm.abs() >= self.config.max_speed_rpm,
            torque_limit_nm: self.controller.speed_controller().limit().max_nm,
            overrun: std::mem::take(&mut self.overrun_now),
            periods_since_command: self.period.saturating_sub(self.last_command_period),
            consecutive_lost: self.recovery.consecutive_lost(),
            heartbeat_silent: self
                .period
                .saturating_sub(self.health.last_heartbeat_period)
                > timeout_periods,
            bus_error_periods: self.health.bus_error_periods,
            tx_full_periods: self.health.tx_full_periods,
            interface_down: self.health.interface_down,
            bus_off: self.health.bus_off,
            error_passive: self.health.error_passive,
            bus_closed: self.stop == Some(StopReason::BusClosed) || self.bus_closed,
            drive_hardware: self.health.drive_hardware,
        };
        let found = self.supervisor.check(&signals);
        self.faults.active = found.active;
        self.faults.warnings = found.warnings;
        if let Some(code) = self.health.pending_trip.take() {
            self.trip(code);
        }
        if std::mem::take(&mut self.health.drive_restarted) {
            self.trip(FaultCode::DriveRestarted);
            // A drive that restarted is no gap in its Feedbacks the loop
            // may leave by itself (`auto_reenable`): a clear must.
            if self.state == LoopState::Fault(FaultCode::LostFeedback) {
                self.set_state(LoopState::Fault(FaultCode::DriveRestarted));
            }
        }
        for code in found.active.iter() {
            // A lost-feedback run is the policy's to trip (while the gates
            // are on), and its fault is left by itself with auto_reenable.
            if code != FaultCode::LostFeedback {
                self.trip(code);
            }
        }
    }

    /// Sends the due load command, Command k (enabled while running, else
    /// with enable = 0: the drive turns its gates off) and, every
    /// `heartbeat_every_periods`, the heartbeat.
    fn send_period(&mut self, k: u64) -> Sent {
        self.send_due_load(k);
        let enabled = self.state.gates_on();
        let vector = if enabled {
            self.next_vector
        } else {
            VoltageVector::V0
        };
        let sequence = self.command_sequence;
        let mut command = Command::new(vector, enabled, sequence);
        // After a clear, and with auto_reenable while running (the loop's
        // own recovery answers the drive's watchdog trip), the Command
        // asks the drive to clear its latched faults.
        if self.fault_reset_periods > 0 || (self.config.auto_reenable && enabled) {
            self.fault_reset_periods = self.fault_reset_periods.saturating_sub(1);
            command = command.with_fault_reset();
        }
        self.guard.sent(sequence, vector, enabled);
        let sent_ns = self.times_round_trips.then(|| self.clock.now_ns());
        self.send(Frame::Command(command), self.node());
        if self.heartbeat_due.at(k) {
            self.send_heartbeat(NodeState::Operational);
        }
        self.stats.periods += 1;
        self.command_sequence = sequence.wrapping_add(1);
        Sent {
            vector,
            sequence,
            sent_ns,
        }
    }

    /// Waits for the Feedback this period steps on: Feedback k (one sample
    /// of delay; its deadline runs from Command k's departure: the drive's
    /// answer time does not shrink because the loop woke late) or Feedback
    /// k-1 (two; deadline `feedback_timeout` after t_k, after Command k's
    /// departure in lockstep, where t_k means nothing).
    fn wait(&mut self, grid: &mut Grid, wake: &Wake, sent: &Sent) -> Awaited {
        let timeout_ns = self.config.feedback_timeout.as_nanos() as u64;
        if !self.two_sample() {
            let deadline = Deadline::after(sent.sent_ns, timeout_ns);
            let w = self.wait_feedback(sent.sequence, deadline, sent.sent_ns, None);
            return Awaited {
                feedback_period: Some(grid.k),
                wait: Some(w),
            };
        }
        let this = Due {
            period: grid.k,
            sequence: sent.sequence,
            sent_ns: sent.sent_ns,
        };
        let Some(due) = grid.due.replace(this) else {
            // Period 0: no Command before this one, nothing to step on.
            self.stats.no_feedback_due += 1;
            return Awaited {
                feedback_period: None,
                wait: None,
            };
        };
        let from = if self.free_running() {
            Some(wake.deadline_ns)
        } else {
            sent.sent_ns
        };
        let w = self.take_due_feedback(due, Deadline::after(from, timeout_ns), sent.sequence);
        Awaited {
            feedback_period: Some(due.period),
            wait: Some(w),
        }
    }

    /// Hands what the wait gave to the recovery policy (a step on the
    /// sample, on the model, a coast, a trip ...).
    fn decide(&mut self, wait: Option<Wait>, sent: &Sent) -> Decided {
        let decided = self.decide_on(wait, sent);
        self.period_sample = decided.sample;
        self.period_output = decided.output;
        decided
    }

    fn decide_on(&mut self, wait: Option<Wait>, sent: &Sent) -> Decided {
        match wait {
            None => Decided {
                sample: None,
                output: None,
            },
            Some(Wait::Feedback(fb)) => {
                // Its fault and enabled bits were judged against the Command
                // it answers when it arrived (wire.rs: codes 23 and 24).
                let sample = fb.to_sample(self.dc_bus_v);
                let output = self.handle_event(Event::Feedback(sample), sent.vector);
                // Only a Hold (gates off) gives no output on a Feedback.
                if output.is_none() {
                    self.stats.held_with_gates_off += 1;
                }
                Decided {
                    sample: Some(sample),
                    output,
                }
            }
            Some(Wait::Closed) => {
                self.on_bus_closed();
                Decided {
                    sample: None,
                    output: None,
                }
            }
            Some(Wait::Lost) => {
                self.stats.lost_feedback += 1;
                let output = self.handle_event(Event::Lost, sent.vector);
                self.stats.max_consecutive_lost = self
                    .stats
                    .max_consecutive_lost
                    .max(self.recovery.consecutive_lost());
                Decided {
                    sample: None,
                    output,
                }
            }
        }
    }

    /// Telemetry of every `telemetry_decimation`-th period by `try_send`
    /// (a full ring drops it, counted, unless `telemetry_hold` lets a
    /// lockstep loop wait for room), and the period count for the handle.
    fn publish(
        &mut self,
        k: u64,
        sent: &Sent,
        wake: &Wake,
        feedback_period: Option<u64>,
        decided: Decided,
    ) {
        self.record_flight(
            k,
            sent.vector,
            wake.latency_ns,
            feedback_period,
            &decided.sample,
            &decided.output,
        );
        if self.telemetry_due.at(k) {
            let t = Telemetry {
                period: k,
                time_s: k as f64 * self.period_s,
                sequence: sent.sequence,
                vector_sent: sent.vector,
                feedback_period,
                sample: decided.sample,
                output: decided.output,
                speed_setpoint_rpm: self.reference.setpoint_rpm,
                speed_ref_rpm: self.reference.now_rpm,
                load_measured_nm: self.load_measured_nm,
                wake_latency_ns: wake.latency_ns,
                state: self.state,
                last_applied_id: self.last_applied_id,
                active_faults: self.faults.active,
                latched_faults: self.faults.latched,
                warnings: self.faults.warnings,
                first_fault: self.faults.first,
            };
            let sent = match self.telemetry.try_send(t) {
                Ok(()) => true,
                // Lockstep with a hold: no deadline is missed by waiting.
                Err(TrySendError::Full(t)) => self
                    .config
                    .telemetry_hold
                    .is_some_and(|hold| self.telemetry.send_timeout(t, hold).is_ok()),
                Err(TrySendError::Disconnected(_)) => false,
            };
            if sent {
                self.stats.telemetry_sent += 1
            } else {
                self.stats.telemetry_dropped += 1
            }
        }
        self.board.store_periods(self.stats.periods);
        if self.status_due.at(k) {
            self.publish_status();
        }
    }

    /// The status snapshot for readers on other threads (a seqlock: no
    /// lock, no allocation), with the latency percentiles of every wake-up
    /// so far (one bounded pass over the histogram's groups, here between
    /// two records, so never a mix of two moments).
    pub(crate) fn publish_status(&mut self) {
        let wake_latency = self.stats.wake_latency.percentiles();
        let last = self.controller.last_output();
        let s = &self.stats;
        let status = LoopStatus {
            period: self.period,
            periods: s.periods,
            overruns: s.overruns,
            missed_periods: s.missed_periods,
            lost_feedback: s.lost_feedback,
            late_feedback: s.late_feedback,
            bad_frames: s.bad_frames,
            frames: s.frame_counters(),
            bus_errors: s.bus_errors,
            send_failures: s.send_failures,
            telemetry_dropped: s.telemetry_dropped,
            acks_dropped: s.acks_dropped,
            steps_on_model: s.steps_on_model,
            coasted_unpowered_periods: s.coasted_unpowered_periods,
            controller_resyncs: s.controller_resyncs,
            fault_trips: s.fault_trips,
            controller_steps: s.controller_steps,
            no_feedback_due: s.no_feedback_due,
            held_with_gates_off: s.held_with_gates_off,
            state: self.state,
            last_applied_id: self.last_applied_id,
            last_refused_id: self.last_refused.map_or(0, |(id, _)| id),
            last_refusal: self.last_refused.map(|(_, r)| r),
            speed_setpoint_rpm: self.reference.setpoint_rpm,
            speed_ref_rpm: self.reference.now_rpm,
            speed_rpm: pmsm_core::units::rad_s_to_rpm(last.omega_est_rad_s),
            torque_ref_nm: last.torque_ref_nm,
            load_measured_nm: self.load_measured_nm,
            controller: self.controller.speed_controller().kind(),
            wake_latency,
            lag_ns: self.lag_ns,
            max_lag_ns: s.max_lag_ns,
            bus: BusCounters::from(&self.bus.stats()),
            active_faults: self.faults.active,
            latched_faults: self.faults.latched,
            warnings: self.faults.warnings,
            first_fault: self.faults.first,
        };
        self.board.publish(&status);
    }
}
