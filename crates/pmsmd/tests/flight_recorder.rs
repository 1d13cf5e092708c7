//! The flight recorder in a daemon in this process, on the embedded drive:
//! a fault the loop detects (the drive's heartbeat muted on the in-process
//! bus: `heartbeat-lost`) writes a dump into the configured directory,
//! with the fault instant inside its window and every period of the
//! window in it; `dump` requests write the newest samples, and refuse a
//! window longer than the ring or a path that cannot be written.

mod common;

use common::*;
use pmsm_api::{Action, DumpSummary, DumpTrigger, ErrorCode};
use pmsmd::{Daemon, Pace};
use std::path::Path;
use std::time::{Duration, Instant};

const RATE_HZ: f64 = 20_000.0;

/// The rows of a dump file: (period, t_s, state) and the `#` lines
/// after the header.
fn read_dump(path: &Path) -> (DumpSummary, Vec<(u64, f64, String)>, Vec<String>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = DumpSummary::from_header_line(lines.next().unwrap()).expect("a header line");
    let columns = lines.next().unwrap();
    assert!(
        columns.starts_with("period,t_s,state,fault_code,speed_rpm,"),
        "{columns}"
    );
    let (mut rows, mut notes) = (Vec::new(), Vec::new());
    for l in lines {
        if l.starts_with('#') {
            notes.push(l.to_string());
            continue;
        }
        let cells: Vec<&str> = l.split(',').collect();
        assert_eq!(cells.len(), columns.split(',').count(), "{l}");
        rows.push((
            cells[0].parse().unwrap(),
            cells[1].parse().unwrap(),
            cells[2].to_string(),
        ));
    }
    (header, rows, notes)
}

fn wait_for(what: &str, limit: Duration, mut check: impl FnMut() -> bool) {
    let until = Instant::now() + limit;
    while !check() {
        assert!(Instant::now() < until, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_fault_writes_its_window_and_dump_requests_write_the_newest_samples() {
    let dir = tempfile::tempdir().unwrap();
    let dumps = dir.path().join("dumps");
    std::fs::create_dir(&dumps).unwrap();
    let mut config = config(dir.path(), Pace::Max);
    config.flight_recorder.ring_s = 2.0;
    config.flight_recorder.before_s = 0.5;
    config.flight_recorder.after_s = 0.2;
    config.flight_recorder.fault_dump_dir = Some(dumps.clone());
    let daemon = Daemon::start(config).expect("daemon starts");
    let mut c = client(daemon.socket_path());
    let st = c.status().unwrap();
    let fr = st.flight_recorder.expect("the status shows the recorder");
    assert_eq!(fr.ring_periods, 40_000);
    assert_eq!(fr.ring_bytes, 40_000 * pmsm_rt::FLIGHT_SLOT_BYTES as u64);
    assert_eq!(fr.fault_dump_dir.as_deref(), dumps.to_str());
    c.request(Action::Enable).unwrap();
    c.request(Action::Speed {
        rpm: 1000.0,
        ramp_rpm_s: None,
    })
    .unwrap();
    // 0.6 s of loop time running, so the window before the fault is full.
    wait_for("0.6 s of loop time", Duration::from_secs(60), || {
        c.status().unwrap().loop_status.periods > 12_000
    });

    // Bad requests change nothing.
    let e = c
        .request(Action::Dump {
            path: dumps.join("too-long.csv").display().to_string(),
            seconds: Some(2.5),
        })
        .unwrap_err();
    assert!(e.to_string().contains("ring"), "{e}");
    let e = c
        .request(Action::Dump {
            path: dir.path().join("no/such/dir/d.csv").display().to_string(),
            seconds: None,
        })
        .unwrap_err();
    assert!(
        matches!(&e, pmsm_api::ClientError::Refused(r) if r.code == ErrorCode::Io),
        "{e}"
    );
    assert_eq!(std::fs::read_dir(&dumps).unwrap().count(), 0);
    let st = c.status().unwrap().flight_recorder.unwrap();
    assert_eq!((st.dumps_written, st.dump_failures), (0, 1));

    // On request: the newest 0.3 s, ending where the request was taken.
    let asked = dir.path().join("asked.csv");
    let reply = c
        .request(Action::Dump {
            path: asked.display().to_string(),
            seconds: Some(0.3),
        })
        .unwrap();
    let s = reply.body.dump.expect("a dump summary");
    assert_eq!(s.trigger, DumpTrigger::Request);
    assert_eq!((s.samples, s.lost), (6_000, 0), "{s:?}");
    assert_eq!(s.last_period, Some(s.trigger_period));
    let (header, rows, notes) = read_dump(&asked);
    assert_eq!(header, s);
    assert_eq!(rows.len(), 6_000);
    assert!(notes.is_empty(), "{notes:?}");
    assert!(rows.windows(2).all(|p| p[0].0 + 1 == p[1].0), "full rate");
    assert!(rows.iter().all(|r| r.2 == "running"));

    // The fault: the drive's heartbeat stops; 1 s of loop time later the
    // loop trips, and the watcher writes the window around it.
    assert!(daemon.mute_sim_heartbeat(true));
    wait_for("the fault dump", Duration::from_secs(120), || {
        c.status()
            .unwrap()
            .flight_recorder
            .is_some_and(|f| f.dumps_written >= 2)
    });
    let st = c.status().unwrap();
    assert_eq!(st.state, "fault");
    assert_eq!(st.faults.latched.as_ref().unwrap().name, "heartbeat-lost");
    let s = st.flight_recorder.unwrap().last_dump.unwrap();
    assert_eq!(
        s.trigger,
        DumpTrigger::Fault {
            code: 4,
            name: "heartbeat-lost".into()
        }
    );
    let files: Vec<_> = std::fs::read_dir(&dumps)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert_eq!(Path::new(&s.path), files[0]);
    let name = files[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.ends_with("-heartbeat-lost.csv"), "{name}");
    let (header, rows, notes) = read_dump(&files[0]);
    assert_eq!(header, s);
    assert_eq!(s.lost, 0, "{}", s.describe());
    assert_eq!(s.periods_before_start, 0);
    assert!(notes.is_empty(), "{notes:?}");
    // 0.5 s before, the fault's period, 0.2 s after: every period.
    let (before, after) = ((0.5 * RATE_HZ) as u64, (0.2 * RATE_HZ) as u64);
    assert_eq!(rows.len() as u64, before + 1 + after);
    assert_eq!(s.samples, rows.len() as u64);
    assert!(rows.windows(2).all(|p| p[0].0 + 1 == p[1].0), "full rate");
    assert_eq!(rows[0].0, s.trigger_period - before);
    assert_eq!(rows.last().unwrap().0, s.trigger_period + after);
    let at = rows.iter().position(|r| r.0 == s.trigger_period).unwrap();
    assert_eq!(rows[at].2, "fault");
    assert_eq!(
        rows[at - 1].2,
        "running",
        "the fault instant is its first period"
    );
    assert!((rows[at].1 - s.trigger_t_s).abs() < 1e-9);
    assert!(rows[..at].iter().all(|r| r.2 == "running"));
    assert!(rows[at..].iter().all(|r| r.2 == "fault"));
    daemon.shutdown().unwrap();
}
