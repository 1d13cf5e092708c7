//! `pmsmctl status [--json]`: the daemon's status.

use anyhow::{Context, Result};
use pmsm_api::{LatencyUs, Status};
use std::fmt::Write as _;
use std::path::Path;

/// Options of `status`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print the status as one JSON object (the daemon's `Status`).
    #[arg(long)]
    pub json: bool,
}

/// Asks for the status and prints it.
pub fn run(socket: &Path, args: &Args) -> Result<()> {
    let status = crate::daemon::connect(socket)?.status().context("status")?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&status).context("cannot serialise the status")?
        );
    } else {
        print!("{}", summary(&status));
    }
    Ok(())
}

/// A readable summary, a few lines.
pub fn summary(s: &Status) -> String {
    let mut out = String::new();
    let l = &s.loop_status;
    let b = &s.bus;
    let _ = writeln!(
        out,
        "state       {} (statusword 0x{:04x}), controller {}, mode {}, up {:.1} s",
        s.state, s.statusword, s.controller, s.mode, s.uptime_s
    );
    let _ = writeln!(
        out,
        "speed       {:.1} rpm (reference {:.1} rpm, set-point {:.1} rpm)",
        s.speed_rpm, s.speed_ref_rpm, s.speed_setpoint_rpm
    );
    let _ = writeln!(out, "load        {:.3} N m", s.load_nm);
    let latched = match &s.faults.latched {
        Some(f) => format!(
            "LATCHED {} {} at period {}{}",
            f.code,
            f.name,
            f.period,
            f.cia402_error_code
                .map(|c| format!(" (CiA 402 error 0x{c:04x})"))
                .unwrap_or_default()
        ),
        None => "none latched".to_string(),
    };
    let _ = writeln!(out, "faults      {latched}; {} since start", s.faults.count);
    let _ = writeln!(
        out,
        "loop        {} periods, {} overruns ({} periods missed), feedback {} lost / {} late, {} bad frames, {} telemetry samples dropped",
        l.periods, l.overruns, l.missed_periods, l.lost_feedback, l.late_feedback, l.bad_frames, l.telemetry_dropped
    );
    let w = &l.wake_latency_us;
    let _ = writeln!(
        out,
        "            wake-up latency p50 {} us, p99 {} us, p99.9 {} us, max {:.1} us ({} beyond {:.0} us); behind schedule {:.2} ms (at most {:.2} ms)",
        LatencyUs::show(w.p50, w.p50_beyond_range),
        LatencyUs::show(w.p99, w.p99_beyond_range),
        LatencyUs::show(w.p999, w.p999_beyond_range),
        w.max,
        w.beyond_range,
        w.range_us,
        l.lag_ms,
        l.max_lag_ms
    );
    let load = b
        .load_percent
        .map(|p| format!(", worst-case load {p:.0} %"))
        .unwrap_or_default();
    let _ = writeln!(
        out,
        "bus         {}: {} frames sent, {} received, {} errors{load}",
        b.interface, b.frames_sent, b.frames_received, b.errors
    );
    if let Some(f) = &s.flight_recorder {
        let dir = f.fault_dump_dir.as_deref().map_or_else(
            || "fault dumps off".to_string(),
            |d| format!("fault dumps to {d}"),
        );
        let _ = writeln!(
            out,
            "recorder    {:.2} s ring ({:.1} MB), {dir}; {} dumps written, {} failed",
            f.ring_s,
            f.ring_bytes as f64 * 1e-6,
            f.dumps_written,
            f.dump_failures
        );
        if let Some(d) = &f.last_dump {
            let _ = writeln!(out, "            last dump {}: {}", d.path, d.describe());
        }
        if let Some(e) = &f.last_error {
            let _ = writeln!(out, "            last failure: {e}");
        }
    }
    if let Some(id) = s.last_command_id {
        let _ = writeln!(out, "last command id {id}");
    }
    out
}
