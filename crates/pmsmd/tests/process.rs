//! `pmsmd` as a process: configuration errors, systemd notification, a
//! second daemon on the same socket, and SIGTERM in the middle of a
//! recording.

mod common;

use common::*;
use pmsm_api::{Action, Field, ServerMessage};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixDatagram, UnixStream};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn pmsmd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pmsmd"))
}

#[test]
fn print_config_prints_toml_that_reads_back() {
    let out = pmsmd()
        .args([
            "--pace",
            "max",
            "--controller",
            "pi",
            "--set",
            "gains.pi.kp=40",
        ])
        .arg("--print-config")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let c = pmsmd::Config::from_toml(&text, "printed").unwrap();
    assert_eq!(c.drive.pace, pmsmd::Pace::Max);
    assert_eq!(c.gains.pi.kp, 40.0);
    assert!(
        c.socket.path.is_some(),
        "the effective socket path is printed"
    );
}

#[test]
fn a_bad_configuration_is_one_line_naming_the_key_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.toml");
    std::fs::write(&file, "[limits]\nmax_speed_rpm = 3000\nmax_sped_rpm = 1\n").unwrap();
    for args in [
        vec!["--config".to_string(), file.display().to_string()],
        vec!["--set".into(), "limits.max_speed_rpm=-1".into()],
        vec!["--set".into(), "drive.mode=\"can\"".into()],
        vec![
            "--config".into(),
            dir.path().join("missing.toml").display().to_string(),
        ],
    ] {
        let out = pmsmd().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        println!("{args:?}: {}", err.trim());
    }
    let out = pmsmd()
        .args(["--config", &file.display().to_string()])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("limits.max_sped_rpm"));
}

/// A started daemon process, killed if the test fails.
struct Daemon(Child);

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Reads the notify socket on a thread of its own, as systemd does.
fn listen(notify: UnixDatagram) -> std::sync::mpsc::Receiver<String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut buf = [0u8; 256];
        while let Ok(n) = notify.recv(&mut buf) {
            if tx
                .send(String::from_utf8_lossy(&buf[..n]).to_string())
                .is_err()
            {
                return;
            }
        }
    });
    rx
}

fn recv_until(notify: &std::sync::mpsc::Receiver<String>, want: &str, timeout: Duration) {
    let until = Instant::now() + timeout;
    let mut got = Vec::new();
    while let Ok(s) = notify.recv_timeout(until.saturating_duration_since(Instant::now())) {
        if s == want {
            return;
        }
        got.push(s);
    }
    panic!(
        "no {want} within {timeout:?} (got {:?})",
        &got[got.len().saturating_sub(5)..]
    );
}

fn spawn(dir: &Path, notify_path: &Path) -> Daemon {
    let child = pmsmd()
        .args(["--pace", "max", "--no-mlock", "--socket"])
        .arg(socket(dir))
        .env("NOTIFY_SOCKET", notify_path)
        .env("WATCHDOG_USEC", "100000")
        .env("RUST_LOG", "debug,pmsm_rt=info")
        .stderr(Stdio::from(
            std::fs::File::create(dir.join("pmsmd.log")).unwrap(),
        ))
        .spawn()
        .unwrap();
    Daemon(child)
}

#[test]
fn notify_second_daemon_and_sigterm_mid_recording() {
    let dir = tempfile::tempdir().unwrap();
    let notify_path = dir.path().join("notify");
    let notify = listen(UnixDatagram::bind(&notify_path).unwrap());
    let mut daemon = spawn(dir.path(), &notify_path);
    println!("daemon log: {}", dir.path().join("pmsmd.log").display());
    recv_until(&notify, "READY=1", Duration::from_secs(60));
    let path = socket(dir.path());
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o660);
    // Fed while the loop runs.
    recv_until(&notify, "WATCHDOG=1", Duration::from_secs(5));

    // A second daemon on the same path is refused; the first carries on.
    let second = pmsmd()
        .args(["--pace", "max", "--no-mlock", "--socket"])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(second.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&second.stderr).contains("already listening"),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    let mut c = client(&path);
    c.request(Action::Enable).unwrap();
    c.request(Action::Speed {
        rpm: 1000.0,
        ramp_rpm_s: None,
    })
    .unwrap();
    let mut sub = client(&path)
        .subscribe(500.0, Some(vec![Field::SpeedRpm]))
        .unwrap();
    wait_until(&mut sub, 20_000, 25, |w| in_band(w, 1000.0, 20.0)).expect("in band");

    // A long recording, cut short by SIGTERM.
    let csv = dir.path().join("rec.csv");
    let mut rec = UnixStream::connect(&path).unwrap();
    rec.set_read_timeout(Some(TIMEOUT)).unwrap();
    writeln!(
        rec,
        r#"{{"id":5,"cmd":"record","path":"{}","seconds":600}}"#,
        csv.display()
    )
    .unwrap();
    let until = Instant::now() + Duration::from_secs(20);
    while std::fs::metadata(&csv).map_or(0, |m| m.len()) < 10_000 {
        assert!(Instant::now() < until, "the recording does not grow");
        std::thread::sleep(Duration::from_millis(20));
    }
    // A fresh subscription that reads from now on: it sees the end.
    drop(sub);
    let mut sub = client(&path)
        .subscribe(500.0, Some(vec![Field::SpeedRpm]))
        .unwrap();
    sub.next_window().unwrap();
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(
        unsafe { libc::kill(daemon.0.id() as i32, libc::SIGTERM) },
        0
    );

    // The subscriber sees the ramp down and the drive disabled, then the end.
    let mut states = Vec::new();
    let mut tail = Vec::new();
    loop {
        match sub.next_window() {
            Ok(w) => {
                tail.push(format!(
                    "{} {} {} {} {}",
                    w.seq, w.period, w.samples, w.lost, w.state
                ));
                states.push(w.state);
            }
            Err(e) => {
                println!("stream ended: {e}");
                break;
            }
        }
    }
    println!("last windows: {:?}", &tail[tail.len().saturating_sub(4)..]);
    assert!(states.iter().any(|s| s == "quick-stop"), "{tail:?}");
    assert_eq!(
        states.last().map(String::as_str),
        Some("disabled"),
        "{:?}",
        &tail[tail.len().saturating_sub(4)..]
    );
    // The recording's reply says it was cut short.
    let mut line = String::new();
    BufReader::new(&rec).read_line(&mut line).unwrap();
    let ServerMessage::Reply(reply) = serde_json::from_str(&line).unwrap() else {
        panic!("{line}")
    };
    assert_eq!(reply.id, Some(5));
    let summary = reply.body.recording.expect("a recording summary");
    assert!(!summary.complete && summary.samples > 0, "{summary:?}");
    recv_until(&notify, "STOPPING=1", Duration::from_secs(10));
    let status = daemon.0.wait().unwrap();
    assert!(status.success(), "{status:?}");
    assert!(!path.exists(), "the socket is removed");

    // The file is whole: a header, one row per sample, its trailer.
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let columns = lines[0].split(',').count();
    let rows = lines[1..lines.len() - 1]
        .iter()
        .filter(|l| !l.starts_with('#'))
        .inspect(|l| assert_eq!(l.split(',').count(), columns, "{l}"))
        .count() as u64;
    assert_eq!(rows, summary.samples);
    // The drive was disabled before the recording ended.
    let last_row = lines.iter().rev().find(|l| !l.starts_with('#')).unwrap();
    assert_eq!(last_row.split(',').nth(2), Some("disabled"), "{last_row}");
    let trailer = lines.last().unwrap();
    assert!(
        trailer.starts_with("# recording:") && trailer.contains("complete=false"),
        "{trailer}"
    );
}
