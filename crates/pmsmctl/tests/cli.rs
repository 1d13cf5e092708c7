//! `pmsmctl experiment paper` end to end: the real binary, the full
//! scenario (fast enough in a debug build: a few seconds).

mod common;

use common::{pmsmctl, scratch, stderr};
use std::path::Path;

fn is_png(path: &Path) -> bool {
    std::fs::read(path).is_ok_and(|b| b.len() > 1000 && b.starts_with(b"\x89PNG\r\n\x1a\n"))
}

#[test]
fn paper_run_writes_table_json_and_plots() {
    let dir = scratch("paper");
    let json_path = dir.join("paper.json");
    let plots = dir.join("plots");
    let out = pmsmctl(&[
        "experiment",
        "paper",
        "--json",
        json_path.to_str().unwrap(),
        "--plots",
        plots.to_str().unwrap(),
        "--bus",
        "none",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));

    let table = String::from_utf8(out.stdout).unwrap();
    for needle in [
        "PI",
        "P+ESO",
        "FTC+FTDO",
        "settling [ms]",
        "drop [rpm] mean",
        "flux reference check",
    ] {
        assert!(table.contains(needle), "{needle} missing from\n{table}");
    }

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    for key in ["pi", "p-eso", "ftc-ftdo"] {
        let c = &report["controllers"][key];
        for metric in [
            "overshoot_pct",
            "ripple_rpm",
            "drop_rpm",
            "drop_rpm_min",
            "drop_rpm_max",
        ] {
            let v = c[metric].as_f64().unwrap_or(f64::NAN);
            assert!(v.is_finite(), "{key}.{metric} = {}", c[metric]);
        }
        assert!(c["drop_rpm_min"].as_f64() <= c["drop_rpm"].as_f64());
        assert!(c["drop_rpm"].as_f64() <= c["drop_rpm_max"].as_f64());
        assert_eq!(c["sweep_runs"], 8);
        // A time is a number exactly when its flag says the event happened.
        for (metric, flag) in [("settling_ms", "settled"), ("recovery_ms", "recovered")] {
            let happened = c[flag].as_bool().unwrap();
            assert_eq!(
                c[metric].as_f64().is_some_and(f64::is_finite),
                happened,
                "{key}.{metric}"
            );
        }
    }
    for key in ["settling_ms_min", "drop_rpm_min"] {
        let v = report["limits"][key].as_f64().unwrap();
        assert!(v.is_finite() && v > 0.0, "limits.{key} = {v}");
    }
    // The delay-compensated DTC: the same controllers and sweep.
    for key in ["pi", "p-eso", "ftc-ftdo", "ftc-ftdo-plus"] {
        let c = &report["compensated"][key];
        assert!(c["drop_rpm"].as_f64().is_some_and(f64::is_finite), "{key}");
        assert_eq!(c["sweep_runs"], 8);
    }
    // Two variants of 4 controllers x 8 load instants x 12 000 periods.
    let p = &report["performance"];
    assert_eq!(p["periods"], 2 * 4 * 8 * 12_000);
    for key in [
        "wall_s",
        "throughput_x",
        "throughput_x_median",
        "ns_per_period",
    ] {
        assert!(
            p[key].as_f64().is_some_and(|v| v.is_finite() && v > 0.0),
            "{key}"
        );
    }
    let (slowest, median) = (
        p["throughput_x"].as_f64(),
        p["throughput_x_median"].as_f64(),
    );
    assert!(slowest <= median, "{slowest:?} {median:?}");
    assert!(table.contains("delay-compensated DTC") && table.contains("performance:"));
    assert_eq!(report["scenario"]["samples"], 12_000);
    assert_eq!(report["scenario"]["torque_limit_nm"], 4.0);
    assert_eq!(report["scenario"]["plant_substeps"], 2);

    assert!(is_png(&plots.join("speed.png")));
    assert!(is_png(&plots.join("torque.png")));
    assert!(is_png(&plots.join("speed-compensated.png")));
    assert!(is_png(&plots.join("torque-compensated.png")));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unwritable_json_path_fails_cleanly_before_running() {
    let dir = scratch("badjson");
    let missing = dir.join("no-such-dir").join("out.json");
    let out = pmsmctl(&["experiment", "paper", "--json", missing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.starts_with("error: ") && err.contains("does not exist"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "ran anyway");

    let out = pmsmctl(&["experiment", "paper", "--json", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("is a directory"), "{}", stderr(&out));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_file_as_plot_directory_fails_cleanly() {
    let dir = scratch("badplots");
    let file = dir.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let out = pmsmctl(&["experiment", "paper", "--plots", file.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains("cannot create plot directory") && !err.contains("panicked"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unknown_bus_is_refused_with_a_message() {
    let out = pmsmctl(&["experiment", "paper", "--bus", "can/0"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("unsupported bus 'can/0'"), "{err}");
    let out = pmsmctl(&["experiment", "paper", "--jobs", "0"]);
    assert_eq!(out.status.code(), Some(2));
    let out = pmsmctl(&["experiment", "paper", "--actuation-delay", "3"]);
    assert_eq!(out.status.code(), Some(2));
    for n in ["0", "4097", "two"] {
        let out = pmsmctl(&["experiment", "paper", "--plant-substeps", n]);
        assert_eq!(out.status.code(), Some(2), "--plant-substeps {n}");
    }
    // A drive on an interface integrates with its own settings: refused
    // before any interface is opened or any run made.
    let out = pmsmctl(&[
        "experiment",
        "paper",
        "--bus",
        "vcan0",
        "--plant-substeps",
        "4",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains("--plant-substeps sets the plant of this process"),
        "{err}"
    );
}

/// A fault dump as pmsmd writes one: header line, columns, rows, a gap.
fn fault_dump_text(header_json: &str) -> String {
    let mut text = format!("# flight-recorder {header_json}\n");
    text.push_str(
        "period,t_s,state,fault_code,speed_rpm,speed_ref_rpm,te_nm,te_ref_nm,psi_wb,\
         disturbance_rad_s2,i_a_a,i_b_a,vector,dc_bus_v,load_nm,wake_latency_us,feedback_lost\n",
    );
    for k in 1000u64..1400 {
        if k == 1100 {
            text.push_str("# lost 3 samples here\n");
        }
        let (state, code) = if k >= 1300 {
            ("fault", 4)
        } else {
            ("running", 0)
        };
        let speed = 1000.0 - (k as f64 - 1000.0) * 0.1;
        text.push_str(&format!(
            "{k},{},{state},{code},{speed},1000,1.5,1.6,0.3,12.5,3.2,-1.1,3,311,1.5,4.2,0\n",
            k as f64 * 50e-6
        ));
    }
    text
}

#[test]
fn a_fault_dump_plots_with_its_trigger_and_a_broken_header_is_an_error() {
    let dir = scratch("dumpplot");
    let dump = dir.join("flight.csv");
    let header = r#"{"path":"flight.csv","trigger":{"kind":"fault","code":4,"name":"heartbeat-lost"},"sample_rate_hz":20000.0,"trigger_period":1300,"trigger_t_s":0.065,"before_s":0.015,"after_s":0.005,"first_period":1000,"last_period":1399,"samples":397,"lost":3,"lost_overwritten":3,"lost_torn":0,"lost_not_written":0,"periods_not_run":0,"periods_before_start":0}"#;
    std::fs::write(&dump, fault_dump_text(header)).unwrap();
    let out = pmsmctl(&["plot", dump.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(is_png(&dir.join("flight.png")));

    let broken = dir.join("broken.csv");
    std::fs::write(&broken, fault_dump_text(r#"{"path":"flight.csv","#)).unwrap();
    let out = pmsmctl(&["plot", broken.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains("flight-recorder header") && !err.contains("panicked"),
        "{err}"
    );
    assert!(!dir.join("broken.png").exists());
}
