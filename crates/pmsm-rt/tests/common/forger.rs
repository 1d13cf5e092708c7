//! A lockstep run at 500 rpm with a forger on the bus: a hook changes the
//! drive's own frames as it sends them, and a thread of the test's sends
//! what it makes of the Feedbacks and DriveStatus it hears.

use pmsm_bus::{CanBus, FaultAction, FaultyBus, IdFilter, RawFrame};
use pmsm_emu::{EmuLimits, Emulator};
use pmsm_protocol::{can_id, Frame, Function};
use pmsm_rt::{controller_filters, LoopState, LoopStats, LoopStatus, RtConfig, RtLoop};
use std::time::{Duration, Instant};

/// What a forged run ended with.
pub struct ForgedRun {
    pub stats: LoopStats,
    /// The status snapshot before the loop ended.
    pub status: LoopStatus,
    /// The state of the last period (a fault latches until cleared).
    pub state: LoopState,
}

/// `periods` lockstep periods, enabled at 500 rpm, `hook` on the drive's
/// sends, `forger` on its own endpoint; the loop's endpoint also takes
/// `extra_filters` (ids a real bus filter would pass).
pub fn run_with_forger(
    periods: u64,
    extra_filters: &[IdFilter],
    hook: impl FnMut(&mut RawFrame) -> FaultAction + Send + 'static,
    forger: impl FnOnce(pmsm_bus::InProcessEndpoint) + Send + 'static,
) -> ForgedRun {
    let rt = RtConfig {
        feedback_timeout: Duration::from_millis(200),
        max_periods: Some(periods),
        shutdown_timeout: Duration::from_millis(50),
        ..RtConfig::lockstep()
    };
    let bus = super::bus();
    let emulator = Emulator::new(super::lockstep_emu()).expect("emulator");
    let emu_endpoint = FaultyBus::new(bus.endpoint(&emulator.rx_filters()), hook);
    let emu = emulator
        .spawn(emu_endpoint, EmuLimits::default())
        .expect("emulator thread");
    let forger_endpoint = bus.endpoint(&[
        IdFilter::exact(can_id(Function::Feedback, rt.node)),
        IdFilter::exact(can_id(Function::DriveStatus, rt.node)),
    ]);
    let forger = std::thread::spawn(move || forger(forger_endpoint));
    std::thread::sleep(Duration::from_millis(50));
    let mut filters = controller_filters(rt.node).to_vec();
    filters.extend_from_slice(extra_filters);
    let endpoint = bus.endpoint(&filters);
    let rt = RtLoop::new(rt, endpoint, super::drive_controller()).expect("loop");
    let c = rt.commander();
    c.set_speed(500.0).unwrap();
    c.enable().unwrap();
    let handle = rt.start().unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while handle.periods_done() < periods && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(1));
    }
    let status = handle.status();
    let state = handle.state();
    let stats = handle.join().unwrap();
    bus.close();
    let _ = emu.finish();
    let _ = forger.join();
    ForgedRun {
        stats,
        status,
        state,
    }
}

/// The next frame of `function` the forger hears (within 10 s).
pub fn hear(ep: &mut pmsm_bus::InProcessEndpoint, function: Function) -> Option<(RawFrame, Frame)> {
    let deadline = Instant::now() + Duration::from_secs(10);
    while let Ok(Some(raw)) = ep.recv_deadline(deadline) {
        if let Ok((_, frame)) = Frame::decode(&raw) {
            if frame.function() == function {
                return Some((raw, frame));
            }
        }
    }
    None
}
