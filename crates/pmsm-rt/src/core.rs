//! What the loop thread owns, and the hand-over from the policy's
//! decisions to the controller, the counters and the state.

use crate::clock::MonoClock;
use crate::command::{RtCommand, MAX_COMMANDS_PER_PERIOD};
use crate::config::RtConfig;
use crate::policy::{Event, PolicyLimits, Recovery};
use crate::run::Monitor;
use crate::stats::{LoopStats, StopReason};
use crate::telemetry::{LoopState, Telemetry};
use crossbeam_channel::{Receiver, Sender, TryRecvError};
use pmsm_bus::CanBus;
use pmsm_control::{DriveController, DriveOutput, SpeedReference};
use pmsm_core::scaling::{dc_bus_from_raw, dc_bus_to_raw};
use pmsm_core::units::rpm_to_rad_s;
use pmsm_core::VoltageVector;
use pmsm_protocol::{Feedback, NodeId};

/// A load command waiting for its period.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PendingLoad {
    pub(crate) torque_nm: f64,
    pub(crate) rise_time_ms: u16,
    pub(crate) at_period: Option<u64>,
}

/// The Command whose Feedback the loop steps on next (two-sample schedule).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Due {
    pub(crate) period: u64,
    pub(crate) sequence: u8,
    pub(crate) sent_ns: u64,
}

/// Everything the periodic body touches, owned by the loop thread.
pub(crate) struct Core<'m, B: CanBus> {
    pub(crate) config: RtConfig,
    pub(crate) bus: B,
    pub(crate) controller: DriveController,
    pub(crate) commands: Receiver<RtCommand>,
    pub(crate) telemetry: Sender<Telemetry>,
    pub(crate) monitor: &'m Monitor,
    pub(crate) clock: MonoClock,
    pub(crate) stats: LoopStats,
    pub(crate) state: LoopState,
    pub(crate) recovery: Recovery,
    pub(crate) speed_ref_rpm: f64,
    /// What the next Command carries while running.
    pub(crate) next_vector: VoltageVector,
    pub(crate) dc_bus_v: f64,
    pub(crate) load_measured_nm: f64,
    pub(crate) pending_load: Option<PendingLoad>,
    pub(crate) load_sequence: u8,
    pub(crate) command_sequence: u8,
    pub(crate) heartbeat_counter: u32,
    pub(crate) stop: Option<StopReason>,
    /// Two-sample schedule: a Feedback that answered the Command just sent
    /// and arrived while the loop still waited for the previous one; it is
    /// the one due next period.
    pub(crate) early_feedback: Option<Feedback>,
    /// Two-sample schedule, after the last period: the sequence of the
    /// last Command, whose Feedback no period steps on (not late).
    pub(crate) unanswered_last: Option<u8>,
}

impl<'m, B: CanBus> Core<'m, B> {
    pub(crate) fn new(
        config: RtConfig,
        bus: B,
        controller: DriveController,
        commands: Receiver<RtCommand>,
        telemetry: Sender<Telemetry>,
        monitor: &'m Monitor,
    ) -> Self {
        let limits = PolicyLimits::of(&config);
        Core {
            dc_bus_v: dc_bus_from_raw(dc_bus_to_raw(config.nominal_dc_bus_v)),
            config,
            bus,
            controller,
            commands,
            telemetry,
            monitor,
            clock: MonoClock::new(),
            stats: LoopStats::default(),
            state: LoopState::Disabled,
            recovery: Recovery::new(limits),
            speed_ref_rpm: 0.0,
            next_vector: VoltageVector::V0,
            load_measured_nm: 0.0,
            pending_load: None,
            load_sequence: 0,
            command_sequence: 0,
            heartbeat_counter: 0,
            stop: None,
            early_feedback: None,
            unanswered_last: None,
        }
    }

    pub(crate) fn node(&self) -> NodeId {
        self.config.node
    }

    fn set_state(&mut self, s: LoopState) {
        self.state = s;
        self.monitor.store_state(s);
    }

    /// The set-point as the controller takes it: a step, no feed-forward
    /// of its rate.
    fn speed_reference(&self) -> SpeedReference {
        SpeedReference {
            omega_ref_rad_s: rpm_to_rad_s(self.speed_ref_rpm),
            omega_ref_dot_rad_s2: 0.0,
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
        let state = decision.state_after(self.state);
        if state != self.state {
            self.set_state(state);
        }
        output
    }

    /// Takes at most MAX_COMMANDS_PER_PERIOD commands, without blocking.
    pub(crate) fn drain_commands(&mut self) {
        for _ in 0..MAX_COMMANDS_PER_PERIOD {
            let c = match self.commands.try_recv() {
                Ok(c) => c,
                Err(TryRecvError::Empty) => return,
                Err(TryRecvError::Disconnected) => {
                    self.stop.get_or_insert(StopReason::CommandChannelClosed);
                    return;
                }
            };
            self.stats.commands_received += 1;
            match c {
                RtCommand::SetSpeed { speed_rpm } => self.speed_ref_rpm = speed_rpm,
                RtCommand::LoadStep {
                    torque_nm,
                    rise_time_ms,
                    at_period,
                } => {
                    self.pending_load = Some(PendingLoad {
                        torque_nm,
                        rise_time_ms,
                        at_period,
                    })
                }
                RtCommand::Enable => {
                    self.handle_event(Event::Enable, VoltageVector::V0);
                }
                RtCommand::Disable => {
                    self.handle_event(Event::Disable, VoltageVector::V0);
                }
                RtCommand::Stop => {
                    self.stop.get_or_insert(StopReason::StopCommand);
                }
            }
        }
    }
}
