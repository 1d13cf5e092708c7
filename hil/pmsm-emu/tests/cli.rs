//! The `pmsm-emu` binary on inputs that must not panic or vanish: each
//! gets one clear message and its exit status (2: a refused command line,
//! nothing ran; 1: the run failed; 0: done, or the reader closed stdout).

use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

fn emu(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pmsm-emu"))
        .args(args)
        .output()
        .expect("the pmsm-emu binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Refused up front: exit 2, a message mentioning `needle`, no panic, and
/// nothing on stdout (the run never began).
fn assert_refused(args: &[&str], needle: &str) {
    let o = emu(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    assert!(o.stdout.is_empty(), "{args:?} printed before refusing");
}

/// A fresh directory of this test's own.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pmsm-emu-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn durations_a_duration_cannot_hold_are_refused() {
    for d in ["1e20", "1e30", "inf", "nan", "-1", "0", "ten"] {
        assert_refused(&["--bus", "sim", &format!("--duration={d}")], "--duration");
    }
    assert_refused(&["--bus", "sim", "--duration", "-1"], "--duration");
}

#[test]
fn a_trace_capacity_beyond_the_bound_is_refused() {
    for rows in ["20000001", "99999999999999999999", "-3"] {
        assert_refused(
            &[
                "--bus",
                "sim",
                "--duration",
                "1",
                &format!("--trace-capacity={rows}"),
            ],
            "--trace-capacity",
        );
    }
}

#[test]
fn other_values_out_of_range_are_refused() {
    assert_refused(
        &["--bus", "sim", "--duration", "1", "--node", "16"],
        "--node",
    );
    assert_refused(
        &["--bus", "sim", "--duration", "1", "--bitrate=-5"],
        "--bitrate",
    );
    assert_refused(
        &["--bus", "sim", "--duration", "1", "--rt-priority", "0"],
        "rt_priority",
    );
    assert_refused(
        &["--bus", "sim", "--duration", "1", "--watchdog-periods", "0"],
        "watchdog_periods",
    );
    assert_refused(&["--bus", "sim"], "--bus sim needs");
}

#[test]
fn fault_injection_and_trip_levels_are_checked_up_front() {
    let sim = ["--bus", "sim", "--duration", "0.05"];
    let with = |extra: &[&'static str]| [&sim[..], extra].concat();
    assert_refused(&with(&["--inject-dc-bus", "100"]), "VOLTS@PERIOD+COUNT");
    assert_refused(&with(&["--inject-dc-bus", "100@5+0"]), "periods at least 1");
    assert_refused(&with(&["--inject-dc-bus", "nan@5+3"]), "volts");
    assert_refused(&with(&["--trip-current-a", "0"]), "max_current_a");
    assert_refused(
        &with(&["--trip-dc-bus-min-v", "500", "--trip-dc-bus-max-v", "400"]),
        "dc_bus_min_v",
    );
    assert_refused(
        &with(&["--timeout-reaction", "explode"]),
        "timeout-reaction",
    );
    // Accepted: a run with every flag set ends normally.
    let o = emu(&with(&[
        "--inject-dc-bus",
        "150@10+20",
        "--inject-over-current-at",
        "5",
        "--timeout-reaction",
        "brake",
        "--trip-over-speed-rpm",
        "5000",
    ]));
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn an_unwritable_trace_path_is_named_once_before_the_run() {
    let missing = scratch("unwritable").join("no-such-dir").join("t.csv");
    let path = missing.to_str().unwrap();
    assert_refused(&["--bus", "sim", "--duration", "30", "--trace", path], path);
    let err = stderr(&emu(&["--bus", "sim", "--duration", "30", "--trace", path]));
    assert_eq!(err.matches(path).count(), 1, "{err}");
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
}

#[test]
fn a_directory_as_trace_is_refused_and_nothing_is_left_behind() {
    let dir = scratch("dir");
    let target = dir.join("trace-dir");
    std::fs::create_dir(&target).unwrap();
    let path = target.to_str().unwrap();
    assert_refused(
        &["--bus", "sim", "--duration", "1", "--trace", path],
        "is a directory",
    );
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, ["trace-dir"], "stray files next to the directory");
    assert_eq!(std::fs::read_dir(&target).unwrap().count(), 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_closed_stdout_ends_the_program_quietly() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_pmsm-emu"))
        .args(["--bus", "sim", "--duration", "0.3"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away (as `| head` does once it has its lines).
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(o.status.success(), "{:?}: {err}", o.status);
    assert!(err.is_empty(), "{err}");
}

#[test]
fn an_interface_that_is_not_can_is_named_so() {
    let o = emu(&["--bus", "lo", "--periods", "1"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("`lo` is not a CAN interface"), "{err}");
    assert!(!err.contains("type vcan &&"), "{err}");
}

#[test]
fn a_run_writes_its_trace_and_exits_zero() {
    let dir = scratch("ok");
    let trace = dir.join("t.csv");
    let o = emu(&[
        "--bus",
        "sim",
        "--duration",
        "0.1",
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let runs = pmsm_emu::trace::read_runs_csv(&trace).unwrap();
    assert!(runs.is_empty(), "nobody sent a Command");
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        1,
        "only the trace"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_garbled_inject_spec_is_refused_with_the_parsers_message() {
    let sim = ["--bus", "sim", "--duration", "0.05"];
    let with = |spec: &'static str| [&sim[..], &["--inject", spec]].concat();
    assert_refused(&with("loss=0.1"), "unknown key `loss`");
    assert_refused(&with("drop=2"), "probability 2 is outside [0, 1]");
    assert_refused(&with("drop=x"), "`x` is not a probability");
    assert_refused(&with("drop=0.1,drop=0.2"), "key `drop` given twice");
    assert_refused(&with("delay=0.1@3"), "needs a unit");
    assert_refused(&with("silence=10"), "expected FROM+COUNT");
    assert_refused(&with("flood=1000"), "at most 64");
    assert_refused(&with(""), "empty fault spec");
}

#[test]
fn an_inject_spec_faults_the_frames_the_drive_sends() {
    // Free-running, the drive sends its slow frames on its own: each one
    // is followed by two foreign frames, and about half are dropped.
    let o = emu(&[
        "--bus",
        "sim",
        "--mode",
        "free-running",
        "--duration",
        "0.3",
        "--inject",
        "drop=0.5,flood=2,seed=3",
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        out.contains("injecting frame faults drop=0.5,flood=2,seed=3"),
        "{out}"
    );
    let count = |field: &str| -> u64 {
        let at = out.find(&format!("{field}: ")).expect(field) + field.len() + 2;
        out[at..]
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .and_then(|n| n.parse().ok())
            .expect("a count")
    };
    let flood = count("fault_flood_frames");
    let drops = count("fault_drops");
    assert!(drops >= 1, "{out}");
    assert_eq!(flood, 2 * (drops + count("frames_sent") - flood), "{out}");
}

/// Starts the binary on the in-process bus (no CAN needed) for ten
/// minutes, waits until it serves (its first line out: the signal handlers
/// are installed before it), sends `signal`, and returns what it left.
fn stopped_by(signal: i32, name: &str) -> (Output, PathBuf) {
    use std::io::BufRead;
    let dir = scratch(&format!("signal-{name}"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_pmsm-emu"))
        .args(["--bus", "sim", "--duration", "600", "--trace-dir"])
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the pmsm-emu binary runs");
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    stdout.read_line(&mut first).unwrap();
    assert!(first.starts_with("pmsm-emu: bus load"), "{first}");
    let pid = i32::try_from(child.id()).unwrap();
    // SAFETY: kill(2) on the child this test started and has not reaped.
    assert_eq!(unsafe { libc::kill(pid, signal) }, 0);
    let mut rest = Vec::new();
    std::io::Read::read_to_end(&mut stdout, &mut rest).unwrap();
    let mut o = child.wait_with_output().unwrap();
    o.stdout = [first.into_bytes(), rest].concat();
    (o, dir)
}

#[test]
fn sigterm_and_sigint_stop_it_cleanly_with_its_final_counts() {
    for (signal, name) in [(libc::SIGTERM, "SIGTERM"), (libc::SIGINT, "SIGINT")] {
        let (o, dir) = stopped_by(signal, name);
        let err = stderr(&o);
        let out = String::from_utf8_lossy(&o.stdout);
        assert_eq!(o.status.code(), Some(0), "{name}: {err}");
        assert!(
            err.contains(&format!(
                "pmsm-emu: stopped by {name}: 0 commands, 0 frames sent"
            )),
            "{name}: {err}"
        );
        assert!(
            err.contains("0 runs") && err.contains("no run was open"),
            "{err}"
        );
        assert!(
            !err.contains("panicked") && !err.contains("error:"),
            "{err}"
        );
        // The summary of any end, on stdout, after the signal too.
        assert!(out.contains("pmsm-emu: 0 commands, 0 runs"), "{out}");
        // Nothing half-written left in the trace directory.
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
