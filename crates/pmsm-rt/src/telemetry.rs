//! What the loop publishes each (decimated) period.

use crate::command::CommandId;
use crate::ring::{KeptRing, RingReceiver};
use crate::state::LoopState;
use crate::supervisor::{FaultSet, FirstFault, Warnings};
use pmsm_control::DriveOutput;
use pmsm_core::units::rad_s_to_rpm;
use pmsm_core::{SensorSample, VoltageVector};

/// One period as the loop saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Telemetry {
    /// Period index k on the absolute grid (skipped periods count).
    pub period: u64,
    /// Time of t_k since the first period, s (`period * period_s`).
    pub time_s: f64,
    /// Sequence of Command k.
    pub sequence: u8,
    /// The vector Command k carried (what the drive applies over
    /// [t_k, t_k+1]).
    pub vector_sent: VoltageVector,
    /// The period whose Feedback `sample` is (or was due): k with one
    /// sample of actuation delay; with two, the period of the Command sent
    /// before Command k (k-1, or older after an overrun), `None` in period
    /// 0, where no Feedback is due.
    pub feedback_period: Option<u64>,
    /// The sample of that Feedback (`None`: lost or none due).
    pub sample: Option<SensorSample>,
    /// The controller's step on that sample, or, when it was lost and the
    /// loop bridged it, on the model's prediction of it
    /// (`DriveController::step_on_model`); `None` when nothing was decided.
    /// Its vector goes in the next Command.
    pub output: Option<DriveOutput>,
    /// The speed set-point, rpm.
    pub speed_setpoint_rpm: f64,
    /// The speed reference the controller got (ramped towards the
    /// set-point), rpm.
    pub speed_ref_rpm: f64,
    /// Last LoadFeedback: measured load torque, N m.
    pub load_measured_nm: f64,
    /// How late the loop woke for t_k, ns (0 in lockstep without a pace).
    pub wake_latency_ns: u64,
    /// The drive state after the period (its fault code, if any).
    pub state: LoopState,
    /// Id of the last command the loop applied (0: none yet).
    pub last_applied_id: CommandId,
    /// The fault conditions present this period.
    pub active_faults: FaultSet,
    /// Every fault tripped since the last clear.
    pub latched_faults: FaultSet,
    /// The limits acting this period (non-latching).
    pub warnings: Warnings,
    /// The first fault since the last clear, with the signals when it
    /// latched.
    pub first_fault: Option<FirstFault>,
}

impl Telemetry {
    /// The controller's speed estimate, rpm.
    pub fn speed_rpm(&self) -> Option<f64> {
        self.output.map(|o| rad_s_to_rpm(o.omega_est_rad_s))
    }

    /// The torque estimate Te, N m.
    pub fn torque_nm(&self) -> Option<f64> {
        self.output.map(|o| o.torque_est_nm)
    }

    /// The torque reference Te*, N m.
    pub fn torque_ref_nm(&self) -> Option<f64> {
        self.output.map(|o| o.torque_ref_nm)
    }

    /// The stator flux estimate |psi_s|, Wb.
    pub fn flux_wb(&self) -> Option<f64> {
        self.output.map(|o| o.flux_est_wb)
    }

    /// The speed controller's disturbance estimate (FTDO, ESO), rad/s^2;
    /// `None` also for a controller without one (PI).
    pub fn disturbance_rad_s2(&self) -> Option<f64> {
        self.output
            .map(|o| o.disturbance_est_rad_s2)
            .filter(|d| !d.is_nan())
    }

    /// Phase currents of the sample, A.
    pub fn currents_a(&self) -> Option<(f64, f64)> {
        self.sample.map(|s| (s.i_a_a, s.i_b_a))
    }
}

/// The reading end of the loop's telemetry ring (`crate::ring`).
pub type TelemetryReceiver = RingReceiver<Telemetry>;

/// A telemetry ring that outlives the loops it serves, one loop at a time
/// ([`crate::RtLoop::with_telemetry`]). Building a ring touches every one
/// of its slots, so a ring sized to hold a whole run costs a page fault per
/// few slots each time it is built; one that is kept costs that once.
#[derive(Debug)]
pub struct TelemetryChannel {
    pub(crate) ring: KeptRing<Telemetry>,
}

impl TelemetryChannel {
    /// A ring of `capacity` samples (at least 1). Setup only: this
    /// allocates.
    pub fn bounded(capacity: usize) -> TelemetryChannel {
        TelemetryChannel {
            ring: KeptRing::new(capacity),
        }
    }

    /// How many samples it holds.
    pub fn capacity(&self) -> usize {
        self.ring.receiver().capacity()
    }

    /// The receiving side (samples of the loop it serves).
    pub fn receiver(&self) -> &TelemetryReceiver {
        self.ring.receiver()
    }
}
