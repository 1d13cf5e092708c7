//! Recordings: every sample of the loop for a duration of loop time, to CSV
//! or JSON lines. Samples the recorder did not get (it fell behind the
//! broadcast) are counted, marked where they are missing, and reported in
//! the reply and in the file's last line. A shutdown ends a recording
//! early: the file is flushed and says it is incomplete. Each sample
//! carries the drive state, the latched fault code, the fault masks
//! (active, latched since the last clear: bit `code - 1`) and the first
//! fault since the last clear.

use crate::sample::{field_index, Sample};
use crate::shared::Shared;
use pmsm_api::{ErrorCode, Field, RecordFormat, RecordingSummary, RequestError, ALL_FIELDS};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use tokio::sync::broadcast::error::{RecvError, TryRecvError};

/// Longest recording accepted, s of loop time.
pub const MAX_RECORD_S: f64 = 3600.0;

/// Writes one recording.
struct Writer {
    out: BufWriter<File>,
    format: RecordFormat,
    fields: Vec<(Field, usize)>,
    path: String,
}

fn io_error(path: &str, e: std::io::Error) -> RequestError {
    RequestError::new(ErrorCode::Io, format!("recording {path}: {e}"))
}

impl Writer {
    fn header(&mut self) -> std::io::Result<()> {
        if self.format == RecordFormat::Csv {
            let mut line =
                String::from("period,t_s,state,fault_code,active_mask,latched_mask,first_fault");
            for (f, _) in &self.fields {
                line.push(',');
                line.push_str(f.name());
            }
            writeln!(self.out, "{line}")?;
        }
        Ok(())
    }

    fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        let t_s = s.period as f64 * pmsm_core::SAMPLE_PERIOD_S;
        match self.format {
            RecordFormat::Csv => {
                let f = &s.faults;
                write!(
                    self.out,
                    "{},{t_s},{},{},{},{},{}",
                    s.period,
                    s.state.name(),
                    crate::state::fault_code(s.state),
                    f.active_mask,
                    f.latched_mask,
                    f.first_fault
                )?;
                for (_, i) in &self.fields {
                    let v = s.values[*i];
                    if v.is_finite() {
                        write!(self.out, ",{v}")?;
                    } else {
                        write!(self.out, ",")?;
                    }
                }
                writeln!(self.out)
            }
            RecordFormat::Jsonl => {
                let mut obj = serde_json::Map::new();
                obj.insert("period".into(), s.period.into());
                obj.insert("t_s".into(), t_s.into());
                obj.insert("state".into(), s.state.name().into());
                obj.insert(
                    "fault_code".into(),
                    crate::state::fault_code(s.state).into(),
                );
                obj.insert("active_mask".into(), s.faults.active_mask.into());
                obj.insert("latched_mask".into(), s.faults.latched_mask.into());
                obj.insert("first_fault".into(), s.faults.first_fault.into());
                for (f, i) in &self.fields {
                    let v = s.values[*i];
                    let value = serde_json::Number::from_f64(v)
                        .map_or(serde_json::Value::Null, serde_json::Value::Number);
                    obj.insert(f.name().into(), value);
                }
                writeln!(self.out, "{}", serde_json::Value::Object(obj))
            }
        }
    }

    fn gap(&mut self, lost: u64, before_seq: u64) -> std::io::Result<()> {
        match self.format {
            RecordFormat::Csv => writeln!(self.out, "# lost {lost} samples here"),
            RecordFormat::Jsonl => writeln!(
                self.out,
                "{}",
                serde_json::json!({"lost": lost, "before_sample": before_seq})
            ),
        }
    }

    fn trailer(&mut self, s: &RecordingSummary) -> std::io::Result<()> {
        match self.format {
            RecordFormat::Csv => writeln!(
                self.out,
                "# recording: samples={} lost={} seconds={} complete={}",
                s.samples, s.lost, s.seconds, s.complete
            ),
            RecordFormat::Jsonl => writeln!(self.out, "{}", serde_json::json!({"recording": s})),
        }?;
        self.out.flush()
    }
}

/// Records for `seconds` of loop time; returns when done (or cut short by
/// a shutdown).
pub async fn record(
    shared: &Arc<Shared>,
    path: String,
    seconds: f64,
    format: Option<RecordFormat>,
    fields: Option<Vec<Field>>,
) -> Result<RecordingSummary, RequestError> {
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= MAX_RECORD_S) {
        return Err(RequestError::new(
            ErrorCode::OutOfRange,
            format!("seconds {seconds} is outside 0 < seconds <= {MAX_RECORD_S}"),
        ));
    }
    if shared.is_shutting_down() {
        return Err(RequestError::new(
            ErrorCode::ShuttingDown,
            "the daemon is shutting down",
        ));
    }
    let format = format.unwrap_or_else(|| RecordFormat::for_path(&path));
    let mut fields: Vec<(Field, usize)> = fields
        .unwrap_or_else(|| ALL_FIELDS.to_vec())
        .into_iter()
        .map(|f| (f, field_index(f)))
        .collect();
    fields.sort();
    fields.dedup();
    let file = File::create(&path).map_err(|e| io_error(&path, e))?;
    let mut w = Writer {
        out: BufWriter::with_capacity(1 << 16, file),
        format,
        fields,
        path,
    };
    w.header().map_err(|e| io_error(&w.path, e))?;
    shared.recordings.fetch_add(1, Ordering::AcqRel);
    let result = run(shared, &mut w, seconds).await;
    shared.recordings.fetch_sub(1, Ordering::AcqRel);
    shared.recording_done.notify_waiters();
    result
}

async fn run(
    shared: &Arc<Shared>,
    w: &mut Writer,
    seconds: f64,
) -> Result<RecordingSummary, RequestError> {
    let wanted = (seconds / pmsm_core::SAMPLE_PERIOD_S).round().max(1.0) as u64;
    let mut rx = shared.fanout.subscribe();
    let mut shutdown = shared.shutdown.subscribe();
    let (mut samples, mut lost) = (0u64, 0u64);
    let mut first_period = None;
    let mut last_period = 0u64;
    let mut expected: Option<u64> = None;
    let mut ending = false;
    let complete = 'rec: loop {
        let batch = if ending {
            // Shutting down: what the broadcast still holds, then the end.
            match rx.try_recv() {
                Ok(b) => b,
                Err(TryRecvError::Lagged(_)) => continue,
                Err(_) => break 'rec false,
            }
        } else {
            let r = tokio::select! {
                r = rx.recv() => Some(r),
                _ = shutdown.wait_for(|s| *s) => None,
            };
            match r {
                Some(Ok(b)) => b,
                Some(Err(RecvError::Lagged(_))) => continue,
                Some(Err(RecvError::Closed)) => break 'rec false,
                None => {
                    ending = true;
                    continue;
                }
            }
        };
        if let Some(e) = expected {
            let gap = batch.first_seq.saturating_sub(e);
            if gap > 0 {
                let gap = gap.min(wanted - samples - lost);
                lost += gap;
                w.gap(gap, batch.first_seq)
                    .map_err(|e| io_error(&w.path, e))?;
            }
        }
        expected = Some(batch.end_seq());
        for s in &batch.samples {
            if samples + lost >= wanted {
                break 'rec true;
            }
            first_period.get_or_insert(s.period);
            last_period = s.period;
            w.sample(s).map_err(|e| io_error(&w.path, e))?;
            samples += 1;
        }
        if samples + lost >= wanted {
            break true;
        }
    };
    let span = first_period.map_or(0.0, |f| {
        (last_period - f + 1) as f64 * pmsm_core::SAMPLE_PERIOD_S
    });
    let summary = RecordingSummary {
        path: w.path.clone(),
        samples,
        lost,
        seconds: span,
        complete,
    };
    w.trailer(&summary).map_err(|e| io_error(&w.path, e))?;
    Ok(summary)
}
