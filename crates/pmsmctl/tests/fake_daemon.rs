//! `pmsmctl` against a fake daemon: for what the real one cannot be made to
//! do on demand — a speed that never arrives (the `--wait` timeout), and a
//! recording that lost samples.

use pmsm_api::{
    parse_request, Action, BusStatus, FaultStatus, FieldStat, LoopStatus, RecordingSummary, Reply,
    ReplyBody, ServerMessage, Status, TelemetryWindow,
};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A daemon whose motor is stuck at 500 rpm and whose recordings lose 3
/// samples; it serves connections until the test process ends.
fn fake_daemon(name: &str) -> PathBuf {
    let path =
        std::env::temp_dir().join(format!("pmsmctl-fake-{name}-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let listener = UnixListener::bind(&path).unwrap();
    std::thread::spawn(move || {
        for stream in listener.incoming().flatten() {
            std::thread::spawn(move || serve(stream));
        }
    });
    path
}

fn status() -> Status {
    Status {
        state: "running".into(),
        statusword: 0x0637,
        controller: "ftc-ftdo".into(),
        speed_rpm: 500.0,
        speed_ref_rpm: 1000.0,
        speed_setpoint_rpm: 1000.0,
        load_nm: 0.0,
        last_command_id: None,
        faults: FaultStatus::default(),
        loop_status: LoopStatus::default(),
        bus: BusStatus {
            interface: "in-process".into(),
            ..BusStatus::default()
        },
        mode: "sim".into(),
        uptime_s: 1.0,
        flight_recorder: None,
    }
}

fn window(seq: u64) -> TelemetryWindow {
    TelemetryWindow {
        seq,
        period: 100 + seq * 40,
        t_s: (100 + seq * 40) as f64 * 50e-6,
        samples: 40,
        lost: 0,
        loop_dropped: 0,
        state: "running".into(),
        fault_code: 0,
        active_mask: None,
        latched_mask: None,
        warnings_mask: None,
        first_fault: None,
        last_command_id: None,
        values: [
            (pmsm_api::Field::SpeedRpm, FieldStat::new(500.0)),
            (pmsm_api::Field::SpeedRefRpm, FieldStat::new(1000.0)),
        ]
        .into(),
    }
}

/// The writing half of a connection, shared by its two threads so that
/// their lines do not interleave.
type Out = Arc<Mutex<UnixStream>>;

/// One line to the client; false once it has gone.
fn send(out: &Out, m: &ServerMessage) -> bool {
    let mut line = serde_json::to_string(m).unwrap();
    line.push('\n');
    let mut out = out.lock().unwrap();
    out.write_all(line.as_bytes()).is_ok()
}

fn serve(stream: UnixStream) {
    let out: Out = Arc::new(Mutex::new(stream.try_clone().unwrap()));
    let mut lines = BufReader::new(stream).lines();
    while let Some(Ok(line)) = lines.next() {
        let request = match parse_request(line.as_bytes()) {
            Ok(r) => r,
            Err(e) => {
                send(&out, &ServerMessage::Reply(Reply::error(None, &e)));
                continue;
            }
        };
        let id = request.id;
        let body = match request.action {
            Action::Status => ReplyBody {
                status: Some(Box::new(status())),
                ..ReplyBody::default()
            },
            Action::Record { path, .. } => ReplyBody {
                recording: Some(RecordingSummary {
                    path,
                    samples: 19_997,
                    lost: 3,
                    seconds: 1.0,
                    complete: true,
                }),
                ..ReplyBody::default()
            },
            Action::Subscribe { .. } => {
                // The speed never moves; stream until the client leaves,
                // while this thread goes on answering requests.
                let stream = Arc::clone(&out);
                std::thread::spawn(move || {
                    for seq in 0.. {
                        if !send(&stream, &ServerMessage::Telemetry(window(seq))) {
                            return;
                        }
                        std::thread::sleep(Duration::from_millis(10));
                    }
                });
                ReplyBody::default()
            }
            _ => ReplyBody {
                applied_period: Some(100),
                ..ReplyBody::default()
            },
        };
        send(&out, &ServerMessage::Reply(Reply::ok_with(id, body)));
    }
}

fn pmsmctl(socket: &PathBuf, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pmsmctl"))
        .arg("--socket")
        .arg(socket)
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn wait_for_a_speed_that_never_comes_times_out_with_exit_4() {
    let socket = fake_daemon("wait");
    let out = pmsmctl(&socket, &["speed", "1000", "--wait", "--timeout", "0.5"]);
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("not within 1000 +- 20 rpm after 0.5 s")
            && err.contains("last speed 500.0 rpm"),
        "{err}"
    );
    // The set-point itself was taken.
    assert!(String::from_utf8_lossy(&out.stdout).contains("applied at loop period 100"));
}

#[test]
fn a_recording_with_lost_samples_fails_and_says_how_many() {
    let socket = fake_daemon("record");
    let out = pmsmctl(&socket, &["record", "r.csv", "--seconds", "1"]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("recorded 19997 samples") && stdout.contains("3 lost"),
        "{stdout}"
    );
    assert!(
        stderr(&out).contains("missing 3 samples"),
        "{}",
        stderr(&out)
    );
    // The daemon got an absolute path: it may run in another directory.
    assert!(
        stdout.contains(&format!(
            "{}",
            std::env::current_dir().unwrap().join("r.csv").display()
        )),
        "{stdout}"
    );
}
