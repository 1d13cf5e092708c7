//! The flight recorder: the loop's last `RtConfig::flight_recorder_periods`
//! periods at full rate, in a ring allocated once before the loop starts.
//!
//! One writer (the loop thread) stores one [`FlightSample`] per period with
//! plain atomic stores: no allocation, no lock, no wait. Readers on other
//! threads ([`FlightReader`]) copy a window out while the loop keeps
//! writing. Each slot is a small seqlock: its stamp is `2n + 1` while
//! sample number `n` is written into it and `2n + 2` once it is complete.
//! A reader takes sample `n` only if it finds `2n + 2` both before and
//! after its copy; otherwise the sample was overwritten (the writer lapped
//! the reader) or torn (written during the copy), and it is counted in the
//! [`CopyReport`], never returned.

use crate::loop_core::Core;
use crate::state::LoopState;
use crate::status::{state_of_word, state_word};
use core::sync::atomic::{fence, AtomicBool, AtomicU64, Ordering};
use pmsm_bus::CanBus;
use pmsm_control::DriveOutput;
use pmsm_core::units::rad_s_to_rpm;
use pmsm_core::{SensorSample, VoltageVector};
use std::sync::Arc;

/// Longest ring `RtConfig::validate` accepts, periods (60 s at 20 kHz,
/// 134 MB).
pub const MAX_FLIGHT_RECORDER_PERIODS: usize = 1_200_000;

/// Bytes one period takes in the ring (its stamp and its words).
pub const FLIGHT_SLOT_BYTES: usize = (WORDS + 1) * 8;

/// One period as the flight recorder keeps it. A value the loop did not
/// have that period (no Feedback, nothing decided, PI's disturbance
/// estimate) is NaN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightSample {
    /// Sample number since the loop started (0, 1, 2, ...; one per period
    /// run, so it only differs from `period` after skipped periods).
    pub index: u64,
    /// Period index k on the absolute grid (skipped periods count).
    pub period: u64,
    /// The controller's speed estimate, rpm.
    pub speed_rpm: f64,
    /// The (ramped) speed reference, rpm.
    pub speed_ref_rpm: f64,
    /// The estimated electromagnetic torque Te, N m.
    pub torque_nm: f64,
    /// The torque reference Te*, N m.
    pub torque_ref_nm: f64,
    /// The estimated stator-flux magnitude |psi_s|, Wb.
    pub flux_wb: f64,
    /// The speed controller's disturbance estimate, rad/s^2.
    pub disturbance_rad_s2: f64,
    /// Phase-a current of the Feedback, A.
    pub i_a_a: f64,
    /// Phase-b current of the Feedback, A.
    pub i_b_a: f64,
    /// The DC-bus voltage the loop works with, V.
    pub dc_bus_v: f64,
    /// The load stand's measured torque, N m.
    pub load_measured_nm: f64,
    /// How late the loop woke for the period, ns.
    pub wake_latency_ns: u64,
    /// The vector Command k carried.
    pub vector: VoltageVector,
    /// The drive state after the period (its fault code, if any).
    pub state: LoopState,
    /// A Feedback was due and did not arrive in time.
    pub feedback_lost: bool,
}

/// Words of a sample in a slot (its index is the stamp's).
const WORDS: usize = 13;

impl FlightSample {
    fn to_words(self) -> [u64; WORDS] {
        let packed = u64::from(self.vector.index())
            | u64::from(self.feedback_lost) << 8
            | state_word(self.state) << 16;
        [
            self.period,
            self.speed_rpm.to_bits(),
            self.speed_ref_rpm.to_bits(),
            self.torque_nm.to_bits(),
            self.torque_ref_nm.to_bits(),
            self.flux_wb.to_bits(),
            self.disturbance_rad_s2.to_bits(),
            self.i_a_a.to_bits(),
            self.i_b_a.to_bits(),
            self.dc_bus_v.to_bits(),
            self.load_measured_nm.to_bits(),
            self.wake_latency_ns,
            packed,
        ]
    }

    fn from_words(index: u64, w: &[u64; WORDS]) -> FlightSample {
        let packed = w[12];
        FlightSample {
            index,
            period: w[0],
            speed_rpm: f64::from_bits(w[1]),
            speed_ref_rpm: f64::from_bits(w[2]),
            torque_nm: f64::from_bits(w[3]),
            torque_ref_nm: f64::from_bits(w[4]),
            flux_wb: f64::from_bits(w[5]),
            disturbance_rad_s2: f64::from_bits(w[6]),
            i_a_a: f64::from_bits(w[7]),
            i_b_a: f64::from_bits(w[8]),
            dc_bus_v: f64::from_bits(w[9]),
            load_measured_nm: f64::from_bits(w[10]),
            wake_latency_ns: w[11],
            vector: VoltageVector::from_index((packed & 0xFF) as u8).unwrap_or(VoltageVector::V0),
            feedback_lost: packed & 0x100 != 0,
            state: state_of_word(packed >> 16),
        }
    }
}

struct Slot {
    /// `2n + 1` while sample n is written, `2n + 2` once it is complete,
    /// 0 before the first.
    stamp: AtomicU64,
    words: [AtomicU64; WORDS],
}

/// The ring, shared by the loop (the only writer) and its readers.
pub(crate) struct FlightRing {
    slots: Box<[Slot]>,
    /// Samples written so far (the next one's number).
    written: AtomicU64,
    /// Times the recorded state entered Fault.
    fault_entries: AtomicU64,
    /// 1 + the number of the first sample of the latest entry into Fault
    /// (0: none yet).
    last_fault: AtomicU64,
    /// The writer's: whether its last sample was in Fault.
    was_fault: AtomicBool,
    period_ns: u64,
}

impl FlightRing {
    /// A ring of `periods` slots, all allocated now (0: no recorder).
    pub(crate) fn new(periods: usize, period_ns: u64) -> FlightRing {
        let slots = (0..periods)
            .map(|_| Slot {
                stamp: AtomicU64::new(0),
                words: core::array::from_fn(|_| AtomicU64::new(0)),
            })
            .collect();
        FlightRing {
            slots,
            written: AtomicU64::new(0),
            fault_entries: AtomicU64::new(0),
            last_fault: AtomicU64::new(0),
            was_fault: AtomicBool::new(false),
            period_ns,
        }
    }

    /// Whether the ring has slots to record into (0 periods: no recorder).
    pub(crate) fn records(&self) -> bool {
        !self.slots.is_empty()
    }

    /// Stores the next sample (one writer only): atomic stores, nothing
    /// else. `sample.index` is ignored: the ring numbers them.
    pub(crate) fn record(&self, sample: &FlightSample) {
        if !self.records() {
            return;
        }
        let n = self.written.load(Ordering::Relaxed);
        let slot = &self.slots[(n % self.slots.len() as u64) as usize];
        slot.stamp.store(2 * n + 1, Ordering::Relaxed);
        fence(Ordering::Release);
        for (cell, w) in slot.words.iter().zip(sample.to_words()) {
            cell.store(w, Ordering::Relaxed);
        }
        slot.stamp.store(2 * n + 2, Ordering::Release);
        let in_fault = sample.state.fault().is_some();
        if in_fault && !self.was_fault.load(Ordering::Relaxed) {
            self.last_fault.store(n + 1, Ordering::Relaxed);
            self.fault_entries.fetch_add(1, Ordering::Release);
        }
        self.was_fault.store(in_fault, Ordering::Relaxed);
        self.written.store(n + 1, Ordering::Release);
    }

    /// Sample `n` if it is complete and unchanged across the copy.
    fn read(&self, n: u64) -> Result<FlightSample, Loss> {
        let slot = &self.slots[(n % self.slots.len() as u64) as usize];
        let want = 2 * n + 2;
        let before = slot.stamp.load(Ordering::Acquire);
        if before < want {
            return Err(Loss::NotWritten);
        }
        if before > want {
            return Err(Loss::Overwritten);
        }
        let mut words = [0u64; WORDS];
        for (w, cell) in words.iter_mut().zip(&slot.words) {
            *w = cell.load(Ordering::Relaxed);
        }
        fence(Ordering::Acquire);
        if slot.stamp.load(Ordering::Relaxed) != before {
            return Err(Loss::Torn);
        }
        Ok(FlightSample::from_words(n, &words))
    }
}

/// Why a sample of a window is missing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Loss {
    Overwritten,
    Torn,
    NotWritten,
}

/// What a copy of a window found: every sample number of the window is
/// in exactly one of `copied`, `overwritten`, `torn`, `not_written`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CopyReport {
    /// Samples the window asked for.
    pub requested: u64,
    /// Samples copied out (complete, in order, each once).
    pub copied: u64,
    /// Samples the writer had already replaced when the reader got to
    /// them (the reader was too slow, or the window reaches further back
    /// than the ring).
    pub overwritten: u64,
    /// Samples the writer rewrote while the reader copied them.
    pub torn: u64,
    /// Samples not written yet (the window reaches past the loop's
    /// newest sample).
    pub not_written: u64,
}

impl CopyReport {
    /// Samples of the window that are not in the copy.
    pub fn lost(&self) -> u64 {
        self.overwritten + self.torn + self.not_written
    }
}

/// A window asked for that the ring cannot hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("a window of {asked} samples is longer than the flight recorder's ring of {capacity}")]
pub struct WindowTooLong {
    /// Samples asked for.
    pub asked: u64,
    /// The ring's size.
    pub capacity: u64,
}

/// A reader of the loop's flight recorder, for any thread (cheap to
/// clone). It never makes the loop wait.
#[derive(Clone)]
pub struct FlightReader {
    ring: Arc<FlightRing>,
}

impl std::fmt::Debug for FlightReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FlightReader")
            .field("capacity", &self.capacity())
            .field("written", &self.written())
            .finish()
    }
}

impl FlightReader {
    pub(crate) fn new(ring: Arc<FlightRing>) -> FlightReader {
        FlightReader { ring }
    }

    /// Samples the ring holds (`RtConfig::flight_recorder_periods`).
    pub fn capacity(&self) -> u64 {
        self.ring.slots.len() as u64
    }

    /// The loop's period, s (the time of period k is `k * period_s`).
    pub fn period_s(&self) -> f64 {
        self.ring.period_ns as f64 * 1e-9
    }

    /// Samples written so far: the next sample's number.
    pub fn written(&self) -> u64 {
        self.ring.written.load(Ordering::Acquire)
    }

    /// How many times the recorded state entered Fault, and the number of
    /// the first sample of the latest entry (`None`: never). Two entries
    /// between calls show as a count that moved by two and the latest
    /// entry's sample.
    pub fn fault_entries(&self) -> (u64, Option<u64>) {
        let count = self.ring.fault_entries.load(Ordering::Acquire);
        let last = self.ring.last_fault.load(Ordering::Relaxed);
        (count, last.checked_sub(1))
    }

    /// Copies samples `first .. end` (sample numbers) into `out` (cleared
    /// first), oldest first, while the loop keeps writing: a sample
    /// overwritten, torn or not yet written is counted, not copied. Does
    /// not allocate when `out` has room for the window.
    pub fn copy(
        &self,
        first: u64,
        end: u64,
        out: &mut Vec<FlightSample>,
    ) -> Result<CopyReport, WindowTooLong> {
        let asked = end.saturating_sub(first);
        if asked > self.capacity() {
            return Err(WindowTooLong {
                asked,
                capacity: self.capacity(),
            });
        }
        out.clear();
        out.reserve(asked as usize);
        let mut report = CopyReport {
            requested: asked,
            ..CopyReport::default()
        };
        for n in first..end {
            match self.ring.read(n) {
                Ok(s) => {
                    out.push(s);
                    report.copied += 1;
                }
                Err(Loss::Overwritten) => report.overwritten += 1,
                Err(Loss::Torn) => report.torn += 1,
                Err(Loss::NotWritten) => report.not_written += 1,
            }
        }
        Ok(report)
    }
}

impl<B: CanBus> Core<'_, B> {
    /// The period into the flight recorder: what Command k carried, what
    /// the Feedback said and what the controller decided on it.
    pub(crate) fn record_flight(
        &self,
        k: u64,
        vector: VoltageVector,
        wake_latency_ns: u64,
        feedback_period: Option<u64>,
        sample: &Option<SensorSample>,
        output: &Option<DriveOutput>,
    ) {
        // Without a recorder the sample would be built for nothing, every
        // period (the HIL runner's loops keep none).
        if !self.flight.records() {
            return;
        }
        let nan = f64::NAN;
        let o = output.as_ref();
        let s = sample.as_ref();
        self.flight.record(&FlightSample {
            index: 0,
            period: k,
            speed_rpm: o.map_or(nan, |o| rad_s_to_rpm(o.omega_est_rad_s)),
            speed_ref_rpm: self.reference.now_rpm,
            torque_nm: o.map_or(nan, |o| o.torque_est_nm),
            torque_ref_nm: o.map_or(nan, |o| o.torque_ref_nm),
            flux_wb: o.map_or(nan, |o| o.flux_est_wb),
            disturbance_rad_s2: o.map_or(nan, |o| o.disturbance_est_rad_s2),
            i_a_a: s.map_or(nan, |s| s.i_a_a),
            i_b_a: s.map_or(nan, |s| s.i_b_a),
            dc_bus_v: self.dc_bus_v,
            load_measured_nm: self.load_measured_nm,
            wake_latency_ns,
            vector,
            state: self.state,
            feedback_lost: feedback_period.is_some() && sample.is_none(),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::FaultCode;

    /// A sample whose every field is a function of `n` (to check that a
    /// copied sample is whole and is sample n).
    fn sample_of(n: u64) -> FlightSample {
        let x = n as f64;
        FlightSample {
            index: 0,
            period: n + n / 100,
            speed_rpm: x,
            speed_ref_rpm: x + 0.5,
            torque_nm: -x,
            torque_ref_nm: x * 2.0,
            flux_wb: x * 3.0,
            disturbance_rad_s2: x * 4.0,
            i_a_a: x * 5.0,
            i_b_a: x * 6.0,
            dc_bus_v: x * 7.0,
            load_measured_nm: x * 8.0,
            wake_latency_ns: n * 9,
            vector: VoltageVector::from_index((n % 8) as u8).unwrap(),
            state: if n % 1000 >= 990 {
                LoopState::Fault(FaultCode::HeartbeatLost)
            } else {
                LoopState::Running
            },
            feedback_lost: n.is_multiple_of(3),
        }
    }

    fn is_whole(s: &FlightSample) -> bool {
        FlightSample { index: 0, ..*s } == sample_of(s.index)
    }

    #[test]
    fn samples_read_back_as_written_and_the_ring_wraps() {
        let ring = Arc::new(FlightRing::new(100, 50_000));
        let reader = FlightReader::new(Arc::clone(&ring));
        for n in 0..250 {
            ring.record(&sample_of(n));
        }
        assert_eq!(reader.written(), 250);
        let mut out = Vec::new();
        // The last 100 are there; the ones before were overwritten; the
        // future is not written.
        let r = reader.copy(150, 250, &mut out).unwrap();
        assert_eq!((r.copied, r.lost()), (100, 0));
        assert!(out.iter().all(is_whole));
        assert_eq!(out.first().unwrap().index, 150);
        assert_eq!(out.last().unwrap().index, 249);
        let r = reader.copy(120, 200, &mut out).unwrap();
        assert_eq!((r.copied, r.overwritten), (50, 30));
        assert_eq!(out[0].index, 150);
        let r = reader.copy(240, 260, &mut out).unwrap();
        assert_eq!((r.copied, r.not_written), (10, 10));
        assert_eq!(
            reader.copy(0, 101, &mut out),
            Err(WindowTooLong {
                asked: 101,
                capacity: 100
            })
        );
    }

    #[test]
    fn fault_entries_are_counted_with_their_first_sample() {
        let ring = Arc::new(FlightRing::new(10, 50_000));
        let reader = FlightReader::new(Arc::clone(&ring));
        assert_eq!(reader.fault_entries(), (0, None));
        for n in 0..2_000 {
            ring.record(&sample_of(n));
        }
        // Fault over samples 990..1000 and 1990..2000: two entries.
        assert_eq!(reader.fault_entries(), (2, Some(1990)));
    }

    #[test]
    fn a_slot_takes_what_the_memory_figure_says() {
        assert_eq!(core::mem::size_of::<Slot>(), FLIGHT_SLOT_BYTES);
        assert_eq!(FLIGHT_SLOT_BYTES, 112);
    }

    #[test]
    fn an_empty_ring_records_nothing() {
        let ring = Arc::new(FlightRing::new(0, 50_000));
        ring.record(&sample_of(1));
        let reader = FlightReader::new(ring);
        let mut out = Vec::new();
        assert_eq!(reader.written(), 0);
        assert_eq!(reader.copy(0, 0, &mut out).unwrap().requested, 0);
        assert!(reader.copy(0, 1, &mut out).is_err());
    }

    #[test]
    fn a_reader_overtaken_by_the_writer_never_returns_a_torn_or_repeated_sample() {
        // A small ring and a writer that never pauses: the reader, copying
        // the whole ring each time, is lapped over and over. The writer
        // runs until the reader has copied a million samples and has been
        // overtaken (or 30 s have passed, which fails the test).
        const CAP: u64 = 64;
        let ring = Arc::new(FlightRing::new(CAP as usize, 50_000));
        let reader = FlightReader::new(Arc::clone(&ring));
        let stop = Arc::new(AtomicBool::new(false));
        let writer = {
            let (ring, stop) = (Arc::clone(&ring), Arc::clone(&stop));
            std::thread::spawn(move || {
                let mut n = 0;
                while !stop.load(Ordering::Relaxed) {
                    ring.record(&sample_of(n));
                    n += 1;
                }
            })
        };
        let mut out = Vec::with_capacity(CAP as usize);
        let (mut copies, mut copied, mut overwritten, mut torn) = (0u64, 0u64, 0u64, 0u64);
        let started = std::time::Instant::now();
        while (overwritten + torn == 0 || copied < 1_000_000)
            && started.elapsed() < std::time::Duration::from_secs(30)
        {
            let end = reader.written();
            let first = end.saturating_sub(CAP);
            let r = reader.copy(first, end, &mut out).unwrap();
            assert_eq!(r.copied + r.lost(), end - first);
            assert_eq!(r.copied, out.len() as u64);
            assert_eq!(r.not_written, 0, "every sample below written() is written");
            for pair in out.windows(2) {
                assert!(pair[0].index < pair[1].index, "in order, each once");
                assert!(pair[0].period < pair[1].period);
            }
            for s in &out {
                assert!(is_whole(s), "sample {} is torn: {s:?}", s.index);
                assert!((first..end).contains(&s.index));
            }
            copies += 1;
            copied += r.copied;
            overwritten += r.overwritten;
            torn += r.torn;
        }
        stop.store(true, Ordering::Relaxed);
        writer.join().unwrap();
        println!(
            "{copies} copies: {copied} samples copied, {overwritten} overwritten, {torn} torn"
        );
        assert!(overwritten + torn > 0, "the writer overtook the reader");
        assert!(copied > 0);
    }
}
