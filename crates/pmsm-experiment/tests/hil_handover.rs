//! The end-of-run hand-over against a drive on its own thread that writes
//! a trace file per run (`pmsm-emu --trace-dir`), as a separate process
//! over SocketCAN does: `HilRunner::run_against` reads the run's own file
//! after the drive acknowledged the run's end. A third node on the bus
//! forges "stopped" heartbeats, and a trace sink slows the disk down: the
//! run gives the right result (bit for bit the in-process one) or fails
//! with an error that says what went wrong, never another run's trace.

use pmsm_bus::{CanBus, InProcessBus, InProcessConfig, InProcessEndpoint};
use pmsm_emu::{
    EmuConfig, EmuError, EmuHandle, EmuLimits, EmuReport, EmuRun, Emulator, FileTraceSink,
    TraceSink,
};
use pmsm_experiment::hil::{HilBus, HilConfig, HilRunner};
use pmsm_experiment::{ClosedLoopRunner, ControllerKind, RunError, Scenario, Trace};
use pmsm_protocol::{
    can_id, FaultFlags, Frame, Function, Heartbeat, IdFilter, NodeId, NodeState, RawFrame,
};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

fn node() -> NodeId {
    NodeId::new(1).unwrap()
}

/// 400 periods, the load step at period 200.
fn scenario() -> Scenario {
    Scenario {
        duration_s: 0.02,
        load_step_at_s: 0.01,
        ripple_window_start_s: 0.0,
        ..Scenario::paper()
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pmsm-handover-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The run with the drive served inline: the reference result.
fn reference(kind: ControllerKind) -> Trace {
    HilRunner::new(HilConfig::paper(HilBus::Sim { emu_trace: None }))
        .run(&scenario(), kind, &|_| {})
        .expect("in-process run")
}

/// A sink that sleeps before it writes.
struct SlowSink {
    inner: FileTraceSink,
    delay: Duration,
}

impl TraceSink for SlowSink {
    fn write_run(&mut self, run: &EmuRun) -> Result<(), EmuError> {
        std::thread::sleep(self.delay);
        self.inner.write_run(run)
    }
}

/// A lockstep drive on its own thread writing run files into `dir`,
/// each after `write_delay`.
fn drive(bus: &InProcessBus, dir: &Path, write_delay: Duration) -> EmuHandle {
    let mut emu = Emulator::new(EmuConfig {
        node: node(),
        trace_capacity: 1000,
        trace_dir: Some(dir.to_path_buf()),
        ..EmuConfig::default()
    })
    .unwrap();
    emu.set_trace_sink(Box::new(SlowSink {
        inner: FileTraceSink::new(Some(dir.to_path_buf()), None).unwrap(),
        delay: write_delay,
    }));
    let endpoint = bus.endpoint(&emu.rx_filters());
    emu.spawn(endpoint, EmuLimits::default()).unwrap()
}

fn threaded_bus() -> InProcessBus {
    InProcessBus::new(InProcessConfig {
        queue_capacity: 4096,
        ..InProcessConfig::default()
    })
}

fn loop_endpoint(bus: &InProcessBus) -> InProcessEndpoint {
    bus.endpoint(&pmsm_rt::controller_filters(node()))
}

fn stopped(from: NodeId, run_id: u16) -> RawFrame {
    Frame::Heartbeat(Heartbeat {
        state: NodeState::Stopped,
        counter: 0,
        run_id,
        faults: FaultFlags::NONE,
    })
    .encode(from)
}

/// When the forger strikes, in the `nth` run it sees (1-based).
#[derive(Clone, Copy)]
enum Trigger {
    /// After that run's `k`-th Command.
    Command { nth: u32, k: u64 },
    /// Right after that run's controller "stopped".
    ControllerStopped { nth: u32 },
}

/// A third node: learns each run's id from the controller's boot-up and
/// sends `forge(run_id)` once, at `trigger`.
struct Forger {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<u32>,
}

impl Forger {
    fn start(bus: &InProcessBus, trigger: Trigger, forge: fn(u16) -> Vec<RawFrame>) -> Forger {
        let mut endpoint = bus.endpoint(&[
            IdFilter::exact(can_id(Function::Command, node())),
            IdFilter::exact(can_id(Function::Heartbeat, NodeId::CONTROLLER)),
        ]);
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let (mut runs, mut run_id, mut commands, mut forged) = (0u32, None, 0u64, 0u32);
            while !flag.load(Ordering::Relaxed) {
                let Ok(Some(raw)) =
                    endpoint.recv_deadline(Instant::now() + Duration::from_millis(10))
                else {
                    continue;
                };
                let strike = match Frame::decode(&raw) {
                    Ok((_, Frame::Heartbeat(h))) if h.state == NodeState::BootUp => {
                        if run_id != Some(h.run_id) {
                            runs += 1;
                            commands = 0;
                            run_id = Some(h.run_id);
                        }
                        false
                    }
                    Ok((_, Frame::Heartbeat(h))) if h.state == NodeState::Stopped => {
                        matches!(trigger, Trigger::ControllerStopped { nth } if nth == runs)
                    }
                    Ok((_, Frame::Command(_))) => {
                        commands += 1;
                        matches!(trigger, Trigger::Command { nth, k } if nth == runs && k == commands)
                    }
                    _ => false,
                };
                if let (true, 0, Some(id)) = (strike, forged, run_id) {
                    for frame in forge(id) {
                        endpoint.send(&frame).unwrap();
                        forged += 1;
                    }
                }
            }
            forged
        });
        Forger { stop, thread }
    }

    /// Frames it forged.
    fn finish(self) -> u32 {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

fn end(bus: InProcessBus, drive: EmuHandle) -> EmuReport {
    bus.close();
    drive.finish().unwrap()
}

fn message(result: Result<Trace, RunError>) -> String {
    match result {
        Ok(_) => panic!("expected the run to fail"),
        Err(e) => e.full_message(),
    }
}

#[test]
fn stopped_heartbeats_of_another_run_id_mid_run_leave_the_result_right() {
    let dir = scratch("foreign");
    let bus = threaded_bus();
    let drive = drive(&bus, &dir, Duration::ZERO);
    // The controller's "stopped" and the drive's, both of another run id.
    let forger = Forger::start(&bus, Trigger::Command { nth: 1, k: 150 }, |id| {
        vec![
            stopped(NodeId::CONTROLLER, id ^ 0x5A5A),
            stopped(node(), id.wrapping_add(1)),
        ]
    });
    let mut hil = HilRunner::new(HilConfig::paper(HilBus::Sim { emu_trace: None }));
    let trace = hil
        .run_against(
            loop_endpoint(&bus),
            &dir,
            &scenario(),
            ControllerKind::FtcFtdo,
            &|_| {},
        )
        .expect("the run ignores another run's stopped");
    assert_eq!(forger.finish(), 2);
    let report = end(bus, drive);
    assert_eq!(report.stats.foreign_stops, 1);
    assert_eq!(report.runs.len(), 1);
    assert_eq!(trace, reference(ControllerKind::FtcFtdo));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_stopped_of_the_runs_own_id_mid_run_fails_the_run_clearly() {
    // Forged in the controller's name (the drive ends the run) or in the
    // drive's (the loop hears its run ended): either way the run fails,
    // at once, saying so.
    let forgeries: [fn(u16) -> Vec<RawFrame>; 2] = [
        |id| vec![stopped(NodeId::CONTROLLER, id)],
        |id| vec![stopped(node(), id)],
    ];
    for (i, forge) in forgeries.into_iter().enumerate() {
        let dir = scratch(&format!("own-{i}"));
        let bus = threaded_bus();
        let drive = drive(&bus, &dir, Duration::ZERO);
        let forger = Forger::start(&bus, Trigger::Command { nth: 1, k: 20 }, forge);
        // Paced at 1/20 of real time (1 ms a period): the forger, a thread
        // of its own, strikes at Command 20 with 380 ms of the run left for
        // a loaded host to hold it off the CPU in (unpaced, the loop could
        // end before the forgery went out).
        let mut config = HilConfig::paper(HilBus::Sim { emu_trace: None });
        config.rt.pace = Some(0.05);
        let mut hil = HilRunner::new(config);
        let result = hil.run_against(
            loop_endpoint(&bus),
            &dir,
            &scenario(),
            ControllerKind::Pi,
            &|_| {},
        );
        let err = message(result);
        // The drive, having ended the run, answers no further Command: the
        // loop hears its "stopped" (once the trace is saved), or, when that
        // save takes longer than the feedback timeout on a busy host, first
        // misses the next Feedback and gives the run up there.
        assert!(
            err.contains("ended run") || err.contains("did not come within the feedback timeout"),
            "{err}"
        );
        assert!(err.contains("of 400 periods"), "{err}");
        assert_eq!(forger.finish(), 1);
        end(bus, drive);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn a_slow_trace_write_is_waited_for_and_the_result_is_right() {
    let dir = scratch("slow");
    let bus = threaded_bus();
    // Slower than the former 1 s timeout, within ACK_WAIT_BASE.
    let drive = drive(&bus, &dir, Duration::from_millis(1500));
    let mut hil = HilRunner::new(HilConfig::paper(HilBus::Sim { emu_trace: None }));
    for kind in [ControllerKind::Pi, ControllerKind::FtcFtdo] {
        let trace = hil
            .run_against(loop_endpoint(&bus), &dir, &scenario(), kind, &|_| {})
            .expect("the run waits for the slow write");
        assert_eq!(trace, reference(kind), "{kind:?}");
    }
    let report = end(bus, drive);
    assert_eq!(report.runs.len(), 2);
    // One file per run, named by its run id.
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_trace_write_slower_than_the_wait_fails_the_run_saying_what_it_waited_for() {
    let dir = scratch("too-slow");
    let bus = threaded_bus();
    let drive = drive(&bus, &dir, Duration::from_millis(1500));
    let mut config = HilConfig::paper(HilBus::Sim { emu_trace: None });
    config.rt.shutdown_timeout = Duration::from_millis(200);
    config.rt.shutdown_timeout_per_period = Duration::from_micros(100);
    let mut hil = HilRunner::new(config);
    let err = message(hil.run_against(
        loop_endpoint(&bus),
        &dir,
        &scenario(),
        ControllerKind::Pi,
        &|_| {},
    ));
    assert!(err.contains("did not acknowledge the end of run"), "{err}");
    // 200 ms + 400 periods x 100 us.
    assert!(err.contains("within 0.240 s"), "{err}");
    assert!(err.contains("400 periods"), "{err}");
    end(bus, drive);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_forged_acknowledgement_of_the_runs_own_id_waits_for_the_runs_own_trace() {
    let dir = scratch("forged-ack");
    let bus = threaded_bus();
    let drive = drive(&bus, &dir, Duration::from_millis(500));
    // In the second run, the drive's "stopped" with the run's own id, sent
    // while the drive still writes (500 ms): the first run's file is in
    // the directory, the second's not yet. The loop takes the forgery for
    // the acknowledgement; the reader waits for the run's own file and
    // gives the right result.
    let forger = Forger::start(&bus, Trigger::ControllerStopped { nth: 2 }, |id| {
        vec![stopped(node(), id)]
    });
    let mut hil = HilRunner::new(HilConfig::paper(HilBus::Sim { emu_trace: None }));
    let first = hil
        .run_against(
            loop_endpoint(&bus),
            &dir,
            &scenario(),
            ControllerKind::Pi,
            &|_| {},
        )
        .expect("first run");
    assert_eq!(first, reference(ControllerKind::Pi));
    let second = hil
        .run_against(
            loop_endpoint(&bus),
            &dir,
            &scenario(),
            ControllerKind::FtcFtdo,
            &|_| {},
        )
        .expect("the reader waits for the run's own file");
    assert_eq!(second, reference(ControllerKind::FtcFtdo));
    assert_eq!(forger.finish(), 1);
    let report = end(bus, drive);
    assert_eq!(report.runs.len(), 2);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_forged_acknowledgement_with_no_trace_to_follow_fails_the_run_clearly() {
    // The forged "stopped" of the run's own id comes at once; the drive
    // takes 1.5 s to write, longer than the wait for this run (0.24 s):
    // the run fails naming its run and the missing file, never with
    // another run's trace.
    let dir = scratch("forged-ack-slow");
    let bus = threaded_bus();
    let drive = drive(&bus, &dir, Duration::from_millis(1500));
    let forger = Forger::start(&bus, Trigger::ControllerStopped { nth: 1 }, |id| {
        vec![stopped(node(), id)]
    });
    let mut config = HilConfig::paper(HilBus::Sim { emu_trace: None });
    config.rt.shutdown_timeout = Duration::from_millis(200);
    config.rt.shutdown_timeout_per_period = Duration::from_micros(100);
    let mut hil = HilRunner::new(config);
    let err = message(hil.run_against(
        loop_endpoint(&bus),
        &dir,
        &scenario(),
        ControllerKind::Pi,
        &|_| {},
    ));
    assert!(err.contains("the trace of run"), "{err}");
    assert!(
        err.contains("is not there 0.240 s after the acknowledgement"),
        "{err}"
    );
    assert!(err.contains("forged or replayed"), "{err}");
    assert_eq!(forger.finish(), 1);
    end(bus, drive);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_drive_stopped_mid_run_fails_the_run_and_leaves_its_trace_marked_incomplete() {
    // What `pmsm-emu` does on SIGTERM (its handler sets the stop flag this
    // handle sets): the drive closes the open run, saves it marked
    // incomplete and goes; the loop's run fails, never with a result.
    let dir = scratch("drive-stopped");
    let bus = threaded_bus();
    let drive = drive(&bus, &dir, Duration::ZERO);
    let mut watch = bus.endpoint(&[IdFilter::exact(can_id(Function::Command, node()))]);
    let mut hil = HilRunner::new(HilConfig::paper(HilBus::Sim { emu_trace: None }));
    let started = Instant::now();
    let result = std::thread::scope(|s| {
        let run = s.spawn(|| {
            hil.run_against(
                loop_endpoint(&bus),
                &dir,
                &scenario(),
                ControllerKind::Pi,
                &|_| {},
            )
        });
        let mut commands = 0;
        while commands < 150 {
            if let Ok(Some(_)) = watch.recv_deadline(Instant::now() + Duration::from_secs(30)) {
                commands += 1;
            }
        }
        drive.stop();
        run.join().unwrap()
    });
    let err = message(result);
    assert!(
        err.contains("lockstep run") && err.contains("incomplete: the drive's Feedback of period"),
        "{err}"
    );
    eprintln!("failed after {:?}: {err}", started.elapsed());
    let report = drive.join().unwrap();
    assert_eq!(report.runs.len(), 1);
    let run = &report.runs[0];
    assert!(!run.ended);
    let file =
        pmsm_emu::trace::read_run_file(&dir.join(pmsm_emu::trace::run_file_name(run.run_id)))
            .unwrap();
    assert!(!file.ended);
    assert!(
        file.points.len() >= 150 && file.points.len() < 400,
        "{}",
        file.points.len()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
