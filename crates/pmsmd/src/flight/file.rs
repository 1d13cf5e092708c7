//! A dump file: the header line (`pmsm_api::DumpSummary` as JSON), the
//! recording's CSV header, one row per sample, and a `#` line wherever
//! samples are missing. `pmsmctl plot` draws it.

use pmsm_api::DumpSummary;
use pmsm_rt::FlightSample;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// The CSV columns (the recording's names where it has the signal).
pub const COLUMNS: &str = "period,t_s,state,fault_code,speed_rpm,speed_ref_rpm,te_nm,te_ref_nm,\
psi_wb,disturbance_rad_s2,i_a_a,i_b_a,vector,dc_bus_v,load_nm,wake_latency_us,feedback_lost";

/// Writes `samples` (in order) under `summary`'s header into `path`; a
/// file that could not be written whole is removed.
pub fn write(
    path: &Path,
    summary: &DumpSummary,
    samples: &[FlightSample],
    period_s: f64,
) -> std::io::Result<()> {
    let file = File::create(path)?;
    let result = write_into(
        BufWriter::with_capacity(1 << 16, file),
        summary,
        samples,
        period_s,
    );
    if result.is_err() {
        let _ = std::fs::remove_file(path);
    }
    result
}

fn write_into(
    mut out: BufWriter<File>,
    summary: &DumpSummary,
    samples: &[FlightSample],
    period_s: f64,
) -> std::io::Result<()> {
    writeln!(out, "{}", summary.header_line())?;
    writeln!(out, "{COLUMNS}")?;
    let mut previous: Option<&FlightSample> = None;
    for s in samples {
        if let Some(p) = previous {
            let lost = s.index - p.index - 1;
            let not_run = (s.period - p.period).saturating_sub(s.index - p.index);
            if lost > 0 {
                writeln!(out, "# lost {lost} samples here")?;
            }
            if not_run > 0 {
                writeln!(out, "# {not_run} periods not run here (overrun)")?;
            }
        }
        row(&mut out, s, period_s)?;
        previous = Some(s);
    }
    out.flush()?;
    out.into_inner().map_err(|e| e.into_error())?.sync_all()
}

fn row(out: &mut impl Write, s: &FlightSample, period_s: f64) -> std::io::Result<()> {
    let fault = s.state.fault().map_or(0, |f| f.code());
    write!(
        out,
        "{},{},{},{fault}",
        s.period,
        s.period as f64 * period_s,
        s.state.name()
    )?;
    for v in [
        s.speed_rpm,
        s.speed_ref_rpm,
        s.torque_nm,
        s.torque_ref_nm,
        s.flux_wb,
        s.disturbance_rad_s2,
        s.i_a_a,
        s.i_b_a,
    ] {
        cell(out, v)?;
    }
    write!(out, ",{}", s.vector.index())?;
    cell(out, s.dc_bus_v)?;
    cell(out, s.load_measured_nm)?;
    cell(out, s.wake_latency_ns as f64 * 1e-3)?;
    writeln!(out, ",{}", u8::from(s.feedback_lost))
}

/// A number, or an empty cell for NaN (as the recorder writes).
fn cell(out: &mut impl Write, v: f64) -> std::io::Result<()> {
    if v.is_finite() {
        write!(out, ",{v}")
    } else {
        write!(out, ",")
    }
}
