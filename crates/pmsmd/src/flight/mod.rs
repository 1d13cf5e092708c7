//! The loop's flight recorder on the daemon's side: copying a window out
//! of `pmsm_rt`'s ring (while the loop keeps writing) into a dump file,
//! on a `dump` request ([`FlightService::dump_request`]) or when the loop
//! enters Fault ([`watch`]). Reference: `docs/flight-recorder.md`.

mod file;
pub mod watch;

use crate::config::FlightRecorderSection;
use crate::shared::lock;
use pmsm_api::{DumpSummary, DumpTrigger, ErrorCode, FlightRecorderStatus, RequestError};
use pmsm_rt::{CopyReport, FlightReader, FlightSample, FLIGHT_SLOT_BYTES};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Mutex;
use std::thread::JoinHandle;

/// The recorder as the daemon runs it.
pub struct FlightService {
    reader: FlightReader,
    config: FlightRecorderSection,
    status: Mutex<FlightRecorderStatus>,
    /// Set to end the fault watcher.
    stop: AtomicBool,
    watcher: Mutex<Option<JoinHandle<()>>>,
}

/// What a copy of a window gave.
struct Copied {
    samples: Vec<FlightSample>,
    report: CopyReport,
    window: Window,
}

impl Copied {
    /// The trigger's own sample, if it was copied.
    fn at_trigger(&self) -> Option<&FlightSample> {
        self.samples.iter().find(|s| s.index == self.window.trigger)
    }

    /// The trigger's period: its sample's, else from the nearest sample
    /// before it (periods never run behind sample numbers).
    fn trigger_period(&self) -> u64 {
        let t = self.window.trigger;
        self.at_trigger().map(|s| s.period).unwrap_or_else(|| {
            self.samples
                .iter()
                .rev()
                .find(|s| s.index < t)
                .map_or(t, |s| s.period + (t - s.index))
        })
    }

    fn summary(&self, path: &Path, trigger: DumpTrigger, period_s: f64) -> DumpSummary {
        let (w, r) = (&self.window, &self.report);
        let trigger_period = self.trigger_period();
        DumpSummary {
            path: path.display().to_string(),
            trigger,
            sample_rate_hz: (1.0 / period_s).round(),
            trigger_period,
            trigger_t_s: trigger_period as f64 * period_s,
            before_s: w.before_s,
            after_s: w.after_s,
            first_period: self.samples.first().map(|s| s.period),
            last_period: self.samples.last().map(|s| s.period),
            samples: r.copied,
            lost: r.lost(),
            lost_overwritten: r.overwritten,
            lost_torn: r.torn,
            lost_not_written: r.not_written,
            periods_not_run: self
                .samples
                .windows(2)
                .map(|p| (p[1].period - p[0].period).saturating_sub(p[1].index - p[0].index))
                .sum(),
            periods_before_start: w.before_start,
        }
    }
}

/// A window of sample numbers and its trigger.
#[derive(Debug, Clone, Copy)]
struct Window {
    /// Samples the window reaches back before the loop's first.
    before_start: u64,
    first: u64,
    end: u64,
    trigger: u64,
    before_s: f64,
    after_s: f64,
}

impl FlightService {
    /// The service over the loop's ring.
    pub fn new(reader: FlightReader, config: FlightRecorderSection) -> FlightService {
        let ring_periods = reader.capacity();
        let status = FlightRecorderStatus {
            ring_periods,
            ring_s: ring_periods as f64 * reader.period_s(),
            ring_bytes: ring_periods * FLIGHT_SLOT_BYTES as u64,
            fault_dump_dir: config
                .fault_dump_dir
                .as_ref()
                .map(|d| d.display().to_string()),
            ..FlightRecorderStatus::default()
        };
        FlightService {
            reader,
            config,
            status: Mutex::new(status),
            stop: AtomicBool::new(false),
            watcher: Mutex::new(None),
        }
    }

    /// The status's view.
    pub fn status(&self) -> FlightRecorderStatus {
        lock(&self.status).clone()
    }

    /// A `dump` request: the last `seconds` (default: the fault window)
    /// up to now into `path`. Blocks while it copies and writes (call it
    /// off the runtime). A window longer than the ring, or a file that
    /// cannot be written, is refused and leaves nothing behind.
    pub fn dump_request(
        &self,
        path: &Path,
        seconds: Option<f64>,
    ) -> Result<DumpSummary, RequestError> {
        let period_s = self.reader.period_s();
        let seconds = seconds.unwrap_or(self.config.before_s + self.config.after_s);
        let ring_s = self.reader.capacity() as f64 * period_s;
        let n = (seconds / period_s).round() as u64;
        if !(seconds.is_finite() && n >= 1 && n <= self.reader.capacity()) {
            return Err(RequestError::new(
                ErrorCode::OutOfRange,
                format!(
                    "a window of {seconds} s is outside one period .. the flight recorder's \
                     ring of {ring_s} s"
                ),
            ));
        }
        let end = self.reader.written();
        if end == 0 {
            return Err(RequestError::new(
                ErrorCode::LoopUnavailable,
                "the flight recorder holds no sample yet",
            ));
        }
        let window = Window {
            before_start: n.saturating_sub(end),
            first: end.saturating_sub(n),
            end,
            trigger: end - 1,
            before_s: seconds,
            after_s: 0.0,
        };
        let copied = self.copy(window);
        self.write(path, &copied, DumpTrigger::Request)
            .map_err(|e| RequestError::new(ErrorCode::Io, e))
    }

    /// Copies `window` out of the ring (the loop keeps writing).
    fn copy(&self, window: Window) -> Copied {
        let mut samples = Vec::new();
        // The window never exceeds the ring (checked by the callers);
        // should it, the copy reports every sample as overwritten.
        let report = self
            .reader
            .copy(window.first, window.end, &mut samples)
            .unwrap_or(CopyReport {
                requested: window.end - window.first,
                overwritten: window.end - window.first,
                ..CopyReport::default()
            });
        Copied {
            samples,
            report,
            window,
        }
    }

    /// Writes `copied` to `path` and counts the dump (or its failure) in
    /// the status.
    fn write(
        &self,
        path: &Path,
        copied: &Copied,
        trigger: DumpTrigger,
    ) -> Result<DumpSummary, String> {
        let period_s = self.reader.period_s();
        let summary = copied.summary(path, trigger, period_s);
        let result = file::write(path, &summary, &copied.samples, period_s)
            .map(|()| summary)
            .map_err(|e| format!("flight recorder dump {}: {e}", path.display()));
        let mut status = lock(&self.status);
        match &result {
            Ok(summary) => {
                status.dumps_written += 1;
                status.last_dump = Some(summary.clone());
            }
            Err(e) => {
                status.dump_failures += 1;
                status.last_error = Some(e.clone());
            }
        }
        result
    }

    /// Where a fault dump of the fault at `period` goes.
    fn fault_dump_path(dir: &Path, period: u64, name: &str) -> PathBuf {
        let unix_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        dir.join(format!("flight-{unix_s}-p{period}-{name}.csv"))
    }
}
