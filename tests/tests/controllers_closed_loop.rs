//! Every speed controller, with its tuned `Default` gains, on the real plant
//! (`pmsm_experiment::OfflineRunner`: plant + DTC + speed estimator, one
//! sample of delay) through the paper's full scenario: 0 -> 1000 rpm at
//! t = 0, 2 N m at 0.3 s, to 0.6 s.
//!
//! The bounds are the tuned results of docs/experiments.md ("Results") with
//! a margin of roughly a third (the drop with more, since it depends on the
//! DTC's switching phase at the load instant: the sweep there spans about
//! +-15 %). FTC+FTDO+ is held to the project's aim: settling within 1.5x the
//! time-optimal bound, overshoot under 1.3 %.

mod common;

use pmsm_experiment::offline::{physical_limits, ClosedLoopConfig};
use pmsm_experiment::{ControllerKind, Scenario};

/// Upper bounds for one controller's nominal run.
#[derive(Debug, Clone, Copy)]
struct Bounds {
    settling_ms: f64,
    overshoot_pct: f64,
    ripple_rpm: f64,
    drop_rpm: f64,
    recovery_ms: f64,
}

fn bounds(kind: ControllerKind) -> Bounds {
    match kind {
        // Tuned: 12.6 ms, 4.5 %, 6.8 rpm, 138..147 rpm, 11.2 ms.
        ControllerKind::Pi => Bounds {
            settling_ms: 17.0,
            overshoot_pct: 6.0,
            ripple_rpm: 12.0,
            drop_rpm: 190.0,
            recovery_ms: 16.0,
        },
        // Tuned: 6.4 ms, 0.35 %, 6.0 rpm, 76..107 rpm, 2.5 ms.
        ControllerKind::PEso => Bounds {
            settling_ms: 8.5,
            overshoot_pct: 1.0,
            ripple_rpm: 12.0,
            drop_rpm: 140.0,
            recovery_ms: 5.0,
        },
        // Tuned: 7.0 ms, 0.72 %, 18 rpm, 66..85 rpm, 2.0 ms.
        ControllerKind::FtcFtdo => Bounds {
            settling_ms: 9.0,
            overshoot_pct: 1.3,
            ripple_rpm: 28.0,
            drop_rpm: 115.0,
            recovery_ms: 5.0,
        },
        // Tuned: 4.7 ms, 0.62 %, 11.7 rpm, 59..81 rpm, 1.8 ms.
        ControllerKind::FtcFtdoPlus => Bounds {
            settling_ms: 6.2,
            overshoot_pct: 1.3,
            ripple_rpm: 20.0,
            drop_rpm: 105.0,
            recovery_ms: 4.0,
        },
    }
}

/// The DTC's true torque may pass the reference by its hysteresis band plus
/// what one or two periods of an active vector add before the comparator's
/// answer acts (about 0.2 N m per period).
const TRUE_TORQUE_MARGIN_NM: f64 = 0.75;

#[test]
fn every_controller_reaches_the_reference_and_rejects_the_load() {
    let scenario = Scenario::paper();
    let limits = physical_limits(&scenario, &ClosedLoopConfig::paper()).expect("limits");
    let limit_nm = scenario.torque_limit_nm;
    for (kind, trace, m) in common::run_all(ClosedLoopConfig::paper()) {
        let b = bounds(kind);
        println!("{kind:?}: {m:?}");
        let settling = m
            .settling_ms
            .unwrap_or_else(|| panic!("{kind:?} never settled: {m:?}"));
        assert!(settling <= b.settling_ms, "{kind:?} settling: {m:?}");
        // No model result may beat the physics (else model or metric is wrong).
        assert!(
            settling >= limits.settling_ms_min,
            "{kind:?} beats the time-optimal bound {}: {m:?}",
            limits.settling_ms_min
        );
        if kind == ControllerKind::FtcFtdoPlus {
            // The project's aim, against the bound computed from the model.
            assert!(
                settling <= 1.5 * limits.settling_ms_min,
                "{kind:?} misses 1.5x the time-optimal {}: {m:?}",
                limits.settling_ms_min
            );
        }
        assert!(
            m.overshoot_pct <= b.overshoot_pct,
            "{kind:?} overshoot: {m:?}"
        );
        assert!(m.ripple_rpm <= b.ripple_rpm, "{kind:?} ripple: {m:?}");
        // The load is felt (more than the band) but bounded.
        assert!(m.drop_rpm > 20.0, "{kind:?} load not felt: {m:?}");
        assert!(m.drop_rpm <= b.drop_rpm, "{kind:?} drop: {m:?}");
        assert!(
            m.drop_rpm >= limits.drop_rpm_min,
            "{kind:?} beats the drop bound {}: {m:?}",
            limits.drop_rpm_min
        );
        let recovery = m
            .recovery_ms
            .unwrap_or_else(|| panic!("{kind:?} never recovered: {m:?}"));
        assert!(recovery <= b.recovery_ms, "{kind:?} recovery: {m:?}");

        let max_ref = trace
            .torque_ref_nm
            .iter()
            .fold(0.0_f64, |a, t| a.max(t.abs()));
        assert!(max_ref <= limit_nm + 1e-12, "{kind:?} |T*| = {max_ref}");
        let max_true = trace
            .torque_em_nm
            .iter()
            .fold(0.0_f64, |a, t| a.max(t.abs()));
        println!("{kind:?}: max |T*| {max_ref:.3} N m, max |Te| {max_true:.3} N m");
        assert!(
            max_true <= limit_nm + TRUE_TORQUE_MARGIN_NM,
            "{kind:?} true torque {max_true}"
        );
        // Holding the load: the mean torque over the last 0.1 s carries the
        // 2 N m load (plus a little friction).
        let tail: Vec<f64> = trace
            .time_s
            .iter()
            .zip(&trace.torque_em_nm)
            .filter(|(t, _)| **t >= scenario.duration_s - 0.1)
            .map(|(_, te)| *te)
            .collect();
        let mean = tail.iter().sum::<f64>() / tail.len() as f64;
        assert!(
            (mean - scenario.load_torque_nm).abs() < 0.05,
            "{kind:?} mean torque {mean}"
        );
    }
}
