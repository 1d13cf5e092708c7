//! Decimation of the loop's samples to one subscriber's rate: windows of
//! whole periods on the loop's grid, each field's last, min and max over
//! the window (so a short dip survives), and the count of samples the
//! subscriber lost since its previous window.

use crate::sample::{field_index, Sample};
use crate::telemetry::Batch;
use pmsm_api::{Field, FieldStat, TelemetryWindow};
use std::collections::BTreeMap;

/// One subscriber's decimation state.
#[derive(Debug)]
pub struct Decimator {
    fields: Vec<(Field, usize)>,
    periods_per_window: u64,
    period_s: f64,
    window: Option<u64>,
    stats: Vec<FieldStat>,
    samples: u64,
    last: Option<Sample>,
    seq: u64,
    lost: u64,
    loop_dropped: u64,
    expected_seq: Option<u64>,
    gaps_seen: Option<u64>,
}

impl Decimator {
    /// `rate_hz` windows per second of loop time, over `fields`.
    pub fn new(rate_hz: f64, fields: &[Field], period_s: f64) -> Decimator {
        let per = (1.0 / (rate_hz * period_s)).round().max(1.0) as u64;
        let mut fields: Vec<(Field, usize)> =
            fields.iter().map(|f| (*f, field_index(*f))).collect();
        fields.sort();
        fields.dedup();
        Decimator {
            fields,
            periods_per_window: per,
            period_s,
            window: None,
            stats: Vec::new(),
            samples: 0,
            last: None,
            seq: 0,
            lost: 0,
            loop_dropped: 0,
            expected_seq: None,
            gaps_seen: None,
        }
    }

    /// Periods per window.
    #[cfg(test)]
    pub fn periods_per_window(&self) -> u64 {
        self.periods_per_window
    }

    /// Samples this subscriber did not get (its queue was full, or it fell
    /// behind the broadcast): reported in the next window.
    pub fn note_lost(&mut self, samples: u64) {
        self.lost += samples;
    }

    /// A batch this subscriber has no room for: its samples are lost, at
    /// no cost per sample, but for the last one, which starts a window of
    /// its own (the stream's end still shows the latest state).
    pub fn skip_batch(&mut self, batch: &Batch) {
        self.lost += self.samples;
        self.samples = 0;
        self.window = None;
        self.last = None;
        if let Some(e) = self.expected_seq {
            self.lost += batch.first_seq.saturating_sub(e);
        }
        self.expected_seq = Some(batch.end_seq());
        if let Some(g) = self.gaps_seen {
            self.loop_dropped += batch.gaps_total.saturating_sub(g);
        }
        self.gaps_seen = Some(batch.gaps_total);
        if let Some((last, skipped)) = batch.samples.split_last() {
            self.lost += skipped.len() as u64;
            let mut none = Vec::new();
            self.push(last, &mut none);
            // A window it closed cannot be sent either: its samples are
            // lost, and its counts carry over to the next one.
            for w in none {
                self.lost += w.samples + w.lost;
                self.loop_dropped += w.loop_dropped;
                self.seq -= 1;
            }
        }
    }

    /// Takes a batch; completed windows are appended to `out`.
    pub fn push_batch(&mut self, batch: &Batch, out: &mut Vec<TelemetryWindow>) {
        if let Some(e) = self.expected_seq {
            self.lost += batch.first_seq.saturating_sub(e);
        }
        self.expected_seq = Some(batch.end_seq());
        if let Some(g) = self.gaps_seen {
            self.loop_dropped += batch.gaps_total.saturating_sub(g);
        }
        self.gaps_seen = Some(batch.gaps_total);
        for s in &batch.samples {
            self.push(s, out);
        }
    }

    fn push(&mut self, s: &Sample, out: &mut Vec<TelemetryWindow>) {
        let w = s.period / self.periods_per_window;
        if self.window.is_some_and(|cur| cur != w) {
            self.emit(out);
        }
        if self.samples == 0 {
            self.window = Some(w);
            self.stats.clear();
            self.stats.extend(
                self.fields
                    .iter()
                    .map(|(_, i)| FieldStat::new(s.values[*i])),
            );
        } else {
            for (stat, (_, i)) in self.stats.iter_mut().zip(&self.fields) {
                stat.push(s.values[*i]);
            }
        }
        self.samples += 1;
        self.last = Some(*s);
        // The window's last period is in: no need to wait for the next one.
        if (s.period + 1).is_multiple_of(self.periods_per_window) {
            self.emit(out);
        }
    }

    /// Ends the window under way early (the stream ends): it is sent
    /// with the samples it has.
    pub fn flush(&mut self, out: &mut Vec<TelemetryWindow>) {
        self.emit(out);
    }

    fn emit(&mut self, out: &mut Vec<TelemetryWindow>) {
        let Some(last) = self.last.take() else {
            return;
        };
        if self.samples == 0 {
            return;
        }
        let values: BTreeMap<Field, FieldStat> = self
            .fields
            .iter()
            .map(|(f, _)| *f)
            .zip(self.stats.iter().copied())
            .collect();
        out.push(TelemetryWindow {
            seq: self.seq,
            period: last.period,
            t_s: last.period as f64 * self.period_s,
            samples: self.samples,
            lost: std::mem::take(&mut self.lost),
            loop_dropped: std::mem::take(&mut self.loop_dropped),
            state: last.state.name().to_string(),
            fault_code: crate::state::fault_code(last.state),
            active_mask: Some(last.faults.active_mask),
            latched_mask: Some(last.faults.latched_mask),
            warnings_mask: Some(last.faults.warnings_mask),
            first_fault: Some(last.faults.first_fault),
            last_command_id: last.last_command_id,
            values,
        });
        self.seq += 1;
        self.samples = 0;
        self.window = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::FIELD_COUNT;
    use crate::state::DriveState;

    fn sample(period: u64, speed: f64) -> Sample {
        let mut values = [0.0; FIELD_COUNT];
        values[field_index(Field::SpeedRpm)] = speed;
        Sample {
            period,
            values,
            state: DriveState::Running,
            last_command_id: None,
            faults: crate::sample::SampleFaults::default(),
        }
    }

    fn batch(first_seq: u64, periods: std::ops::Range<u64>, speed: impl Fn(u64) -> f64) -> Batch {
        Batch {
            first_seq,
            samples: periods.map(|p| sample(p, speed(p))).collect(),
            gaps_total: 0,
        }
    }

    #[test]
    fn windows_keep_a_short_dip_and_count_lost_samples() {
        // 2 kHz from a 20 kHz loop: 10 periods a window.
        let mut d = Decimator::new(2000.0, &[Field::SpeedRpm], 50e-6);
        assert_eq!(d.periods_per_window(), 10);
        let mut out = Vec::new();
        d.push_batch(
            &batch(0, 0..25, |p| if p == 13 { 900.0 } else { 1000.0 }),
            &mut out,
        );
        assert_eq!(out.len(), 2);
        let w = &out[1];
        assert_eq!((w.seq, w.period, w.samples, w.lost), (1, 19, 10, 0));
        assert_eq!(
            w.values[&Field::SpeedRpm],
            FieldStat {
                last: 1000.0,
                min: 900.0,
                max: 1000.0
            }
        );
        // Samples 25..40 never reached this subscriber.
        out.clear();
        d.push_batch(&batch(40, 40..50, |_| 1000.0), &mut out);
        assert_eq!(out.len(), 2, "{out:?}");
        assert_eq!(out[0].samples, 5);
        assert_eq!(out[0].lost, 15);
        assert_eq!(out[1].lost, 0);
        // A batch skipped for want of room counts whole.
        out.clear();
        d.skip_batch(&batch(50, 50..60, |_| 1000.0));
        d.push_batch(&batch(60, 60..70, |_| 1000.0), &mut out);
        // (Its last sample closed its window, which had no room either.)
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!((out[0].samples, out[0].lost), (10, 10));
        // A skipped batch whose last sample opens a window: it is sent
        // with the next batch's samples.
        out.clear();
        d.skip_batch(&batch(70, 70..75, |_| 1000.0));
        d.push_batch(&batch(75, 75..80, |_| 1000.0), &mut out);
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!((out[0].samples, out[0].lost), (6, 4));
    }

    #[test]
    fn full_rate_is_one_sample_per_window() {
        let mut d = Decimator::new(20_000.0, &[Field::SpeedRpm, Field::SpeedRpm], 50e-6);
        let mut out = Vec::new();
        d.push_batch(&batch(0, 0..5, |p| p as f64), &mut out);
        assert_eq!(out.len(), 5);
        assert!(out.iter().all(|w| w.samples == 1 && w.values.len() == 1));
    }
}
