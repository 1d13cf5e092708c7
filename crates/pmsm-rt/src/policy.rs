//! The loop's recovery policy, in one pure place: what the controller does
//! in a period, given what happened on the wire and the counters.
//!
//! The loop reports each event of a period ([`Event`]: whole periods missed
//! by an overrun, the due Feedback arrived or was lost, an Enable or
//! the drive being enabled) to [`Recovery::decide`], which answers with a
//! [`Decision`]: one [`Action`] for the controller and whether the loop
//! trips into Fault (lost feedback). The drive's states themselves
//! (enable, disable, quick stop, faults) are the state machine's
//! (`crate::state`); the policy decides what the controller does in them. [`Action::apply`] runs the action on
//! a [`DriveController`]; the loop and the closed-loop tests on the plant
//! both go through it, so the tests check what the product does.
//!
//! The rules (docs/realtime.md, "Accounting"):
//! - An overrun of `m` periods: no Command reached the drive, its gates went
//!   off. A running controller that has stepped since its last restart is
//!   coasted unpowered through them and its flux observer restarts; a gap
//!   longer than `max_coast_periods` resyncs it instead.
//! - A lost Feedback while running: the controller steps on the model's
//!   prediction of the sample, for at most `max_coast_periods` losses in a
//!   row; the next loss resyncs it. After `max_consecutive_lost` losses in a
//!   row the loop trips into `Fault(LostFeedback)` (gates off). With
//!   `auto_reenable` the controller is coasted unpowered through that fault
//!   for at most [`MAX_SAFE_COAST_PERIODS`], and the first Feedback that
//!   arrives again re-enables: observers restarted if the whole spell was
//!   coasted, else a resync.
//! - "Running" here is any state with the gates on (Running, QuickStop).
//! - Enabling a stopped drive: a fresh start (the controller is reset if it
//!   has stepped since its last restart).
//! - The next Command carries the action's decision; an action that
//!   changes the controller without deciding (a coast, a resync, an
//!   enable) leaves V0 for it: no Command on a stale decision
//!   ([`Action::next_vector`]).

use crate::config::RtConfig;
use crate::state::{on_trip, FaultCode, LoopState};
use pmsm_control::{DriveController, DriveOutput, SpeedReference};
use pmsm_core::{SensorSample, VoltageVector};

/// Longest lost-feedback fault (gates off) the controller is coasted
/// through with `auto_reenable`: 20 ms. Unpowered, the motor only feels
/// friction and load, which the estimators predict well that long.
pub const MAX_SAFE_COAST_PERIODS: u64 = 400;

/// The bounds the policy works within (from `RtConfig`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PolicyLimits {
    /// Longest gap bridged, in periods: missed periods coasted unpowered,
    /// lost samples stepped on the model in a row (`RtConfig::max_coast`).
    pub max_coast_periods: u64,
    /// Consecutive lost Feedbacks that trip the loop into Fault.
    pub max_consecutive_lost: u32,
    /// Leave a lost-feedback fault by itself on the next Feedback.
    pub auto_reenable: bool,
}

impl PolicyLimits {
    /// The limits `config` sets.
    pub fn of(config: &RtConfig) -> PolicyLimits {
        PolicyLimits {
            max_coast_periods: crate::config::whole_periods(config.max_coast, config.period),
            max_consecutive_lost: config.max_consecutive_lost,
            auto_reenable: config.auto_reenable,
        }
    }
}

/// What happened in a period, as the policy sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// An overrun: `periods` whole periods passed without a Command.
    Missed {
        /// How many.
        periods: u64,
    },
    /// The due Feedback arrived with this sample.
    Feedback(SensorSample),
    /// The due Feedback did not arrive by its deadline.
    Lost,
    /// The drive is enabled from a state with the gates off.
    Enable,
}

/// How the controller restarts before it steps again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// The observers only ([`DriveController::restart_observers`]): the
    /// speed loop keeps its state.
    Observers,
    /// A bumpless restart ([`DriveController::resync`]).
    Resync,
}

/// What the controller does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Nothing (disabled, or nothing worth bridging).
    Hold,
    /// Step on the sample.
    Step(SensorSample),
    /// Leave a lost-feedback fault by itself: restart, then step on the
    /// sample.
    Reenable {
        /// How the controller restarts.
        restart: Restart,
        /// The sample it steps on.
        sample: SensorSample,
    },
    /// Step on the model's prediction of the lost sample
    /// ([`DriveController::step_on_model`]).
    StepOnModel,
    /// Coast unpowered for `periods` (the drive's gates were off), then, if
    /// `restart_flux`, restart the flux observer
    /// ([`DriveController::restart_dtc`]).
    CoastUnpowered {
        /// Periods coasted.
        periods: u64,
        /// Restart the flux observer afterwards.
        restart_flux: bool,
    },
    /// Too long to predict across: a bumpless restart from the next sample.
    Resync,
    /// Enable from a stopped drive; `reset`: reset the controller (it has
    /// state from before the stop).
    Enable {
        /// Reset the controller first.
        reset: bool,
    },
}

/// The policy's answer to one event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// What the controller does.
    pub action: Action,
    /// The loop trips into Fault with this code after this period.
    pub trip: Option<FaultCode>,
}

impl Decision {
    fn only(action: Action) -> Decision {
        Decision { action, trip: None }
    }

    /// The loop's state after this decision.
    pub fn state_after(&self, state: LoopState) -> LoopState {
        if let Some(code) = self.trip {
            return on_trip(state, code);
        }
        match self.action {
            Action::Enable { .. } | Action::Reenable { .. } => LoopState::Running,
            _ => state,
        }
    }
}

impl Action {
    /// Runs the action on `controller`. `sent` is the vector the Command
    /// carrying the last decision really carried
    /// ([`DriveController::record_sent`]). Returns the controller's output
    /// when the action decided a vector. No allocation.
    pub fn apply(
        &self,
        controller: &mut DriveController,
        sent: VoltageVector,
        reference: &SpeedReference,
    ) -> Option<DriveOutput> {
        match *self {
            Action::Hold => None,
            Action::Step(sample) => Some(step(controller, sent, &sample, reference)),
            Action::Reenable { restart, sample } => {
                match restart {
                    Restart::Observers => controller.restart_observers(),
                    Restart::Resync => controller.resync(),
                }
                Some(step(controller, sent, &sample, reference))
            }
            Action::StepOnModel => Some(controller.step_on_model(sent, reference)),
            Action::CoastUnpowered {
                periods,
                restart_flux,
            } => {
                for _ in 0..periods {
                    controller.coast_unpowered();
                }
                if restart_flux {
                    controller.restart_dtc();
                }
                None
            }
            Action::Resync => {
                controller.resync();
                None
            }
            Action::Enable { reset } => {
                if reset {
                    controller.reset();
                }
                None
            }
        }
    }

    /// What the next Command carries after this action, given its
    /// `output` and the vector the next Command would have carried: the
    /// decision if it made one; unchanged after [`Action::Hold`]; else V0
    /// (no Command on a stale decision).
    pub fn next_vector(
        &self,
        output: Option<&DriveOutput>,
        current: VoltageVector,
    ) -> VoltageVector {
        match (output, self) {
            (Some(o), _) => o.vector,
            (None, Action::Hold) => current,
            (None, _) => VoltageVector::V0,
        }
    }
}

/// One step on a sample: the history first learns what the drive got (V0
/// after a loss or while disabled), not what was decided.
fn step(
    controller: &mut DriveController,
    sent: VoltageVector,
    sample: &SensorSample,
    reference: &SpeedReference,
) -> DriveOutput {
    controller.record_sent(sent);
    controller.step(sample, reference)
}

/// The policy's memory between periods.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovery {
    limits: PolicyLimits,
    consecutive_lost: u32,
    /// The controller stepped on a sample since its last reset or resync:
    /// its state is worth bridging a gap with.
    primed: bool,
    /// Periods coasted unpowered in the current lost-feedback fault.
    fault_coasted_periods: u64,
    /// The whole current lost-feedback fault has been coasted through (with
    /// `auto_reenable`): the re-enable needs no resync.
    fault_coasting: bool,
}

impl Recovery {
    /// A policy for a controller that has not stepped yet.
    pub fn new(limits: PolicyLimits) -> Recovery {
        Recovery {
            limits,
            consecutive_lost: 0,
            primed: false,
            fault_coasted_periods: 0,
            fault_coasting: false,
        }
    }

    /// Lost Feedbacks in a row so far.
    pub fn consecutive_lost(&self) -> u32 {
        self.consecutive_lost
    }

    /// The decision for `event` in loop state `state` (the state the
    /// period's Command was sent in).
    pub fn decide(&mut self, state: LoopState, event: Event) -> Decision {
        match event {
            Event::Missed { periods } => Decision::only(self.on_missed(state, periods)),
            Event::Feedback(sample) => Decision::only(self.on_feedback(state, sample)),
            Event::Lost => self.on_lost(state),
            Event::Enable => Decision::only(self.on_enable(state)),
        }
    }

    fn on_missed(&mut self, state: LoopState, periods: u64) -> Action {
        if !state.gates_on() || !self.primed {
            return Action::Hold;
        }
        if periods <= self.limits.max_coast_periods {
            Action::CoastUnpowered {
                periods,
                restart_flux: true,
            }
        } else {
            self.primed = false;
            Action::Resync
        }
    }

    fn on_feedback(&mut self, state: LoopState, sample: SensorSample) -> Action {
        self.consecutive_lost = 0;
        match state {
            s if s.gates_on() => {
                self.primed = true;
                Action::Step(sample)
            }
            LoopState::Fault(FaultCode::LostFeedback) if self.limits.auto_reenable => {
                let restart = if self.fault_coasting {
                    Restart::Observers
                } else {
                    Restart::Resync
                };
                self.fault_coasting = false;
                self.primed = true;
                Action::Reenable { restart, sample }
            }
            _ => Action::Hold,
        }
    }

    fn on_lost(&mut self, state: LoopState) -> Decision {
        self.consecutive_lost = self.consecutive_lost.saturating_add(1);
        let action = match state {
            s if s.gates_on() && self.primed => {
                if u64::from(self.consecutive_lost) <= self.limits.max_coast_periods {
                    Action::StepOnModel
                } else {
                    self.primed = false;
                    Action::Resync
                }
            }
            LoopState::Fault(FaultCode::LostFeedback) if self.fault_coasting => {
                if self.fault_coasted_periods < MAX_SAFE_COAST_PERIODS {
                    self.fault_coasted_periods += 1;
                    Action::CoastUnpowered {
                        periods: 1,
                        restart_flux: false,
                    }
                } else {
                    self.fault_coasting = false;
                    Action::Hold
                }
            }
            _ => Action::Hold,
        };
        let trip = state.gates_on() && self.consecutive_lost >= self.limits.max_consecutive_lost;
        if trip {
            self.fault_coasted_periods = 0;
            self.fault_coasting = self.limits.auto_reenable && self.primed;
        }
        Decision {
            action,
            trip: trip.then_some(FaultCode::LostFeedback),
        }
    }

    fn on_enable(&mut self, state: LoopState) -> Action {
        if state.gates_on() {
            return Action::Hold;
        }
        let reset = self.primed;
        self.primed = false;
        self.consecutive_lost = 0;
        self.fault_coasting = false;
        Action::Enable { reset }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOST: LoopState = LoopState::Fault(FaultCode::LostFeedback);

    const LIMITS: PolicyLimits = PolicyLimits {
        max_coast_periods: 3,
        max_consecutive_lost: 5,
        auto_reenable: false,
    };

    fn sample() -> SensorSample {
        SensorSample {
            i_a_a: 0.0,
            i_b_a: 0.0,
            theta_m_rad: 0.0,
            dc_bus_v: 311.0,
        }
    }

    /// A policy that has enabled and stepped once.
    fn primed(limits: PolicyLimits) -> Recovery {
        let mut r = Recovery::new(limits);
        assert_eq!(
            r.decide(LoopState::Disabled, Event::Enable).action,
            Action::Enable { reset: false }
        );
        assert_eq!(
            r.decide(LoopState::Running, Event::Feedback(sample()))
                .action,
            Action::Step(sample())
        );
        r
    }

    #[test]
    fn a_feedback_is_stepped_on_only_while_running() {
        let mut r = Recovery::new(LIMITS);
        let d = r.decide(LoopState::Disabled, Event::Feedback(sample()));
        assert_eq!(d.action, Action::Hold);
        assert_eq!(d.state_after(LoopState::Disabled), LoopState::Disabled);
        let d = r.decide(LoopState::Running, Event::Feedback(sample()));
        assert_eq!(d.action, Action::Step(sample()));
        // Without auto_reenable the fault stays latched.
        let d = r.decide(LOST, Event::Feedback(sample()));
        assert_eq!(d.action, Action::Hold);
    }

    #[test]
    fn lost_samples_are_stepped_on_the_model_then_resynced_then_tripped() {
        let mut r = primed(LIMITS);
        for n in 1..=3 {
            let d = r.decide(LoopState::Running, Event::Lost);
            assert_eq!(d, Decision::only(Action::StepOnModel), "loss {n}");
        }
        // Past max_coast_periods: a resync, then nothing to bridge with.
        assert_eq!(
            r.decide(LoopState::Running, Event::Lost).action,
            Action::Resync
        );
        let d = r.decide(LoopState::Running, Event::Lost);
        assert_eq!(d.action, Action::Hold);
        assert_eq!(
            d.trip,
            Some(FaultCode::LostFeedback),
            "the fifth loss in a row trips"
        );
        assert_eq!(d.state_after(LoopState::Running), LOST);
        assert_eq!(r.consecutive_lost(), 5);
        // In the fault without auto_reenable nothing is coasted.
        let d = r.decide(LOST, Event::Lost);
        assert_eq!(d, Decision::only(Action::Hold));
    }

    #[test]
    fn a_feedback_ends_a_run_of_losses() {
        let mut r = primed(LIMITS);
        for _ in 0..4 {
            r.decide(LoopState::Running, Event::Lost);
        }
        r.decide(LoopState::Running, Event::Feedback(sample()));
        assert_eq!(r.consecutive_lost(), 0);
        let d = r.decide(LoopState::Running, Event::Lost);
        assert_eq!(d, Decision::only(Action::StepOnModel));
    }

    #[test]
    fn missed_periods_coast_unpowered_up_to_the_bound_else_resync() {
        let mut r = Recovery::new(LIMITS);
        // Nothing stepped yet: nothing to bridge.
        assert_eq!(
            r.decide(LoopState::Running, Event::Missed { periods: 2 })
                .action,
            Action::Hold
        );
        let mut r = primed(LIMITS);
        assert_eq!(
            r.decide(LoopState::Disabled, Event::Missed { periods: 2 })
                .action,
            Action::Hold
        );
        assert_eq!(
            r.decide(LoopState::Running, Event::Missed { periods: 3 })
                .action,
            Action::CoastUnpowered {
                periods: 3,
                restart_flux: true
            }
        );
        assert_eq!(
            r.decide(LoopState::Running, Event::Missed { periods: 4 })
                .action,
            Action::Resync
        );
        // After the resync the controller has nothing worth bridging with
        // until it steps again.
        assert_eq!(
            r.decide(LoopState::Running, Event::Lost).action,
            Action::Hold
        );
    }

    #[test]
    fn auto_reenable_coasts_the_safe_state_and_restarts_only_the_observers() {
        // The losses before the trip are all bridged on the model.
        let limits = PolicyLimits {
            auto_reenable: true,
            max_coast_periods: 20,
            ..LIMITS
        };
        let mut r = primed(limits);
        let mut state = LoopState::Running;
        for _ in 0..5 {
            let d = r.decide(state, Event::Lost);
            state = d.state_after(state);
        }
        assert_eq!(state, LOST);
        let d = r.decide(state, Event::Lost);
        assert_eq!(
            d.action,
            Action::CoastUnpowered {
                periods: 1,
                restart_flux: false
            }
        );
        let d = r.decide(state, Event::Feedback(sample()));
        assert_eq!(
            d.action,
            Action::Reenable {
                restart: Restart::Observers,
                sample: sample()
            }
        );
        assert_eq!(d.state_after(state), LoopState::Running);
    }

    #[test]
    fn a_safe_state_longer_than_the_coast_bound_is_resynced_on_reenable() {
        // The losses before the trip are all bridged on the model.
        let limits = PolicyLimits {
            auto_reenable: true,
            max_coast_periods: 20,
            ..LIMITS
        };
        let mut r = primed(limits);
        for _ in 0..5 {
            r.decide(LoopState::Running, Event::Lost);
        }
        let coasted = (0..MAX_SAFE_COAST_PERIODS + 10)
            .filter(|_| {
                matches!(
                    r.decide(LOST, Event::Lost).action,
                    Action::CoastUnpowered { .. }
                )
            })
            .count();
        assert_eq!(coasted as u64, MAX_SAFE_COAST_PERIODS);
        assert!(matches!(
            r.decide(LOST, Event::Feedback(sample())).action,
            Action::Reenable {
                restart: Restart::Resync,
                ..
            }
        ));
    }

    #[test]
    fn a_safe_state_entered_after_a_resync_is_not_coasted() {
        // max_coast_periods 3 < max_consecutive_lost 5: the fourth loss
        // resyncs, so nothing is worth coasting through the fault.
        let limits = PolicyLimits {
            auto_reenable: true,
            ..LIMITS
        };
        let mut r = primed(limits);
        for _ in 0..5 {
            r.decide(LoopState::Running, Event::Lost);
        }
        let safe = LOST;
        assert_eq!(r.decide(safe, Event::Lost).action, Action::Hold);
        assert!(matches!(
            r.decide(safe, Event::Feedback(sample())).action,
            Action::Reenable {
                restart: Restart::Resync,
                ..
            }
        ));
    }

    #[test]
    fn enable_resets_a_controller_that_stepped() {
        let mut r = primed(LIMITS);
        assert_eq!(
            r.decide(LoopState::Running, Event::Enable).action,
            Action::Hold,
            "already running"
        );
        let d = r.decide(LoopState::Disabled, Event::Enable);
        assert_eq!(d.action, Action::Enable { reset: true });
        assert_eq!(d.state_after(LoopState::Disabled), LoopState::Running);
        // Enabled again but not stepped: a second enable resets nothing.
        let d = r.decide(LoopState::Disabled, Event::Enable);
        assert_eq!(d.action, Action::Enable { reset: false });
    }

    #[test]
    fn actions_run_on_a_controller_and_the_next_command_carries_their_decision() {
        let cfg = pmsm_control::DriveConfig::default();
        let speed =
            pmsm_control::FtcFtdo::new(pmsm_control::FtcFtdoConfig::default(), &cfg.motor).unwrap();
        let mut c = DriveController::new(cfg, speed.into()).unwrap();
        let r = SpeedReference {
            omega_ref_rad_s: 100.0,
            omega_ref_dot_rad_s2: 0.0,
        };
        let v0 = VoltageVector::V0;
        let step = Action::Step(sample());
        let out = step.apply(&mut c, v0, &r).expect("a step decides");
        assert_eq!(step.next_vector(Some(&out), v0), out.vector);
        let on_model = Action::StepOnModel.apply(&mut c, out.vector, &r);
        assert!(on_model.is_some());
        assert_eq!(c.steps_on_model(), 1);
        let coast = Action::CoastUnpowered {
            periods: 2,
            restart_flux: true,
        };
        assert_eq!(coast.apply(&mut c, v0, &r), None);
        assert_eq!(c.coasted_periods(), 2);
        assert_eq!(coast.next_vector(None, out.vector), v0);
        assert_eq!(Action::Hold.apply(&mut c, v0, &r), None);
        assert_eq!(Action::Hold.next_vector(None, out.vector), out.vector);
        assert_eq!(Action::Resync.next_vector(None, out.vector), v0);
        Action::Enable { reset: true }.apply(&mut c, v0, &r);
        assert_eq!(c.coasted_periods(), 0, "a reset forgets the counts");
    }
}
