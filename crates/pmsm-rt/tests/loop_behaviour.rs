//! What the loop does when the drive misbehaves, and how it ends.

mod common;

use pmsm_bus::{InProcessBus, InProcessConfig};
use pmsm_control::ActuationDelay;
use pmsm_emu::EmuLimits;
use pmsm_rt::{controller_filters, FaultCode, LoopState, RtConfig, RtError, RtLoop, StopReason};

/// The state after a run of lost Feedbacks.
const LOST_FEEDBACK: LoopState = LoopState::Fault(FaultCode::LostFeedback);
use std::time::Duration;

#[test]
fn lost_feedback_is_counted_and_a_run_of_losses_disables_the_drive() {
    // The drive answers 100 Commands, then falls silent. The timeout is
    // generous so that only the silence loses frames, however loaded the
    // machine.
    let rt = RtConfig {
        feedback_timeout: Duration::from_millis(100),
        max_consecutive_lost: 5,
        max_periods: Some(110),
        shutdown_timeout: Duration::from_millis(10),
        ..RtConfig::lockstep()
    };
    let rig = common::rig(
        rt,
        common::lockstep_emu(),
        EmuLimits {
            max_commands: Some(100),
            ..EmuLimits::default()
        },
    );
    let c = rig.rt.commander();
    c.set_speed(500.0).unwrap();
    c.enable().unwrap();
    let telemetry = rig.rt.telemetry();
    let stats = rig.rt.start().unwrap().join().unwrap();
    rig.bus.close();
    let emu = rig.emu.join().unwrap();
    assert_eq!(emu.stats.commands, 100);
    assert_eq!(stats.periods, 110);
    assert_eq!(stats.controller_steps, 100);
    assert_eq!(stats.lost_feedback, 10);
    assert_eq!(stats.max_consecutive_lost, 10);
    assert_eq!(stats.fault_trips, 1);
    assert_eq!(stats.stop_reason, StopReason::PeriodLimit);
    assert!(!stats.drive_acknowledged_stop);
    let t: Vec<_> = telemetry.try_iter().collect();
    assert_eq!(t.len(), 110);
    // No step on stale data: a lost sample is bridged by a step on the
    // model's prediction of it, whose decision the next Command carries;
    // the drive is disabled (enable = 0) from the fifth loss on, and then
    // nothing is decided.
    assert!(t[100].sample.is_none());
    let bridged = t[100].output.expect("a step on the model");
    assert_eq!(t[101].vector_sent, bridged.vector);
    assert_eq!(stats.steps_on_model, 5);
    assert_eq!(stats.coasted_unpowered_periods, 0);
    assert!(t[105].output.is_none());
    assert_eq!(t[103].state, LoopState::Running);
    assert_eq!(t[104].state, LOST_FEEDBACK);
    assert_eq!(t[109].state, LOST_FEEDBACK);
}

#[test]
fn no_drive_on_the_bus_is_a_clear_error_before_any_period() {
    let bus = InProcessBus::new(InProcessConfig::default());
    let rt = RtConfig {
        startup_timeout: Duration::from_millis(50),
        ..RtConfig::lockstep()
    };
    let endpoint = bus.endpoint(&controller_filters(rt.node));
    let r = RtLoop::new(rt, endpoint, common::drive_controller())
        .unwrap()
        .start()
        .unwrap()
        .join();
    match r {
        Err(RtError::DriveNotResponding {
            node: 1,
            timeout_ms: 50,
        }) => {}
        other => panic!("expected DriveNotResponding, got {other:?}"),
    }
}

#[test]
fn stop_command_ends_the_run_and_the_drive_acknowledges() {
    let rig = common::rig(
        RtConfig::lockstep(),
        common::lockstep_emu(),
        EmuLimits::default(),
    );
    let c = rig.rt.commander();
    c.set_speed(1000.0).unwrap();
    c.enable().unwrap();
    let handle = rig.rt.start().unwrap();
    while handle.periods_done() < 500 {
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(handle.state(), LoopState::Running);
    handle.commander().stop().unwrap();
    let stats = handle.join().unwrap();
    assert_eq!(stats.stop_reason, StopReason::StopCommand);
    assert!(stats.drive_acknowledged_stop);
    assert_eq!(stats.lost_feedback, 0);
    assert!(stats.drive_heartbeats >= 2, "boot-up and stopped answers");
    let status = stats.last_drive_status.expect("a DriveStatus arrived");
    assert_eq!(status.dc_bus_v(), 311.0);
    let report = rig.emu.finish().unwrap();
    assert_eq!(report.stats.runs_finished, 1);
    assert_eq!(report.stats.commands, stats.periods);
}

#[test]
fn disable_sends_safe_commands_and_enable_resumes_from_a_reset_controller() {
    // Paced at real time and stopped by the test: an unpaced loop with an
    // end of its own could finish before a test thread the host keeps
    // waiting has sent the enable.
    let rt = RtConfig {
        pace: Some(1.0),
        telemetry_capacity: 32_768,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    let c = rig.rt.commander();
    c.set_speed(1000.0).unwrap();
    c.enable().unwrap();
    let telemetry = rig.rt.telemetry();
    let handle = rig.rt.start().unwrap();
    let wait_for_period = |n: u64| {
        while handle.periods_done() < n {
            std::thread::sleep(Duration::from_micros(200));
        }
    };
    wait_for_period(1000);
    handle.commander().disable().unwrap();
    wait_for_period(handle.periods_done() + 1000);
    handle.commander().enable().unwrap();
    wait_for_period(handle.periods_done() + 1000);
    handle.commander().stop().unwrap();
    let stats = handle.join().unwrap();
    let _ = rig.emu.finish();
    let t: Vec<_> = telemetry.try_iter().collect();
    assert_eq!(stats.telemetry_dropped, 0);
    // Disabled from Running: ready to switch on, gates off.
    let disabled: Vec<_> = t.iter().filter(|x| x.state == LoopState::Ready).collect();
    assert!(!disabled.is_empty());
    assert!(disabled
        .iter()
        .all(|x| x.vector_sent == pmsm_core::VoltageVector::V0 && x.output.is_none()));
    assert!(stats.controller_steps < stats.periods);
    assert_eq!(t.last().unwrap().state, LoopState::Running);
}

#[test]
fn lost_feedbacks_are_coasted_and_auto_reenable_resumes_when_feedback_returns() {
    // The wire eats Feedbacks 100..110 of the drive; then they come back.
    let rt = RtConfig {
        feedback_timeout: Duration::from_millis(50),
        max_consecutive_lost: 5,
        auto_reenable: true,
        max_periods: Some(400),
        ..RtConfig::lockstep()
    };
    let (stats, t) = common::run_dropping_feedbacks(rt, 101..=110, ActuationDelay::OneSample);
    assert_eq!(stats.lost_feedback, 10);
    // Bridged on the model while running (losses 1..=5, the fifth trips
    // the safe state), then coasted unpowered in the safe state (losses
    // 6..=10: the drive's gates are off), so the re-enable resumes without
    // a resync.
    assert_eq!(stats.steps_on_model, 5);
    assert_eq!(stats.coasted_unpowered_periods, 5);
    assert_eq!(stats.fault_trips, 1);
    assert_eq!(stats.auto_reenables, 1);
    assert_eq!(stats.controller_resyncs, 0);
    assert_eq!(stats.periods, stats.controller_steps + stats.lost_feedback);
    assert_eq!(t[104].state, LOST_FEEDBACK);
    assert_eq!(t[109].vector_sent, pmsm_core::VoltageVector::V0);
    // Feedback 110 answers a disabled Command: the loop re-enables and
    // steps on it; Command 111 is enabled again.
    assert_eq!(t[110].state, LoopState::Running);
    assert!(t[110].output.is_some());
    assert_eq!(t.last().unwrap().state, LoopState::Running);
}

#[test]
fn free_running_against_a_busy_polling_drive() {
    // Free-running emulator spinning on its endpoint, loop busy-polling its
    // Feedback: the handshake, the periods and the end of the run work the
    // same (how many feedbacks arrive in time depends on the machine).
    let rt = RtConfig {
        max_periods: Some(2000),
        feedback_busy_poll: true,
        // As long as free-running allows: how many Feedbacks make it in
        // time depends on the machine's load, which the test must not
        // assume; the accounting below holds whatever it is.
        feedback_timeout: Duration::from_micros(49),
        // A loaded machine may lose 20 feedbacks in a row: come back by
        // itself, so every period is stepped or lost.
        auto_reenable: true,
        lock_memory: false,
        // The drive's "stopped" answer comes from a thread that competes
        // for the cores with every spinning thread of the test run.
        shutdown_timeout: Duration::from_secs(10),
        ..RtConfig::default()
    };
    let emu = pmsm_emu::EmuConfig {
        mode: pmsm_emu::EmuMode::FreeRunning,
        busy_poll: true,
        ..pmsm_emu::EmuConfig::default()
    };
    let rig = common::rig(rt, emu, EmuLimits::default());
    let c = rig.rt.commander();
    c.set_speed(100.0).unwrap();
    c.enable().unwrap();
    let stats = rig.rt.start().unwrap().join().unwrap();
    let report = rig.emu.finish().unwrap();
    assert_eq!(stats.periods, 2000);
    assert_eq!(stats.periods, stats.controller_steps + stats.lost_feedback);
    assert!(stats.drive_acknowledged_stop);
    assert!(report.stats.commands > 0 && report.stats.commands <= stats.periods + 1);
    // Feedbacks came back (stepped on in time, or counted late).
    assert!(stats.controller_steps + stats.late_feedback > 0);
}

// The same behaviour on the two-sample schedule: period k sends Command k,
// then steps on Feedback k-1.

#[test]
fn two_sample_steps_on_the_previous_feedback_and_counts_losses_the_same() {
    // The drive answers 100 Commands, then falls silent.
    let rt = RtConfig {
        feedback_timeout: Duration::from_millis(100),
        max_consecutive_lost: 5,
        max_periods: Some(110),
        shutdown_timeout: Duration::from_millis(10),
        ..RtConfig::lockstep()
    };
    let rig = common::rig_with(
        rt,
        common::lockstep_emu(),
        EmuLimits {
            max_commands: Some(100),
            ..EmuLimits::default()
        },
        ActuationDelay::TwoSample,
    );
    let c = rig.rt.commander();
    c.set_speed(500.0).unwrap();
    c.enable().unwrap();
    let telemetry = rig.rt.telemetry();
    let stats = rig.rt.start().unwrap().join().unwrap();
    rig.bus.close();
    let emu = rig.emu.join().unwrap();
    assert_eq!(emu.stats.commands, 100);
    assert_eq!(stats.periods, 110);
    // Feedbacks 0..=99 are stepped in periods 1..=100; period 0 had none
    // due; Feedbacks 100..=108, due in periods 101..=109, never came.
    assert_eq!(stats.no_feedback_due, 1);
    assert_eq!(stats.controller_steps, 100);
    assert_eq!(stats.lost_feedback, 9);
    assert_eq!(stats.late_feedback, 0);
    assert_eq!(stats.fault_trips, 1);
    assert_eq!(
        stats.periods,
        stats.controller_steps + stats.lost_feedback + stats.no_feedback_due
    );
    let t: Vec<_> = telemetry.try_iter().collect();
    assert_eq!(t.len(), 110);
    assert_eq!(t[0].feedback_period, None);
    assert!(t[0].sample.is_none() && t[0].output.is_none());
    for (k, x) in t.iter().enumerate().skip(1) {
        assert_eq!(x.feedback_period, Some(k as u64 - 1));
    }
    // Commands 0 and 1 go out before any decision: V0.
    assert_eq!(t[0].vector_sent, pmsm_core::VoltageVector::V0);
    assert_eq!(t[1].vector_sent, pmsm_core::VoltageVector::V0);
    // The decision on Feedback k-1, taken in period k, is what Command k+1
    // carries.
    for k in 1..100 {
        let decided = t[k].output.expect("stepped").vector;
        assert_eq!(t[k + 1].vector_sent, decided, "period {k}");
    }
    // No step on stale data: the lost sample is bridged on the model, its
    // decision goes in the next Command; disabled from the fifth loss
    // (period 105) on.
    assert!(t[101].sample.is_none());
    let bridged = t[101].output.expect("a step on the model");
    assert_eq!(t[102].vector_sent, bridged.vector);
    assert_eq!(stats.steps_on_model, 5);
    assert_eq!(t[104].state, LoopState::Running);
    assert_eq!(t[105].state, LOST_FEEDBACK);
}

#[test]
fn two_sample_losses_are_coasted_and_an_early_feedback_is_kept() {
    // The wire eats Feedbacks 100..=109. Waiting for a lost Feedback k-1,
    // the loop sees Feedback k arrive (lockstep answers at once): it keeps
    // it for the next period instead of dropping it as late.
    let rt = RtConfig {
        feedback_timeout: Duration::from_millis(50),
        max_consecutive_lost: 5,
        auto_reenable: true,
        max_periods: Some(400),
        ..RtConfig::lockstep()
    };
    let (stats, t) = common::run_dropping_feedbacks(rt, 101..=110, ActuationDelay::TwoSample);
    assert_eq!(stats.lost_feedback, 10);
    // Feedback 110 was kept, not dropped; the answer to the last Command,
    // which no period steps on, is not late either.
    assert_eq!(stats.late_feedback, 0);
    // 5 bridged on the model, 5 coasted unpowered in the safe state.
    assert_eq!(stats.steps_on_model, 5);
    assert_eq!(stats.coasted_unpowered_periods, 5);
    assert_eq!(stats.fault_trips, 1);
    assert_eq!(stats.auto_reenables, 1);
    assert_eq!(stats.controller_resyncs, 0);
    assert_eq!(
        stats.periods,
        stats.controller_steps + stats.lost_feedback + stats.no_feedback_due
    );
    assert!(stats.drive_acknowledged_stop);
    // Feedbacks 100..=109 were due in periods 101..=110.
    assert!(t[100].output.is_some());
    assert!((101..=110).all(|k| t[k].sample.is_none()));
    assert_eq!(t[105].state, LOST_FEEDBACK);
    assert_eq!(t[110].vector_sent, pmsm_core::VoltageVector::V0);
    // Feedback 110 (kept from period 110) answers a disabled Command: the
    // loop re-enables and steps on it in period 111.
    assert_eq!(t[111].feedback_period, Some(110));
    assert_eq!(t[111].state, LoopState::Running);
    assert!(t[111].output.is_some());
    assert_eq!(t.last().unwrap().state, LoopState::Running);
}

#[test]
fn two_sample_free_running_against_a_busy_polling_drive() {
    let rt = RtConfig {
        max_periods: Some(2000),
        feedback_busy_poll: true,
        // As long as free-running allows: how many Feedbacks make it in
        // time depends on the machine's load, which the test must not
        // assume; the accounting below holds whatever it is.
        feedback_timeout: Duration::from_micros(49),
        auto_reenable: true,
        lock_memory: false,
        // The drive's "stopped" answer comes from a thread that competes
        // for the cores with every spinning thread of the test run.
        shutdown_timeout: Duration::from_secs(10),
        ..RtConfig::default()
    };
    let emu = pmsm_emu::EmuConfig {
        mode: pmsm_emu::EmuMode::FreeRunning,
        busy_poll: true,
        ..pmsm_emu::EmuConfig::default()
    };
    let rig = common::rig_with(rt, emu, EmuLimits::default(), ActuationDelay::TwoSample);
    let c = rig.rt.commander();
    c.set_speed(100.0).unwrap();
    c.enable().unwrap();
    let stats = rig.rt.start().unwrap().join().unwrap();
    let report = rig.emu.finish().unwrap();
    assert_eq!(stats.periods, 2000);
    assert_eq!(stats.no_feedback_due, 1);
    assert_eq!(
        stats.periods,
        stats.controller_steps + stats.lost_feedback + stats.no_feedback_due
    );
    assert_eq!(stats.wake_latency.count(), stats.periods + 1);
    assert!(stats.drive_acknowledged_stop);
    assert!(report.stats.commands > 0 && report.stats.commands <= stats.periods + 1);
    // Feedbacks came back (stepped on in time, or counted late).
    assert!(stats.controller_steps + stats.late_feedback > 0);
}

#[test]
fn a_safe_state_longer_than_the_unpowered_coast_bound_is_not_coasted_through() {
    // 410 Feedbacks lost in a row: 5 bridged on the model, then the safe
    // state, coasted unpowered for MAX_SAFE_COAST_PERIODS and no further
    // (the re-enable then resyncs the controller).
    let lost = 410u32;
    let rt = RtConfig {
        // Generous enough that only the silence loses frames on a loaded
        // machine; a stray late one is bridged and counted like the rest.
        feedback_timeout: Duration::from_millis(20),
        max_consecutive_lost: 5,
        auto_reenable: true,
        max_periods: Some(600),
        ..RtConfig::lockstep()
    };
    let (stats, _) =
        common::run_dropping_feedbacks(rt, 101..=100 + lost, ActuationDelay::OneSample);
    assert!(stats.lost_feedback >= u64::from(lost));
    // Every loss is bridged but those of the silence past the bound: 410
    // lost = 5 on the model + 405 in the safe state, of which 400 coasted.
    let beyond = u64::from(lost) - 5 - pmsm_rt::MAX_SAFE_COAST_PERIODS;
    assert_eq!(
        stats.steps_on_model + stats.coasted_unpowered_periods,
        stats.lost_feedback - beyond
    );
    assert_eq!(stats.fault_trips, 1);
    assert_eq!(stats.auto_reenables, 1);
    assert_eq!(stats.periods, stats.controller_steps + stats.lost_feedback);
}

#[test]
fn a_telemetry_hold_waits_for_a_slow_reader_and_loses_nothing() {
    // A channel of 8 samples and an unpaced loop of 400 periods. With a
    // hold, a reader that starts 50 ms late finds the loop waiting on its
    // ninth sample, then reads every period's sample, in order. Without
    // one, a reader that reads only once the loop has ended gets the first
    // 8 and the loop counts the other 392 dropped. Neither depends on how
    // fast the host runs the loop.
    let rig_of = |hold: Option<Duration>| {
        let rt = RtConfig {
            max_periods: Some(400),
            telemetry_capacity: 8,
            telemetry_hold: hold,
            ..RtConfig::lockstep()
        };
        common::rig(rt, common::lockstep_emu(), EmuLimits::default())
    };

    let rig = rig_of(Some(Duration::from_secs(5)));
    let telemetry = rig.rt.telemetry();
    let handle = rig.rt.start().unwrap();
    std::thread::sleep(Duration::from_millis(50));
    // Period k publishes sample k: the loop is in period 8 at the most.
    assert!(handle.periods_done() <= 9, "{}", handle.periods_done());
    let mut periods = Vec::new();
    while let Ok(t) = telemetry.recv_timeout(Duration::from_secs(5)) {
        periods.push(t.period);
    }
    let held = handle.join().unwrap();
    let _ = rig.emu.finish();
    assert_eq!(held.telemetry_dropped, 0);
    assert_eq!(held.telemetry_sent, 400);
    assert_eq!(periods, (0..400).collect::<Vec<u64>>());

    let rig = rig_of(None);
    let telemetry = rig.rt.telemetry();
    let unheld = rig.rt.start().unwrap().join().unwrap();
    let _ = rig.emu.finish();
    let periods: Vec<u64> = telemetry.try_iter().map(|t| t.period).collect();
    assert_eq!((unheld.telemetry_sent, unheld.telemetry_dropped), (8, 392));
    assert_eq!(periods, (0..8).collect::<Vec<u64>>());
}

#[test]
fn a_real_time_loop_refuses_a_telemetry_hold() {
    let rt = RtConfig {
        telemetry_hold: Some(Duration::from_millis(1)),
        ..RtConfig::default()
    };
    let e = rt.validate().unwrap_err();
    assert!(e.to_string().contains("telemetry_hold"), "{e}");
}

#[test]
fn an_overrun_skips_period_indices_and_the_status_period_counts_them() {
    // The loop's 500th Command stalls it for 5 ms (100 periods) inside its
    // send: the next wake-up is an overrun. The skipped periods are counted
    // missed and skipped in the period index that telemetry and the status
    // carry, so that index runs ahead of the periods run by exactly the
    // missed ones (a loaded host may add overruns of its own; the
    // accounting holds for all of them).
    let rt = RtConfig {
        max_periods: Some(2000),
        feedback_timeout: Duration::from_micros(40),
        auto_reenable: true,
        lock_memory: false,
        shutdown_timeout: Duration::from_secs(10),
        ..RtConfig::default()
    };
    let bus = common::bus();
    let free_running = pmsm_emu::EmuConfig {
        mode: pmsm_emu::EmuMode::FreeRunning,
        ..pmsm_emu::EmuConfig::default()
    };
    let emu = common::spawn_emulator(&bus, rt.node, free_running, EmuLimits::default());
    let mut commands = 0u32;
    let stall_once = move |f: &mut pmsm_bus::RawFrame| {
        if matches!(
            pmsm_protocol::Frame::decode(f),
            Ok((_, pmsm_protocol::Frame::Command(_)))
        ) {
            commands += 1;
            if commands == 500 {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        pmsm_bus::FaultAction::Deliver
    };
    let endpoint = pmsm_bus::FaultyBus::new(bus.endpoint(&controller_filters(rt.node)), stall_once);
    let rt = RtLoop::new(rt, endpoint, common::drive_controller()).unwrap();
    let c = rt.commander();
    c.set_speed(100.0).unwrap();
    c.enable().unwrap();
    let telemetry = rt.telemetry();
    let handle = rt.start().unwrap();
    while !handle.is_finished() {
        std::thread::sleep(Duration::from_millis(1));
    }
    let status = handle.status();
    let stats = handle.join().unwrap();
    let _ = emu.finish();
    let t: Vec<_> = telemetry.try_iter().collect();
    assert_eq!(t.len() as u64, stats.periods);
    let skipped: u64 = t.windows(2).map(|w| w[1].period - w[0].period - 1).sum();
    assert!(stats.overruns >= 1 && skipped >= 99, "{stats:?}");
    assert_eq!(
        t.last().unwrap().period,
        t[0].period + stats.periods - 1 + skipped
    );
    // The index starts at 0; a loaded host may also make the first wake-up
    // (before sample 0) or the last (the one that found the period limit)
    // late: missed periods with no sample after or before them.
    assert!(t[0].period + skipped <= stats.missed_periods);
    // The final status, published as the loop stopped, names the period it
    // stopped in: every period run or skipped so far.
    assert_eq!(status.periods, stats.periods);
    assert_eq!(status.missed_periods, stats.missed_periods);
    assert_eq!(status.period, stats.periods + stats.missed_periods);
}
