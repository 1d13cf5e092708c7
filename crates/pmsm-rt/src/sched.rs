//! Real-time scheduling of the loop thread: the set-up of `pmsm-sched`
//! (SCHED_FIFO, CPU affinity, mlockall) with the loop's policy. Runs on the
//! loop thread before the first period; each refusal is reported once
//! (tracing `warn`), or, with `require_realtime`, ends the start.

use crate::config::{RtConfig, RtMode};
use crate::error::RtError;
pub use pmsm_sched::{RealtimeOutcome, RealtimeSetup};
use pmsm_sched::{RealtimePolicy, RealtimeRequest};

impl RealtimePolicy for RtConfig {
    type Error = RtError;

    fn request(&self) -> RealtimeRequest {
        // A lockstep loop without a pace keeps no deadline and never
        // sleeps: as SCHED_FIFO it would hold a core against every other
        // thread at a lower priority (the daemon's, the emulator's).
        let unpaced = self.mode == RtMode::Lockstep && self.pace.is_none();
        RealtimeRequest {
            fifo_priority: (!unpaced).then_some(self.priority),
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
    fn an_unpaced_lockstep_loop_asks_for_no_fifo_priority() {
        let unpaced = RtConfig::lockstep();
        assert_eq!(unpaced.request().fifo_priority, None);
        let paced = RtConfig {
            pace: Some(1.0),
            ..RtConfig::lockstep()
        };
        assert_eq!(paced.request().fifo_priority, Some(paced.priority));
        assert_eq!(RtConfig::default().request().fifo_priority, Some(80));
    }
}
