//! The experiment's metrics (`pmsm_experiment::metrics`) on telemetry
//! windows. Each window carries the speed's last value and its minimum and
//! maximum over the window, so the peak, the dip and "outside the band"
//! are exact at the loop's full rate; band crossings are placed to within
//! one window.

use pmsm_api::{Field, TelemetryWindow};
use pmsm_core::SAMPLE_PERIOD_S;
use pmsm_experiment::metrics::{
    overshoot_pct, recovery_time_s, ripple_pp, settling_time_s, speed_drop,
};
use serde::Serialize;

/// The speed of windows after a command, time from the command.
#[derive(Debug, Clone, Default)]
pub struct SpeedLog {
    /// End of each window, s after the period the command was applied at.
    pub t_s: Vec<f64>,
    /// The speed's last value per window, rpm.
    pub last_rpm: Vec<f64>,
    /// Its minimum, rpm.
    pub min_rpm: Vec<f64>,
    /// Its maximum, rpm.
    pub max_rpm: Vec<f64>,
    /// Samples lost (by this client or the loop) over the log.
    pub lost_samples: u64,
}

impl SpeedLog {
    /// Adds `w` if it ends at or after period `from_period`; windows with
    /// no speed are skipped. Returns false for a window before it.
    pub fn push(&mut self, w: &TelemetryWindow, from_period: u64) -> bool {
        if w.period < from_period {
            return false;
        }
        self.lost_samples += w.lost + w.loop_dropped;
        let Some(s) = w.values.get(&Field::SpeedRpm) else {
            return true;
        };
        let t = (w.period - from_period) as f64 * SAMPLE_PERIOD_S;
        // Two windows can end at the same period only in a broken stream;
        // the metrics need strictly increasing time.
        if self.t_s.last().is_some_and(|&last| t <= last) {
            return true;
        }
        self.t_s.push(t);
        self.last_rpm.push(s.last);
        self.min_rpm.push(s.min);
        self.max_rpm.push(s.max);
        true
    }

    /// Loop time the log covers, s.
    pub fn span_s(&self) -> f64 {
        self.t_s.last().copied().unwrap_or(0.0)
    }

    fn is_usable(&self) -> bool {
        self.t_s.len() >= 2
            && self
                .last_rpm
                .iter()
                .chain(&self.min_rpm)
                .chain(&self.max_rpm)
                .all(|v| v.is_finite())
    }

    /// Per window, the extreme farther from `target`: the one that decides
    /// whether the window leaves the band.
    fn worst(&self, target: f64) -> Vec<f64> {
        self.min_rpm
            .iter()
            .zip(&self.max_rpm)
            .map(|(&lo, &hi)| {
                if (lo - target).abs() > (hi - target).abs() {
                    lo
                } else {
                    hi
                }
            })
            .collect()
    }
}

/// Why the log cannot be judged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    /// Too few windows, or non-finite speeds.
    #[error("the telemetry holds too few or non-finite speed windows to judge the step")]
    NoData,
    /// Samples were lost: a dip or peak may be missing.
    #[error(
        "{0} telemetry samples were lost during the step: the metrics cannot vouch for the peak \
         or the dip (lower --rate)"
    )]
    Lost(u64),
}

/// A speed step's metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpeedStepMetrics {
    /// From, rpm.
    pub from_rpm: f64,
    /// To, rpm.
    pub to_rpm: f64,
    /// Band half-width, rpm.
    pub band_rpm: f64,
    /// Time after which the speed stays in the band, ms; None if it never
    /// does within the log.
    pub settling_ms: Option<f64>,
    /// Peak beyond the target, % of the step.
    pub overshoot_pct: f64,
    /// Peak-to-peak speed over the log's last `ripple_window_s`, rpm.
    pub ripple_rpm: f64,
    /// Width of the telemetry windows, ms (the resolution of the times).
    pub resolution_ms: f64,
}

/// A load step's metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoadStepMetrics {
    /// The speed reference, rpm.
    pub reference_rpm: f64,
    /// Band half-width, rpm.
    pub band_rpm: f64,
    /// Largest fall of the speed below the reference after the step, rpm.
    pub drop_rpm: f64,
    /// Time until the speed is back in the band for good, ms; None if not
    /// within the log.
    pub recovery_ms: Option<f64>,
    /// Width of the telemetry windows, ms.
    pub resolution_ms: f64,
}

fn check(log: &SpeedLog) -> Result<(), StepError> {
    if log.lost_samples > 0 {
        return Err(StepError::Lost(log.lost_samples));
    }
    if !log.is_usable() {
        return Err(StepError::NoData);
    }
    Ok(())
}

/// In the step's own coordinates: 0 at `from`, positive towards `to`.
fn towards(values: &[f64], from: f64, sign: f64) -> Vec<f64> {
    values.iter().map(|v| (v - from) * sign).collect()
}

/// A speed step `from_rpm -> to_rpm` judged on `log`; the ripple over the
/// last `ripple_window_s` of it.
pub fn speed_step(
    log: &SpeedLog,
    from_rpm: f64,
    to_rpm: f64,
    band_rpm: f64,
    ripple_window_s: f64,
    resolution_ms: f64,
) -> Result<SpeedStepMetrics, StepError> {
    check(log)?;
    let sign = if to_rpm >= from_rpm { 1.0 } else { -1.0 };
    let step = (to_rpm - from_rpm).abs();
    let end = f64::INFINITY;
    let worst = towards(&log.worst(to_rpm), from_rpm, sign);
    let peak_side = if sign > 0.0 {
        &log.max_rpm
    } else {
        &log.min_rpm
    };
    let peak = towards(peak_side, from_rpm, sign);
    let ripple_from = log.span_s() - ripple_window_s;
    let (rt, rv) = interleave(log);
    Ok(SpeedStepMetrics {
        from_rpm,
        to_rpm,
        band_rpm,
        settling_ms: settling_time_s(&log.t_s, &worst, step, band_rpm, 0.0, end).map(|t| t * 1e3),
        overshoot_pct: if step > 0.0 {
            overshoot_pct(&log.t_s, &peak, step, end)
        } else {
            0.0
        },
        ripple_rpm: ripple_pp(&rt, &rv, ripple_from, end),
        resolution_ms,
    })
}

/// A load step at speed reference `reference_rpm` judged on `log`.
pub fn load_step(
    log: &SpeedLog,
    reference_rpm: f64,
    band_rpm: f64,
    resolution_ms: f64,
) -> Result<LoadStepMetrics, StepError> {
    check(log)?;
    // A load opposes the rotation: at a negative speed it "drops" upwards.
    let sign = if reference_rpm >= 0.0 { 1.0 } else { -1.0 };
    let dip_side = if sign > 0.0 {
        &log.min_rpm
    } else {
        &log.max_rpm
    };
    let dip = towards(dip_side, 0.0, sign);
    let worst = towards(&log.worst(reference_rpm), 0.0, sign);
    let reference = reference_rpm * sign;
    Ok(LoadStepMetrics {
        reference_rpm,
        band_rpm,
        drop_rpm: speed_drop(&log.t_s, &dip, reference, 0.0),
        recovery_ms: recovery_time_s(&log.t_s, &worst, reference, band_rpm, 0.0).map(|t| t * 1e3),
        resolution_ms,
    })
}

/// Each window's minimum and maximum as two samples at its time, so that
/// `ripple_pp` sees the whole range.
fn interleave(log: &SpeedLog) -> (Vec<f64>, Vec<f64>) {
    let mut t = Vec::with_capacity(2 * log.t_s.len());
    let mut v = Vec::with_capacity(2 * log.t_s.len());
    for ((&tk, &lo), &hi) in log.t_s.iter().zip(&log.min_rpm).zip(&log.max_rpm) {
        t.extend([tk, tk]);
        v.extend([lo, hi]);
    }
    (t, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Windows of 10 periods of a first-order rise to `to` with a dip.
    fn log_of(f: impl Fn(f64) -> f64, windows: usize) -> SpeedLog {
        let mut log = SpeedLog::default();
        for k in 1..=windows {
            let period = (k * 10) as u64;
            let samples: Vec<f64> = (0..10)
                .map(|j| f(((k - 1) * 10 + j + 1) as f64 * SAMPLE_PERIOD_S))
                .collect();
            let w = TelemetryWindow {
                seq: k as u64,
                period,
                t_s: period as f64 * SAMPLE_PERIOD_S,
                samples: 10,
                lost: 0,
                loop_dropped: 0,
                state: "running".into(),
                fault_code: 0,
                active_mask: None,
                latched_mask: None,
                warnings_mask: None,
                first_fault: None,
                last_command_id: None,
                values: [(
                    Field::SpeedRpm,
                    pmsm_api::FieldStat {
                        last: samples[9],
                        min: samples.iter().copied().fold(f64::INFINITY, f64::min),
                        max: samples.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    },
                )]
                .into(),
            };
            log.push(&w, 0);
        }
        log
    }

    #[test]
    fn a_first_order_rise_settles_where_theory_says() {
        // 1000 (1 - e^{-t/tau}) enters the 2 % band at tau ln 50.
        let tau = 2e-3;
        let log = log_of(|t| 1000.0 * (1.0 - (-t / tau).exp()), 600);
        let m = speed_step(&log, 0.0, 1000.0, 20.0, 0.1, 0.5).unwrap();
        let expected_ms = tau * 50f64.ln() * 1e3;
        let got = m.settling_ms.unwrap();
        assert!((got - expected_ms).abs() <= 0.5, "{got} vs {expected_ms}");
        assert_eq!(m.overshoot_pct, 0.0);
        assert!(m.ripple_rpm < 1e-6);
    }

    #[test]
    fn a_short_dip_inside_one_window_is_the_drop() {
        // 1000 rpm with a 30 rpm dip lasting 2 periods (inside one window).
        let dip = |t: f64| {
            if (0.01..0.0101).contains(&t) {
                970.0
            } else {
                1000.0
            }
        };
        let log = log_of(dip, 400);
        let m = load_step(&log, 1000.0, 20.0, 0.5).unwrap();
        assert!((m.drop_rpm - 30.0).abs() < 1e-9, "{}", m.drop_rpm);
        let recovery = m.recovery_ms.unwrap();
        // Back in the band one window (0.5 ms) after the dips window.
        assert!(recovery > 10.0 && recovery <= 11.0, "{recovery}");
    }

    #[test]
    fn a_step_down_overshoots_below() {
        let log = log_of(|_| 490.0, 200);
        let m = speed_step(&log, 1000.0, 500.0, 10.0, 0.01, 0.5).unwrap();
        assert!((m.overshoot_pct - 2.0).abs() < 0.1, "{}", m.overshoot_pct);
        assert_eq!(m.settling_ms, Some(0.0));
    }

    #[test]
    fn lost_samples_refuse_the_verdict() {
        let mut log = log_of(|_| 1000.0, 10);
        log.lost_samples = 3;
        assert_eq!(load_step(&log, 1000.0, 20.0, 0.5), Err(StepError::Lost(3)));
        assert_eq!(
            load_step(&SpeedLog::default(), 1000.0, 20.0, 0.5),
            Err(StepError::NoData)
        );
    }
}
