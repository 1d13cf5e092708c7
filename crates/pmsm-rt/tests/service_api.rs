//! What a service (pmsmd) builds on: command ids and their outcome, speed
//! ramps, the CiA 402 state machine and its faults, the bumpless controller
//! switch, paced lockstep, the status snapshot and the heartbeat; each on
//! the in-process bus against the emulated drive in lockstep.

mod common;

use pmsm_control::{ActuationDelay, ControllerKind, SpeedGains, TorqueLimit};
use pmsm_core::units::rad_s_to_rpm;
use pmsm_emu::EmuLimits;
use pmsm_rt::{
    Ack, FaultCode, LoopState, Outcome, Refusal, Request, RtConfig, RtHandle, StopReason, Telemetry,
};
use std::time::Duration;

use common::wait_for_period;

fn ack_of(handle: &RtHandle, id: u64) -> Ack {
    let ack = handle
        .acks()
        .recv_timeout(Duration::from_secs(60))
        .expect("an ack");
    assert_eq!(ack.id, id);
    ack
}

fn speed_rpm(t: &Telemetry) -> f64 {
    rad_s_to_rpm(t.output.expect("a decision").omega_est_rad_s)
}

#[test]
fn a_command_id_is_acknowledged_and_recorded_as_applied() {
    // Tests that talk to a running loop pace it at real time and stop it
    // themselves: an unpaced loop with an end of its own could finish
    // before a test thread the host keeps waiting has sent its request.
    let rt = RtConfig {
        pace: Some(1.0),
        telemetry_capacity: 32_768,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    let c = rig.rt.commander();
    let telemetry = rig.rt.telemetry();
    c.send(1, Request::Enable).unwrap();
    c.send(
        2,
        Request::SetSpeed {
            speed_rpm: 500.0,
            ramp_rpm_s: None,
        },
    )
    .unwrap();
    let handle = rig.rt.start().unwrap();
    assert_eq!(ack_of(&handle, 1).outcome, Outcome::Applied);
    let ack = ack_of(&handle, 2);
    assert_eq!((ack.outcome, ack.period), (Outcome::Applied, 0));
    wait_for_period(&handle, 1000);
    // Commands without an id get no ack, and leave the record alone.
    handle.commander().set_speed(600.0).unwrap();
    wait_for_period(&handle, handle.periods_done() + 2000);
    handle.commander().stop().unwrap();
    let stats = handle.join().unwrap();
    let _ = rig.emu.finish();
    let t: Vec<_> = telemetry.try_iter().collect();
    assert_eq!(stats.telemetry_dropped, 0);
    assert_eq!(t.len() as u64, stats.periods);
    assert!(t.iter().all(|x| x.last_applied_id == 2));
    assert!(t.last().unwrap().speed_setpoint_rpm == 600.0);
    assert_eq!(stats.acks_dropped, 0);
}

#[test]
fn a_ramp_moves_the_reference_at_its_rate_and_feeds_it_forward() {
    let rt = RtConfig {
        max_periods: Some(6000),
        max_acceleration_rpm_s: Some(20_000.0),
        telemetry_capacity: 32_768,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    let c = rig.rt.commander();
    let telemetry = rig.rt.telemetry();
    // Faster than the limit: refused, nothing queued.
    let too_fast = c.send(
        9,
        Request::SetSpeed {
            speed_rpm: 1000.0,
            ramp_rpm_s: Some(30_000.0),
        },
    );
    assert!(too_fast.is_err());
    c.enable().unwrap();
    c.send(
        3,
        Request::SetSpeed {
            speed_rpm: 1000.0,
            ramp_rpm_s: Some(5000.0),
        },
    )
    .unwrap();
    let stats = rig.rt.start().unwrap().join().unwrap();
    let _ = rig.emu.finish();
    let t: Vec<_> = telemetry.try_iter().collect();
    // 5000 rpm/s = 0.25 rpm a period: 1000 rpm after 4000 periods.
    for k in [1usize, 100, 2000, 3999] {
        let want = 0.25 * (k + 1) as f64;
        assert!(
            (t[k].speed_ref_rpm - want).abs() < 1e-6,
            "period {k}: {}",
            t[k].speed_ref_rpm
        );
        assert_eq!(t[k].speed_setpoint_rpm, 1000.0);
    }
    assert_eq!(t[4000].speed_ref_rpm, 1000.0);
    // The motor follows the ramp closely (its rate is fed forward).
    let lag_rpm = t[3000].speed_ref_rpm - speed_rpm(&t[3000]);
    assert!(lag_rpm.abs() < 30.0, "speed lags the ramp by {lag_rpm} rpm");
    let end = speed_rpm(&t[5999]);
    assert!((end - 1000.0).abs() < 20.0, "{end} rpm");
    assert_eq!(stats.lost_feedback, 0);
}

#[test]
fn a_quick_stop_ramps_to_zero_then_disables_at_standstill_and_refuses_enable_meanwhile() {
    let rt = RtConfig {
        pace: Some(1.0),
        quick_stop_decel_rpm_s: 10_000.0,
        telemetry_capacity: 32_768,
        ..RtConfig::lockstep()
    };
    let (standstill_rpm, standstill_periods) = (rt.standstill_rpm, rt.standstill_periods as usize);
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    let c = rig.rt.commander();
    let telemetry = rig.rt.telemetry();
    c.set_speed(1000.0).unwrap();
    c.enable().unwrap();
    let handle = rig.rt.start().unwrap();
    wait_for_period(&handle, 4000);
    // Back to back: the enable arrives while the stop ramps (2000 periods).
    handle.commander().send(10, Request::QuickStop).unwrap();
    handle.commander().send(11, Request::Enable).unwrap();
    let stop_at = ack_of(&handle, 10);
    assert_eq!(stop_at.outcome, Outcome::Applied);
    let refused = ack_of(&handle, 11);
    wait_for_period(&handle, stop_at.period + 8000);
    handle.commander().stop().unwrap();
    let stats = handle.join().unwrap();
    let _ = rig.emu.finish();
    let t: Vec<_> = telemetry.try_iter().collect();
    let k = stop_at.period as usize;
    assert_eq!(t[k].state, LoopState::QuickStop);
    // 10 000 rpm/s = 0.5 rpm a period, from 1000 rpm: 2000 periods.
    assert!((t[k + 1000].speed_ref_rpm - (1000.0 - 0.5 * 1001.0)).abs() < 1e-6);
    let ref_zero = t
        .iter()
        .position(|x| x.speed_ref_rpm == 0.0 && x.period > k as u64)
        .expect("the reference reaches zero");
    assert!(
        (ref_zero as i64 - (k as i64 + 2000)).abs() <= 1,
        "reference at zero at {ref_zero}"
    );
    let done = t
        .iter()
        .position(|x| x.state == LoopState::Disabled && x.period > k as u64)
        .expect("the quick stop ends");
    // Quick stop active until the motor stands still: through the ramp and
    // after the reference is zero, until the speed has stayed below the
    // threshold for the periods needed; only then Disabled.
    assert!(t[k..done].iter().all(|x| x.state == LoopState::QuickStop));
    let still = |x: &Telemetry| speed_rpm(x).abs() < standstill_rpm;
    assert!(
        t[done - standstill_periods..done].iter().all(still),
        "at standstill for the {standstill_periods} periods before {done}"
    );
    // Period p looks at the speed of step p - 1; counting starts in the
    // period the reference reaches zero, so it cannot end sooner.
    assert!(
        done + 1 >= ref_zero + standstill_periods,
        "{ref_zero} {done}"
    );
    println!(
        "quick stop from period {k}: reference at zero at {ref_zero} ({:.1} rpm), disabled \
         at {done} ({:.1} rpm)",
        speed_rpm(&t[ref_zero]),
        speed_rpm(&t[done - 1])
    );
    assert!(t[done..].iter().all(|x| x.output.is_none()));
    assert!(refused.period < done as u64);
    assert_eq!(refused.outcome, Outcome::Refused(Refusal::QuickStopActive));
    assert_eq!(stats.fault_trips, 0);
}

#[test]
fn a_quick_stop_stays_active_while_the_motor_is_not_at_standstill() {
    // Quick stop with 2 N m on the shaft: the reference reaches zero in
    // 0.1 s and the controller then holds the motor near rest against the
    // load. The standstill threshold is set far below the speed estimate's
    // ripple at rest (a few hundredths of an rpm), so the motor never
    // counts as stopped: the drive stays in QuickStop with its gates on to
    // the end, where before it disabled as soon as the reference was zero.
    let rt = RtConfig {
        pace: Some(1.0),
        quick_stop_decel_rpm_s: 10_000.0,
        standstill_rpm: 1e-6,
        telemetry_capacity: 32_768,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    let c = rig.rt.commander();
    let telemetry = rig.rt.telemetry();
    c.set_speed(1000.0).unwrap();
    c.enable().unwrap();
    c.load_step_at(2.0, 0.0, Some(2000)).unwrap();
    let handle = rig.rt.start().unwrap();
    wait_for_period(&handle, 4000);
    handle.commander().send(10, Request::QuickStop).unwrap();
    let stop_at = ack_of(&handle, 10);
    wait_for_period(&handle, stop_at.period + 8000);
    handle.commander().stop().unwrap();
    let _ = handle.join().unwrap();
    let _ = rig.emu.finish();
    let t: Vec<_> = telemetry.try_iter().collect();
    let k = stop_at.period as usize;
    assert!(t[k + 2100].speed_ref_rpm == 0.0);
    assert!(
        t[k..].iter().all(|x| x.state == LoopState::QuickStop),
        "quick stop active to the end"
    );
    let end = t.last().unwrap();
    println!(
        "quick stop under 2 N m: {:.2} rpm at the end",
        speed_rpm(end)
    );
    assert!(speed_rpm(end).abs() < 20.0, "held near rest");
}

#[test]
fn a_lost_feedback_fault_latches_until_cleared_and_enable_is_refused_with_its_reason() {
    // The wire eats Feedbacks 101..=110: the fifth loss trips; Feedbacks
    // come back, the fault stays (no auto_reenable).
    let rt = RtConfig {
        feedback_timeout: Duration::from_millis(50),
        max_consecutive_lost: 5,
        pace: Some(1.0),
        telemetry_capacity: 32_768,
        ..RtConfig::lockstep()
    };
    let rig = common::rig_dropping_feedbacks(rt, 101..=110, ActuationDelay::OneSample);
    let c = rig.rt.commander();
    c.set_speed(500.0).unwrap();
    c.enable().unwrap();
    let telemetry = rig.rt.telemetry();
    let handle = rig.rt.start().unwrap();
    wait_for_period(&handle, 2000);
    let fault = LoopState::Fault(FaultCode::LostFeedback);
    assert_eq!(handle.state(), fault);
    handle.commander().send(20, Request::Enable).unwrap();
    let refusal = Refusal::FaultLatched(FaultCode::LostFeedback);
    assert_eq!(ack_of(&handle, 20).outcome, Outcome::Refused(refusal));
    assert_eq!(
        refusal.to_string(),
        "refused: a fault is latched: clear faults first (lost-feedback)"
    );
    handle.commander().send(21, Request::ClearFaults).unwrap();
    let cleared_ack = ack_of(&handle, 21);
    assert_eq!(cleared_ack.outcome, Outcome::Applied);
    // Let periods pass in Disabled: an Enable sent at once could be taken
    // in the same period as the clear (the loop drains several commands).
    wait_for_period(&handle, cleared_ack.period + 10);
    handle.commander().send(22, Request::Enable).unwrap();
    let enabled = ack_of(&handle, 22);
    assert_eq!(enabled.outcome, Outcome::Applied);
    // The snapshot is published every 200 periods.
    wait_for_period(&handle, enabled.period + 500);
    let status = handle.status();
    assert_eq!(status.last_refused_id, 20);
    assert_eq!(status.last_refusal, Some(refusal));
    handle.commander().stop().unwrap();
    let stats = handle.join().unwrap();
    let _ = rig.emu.finish();
    let t: Vec<_> = telemetry.try_iter().collect();
    assert_eq!(t[104].state, fault);
    let cleared = t
        .iter()
        .find(|x| x.last_applied_id == 21)
        .expect("cleared in telemetry");
    assert_eq!(cleared.state, LoopState::Disabled);
    assert_eq!(t.last().unwrap().state, LoopState::Running);
    assert_eq!(stats.fault_trips, 1);
    assert_eq!(stats.auto_reenables, 0);
}

#[test]
fn a_silent_drive_heartbeat_and_a_closed_bus_are_faults() {
    // A heartbeat timeout shorter than the drive's 100 ms heartbeat.
    let rt = RtConfig {
        drive_heartbeat_timeout: Duration::from_millis(20),
        max_periods: Some(5000),
        telemetry_capacity: 32_768,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    let c = rig.rt.commander();
    c.set_speed(300.0).unwrap();
    c.enable().unwrap();
    let telemetry = rig.rt.telemetry();
    let handle = rig.rt.start().unwrap();
    let reader = handle.status_reader().clone();
    let stats = handle.join().unwrap();
    let _ = rig.emu.finish();
    let t: Vec<_> = telemetry.try_iter().collect();
    // 20 ms = 400 periods after the last heartbeat; the drive sends one
    // every 2000.
    let tripped = t
        .iter()
        .position(|x| x.state != LoopState::Running)
        .expect("a trip");
    assert!((400..2400).contains(&tripped), "tripped at {tripped}");
    let lost = LoopState::Fault(FaultCode::HeartbeatLost);
    assert!(t[tripped..].iter().all(|x| x.state == lost));
    assert!(t[tripped + 1..]
        .iter()
        .all(|x| x.vector_sent == pmsm_core::VoltageVector::V0));
    assert_eq!(stats.fault_trips, 1);
    assert_eq!(reader.state(), LoopState::Fault(FaultCode::HeartbeatLost));

    // The bus closed under a running loop.
    let rig = common::rig(
        RtConfig::lockstep(),
        common::lockstep_emu(),
        EmuLimits::default(),
    );
    rig.rt.commander().enable().unwrap();
    let handle = rig.rt.start().unwrap();
    wait_for_period(&handle, 100);
    rig.bus.close();
    let reader = handle.status_reader().clone();
    let stats = handle.join().unwrap();
    assert_eq!(stats.stop_reason, StopReason::BusClosed);
    assert_eq!(reader.state(), LoopState::Fault(FaultCode::BusClosed));
    assert_eq!(
        reader.status().state,
        LoopState::Fault(FaultCode::BusClosed)
    );
}

/// Largest torque-reference step a switch may make, N m: under the DTC's
/// own torque ripple (+-0.5 N m at one sample of delay,
/// docs/experiments.md), so the drive cannot tell.
const SWITCH_TORQUE_STEP_NM: f64 = 0.5;

/// Largest speed deviation from the set-point in the 75 ms after a
/// switch, rpm.
const SWITCH_SPEED_BAND_RPM: f64 = 15.0;

#[test]
fn every_controller_switch_at_steady_state_is_bumpless() {
    // 1000 rpm, 2 N m from 0.2 s, FTC+FTDO; from 0.5 s a switch every
    // 0.1 s along ControllerKind::SWITCH_TOUR. The loop runs at real time and until this
    // thread stops it: unpaced, with an end of its own, it could finish
    // before a thread the host keeps waiting has sent the last switch.
    // The telemetry holds 3.3 s, twice what the tour needs.
    let spacing = 2000u64;
    let first = 10_000u64;
    let end = first + spacing * ControllerKind::SWITCH_TOUR.len() as u64;
    let rt = RtConfig {
        pace: Some(1.0),
        telemetry_capacity: 65_536,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    let c = rig.rt.commander();
    c.set_speed(1000.0).unwrap();
    c.enable().unwrap();
    c.load_step_at(2.0, 0.0, Some(4000)).unwrap();
    let telemetry = rig.rt.telemetry();
    let handle = rig.rt.start().unwrap();
    let motor = pmsm_core::MotorParams::PAPER_TABLE1;
    let mut switched = Vec::new();
    let mut from = ControllerKind::FtcFtdo;
    for (i, kind) in ControllerKind::SWITCH_TOUR.into_iter().enumerate() {
        wait_for_period(&handle, first + spacing * i as u64);
        let next = SpeedGains::default()
            .build(
                kind,
                &motor,
                pmsm_core::SAMPLE_PERIOD_S,
                TorqueLimit::PROJECT,
            )
            .unwrap();
        let id = 30 + i as u64;
        handle
            .commander()
            .send(id, Request::SwitchController(next))
            .unwrap();
        let ack = ack_of(&handle, id);
        assert_eq!(ack.outcome, Outcome::Applied);
        switched.push((from, kind, ack.period as usize));
        from = kind;
    }
    let last_switch = switched.last().expect("a switch").2 as u64;
    wait_for_period(&handle, end.max(last_switch + 1600));
    assert_eq!(handle.status().controller, ControllerKind::FtcFtdo);
    handle.commander().stop().unwrap();
    let stats = handle.join().unwrap();
    let _ = rig.emu.finish();
    let t: Vec<_> = telemetry.try_iter().collect();
    assert!(
        t.len() > last_switch as usize + 1500,
        "{} samples kept, the last switch at period {last_switch}: this thread fell \
         {} periods behind the tour",
        t.len(),
        last_switch - (end - spacing)
    );
    for (from, kind, k) in switched {
        let before = t[k - 1].torque_ref_nm().unwrap();
        let after = t[k].torque_ref_nm().unwrap();
        // Printed for comparison: the largest step the outgoing
        // controller itself made in the 200 samples before.
        let own_step = t[k - 200..k]
            .windows(2)
            .map(|w| (w[1].torque_ref_nm().unwrap() - w[0].torque_ref_nm().unwrap()).abs())
            .fold(0.0, f64::max);
        let worst = t[k..k + 1500]
            .iter()
            .map(|x| (speed_rpm(x) - 1000.0).abs())
            .fold(0.0, f64::max);
        let worst_before = t[k - 1500..k]
            .iter()
            .map(|x| (speed_rpm(x) - 1000.0).abs())
            .fold(0.0, f64::max);
        let at = speed_rpm(&t[k]) - 1000.0;
        println!(
            "switch {from} -> {kind} at period {k}: Te* {before:.3} -> {after:.3} N m (largest \
             step of the 200 samples before: {own_step:.3}), speed error at the switch \
             {at:.1} rpm, worst deviation over 75 ms {worst:.1} rpm (75 ms before: \
             {worst_before:.1} rpm)"
        );
        assert!(
            (after - before).abs() < SWITCH_TORQUE_STEP_NM,
            "{from} -> {kind}: Te* jumped {before} -> {after}"
        );
        assert!(
            worst < SWITCH_SPEED_BAND_RPM,
            "{from} -> {kind}: {worst} rpm off"
        );
    }
    assert_eq!(stats.lost_feedback, 0);
}

#[test]
fn paced_lockstep_keeps_its_pace_and_reports_how_far_behind_it_fell() {
    // At real time, 2000 periods cannot end before 0.1 s.
    let rt = RtConfig {
        max_periods: Some(2000),
        pace: Some(1.0),
        telemetry_capacity: 32_768,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    rig.rt.commander().enable().unwrap();
    let stats = rig.rt.start().unwrap().join().unwrap();
    let _ = rig.emu.finish();
    assert!(stats.wall_time_s >= 0.0999, "{} s", stats.wall_time_s);
    assert_eq!(stats.wake_latency.count(), 2000 + 1);
    assert_eq!(stats.missed_periods, 0);

    // A pace the host cannot keep: every period starts late, none is
    // skipped, the drive still advances one period per Command.
    let rt = RtConfig {
        max_periods: Some(2000),
        pace: Some(1e6),
        telemetry_capacity: 32_768,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    rig.rt.commander().enable().unwrap();
    let handle = rig.rt.start().unwrap();
    let reader = handle.status_reader().clone();
    let stats = handle.join().unwrap();
    let report = rig.emu.finish().unwrap();
    assert!(stats.max_lag_ns > 0);
    assert_eq!(stats.missed_periods, 0);
    assert_eq!(stats.lost_feedback, 0);
    assert_eq!(report.stats.commands, 2000);
    let status = reader.status();
    assert_eq!(status.periods, 2000);
    assert_eq!(status.max_lag_ns, stats.max_lag_ns);
    assert!(status.lag_ns > 0);
    assert!(status.wake_latency.count > 0);
}

#[test]
fn the_status_snapshot_and_the_heartbeat_follow_the_loop() {
    let rt = RtConfig {
        max_periods: Some(4000),
        status_every_periods: 100,
        telemetry_capacity: 32_768,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    let reader = rig.rt.status_reader();
    let before = reader.status();
    assert_eq!((before.periods, before.state), (0, LoopState::Disabled));
    assert_eq!(before.controller, ControllerKind::FtcFtdo);
    let c = rig.rt.commander();
    c.set_speed(800.0).unwrap();
    c.send(5, Request::Enable).unwrap();
    let handle = rig.rt.start().unwrap();
    wait_for_period(&handle, 2000);
    let mid = reader.status();
    assert!(mid.periods >= 1900 && mid.periods <= reader.periods_done());
    assert_eq!(mid.state, LoopState::Running);
    assert_eq!(mid.last_applied_id, 5);
    assert_eq!(mid.speed_setpoint_rpm, 800.0);
    assert!(mid.bus.frames_sent >= mid.periods);
    let stats = handle.join().unwrap();
    let _ = rig.emu.finish();
    let end = reader.status();
    assert_eq!(end.periods, stats.periods);
    assert_eq!(end.lost_feedback, stats.lost_feedback);
    assert!(
        (end.speed_rpm - 800.0).abs() < 20.0,
        "{} rpm",
        end.speed_rpm
    );
    assert_eq!(reader.periods_done(), 4000);
}
