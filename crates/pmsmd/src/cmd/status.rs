//! `status`: one `pmsm_api::Status`, from the loop's status snapshot, the
//! latest telemetry and what the daemon tracks.

use super::CmdResult;
use crate::config::DriveMode;
use crate::shared::{lock, Shared};
use pmsm_api::{BusStatus, FaultInfo, FaultStatus, LatencyUs, LoopStatus, ReplyBody, Status};
use pmsm_rt::Percentiles;
use std::sync::atomic::Ordering;
use std::sync::Arc;

pub fn run(shared: &Arc<Shared>) -> CmdResult {
    Ok(ReplyBody {
        status: Some(Box::new(build(shared))),
        ..ReplyBody::default()
    })
}

fn latency_us(p: Percentiles) -> LatencyUs {
    let us = |ns: u64| ns as f64 * 1e-3;
    LatencyUs {
        p50: us(p.p50_ns),
        p99: us(p.p99_ns),
        p999: us(p.p999_ns),
        max: us(p.max_ns),
        range_us: us(Percentiles::RANGE_NS),
        beyond_range: p.overflow,
        p50_beyond_range: p.beyond_range(0.5),
        p99_beyond_range: p.beyond_range(0.99),
        p999_beyond_range: p.beyond_range(0.999),
    }
}

/// The status now.
pub fn build(shared: &Shared) -> Status {
    let rt = shared.link.status().status();
    let (state, _) = shared.drive_state_at();
    let latest = shared.fanout.view().latest;
    let finite_or = |v: f64, d: f64| if v.is_finite() { v } else { d };
    // The newest sample is fresher than the snapshot (published every
    // 10 ms of loop time).
    let (speed_rpm, speed_ref_rpm, load_nm) = match latest {
        Some(s) if s.period >= rt.period => (
            finite_or(s.get(pmsm_api::Field::SpeedRpm), rt.speed_rpm),
            finite_or(s.get(pmsm_api::Field::SpeedRefRpm), rt.speed_ref_rpm),
            finite_or(s.get(pmsm_api::Field::LoadNm), rt.load_measured_nm),
        ),
        _ => (rt.speed_rpm, rt.speed_ref_rpm, rt.load_measured_nm),
    };
    let c = &shared.bus.counters;
    Status {
        state: state.name().to_string(),
        statusword: state.statusword(),
        controller: lock(&shared.controller).to_string(),
        speed_rpm: finite_or(speed_rpm, 0.0),
        speed_ref_rpm: finite_or(speed_ref_rpm, 0.0),
        speed_setpoint_rpm: lock(&shared.setpoints).speed_rpm,
        load_nm: finite_or(load_nm, 0.0),
        last_command_id: shared.last_command_id(),
        faults: FaultStatus {
            latched: state.fault().map(|f| FaultInfo {
                code: f.code(),
                name: f.name().to_string(),
                cia402_error_code: f.cia402_error_code(),
                period: rt.period,
            }),
            count: rt.fault_trips,
        },
        loop_status: LoopStatus {
            periods: shared.link.periods().max(rt.periods),
            overruns: rt.overruns,
            missed_periods: rt.missed_periods,
            lost_feedback: rt.lost_feedback,
            late_feedback: rt.late_feedback,
            bad_frames: rt.bad_frames,
            held_with_gates_off: rt.held_with_gates_off,
            wake_latency_us: latency_us(rt.wake_latency),
            lag_ms: rt.lag_ns as f64 * 1e-6,
            max_lag_ms: rt.max_lag_ns as f64 * 1e-6,
            telemetry_dropped: rt.telemetry_dropped,
        },
        bus: BusStatus {
            interface: shared.bus.interface.clone(),
            frames_sent: c.sent.load(Ordering::Relaxed),
            frames_received: c.received.load(Ordering::Relaxed),
            errors: c.errors.load(Ordering::Relaxed)
                + rt.bus_errors
                + rt.send_failures
                + rt.bus.rx_queue_full_drops
                + rt.bus.tx_queue_full,
            load_percent: shared.bus.load_percent,
        },
        mode: match shared.config.drive.mode {
            DriveMode::Sim => "sim",
            DriveMode::Can => "can",
        }
        .to_string(),
        uptime_s: shared.started.elapsed().as_secs_f64(),
        flight_recorder: Some(shared.flight.status()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_rt::LatencyHistogram;

    #[test]
    fn a_percentile_beyond_the_histogram_is_flagged_not_made_up() {
        // 2 % of the wake-ups 30 ms late: p99 and p99.9 are only known to
        // be at least 20 ms; the max is exact.
        let mut h = LatencyHistogram::new();
        (0..980).for_each(|_| h.record(15_000));
        (0..20).for_each(|_| h.record(30_000_000));
        let l = latency_us(h.percentiles());
        assert_eq!((l.p50, l.p50_beyond_range), (15.1, false));
        assert_eq!((l.p99, l.p99_beyond_range), (20_000.0, true));
        assert_eq!((l.p999, l.p999_beyond_range), (20_000.0, true));
        assert_eq!(
            (l.max, l.beyond_range, l.range_us),
            (30_000.0, 20, 20_000.0)
        );
        assert_eq!(LatencyUs::show(l.p99, l.p99_beyond_range), ">= 20000.0");
        let json = serde_json::to_string(&l).unwrap();
        assert!(json.contains(r#""p99_beyond_range":true"#), "{json}");
        assert!(!json.contains("p50_beyond_range"), "{json}");
    }
}
