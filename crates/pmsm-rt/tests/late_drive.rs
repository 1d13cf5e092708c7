//! A drive that starts after the controller, or starts again under it
//! (CANopen: a node's boot-up tells the master it lost its state). The
//! drive announces its start with a boot-up heartbeat of counter 0 (a
//! free-running pmsm-emu does so by itself; these lockstep drives are told
//! to, so the runs do not depend on the host's load); the loop answers with
//! its own boot-up, which opens the drive's run. Started late, the drive
//! joins a disabled loop; restarted under an enabled loop, it is a fault
//! (`drive-restarted`), and only a clear and an enable run the motor again.

mod common;

use pmsm_bus::{CanBus, InProcessBus};
use pmsm_emu::{EmuHandle, EmuLimits, Emulator};
use pmsm_rt::{controller_filters, FaultCode, LoopState, LoopStatus, RtConfig, RtHandle, RtLoop};
use std::time::{Duration, Instant};

fn rt_config() -> RtConfig {
    RtConfig {
        // A period without a drive waits this long for its Feedback.
        feedback_timeout: Duration::from_millis(2),
        startup_timeout: Duration::from_secs(5),
        shutdown_timeout: Duration::from_secs(2),
        ..RtConfig::lockstep()
    }
}

/// A drive that just started: its boot-up announcement, then it serves.
fn start_drive(bus: &InProcessBus) -> EmuHandle {
    let mut emulator = Emulator::new(common::lockstep_emu()).expect("emulator");
    let mut endpoint = bus.endpoint(&emulator.rx_filters());
    emulator.announce(&mut |f| endpoint.send(f).is_ok());
    emulator
        .spawn(endpoint, EmuLimits::default())
        .expect("emulator thread")
}

/// Waits (wall clock, at most 60 s) until `done` holds.
fn wait_for(handle: &RtHandle, what: &str, done: impl Fn(&LoopStatus) -> bool) {
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        let s = handle.status();
        if done(&s) {
            return;
        }
        assert!(
            Instant::now() < until,
            "timed out waiting for {what}: {s:?}"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Periods stepped on, or held on, a Feedback of the drive.
fn answered(s: &LoopStatus) -> u64 {
    s.controller_steps + s.held_with_gates_off
}

/// Enabled at 300 rpm, the loop runs the motor there.
fn runs_the_motor(handle: &RtHandle) {
    let c = handle.commander();
    c.set_speed(300.0).unwrap();
    c.enable().unwrap();
    wait_for(handle, "300 rpm", |s| {
        s.state == LoopState::Running && (s.speed_rpm - 300.0).abs() < 30.0
    });
}

#[test]
fn a_drive_started_after_the_loop_joins_it() {
    let bus = common::bus();
    let rt = rt_config();
    let endpoint = bus.endpoint(&controller_filters(rt.node));
    let lp = RtLoop::new(rt, endpoint, common::drive_controller()).expect("loop");
    let handle = lp.start().expect("the loop starts");
    std::thread::sleep(Duration::from_millis(50));
    let emu = start_drive(&bus);
    wait_for(&handle, "the drive's Feedbacks", |s| answered(s) > 2000);
    let s = handle.status();
    assert_eq!(s.state, LoopState::Disabled, "{s:?}");
    assert_eq!(s.latched_faults, pmsm_rt::FaultSet::EMPTY, "{s:?}");
    runs_the_motor(&handle);
    handle.commander().stop().unwrap();
    let stats = handle.join().unwrap();
    let report = emu.finish().unwrap();
    assert!(stats.drive_acknowledged_stop);
    assert_eq!(stats.fault_trips, 0, "{stats:?}");
    assert!(report.stats.runs_started >= 1, "{report:?}");
}

#[test]
fn a_drive_restarted_under_an_enabled_loop_is_a_fault_until_cleared() {
    let bus = common::bus();
    let first = start_drive(&bus);
    let rt = rt_config();
    let endpoint = bus.endpoint(&controller_filters(rt.node));
    let lp = RtLoop::new(rt, endpoint, common::drive_controller()).expect("loop");
    let handle = lp.start().expect("the loop starts");
    runs_the_motor(&handle);
    assert_eq!(handle.status().frames.drive_restarts, 0);

    // The drive goes away and comes back: a new process, a fresh state.
    first.stop();
    let _ = first.join();
    let second = start_drive(&bus);
    wait_for(&handle, "drive-restarted latched", |s| {
        s.latched_faults.contains(FaultCode::DriveRestarted)
    });
    let s = handle.status();
    assert_eq!(s.frames.drive_restarts, 1, "{s:?}");
    // Not a lost-feedback fault, which auto_reenable would leave.
    assert!(
        matches!(s.state, LoopState::Fault(c) if c != FaultCode::LostFeedback),
        "{s:?}"
    );
    // The drive joined (the loop's boot-up opened its run): its Feedbacks
    // flow with the gates off, and nothing runs without a clear.
    let before = answered(&s);
    wait_for(&handle, "Feedbacks of the new drive", |s| {
        answered(s) > before + 2000
    });
    let s = handle.status();
    assert!(matches!(s.state, LoopState::Fault(_)), "{s:?}");
    assert_eq!(s.controller_steps, handle.status().controller_steps);
    let c = handle.commander();
    c.enable().unwrap();
    std::thread::sleep(Duration::from_millis(50));
    assert!(matches!(handle.status().state, LoopState::Fault(_)));
    c.clear_faults().unwrap();
    wait_for(&handle, "the clear", |s| s.state == LoopState::Disabled);
    runs_the_motor(&handle);
    c.stop().unwrap();
    let stats = handle.join().unwrap();
    let report = second.finish().unwrap();
    assert_eq!(stats.drive_restarts, 1, "{stats:?}");
    assert!(report.stats.runs_started >= 1, "{report:?}");
}
