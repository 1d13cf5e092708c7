//! Fixed-bin latency histogram: allocated once before the loop, recorded
//! into without allocation, percentiles read afterwards.

/// Bin width, ns.
const BIN_NS: u64 = 100;
/// Bins up to 20 ms; beyond that only the count and the maximum are kept.
const BINS: usize = 200_000;

/// Percentiles of a latency distribution, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Percentiles {
    /// Values recorded.
    pub count: u64,
    /// Median, ns (bin resolution).
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Exact maximum, ns.
    pub max_ns: u64,
}

/// Counts of latencies in 100 ns bins up to 20 ms, and the exact maximum.
#[derive(Clone)]
pub struct LatencyHistogram {
    bins: Box<[u32]>,
    overflow: u64,
    count: u64,
    max_ns: u64,
}

impl std::fmt::Debug for LatencyHistogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LatencyHistogram({:?})", self.percentiles())
    }
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// Allocates the bins (setup only).
    pub fn new() -> LatencyHistogram {
        LatencyHistogram {
            bins: vec![0u32; BINS].into_boxed_slice(),
            overflow: 0,
            count: 0,
            max_ns: 0,
        }
    }

    /// Records one value; no allocation.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        match self.bins.get_mut((ns / BIN_NS) as usize) {
            Some(b) => *b = b.saturating_add(1),
            None => self.overflow += 1,
        }
    }

    /// Values recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Exact maximum, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The smallest value with at least `q` of the records at or below it,
    /// to the bin's upper edge (or the maximum, if that is smaller).
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                return ((i as u64 + 1) * BIN_NS).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// p50, p99, p99.9 and the maximum.
    pub fn percentiles(&self) -> Percentiles {
        Percentiles {
            count: self.count,
            p50_ns: self.quantile_ns(0.5),
            p99_ns: self.quantile_ns(0.99),
            p999_ns: self.quantile_ns(0.999),
            max_ns: self.max_ns,
        }
    }
}

/// The percentiles of a histogram that keeps growing, computed a slice of
/// bins at a time so that the loop can refresh them without a long pass:
/// each call scans `bins_per_call` bins; a full pass gives the percentiles
/// of the histogram as it was when the pass began (bins recorded into
/// during the pass may count towards it: a bin's resolution at most).
#[derive(Debug, Clone, Default)]
pub(crate) struct PercentileScan {
    next_bin: usize,
    seen: u64,
    count: u64,
    max_ns: u64,
    ranks: [u64; 3],
    found: [Option<u64>; 3],
    last: Percentiles,
}

impl PercentileScan {
    /// Scans the next `bins_per_call` bins of `h`; returns the percentiles
    /// of the last finished pass. No allocation.
    pub(crate) fn advance(&mut self, h: &LatencyHistogram, bins_per_call: usize) -> Percentiles {
        if self.next_bin == 0 && h.count == 0 {
            // Nothing recorded (lockstep without a pace): no bin to scan.
            self.count = 0;
            self.max_ns = h.max_ns;
            self.finish();
            return self.last;
        }
        if self.next_bin == 0 {
            self.count = h.count;
            self.max_ns = h.max_ns;
            self.seen = 0;
            self.found = [None; 3];
            for (rank, q) in self.ranks.iter_mut().zip([0.5, 0.99, 0.999]) {
                *rank = ((q * h.count as f64).ceil() as u64).max(1);
            }
        }
        let end = (self.next_bin + bins_per_call).min(h.bins.len());
        // The ranks ascend: only the first one not yet reached can be next.
        let mut next = self.found.iter().position(Option::is_none).unwrap_or(3);
        for (offset, &n) in h.bins[self.next_bin..end].iter().enumerate() {
            if n == 0 {
                continue;
            }
            self.seen += u64::from(n);
            while next < 3 && self.seen >= self.ranks[next] {
                let edge_ns = (self.next_bin + offset) as u64 * BIN_NS + BIN_NS;
                self.found[next] = Some(edge_ns.min(self.max_ns));
                next += 1;
            }
            if next == 3 {
                break;
            }
        }
        self.next_bin = end;
        if self.found[2].is_some() || end == h.bins.len() || self.count == 0 {
            self.finish();
        }
        self.last
    }

    /// The percentiles of the last finished pass.
    pub(crate) fn last(&self) -> Percentiles {
        self.last
    }

    fn finish(&mut self) {
        let q = |i: usize| match self.count {
            0 => 0,
            _ => self.found[i].unwrap_or(self.max_ns),
        };
        self.last = Percentiles {
            count: self.count,
            p50_ns: q(0),
            p99_ns: q(1),
            p999_ns: q(2),
            max_ns: self.max_ns,
        };
        self.next_bin = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scan_in_slices_gives_the_percentiles_of_a_full_pass() {
        let mut h = LatencyHistogram::new();
        let mut scan = PercentileScan::default();
        assert_eq!(scan.advance(&h, 512), Percentiles::default());
        for i in 1..=5000u64 {
            h.record((i * 7919) % 3_000_000); // up to 3 ms, scattered
        }
        h.record(50_000_000); // beyond the bins
        let want = h.percentiles();
        let mut got = Percentiles::default();
        for _ in 0..BINS / 512 + 2 {
            got = scan.advance(&h, 512);
        }
        assert_eq!(got, want);
    }

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut h = LatencyHistogram::new();
        assert_eq!(h.percentiles(), Percentiles::default());
        for i in 1..=1000u64 {
            h.record(i * 1000); // 1 us .. 1 ms
        }
        h.record(50_000_000); // beyond the bins
        let p = h.percentiles();
        assert_eq!(p.count, 1001);
        assert_eq!(p.p50_ns, 501_100); // upper edge of the 100 ns bin
        assert_eq!(p.p99_ns, 991_100);
        assert_eq!(p.p999_ns, 1_000_100);
        assert_eq!(p.max_ns, 50_000_000);
        assert_eq!(h.quantile_ns(1.0), 50_000_000);
    }
}
