//! The speed-loop tuning sweep, kept so a reader can reproduce the chosen
//! gains (docs/control.md, "Tuning").
//!
//! ```sh
//! cargo run --release -p pmsm-experiment --example tune -- [GRID ...]
//! ```
//!
//! GRID is one or more of `bandwidth`, `multiple`, `estimator`, `joint`,
//! `wide`, `plus`, `ftc`, `limits`, `delay` (default: all). Every line is one closed-loop run of the paper's
//! scenario on the plant (the same runner as `pmsmctl experiment paper`),
//! with the drop taken as the mean over three load instants.
//!
//! The fair method: every controller is designed for the same linear loop
//! bandwidth `wc` (rad/s), its disturbance estimator for the same multiple
//! `m` of it; see `pmsm_control::speed::design`.

use pmsm_control::speed::design::{self, LoopDesign};
use pmsm_control::{ActuationDelay, FtcFtdoPlusConfig, ReferenceShaperConfig, SpeedGains};
use pmsm_experiment::offline::{ClosedLoopConfig, OfflineRunner};
use pmsm_experiment::{ClosedLoopRunner, ControllerKind, LoadSweep, Scenario, SpeedMetrics};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// One grid point: what it varies, and the run it stands for.
struct Point {
    label: String,
    kind: ControllerKind,
    config: ClosedLoopConfig,
}

/// Metrics of one grid point: nominal run plus the drop over the sweep.
struct Row {
    nominal: SpeedMetrics,
    drop_mean_rpm: f64,
    torque_max_nm: f64,
}

fn evaluate(point: &Point) -> Result<Row, String> {
    let scenario = Scenario::paper();
    let sweep = LoadSweep::evenly(scenario.sample_period_s, 3, 0.9);
    let mut runner = OfflineRunner::new(point.config);
    let mut nominal = None;
    let mut drops = Vec::new();
    let mut torque_max_nm: f64 = 0.0;
    for offset in &sweep.offsets_s {
        let s = scenario.with_load_step_at(scenario.load_step_at_s + offset);
        let trace = runner
            .run(&s, point.kind, &|_| {})
            .map_err(|e| e.to_string())?;
        let m = SpeedMetrics::of_trace(&trace, &s).map_err(|e| e.to_string())?;
        torque_max_nm = trace
            .torque_ref_nm
            .iter()
            .fold(torque_max_nm, |a, t| a.max(t.abs()));
        drops.push(m.drop_rpm);
        nominal.get_or_insert(m);
    }
    Ok(Row {
        nominal: nominal.ok_or("empty sweep")?,
        drop_mean_rpm: drops.iter().sum::<f64>() / drops.len() as f64,
        torque_max_nm,
    })
}

fn run_grid(title: &str, points: Vec<Point>) {
    println!("\n== {title}");
    println!(
        "{:<44} {:>9} {:>8} {:>8} {:>8} {:>9} {:>7}",
        "point", "settle ms", "over %", "rip rpm", "drop rpm", "recov ms", "|T*|max"
    );
    let rows: Mutex<Vec<Option<Result<Row, String>>>> =
        Mutex::new((0..points.len()).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    std::thread::scope(|scope| {
        for _ in 0..workers.min(points.len()) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(point) = points.get(i) else { return };
                let row = evaluate(point);
                rows.lock().unwrap_or_else(|p| p.into_inner())[i] = Some(row);
            });
        }
    });
    let rows = rows.into_inner().unwrap_or_else(|p| p.into_inner());
    let opt = |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{v:.2}"));
    for (point, row) in points.iter().zip(rows) {
        match row {
            Some(Ok(r)) => println!(
                "{:<44} {:>9} {:>8.2} {:>8.1} {:>8.1} {:>9} {:>7.2}",
                point.label,
                opt(r.nominal.settling_ms),
                r.nominal.overshoot_pct,
                r.nominal.ripple_rpm,
                r.drop_mean_rpm,
                opt(r.nominal.recovery_ms),
                r.torque_max_nm
            ),
            Some(Err(e)) => println!("{:<44} error: {e}", point.label),
            None => println!("{:<44} not run", point.label),
        }
    }
}

/// The three paper controllers designed from one `LoopDesign`.
fn paper_points(tag: &str, d: LoopDesign, base: ClosedLoopConfig) -> Vec<Point> {
    let config = ClosedLoopConfig {
        speed: SpeedGains {
            pi: design::pi(&d),
            p_eso: design::p_eso(&d),
            ftc_ftdo: design::ftc_ftdo(&d),
            ..base.speed
        },
        ..base
    };
    [
        ControllerKind::Pi,
        ControllerKind::PEso,
        ControllerKind::FtcFtdo,
    ]
    .into_iter()
    .map(|kind| Point {
        label: format!("{:<9} {tag}", kind.key()),
        kind,
        config,
    })
    .collect()
}

fn with_estimator(bandwidth_rad_s: f64) -> ClosedLoopConfig {
    let mut c = ClosedLoopConfig::paper();
    c.drive.speed_estimator_bandwidth_rad_s = bandwidth_rad_s;
    c
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let wanted = |g: &str| args.is_empty() || args.iter().any(|a| a == g);
    let tuned = LoopDesign::TUNED;
    let base = ClosedLoopConfig::paper();

    if wanted("delay") {
        // The actuation delay and the DTC's delay compensation, every
        // controller at its tuned gains (docs/control.md, "Timing").
        let mut points = Vec::new();
        for (delay, comp) in [
            (ActuationDelay::OneSample, false),
            (ActuationDelay::OneSample, true),
            (ActuationDelay::TwoSample, false),
            (ActuationDelay::TwoSample, true),
        ] {
            let mut config = ClosedLoopConfig::paper_with_delay(delay);
            config.drive.dtc.delay_compensation = comp;
            for kind in ControllerKind::ALL {
                points.push(Point {
                    label: format!(
                        "{:<11} delay {} comp {}",
                        kind.key(),
                        delay.periods(),
                        if comp { "on" } else { "off" }
                    ),
                    kind,
                    config,
                });
            }
        }
        run_grid("actuation delay x delay compensation", points);
    }

    if wanted("limits") {
        // How the drop bound grows when the load is noticed later: the
        // speed loop sees the load only through the encoder angle.
        let s = Scenario::paper();
        let p = base.plant;
        println!("\n== drop bound vs detection delay (pmsm_plant::limits)");
        for delay in 0..=6 {
            match pmsm_plant::limits::load_step_drop_bound(
                &p.motor,
                p.dc_bus_v,
                s.torque_limit_nm,
                pmsm_core::units::rpm_to_rad_s(s.speed_ref_rpm),
                s.load_torque_nm,
                s.sample_period_s,
                delay,
            ) {
                Ok(b) => println!(
                    "detection delay {delay} samples: drop >= {:.1} rpm",
                    b.drop_rpm
                ),
                Err(e) => println!("detection delay {delay}: {e}"),
            }
        }
    }
    if wanted("bandwidth") {
        let mut points = Vec::new();
        for wc in [150.0, 250.0, 400.0, 600.0, 800.0] {
            let d = LoopDesign {
                bandwidth_rad_s: wc,
                ..tuned
            };
            points.extend(paper_points(&format!("wc {wc:>4}"), d, base));
        }
        run_grid(
            "same loop bandwidth wc for all (observer multiple as tuned)",
            points,
        );
    }
    if wanted("multiple") {
        let mut points = Vec::new();
        for m in [2.0, 3.0, 5.0, 8.0] {
            let d = LoopDesign {
                observer_multiple: m,
                ..tuned
            };
            points.extend(
                paper_points(&format!("m {m:>3}"), d, base)
                    .into_iter()
                    .filter(|p| p.kind != ControllerKind::Pi),
            );
        }
        run_grid("observer at m * wc (wc as tuned)", points);
    }
    if wanted("estimator") {
        let mut points = Vec::new();
        for wb in [1000.0, 2000.0, 3000.0, 5000.0] {
            points.extend(paper_points(
                &format!("est {wb:>5}"),
                tuned,
                with_estimator(wb),
            ));
        }
        run_grid("shared speed-estimator bandwidth [rad/s]", points);
    }
    if wanted("joint") {
        let mut points = Vec::new();
        for est in [2000.0, 4000.0] {
            for wc in [400.0, 600.0, 800.0] {
                for m in [5.0, 8.0, 12.0] {
                    let d = LoopDesign {
                        bandwidth_rad_s: wc,
                        observer_multiple: m,
                        ..tuned
                    };
                    points.extend(
                        paper_points(
                            &format!("est {est:>4} wc {wc:>4} m {m:>2}"),
                            d,
                            with_estimator(est),
                        )
                        .into_iter()
                        .filter(|p| p.kind != ControllerKind::Pi),
                    );
                }
            }
        }
        run_grid("estimator x wc x m", points);
    }
    if wanted("wide") {
        let mut points = Vec::new();
        for wc in [600.0, 800.0, 1000.0, 1300.0, 1600.0] {
            for comp in [false, true] {
                let d = LoopDesign {
                    bandwidth_rad_s: wc,
                    ..tuned
                };
                let mut base = ClosedLoopConfig::paper();
                base.drive.dtc.delay_compensation = comp;
                points.extend(paper_points(
                    &format!("wc {wc:>4} dtc-comp {comp}"),
                    d,
                    base,
                ));
            }
        }
        run_grid("wider bandwidths, DTC delay compensation off/on", points);
    }
    if wanted("plus") {
        let mut points = Vec::new();
        let plus = design::ftc_ftdo_plus(&tuned);
        let mut variants: Vec<(String, pmsm_control::FtcFtdoPlusConfig)> =
            vec![("as tuned".to_string(), plus)];
        for lead in [0, 1, 3] {
            variants.push((
                format!("lead {lead}"),
                FtcFtdoPlusConfig {
                    lead_samples: lead,
                    ..plus
                },
            ));
        }
        for kf in [0.0, 1.0, 2.0] {
            variants.push((
                format!("kf {kf} wc"),
                FtcFtdoPlusConfig {
                    kf: kf * tuned.bandwidth_rad_s,
                    ..plus
                },
            ));
        }
        for jerk in [15e6, 40e6] {
            let shaper = plus.shaper.map(|s| ReferenceShaperConfig {
                max_jerk_rad_s3: jerk,
                ..s
            });
            variants.push((
                format!("jerk {jerk:.0e}"),
                FtcFtdoPlusConfig { shaper, ..plus },
            ));
        }
        for share in [0.8, 0.95] {
            let shaper = plus.shaper.map(|s| ReferenceShaperConfig {
                max_accel_rad_s2: share * 4.0 / 1.35e-4,
                ..s
            });
            variants.push((
                format!("accel share {share}"),
                FtcFtdoPlusConfig { shaper, ..plus },
            ));
        }
        variants.push((
            "no shaper".to_string(),
            FtcFtdoPlusConfig {
                shaper: None,
                ..plus
            },
        ));
        for m in [12.0, 20.0] {
            let l = design::ftdo_l(&LoopDesign {
                observer_multiple: m,
                ..tuned
            });
            variants.push((format!("ftdo at {m} wc"), FtcFtdoPlusConfig { l, ..plus }));
        }
        for wc in [1200.0, 1600.0] {
            let d = LoopDesign {
                bandwidth_rad_s: wc,
                ..tuned
            };
            variants.push((format!("wc {wc}"), design::ftc_ftdo_plus(&d)));
        }
        for (label, c) in variants {
            points.push(Point {
                label: format!("ftc-ftdo-plus {label}"),
                kind: ControllerKind::FtcFtdoPlus,
                config: ClosedLoopConfig {
                    speed: SpeedGains {
                        ftc_ftdo_plus: c,
                        ..base.speed
                    },
                    ..base
                },
            });
        }
        run_grid(
            "FTC+FTDO+ (ours): one change at a time from the tuned point",
            points,
        );
    }
    if wanted("ftc") {
        let mut points = Vec::new();
        for e0 in [3.0, 10.0, 30.0, 60.0, 100.0] {
            for alpha in [0.2, 0.6] {
                let d = LoopDesign {
                    ftc_e0_rad_s: e0,
                    ftc_alpha: alpha,
                    ..tuned
                };
                points.push(Point {
                    label: format!("ftc-ftdo  e0 {e0:>4} alpha {alpha}"),
                    kind: ControllerKind::FtcFtdo,
                    config: ClosedLoopConfig {
                        speed: SpeedGains {
                            ftc_ftdo: design::ftc_ftdo(&d),
                            ..base.speed
                        },
                        ..base
                    },
                });
            }
        }
        run_grid("eq. 12 shape at the tuned wc: e0 [rad/s] and alpha", points);
    }
}
