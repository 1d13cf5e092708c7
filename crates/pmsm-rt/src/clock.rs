//! CLOCK_MONOTONIC in nanoseconds, absolute sleeps, and the bridge to
//! `std::time::Instant` (which is CLOCK_MONOTONIC on Linux too).

use std::time::{Duration, Instant};

/// The loop's clock: CLOCK_MONOTONIC nanoseconds, with an `Instant` taken
/// at the same moment so deadlines can be handed to the bus.
#[derive(Debug, Clone, Copy)]
pub struct MonoClock {
    base_ns: u64,
    base_instant: Instant,
}

impl Default for MonoClock {
    fn default() -> Self {
        Self::new()
    }
}

impl MonoClock {
    /// A clock whose zero is now.
    pub fn new() -> MonoClock {
        // Both read CLOCK_MONOTONIC back to back: they differ by the time
        // between the two reads (tens of ns), which offsets every bus
        // deadline by that much and nothing else.
        let base_instant = Instant::now();
        MonoClock {
            base_ns: mono_now_ns(),
            base_instant,
        }
    }

    /// CLOCK_MONOTONIC now, ns (vDSO: no system call).
    #[inline]
    pub fn now_ns(&self) -> u64 {
        mono_now_ns()
    }

    /// The `Instant` of a CLOCK_MONOTONIC time.
    #[inline]
    pub fn instant_at(&self, ns: u64) -> Instant {
        if ns >= self.base_ns {
            self.base_instant + Duration::from_nanos(ns - self.base_ns)
        } else {
            self.base_instant
                .checked_sub(Duration::from_nanos(self.base_ns - ns))
                .unwrap_or(self.base_instant)
        }
    }

    /// Sleeps until the absolute time `deadline_ns` (clock_nanosleep,
    /// TIMER_ABSTIME: a late wake-up never shifts the next deadline), then,
    /// if `spin_ns > 0`, the last `spin_ns` are spent spinning on the clock.
    /// Returns the time of waking, ns.
    #[inline]
    pub fn sleep_until(&self, deadline_ns: u64, spin_ns: u64) -> u64 {
        let sleep_to = deadline_ns.saturating_sub(spin_ns);
        if self.now_ns() < sleep_to {
            let ts = libc::timespec {
                tv_sec: (sleep_to / 1_000_000_000) as libc::time_t,
                tv_nsec: (sleep_to % 1_000_000_000) as libc::c_long,
            };
            loop {
                // SAFETY: a valid timespec; no remaining-time output with
                // TIMER_ABSTIME.
                let r = unsafe {
                    libc::clock_nanosleep(
                        libc::CLOCK_MONOTONIC,
                        libc::TIMER_ABSTIME,
                        &ts,
                        std::ptr::null_mut(),
                    )
                };
                // EINTR: a signal; sleep on to the same absolute time.
                if r != libc::EINTR {
                    break;
                }
            }
        }
        loop {
            let now = self.now_ns();
            if now >= deadline_ns {
                return now;
            }
            std::hint::spin_loop();
        }
    }
}

#[inline]
fn mono_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid out pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeps_to_an_absolute_time_and_maps_to_instants() {
        let c = MonoClock::new();
        let t0 = c.now_ns();
        let woke = c.sleep_until(t0 + 200_000, 20_000);
        assert!(woke >= t0 + 200_000);
        // A past deadline returns at once.
        let again = c.sleep_until(t0, 0);
        assert!(again >= woke);
        let i = c.instant_at(t0 + 1_000_000);
        let j = c.instant_at(t0);
        assert_eq!(i - j, Duration::from_millis(1));
    }
}
