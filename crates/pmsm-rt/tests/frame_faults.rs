//! Frame faults on the drive's frames (a seeded `FaultConfig` spec, as
//! `pmsm-emu --inject` and `pmsmd --inject` take it) against the real loop
//! in lockstep, the drive served inline (`pmsm_emu::InlineBus`) and the
//! faults on the loop's side of the wire (`pmsm_bus::FaultyReceive`): the
//! same frames and faults as on a drive's sends, and a result that only the
//! seed decides, however busy the host. For each kind what the loop detects
//! (the counter or the code of docs/faults.md) and, where the fault allows
//! it, that the speed loop keeps control (the true speed's band at
//! 1000 rpm, from the emulator's trace).

mod common;

use pmsm_bus::{BusStats, FaultConfig, FaultyReceive, SeededFaults};
use pmsm_emu::InlineBus;
use pmsm_protocol::{can_id, Function};
use pmsm_rt::{
    controller_filters, FaultCode, LoopState, LoopStats, Request, RtConfig, RtLoop, Telemetry,
};
use std::time::{Duration, Instant};

const SPEED_RPM: f64 = 1000.0;

/// What a run left behind.
struct Run {
    stats: LoopStats,
    /// The state of the last period.
    state: LoopState,
    telemetry: Vec<Telemetry>,
    /// The loop's bus counters, with what the faults did.
    drive_bus: BusStats,
    /// Largest |true speed - 1000 rpm| from `band_from_s` on.
    band_rpm: f64,
}

/// The id of the drive's Feedback.
fn feedback_id() -> u16 {
    can_id(Function::Feedback, RtConfig::lockstep().node)
}

/// A lockstep run of `periods` at 1000 rpm, enabled, with `spec` on every
/// frame the drive sends. The loop's endpoint takes every id when
/// `loop_hears_all` (no acceptance filter: foreign frames reach the loop's
/// own checks). With `clear_at`, once the loop is in Fault and has run
/// that many periods, a client clears and enables again.
fn run(
    spec: &str,
    periods: u64,
    loop_hears_all: bool,
    clear_at: Option<u64>,
    band_from_s: f64,
) -> Run {
    let config: FaultConfig = spec.parse().expect("a valid spec");
    let rt = RtConfig {
        // The drive is served inline, on the loop's thread, and the faults
        // act on the loop's side of the wire: a Feedback is there before
        // the loop waits for it or it is lost (nothing comes late but what
        // the faults hold back), however busy the host. So the wait is
        // short and the losses are the seed's alone.
        feedback_timeout: Duration::from_micros(100),
        max_periods: Some(periods),
        telemetry_capacity: periods as usize + 100,
        // A client clears the fault while the loop runs: at real time, so
        // that the loop cannot end before a held-off test thread does it.
        pace: clear_at.map(|_| 1.0),
        ..RtConfig::lockstep()
    };
    let emulator = pmsm_emu::Emulator::new(pmsm_emu::EmuConfig {
        node: rt.node,
        trace_capacity: periods as usize + 100,
        ..common::lockstep_emu()
    })
    .unwrap();
    let filters = if loop_hears_all {
        Vec::new()
    } else {
        controller_filters(rt.node).to_vec()
    };
    let (inline, drive) = InlineBus::new(emulator, &filters).unwrap();
    let loop_bus = FaultyReceive::new(inline, SeededFaults::new(config).unwrap()).unwrap();
    let rt = RtLoop::new(rt, loop_bus, common::drive_controller()).unwrap();
    let telemetry = rt.telemetry();
    let c = rt.commander();
    c.set_speed(SPEED_RPM).unwrap();
    c.enable().unwrap();
    let handle = rt.start().unwrap();
    if let Some(at) = clear_at {
        let give_up = Instant::now() + Duration::from_secs(120);
        while handle.state().fault().is_none() || handle.periods_done() < at {
            assert!(Instant::now() < give_up, "no fault by period {at}");
            std::thread::sleep(Duration::from_millis(1));
        }
        handle.commander().send(1, Request::ClearFaults).unwrap();
        handle.commander().send(2, Request::Enable).unwrap();
    }
    while !handle.is_finished() {
        std::thread::sleep(Duration::from_millis(1));
    }
    let state = handle.state();
    let stats = handle.join().unwrap();
    let report = drive
        .take_report()
        .expect("the bus is dropped with the loop")
        .unwrap();
    let band_rpm: f64 = report
        .runs
        .iter()
        .flat_map(|r| r.points.iter())
        .filter(|p| p.time_s >= band_from_s)
        .map(|p| (p.speed_rpm - SPEED_RPM).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "{spec}: band {band_rpm:.2} rpm from {band_from_s} s; lost {}, late {}, stale {}, \
         duplicate {}, bad {}, stale status {}; drive's faults {:?}",
        stats.lost_feedback,
        stats.late_feedback,
        stats.stale_feedback,
        stats.duplicate_feedback,
        stats.bad_frames,
        stats.stale_drive_status,
        (
            stats.bus.fault_drops,
            stats.bus.fault_duplicates,
            stats.bus.fault_reorders,
            stats.bus.fault_length_changes,
            stats.bus.fault_flood_frames
        )
    );
    Run {
        drive_bus: stats.bus,
        stats,
        state,
        telemetry: telemetry.try_iter().collect(),
        band_rpm,
    }
}

/// The band of a clean run, the reference for the faulted ones.
fn clean_band_rpm() -> f64 {
    let clean = run("seed=1", 6000, false, None, 0.1);
    assert!(clean.band_rpm < 15.0, "{}", clean.band_rpm);
    clean.band_rpm
}

fn no_fault(r: &Run) -> bool {
    r.telemetry.iter().all(|t| t.state == LoopState::Running)
}

#[test]
fn a_duplicated_feedback_is_a_second_answer_and_a_conflict_fault() {
    let r = run(
        &format!("duplicate=0.002,ids={:#05x},seed=11", feedback_id()),
        6000,
        false,
        None,
        0.1,
    );
    assert!(r.drive_bus.fault_duplicates >= 1, "{:?}", r.drive_bus);
    assert!(r.stats.duplicate_feedback >= 1, "{:?}", r.stats);
    assert_eq!(
        r.state.fault(),
        Some(FaultCode::ConflictingFrames),
        "{:?}",
        r.stats
    );
    // Tripped in the period the copy arrived: the first duplicate.
    assert!(r.stats.fault_trips >= 1);
}

#[test]
fn duplicated_drive_status_frames_are_rejected_as_stale_and_control_is_kept() {
    let band = clean_band_rpm();
    let status_id = can_id(Function::DriveStatus, RtConfig::lockstep().node);
    let r = run(
        &format!("duplicate=0.5,ids={status_id:#05x},seed=3"),
        6000,
        false,
        None,
        0.1,
    );
    assert!(r.drive_bus.fault_duplicates >= 3, "{:?}", r.drive_bus);
    assert_eq!(
        r.stats.stale_drive_status, r.drive_bus.fault_duplicates,
        "{:?}",
        r.stats
    );
    assert!(no_fault(&r), "{:?}", r.stats);
    assert!(r.band_rpm < band + 5.0, "{} vs {band}", r.band_rpm);
}

#[test]
fn a_reordered_feedback_is_lost_in_its_period_and_rejected_after() {
    let band = clean_band_rpm();
    let r = run(
        &format!("reorder=0.01,ids={:#05x},seed=5", feedback_id()),
        6000,
        false,
        None,
        0.1,
    );
    let reorders = r.drive_bus.fault_reorders;
    assert!(reorders >= 20, "{:?}", r.drive_bus);
    // Its own period gave up on it; when it came, after the next one, it
    // answered no Command in flight: late (an older sequence), never used.
    // The last one may be held past the run's end, where no period waits
    // for it.
    assert!(r.stats.lost_feedback + 1 >= reorders, "{:?}", r.stats);
    assert!(
        r.stats.late_feedback + r.stats.stale_feedback >= reorders - 1,
        "{reorders} reordered: {:?}",
        r.stats
    );
    assert_eq!(r.stats.duplicate_feedback, 0);
    assert!(no_fault(&r), "{:?}", r.stats);
    assert!(r.band_rpm < band + 5.0, "{} vs {band}", r.band_rpm);
}

#[test]
fn a_feedback_of_another_length_is_a_bad_frame_never_acted_on() {
    let band = clean_band_rpm();
    let r = run(
        &format!("length=0.01,ids={:#05x},seed=7", feedback_id()),
        6000,
        false,
        None,
        0.1,
    );
    let changed = r.drive_bus.fault_length_changes;
    assert!(changed >= 20, "{:?}", r.drive_bus);
    // Every one of them fails to decode and leaves its period without an
    // answer.
    assert_eq!(r.stats.bad_frames, changed, "{:?}", r.stats);
    assert!(r.stats.lost_feedback >= changed, "{:?}", r.stats);
    assert!(no_fault(&r), "{:?}", r.stats);
    assert!(r.band_rpm < band + 5.0, "{} vs {band}", r.band_rpm);
}

#[test]
fn a_silent_drive_is_lost_feedback_after_k_periods_and_recovers_after_a_clear() {
    // Every frame the drive sends from its 2000th on, for 400 frames.
    let r = run("silence=2000+400", 9000, false, Some(3000), 0.35);
    // K = 20 losses in a row (RtConfig::max_consecutive_lost); a loaded
    // host may make a single Feedback late elsewhere, never K in a row.
    let k = u64::from(RtConfig::lockstep().max_consecutive_lost);
    let silent_from = r
        .telemetry
        .windows(k as usize)
        .find(|w| w.iter().all(|t| t.sample.is_none()))
        .map(|w| w[0].period)
        .expect("K periods in a row without feedback");
    let first_fault = r
        .telemetry
        .iter()
        .find(|t| t.state.fault().is_some())
        .expect("a fault");
    assert_eq!(first_fault.state.fault(), Some(FaultCode::LostFeedback));
    assert!(
        (silent_from + k - 1..=silent_from + k).contains(&first_fault.period),
        "silent from {silent_from}, fault at {}",
        first_fault.period
    );
    assert!(r.stats.max_consecutive_lost >= 300, "{:?}", r.stats);
    assert_eq!(r.drive_bus.fault_drops, 400);
    // Cleared at period 3000 (the drive answers again), enabled, running.
    assert_eq!(r.state, LoopState::Running, "{:?}", r.stats);
    assert!(r.band_rpm < 30.0, "{}", r.band_rpm);
}

#[test]
fn a_flood_of_foreign_ids_is_ignored_and_control_is_kept() {
    let band = clean_band_rpm();
    // The loop hears every id: the foreign frames reach its own checks.
    let r = run("flood=4,seed=13", 6000, true, None, 0.1);
    let flood = r.drive_bus.fault_flood_frames;
    assert!(flood >= 4 * 6000, "{:?}", r.drive_bus);
    // A function code the protocol does not use fails to decode: each is
    // a bad frame, counted and dropped (the last few may still be queued
    // when the loop ends); none is the drive's.
    let rejected = r.stats.bad_frames + r.stats.ignored_frames;
    assert!(
        (flood - 8..=flood).contains(&rejected),
        "{flood}: {:?}",
        r.stats
    );
    assert_eq!(r.stats.duplicate_feedback + r.stats.stale_feedback, 0);
    // Reading them costs time: a loaded host may answer some Feedbacks
    // after the 2 ms lockstep deadline (late, bridged on the model), never
    // K in a row.
    assert!(no_fault(&r), "{:?}", r.stats);
    assert!(r.band_rpm < band + 5.0, "{} vs {band}", r.band_rpm);
}
