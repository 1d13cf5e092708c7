//! `--inject` / `drive.inject`: frame faults on the embedded drive's sends.
//! A garbled spec, or one without the embedded drive, is refused before
//! anything starts; with 1 % of the drive's frames lost the speed loop
//! keeps control and the status counts the losses.

mod common;

use common::*;
use pmsm_api::Action;
use pmsmd::{Daemon, InjectSpec, Pace};
use std::process::Command;

fn pmsmd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pmsmd"))
}

/// Refused: exit 2, one line of stderr containing `needle`, no panic.
fn assert_refused(args: &[&str], needle: &str) {
    let out = pmsmd().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    assert!(out.stdout.is_empty(), "{args:?}");
}

#[test]
fn a_garbled_or_misplaced_inject_spec_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("s.sock").display().to_string();
    let with = |extra: &[&'static str]| -> Vec<String> {
        let mut v = vec!["--socket".to_string(), sock.clone()];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    for (args, needle) in [
        (with(&["--inject", "loss=0.1"]), "unknown key `loss`"),
        (
            with(&["--inject", "drop=1.5"]),
            "probability 1.5 is outside [0, 1]",
        ),
        (with(&["--inject", "drop=0.1,drop=0.2"]), "given twice"),
        (with(&["--inject", "delay=0.1@2"]), "needs a unit"),
        (
            with(&["--can", "vcan0", "--inject", "drop=0.01"]),
            "config key drive.inject: fault injection needs the embedded drive",
        ),
        (
            with(&["--set", "drive.inject=\"seed=x\""]),
            "`x` is not an unsigned 64-bit seed",
        ),
    ] {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_refused(&args, needle);
    }
    let file = dir.path().join("c.toml");
    std::fs::write(&file, "[drive]\ninject = \"flood=100\"\n").unwrap();
    assert_refused(&["--config", file.to_str().unwrap()], "at most 64");
    assert!(!dir.path().join("s.sock").exists(), "nothing listened");
}

#[test]
fn the_embedded_drive_keeps_control_under_one_percent_loss_and_status_counts_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = config(dir.path(), Pace::Max);
    config.drive.inject = Some(InjectSpec("drop=0.01,seed=5".parse().unwrap()));
    let daemon = Daemon::start(config).expect("daemon starts");
    let path = daemon.socket_path().to_path_buf();
    let mut c = client(&path);
    let enabled = c.request(Action::Enable).unwrap();
    assert!(enabled.ok, "{enabled:?}");
    let enabled_at = enabled
        .body
        .applied_period
        .expect("the loop says when it applied the enable");
    let reply = c
        .request(Action::Speed {
            rpm: 1000.0,
            ramp_rpm_s: None,
        })
        .unwrap();
    assert!(reply.ok, "{reply:?}");
    let mut sub = client(&path).subscribe(1000.0, None).unwrap();
    // 200 ms of loop time in a band of +-20 rpm.
    let (_, seen) = wait_until(&mut sub, 20_000, 200, |w| in_band(w, 1000.0, 20.0))
        .expect("the speed reaches 1000 rpm +- 20 and stays");
    // The stream may begin with windows of periods before the enable,
    // still on their way through the telemetry chain when the subscription
    // started (on a loaded host the fan-out lags the loop): from the
    // enable on, the drive runs in every window.
    let odd: Vec<_> = seen
        .iter()
        .filter(|w| w.period > enabled_at && w.state != "running")
        .map(|w| (w.period, w.state.as_str(), w.fault_code))
        .collect();
    assert!(
        odd.is_empty(),
        "windows after the enable (period {enabled_at}) not running: {odd:?}"
    );
    assert!(seen.iter().any(|w| w.period > enabled_at));
    let st = c.status().unwrap();
    assert_eq!(st.state, "running", "{st:?}");
    let l = &st.loop_status;
    // About 1 % of the periods' Feedbacks (a loaded host adds late ones).
    assert!(l.periods > 4000, "{l:?}");
    assert!(l.lost_feedback * 200 >= l.periods, "{l:?}");
    println!(
        "drop=0.01: {} periods, {} Feedbacks lost, {} late, in band",
        l.periods, l.lost_feedback, l.late_feedback
    );
    daemon.shutdown().unwrap();
}
