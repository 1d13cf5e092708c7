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
            ..FaultStatus::default()
        },
        loop_status: LoopStatus {
            periods: shared.link.periods().max(rt.periods),
            overruns: rt.overruns,
            missed_periods: rt.missed_periods,
            lost_feedback: rt.lost_feedback,
            late_feedback: rt.late_feedback,
            bad_frames: rt.bad_frames,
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
    }
}
