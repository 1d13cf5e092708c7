//! `pmsmctl experiment paper --bus sim|IFACE`: the HIL path from the
//! command line.

mod common;

use common::{pmsmctl, scratch, stderr, stdout};

#[test]
fn sim_is_the_default_and_keeps_the_json_keys_of_the_offline_run() {
    let dir = scratch("hil");
    let hil_json = dir.join("hil.json");
    let offline_json = dir.join("offline.json");
    let emu_trace = dir.join("emu.csv");
    let out = pmsmctl(&[
        "experiment",
        "paper",
        "--json",
        hil_json.to_str().unwrap(),
        "--emu-trace",
        emu_trace.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let stdout = stdout(&out);
    assert!(stdout.contains("hil-sim"), "{stdout}");
    assert!(stdout.contains("throughput"), "{stdout}");
    assert!(stdout.contains("sweep runs offline only"), "{stdout}");
    // The budget of the bus in use, once: the in-process bus has no bit
    // rate, so nothing to warn about.
    let log = stderr(&out);
    assert_eq!(
        log.matches("in-process bus (no bit rate)").count(),
        1,
        "{log}"
    );
    assert!(!log.contains("WARN"), "{log}");
    assert!(!log.contains("OVER 100 %"), "{log}");

    let out = pmsmctl(&[
        "experiment",
        "paper",
        "--bus",
        "none",
        "--json",
        offline_json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let read = |p: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let (hil, offline) = (read(&hil_json), read(&offline_json));
    let keys =
        |v: &serde_json::Value| -> Vec<String> { v.as_object().unwrap().keys().cloned().collect() };
    assert_eq!(keys(&hil), keys(&offline));
    for (name, c) in offline["controllers"].as_object().unwrap() {
        assert_eq!(keys(&hil["controllers"][name]), keys(c), "{name}");
    }
    for (name, c) in offline["compensated"].as_object().unwrap() {
        assert_eq!(keys(&hil["compensated"][name]), keys(c), "{name}");
    }
    // One run per controller and DTC variant in the emulator's trace,
    // 12 000 rows each.
    let csv = std::fs::read_to_string(&emu_trace).unwrap();
    let controllers = offline["controllers"].as_object().unwrap().len();
    assert_eq!(csv.lines().count(), 1 + 2 * controllers * 12_000);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn interface_needs_the_emulator_trace_and_says_why() {
    let out = pmsmctl(&["experiment", "paper", "--bus", "vcan0"]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(err.contains("--emu-trace"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn each_bus_takes_its_own_trace_option_and_says_which() {
    // An interface reads a directory of run files, not one trace file.
    let out = pmsmctl(&[
        "experiment",
        "paper",
        "--bus",
        "vcan0",
        "--emu-trace",
        "emu.csv",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(err.contains("--emu-trace-dir DIR"), "{err}");
    assert!(err.contains("--trace-dir DIR"), "{err}");
    // The in-process buses write one file; a directory is refused.
    let out = pmsmctl(&["experiment", "paper", "--emu-trace-dir", "runs"]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(err.contains("--emu-trace PATH"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
