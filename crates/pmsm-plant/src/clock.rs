//! The plant clock counts integer picoseconds.
//!
//! Integer time keeps period boundaries exact over any run length (0.3 s is
//! exactly period 6000, not 0.29999999999997 s) and makes the comparison of
//! a load instant with a sub-step boundary exact.

/// Picoseconds per second.
pub(crate) const PS_PER_S: f64 = 1e12;
/// Furthest time the plant clock and the load schedule accept, s.
pub const MAX_TIME_S: f64 = 1.0e6;

/// Seconds to picoseconds, rounded to the nearest: the plant clock's
/// instant for `seconds` (what a load event at `seconds` is scheduled at);
/// `None` for negative, non-finite or beyond `MAX_TIME_S`.
pub fn time_s_to_ps(seconds: f64) -> Option<u64> {
    s_to_ps(seconds)
}

/// Seconds to picoseconds, rounded; `None` for negative, non-finite or
/// beyond `MAX_TIME_S`.
pub(crate) fn s_to_ps(seconds: f64) -> Option<u64> {
    if seconds.is_finite() && (0.0..=MAX_TIME_S).contains(&seconds) {
        Some(libm::round(seconds * PS_PER_S) as u64)
    } else {
        None
    }
}

pub(crate) fn ps_to_s(ps: u64) -> f64 {
    ps as f64 / PS_PER_S
}

/// Duration from `from` to `to` in seconds (zero when `to < from`).
pub(crate) fn span_s(from: u64, to: u64) -> f64 {
    to.saturating_sub(from) as f64 / PS_PER_S
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn period_is_exact() {
        assert_eq!(s_to_ps(pmsm_core::SAMPLE_PERIOD_S), Some(50_000_000));
        assert_eq!(s_to_ps(0.3), Some(300_000_000_000));
        assert_eq!(s_to_ps(-1e-9), None);
        assert_eq!(s_to_ps(f64::INFINITY), None);
        assert_eq!(ps_to_s(300_000_000_000), 0.3);
    }
}
