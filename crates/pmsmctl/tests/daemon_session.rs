//! End to end on the host: the `pmsmd` binary started as a process with
//! `--sim`, and the `pmsmctl` binary against it, as a user would: enable,
//! `speed 1000 --wait`, `load 2`, `status --json`, `monitor` for a second,
//! a controller switch at steady state (the speed stays in its band, from
//! telemetry), quick stop, disable. The motor does what was asked and the
//! daemon stays up; then the same at `--pace max`.

use pmsm_api::{Client, Field};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const SAMPLE_PERIOD_S: f64 = 50e-6;

/// The `pmsmd` binary, built once per test process with the cargo that
/// runs the tests (same profile), its path from cargo's JSON messages.
fn pmsmd_binary() -> &'static Path {
    static BINARY: OnceLock<PathBuf> = OnceLock::new();
    BINARY.get_or_init(|| {
        let mut cargo = Command::new(env!("CARGO"));
        cargo.args([
            "build",
            "-p",
            "pmsmd",
            "--bin",
            "pmsmd",
            "--message-format=json",
        ]);
        if !cfg!(debug_assertions) {
            cargo.arg("--release");
        }
        let out = cargo.stderr(Stdio::inherit()).output().expect("cargo runs");
        assert!(out.status.success(), "cargo build -p pmsmd failed");
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter(|m| m["reason"] == "compiler-artifact" && m["target"]["name"] == "pmsmd")
            .find_map(|m| m["executable"].as_str().map(PathBuf::from))
            .expect("cargo names the pmsmd executable")
    })
}

/// A pmsmd process on a socket of its own; killed if the test fails.
struct Daemon {
    child: Child,
    dir: PathBuf,
    socket: PathBuf,
}

impl Daemon {
    fn start(name: &str, extra: &[&str]) -> Daemon {
        let dir = std::env::temp_dir().join(format!("pmsmctl-e2e-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let socket = dir.join("pmsmd.sock");
        let log = std::fs::File::create(dir.join("pmsmd.log")).unwrap();
        let child = Command::new(pmsmd_binary())
            .args(["--sim", "--no-mlock", "--socket"])
            .arg(&socket)
            .args(extra)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("pmsmd starts");
        let mut daemon = Daemon { child, dir, socket };
        let started = Instant::now();
        while Client::connect(&daemon.socket, None).is_err() {
            if let Ok(Some(status)) = daemon.child.try_wait() {
                panic!("pmsmd exited with {status}: {}", daemon.log());
            }
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "pmsmd never listened"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        daemon
    }

    fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("pmsmd.log")).unwrap_or_default()
    }

    fn ctl(&self, args: &[&str]) -> Output {
        Command::new(env!("CARGO_BIN_EXE_pmsmctl"))
            .arg("--socket")
            .arg(&self.socket)
            .args(args)
            .output()
            .expect("pmsmctl runs")
    }

    /// `pmsmctl ARGS` must succeed; its stdout.
    fn ok(&self, args: &[&str]) -> String {
        let out = self.ctl(args);
        assert!(
            out.status.success(),
            "pmsmctl {args:?}: {:?}\n{}\n--- pmsmd log:\n{}",
            out.status.code(),
            text(&out.stderr),
            self.log()
        );
        text(&out.stdout)
    }

    fn status(&self) -> serde_json::Value {
        serde_json::from_str(&self.ok(&["status", "--json"])).expect("status --json is JSON")
    }

    /// SIGTERM; the daemon must exit 0 and remove its socket.
    fn terminate(mut self) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGTERM);
        }
        let status = self.child.wait().unwrap();
        assert!(status.success(), "pmsmd exited {status}: {}", self.log());
        assert!(!self.socket.exists(), "pmsmd left its socket behind");
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The loop period in "applied at loop period N".
fn applied_period(stdout: &str) -> u64 {
    stdout
        .split("applied at loop period ")
        .nth(1)
        .and_then(|s| s.trim_end_matches([')', '\n']).split(')').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no applied period in {stdout:?}"))
}

/// The session; returns the loop time it covered, s.
fn session(d: &Daemon) -> f64 {
    let first = d.status();
    assert_eq!(first["state"], "disabled");
    assert_eq!(first["controller"], "pi");

    d.ok(&["enable"]);
    let reached = d.ok(&["speed", "1000", "--wait"]);
    assert!(
        reached.contains("in band (1000 +- 20 rpm) after"),
        "{reached}"
    );
    d.ok(&["load", "2"]);
    // Let the load's dip pass before judging the steady state.
    d.ok(&["speed", "1000", "--wait", "--band", "20"]);

    let s = d.status();
    for key in [
        "state",
        "controller",
        "speed_rpm",
        "speed_ref_rpm",
        "load_nm",
        "faults",
        "loop",
        "bus",
    ] {
        assert!(!s[key].is_null(), "status --json has no {key}: {s}");
    }
    assert_eq!(s["state"], "running");
    let speed = s["speed_rpm"].as_f64().unwrap();
    assert!((speed - 1000.0).abs() < 50.0, "speed {speed}");
    assert_eq!(s["speed_ref_rpm"], 1000.0);
    let load = s["load_nm"].as_f64().unwrap();
    assert!((load - 2.0).abs() < 0.1, "load {load}");
    assert_eq!(s["faults"]["count"], 0);
    assert!(s["loop"]["periods"].as_u64().unwrap() > 0);
    assert_eq!(s["bus"]["interface"], "in-process");
    let summary = d.ok(&["status"]);
    assert!(summary.starts_with("state       running"), "{summary}");

    // monitor, not on a terminal: lines, for 20 windows (a second of loop
    // time at 20 windows/s, however slowly a loaded host runs it).
    let lines = d.ok(&["monitor", "--windows", "20"]);
    let rows: Vec<&str> = lines.lines().collect();
    assert_eq!(rows.len(), 20, "{lines}");
    assert!(
        rows.iter()
            .all(|r| r.starts_with("t=") && r.contains("state=running")),
        "{lines}"
    );

    // The switch at steady state, watched from telemetry: every sample from
    // the switch on stays in the band (windows keep their min and max).
    let mut sub = Client::connect(&d.socket, Some(Duration::from_secs(10)))
        .unwrap()
        .subscribe(200.0, Some(vec![Field::SpeedRpm]))
        .unwrap();
    let switched = d.ok(&["controller", "ftc-ftdo"]);
    let at = applied_period(&switched);
    let until = at + (0.2 / SAMPLE_PERIOD_S) as u64;
    loop {
        let w = sub.next_window().unwrap();
        if w.period < at {
            continue;
        }
        assert_eq!(
            w.lost + w.loop_dropped,
            0,
            "telemetry lost: cannot vouch for the band"
        );
        let v = w.values[&Field::SpeedRpm];
        assert!(
            (v.min - 1000.0).abs() <= 20.0 && (v.max - 1000.0).abs() <= 20.0,
            "speed left the band at period {}: {v:?}",
            w.period
        );
        if w.period >= until {
            break;
        }
    }
    drop(sub);
    assert_eq!(d.status()["controller"], "ftc-ftdo");

    // A step, judged from telemetry with the experiment's metrics.
    let step = d.ok(&[
        "step",
        "load",
        "0",
        "--seconds",
        "0.1",
        "--rate",
        "500",
        "--json",
    ]);
    let m: serde_json::Value = serde_json::from_str(step.lines().last().unwrap()).unwrap();
    assert!(
        m["recovery_ms"].as_f64().is_some_and(f64::is_finite),
        "{step}"
    );
    assert!(m["drop_rpm"].as_f64().is_some_and(f64::is_finite), "{step}");

    // A recording by the daemon, drawn by plot.
    let csv = d.dir.join("r.csv");
    let recorded = d.ok(&["record", csv.to_str().unwrap(), "--seconds", "0.05"]);
    assert!(
        recorded.contains("recorded 1000 samples") && recorded.contains(", 0 lost"),
        "{recorded}"
    );
    let png = d.dir.join("r.png");
    d.ok(&[
        "plot",
        csv.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(std::fs::read(&png)
        .unwrap()
        .starts_with(b"\x89PNG\r\n\x1a\n"));

    // Quick stop: the speed ramps down, the drive ends disabled.
    d.ok(&["stop"]);
    let started = Instant::now();
    let stopped = loop {
        let s = d.status();
        if s["state"] == "disabled" {
            break s;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "never disabled: {s}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let left = stopped["speed_rpm"].as_f64().unwrap();
    assert!(
        left.abs() < 100.0,
        "quick stop left the motor at {left} rpm"
    );
    d.ok(&["disable"]);

    // Still up, and it answers.
    let end = d.status();
    assert_eq!(end["state"], "disabled");
    assert_eq!(end["faults"]["count"], 0);
    end["loop"]["periods"].as_u64().unwrap() as f64 * SAMPLE_PERIOD_S
}

#[test]
fn a_session_at_real_time_pace() {
    let d = Daemon::start("pace1", &["--controller", "pi"]);
    let wall = Instant::now();
    let loop_s = session(&d);
    eprintln!(
        "pace 1: {loop_s:.2} s of loop time in {:.2} s wall clock",
        wall.elapsed().as_secs_f64()
    );
    // Out-of-range set-point: refused with the daemon's reason, nothing
    // changed.
    let out = d.ctl(&["speed", "90000"]);
    assert_eq!(out.status.code(), Some(1));
    let err = text(&out.stderr);
    assert!(
        err.contains("pmsmd refused") && err.contains("out_of_range") && err.contains("90000"),
        "{err}"
    );
    assert_eq!(d.status()["speed_ref_rpm"], 0.0);
    d.terminate();
}

#[test]
fn the_same_session_at_max_pace() {
    let d = Daemon::start("pacemax", &["--controller", "pi", "--pace", "max"]);
    let wall = Instant::now();
    let loop_s = session(&d);
    let wall_s = wall.elapsed().as_secs_f64();
    // How fast is the host's business (printed, not asserted: a loaded
    // host or a debug build may well run slower than real time).
    eprintln!(
        "pace max: {loop_s:.2} s of loop time in {wall_s:.2} s wall clock ({:.1} x real time)",
        loop_s / wall_s
    );
    d.terminate();
}

#[test]
fn dump_writes_the_flight_recorder_and_plot_draws_it_with_the_trigger() {
    // A fault-dump directory that does not exist: pmsmd refuses to start.
    let out = Command::new(pmsmd_binary())
        .args(["--sim", "--no-mlock", "--socket", "/tmp/pmsmd-never.sock"])
        .args(["--fault-dump-dir", "/nonexistent/pmsmd-dumps"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("flight_recorder.fault_dump_dir"),
        "{}",
        text(&out.stderr)
    );
    let d = Daemon::start("dump", &["--pace", "max"]);
    d.ok(&["enable"]);
    d.ok(&["speed", "1000", "--wait"]);
    // More than the 0.5 s dumped below has run.
    let started = Instant::now();
    while d.status()["loop"]["periods"].as_u64().unwrap() < 12_000 {
        assert!(started.elapsed() < Duration::from_secs(60), "the loop runs");
        std::thread::sleep(Duration::from_millis(20));
    }
    let file = d.dir.join("flight.csv");
    let file_s = file.to_str().unwrap();
    // Bad input: refused, nothing written.
    let out = d.ctl(&["dump", file_s, "--seconds", "10"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("ring"), "{}", text(&out.stderr));
    let missing = d.dir.join("no/such/dir/flight.csv");
    let out = d.ctl(&["dump", missing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    let out = d.ctl(&["dump", file_s, "--seconds", "-1"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(!file.exists());

    let stdout = d.ok(&["dump", file_s, "--seconds", "0.5"]);
    assert!(stdout.contains("request at period"), "{stdout}");
    assert!(
        stdout.contains("10000 samples at 20000 Hz, 0 lost"),
        "{stdout}"
    );
    let text_of_dump = std::fs::read_to_string(&file).unwrap();
    let mut lines = text_of_dump.lines();
    let header = pmsm_api::DumpSummary::from_header_line(lines.next().unwrap()).unwrap();
    assert_eq!(header.samples, 10_000);
    let periods: Vec<u64> = lines
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(periods.len(), 10_000);
    assert!(periods.windows(2).all(|p| p[0] + 1 == p[1]), "full rate");
    assert_eq!(*periods.last().unwrap(), header.trigger_period);
    let status = d.status();
    assert_eq!(
        status["flight_recorder"]["last_dump"]["path"].as_str(),
        Some(file_s)
    );
    assert_eq!(status["flight_recorder"]["ring_periods"], 50_000);

    let png = d.dir.join("flight.png");
    let stdout = d.ok(&["plot", file_s, "--out", png.to_str().unwrap()]);
    assert!(stdout.contains("wrote"), "{stdout}");
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG"), "a PNG");
    d.terminate();
}

#[test]
fn the_demo_checks_out_at_max_pace() {
    let out_dir = std::env::temp_dir().join(format!("pmsmctl-e2e-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out_dir);
    let out = Command::new(env!("CARGO_BIN_EXE_pmsmctl"))
        .args(["demo", "--pace", "max", "--lines", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    assert!(stdout.contains("demo: all 7 checks passed"), "{stdout}");
    assert!(
        stdout.contains("t=") && stdout.contains("state=running"),
        "{stdout}"
    );
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("metrics.json")).unwrap())
            .unwrap();
    assert!(
        metrics["speed_step"]["settling_ms"].as_f64().is_some(),
        "{metrics}"
    );
    assert!(
        metrics["load_step"]["recovery_ms"].as_f64().is_some(),
        "{metrics}"
    );
    for png in ["demo.png", "demo-start-up.png", "demo-load-step.png"] {
        let bytes = std::fs::read(out_dir.join(png)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{png}");
    }
    std::fs::remove_dir_all(&out_dir).unwrap();
}

#[test]
fn bad_command_lines_exit_2_with_a_message() {
    let ctl = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_pmsmctl"))
            .args(args)
            .output()
            .unwrap()
    };
    for (args, needle) in [
        (&["speed", "fast"][..], "'fast' is not a number"),
        (&["speed", "NaN"][..], "not a finite number"),
        (
            &["speed", "100", "--ramp", "-5"][..],
            "must be greater than 0",
        ),
        (&["speed", "100", "--band", "5"][..], "--wait"),
        (
            &["controller", "pid"][..],
            "unknown controller 'pid': use one of pi, p-eso, ftc-ftdo, ftc-ftdo-plus",
        ),
        (&["load"][..], "<NM>"),
        (&["load", "1", "--rise", "-1"][..], "must be 0 or more"),
        (&["record", "x.csv"][..], "--seconds"),
        (
            &["record", "x.csv", "--seconds", "1", "--fields", "rpm"][..],
            "unknown field 'rpm'",
        ),
        (&["warp"][..], "unrecognized subcommand 'warp'"),
        (
            &["demo", "--pace", "0"][..],
            "pace must be a positive number",
        ),
    ] {
        let out = ctl(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = text(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // --help succeeds for every verb and names the exit codes.
    for verb in [
        "speed",
        "load",
        "enable",
        "disable",
        "stop",
        "clear",
        "controller",
        "status",
        "monitor",
        "record",
        "plot",
        "step",
        "demo",
    ] {
        let out = ctl(&[verb, "--help"]);
        assert!(out.status.success(), "{verb} --help");
        assert!(
            text(&out.stdout).contains("3 cannot reach the daemon"),
            "{verb}"
        );
    }
}

#[test]
fn no_daemon_exits_3_naming_the_socket_and_how_to_start_one() {
    let socket = std::env::temp_dir().join(format!("pmsmctl-none-{}.sock", std::process::id()));
    for args in [
        &["status"][..],
        &["enable"],
        &["speed", "100", "--wait"],
        &["monitor"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_pmsmctl"))
            .arg("--socket")
            .arg(&socket)
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(3), "{args:?}");
        let err = text(&out.stderr);
        assert!(
            err.contains(&socket.display().to_string()) && err.contains("start it with `pmsmd`"),
            "{err}"
        );
    }
}
