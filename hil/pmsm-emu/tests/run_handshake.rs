//! The end-of-run handshake: the run id of the controller's boot-up names
//! the run, a "stopped" of another run id does not end it, the drive's
//! answers echo the id, and each run's trace reaches its own file before
//! the drive acknowledges the run's end.

use pmsm_bus::{CanBus, InProcessBus, InProcessConfig};
use pmsm_core::VoltageVector;
use pmsm_emu::trace::{read_run_file, read_runs_csv, run_file_name, runs_to_csv};
use pmsm_emu::{EmuConfig, EmuError, EmuLimits, EmuRun, Emulator, Event, FileTraceSink, TraceSink};
use pmsm_protocol::{Command, FaultFlags, Frame, Heartbeat, NodeId, NodeState, RawFrame};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn node() -> NodeId {
    NodeId::new(1).unwrap()
}

fn controller(state: NodeState, run_id: u16) -> RawFrame {
    Frame::Heartbeat(Heartbeat {
        state,
        counter: 0,
        run_id,
        faults: FaultFlags::NONE,
    })
    .encode(NodeId::CONTROLLER)
}

fn command(seq: u8) -> RawFrame {
    Frame::Command(Command::new(VoltageVector::V2, true, seq)).encode(node())
}

fn emulator() -> Emulator {
    Emulator::new(EmuConfig {
        trace_capacity: 1000,
        ..EmuConfig::default()
    })
    .unwrap()
}

/// Feeds one frame; the event and the drive's heartbeats it sent.
fn feed(e: &mut Emulator, raw: &RawFrame) -> (Event, Vec<Heartbeat>) {
    let mut sent = Vec::new();
    let event = e
        .handle_frame(raw, 0, &mut |f: &RawFrame| {
            if let Ok((_, Frame::Heartbeat(h))) = Frame::decode(f) {
                sent.push(h);
            }
            true
        })
        .unwrap();
    (event, sent)
}

/// The drive's "stopped" after the caller saved: what it acknowledges.
fn acknowledge(e: &mut Emulator) -> Heartbeat {
    e.save_trace().unwrap();
    let mut ack = None;
    e.acknowledge_stop(&mut |f: &RawFrame| {
        if let Ok((_, Frame::Heartbeat(h))) = Frame::decode(f) {
            ack = Some(h);
        }
        true
    });
    ack.expect("an acknowledgement")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pmsm-emu-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_boot_up_answer_echoes_the_run_id() {
    let mut e = emulator();
    let (_, sent) = feed(&mut e, &controller(NodeState::BootUp, 0x1234));
    assert!(matches!(sent[..], [h] if h.state == NodeState::BootUp && h.run_id == 0x1234));
    assert_eq!(e.run_id(), 0x1234);
}

#[test]
fn a_stopped_of_another_run_id_is_counted_and_the_run_goes_on() {
    let mut e = emulator();
    feed(&mut e, &controller(NodeState::BootUp, 7));
    for k in 0..10 {
        feed(&mut e, &command(k));
    }
    // Another run's, a stale one, or a forged one: not this run's end.
    for foreign in [6, 8, 0, u16::MAX] {
        let (event, sent) = feed(&mut e, &controller(NodeState::Stopped, foreign));
        assert_eq!(event, Event::None);
        assert!(sent.is_empty(), "no acknowledgement for run {foreign}");
    }
    assert_eq!(e.stats().foreign_stops, 4);
    assert!(e.runs().is_empty(), "the run is still open");
    for k in 10..20 {
        feed(&mut e, &command(k));
    }
    let (event, _) = feed(&mut e, &controller(NodeState::Stopped, 7));
    assert_eq!(event, Event::RunEnded);
    let ack = acknowledge(&mut e);
    assert_eq!((ack.state, ack.run_id), (NodeState::Stopped, 7));
    assert_eq!(e.runs().len(), 1);
    assert_eq!((e.runs()[0].run_id, e.runs()[0].points.len()), (7, 20));
}

#[test]
fn a_forged_stopped_of_the_runs_own_id_ends_it_short_and_the_trace_says_so() {
    let mut e = emulator();
    feed(&mut e, &controller(NodeState::BootUp, 9));
    for k in 0..5 {
        feed(&mut e, &command(k));
    }
    // Whoever read the id off the bus can end the run: the trace then
    // holds the rows until then, under the run's id, and the Commands
    // after it are outside any run (no Feedback: the loop sees it).
    assert_eq!(
        feed(&mut e, &controller(NodeState::Stopped, 9)).0,
        Event::RunEnded
    );
    assert_eq!(acknowledge(&mut e).run_id, 9);
    let mut feedbacks = 0;
    e.handle_frame(&command(5), 0, &mut |f: &RawFrame| {
        feedbacks += usize::from(matches!(Frame::decode(f), Ok((_, Frame::Feedback(_)))));
        true
    })
    .unwrap();
    assert_eq!(feedbacks, 0);
    assert_eq!(e.stats().commands_outside_run, 1);
    // The controller's own "stopped" later: the same run, acknowledged
    // again, nothing recorded twice.
    assert_eq!(
        feed(&mut e, &controller(NodeState::Stopped, 9)).0,
        Event::RunEnded
    );
    assert_eq!(acknowledge(&mut e).run_id, 9);
    assert_eq!(e.stats().repeated_stops, 1);
    assert_eq!(e.runs().len(), 1);
    assert_eq!(e.runs()[0].points.len(), 5);
}

#[test]
fn a_repeated_boot_up_resets_nothing_and_a_new_one_cuts_the_run_short() {
    let mut e = emulator();
    feed(&mut e, &controller(NodeState::BootUp, 3));
    for k in 0..4 {
        feed(&mut e, &command(k));
    }
    let t = e.plant().time_s();
    let (_, sent) = feed(&mut e, &controller(NodeState::BootUp, 3));
    assert!(matches!(sent[..], [h] if h.state == NodeState::BootUp && h.run_id == 3));
    assert_eq!(e.stats().repeated_boot_ups, 1);
    assert_eq!(e.plant().time_s(), t, "the plant was not reset");
    feed(&mut e, &command(4));
    // Another id: a new run; the open one is closed as it stands.
    feed(&mut e, &controller(NodeState::BootUp, 4));
    assert_eq!(e.runs().len(), 1);
    assert_eq!((e.runs()[0].run_id, e.runs()[0].points.len()), (3, 5));
    assert_eq!(e.plant().time_s(), 0.0);
    // The old run's "stopped" is no longer the open run's.
    assert_eq!(
        feed(&mut e, &controller(NodeState::Stopped, 3)).0,
        Event::None
    );
    assert_eq!(e.stats().foreign_stops, 1);
}

/// A sink that takes its time, and says when it is done.
struct SlowSink {
    inner: FileTraceSink,
    delay: Duration,
    done: Arc<AtomicBool>,
}

impl TraceSink for SlowSink {
    fn write_run(&mut self, run: &EmuRun) -> Result<(), EmuError> {
        self.done.store(false, Ordering::SeqCst);
        std::thread::sleep(self.delay);
        self.inner.write_run(run)?;
        self.done.store(true, Ordering::SeqCst);
        Ok(())
    }
}

/// The controller's side of a run on `bus`: boot-up, `periods` Commands,
/// "stopped"; returns the drive's acknowledgement and whether the trace
/// was done when it came.
fn run_on(bus: &mut impl CanBus, run_id: u16, periods: u8, done: &AtomicBool) -> (Heartbeat, bool) {
    let wait_for = |bus: &mut dyn CanBus, want: &dyn Fn(&Frame) -> bool| -> Frame {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let raw = bus
                .recv_deadline(deadline)
                .unwrap()
                .expect("the drive answers");
            let (_, f) = Frame::decode(&raw).unwrap();
            if want(&f) {
                return f;
            }
        }
    };
    bus.send(&controller(NodeState::BootUp, run_id)).unwrap();
    wait_for(
        bus,
        &|f| matches!(f, Frame::Heartbeat(h) if h.state == NodeState::BootUp),
    );
    for k in 0..periods {
        bus.send(&command(k)).unwrap();
        wait_for(
            bus,
            &|f| matches!(f, Frame::Feedback(fb) if fb.sequence == k),
        );
    }
    bus.send(&controller(NodeState::Stopped, run_id)).unwrap();
    let ack = wait_for(
        bus,
        &|f| matches!(f, Frame::Heartbeat(h) if h.state == NodeState::Stopped),
    );
    let Frame::Heartbeat(ack) = ack else {
        unreachable!("matched a heartbeat")
    };
    (ack, done.load(Ordering::SeqCst))
}

#[test]
fn each_run_reaches_its_own_file_before_its_end_is_acknowledged() {
    let dir = scratch("run-files");
    let all = dir.join("all.csv");
    let mut emu = Emulator::new(EmuConfig {
        trace_capacity: 100,
        trace_dir: Some(dir.clone()),
        trace_path: Some(all.clone()),
        ..EmuConfig::default()
    })
    .unwrap();
    let done = Arc::new(AtomicBool::new(false));
    emu.set_trace_sink(Box::new(SlowSink {
        inner: FileTraceSink::new(Some(dir.clone()), Some(all.clone())).unwrap(),
        delay: Duration::from_millis(300),
        done: Arc::clone(&done),
    }));
    let bus = InProcessBus::new(InProcessConfig::default());
    let drive_end = bus.endpoint(&emu.rx_filters());
    let mut controller_end = bus.endpoint(&pmsm_protocol::controller_rx_filters(node()));
    let handle = emu
        .spawn(
            drive_end,
            EmuLimits {
                max_runs: Some(2),
                ..EmuLimits::default()
            },
        )
        .unwrap();
    for (run_id, periods) in [(501, 30), (502, 12)] {
        let (ack, written) = run_on(&mut controller_end, run_id, periods, &done);
        assert_eq!(ack.run_id, run_id);
        assert!(
            written,
            "run {run_id} acknowledged before its trace was written"
        );
        let run = read_run_file(&dir.join(run_file_name(run_id))).unwrap();
        assert_eq!(
            (run.run_id, run.points.len()),
            (run_id, usize::from(periods))
        );
    }
    let report = handle.join().unwrap();
    assert_eq!(report.runs.len(), 2);
    // The multi-run file: both runs, appended one after the other.
    assert_eq!(read_runs_csv(&all).unwrap().len(), 2);
    assert_eq!(
        std::fs::read_to_string(&all).unwrap(),
        runs_to_csv(&report.runs)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_trace_directory_that_is_not_one_is_refused_before_any_run() {
    let dir = scratch("not-a-dir");
    let file = dir.join("file");
    std::fs::write(&file, "x").unwrap();
    for bad in [file.clone(), dir.join("missing")] {
        let e = Emulator::new(EmuConfig {
            trace_dir: Some(bad.clone()),
            ..EmuConfig::default()
        });
        assert!(
            matches!(&e, Err(EmuError::Trace { path, .. }) if *path == bad),
            "{:?}",
            e.err()
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_drive_stopped_mid_run_saves_the_open_run_marked_incomplete() {
    // What SIGTERM does to `pmsm-emu` (its handler sets this stop flag):
    // the open run is closed, its run file written whole but `ended=0`,
    // and a run the controller ended before keeps `ended=1`.
    let dir = scratch("stopped-mid-run");
    let emu = Emulator::new(EmuConfig {
        trace_capacity: 100,
        trace_dir: Some(dir.clone()),
        ..EmuConfig::default()
    })
    .unwrap();
    let bus = InProcessBus::new(InProcessConfig::default());
    let drive_end = bus.endpoint(&emu.rx_filters());
    let mut controller_end = bus.endpoint(&pmsm_protocol::controller_rx_filters(node()));
    let handle = emu.spawn(drive_end, EmuLimits::default()).unwrap();
    let never = AtomicBool::new(true);
    let (ack, _) = run_on(&mut controller_end, 601, 20, &never);
    assert_eq!(ack.run_id, 601);
    // The second run: boot-up and 7 Commands answered, then the drive stops.
    controller_end
        .send(&controller(NodeState::BootUp, 602))
        .unwrap();
    let mut feedbacks = 0;
    let deadline = Instant::now() + Duration::from_secs(30);
    for k in 0..7 {
        controller_end.send(&command(k)).unwrap();
        while feedbacks <= k {
            let raw = controller_end.recv_deadline(deadline).unwrap().unwrap();
            if let Ok((_, Frame::Feedback(fb))) = Frame::decode(&raw) {
                assert_eq!(fb.sequence, k);
                feedbacks += 1;
            }
        }
    }
    let report = handle.finish().unwrap();
    assert_eq!(report.runs.len(), 2);
    let ended = read_run_file(&dir.join(run_file_name(601))).unwrap();
    assert!(ended.ended);
    assert_eq!(ended.points.len(), 20);
    let open = read_run_file(&dir.join(run_file_name(602))).unwrap();
    assert!(!open.ended, "the open run's file must say it did not end");
    assert_eq!((open.run_id, open.points.len()), (602, 7));
    assert!(std::fs::read_to_string(dir.join(run_file_name(602)))
        .unwrap()
        .starts_with("# pmsm-emu run_id=602 index=1 rows=7 dropped=0 ended=0\n"));
    std::fs::remove_dir_all(&dir).unwrap();
}
