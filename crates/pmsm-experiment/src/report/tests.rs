use super::*;
use crate::experiment::SweepRun;
use crate::metrics::SpeedMetrics;
use crate::trace::Trace;

fn metrics(drop_rpm: f64, recovery_ms: Option<f64>) -> SpeedMetrics {
    SpeedMetrics {
        settling_ms: Some(15.0),
        overshoot_pct: 0.5,
        ripple_rpm: 6.0,
        drop_rpm,
        recovery_ms,
    }
}

fn outcome(kind: ControllerKind, drops: &[f64], recoveries: &[Option<f64>]) -> ControllerOutcome {
    let sweep: Vec<SweepRun> = drops
        .iter()
        .zip(recoveries)
        .enumerate()
        .map(|(j, (&d, &r))| SweepRun {
            load_step_at_s: 0.3 + j as f64 * 1e-5,
            metrics: metrics(d, r),
            periods: 12_000,
            wall_s: 0.01 * (j + 1) as f64,
        })
        .collect();
    let trace = Trace {
        torque_ref_nm: vec![1.0, -3.5, 2.0],
        ..Trace::default()
    };
    ControllerOutcome {
        controller: kind,
        nominal_trace: trace,
        nominal: sweep[0].metrics,
        sweep,
    }
}

fn limits() -> PhysicalLimits {
    PhysicalLimits {
        settling_ms_min: 13.0,
        drop_rpm_min: 25.0,
        drop_rpm_min_by_detection_delay: [25.0, 30.0, 35.0],
        flux: FluxCheck {
            psi_r_wb: 0.084,
            torque_at_psi_r_nm: 1.63,
            torque_limit_nm: 4.0,
            psi_r_sufficient: false,
            dtc_flux_reference: "MTPA".into(),
            flux_ref_at_torque_limit_wb: 0.223,
            torque_at_flux_ref_nm: 4.3,
            sufficient: true,
            flux_for_torque_limit_mtpa_wb: 0.223,
        },
        assumptions: vec!["ideal torque source at the limit".into()],
    }
}

fn report() -> ExperimentReport {
    let outcomes = [
        outcome(
            ControllerKind::Pi,
            &[30.0, 40.0, 50.0],
            &[Some(10.0), Some(12.0), Some(11.0)],
        ),
        outcome(
            ControllerKind::FtcFtdo,
            &[26.0, 28.0, 27.0],
            &[None, Some(5.0), Some(6.0)],
        ),
    ];
    ExperimentReport::new(
        &ExperimentPlan::paper(),
        &outcomes,
        limits(),
        "offline",
        Some(2),
    )
}

#[test]
fn sweep_statistics_and_flags() {
    let r = report();
    let pi = &r.controllers["pi"];
    assert_eq!(
        (pi.drop_rpm, pi.drop_rpm_min, pi.drop_rpm_max),
        (40.0, 30.0, 50.0)
    );
    assert_eq!(pi.drop_rpm_nominal, 30.0);
    assert_eq!(
        (pi.recovery_ms_min, pi.recovery_ms_max),
        (Some(10.0), Some(12.0))
    );
    assert!(pi.recovered && pi.settled);
    assert_eq!(pi.torque_ref_max_abs_nm, 3.5);
    let ftc = &r.controllers["ftc-ftdo"];
    assert_eq!(ftc.recovery_ms, None);
    assert!(!ftc.recovered);
    // One run of the sweep never recovered: no maximum to report.
    assert_eq!(
        (ftc.recovery_ms_min, ftc.recovery_ms_max),
        (Some(5.0), None)
    );
}

#[test]
fn json_has_the_agreed_shape() {
    let value: serde_json::Value = serde_json::from_str(&report().to_json().unwrap()).unwrap();
    for key in ["controllers", "limits", "scenario", "paper"] {
        assert!(value.get(key).is_some(), "{key}");
    }
    let pi = &value["controllers"]["pi"];
    for key in [
        "settling_ms",
        "overshoot_pct",
        "ripple_rpm",
        "drop_rpm",
        "recovery_ms",
        "drop_rpm_min",
        "drop_rpm_max",
    ] {
        assert!(pi[key].is_f64(), "{key}");
    }
    assert!(value["controllers"]["ftc-ftdo"]["recovery_ms"].is_null());
    assert_eq!(value["limits"]["settling_ms_min"], 13.0);
    assert_eq!(value["scenario"]["samples"], 12_000);
    assert_eq!(value["paper"]["pi"]["drop_rpm"], 76.0);
}

#[test]
fn table_marks_paper_figures_beyond_the_limit() {
    let table = report().render_table();
    // FTC+FTDO: 12 ms < 13 ms and 20 rpm < 25 rpm; PI's 41 ms and 76 rpm are not.
    assert!(table.contains("12.0*"), "{table}");
    assert!(table.contains("20.0*"), "{table}");
    assert!(table.contains("41.0 "), "{table}");
    assert!(!table.contains("41.0*"), "{table}");
    assert!(table.contains("below the physical limit"), "{table}");
    assert!(table.contains("never"), "{table}");
    assert!(table.contains("30..50"), "{table}");
    assert!(
        table.contains("flux reference") && table.contains("OK"),
        "{table}"
    );
    assert!(
        table.contains(">= 13.0") && table.contains(">= 25.0"),
        "{table}"
    );
}

#[test]
fn performance_counts_every_run_and_takes_the_slowest_throughput() {
    let outcomes = [
        outcome(ControllerKind::Pi, &[30.0, 40.0], &[Some(5.0), Some(6.0)]),
        outcome(ControllerKind::FtcFtdo, &[20.0], &[Some(4.0)]),
    ];
    let compensated = [outcome(ControllerKind::Pi, &[30.0], &[Some(5.0)])];
    let p = PerformanceReport::of_runs(0.5, 50e-6, &[&outcomes, &compensated]);
    assert_eq!(p.periods, 4 * 12_000);
    assert_eq!(p.wall_s, 0.5);
    // Runs of 0.6 s simulated took 0.01, 0.02, 0.01, 0.01 s: the slowest 30x.
    assert!((p.throughput_x - 30.0).abs() < 1e-9, "{}", p.throughput_x);
    // ... and the median of 30, 60, 60, 60 is 60.
    assert!(
        (p.throughput_x_median - 60.0).abs() < 1e-9,
        "{}",
        p.throughput_x_median
    );
    assert!((p.ns_per_period - 0.05 / 48_000.0 * 1e9).abs() < 1e-6);
    let r = report().with_compensated(&compensated).with_performance(p);
    let table = r.render_table();
    assert!(table.contains("delay-compensated DTC"), "{table}");
    assert!(table.contains("classic DTC"), "{table}");
    assert!(
        table.contains("30.0x real time, median run at 60.0x"),
        "{table}"
    );
    let json: serde_json::Value = serde_json::from_str(&r.to_json().unwrap()).unwrap();
    assert_eq!(json["performance"]["periods"], 48_000);
    assert_eq!(json["performance"]["throughput_x_median"], 60.0);
    assert!(json["compensated"]["pi"]["drop_rpm"].is_number());
    // Without them, neither key appears.
    let plain: serde_json::Value = serde_json::from_str(&report().to_json().unwrap()).unwrap();
    assert!(plain.get("performance").is_none() && plain.get("compensated").is_none());
}
