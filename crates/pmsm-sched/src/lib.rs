//! pmsm-sched: the real-time scheduling set-up of a pmsm-hil thread (the
//! control loop of `pmsm-rt` and the emulated drive of `pmsm-emu`).
//!
//! A [`RealtimeRequest`] says what to ask for: SCHED_FIFO at a priority,
//! pinning to one CPU, `mlockall`. [`RealtimeSetup::apply`] asks the kernel
//! for each on the calling thread and records what became of it as a
//! [`RealtimeOutcome`]; the caller's [`RealtimePolicy`] says what a refusal
//! means (warn and run on, or fail), so each program keeps its own way of
//! reporting while the set-up itself exists once.
//!
//! ```
//! use pmsm_sched::{RealtimeRequest, RealtimeSetup, ReportRefusals};
//!
//! // Nothing asked for: nothing changes, nothing can be refused.
//! let setup = RealtimeSetup::apply(&ReportRefusals::new(RealtimeRequest::default(), "demo"))
//!     .unwrap_or_else(|never| match never {});
//! assert!(!setup.fifo.is_granted());
//! assert_eq!(setup.refusals().count(), 0);
//! ```

#![deny(missing_docs)]

use std::convert::Infallible;
use std::io::Write as _;

/// What a thread asks of the kernel before its first period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RealtimeRequest {
    /// SCHED_FIFO at this priority (1..=99); `None`: the normal scheduler.
    pub fifo_priority: Option<u8>,
    /// Pin the thread to this CPU (below `libc::CPU_SETSIZE`).
    pub cpu: Option<usize>,
    /// Lock the process's memory (`mlockall`, current and future pages).
    pub lock_memory: bool,
}

/// What became of one real-time request.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum RealtimeOutcome {
    /// Not asked for by the configuration.
    #[default]
    NotRequested,
    /// The kernel did as asked.
    Granted,
    /// The kernel said no; the text says why.
    Refused(String),
}

impl RealtimeOutcome {
    /// Whether the request was asked for and granted.
    pub fn is_granted(&self) -> bool {
        matches!(self, RealtimeOutcome::Granted)
    }
}

/// A thread's real-time set-up, as it turned out.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RealtimeSetup {
    /// SCHED_FIFO.
    pub fifo: RealtimeOutcome,
    /// CPU affinity.
    pub affinity: RealtimeOutcome,
    /// `mlockall`.
    pub memory_lock: RealtimeOutcome,
}

/// How a program turns its configuration into a [`RealtimeRequest`] and
/// what it makes of each outcome.
pub trait RealtimePolicy {
    /// Why the set-up was given up (`Infallible` for a policy that runs on
    /// whatever the kernel says).
    type Error;
    /// What to ask for.
    fn request(&self) -> RealtimeRequest;
    /// Called once per requested item (`what`: "SCHED_FIFO", "CPU
    /// affinity", "mlockall") with its outcome; an error ends the set-up.
    fn report(&self, what: &'static str, outcome: &RealtimeOutcome) -> Result<(), Self::Error>;
}

/// A policy that runs on whatever the kernel says and tells stderr once
/// per refusal, naming the program.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReportRefusals {
    request: RealtimeRequest,
    program: &'static str,
}

impl ReportRefusals {
    /// `request`, with refusals reported as `"{program}: ... refused"`.
    pub fn new(request: RealtimeRequest, program: &'static str) -> ReportRefusals {
        ReportRefusals { request, program }
    }
}

impl RealtimePolicy for ReportRefusals {
    type Error = Infallible;
    fn request(&self) -> RealtimeRequest {
        self.request
    }
    fn report(&self, what: &'static str, outcome: &RealtimeOutcome) -> Result<(), Infallible> {
        if let RealtimeOutcome::Refused(reason) = outcome {
            // A closed stderr is no reason to stop: the outcome is returned.
            let _ = writeln!(
                std::io::stderr(),
                "{}: {what} refused ({reason}); running without it",
                self.program
            );
        }
        Ok(())
    }
}

impl RealtimeSetup {
    /// Applies `policy`'s request to the calling thread, in the order
    /// SCHED_FIFO, CPU affinity, `mlockall`, and reports each requested
    /// item's outcome to the policy (the first error it returns ends the
    /// set-up).
    pub fn apply<P: RealtimePolicy + ?Sized>(policy: &P) -> Result<RealtimeSetup, P::Error> {
        let request = policy.request();
        let setup = RealtimeSetup {
            fifo: request
                .fifo_priority
                .map_or(RealtimeOutcome::NotRequested, set_fifo),
            affinity: request
                .cpu
                .map_or(RealtimeOutcome::NotRequested, set_affinity),
            memory_lock: if request.lock_memory {
                lock_memory()
            } else {
                RealtimeOutcome::NotRequested
            },
        };
        for (what, outcome) in setup.items() {
            if *outcome != RealtimeOutcome::NotRequested {
                policy.report(what, outcome)?;
            }
        }
        Ok(setup)
    }

    /// Each item with its name.
    pub fn items(&self) -> [(&'static str, &RealtimeOutcome); 3] {
        [
            ("SCHED_FIFO", &self.fifo),
            ("CPU affinity", &self.affinity),
            ("mlockall", &self.memory_lock),
        ]
    }

    /// The refused items: name and reason.
    pub fn refusals(&self) -> impl Iterator<Item = (&'static str, &str)> {
        self.items()
            .into_iter()
            .filter_map(|(what, outcome)| match outcome {
                RealtimeOutcome::Refused(reason) => Some((what, reason.as_str())),
                _ => None,
            })
    }
}

fn set_fifo(priority: u8) -> RealtimeOutcome {
    if !(1..=99).contains(&priority) {
        return RealtimeOutcome::Refused(format!("priority {priority}: not in 1..=99"));
    }
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: the calling thread's own handle and a valid sched_param.
    let r = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if r == 0 {
        RealtimeOutcome::Granted
    } else {
        RealtimeOutcome::Refused(format!(
            "priority {priority}: {}",
            std::io::Error::from_raw_os_error(r)
        ))
    }
}

fn set_affinity(cpu: usize) -> RealtimeOutcome {
    if cpu >= libc::CPU_SETSIZE as usize {
        return RealtimeOutcome::Refused(format!("cpu {cpu}: beyond CPU_SETSIZE"));
    }
    // SAFETY: cpu_set_t is plain data; `cpu` was checked against
    // CPU_SETSIZE above; pid 0 is the calling thread.
    let r = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if r == 0 {
        RealtimeOutcome::Granted
    } else {
        RealtimeOutcome::Refused(format!("cpu {cpu}: {}", std::io::Error::last_os_error()))
    }
}

fn lock_memory() -> RealtimeOutcome {
    // SAFETY: no pointers; affects the whole process, as intended.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if r == 0 {
        RealtimeOutcome::Granted
    } else {
        RealtimeOutcome::Refused(std::io::Error::last_os_error().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    /// Records every report; refuses the set-up at the first refusal when
    /// `strict`.
    struct Recorder {
        request: RealtimeRequest,
        strict: bool,
        seen: RefCell<Vec<(&'static str, RealtimeOutcome)>>,
    }

    impl RealtimePolicy for Recorder {
        type Error = &'static str;
        fn request(&self) -> RealtimeRequest {
            self.request
        }
        fn report(
            &self,
            what: &'static str,
            outcome: &RealtimeOutcome,
        ) -> Result<(), &'static str> {
            self.seen.borrow_mut().push((what, outcome.clone()));
            match outcome {
                RealtimeOutcome::Refused(_) if self.strict => Err(what),
                _ => Ok(()),
            }
        }
    }

    #[test]
    fn out_of_range_requests_are_refused_without_asking_the_kernel() {
        let request = RealtimeRequest {
            fifo_priority: Some(0),
            cpu: Some(libc::CPU_SETSIZE as usize),
            lock_memory: false,
        };
        let lenient = Recorder {
            request,
            strict: false,
            seen: RefCell::default(),
        };
        let setup = RealtimeSetup::apply(&lenient).unwrap();
        assert!(matches!(setup.fifo, RealtimeOutcome::Refused(ref r) if r.contains("1..=99")));
        assert!(
            matches!(setup.affinity, RealtimeOutcome::Refused(ref r) if r.contains("CPU_SETSIZE"))
        );
        assert_eq!(setup.memory_lock, RealtimeOutcome::NotRequested);
        assert_eq!(
            setup.refusals().map(|(what, _)| what).collect::<Vec<_>>(),
            ["SCHED_FIFO", "CPU affinity"]
        );
        // Only requested items are reported.
        assert_eq!(lenient.seen.borrow().len(), 2);

        let strict = Recorder {
            request,
            strict: true,
            seen: RefCell::default(),
        };
        assert_eq!(RealtimeSetup::apply(&strict), Err("SCHED_FIFO"));
        assert_eq!(strict.seen.borrow().len(), 1);
    }

    #[test]
    fn pinning_to_a_cpu_this_thread_may_use_is_granted() {
        // CPU 0 may be outside this process's cpuset; take one it runs on.
        // SAFETY: plain libc call.
        let cpu = unsafe { libc::sched_getcpu() };
        let Ok(cpu) = usize::try_from(cpu) else {
            panic!("sched_getcpu failed: {}", std::io::Error::last_os_error());
        };
        let policy = ReportRefusals::new(
            RealtimeRequest {
                cpu: Some(cpu),
                ..RealtimeRequest::default()
            },
            "pmsm-sched test",
        );
        let setup = std::thread::spawn(move || RealtimeSetup::apply(&policy))
            .join()
            .unwrap()
            .unwrap_or_else(|never| match never {});
        assert_eq!(setup.affinity, RealtimeOutcome::Granted);
        assert_eq!(setup.fifo, RealtimeOutcome::NotRequested);
    }
}
