//! `status`: one `pmsm_api::Status`.

use super::CmdResult;
use crate::config::DriveMode;
use crate::shared::{lock, Shared};
use pmsm_api::{BusStatus, FaultInfo, FaultStatus, LatencyUs, LoopStatus, ReplyBody, Status};
use std::sync::atomic::Ordering;
use std::sync::Arc;

pub fn run(shared: &Arc<Shared>) -> CmdResult {
    Ok(ReplyBody {
        status: Some(Box::new(build(shared))),
        ..ReplyBody::default()
    })
}

/// The status now.
pub fn build(shared: &Shared) -> Status {
    let state = shared.drive_state();
    let periods = shared.link.periods();
    let setpoints = *lock(&shared.setpoints);
    let (latest, speed_rpm, gaps, lost_feedback, latency) = {
        let v = shared.fanout.view();
        let p = v.wake_latency.percentiles();
        let us = |ns: u64| ns as f64 * 1e-3;
        (
            v.latest,
            v.speed_rpm,
            v.gaps,
            v.lost_feedback,
            LatencyUs {
                p50: us(p.p50_ns),
                p99: us(p.p99_ns),
                p999: us(p.p999_ns),
                max: us(p.max_ns),
            },
        )
    };
    let finite_or = |v: f64, d: f64| if v.is_finite() { v } else { d };
    let speed_ref_rpm = latest.map_or(0.0, |s| finite_or(s.get(pmsm_api::Field::SpeedRefRpm), 0.0));
    let load_nm = latest.map_or(0.0, |s| finite_or(s.get(pmsm_api::Field::LoadNm), 0.0));
    let fault = match state {
        crate::state::DriveState::Fault(f) => Some(FaultInfo {
            code: f.code(),
            name: f.name().to_string(),
            cia402_error_code: f.cia402_error_code(),
            period: latest.map_or(periods, |s| s.period),
        }),
        _ => None,
    };
    let (lag_ms, max_lag_ms) = shared.sim_lag.as_ref().map_or((0.0, 0.0), |l| {
        (
            l.now_ns.load(Ordering::Relaxed) as f64 * 1e-6,
            l.max_ns.load(Ordering::Relaxed) as f64 * 1e-6,
        )
    });
    let c = &shared.bus.counters;
    Status {
        state: state.name().to_string(),
        statusword: state.statusword(),
        controller: lock(&shared.controller).to_string(),
        speed_rpm,
        speed_ref_rpm,
        speed_setpoint_rpm: setpoints.speed_rpm,
        load_nm,
        last_command_id: shared.last_command_id(),
        faults: FaultStatus {
            latched: fault,
            count: shared.fault_count.load(Ordering::Relaxed),
        },
        loop_status: LoopStatus {
            periods,
            overruns: 0,
            missed_periods: gaps,
            lost_feedback,
            late_feedback: 0,
            bad_frames: 0,
            wake_latency_us: latency,
            lag_ms,
            max_lag_ms,
            telemetry_dropped: gaps,
        },
        bus: BusStatus {
            interface: shared.bus.interface.clone(),
            frames_sent: c.sent.load(Ordering::Relaxed),
            frames_received: c.received.load(Ordering::Relaxed),
            errors: c.errors.load(Ordering::Relaxed),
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
