//! What the loop publishes each (decimated) period.

use pmsm_control::DriveOutput;
use pmsm_core::{SensorSample, VoltageVector};

/// The loop's control state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LoopState {
    /// Commands carry enable = 0 (not yet enabled, or disabled): the
    /// drive's gates are off.
    #[default]
    Disabled,
    /// Following the controller.
    Running,
    /// Disabled by the loop itself after too many consecutive lost
    /// feedbacks (gates off); an `Enable` command resumes from a fresh
    /// start, or, with `auto_reenable`, the next Feedback does.
    SafeStateLostFeedback,
}

/// One period as the loop saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Telemetry {
    /// Period index k on the absolute grid (skipped periods count).
    pub period: u64,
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
    pub speed_ref_rpm: f64,
    /// Last LoadFeedback: measured load torque, N m.
    pub load_measured_nm: f64,
    /// How late the loop woke for t_k, ns (0 in lockstep).
    pub wake_latency_ns: u64,
    /// The loop's state after the period.
    pub state: LoopState,
}
