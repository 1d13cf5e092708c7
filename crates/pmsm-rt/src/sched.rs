//! Real-time scheduling of the loop thread: the set-up of `pmsm-sched`
//! (SCHED_FIFO, CPU affinity, mlockall) with the loop's policy. Runs on the
//! loop thread before the first period; each refusal is reported once
//! (tracing `warn`), or, with `require_realtime`, ends the start.

use crate::config::{RtConfig, RtMode};
use crate::error::RtError;
pub use pmsm_sched::{RealtimeOutcome, RealtimeSetup};
use pmsm_sched::{RealtimePolicy, RealtimeRequest};

/// The loop's scheduling: what its configuration asks for, on a bus that
/// does or does not answer inline.
pub(crate) struct LoopScheduling<'a> {
    /// The loop's configuration.
    pub config: &'a RtConfig,
    /// The bus computes its answers inside `send` (`CanBus::answers_inline`).
    pub answers_inline: bool,
}

impl RealtimePolicy for LoopScheduling<'_> {
    type Error = RtError;

    fn request(&self) -> RealtimeRequest {
        // A lockstep loop without a pace on a bus that answers inline keeps
        // no deadline and never sleeps: as SCHED_FIFO it would hold a core
        // against every thread at a lower priority (the daemon's). Across
        // threads or a socket it waits for each Feedback, and SCHED_FIFO
        // keeps those wake-ups short.
        let spins = self.config.mode == RtMode::Lockstep
            && self.config.pace.is_none()
            && self.answers_inline;
        RealtimeRequest {
            fifo_priority: (!spins).then_some(self.config.priority),
            ..self.config.request()
        }
    }

    fn report(&self, what: &'static str, outcome: &RealtimeOutcome) -> Result<(), RtError> {
        self.config.report(what, outcome)
    }
}

impl RealtimePolicy for RtConfig {
    type Error = RtError;

    fn request(&self) -> RealtimeRequest {
        RealtimeRequest {
            fifo_priority: Some(self.priority),
            cpu: self.cpu,
            lock_memory: self.lock_memory,
        }
    }

    fn report(&self, what: &'static str, outcome: &RealtimeOutcome) -> Result<(), RtError> {
        match outcome {
            RealtimeOutcome::Refused(reason) if self.require_realtime => {
                Err(RtError::RealtimeRefused {
                    what,
                    reason: reason.clone(),
                })
            }
            RealtimeOutcome::Refused(reason) => {
                tracing::warn!(
                    "pmsm-rt: {what} refused ({reason}); the loop runs on without it, \
                     expect larger wake-up latencies (run as root or grant CAP_SYS_NICE / \
                     CAP_IPC_LOCK, or an rtprio/memlock limit; see docs/realtime.md)"
                );
                Ok(())
            }
            RealtimeOutcome::Granted => {
                tracing::info!("pmsm-rt: {what} granted");
                Ok(())
            }
            RealtimeOutcome::NotRequested => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_config_asks_for_what_it_says() {
        let config = RtConfig {
            priority: 42,
            cpu: Some(3),
            lock_memory: false,
            ..RtConfig::default()
        };
        assert_eq!(
            config.request(),
            RealtimeRequest {
                fifo_priority: Some(42),
                cpu: Some(3),
                lock_memory: false,
            }
        );
        let refused = RealtimeOutcome::Refused("no".into());
        assert!(config.report("SCHED_FIFO", &refused).is_ok());
        let strict = RtConfig {
            require_realtime: true,
            ..config
        };
        assert!(matches!(
            strict.report("SCHED_FIFO", &refused),
            Err(RtError::RealtimeRefused {
                what: "SCHED_FIFO",
                ..
            })
        ));
    }

    #[test]
    fn only_an_unpaced_lockstep_loop_on_an_inline_bus_asks_for_no_fifo_priority() {
        let fifo = |config: &RtConfig, answers_inline| {
            LoopScheduling {
                config,
                answers_inline,
            }
            .request()
            .fifo_priority
        };
        let unpaced = RtConfig::lockstep();
        assert_eq!(fifo(&unpaced, true), None);
        assert_eq!(fifo(&unpaced, false), Some(unpaced.priority));
        let paced = RtConfig {
            pace: Some(1.0),
            ..RtConfig::lockstep()
        };
        assert_eq!(fifo(&paced, true), Some(paced.priority));
        assert_eq!(fifo(&RtConfig::default(), true), Some(80));
    }
}
