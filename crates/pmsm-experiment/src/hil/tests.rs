//! The reader of a run file after the acknowledgement of the run's end:
//! it waits for a file not there yet, and refuses one that is not the
//! run's whole record, naming the run and what is missing.

use super::*;
use pmsm_emu::trace::{run_file_name, write_run_file};
use pmsm_emu::TruePoint;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pmsm-hil-reader-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn run(run_id: u16, rows: usize, ended: bool) -> EmuRun {
    let point = TruePoint {
        sequence: 0,
        time_s: 0.0,
        speed_rpm: 1000.0,
        torque_em_nm: 0.5,
        load_torque_nm: 0.0,
        flux_wb: 0.3,
    };
    EmuRun {
        index: 0,
        run_id,
        points: vec![point; rows],
        dropped: 0,
        ended,
    }
}

/// The loop's figures after a run of `periods` whose end was
/// acknowledged (by the drive or by a forger), waiting `wait` at most.
fn acknowledged(run_id: u16, periods: u64, wait: Duration) -> LoopStats {
    LoopStats {
        periods,
        drive_acknowledged_stop: true,
        run_id,
        shutdown_wait: wait,
        ..LoopStats::default()
    }
}

fn error_text(result: Result<EmuRun, RunError>) -> String {
    result.expect_err("the read must fail").full_message()
}

#[test]
fn a_run_file_written_after_the_acknowledgement_is_waited_for() {
    // A forged "stopped" of the run's own id came first; the drive's file
    // lands 150 ms later: the reader takes it, the right rows.
    let dir = scratch("late");
    let writer = {
        let dir = dir.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(150));
            write_run_file(&dir, &run(77, 40, true)).unwrap();
        })
    };
    let stats = acknowledged(77, 40, Duration::from_secs(20));
    let back = read_acknowledged_run(&stats, &dir, 40).expect("the late file is waited for");
    writer.join().unwrap();
    assert_eq!((back.run_id, back.points.len(), back.ended), (77, 40, true));
    assert!(back.points.iter().all(|p| p.speed_rpm == 1000.0));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_run_file_that_never_comes_fails_the_run_naming_it() {
    let dir = scratch("never");
    let stats = acknowledged(78, 40, Duration::from_millis(120));
    let err = error_text(read_acknowledged_run(&stats, &dir, 40));
    assert!(err.contains("the trace of run 78"), "{err}");
    assert!(err.contains(&run_file_name(78)), "{err}");
    assert!(
        err.contains("not there 0.120 s after the acknowledgement"),
        "{err}"
    );
    assert!(err.contains("forged or replayed"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_run_file_the_drive_closed_when_it_stopped_is_refused() {
    // The drive stopped (SIGTERM) after the loop's last Command: every row
    // is there, but the run did not end at its "stopped": marked
    // incomplete, refused.
    let dir = scratch("incomplete");
    write_run_file(&dir, &run(79, 40, false)).unwrap();
    let stats = acknowledged(79, 40, Duration::from_secs(20));
    let err = error_text(read_acknowledged_run(&stats, &dir, 40));
    assert!(err.contains("run 79"), "{err}");
    assert!(err.contains("marked incomplete (ended=0)"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_run_file_cut_short_or_of_other_rows_fails_at_once() {
    let dir = scratch("short");
    let path = write_run_file(&dir, &run(80, 40, true)).unwrap();
    // Fewer rows than the loop ran: said so.
    let stats = acknowledged(80, 41, Duration::from_secs(20));
    let err = error_text(read_acknowledged_run(&stats, &dir, 41));
    assert!(
        err.contains("has 40 rows, but the loop ran 41 periods"),
        "{err}"
    );
    // A file cut short (no end line): refused without waiting the 20 s.
    let text = std::fs::read_to_string(&path).unwrap();
    let cut = text.rsplitn(3, '\n').nth(2).unwrap().to_owned() + "\n";
    std::fs::write(&path, cut).unwrap();
    let started = Instant::now();
    let err = error_text(read_acknowledged_run(&stats, &dir, 40));
    assert!(started.elapsed() < Duration::from_secs(20));
    assert!(err.contains("reading the trace of run 80"), "{err}");
    assert!(err.contains("cut short"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `prepare` builds the buffers a run of the scenario reuses, and a run
/// after it uses them (no rebuild) and gives the very trace of a runner
/// that was not prepared.
#[test]
fn a_prepared_runner_reuses_its_buffers_and_runs_the_same() {
    let paper = Scenario::paper();
    let h = paper.sample_period_s;
    let scenario = Scenario {
        duration_s: 400.0 * h,
        load_step_at_s: 200.0 * h,
        ripple_window_start_s: 0.0,
        ..paper
    };
    let config = || HilConfig::paper(HilBus::Sim { emu_trace: None });
    let mut prepared = HilRunner::new(config());
    prepared.prepare(&scenario);
    let rows = scenario.sample_count() + 1;
    let channel = prepared.telemetry.0.as_ref().expect("a channel");
    assert!(channel.capacity() >= scenario.sample_count() + 16);
    let receiver = channel.receiver().clone();
    assert!(prepared.spare_points.0.capacity() >= rows);
    assert!(prepared.spare_points.0.is_empty());

    let kind = ControllerKind::FtcFtdo;
    let trace = prepared.run(&scenario, kind, &|_| {}).unwrap();
    let kept = prepared.telemetry.0.as_ref().unwrap().receiver();
    assert!(kept.same_ring(&receiver), "the prepared channel was kept");
    let unprepared = HilRunner::new(config())
        .run(&scenario, kind, &|_| {})
        .unwrap();
    assert_eq!(trace, unprepared);

    // Over SocketCAN the trace is the emulator process's: nothing to build.
    let mut socket = HilRunner::new(HilConfig::paper(HilBus::SocketCan {
        ifname: "vcan0".into(),
        trace_dir: std::env::temp_dir(),
    }));
    socket.prepare(&scenario);
    assert!(socket.telemetry.0.is_none() && socket.spare_points.0.capacity() == 0);
}
