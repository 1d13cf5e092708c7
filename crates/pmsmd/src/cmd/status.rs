//! `status`: one `pmsm_api::Status`, from the loop's status snapshot, the
//! latest telemetry and what the daemon tracks.

use super::CmdResult;
use crate::config::DriveMode;
use crate::shared::{lock, Shared};
use crate::state::DriveState;
use pmsm_api::{
    BusStatus, FaultInfo, FaultSnapshot, FaultStatus, FrameCounters, LatencyUs, LoopStatus,
    ReplyBody, Status,
};
use pmsm_rt::{FaultRecord, FaultSet, Percentiles, Warning, Warnings};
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

fn frame_counters(f: &pmsm_rt::FrameCounters) -> FrameCounters {
    FrameCounters {
        bad_crc: f.bad_crc,
        bad_length: f.bad_length,
        malformed: f.malformed,
        unknown_id: f.unknown_id,
        stale_feedback: f.stale_feedback,
        duplicate_feedback: f.duplicate_feedback,
        inconsistent_feedback: f.inconsistent_feedback,
        feedback_enable_mismatches: f.feedback_enable_mismatches,
        stale_drive_status: f.stale_drive_status,
        implausible_drive_status: f.implausible_drive_status,
        ignored: f.ignored,
        drive_restarts: f.drive_restarts,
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
        faults: fault_status(
            state,
            rt.period,
            rt.fault_trips,
            &FaultRecord {
                active: rt.active_faults,
                latched: rt.latched_faults,
                warnings: rt.warnings,
                first: rt.first_fault,
            },
        ),
        loop_status: LoopStatus {
            period: latest.map_or(rt.period, |s| s.period.max(rt.period)),
            periods: shared.link.periods().max(rt.periods),
            overruns: rt.overruns,
            missed_periods: rt.missed_periods,
            lost_feedback: rt.lost_feedback,
            late_feedback: rt.late_feedback,
            bad_frames: rt.bad_frames,
            frames: frame_counters(&rt.frames),
            held_with_gates_off: rt.held_with_gates_off,
            wake_latency_us: latency_us(rt.wake_latency),
            lag_ms: rt.lag_ns as f64 * 1e-6,
            max_lag_ms: rt.max_lag_ns as f64 * 1e-6,
            telemetry_dropped: rt.telemetry_dropped,
            drive_heartbeat_timeout_periods: shared.link.drive_heartbeat_timeout_periods(),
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

/// The faults of `state` (the newest drive state) and of the loop's fault
/// record `r` as of its snapshot of `period`, with `trips` entries into
/// Fault so far: the latched fault, the active and latched masks with the
/// active names, the warnings, and the first fault's snapshot.
fn fault_status(state: DriveState, period: u64, trips: u64, r: &FaultRecord) -> FaultStatus {
    // The first fault's snapshot names the period it latched in; a fault
    // the snapshot does not know yet (the state is fresher) has the
    // snapshot's period.
    let first = r.first.filter(|f| state.fault() == Some(f.code));
    FaultStatus {
        latched: state.fault().map(|f| FaultInfo {
            code: f.code(),
            name: f.name().to_string(),
            cia402_error_code: f.cia402_error_code(),
            period: first.map_or(period, |f| f.snapshot.period),
        }),
        count: trips,
        active_mask: Some(r.active.0),
        latched_mask: Some(r.latched.0),
        active: Some(fault_names(r.active)),
        warnings: Some(warning_names(r.warnings)),
        snapshot: r.first.map(|f| snapshot(&f.snapshot)),
    }
}

/// The names of the codes in `set`, in code order.
pub fn fault_names(set: FaultSet) -> Vec<String> {
    set.iter().map(|c| c.name().to_string()).collect()
}

/// The names of the warnings in `w`, in bit order.
pub fn warning_names(w: Warnings) -> Vec<String> {
    Warning::ALL
        .into_iter()
        .filter(|x| w.contains(*x))
        .map(|x| x.name().to_string())
        .collect()
}

/// A current of NaN (no Feedback in that period) is none on the wire.
fn snapshot(s: &pmsm_rt::FaultSnapshot) -> FaultSnapshot {
    let some = |v: f64| v.is_finite().then_some(v);
    FaultSnapshot {
        period: s.period,
        speed_rpm: s.speed_rpm,
        speed_ref_rpm: s.speed_ref_rpm,
        i_a_a: some(s.i_a_a),
        i_b_a: some(s.i_b_a),
        torque_nm: s.torque_nm,
        torque_ref_nm: s.torque_ref_nm,
        flux_wb: s.flux_wb,
        dc_bus_v: s.dc_bus_v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_rt::{FaultCode, FirstFault, LatencyHistogram};

    #[test]
    fn every_frame_counter_reaches_its_own_key() {
        let f = pmsm_rt::FrameCounters {
            bad_crc: 1,
            bad_length: 2,
            malformed: 3,
            unknown_id: 4,
            stale_feedback: 5,
            duplicate_feedback: 6,
            inconsistent_feedback: 7,
            feedback_enable_mismatches: 8,
            stale_drive_status: 9,
            implausible_drive_status: 10,
            ignored: 11,
            drive_restarts: 12,
        };
        let json = serde_json::to_value(frame_counters(&f)).unwrap();
        let keys = [
            "bad_crc",
            "bad_length",
            "malformed",
            "unknown_id",
            "stale_feedback",
            "duplicate_feedback",
            "inconsistent_feedback",
            "feedback_enable_mismatches",
            "stale_drive_status",
            "implausible_drive_status",
            "ignored",
            "drive_restarts",
        ];
        assert_eq!(json.as_object().unwrap().len(), keys.len(), "{json}");
        for (n, key) in keys.iter().enumerate() {
            assert_eq!(json[key], n as u64 + 1, "{key} in {json}");
        }
    }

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

    #[test]
    fn a_latched_fault_maps_to_its_masks_names_and_snapshot() {
        let mut rt = FaultRecord::default();
        rt.active.insert(FaultCode::DcBusUnderVoltage);
        rt.latched.insert(FaultCode::DriveReportedFault);
        rt.latched.insert(FaultCode::DcBusUnderVoltage);
        rt.warnings = Warnings(Warning::TorqueLimit.bit() | Warning::CanErrorPassive.bit());
        rt.first = Some(FirstFault {
            code: FaultCode::DriveReportedFault,
            snapshot: pmsm_rt::FaultSnapshot {
                period: 6656,
                speed_rpm: 498.0,
                i_a_a: f64::NAN,
                i_b_a: 1.5,
                dc_bus_v: 179.9,
                ..Default::default()
            },
        });
        let f = fault_status(
            DriveState::Fault(FaultCode::DriveReportedFault),
            9000,
            1,
            &rt,
        );
        let latched = f.latched.expect("latched");
        assert_eq!((latched.code, latched.period), (23, 6656));
        assert_eq!(latched.name, "drive-reported-fault");
        assert_eq!(latched.cia402_error_code, Some(0x1000));
        assert_eq!(f.active_mask, Some(1 << 7));
        assert_eq!(f.latched_mask, Some(1 << 7 | 1 << 22));
        assert_eq!(f.active, Some(vec!["dc-bus-under-voltage".to_string()]));
        assert_eq!(
            f.warnings,
            Some(vec![
                "torque-limit".to_string(),
                "can-error-passive".to_string()
            ])
        );
        let snap = f.snapshot.expect("snapshot");
        assert_eq!(
            (snap.period, snap.i_a_a, snap.i_b_a),
            (6656, None, Some(1.5))
        );
        // No fault: empty masks and lists, nothing latched.
        let none = fault_status(DriveState::Running, 9000, 0, &FaultRecord::default());
        assert!(none.latched.is_none() && none.snapshot.is_none());
        assert_eq!((none.active_mask, none.latched_mask), (Some(0), Some(0)));
        assert_eq!(none.active, Some(vec![]));
    }
}
