//! Fixed-bin latency histogram: allocated once before the loop, recorded
//! into without allocation, percentiles read without allocation in one
//! bounded pass (so they are always of one moment's records).

/// Bin width, ns.
const BIN_NS: u64 = 100;
/// Bins up to 20 ms; beyond that only the count and the maximum are kept.
const BINS: usize = 200_000;
/// Bins per group: the groups' counts let a percentile pass skip to the
/// group its rank falls in, so a pass reads at most `BINS / GROUP_BINS`
/// group counts plus `GROUP_BINS` bins per percentile (about 2 000 reads).
const GROUP_BINS: usize = 512;
const GROUPS: usize = BINS.div_ceil(GROUP_BINS);

/// Percentiles of a latency distribution, ns.
///
/// A percentile whose rank falls among the records beyond the bins
/// ([`Percentiles::RANGE_NS`]) is not resolved: it is reported as
/// `RANGE_NS`, a lower bound, and [`Percentiles::beyond_range`] says so.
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
    /// Values at or beyond [`Percentiles::RANGE_NS`], which the bins do not
    /// resolve.
    pub overflow: u64,
}

/// The rank (1-based) of quantile `q` among `count` records.
fn rank_of(q: f64, count: u64) -> u64 {
    ((q.clamp(0.0, 1.0) * count as f64).ceil() as u64).max(1)
}

impl Percentiles {
    /// The range the bins resolve, ns: 20 ms.
    pub const RANGE_NS: u64 = BINS as u64 * BIN_NS;

    /// Whether quantile `q` (0.5, 0.99, 0.999) lies beyond the bins: then
    /// its value is only known to be at least [`Self::RANGE_NS`].
    pub fn beyond_range(&self, q: f64) -> bool {
        self.overflow > 0 && rank_of(q, self.count) > self.count - self.overflow
    }
}

/// Counts of latencies in 100 ns bins up to 20 ms, and the exact maximum.
#[derive(Clone)]
pub struct LatencyHistogram {
    bins: Box<[u32]>,
    /// Sum of each `GROUP_BINS` bins.
    groups: Box<[u64]>,
    overflow: u64,
    count: u64,
    max_ns: u64,
}

impl std::fmt::Debug for LatencyHistogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LatencyHistogram({:?})", self.percentiles())
    }
}

/// Unbinned ([`LatencyHistogram::unbinned`]): [`LatencyHistogram::new`]
/// allocates the bins.
impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::unbinned()
    }
}

impl LatencyHistogram {
    /// Allocates the bins (setup only).
    pub fn new() -> LatencyHistogram {
        LatencyHistogram {
            bins: vec![0u32; BINS].into_boxed_slice(),
            groups: vec![0u64; GROUPS].into_boxed_slice(),
            overflow: 0,
            count: 0,
            max_ns: 0,
        }
    }

    /// A histogram without bins, for a loop that never records into it
    /// (the wake-ups of a lockstep loop without a pace): nothing to
    /// allocate or zero. A value recorded all the same is kept as one
    /// beyond the range (its count and the exact maximum), so its
    /// percentiles read as [`Percentiles::RANGE_NS`], flagged by
    /// [`Percentiles::beyond_range`], never as a small latency.
    pub fn unbinned() -> LatencyHistogram {
        LatencyHistogram {
            bins: Box::default(),
            groups: Box::default(),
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
        let bin = (ns / BIN_NS) as usize;
        match self.bins.get_mut(bin) {
            Some(b) if *b < u32::MAX => {
                *b += 1;
                self.groups[bin / GROUP_BINS] += 1;
            }
            // A full bin (4e9 records, 2.5 days at 20 kHz in one bin) keeps
            // its count; the record still counts, as overflow, so that the
            // ranks stay consistent.
            Some(_) | None => self.overflow += 1,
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

    /// Values beyond the bins (at or past [`Percentiles::RANGE_NS`]).
    pub fn overflow(&self) -> u64 {
        self.overflow
    }

    /// The smallest value with at least `q` of the records at or below it,
    /// to the bin's upper edge (or the maximum, if that is smaller); a rank
    /// among the records beyond the bins gives [`Percentiles::RANGE_NS`]
    /// (a lower bound: see [`Percentiles::beyond_range`]). No allocation.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = rank_of(q, self.count);
        let mut seen = 0u64;
        for (g, &in_group) in self.groups.iter().enumerate() {
            if seen + in_group < rank {
                seen += in_group;
                continue;
            }
            let first = g * GROUP_BINS;
            let last = (first + GROUP_BINS).min(BINS);
            for (i, &n) in self.bins[first..last].iter().enumerate() {
                seen += u64::from(n);
                if seen >= rank {
                    let edge_ns = (first + i) as u64 * BIN_NS + BIN_NS;
                    return edge_ns.min(self.max_ns);
                }
            }
        }
        Percentiles::RANGE_NS
    }

    /// p50, p99, p99.9, the maximum and the overflow, all of the records
    /// as they are now. No allocation; a bounded pass (see `GROUP_BINS`).
    pub fn percentiles(&self) -> Percentiles {
        Percentiles {
            count: self.count,
            p50_ns: self.quantile_ns(0.5),
            p99_ns: self.quantile_ns(0.99),
            p999_ns: self.quantile_ns(0.999),
            max_ns: self.max_ns,
            overflow: self.overflow,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quantile by sorting, at the histogram's resolution.
    fn sorted_quantile_ns(values: &[u64], q: f64) -> u64 {
        let mut v = values.to_vec();
        v.sort_unstable();
        let x = v[(rank_of(q, v.len() as u64) - 1) as usize];
        if x >= Percentiles::RANGE_NS {
            return Percentiles::RANGE_NS;
        }
        ((x / BIN_NS + 1) * BIN_NS).min(*v.last().unwrap())
    }

    #[test]
    fn grouped_quantiles_equal_those_of_the_sorted_values() {
        let mut h = LatencyHistogram::new();
        let mut values = Vec::new();
        for i in 1..=5000u64 {
            let v = (i * 7919) % 3_000_000; // up to 3 ms, scattered
            h.record(v);
            values.push(v);
        }
        h.record(50_000_000); // beyond the bins
        values.push(50_000_000);
        for q in [0.0, 0.001, 0.5, 0.9, 0.99, 0.999] {
            assert_eq!(h.quantile_ns(q), sorted_quantile_ns(&values, q), "q {q}");
        }
        let p = h.percentiles();
        assert_eq!((p.count, p.overflow, p.max_ns), (5001, 1, 50_000_000));
        assert!(!p.beyond_range(0.999));
        assert!(p.beyond_range(1.0));
    }

    #[test]
    fn an_unbinned_histogram_reports_what_it_got_beyond_its_range() {
        let mut h = LatencyHistogram::unbinned();
        assert_eq!(h.percentiles(), Percentiles::default());
        h.record(700);
        h.record(300);
        let p = h.percentiles();
        assert_eq!((p.count, p.overflow, p.max_ns), (2, 2, 700));
        assert_eq!(p.p50_ns, Percentiles::RANGE_NS);
        assert!(p.beyond_range(0.5));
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
        assert_eq!(p.overflow, 1);
        // The top record is beyond the bins: at least 20 ms, not "the max".
        assert_eq!(h.quantile_ns(1.0), Percentiles::RANGE_NS);
    }

    #[test]
    fn a_percentile_in_the_overflow_is_flagged_and_reported_as_the_range() {
        // 2 % of the wake-ups 30..70 ms late: p99 and p99.9 lie beyond the
        // 20 ms the bins resolve; p50 does not.
        let mut h = LatencyHistogram::new();
        for i in 0..980u64 {
            h.record(10_000 + i);
        }
        for i in 0..20u64 {
            h.record(30_000_000 + i * 2_000_000);
        }
        let p = h.percentiles();
        assert_eq!(p.overflow, 20);
        assert!(!p.beyond_range(0.5));
        assert!(p.p50_ns < 20_000);
        assert!(p.beyond_range(0.99) && p.beyond_range(0.999));
        assert_eq!(p.p99_ns, Percentiles::RANGE_NS);
        assert_eq!(p.p999_ns, Percentiles::RANGE_NS);
        assert_eq!(p.max_ns, 68_000_000);
        // 98 % in range: below that rank in range, above it beyond.
        assert!(!p.beyond_range(0.975));
        assert!(p.beyond_range(0.985));
    }

    #[test]
    fn percentiles_are_of_the_records_when_read_whatever_came_before() {
        // Read, record more, read again: each read is exactly the
        // distribution of everything recorded until it (no pass that
        // spans records, so nothing of a later record leaks into an
        // earlier read or the other way round).
        let mut h = LatencyHistogram::new();
        let mut values = Vec::new();
        for round in 0..5u64 {
            for i in 0..1000u64 {
                let v = 1_000 + ((i * 104_729 + round * 7) % (400_000 * (round + 1)));
                h.record(v);
                values.push(v);
            }
            let p = h.percentiles();
            assert_eq!(p.count, values.len() as u64);
            for (q, got) in [(0.5, p.p50_ns), (0.99, p.p99_ns), (0.999, p.p999_ns)] {
                assert_eq!(got, sorted_quantile_ns(&values, q), "round {round}, q {q}");
            }
        }
    }
}
