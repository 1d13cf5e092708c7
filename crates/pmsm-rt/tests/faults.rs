//! The fault table (docs/faults.md) end to end on the in-process bus, in
//! lockstep: for each injected fault the expected code, the safe reaction
//! within the stated number of periods, a clear refused while the cause
//! lasts, and control again after the clear; the bus faults with the loop
//! alive throughout; the speed loop under 1 % and 10 % random frame loss.

mod common;

use pmsm_bus::{FaultConfig, FaultyReceive, InProcessBus, InProcessEndpoint, SeededFaults};
use pmsm_core::VoltageVector;
use pmsm_emu::{DcBusInjection, EmuConfig, EmuLimits, FaultInjection, InlineBus};
use pmsm_rt::{
    controller_filters, Ack, FaultCode, LoopState, Outcome, Refusal, RtConfig, RtHandle, RtLoop,
    StopReason, Telemetry,
};
use std::time::{Duration, Instant};

fn wait_until(handle: &RtHandle, what: &str, done: impl Fn(&RtHandle) -> bool) {
    let give_up = Instant::now() + Duration::from_secs(60);
    while !done(handle) {
        assert!(Instant::now() < give_up, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn ack(handle: &RtHandle, id: u64) -> Ack {
    loop {
        let a = handle
            .acks()
            .recv_timeout(Duration::from_secs(60))
            .expect("an ack");
        if a.id == id {
            return a;
        }
    }
}

fn speed_rpm(t: &Telemetry) -> Option<f64> {
    t.speed_rpm()
}

/// The first period in `t` from `from` on whose state is a fault, and
/// the first after it whose Command is sent disabled (V0).
fn fault_and_safe(t: &[Telemetry], from: u64) -> (u64, u64) {
    let fault = t
        .iter()
        .find(|x| x.period >= from && x.state.fault().is_some())
        .expect("a fault")
        .period;
    let safe = t
        .iter()
        .find(|x| x.period > fault && x.vector_sent == VoltageVector::V0)
        .expect("a disabled Command")
        .period;
    (fault, safe)
}

/// A lockstep run against an emulator with `inject`: enabled at 500 rpm,
/// the fault, a clear while it lasts (when `refused_while` is given), the
/// clear and the enable after it, and the run to `periods`.
fn drive_fault_run(
    inject: FaultInjection,
    clear_after: u64,
    refused_while: Option<u64>,
) -> (Vec<Telemetry>, Vec<Outcome>) {
    let rt = RtConfig {
        telemetry_capacity: 200_000,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(
        rt,
        EmuConfig {
            inject,
            ..common::lockstep_emu()
        },
        EmuLimits::default(),
    );
    let telemetry = rig.rt.telemetry();
    let c = rig.rt.commander();
    c.set_speed(500.0).unwrap();
    c.enable().unwrap();
    let handle = rig.rt.start().unwrap();
    wait_until(&handle, "the fault", |h| h.state().fault().is_some());
    let mut outcomes = Vec::new();
    if let Some(at) = refused_while {
        wait_until(&handle, "the clear's period", |h| h.periods_done() >= at);
        handle
            .commander()
            .send(1, pmsm_rt::Request::ClearFaults)
            .unwrap();
        outcomes.push(ack(&handle, 1).outcome);
    }
    wait_until(&handle, "the cause to go", |h| {
        h.periods_done() >= clear_after
    });
    handle
        .commander()
        .send(2, pmsm_rt::Request::ClearFaults)
        .unwrap();
    outcomes.push(ack(&handle, 2).outcome);
    handle
        .commander()
        .send(3, pmsm_rt::Request::Enable)
        .unwrap();
    outcomes.push(ack(&handle, 3).outcome);
    let end = handle.periods_done() + 4000;
    wait_until(&handle, "control again", |h| h.periods_done() >= end);
    handle.commander().stop().unwrap();
    handle.join().unwrap();
    let _ = rig.emu.finish();
    (telemetry.try_iter().collect(), outcomes)
}

#[test]
fn an_over_current_on_the_drive_is_a_fault_within_three_periods_and_clears() {
    let at = 6000;
    let (t, outcomes) = drive_fault_run(
        FaultInjection {
            over_current_at_period: Some(at),
            ..FaultInjection::default()
        },
        at + 1000,
        None,
    );
    // The drive trips in period `at`; its Feedback's fault bit says so in
    // that period (drive-reported-fault), the loop latches it in the period
    // it reads that Feedback and sends enable = 0 from the next one. The
    // DriveStatus that names the cause (drive-hardware) follows within its
    // 400-period interval.
    let (fault, safe) = fault_and_safe(&t, 0);
    assert!(
        (at..=at + 2).contains(&fault),
        "fault at {fault}, injected at {at}"
    );
    assert_eq!(safe, fault + 1);
    assert_eq!(
        t[fault as usize].state,
        LoopState::Fault(FaultCode::DriveReportedFault)
    );
    let first = t[fault as usize].first_fault.expect("the first fault");
    assert_eq!(first.code, FaultCode::DriveReportedFault);
    assert_eq!(first.snapshot.period, fault);
    assert!(
        (400.0..600.0).contains(&first.snapshot.speed_rpm),
        "{first:?}"
    );
    assert_eq!(first.snapshot.speed_ref_rpm, 500.0);
    assert!(first.snapshot.dc_bus_v > 300.0 && first.snapshot.flux_wb > 0.0);
    assert!(t[fault as usize]
        .latched_faults
        .contains(FaultCode::DriveReportedFault));
    assert!(
        t[fault as usize + 400]
            .latched_faults
            .contains(FaultCode::DriveHardware),
        "the DriveStatus names the over-current"
    );
    assert_eq!(outcomes, [Outcome::Applied, Outcome::Applied]);
    // Control again: the last second at 500 rpm, no fault latched.
    let last = t.last().unwrap();
    assert_eq!(last.state, LoopState::Running);
    assert!(last.latched_faults.is_empty() && last.first_fault.is_none());
    let tail: Vec<f64> = t[t.len() - 1000..].iter().filter_map(speed_rpm).collect();
    assert!(
        tail.iter().all(|s| (s - 500.0).abs() < 30.0),
        "{:?}",
        &tail[..5]
    );
}

#[test]
fn a_dc_bus_sag_is_under_voltage_and_a_clear_waits_for_the_bus() {
    let from = 6000;
    let (t, outcomes) = drive_fault_run(
        FaultInjection {
            dc_bus: Some(DcBusInjection {
                from_period: from,
                periods: 4000,
                volts: 150.0,
            }),
            ..FaultInjection::default()
        },
        from + 6000,
        Some(from + 2000),
    );
    let (fault, safe) = fault_and_safe(&t, 0);
    // The bus sags at 0.2 V per period: the drive trips below 180 V, 656
    // periods in; its Feedback says so within two periods.
    assert!(
        (from + 656..=from + 658).contains(&fault),
        "fault at {fault}, sag from {from}"
    );
    assert_eq!(safe, fault + 1);
    // DriveStatus (every 400 periods) brings the voltage: under-voltage.
    let later = &t[(fault + 401) as usize];
    assert!(later.latched_faults.contains(FaultCode::DcBusUnderVoltage));
    assert!(later.active_faults.contains(FaultCode::DcBusUnderVoltage));
    assert_eq!(
        outcomes,
        [
            Outcome::Refused(Refusal::FaultActive(FaultCode::DcBusUnderVoltage)),
            Outcome::Applied,
            Outcome::Applied
        ]
    );
    assert_eq!(t.last().unwrap().state, LoopState::Running);
}

/// A loop in lockstep against the emulator whose own endpoint is `loop_bus`
/// (so a test holds its fault injector).
fn rig_with_loop_bus(
    rt: RtConfig,
) -> (
    InProcessBus,
    pmsm_emu::EmuHandle,
    RtLoop<InProcessEndpoint>,
    pmsm_bus::BusFaultInjector,
) {
    let bus = common::bus();
    let emu = common::spawn_emulator(&bus, rt.node, common::lockstep_emu(), EmuLimits::default());
    let endpoint = bus.endpoint(&controller_filters(rt.node));
    let injector = endpoint.fault_injector();
    let rt = RtLoop::new(rt, endpoint, common::drive_controller()).unwrap();
    (bus, emu, rt, injector)
}

#[test]
fn interface_down_bus_off_and_tx_overrun_are_faults_the_loop_survives_and_clears() {
    let rt = RtConfig {
        // A short feedback wait: nothing answers while the link is down.
        feedback_timeout: Duration::from_millis(2),
        drive_heartbeat_timeout: Duration::from_secs(3600),
        // A fresh snapshot every period: each case reads its own.
        status_every_periods: 1,
        ..RtConfig::lockstep()
    };
    let (_bus, emu, rt, injector) = rig_with_loop_bus(rt);
    let c = rt.commander();
    c.set_speed(300.0).unwrap();
    c.enable().unwrap();
    let handle = rt.start().unwrap();
    type Set = fn(&pmsm_bus::BusFaultInjector, bool);
    let cases: [(FaultCode, Set); 3] = [
        (FaultCode::InterfaceDown, |i, on| i.set_interface_down(on)),
        (FaultCode::CanBusOff, |i, on| i.set_bus_off(on)),
        (FaultCode::TxOverrun, |i, on| i.set_tx_overrun(on)),
    ];
    let mut id = 10;
    for (code, set) in cases {
        wait_until(&handle, "running", |h| {
            let s = h.status();
            s.state == LoopState::Running && s.latched_faults.is_empty()
        });
        let before = handle.periods_done();
        set(&injector, true);
        wait_until(&handle, code.name(), |h| {
            h.status().latched_faults.contains(code)
        });
        let status = handle.status();
        assert!(
            status.state.fault().is_some(),
            "{code:?}: {:?}",
            status.state
        );
        // The safe state (the first fault, of whatever code) within
        // max_bus_error_periods (20) of the injection, a few periods for
        // the injector's hand-over.
        let first = status.first_fault.expect("a first fault");
        assert!(
            first.snapshot.period.saturating_sub(before) <= 25,
            "{code:?}: first {:?} at {}, injected after {before}",
            first.code,
            first.snapshot.period
        );
        // Still there: the clear is refused with it.
        id += 1;
        handle
            .commander()
            .send(id, pmsm_rt::Request::ClearFaults)
            .unwrap();
        let refused = ack(&handle, id).outcome;
        assert!(
            matches!(refused, Outcome::Refused(Refusal::FaultActive(_))),
            "{code:?}: {refused:?} {:?}",
            handle.status()
        );
        assert!(handle.status().active_faults.contains(code));
        // The bus back: the clear lands in Disabled, enable runs again.
        set(&injector, false);
        wait_until(&handle, "the bus back", |h| {
            h.status().active_faults.is_empty()
        });
        id += 1;
        handle
            .commander()
            .send(id, pmsm_rt::Request::ClearFaults)
            .unwrap();
        assert_eq!(ack(&handle, id).outcome, Outcome::Applied);
        assert_eq!(handle.state(), LoopState::Disabled);
        id += 1;
        handle
            .commander()
            .send(id, pmsm_rt::Request::Enable)
            .unwrap();
        assert_eq!(ack(&handle, id).outcome, Outcome::Applied);
    }
    assert!(!handle.is_finished(), "the loop never ends on a bus fault");
    handle.commander().stop().unwrap();
    let stats = handle.join().unwrap();
    assert_eq!(stats.stop_reason, StopReason::StopCommand);
    let _ = emu.finish();
}

#[test]
fn a_closed_bus_is_a_fault_the_loop_stays_up_in_until_stopped() {
    let rt = RtConfig {
        end_on_bus_closed: false,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(rt, common::lockstep_emu(), EmuLimits::default());
    rig.rt.commander().enable().unwrap();
    let handle = rig.rt.start().unwrap();
    wait_until(&handle, "100 periods", |h| h.periods_done() >= 100);
    rig.bus.close();
    wait_until(&handle, "the fault", |h| {
        h.state() == LoopState::Fault(FaultCode::BusClosed)
    });
    let at = handle.periods_done();
    wait_until(&handle, "periods after the close", |h| {
        h.periods_done() >= at + 20
    });
    assert!(!handle.is_finished());
    handle.commander().stop().unwrap();
    let stats = handle.join().unwrap();
    assert_eq!(stats.stop_reason, StopReason::StopCommand);
}

/// A lockstep run at 1000 rpm, each frame the drive sends (Feedback,
/// DriveStatus, LoadFeedback, Heartbeat) lost with `loss`: the largest
/// |true speed - 1000 rpm| from 0.1 s on (the emulator's true-state
/// trace), and the Feedbacks lost. Commands are not dropped: a lockstep
/// drive advances only on a Command, so a lost one would stop the plant's
/// clock, which no real drive does. The drive is served inline, on the
/// loop's thread: a Feedback is there before the loop waits for it or it
/// is lost, so what is lost is what the seed chose, however busy the host
/// (a drive on a thread of its own, starved for the wait, adds late ones).
fn speed_band_under_loss(loss: f64, seed: u64) -> (f64, u64) {
    let rt = RtConfig {
        // Lost frames cost the wait, and nothing comes late inline.
        feedback_timeout: Duration::from_micros(100),
        max_periods: Some(10_000),
        ..RtConfig::lockstep()
    };
    let emulator = pmsm_emu::Emulator::new(EmuConfig {
        node: rt.node,
        trace_capacity: 20_000,
        ..common::lockstep_emu()
    })
    .unwrap();
    let (inline, drive) = InlineBus::new(emulator, &controller_filters(rt.node)).unwrap();
    let faults = SeededFaults::new(FaultConfig {
        drop_probability: loss,
        seed,
        ..FaultConfig::default()
    })
    .unwrap();
    let loop_bus = FaultyReceive::new(inline, faults).unwrap();
    let rt = RtLoop::new(rt, loop_bus, common::drive_controller()).unwrap();
    let telemetry = rt.telemetry();
    let c = rt.commander();
    c.set_speed(1000.0).unwrap();
    c.enable().unwrap();
    let stats = rt.start().unwrap().join().unwrap();
    let report = drive
        .take_report()
        .expect("the bus is dropped with the loop")
        .unwrap();
    let t: Vec<Telemetry> = telemetry.try_iter().collect();
    assert!(
        t.iter().all(|x| x.state == LoopState::Running),
        "{loss}: no fault under random loss"
    );
    let run = report.runs.last().expect("a run");
    assert!(run.points.len() >= 9_000);
    let band = run
        .points
        .iter()
        .filter(|p| p.time_s >= 0.1)
        .map(|p| (p.speed_rpm - 1000.0).abs())
        .fold(0.0, f64::max);
    (band, stats.lost_feedback)
}

#[test]
fn the_speed_loop_keeps_control_under_one_and_ten_percent_frame_loss() {
    let (clean, _) = speed_band_under_loss(0.0, 1);
    let (one, lost_one) = speed_band_under_loss(0.01, 2);
    let (ten, lost_ten) = speed_band_under_loss(0.10, 3);
    eprintln!(
        "true speed band from 0.1 s at 1000 rpm: loss 0: {clean:.2} rpm, 1 %: {one:.2} rpm \
         ({lost_one} Feedbacks lost), 10 %: {ten:.2} rpm ({lost_ten} lost)"
    );
    // About p of 10 000 Feedbacks: the seed's choice, nothing late.
    assert!((60..=140).contains(&lost_one), "{lost_one}");
    assert!((850..=1150).contains(&lost_ten), "{lost_ten}");
    // The stated bands (docs/faults.md).
    assert!(clean < 15.0, "{clean}");
    assert!(one < clean + 5.0, "{one} vs {clean}");
    assert!(ten < clean + 10.0, "{ten} vs {clean}");
}
