//! `pmsmctl experiment paper --bus sim|IFACE`: the HIL path from the
//! command line.

mod common;

use common::{pmsmctl, scratch, stderr, stdout};
use serde_json::Value;
use std::collections::BTreeSet;

/// Keys of the report that are about the path the runs took, not about
/// the experiment: the wall-clock performance, and the runner's name. Every
/// other value must be the same whichever bus ran the experiment.
const PATH_KEYS: [&str; 2] = ["performance", "scenario.runner"];

/// Every value of `a` and `b` under `path` equal (numbers bit for bit as
/// JSON prints them), recursively, except the keys of `PATH_KEYS`; the
/// differences found, as `path: a != b`.
fn differences(path: &str, a: &Value, b: &Value, out: &mut Vec<String>) {
    if PATH_KEYS.contains(&path) {
        return;
    }
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for key in keys {
                let sub = if path.is_empty() {
                    key.clone()
                } else {
                    format!("{path}.{key}")
                };
                match (x.get(key), y.get(key)) {
                    (Some(u), Some(v)) => differences(&sub, u, v, out),
                    (u, v) => {
                        if !PATH_KEYS.contains(&sub.as_str()) {
                            out.push(format!("{sub}: {u:?} != {v:?}"));
                        }
                    }
                }
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                differences(&format!("{path}[{i}]"), u, v, out);
            }
        }
        _ if a == b => {}
        _ => out.push(format!("{path}: {a} != {b}")),
    }
}

fn read_json(p: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The default run (`--bus sim`, the full 4 x 8 sweep through the real-time
/// loop and the emulated drive, here on two workers, each with a drive and
/// a loop of its own) and the offline run (`--bus none`) give the same
/// report: every key, every value, but the path's own.
#[test]
fn bus_none_and_bus_sim_reports_agree_on_every_key_but_the_paths_own() {
    let dir = scratch("hil");
    let hil_json = dir.join("hil.json");
    let offline_json = dir.join("offline.json");
    let out = pmsmctl(&[
        "experiment",
        "paper",
        "--jobs",
        "2",
        "--json",
        hil_json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let stdout = stdout(&out);
    assert!(stdout.contains("hil-sim"), "{stdout}");
    // Every run's transport figures, whichever worker ran it.
    assert_eq!(stdout.matches("\nhil ").count(), 2 * 4 * 8, "{stdout}");
    assert!(stdout.contains("throughput"), "{stdout}");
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
    let (hil, offline) = (read_json(&hil_json), read_json(&offline_json));
    // The full sweep ran on both: 8 runs per controller and variant.
    for variant in ["controllers", "compensated"] {
        for (name, c) in offline[variant].as_object().unwrap() {
            assert_eq!(c["sweep_runs"], 8, "{variant}.{name}");
        }
    }
    assert_eq!(hil["scenario"]["runner"], "hil-sim");
    assert_eq!(offline["scenario"]["runner"], "offline");
    assert!(hil["performance"]["periods"].as_u64().unwrap() > 0);
    let mut found = Vec::new();
    differences("", &hil, &offline, &mut found);
    assert!(
        found.is_empty(),
        "--bus sim and --bus none differ:\n{}",
        found.join("\n")
    );
    // The comparison can fail: a changed metric is found.
    let mut changed = hil.clone();
    changed["controllers"]["pi"]["drop_rpm"] = serde_json::json!(0.0);
    let mut found = Vec::new();
    differences("", &changed, &offline, &mut found);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].starts_with("controllers.pi.drop_rpm"), "{found:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--sweep nominal` runs one load instant per controller on the bus,
/// and the emulator's trace holds exactly those runs, numbered in order:
/// with one trace file the runs go one after another, whatever `--jobs`
/// asks (and it says so).
#[test]
fn a_nominal_sweep_over_the_bus_writes_one_emulator_run_per_controller_and_variant() {
    let dir = scratch("hil-nominal");
    let json = dir.join("hil.json");
    let emu_trace = dir.join("emu.csv");
    let out = pmsmctl(&[
        "experiment",
        "paper",
        "--sweep",
        "nominal",
        "--jobs",
        "2",
        "--json",
        json.to_str().unwrap(),
        "--emu-trace",
        emu_trace.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let log = stderr(&out);
    assert!(
        log.contains("--jobs ignored, one worker: the runs are written one after another"),
        "{log}"
    );
    let report = read_json(&json);
    let controllers = report["controllers"].as_object().unwrap();
    for (name, c) in controllers {
        assert_eq!(c["sweep_runs"], 1, "{name}");
    }
    assert_eq!(
        report["scenario"]["load_sweep_offsets_s"],
        serde_json::json!([0.0])
    );
    // One run per controller and DTC variant in the emulator's trace,
    // 12 000 rows each.
    let csv = std::fs::read_to_string(&emu_trace).unwrap();
    assert_eq!(csv.lines().count(), 1 + 2 * controllers.len() * 12_000);
    let runs: Vec<&str> = csv
        .lines()
        .skip(1)
        .step_by(12_000)
        .map(|row| row.split(',').next().unwrap())
        .collect();
    assert_eq!(runs, ["0", "1", "2", "3", "4", "5", "6", "7"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_unknown_sweep_is_refused_with_the_choices() {
    let out = pmsmctl(&["experiment", "paper", "--sweep", "some"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("full or nominal"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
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

/// `--plant-substeps` reaches the plant of both paths: with 1 sub-step the
/// HIL path still gives the offline metrics exactly, the report states the
/// count, and the metrics are not those of the default 2.
#[test]
fn plant_substeps_reach_both_paths_and_the_report() {
    let dir = scratch("substeps");
    let run = |bus: &str, substeps: Option<&str>| -> serde_json::Value {
        let path = dir.join(format!("{bus}-{}.json", substeps.unwrap_or("default")));
        let mut args = vec![
            "experiment",
            "paper",
            "--sweep",
            "nominal",
            "--bus",
            bus,
            "--json",
            path.to_str().unwrap(),
        ];
        if let Some(n) = substeps {
            args.extend(["--plant-substeps", n]);
        }
        let out = pmsmctl(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        let table = String::from_utf8(out.stdout).unwrap();
        let want = match substeps {
            Some("1") => "(RK4, 1 sub-step a period)".to_string(),
            n => format!("(RK4, {} sub-steps a period)", n.unwrap_or("2")),
        };
        assert!(table.contains(&want), "{want} missing from\n{table}");
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
    };
    let offline = run("none", Some("1"));
    let hil = run("sim", Some("1"));
    let default = run("none", None);
    assert_eq!(offline["scenario"]["plant_substeps"], 1);
    assert_eq!(hil["scenario"]["plant_substeps"], 1);
    assert_eq!(default["scenario"]["plant_substeps"], 2);
    for variant in ["controllers", "compensated"] {
        assert_eq!(offline[variant], hil[variant], "{variant}: HIL != offline");
    }
    assert_ne!(
        offline["controllers"], default["controllers"],
        "1 sub-step gave the default's metrics: the option did not reach the plant"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
