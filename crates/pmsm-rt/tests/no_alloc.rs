//! The loop body allocates nothing: a counting global allocator watches the
//! whole process (loop thread, emulator thread, bus, the test's own
//! commands and status reads) over thousands of periods after the warm-up,
//! and sees no allocation at all, with one and with two samples of
//! actuation delay, free-running, in lockstep and in paced lockstep, with
//! the emulator on its own thread and (lockstep) served inline on the
//! loop's thread. In the window: a load step, a ramped set-point and a controller switch with
//! ids (acks), status snapshots published and read, the flight recorder
//! written every period and copied out by a reader meanwhile. An allocation
//! in the window is reported with its thread and backtrace.

mod common;

use pmsm_bus::CanBus;
use pmsm_control::{ActuationDelay, ControllerKind, SpeedGains, TorqueLimit};
use pmsm_emu::{EmuConfig, EmuLimits, EmuMode, Emulator, InlineBus};
use pmsm_rt::{controller_filters, Request, RtConfig, RtLoop, RtMode};
use std::alloc::{GlobalAlloc, Layout, System};
use std::backtrace::Backtrace;
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Duration;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
/// Inside the window: each allocation is also reported.
static ARMED: AtomicBool = AtomicBool::new(false);
/// What allocated in the window: thread, size, backtrace.
static SEEN: Mutex<Vec<String>> = Mutex::new(Vec::new());

thread_local! {
    /// This thread is describing an allocation: what that allocates is
    /// the report's own, not counted.
    static REPORTING: Cell<bool> = const { Cell::new(false) };
}

/// Counts one allocation (unless it is a report's own) and, in the window,
/// says which thread made it and where.
fn count(size: usize) {
    if REPORTING.with(|r| r.get()) {
        return;
    }
    ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    if ARMED.load(Ordering::SeqCst) {
        REPORTING.with(|r| r.set(true));
        let t = std::thread::current();
        let report = format!(
            "thread {:?} ({:?}), {size} bytes, at\n{}",
            t.name().unwrap_or("unnamed"),
            t.id(),
            Backtrace::force_capture()
        );
        if let Ok(mut seen) = SEEN.lock() {
            seen.push(report);
        }
        REPORTING.with(|r| r.set(false));
    }
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// The reports of the window, one string.
fn reports() -> String {
    SEEN.lock()
        .map(|mut seen| seen.drain(..).collect::<Vec<_>>().join("\n"))
        .unwrap_or_default()
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The loop's settings for a window: no period limit, the test stops the
/// loop once it has made its checks (a limit would race a test thread that
/// a loaded host held off the CPU).
fn window_config(rt: RtConfig) -> RtConfig {
    RtConfig {
        max_periods: None,
        // Nobody reads the telemetry: the channel fills and the loop
        // drops (and counts) samples, which must not allocate either.
        telemetry_capacity: 16,
        // Nor the acks: a full ack channel drops (and counts) them.
        ack_capacity: 1,
        max_acceleration_rpm_s: Some(50_000.0),
        ..rt
    }
}

/// Allocations seen between period `from` and period `to` of a loop run
/// with `rt` against an emulator on its own thread in `mode`, with the
/// report of each.
fn allocations_between(
    rt: RtConfig,
    mode: EmuMode,
    delay: ActuationDelay,
    from: u64,
    to: u64,
) -> (u64, String, pmsm_rt::LoopStats) {
    let rig = common::rig_with(
        window_config(rt),
        EmuConfig {
            mode,
            ..EmuConfig::default()
        },
        EmuLimits {
            max_runs: Some(1),
            ..EmuLimits::default()
        },
        delay,
    );
    let (allocations, report, stats) = run_window(rig.rt, from, to);
    rig.bus.close();
    let emu = match rig.emu.finish() {
        Ok(report) => format!("{:?}", report.stats),
        Err(e) => format!("failed: {e}"),
    };
    // Say why a run ended early (a failed emulator closes its endpoint).
    assert_eq!(
        stats.stop_reason,
        pmsm_rt::StopReason::StopCommand,
        "{mode:?} {delay:?}: the loop ended early; emulator: {emu}"
    );
    (allocations, report, stats)
}

/// The same with a lockstep emulator served inline on the loop's thread.
fn inline_allocations_between(
    rt: RtConfig,
    delay: ActuationDelay,
    from: u64,
    to: u64,
) -> (u64, String, pmsm_rt::LoopStats) {
    let rt = window_config(rt);
    let emulator = Emulator::new(EmuConfig {
        node: rt.node,
        ..common::lockstep_emu()
    })
    .unwrap();
    let (bus, drive) = InlineBus::new(emulator, &controller_filters(rt.node)).unwrap();
    let rt_loop = RtLoop::new(rt, bus, common::drive_controller_with(delay)).unwrap();
    let (allocations, report, stats) = run_window(rt_loop, from, to);
    let emu = match drive.take_report() {
        Some(Ok(report)) => format!("{:?}", report.stats),
        Some(Err(e)) => format!("failed: {e}"),
        None => "no report".to_string(),
    };
    assert_eq!(
        stats.stop_reason,
        pmsm_rt::StopReason::StopCommand,
        "inline {delay:?}: the loop ended early; emulator: {emu}"
    );
    (allocations, report, stats)
}

/// Starts the loop and counts the allocations between period `from` and
/// period `to`, with the window's commands, status reads and flight
/// recorder copies; returns them with the report of each.
fn run_window<B: CanBus + 'static>(
    rt_loop: RtLoop<B>,
    from: u64,
    to: u64,
) -> (u64, String, pmsm_rt::LoopStats) {
    let commander = rt_loop.commander();
    commander.set_speed(1000.0).unwrap();
    commander.enable().unwrap();
    // A load step in the middle of the window: that path runs too.
    commander
        .load_step_at(2.0, 0.0, Some((from + to) / 2))
        .unwrap();
    let handle = rt_loop.start().unwrap();
    // Built before the window (it holds no heap either).
    let next = SpeedGains::default()
        .build(
            ControllerKind::FtcFtdoPlus,
            &pmsm_core::MotorParams::PAPER_TABLE1,
            pmsm_core::SAMPLE_PERIOD_S,
            TorqueLimit::PROJECT,
        )
        .unwrap();
    let reader = handle.status_reader().clone();
    let flight = handle.flight_recorder().clone();
    // The reader's buffer, allocated before the window.
    let mut window = Vec::with_capacity(2_000);
    let mut flight_copied = 0;
    common::wait_for_period(&handle, from);
    ARMED.store(true, Ordering::SeqCst);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let c = handle.commander();
    c.send(
        1,
        Request::SetSpeed {
            speed_rpm: 1200.0,
            ramp_rpm_s: Some(20_000.0),
        },
    )
    .unwrap();
    c.send(
        2,
        Request::SetSpeed {
            speed_rpm: 1000.0,
            ramp_rpm_s: None,
        },
    )
    .unwrap();
    common::wait_for_period(&handle, from + (to - from) / 2);
    c.send(3, Request::SwitchController(next)).unwrap();
    // A fault latched in the window (the fault cycle's limits) is cleared
    // and the drive enabled again; in a run without one both change nothing.
    common::wait_for_period(&handle, from + 3 * (to - from) / 4);
    c.send(4, Request::ClearFaults).unwrap();
    c.send(5, Request::Enable).unwrap();
    // A host that held this thread off may have let the loop pass `to`
    // before these went out: the checks below wait from here.
    let last_sent = handle.periods_done();
    let mut seen = 0;
    // At least once, while still counting: a host that held this thread
    // off may bring it here only after the loop passed `to`.
    loop {
        seen = seen.max(reader.status().periods);
        let end = flight.written();
        let copy = flight
            .copy(end.saturating_sub(2_000), end, &mut window)
            .unwrap();
        flight_copied += copy.copied;
        if handle.periods_done() >= to {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    // An allocation counted just before `after` checks ARMED just after its
    // count: stay armed a little longer, so that it is reported too.
    std::thread::sleep(Duration::from_millis(1));
    ARMED.store(false, Ordering::SeqCst);
    let report = reports();
    assert!(seen > from, "status snapshots were read in the window");
    assert!(
        flight_copied > 0,
        "the flight recorder was read in the window"
    );
    assert!(
        window.windows(2).all(|p| p[0].index + 1 == p[1].index),
        "a copy holds consecutive samples"
    );
    // Drained in the next period, then in a snapshot at most
    // `status_every_periods` (200) later; and time for a fault cycle's
    // second trip after its enable.
    common::wait_for_period(&handle, to.max(last_sent) + 2_000);
    assert_eq!(reader.status().controller, ControllerKind::FtcFtdoPlus);
    c.send(0, Request::Stop).unwrap();
    let stats = handle.join().unwrap();
    // The status snapshot published at the end carries the same counts.
    let last = reader.status();
    assert_eq!(
        (
            last.controller_steps,
            last.no_feedback_due,
            last.held_with_gates_off
        ),
        (
            stats.controller_steps,
            stats.no_feedback_due,
            stats.held_with_gates_off
        )
    );
    (after - before, report, stats)
}

/// No test harness (`harness = false` in Cargo.toml): the counter is
/// process-wide, and libtest's own thread allocates while a test runs (a
/// test past 60 s goes on its list of slow tests, which a loaded host
/// reached). Panics (exit code 101) on an allocation; on success prints
/// libtest's summary line, which scripts/test.sh counts.
fn main() {
    loop_and_emulator_allocate_nothing_per_period();
    println!("test loop_and_emulator_allocate_nothing_per_period ... ok");
    println!("test result: ok. 1 passed; 0 failed; 0 ignored; 0 measured; 0 filtered out");
}

fn loop_and_emulator_allocate_nothing_per_period() {
    for delay in [ActuationDelay::OneSample, ActuationDelay::TwoSample] {
        lockstep(delay);
        inline_lockstep(delay);
        free_running(delay);
    }
    paced();
    fault_cycle();
}

/// A trip, its snapshot, a clear and an enable in the window: the load
/// step's current (2 N m, about 4 A) passes a 3 A over-current limit.
fn fault_cycle() {
    let rt = RtConfig {
        fault_limits: pmsm_rt::FaultLimits {
            max_current_a: 3.0,
            current_warning_a: 2.0,
            ..pmsm_rt::FaultLimits::default()
        },
        ..RtConfig::lockstep()
    };
    let (allocations, report, stats) = allocations_between(
        rt,
        EmuMode::Lockstep,
        ActuationDelay::OneSample,
        2_000,
        22_000,
    );
    assert_eq!(
        allocations, 0,
        "allocations in a fault, its clear and enable:\n{report}"
    );
    // The load step trips it; the clear and enable in the window run the
    // drive again, and the load, still there, trips it a second time.
    assert_eq!(stats.fault_trips, 2, "a trip, a clear, an enable, a trip");
}

fn inline_lockstep(delay: ActuationDelay) {
    // A longer window: served inline, a period takes a few microseconds,
    // and the window's commands must still find the loop running.
    let (allocations, report, stats) =
        inline_allocations_between(RtConfig::lockstep(), delay, 2_000, 102_000);
    assert_eq!(
        allocations, 0,
        "inline {delay:?}: allocations in 100 000 periods:\n{report}"
    );
    assert_eq!(stats.lost_feedback, 0);
    assert!(stats.telemetry_dropped > 0, "the full-channel path ran");
    assert_eq!(
        stats.periods,
        stats.controller_steps + stats.no_feedback_due
    );
}

fn paced() {
    let rt = RtConfig {
        pace: Some(4.0),
        ..RtConfig::lockstep()
    };
    let (allocations, report, stats) = allocations_between(
        rt,
        EmuMode::Lockstep,
        ActuationDelay::TwoSample,
        2_000,
        8_000,
    );
    assert_eq!(
        allocations, 0,
        "allocations in 6 000 paced periods:\n{report}"
    );
    assert_eq!(stats.missed_periods, 0);
    assert_eq!(stats.wake_latency.count(), stats.periods + 1);
}

fn lockstep(delay: ActuationDelay) {
    let (allocations, report, stats) = allocations_between(
        RtConfig::lockstep(),
        EmuMode::Lockstep,
        delay,
        2_000,
        22_000,
    );
    assert_eq!(
        allocations, 0,
        "{delay:?}: allocations in 20 000 periods:\n{report}"
    );
    assert!(stats.acks_dropped > 0, "the full-ack-channel path ran");
    assert_eq!(stats.lost_feedback, 0);
    assert!(stats.telemetry_dropped > 0, "the full-channel path ran");
    assert!(stats.controller_steps >= 22_000);
    // Period 0 has nothing to step with two samples of delay.
    assert_eq!(stats.no_feedback_due, delay.periods() as u64 - 1);
    assert_eq!(stats.held_with_gates_off, 0);
    assert_eq!(
        stats.periods,
        stats.controller_steps + stats.no_feedback_due
    );
}

fn free_running(delay: ActuationDelay) {
    let rt = RtConfig {
        lock_memory: false,
        // Lost feedbacks on a loaded host must not end the test early.
        max_consecutive_lost: u32::MAX,
        ..RtConfig::default()
    };
    assert_eq!(rt.mode, RtMode::FreeRunning);
    let (allocations, report, stats) =
        allocations_between(rt, EmuMode::FreeRunning, delay, 2_000, 8_000);
    assert_eq!(
        allocations, 0,
        "{delay:?}: allocations in 6 000 free-running periods:\n{report}"
    );
    // Whatever the host's timing, every period is accounted for: one wake
    // per period sent plus the one that took the Stop, and each period
    // sent stepped the controller, counted a lost feedback, had none due
    // (period 0 with two samples of delay) or held with the gates off (its
    // Feedback came while the drive was disabled or in Fault: on a loaded
    // host, overruns trip the drive's watchdog and so the loop's Fault).
    assert_eq!(stats.wake_latency.count(), stats.periods + 1);
    assert!(stats.periods >= 8_000);
    assert_eq!(stats.no_feedback_due, delay.periods() as u64 - 1);
    assert_eq!(
        stats.periods,
        stats.controller_steps
            + stats.lost_feedback
            + stats.no_feedback_due
            + stats.held_with_gates_off,
        "{stats:?}"
    );
    if stats.fault_trips == 0 {
        assert_eq!(stats.held_with_gates_off, 0, "gates on throughout");
    }
    eprintln!(
        "free-running ({delay:?}) on this host: {} stepped, {} lost, {} held with the gates \
         off ({} fault trips); {} missed periods in {} overruns, {} late",
        stats.controller_steps,
        stats.lost_feedback,
        stats.held_with_gates_off,
        stats.fault_trips,
        stats.missed_periods,
        stats.overruns,
        stats.late_feedback
    );
}
