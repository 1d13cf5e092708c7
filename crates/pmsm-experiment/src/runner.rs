//! The closed loop, behind a trait: offline (plant and controller in this
//! process, [`crate::offline`]) or over a bus through the real-time loop
//! and the emulated drive ([`crate::hil`]).

use crate::scenario::{Scenario, ScenarioError};
use crate::trace::Trace;
pub use pmsm_control::ControllerKind;

/// Why a run produced no trace.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    /// The scenario itself is unusable.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// Plant or controller could not be built from the configuration.
    #[error("cannot set up the {controller} run: {reason}")]
    Setup {
        /// Controller key.
        controller: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// A state became NaN or infinite: the simulation blew up.
    #[error("the {controller} run diverged at t = {t_s:.6} s ({what})")]
    Diverged {
        /// Controller key.
        controller: &'static str,
        /// Simulated time of the first non-finite value, s.
        t_s: f64,
        /// Which signal.
        what: &'static str,
    },
    /// The transport of a remote runner failed (bus down, timeout ...).
    #[error("closed-loop transport failed: {0}")]
    Transport(String),
}

impl RunError {
    /// The plant or controller of a `kind` run could not be built.
    pub(crate) fn setup(kind: ControllerKind, reason: impl std::fmt::Display) -> RunError {
        RunError::Setup {
            controller: kind.key(),
            reason: reason.to_string(),
        }
    }
}

/// Runs the scenario once for one speed controller and records the true
/// signals.
pub trait ClosedLoopRunner {
    /// Run `scenario` with `controller`, from standstill. `progress` is
    /// called now and then with the fraction done, in `[0, 1]`.
    fn run(
        &mut self,
        scenario: &Scenario,
        controller: ControllerKind,
        progress: &dyn Fn(f64),
    ) -> Result<Trace, RunError>;
}

/// How often (in samples) a runner reports progress: about a hundred times a
/// run, so that the per-sample path stays free of callbacks.
pub fn progress_stride(sample_count: usize) -> usize {
    (sample_count / 100).max(1)
}
