//! The flight recorder's dumps: what a `dump` reply and a fault dump
//! report, and the header line of a dump file (`docs/flight-recorder.md`).
//!
//! A dump file is the daemon's recording CSV (`period,t_s,state,...`)
//! whose first line is [`DUMP_HEADER_PREFIX`] followed by its
//! [`DumpSummary`] as one JSON object; readers that skip `#` lines read it
//! as an ordinary recording.

use serde::{Deserialize, Serialize};

/// How the first line of a dump file begins; the JSON of its
/// [`DumpSummary`] follows on the same line.
pub const DUMP_HEADER_PREFIX: &str = "# flight-recorder ";

/// What made the daemon write a dump.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum DumpTrigger {
    /// A `dump` request (`pmsmctl dump`): the trigger instant is the
    /// period the request was taken at, the window ends there.
    Request,
    /// The loop entered Fault: the trigger instant is its first period in
    /// Fault.
    Fault {
        /// The fault's number (`docs/faults.md`).
        code: u16,
        /// Its name.
        name: String,
    },
}

/// One dump: where it went, what it holds and what it misses. Every
/// sample of the window is either in the file or counted in one of the
/// `lost_*` fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DumpSummary {
    /// The file written, on the daemon's machine.
    pub path: String,
    /// Why it was written.
    pub trigger: DumpTrigger,
    /// Samples per second of loop time (one per period).
    pub sample_rate_hz: f64,
    /// The loop period of the trigger instant.
    pub trigger_period: u64,
    /// Its time since the loop started, s (the `t_s` column's clock).
    pub trigger_t_s: f64,
    /// Window asked for before the trigger instant, s.
    pub before_s: f64,
    /// Window asked for after it, s.
    pub after_s: f64,
    /// Period of the first sample in the file (`None`: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_period: Option<u64>,
    /// Period of the last sample in the file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_period: Option<u64>,
    /// Samples in the file.
    pub samples: u64,
    /// Samples of the window not in the file: the sum of the three
    /// `lost_*` counts below.
    pub lost: u64,
    /// Overwritten by the loop before the reader got to them (the reader
    /// was late, or the window reaches further back than the ring).
    pub lost_overwritten: u64,
    /// Rewritten by the loop while the reader copied them.
    pub lost_torn: u64,
    /// Never written: the loop stopped (or the window reached past the
    /// newest sample).
    pub lost_not_written: u64,
    /// Periods inside the window the loop did not run at all (skipped by
    /// an overrun): not samples lost, but no data either.
    pub periods_not_run: u64,
    /// Periods of the window before the loop's first period (a window
    /// reaching back beyond the start is cut there).
    #[serde(default)]
    pub periods_before_start: u64,
}

impl DumpSummary {
    /// The header line of a dump file (without its newline).
    pub fn header_line(&self) -> String {
        let json = serde_json::to_string(self).unwrap_or_else(|_| "{}".to_string());
        format!("{DUMP_HEADER_PREFIX}{json}")
    }

    /// The summary of a dump file's header line; `None` if `line` is not
    /// one.
    pub fn from_header_line(line: &str) -> Option<DumpSummary> {
        serde_json::from_str(line.strip_prefix(DUMP_HEADER_PREFIX)?).ok()
    }

    /// One line for people: trigger, window, samples and losses.
    pub fn describe(&self) -> String {
        let trigger = match &self.trigger {
            DumpTrigger::Request => "request".to_string(),
            DumpTrigger::Fault { code, name } => format!("fault {code} ({name})"),
        };
        format!(
            "{trigger} at period {} (t = {:.4} s): {} samples at {} Hz, {} lost \
             ({} overwritten, {} torn, {} not written), {} periods not run{}",
            self.trigger_period,
            self.trigger_t_s,
            self.samples,
            self.sample_rate_hz,
            self.lost,
            self.lost_overwritten,
            self.lost_torn,
            self.lost_not_written,
            self.periods_not_run,
            if self.periods_before_start > 0 {
                format!(
                    ", window cut by {} periods at the loop's start",
                    self.periods_before_start
                )
            } else {
                String::new()
            }
        )
    }
}

/// The flight recorder in the daemon's status.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FlightRecorderStatus {
    /// Periods the ring holds.
    pub ring_periods: u64,
    /// The same in loop time, s.
    pub ring_s: f64,
    /// Memory of the ring, bytes (allocated at start-up).
    pub ring_bytes: u64,
    /// Directory fault dumps are written to (`None`: fault dumps off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault_dump_dir: Option<String>,
    /// Dumps written since the start (faults and requests).
    pub dumps_written: u64,
    /// Dumps that failed (the reason is in `last_error` and the log).
    pub dump_failures: u64,
    /// The newest dump written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_dump: Option<DumpSummary>,
    /// Why the newest failed dump failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_error: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_header_line_reads_back() {
        let s = DumpSummary {
            path: "/tmp/d.csv".into(),
            trigger: DumpTrigger::Fault {
                code: 4,
                name: "heartbeat-lost".into(),
            },
            sample_rate_hz: 20_000.0,
            trigger_period: 30_000,
            trigger_t_s: 1.5,
            before_s: 1.5,
            after_s: 0.5,
            first_period: Some(0),
            last_period: Some(39_999),
            samples: 40_000,
            lost: 0,
            lost_overwritten: 0,
            lost_torn: 0,
            lost_not_written: 0,
            periods_not_run: 0,
            periods_before_start: 0,
        };
        let line = s.header_line();
        assert!(line.starts_with("# flight-recorder {"), "{line}");
        assert!(
            line.contains(r#""trigger":{"kind":"fault","code":4"#),
            "{line}"
        );
        assert_eq!(DumpSummary::from_header_line(&line), Some(s.clone()));
        assert_eq!(DumpSummary::from_header_line("# lost 3 samples here"), None);
        assert_eq!(DumpSummary::from_header_line("# flight-recorder {"), None);
        assert!(s
            .describe()
            .contains("fault 4 (heartbeat-lost) at period 30000"));
    }
}
