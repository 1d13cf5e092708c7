//! What a client sees of the faults and of the frames the loop rejected:
//! the JSON status carries each frame counter under `loop.frames`; the
//! telemetry windows and a recording carry the active mask, the latched
//! mask and the first fault, which appear when a fault is injected (the
//! embedded drive's heartbeat muted: `heartbeat-lost`, code 4).

mod common;

use common::*;
use pmsm_api::{Action, Field, RecordFormat};
use pmsmd::Pace;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

const FRAME_KEYS: [&str; 12] = [
    "bad_crc",
    "bad_length",
    "malformed",
    "unknown_id",
    "stale_feedback",
    "duplicate_feedback",
    "inconsistent_feedback",
    "feedback_enable_mismatches",
    "stale_drive_status",
    "implausible_drive_status",
    "ignored",
    "drive_restarts",
];

/// The `status` reply as the daemon writes it, parsed as plain JSON.
fn raw_status(socket: &std::path::Path) -> serde_json::Value {
    let mut s = UnixStream::connect(socket).unwrap();
    s.set_read_timeout(Some(TIMEOUT)).unwrap();
    s.write_all(b"{\"id\":1,\"cmd\":\"status\"}\n").unwrap();
    let mut line = String::new();
    BufReader::new(s).read_line(&mut line).unwrap();
    serde_json::from_str(&line).unwrap()
}

#[test]
fn the_status_counts_each_frame_class_and_telemetry_and_recordings_carry_the_faults() {
    let dir = tempfile::tempdir().unwrap();
    let daemon = start(dir.path(), Pace::Max);
    let socket = daemon.socket_path().to_path_buf();

    // Every counter under its own key, a number; none on a clean bus.
    let json = raw_status(&socket);
    let frames = &json["status"]["loop"]["frames"];
    for key in FRAME_KEYS {
        assert_eq!(frames[key].as_u64(), Some(0), "{key} in {frames}");
    }
    assert_eq!(frames.as_object().unwrap().len(), FRAME_KEYS.len());

    let mut c = client(&socket);
    c.request(Action::Enable).unwrap();
    c.request(Action::Speed {
        rpm: 500.0,
        ramp_rpm_s: None,
    })
    .unwrap();
    let mut sub = client(&socket).subscribe(100.0, None).unwrap();
    let w = sub.next_window().unwrap();
    assert_eq!(
        (w.active_mask, w.latched_mask, w.first_fault),
        (Some(0), Some(0), Some(0)),
        "{w:?}"
    );

    // A recording across the fault: 2 s of loop time from now.
    let file = dir.path().join("rec.csv");
    let mut rc = client(&socket);
    let action = Action::Record {
        path: file.to_str().unwrap().to_string(),
        seconds: 2.0,
        format: Some(RecordFormat::Csv),
        fields: Some(vec![Field::SpeedRpm]),
    };
    let recorder = std::thread::spawn(move || rc.request(action).expect("the recording's reply"));
    let until = Instant::now() + TIMEOUT;
    while !file.exists() {
        assert!(Instant::now() < until, "the recording starts");
        std::thread::sleep(Duration::from_millis(1));
    }

    // The drive's heartbeat stops: heartbeat-lost after 1 s of loop time.
    assert!(daemon.mute_sim_heartbeat(true));
    let bit = 1u32 << (4 - 1);
    let until = Instant::now() + Duration::from_secs(120);
    let faulted = loop {
        let w = sub.next_window().unwrap();
        if w.latched_mask.is_some_and(|m| m & bit != 0) {
            break w;
        }
        assert!(Instant::now() < until, "no heartbeat-lost in telemetry");
    };
    assert_eq!(faulted.first_fault, Some(4), "{faulted:?}");
    assert_eq!(faulted.fault_code, 4);
    assert_eq!(faulted.state, "fault");

    let reply = recorder.join().unwrap();
    assert!(reply.ok, "{reply:?}");
    let text = std::fs::read_to_string(&file).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|c| *c == name).unwrap();
    let (fault_code, latched, first) = (col("fault_code"), col("latched_mask"), col("first_fault"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 40_000);
    let at = rows
        .iter()
        .position(|r| r[latched] != "0")
        .expect("the fault is in the recording");
    assert!(at > 0, "the recording began before the fault");
    assert_eq!(rows[at - 1][first], "0");
    for r in &rows[at..] {
        assert_eq!(r[latched].parse::<u32>().unwrap() & bit, bit, "{r:?}");
        assert_eq!((r[first], r[fault_code]), ("4", "4"), "{r:?}");
    }
    assert!(daemon.mute_sim_heartbeat(false));
    drop(sub);
    daemon.shutdown().unwrap();
}
