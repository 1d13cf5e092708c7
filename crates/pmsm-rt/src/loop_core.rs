//! What the loop thread owns, and the hand-over from commands, the
//! recovery policy and the state machine to the controller, the counters
//! and the state.

use crate::cadence::Every;
use crate::clock::MonoClock;
use crate::command::{Ack, CommandId, Envelope, Outcome, RtCommand, MAX_COMMANDS_PER_PERIOD};
use crate::config::{RtConfig, RtMode};
use crate::flight::FlightRing;
use crate::policy::{Action, Event, PolicyLimits, Recovery};
use crate::ring::RingSender;
use crate::standstill::Standstill;
use crate::state::{on_command, on_trip, DriveCommand, FaultCode, LoopState, Refusal};
use crate::stats::{LoopStats, StopReason};
use crate::status::StatusBoard;
use crate::supervisor::{FaultRecord, FaultSet, FaultSnapshot, FirstFault, Supervisor};
use crate::telemetry::Telemetry;
use pmsm_bus::CanBus;
use pmsm_control::{DriveController, DriveOutput, SpeedReference};
use pmsm_core::scaling::{dc_bus_from_raw, dc_bus_to_raw};
use pmsm_core::units::rpm_to_rad_s;
use pmsm_core::{SensorSample, VoltageVector};
use pmsm_protocol::{Feedback, NodeId};

/// Commands that carry the drive's fault reset after a clear: enough for
/// one to get through a lossy bus.
pub(crate) const FAULT_RESET_COMMANDS: u32 = 20;

/// A load command waiting for its period.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PendingLoad {
    pub(crate) torque_nm: f64,
    pub(crate) rise_time_ms: u16,
    pub(crate) at_period: Option<u64>,
    pub(crate) instant: pmsm_protocol::LoadInstant,
}

/// The Command whose Feedback the loop steps on next (two-sample schedule).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Due {
    pub(crate) period: u64,
    pub(crate) sequence: u8,
    /// When it left (`None`: not timed, see `Sent::sent_ns`).
    pub(crate) sent_ns: Option<u64>,
}

/// The speed reference and where it is going.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Reference {
    /// What was asked, rpm.
    pub(crate) setpoint_rpm: f64,
    /// Where the reference is, rpm.
    pub(crate) now_rpm: f64,
    /// How fast it moves there, rpm/s (`None`: a step).
    pub(crate) rate_rpm_s: Option<f64>,
    /// How fast it moved this period, rpm/s (fed forward).
    pub(crate) slope_rpm_s: f64,
}

/// What the loop has seen of the drive's health between periods.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Health {
    /// The period of the last drive heartbeat.
    pub(crate) last_heartbeat_period: u64,
    /// The counter of the drive's last heartbeat (a lower one is a drive
    /// that started again).
    pub(crate) drive_heartbeat_counter: Option<u16>,
    /// The drive's watchdog-trip count of its last DriveStatus.
    pub(crate) drive_watchdog_trips: Option<u8>,
    /// A fault the frames of this period showed.
    pub(crate) pending_trip: Option<FaultCode>,
    /// This period had a bus error (receive error, refused send).
    pub(crate) bus_error: bool,
    /// Periods in a row with a bus error.
    pub(crate) bus_error_periods: u32,
    /// This period had a send refused with a full transmit queue.
    pub(crate) tx_full: bool,
    /// Periods in a row with a refused send.
    pub(crate) tx_full_periods: u32,
    /// The last send or receive said the interface is down (ENETDOWN);
    /// cleared by the next frame that goes through.
    pub(crate) interface_down: bool,
    /// The CAN controller is bus-off (cleared when traffic flows again).
    pub(crate) bus_off: bool,
    /// The CAN controller is error-passive.
    pub(crate) error_passive: bool,
    /// The drive's last DriveStatus has a hardware fault flag set.
    pub(crate) drive_hardware: bool,
    /// The drive restarted under a loop that was not disabled (a trip at
    /// the end of the period, beside any other).
    pub(crate) drive_restarted: bool,
}

/// Everything the periodic body touches, owned by the loop thread.
pub(crate) struct Core<'m, B: CanBus> {
    pub(crate) config: RtConfig,
    pub(crate) bus: B,
    pub(crate) controller: DriveController,
    pub(crate) commands: rtrb::Consumer<Envelope>,
    pub(crate) telemetry: RingSender<Telemetry>,
    pub(crate) acks: RingSender<Ack>,
    pub(crate) board: &'m StatusBoard,
    /// The flight recorder's ring (one sample per period).
    pub(crate) flight: &'m FlightRing,
    pub(crate) clock: MonoClock,
    pub(crate) stats: LoopStats,
    pub(crate) state: LoopState,
    pub(crate) recovery: Recovery,
    pub(crate) reference: Reference,
    /// Ends a quick stop once the motor has stopped.
    pub(crate) standstill: Standstill,
    /// What the next Command carries while running.
    pub(crate) next_vector: VoltageVector,
    /// The period running.
    pub(crate) period: u64,
    pub(crate) health: Health,
    pub(crate) last_applied_id: CommandId,
    pub(crate) last_refused: Option<(CommandId, Refusal)>,
    /// Paced lockstep: how far behind its grid this period started, ns.
    pub(crate) lag_ns: u64,
    pub(crate) dc_bus_v: f64,
    pub(crate) load_measured_nm: f64,
    pub(crate) pending_load: Option<PendingLoad>,
    pub(crate) load_sequence: u8,
    pub(crate) command_sequence: u8,
    pub(crate) heartbeat_counter: u16,
    /// The run id of this loop's run (never 0), in its heartbeats.
    pub(crate) run_id: u16,
    pub(crate) stop: Option<StopReason>,
    /// Two-sample schedule: a Feedback that answered the Command just sent
    /// and arrived while the loop still waited for the previous one; it is
    /// the one due next period.
    pub(crate) early_feedback: Option<Feedback>,
    /// Two-sample schedule, after the last period: the sequence of the
    /// last Command, whose Feedback no period steps on (not late).
    pub(crate) unanswered_last: Option<u8>,
    pub(crate) supervisor: Supervisor,
    /// Active, latched, warnings and the first fault (status, telemetry).
    pub(crate) faults: FaultRecord,
    /// This period's Feedback sample and controller output (supervision,
    /// the fault snapshot).
    pub(crate) period_sample: Option<SensorSample>,
    pub(crate) period_output: Option<DriveOutput>,
    /// The period of the last client command.
    pub(crate) last_command_period: u64,
    /// This period woke a whole period late or more.
    pub(crate) overrun_now: bool,
    /// Commands still to carry the drive's fault reset after a clear.
    pub(crate) fault_reset_periods: u32,
    /// The bus was closed and the loop stays up (`end_on_bus_closed` off).
    pub(crate) bus_closed: bool,
    /// What was sent and accepted, to judge the drive's frames by.
    pub(crate) guard: crate::frame_check::FrameGuard,
    /// The periods of a heartbeat, a telemetry sample, a status snapshot.
    pub(crate) heartbeat_due: Every,
    pub(crate) telemetry_due: Every,
    pub(crate) status_due: Every,
    /// `drive_heartbeat_timeout` in whole periods.
    pub(crate) drive_heartbeat_timeout_periods: u64,
    /// The period, s (`config.period_s()`, kept: a division each call).
    pub(crate) period_s: f64,
    /// Whether the loop times each Command's departure and its round trip:
    /// not in lockstep on a bus that answers inside `send` (nothing
    /// travels). Fixed for the loop's life.
    pub(crate) times_round_trips: bool,
}

/// The channels and the status board the loop talks through.
pub(crate) struct Channels<'m> {
    pub(crate) commands: rtrb::Consumer<Envelope>,
    pub(crate) telemetry: RingSender<Telemetry>,
    pub(crate) acks: RingSender<Ack>,
    pub(crate) board: &'m StatusBoard,
    pub(crate) flight: &'m FlightRing,
}

impl<'m, B: CanBus> Core<'m, B> {
    pub(crate) fn new(
        config: RtConfig,
        bus: B,
        controller: DriveController,
        channels: Channels<'m>,
    ) -> Self {
        let times_round_trips = !(config.mode == RtMode::Lockstep && bus.answers_inline());
        Core {
            dc_bus_v: dc_bus_from_raw(dc_bus_to_raw(config.nominal_dc_bus_v)),
            recovery: Recovery::new(PolicyLimits::of(&config)),
            bus,
            controller,
            commands: channels.commands,
            telemetry: channels.telemetry,
            acks: channels.acks,
            board: channels.board,
            flight: channels.flight,
            clock: MonoClock::new(),
            stats: LoopStats::for_loop(
                config.mode == crate::config::RtMode::FreeRunning || config.pace.is_some(),
                times_round_trips,
            ),
            state: LoopState::Disabled,
            reference: Reference::default(),
            standstill: Standstill::new(config.standstill_rpm, config.standstill_periods),
            next_vector: VoltageVector::V0,
            period: 0,
            health: Health::default(),
            last_applied_id: 0,
            last_refused: None,
            lag_ns: 0,
            load_measured_nm: 0.0,
            pending_load: None,
            load_sequence: 0,
            command_sequence: 0,
            heartbeat_counter: 0,
            run_id: config
                .run_id
                .map_or_else(crate::wire::draw_run_id, |id| id.get()),
            stop: None,
            early_feedback: None,
            unanswered_last: None,
            config,
            supervisor: Supervisor::new(
                config.fault_limits,
                config.period,
                config.max_consecutive_lost,
                config.max_bus_error_periods,
            ),
            faults: FaultRecord::default(),
            period_sample: None,
            period_output: None,
            last_command_period: 0,
            overrun_now: false,
            fault_reset_periods: 0,
            bus_closed: false,
            guard: crate::frame_check::FrameGuard::new(),
            heartbeat_due: Every::new(config.heartbeat_every_periods),
            telemetry_due: Every::new(config.telemetry_decimation),
            status_due: Every::new(config.status_every_periods),
            drive_heartbeat_timeout_periods: config.drive_heartbeat_timeout_periods(),
            period_s: config.period_s(),
            times_round_trips,
        }
    }

    pub(crate) fn node(&self) -> NodeId {
        self.config.node
    }

    pub(crate) fn set_state(&mut self, s: LoopState) {
        if s == self.state {
            return;
        }
        if s.fault().is_some() {
            self.stats.fault_trips += 1;
        }
        self.state = s;
        self.board.store_state(s);
    }

    /// Trips into Fault with `code` (the first fault is kept, with the
    /// signals of this period; every code is latched).
    pub(crate) fn trip(&mut self, code: FaultCode) {
        self.faults.latched.insert(code);
        if self.faults.first.is_none() {
            self.faults.first = Some(FirstFault {
                code,
                snapshot: self.snapshot(),
            });
        }
        self.set_state(on_trip(self.state, code));
    }

    /// The signals now, for the fault record.
    fn snapshot(&self) -> FaultSnapshot {
        let out = self.period_output.unwrap_or(*self.controller.last_output());
        let (i_a_a, i_b_a) = self
            .period_sample
            .map_or((f64::NAN, f64::NAN), |s| (s.i_a_a, s.i_b_a));
        FaultSnapshot {
            period: self.period,
            speed_rpm: pmsm_core::units::rad_s_to_rpm(out.omega_est_rad_s),
            speed_ref_rpm: self.reference.now_rpm,
            i_a_a,
            i_b_a,
            torque_nm: out.torque_est_nm,
            torque_ref_nm: out.torque_ref_nm,
            flux_wb: out.flux_est_wb,
            dc_bus_v: self.dc_bus_v,
        }
    }

    /// The reference as the controller takes it, with its slope fed
    /// forward.
    fn speed_reference(&self) -> SpeedReference {
        SpeedReference {
            omega_ref_rad_s: rpm_to_rad_s(self.reference.now_rpm),
            omega_ref_dot_rad_s2: rpm_to_rad_s(self.reference.slope_rpm_s),
        }
    }

    /// Asks the recovery policy about `event` and carries out its decision:
    /// the controller's action (`sent`: what the Command carrying its last
    /// decision really carried), the next Command's vector, the counters,
    /// the state. Returns the controller's output if it decided a vector.
    pub(crate) fn handle_event(
        &mut self,
        event: Event,
        sent: VoltageVector,
    ) -> Option<DriveOutput> {
        let decision = self.recovery.decide(self.state, event);
        let reference = self.speed_reference();
        let output = decision
            .action
            .apply(&mut self.controller, sent, &reference);
        self.next_vector = decision
            .action
            .next_vector(output.as_ref(), self.next_vector);
        self.stats.count(&decision);
        if matches!(decision.action, Action::Reenable { .. }) {
            // auto_reenable left the lost-feedback fault by itself.
            self.faults.latched = FaultSet::EMPTY;
            self.faults.first = None;
        }
        self.set_state(decision.state_after(self.state));
        output
    }

    /// Takes at most MAX_COMMANDS_PER_PERIOD commands, without blocking,
    /// and acknowledges each one that carries an id.
    pub(crate) fn drain_commands(&mut self) {
        for _ in 0..MAX_COMMANDS_PER_PERIOD {
            let Ok(envelope) = self.commands.pop() else {
                // Empty. Every commander gone: nothing can come any more
                // (what they queued was taken first).
                if self.commands.is_abandoned() {
                    self.stop.get_or_insert(StopReason::CommandChannelClosed);
                }
                return;
            };
            self.stats.commands_received += 1;
            self.last_command_period = self.period;
            let id = envelope.id;
            let outcome = match self.apply(envelope.command) {
                Ok(()) => Outcome::Applied,
                Err(refusal) => Outcome::Refused(refusal),
            };
            // Commands without an id leave the record alone.
            if id != 0 {
                match outcome {
                    Outcome::Applied => self.last_applied_id = id,
                    Outcome::Refused(refusal) => self.last_refused = Some((id, refusal)),
                }
            }
            self.acknowledge(id, outcome);
        }
    }

    fn apply(&mut self, command: RtCommand) -> Result<(), Refusal> {
        match command {
            RtCommand::SetSpeed {
                speed_rpm,
                ramp_rpm_s,
            } => {
                if self.state == LoopState::QuickStop {
                    return Err(Refusal::QuickStopActive);
                }
                self.reference.setpoint_rpm = speed_rpm;
                self.reference.rate_rpm_s = ramp_rpm_s.or(self.config.max_acceleration_rpm_s);
            }
            RtCommand::LoadStep {
                torque_nm,
                rise_time_ms,
                at_period,
                instant,
            } => {
                self.pending_load = Some(PendingLoad {
                    torque_nm,
                    rise_time_ms,
                    at_period,
                    instant,
                })
            }
            RtCommand::Drive(c) => self.apply_drive_command(c)?,
            RtCommand::SwitchController(next) => {
                // The old controller holds no heap: dropping it frees nothing.
                let _old = self.controller.switch_speed_controller(next);
            }
            RtCommand::Stop => {
                self.stop.get_or_insert(StopReason::StopCommand);
            }
        }
        Ok(())
    }

    /// The state machine's answer to `command`; enabling a stopped drive
    /// goes through the recovery policy (a fresh start), a quick stop
    /// sends the reference to zero at the quick-stop deceleration.
    fn apply_drive_command(&mut self, command: DriveCommand) -> Result<(), Refusal> {
        // The drive's own faults do not block a clear: the clear sends the
        // drive its reset, and the drive keeps them while their cause stays.
        let mut blocking = self.faults.active;
        blocking.0 &= !FaultCode::DriveHardware.bit();
        let next = on_command(self.state, command, blocking.first())?;
        if command == DriveCommand::ClearFaults && self.state.fault().is_some() {
            // The drive's own latched faults are cleared by the reset bit
            // of the next Commands (its cause gone, else it reports again).
            self.faults.latched = FaultSet::EMPTY;
            self.faults.first = None;
            self.fault_reset_periods = FAULT_RESET_COMMANDS;
            self.health.drive_hardware = false;
        }
        if next.gates_on() && !self.state.gates_on() {
            self.handle_event(Event::Enable, VoltageVector::V0);
        }
        if next == LoopState::QuickStop && self.state != LoopState::QuickStop {
            self.reference.setpoint_rpm = 0.0;
            self.reference.rate_rpm_s = Some(self.config.quick_stop_decel_rpm_s);
            self.standstill.restart();
        }
        self.set_state(next);
        Ok(())
    }

    /// Reports a command's outcome (ids other than 0), without blocking:
    /// a full ack channel drops the ack (counted).
    fn acknowledge(&mut self, id: CommandId, outcome: Outcome) {
        if id == 0 {
            return;
        }
        let ack = Ack {
            id,
            period: self.period,
            outcome,
        };
        if self.acks.try_send(ack).is_err() {
            self.stats.acks_dropped += 1;
        }
    }
}
