//! `pmsmctl status [--json]`: the daemon's status.

use anyhow::{Context, Result};
use pmsm_api::{FaultStatus, LatencyUs, Status};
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
    fault_detail(&mut out, &s.faults);
    let _ = writeln!(
        out,
        "loop        {} periods, {} overruns ({} periods missed), feedback {} lost / {} late, {} bad frames, {} telemetry samples dropped",
        l.periods, l.overruns, l.missed_periods, l.lost_feedback, l.late_feedback, l.bad_frames, l.telemetry_dropped
    );
    let f = &l.frames;
    let _ = writeln!(
        out,
        "frames      bad: {} CRC, {} length, {} malformed, {} unknown id; feedback rejected: {} stale, {} duplicate, {} inconsistent, {} enable mismatches; drive status rejected: {} stale, {} implausible; {} ignored; {} drive restarts",
        f.bad_crc,
        f.bad_length,
        f.malformed,
        f.unknown_id,
        f.stale_feedback,
        f.duplicate_feedback,
        f.inconsistent_feedback,
        f.feedback_enable_mismatches,
        f.stale_drive_status,
        f.implausible_drive_status,
        f.ignored,
        f.drive_restarts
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

/// The active and latched masks, the warnings and the first fault's
/// snapshot, where the daemon reports them.
fn fault_detail(out: &mut String, f: &FaultStatus) {
    let names = |v: &Option<Vec<String>>| match v.as_deref() {
        Some([]) | None => "none".to_string(),
        Some(n) => n.join(", "),
    };
    if f.active_mask.is_some() || f.latched_mask.is_some() {
        let _ = writeln!(
            out,
            "            active {} (mask 0x{:08x}; a clear is refused while any is), latched since the last clear mask 0x{:08x}",
            names(&f.active),
            f.active_mask.unwrap_or(0),
            f.latched_mask.unwrap_or(0)
        );
    }
    if f.warnings.is_some() {
        let _ = writeln!(out, "            warnings {}", names(&f.warnings));
    }
    if let Some(x) = &f.snapshot {
        let amps = |v: Option<f64>| v.map_or("-".to_string(), |a| format!("{a:.2}"));
        let _ = writeln!(
            out,
            "            first fault at period {}: speed {:.1} rpm (reference {:.1}), i_a {} A, i_b {} A, Te {:.3} N m (Te* {:.3}), |psi_s| {:.4} Wb, DC bus {:.1} V",
            x.period,
            x.speed_rpm,
            x.speed_ref_rpm,
            amps(x.i_a_a),
            amps(x.i_b_a),
            x.torque_nm,
            x.torque_ref_nm,
            x.flux_wb,
            x.dc_bus_v
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_api::{FaultInfo, FaultSnapshot};

    #[test]
    fn the_fault_detail_names_the_active_faults_masks_warnings_and_snapshot() {
        let f = FaultStatus {
            latched: Some(FaultInfo {
                code: 23,
                name: "drive-reported-fault".into(),
                cia402_error_code: Some(0x1000),
                period: 6656,
            }),
            count: 1,
            active_mask: Some(1 << 7),
            latched_mask: Some(1 << 7 | 1 << 22),
            active: Some(vec!["dc-bus-under-voltage".into()]),
            warnings: Some(vec![]),
            snapshot: Some(FaultSnapshot {
                period: 6656,
                speed_rpm: 498.0,
                speed_ref_rpm: 500.0,
                i_a_a: None,
                i_b_a: Some(1.5),
                torque_nm: 0.1,
                torque_ref_nm: 0.2,
                flux_wb: 0.17,
                dc_bus_v: 179.9,
            }),
        };
        let mut out = String::new();
        fault_detail(&mut out, &f);
        assert!(
            out.contains("active dc-bus-under-voltage (mask 0x00000080;"),
            "{out}"
        );
        assert!(
            out.contains("latched since the last clear mask 0x00400080"),
            "{out}"
        );
        assert!(out.contains("warnings none"), "{out}");
        assert!(out.contains("first fault at period 6656"), "{out}");
        assert!(out.contains("i_a - A, i_b 1.50 A"), "{out}");
        assert!(out.contains("DC bus 179.9 V"), "{out}");
        // A daemon that reports none of them: no detail lines.
        let mut quiet = String::new();
        fault_detail(&mut quiet, &FaultStatus::default());
        assert!(quiet.is_empty(), "{quiet}");
    }
}
