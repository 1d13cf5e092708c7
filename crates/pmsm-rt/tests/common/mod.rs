//! Shared set-up of the loop tests: a loop and an emulator on one
//! in-process bus.
#![allow(dead_code)]

pub mod forger;

use pmsm_bus::{InProcessBus, InProcessConfig, InProcessEndpoint};
use pmsm_control::{ActuationDelay, DriveConfig, DriveController, FtcFtdo, FtcFtdoConfig};
use pmsm_emu::{EmuConfig, EmuHandle, EmuLimits, EmuMode, Emulator};
use pmsm_protocol::NodeId;
use pmsm_rt::{controller_filters, LoopStats, RtConfig, RtLoop, Telemetry};

pub fn drive_controller() -> DriveController {
    drive_controller_with(ActuationDelay::OneSample)
}

/// FTC+FTDO with the drive defaults for `delay`; the loop follows it.
pub fn drive_controller_with(delay: ActuationDelay) -> DriveController {
    let cfg = DriveConfig::for_actuation_delay(delay);
    let speed = FtcFtdo::new(FtcFtdoConfig::default(), &cfg.motor).expect("FTC+FTDO");
    DriveController::new(cfg, speed.into()).expect("drive controller")
}

pub struct Rig {
    pub bus: InProcessBus,
    pub emu: EmuHandle,
    pub rt: RtLoop<InProcessEndpoint>,
}

/// An emulator thread in `mode` and a loop (not started) on one bus.
pub fn rig(rt: RtConfig, emu: EmuConfig, limits: EmuLimits) -> Rig {
    rig_with(rt, emu, limits, ActuationDelay::OneSample)
}

/// The in-process bus of the loop tests (room for 4096 frames a node).
pub fn bus() -> InProcessBus {
    InProcessBus::new(InProcessConfig {
        queue_capacity: 4096,
        ..InProcessConfig::default()
    })
}

/// An emulator thread of `node` in `emu` on `bus`, within `limits`.
pub fn spawn_emulator(
    bus: &InProcessBus,
    node: NodeId,
    emu: EmuConfig,
    limits: EmuLimits,
) -> EmuHandle {
    let emulator = Emulator::new(EmuConfig { node, ..emu }).expect("emulator");
    let endpoint = bus.endpoint(&emulator.rx_filters());
    emulator.spawn(endpoint, limits).expect("emulator thread")
}

/// [`rig`] with a controller for `delay`.
pub fn rig_with(rt: RtConfig, emu: EmuConfig, limits: EmuLimits, delay: ActuationDelay) -> Rig {
    let bus = bus();
    let loop_endpoint = bus.endpoint(&controller_filters(rt.node));
    let emu = spawn_emulator(&bus, rt.node, emu, limits);
    // No wait for the emulator to park once: crossbeam's one-time
    // allocations of a first park (a thread's wait context, a receiver's
    // waiter list) are made by pmsm-bus at set-up (endpoint creation and
    // `prepare_thread_for_realtime`), and the no_alloc test shows it.
    let rt = RtLoop::new(rt, loop_endpoint, drive_controller_with(delay)).expect("loop");
    Rig { bus, emu, rt }
}

pub fn lockstep_emu() -> EmuConfig {
    EmuConfig {
        mode: EmuMode::Lockstep,
        ..EmuConfig::default()
    }
}

/// A lockstep emulator behind a wire that eats the Feedbacks whose count
/// (from 1) is in `dropped`, and a loop (not started) for `delay`.
pub fn rig_dropping_feedbacks(
    rt: RtConfig,
    dropped: std::ops::RangeInclusive<u32>,
    delay: ActuationDelay,
) -> Rig {
    let bus = bus();
    let emulator = Emulator::new(EmuConfig {
        node: rt.node,
        ..lockstep_emu()
    })
    .expect("emulator");
    let mut feedbacks = 0u32;
    let eat = move |f: &mut pmsm_bus::RawFrame| {
        if matches!(
            pmsm_protocol::Frame::decode(f),
            Ok((_, pmsm_protocol::Frame::Feedback(_)))
        ) {
            feedbacks += 1;
            if dropped.contains(&feedbacks) {
                return pmsm_bus::FaultAction::Drop;
            }
        }
        pmsm_bus::FaultAction::Deliver
    };
    let emu_bus = pmsm_bus::FaultyBus::new(bus.endpoint(&emulator.rx_filters()), eat);
    let emu = emulator
        .spawn(emu_bus, EmuLimits::default())
        .expect("emulator thread");
    let endpoint = bus.endpoint(&controller_filters(rt.node));
    let rt = RtLoop::new(rt, endpoint, drive_controller_with(delay)).expect("loop");
    Rig { bus, emu, rt }
}

/// Runs [`rig_dropping_feedbacks`] to its end at 500 rpm, enabled: the
/// loop's counts and every period's telemetry.
pub fn run_dropping_feedbacks(
    rt: RtConfig,
    dropped: std::ops::RangeInclusive<u32>,
    delay: ActuationDelay,
) -> (LoopStats, Vec<Telemetry>) {
    let rig = rig_dropping_feedbacks(rt, dropped, delay);
    let c = rig.rt.commander();
    c.set_speed(500.0).unwrap();
    c.enable().unwrap();
    let telemetry = rig.rt.telemetry();
    let stats = rig.rt.start().unwrap().join().unwrap();
    let _ = rig.emu.finish();
    (stats, telemetry.try_iter().collect())
}

/// Waits until the loop has run `n` periods; fails the test if it is stuck
/// for two minutes.
pub fn wait_for_period(handle: &pmsm_rt::RtHandle, n: u64) {
    let give_up = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while handle.periods_done() < n {
        assert!(
            std::time::Instant::now() < give_up,
            "loop stuck at {}",
            handle.periods_done()
        );
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
}
