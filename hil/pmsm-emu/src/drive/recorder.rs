//! The true-state trace of the present run: one row per Command, in a
//! buffer reserved up front, so the per-period path never allocates; rows
//! beyond it are counted, not recorded.

use crate::trace::{EmuRun, TruePoint};
use pmsm_core::units::rad_s_to_rpm;
use pmsm_plant::PlantState;
use std::collections::TryReserveError;

/// Records the true state of one run at a time.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TrueStateRecorder {
    points: Vec<TruePoint>,
    /// Rows reserved per run (0: no trace).
    capacity: usize,
    /// Rows of the present run not recorded (buffer full).
    dropped: u64,
}

impl TrueStateRecorder {
    /// Reserves `capacity` rows; an allocation the system refuses is an
    /// error, not an abort.
    pub(crate) fn new(capacity: usize) -> Result<TrueStateRecorder, TryReserveError> {
        let mut points = Vec::new();
        points.try_reserve_exact(capacity)?;
        Ok(TrueStateRecorder {
            points,
            capacity,
            dropped: 0,
        })
    }

    /// Records the state that answered Command `sequence`.
    pub(crate) fn record(&mut self, sequence: u8, s: &PlantState) {
        if self.capacity == 0 {
            return;
        }
        if self.points.len() >= self.capacity.min(self.points.capacity()) {
            self.dropped += 1;
            return;
        }
        self.points.push(TruePoint {
            sequence,
            time_s: s.time_s,
            speed_rpm: rad_s_to_rpm(s.omega_m_rad_s),
            torque_em_nm: s.torque_em_nm,
            load_torque_nm: s.load_torque_nm,
            flux_wb: s.psi_s_wb,
        });
    }

    /// Rows of the present run recorded so far.
    pub(crate) fn len(&self) -> usize {
        self.points.len()
    }

    /// Takes `buffer` (emptied) for the present run's rows if the run has
    /// none yet and it holds `capacity` rows: a buffer whose pages an
    /// earlier run wrote costs no page faults to fill again. Otherwise it
    /// is dropped.
    pub(crate) fn reuse_buffer(&mut self, mut buffer: Vec<TruePoint>) {
        if self.points.is_empty() && buffer.capacity() >= self.capacity {
            buffer.clear();
            self.points = buffer;
        }
    }

    /// Whether the present run has no row.
    pub(crate) fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Rows of the present run not recorded so far.
    pub(crate) fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Ends the present run as run `index` and starts an empty one. If the
    /// next run's buffer cannot be had, that run records nothing and
    /// counts every row as dropped.
    pub(crate) fn take_run(&mut self, index: u32) -> EmuRun {
        let mut points = std::mem::take(&mut self.points);
        points.shrink_to_fit();
        if self.points.try_reserve_exact(self.capacity).is_err() {
            self.points = Vec::new();
        }
        let dropped = std::mem::take(&mut self.dropped);
        EmuRun {
            index,
            points,
            dropped,
            run_id: 0,
            ended: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(time_s: f64) -> PlantState {
        PlantState {
            time_s,
            ..pmsm_plant::Plant::new(pmsm_plant::PlantConfig::default()).state()
        }
    }

    #[test]
    fn rows_beyond_the_capacity_are_counted_per_run() {
        let mut r = TrueStateRecorder::new(2).unwrap();
        for k in 0..5 {
            r.record(k, &state(f64::from(k)));
        }
        assert_eq!(r.dropped(), 3);
        let run = r.take_run(7);
        assert_eq!((run.index, run.points.len(), run.dropped), (7, 2, 3));
        assert_eq!(run.points[1].sequence, 1);
        assert!(r.is_empty());
        assert_eq!(r.dropped(), 0);
        r.record(9, &state(9.0));
        assert_eq!(r.take_run(8).points.len(), 1);
    }

    #[test]
    fn no_capacity_records_and_drops_nothing() {
        let mut r = TrueStateRecorder::new(0).unwrap();
        r.record(0, &state(0.0));
        assert!(r.is_empty());
        assert_eq!(r.dropped(), 0);
    }

    #[test]
    fn an_impossible_reservation_is_an_error() {
        assert!(TrueStateRecorder::new(usize::MAX).is_err());
    }
}
