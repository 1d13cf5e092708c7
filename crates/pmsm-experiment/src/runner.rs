//! The closed loop, behind a trait: offline (plant and controller in this
//! process, [`crate::offline`]) or over a bus through the real-time loop
//! and the emulated drive ([`crate::hil`]).

use crate::scenario::{Scenario, ScenarioError};
use crate::trace::Trace;
pub use pmsm_control::ControllerKind;
use std::sync::Arc;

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
    #[error("closed-loop transport failed: {what}")]
    Transport {
        /// What failed (opening the bus, the emulator thread, ...).
        what: String,
        /// The error behind it, if another part reported one.
        #[source]
        source: Option<ErrorSource>,
    },
}

/// The error behind a [`RunError`], shared so that the run error stays
/// `Clone`; two are equal when they are the same error.
#[derive(Debug, Clone)]
pub struct ErrorSource(Arc<dyn std::error::Error + Send + Sync + 'static>);

impl ErrorSource {
    /// The error itself.
    pub fn get(&self) -> &(dyn std::error::Error + Send + Sync + 'static) {
        &*self.0
    }
}

impl PartialEq for ErrorSource {
    fn eq(&self, other: &ErrorSource) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl std::fmt::Display for ErrorSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for ErrorSource {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

impl RunError {
    /// The error and each of its causes, `": "`-joined: the one line a
    /// user reads (what `anyhow` prints with `{:#}`).
    pub fn full_message(&self) -> String {
        let mut text = self.to_string();
        let mut source = std::error::Error::source(self);
        while let Some(cause) = source {
            text += &format!(": {cause}");
            source = cause.source();
        }
        text
    }

    /// The plant or controller of a `kind` run could not be built.
    pub(crate) fn setup(kind: ControllerKind, reason: impl std::fmt::Display) -> RunError {
        RunError::Setup {
            controller: kind.key(),
            reason: reason.to_string(),
        }
    }

    /// The transport failed at `what` because of `source`.
    pub(crate) fn transport(
        what: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> RunError {
        RunError::Transport {
            what: what.into(),
            source: Some(ErrorSource(Arc::new(source))),
        }
    }

    /// The transport failed at `what`, found by the runner itself.
    pub(crate) fn transport_failed(what: impl Into<String>) -> RunError {
        RunError::Transport {
            what: what.into(),
            source: None,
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

    /// Builds, before the first run of `scenario`, the buffers its runs
    /// reuse, so that a run's own time is the run's alone and not the
    /// building of what every later run gets for free. A runner with
    /// nothing to build does nothing.
    fn prepare(&mut self, _scenario: &Scenario) {}
}

/// How often (in samples) a runner reports progress: about a hundred times a
/// run, so that the per-sample path stays free of callbacks.
pub fn progress_stride(sample_count: usize) -> usize {
    (sample_count / 100).max(1)
}
