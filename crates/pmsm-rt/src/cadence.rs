//! Per-period schedules without a division each period: the loop asks
//! every period whether period k is a multiple of a configured cadence
//! (heartbeat, telemetry decimation, status snapshot), and a 64-bit
//! division costs tens of cycles, several per period on the lockstep path.

/// `k.is_multiple_of(n)` for a period index that only grows (overruns skip
/// periods), dividing only once `k` reaches the next multiple of `n`, so
/// once per `n` periods.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Every {
    n: u64,
    /// The smallest multiple of `n` above the last `k` asked about.
    next: u64,
}

impl Every {
    /// Every `n`-th period (0 counts as 1).
    pub(crate) fn new(n: u32) -> Every {
        Every {
            n: u64::from(n.max(1)),
            next: 0,
        }
    }

    /// Whether `k` is a multiple of `n`; each `k` asked once, in order.
    #[inline]
    pub(crate) fn at(&mut self, k: u64) -> bool {
        if k < self.next {
            return false;
        }
        // Due on the multiple it expected (no gap): the next one is `n`
        // on, no division (a cadence of 1 is due every period). `next`
        // is a multiple of `n` unless it saturated at u64::MAX.
        if k == self.next && k != u64::MAX {
            self.next = k.saturating_add(self.n);
            return true;
        }
        self.next = (k / self.n).saturating_add(1).saturating_mul(self.n);
        k.is_multiple_of(self.n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_to_is_multiple_of_for_growing_periods_with_gaps() {
        for n in [1u32, 2, 3, 7, 20, 200] {
            let mut every = Every::new(n);
            // Steps of one, with jumps (overruns) of every length now and then.
            let mut k = 0u64;
            let mut step = 0u64;
            while k < 5_000 {
                assert_eq!(every.at(k), k.is_multiple_of(u64::from(n)), "n {n}, k {k}");
                step = (step * 7 + 3) % 11;
                k += if step < 8 { 1 } else { step + n as u64 / 2 };
            }
        }
        // The largest periods do not overflow.
        let mut every = Every::new(200);
        assert!(!every.at(u64::MAX - 1));
        assert!(!every.at(u64::MAX));
        for n in [1u32, 3] {
            let mut every = Every::new(n);
            let top = u64::MAX - u64::MAX % u64::from(n);
            assert!(every.at(top));
            assert_eq!(every.at(u64::MAX), u64::MAX.is_multiple_of(u64::from(n)));
        }
    }
}
