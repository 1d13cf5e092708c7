//! How many periods lie between a decision and the start of its action.

/// When the vector decided on the sample at `t_k` reaches the motor.
///
/// - `OneSample`: during `[t_{k+1}, t_{k+2}]`, the computation delay of a
///   drive whose controller answers within the period it sampled in (the
///   paper's timing, and this project's default).
/// - `TwoSample`: during `[t_{k+2}, t_{k+3}]`, a one-cycle pipeline: the
///   step on sample k runs during period k+1 and its vector travels with
///   Command k+2 (fieldbus drives whose round trip does not fit in a
///   period; docs/realtime.md).
///
/// Every state that integrates or predicts across periods (the flux
/// observer's vector history, delay compensation, the speed estimator's
/// torque feed-forward, the speed controllers' observers) follows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ActuationDelay {
    #[default]
    /// During `[t_{k+1}, t_{k+2}]` (the paper's timing).
    OneSample,
    /// During `[t_{k+2}, t_{k+3}]` (a one-cycle pipeline).
    TwoSample,
}

impl ActuationDelay {
    /// Periods from the sample to the start of the decided vector: 1 or 2.
    #[inline]
    pub const fn periods(self) -> usize {
        match self {
            ActuationDelay::OneSample => 1,
            ActuationDelay::TwoSample => 2,
        }
    }

    /// `1` or `2` periods; anything else is `None`.
    pub const fn from_periods(periods: usize) -> Option<ActuationDelay> {
        match periods {
            1 => Some(ActuationDelay::OneSample),
            2 => Some(ActuationDelay::TwoSample),
            _ => None,
        }
    }

    /// Whether the DTC should predict across the vectors in flight with
    /// this delay by default (measured on the paper scenario,
    /// docs/control.md, "Timing"). One sample: off, the paper's
    /// controllers.
    pub const fn default_delay_compensation(self) -> bool {
        match self {
            ActuationDelay::OneSample => false,
            ActuationDelay::TwoSample => TWO_SAMPLE_DELAY_COMPENSATION,
        }
    }
}

/// The measured choice for [`ActuationDelay::TwoSample`] (see
/// [`ActuationDelay::default_delay_compensation`]).
const TWO_SAMPLE_DELAY_COMPENSATION: bool = true;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periods_round_trip() {
        for d in [ActuationDelay::OneSample, ActuationDelay::TwoSample] {
            assert_eq!(ActuationDelay::from_periods(d.periods()), Some(d));
        }
        assert_eq!(ActuationDelay::from_periods(0), None);
        assert_eq!(ActuationDelay::from_periods(3), None);
        assert_eq!(ActuationDelay::default(), ActuationDelay::OneSample);
        assert!(!ActuationDelay::OneSample.default_delay_compensation());
    }
}
