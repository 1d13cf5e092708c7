//! The real plant and controllers, on a shortened scenario (debug builds are
//! slow) and on the limits of the paper's one.

use super::*;

fn short_scenario() -> Scenario {
    Scenario {
        load_step_at_s: 0.03,
        duration_s: 0.04,
        ripple_window_start_s: 0.02,
        ..Scenario::paper()
    }
}

#[test]
fn every_controller_drives_the_motor_forward_within_the_limit() {
    let scenario = short_scenario();
    for kind in ControllerKind::ALL {
        let mut runner = OfflineRunner::paper();
        let calls = std::cell::Cell::new(0usize);
        let trace = runner
            .run(&scenario, kind, &|f| {
                assert!((0.0..=1.0).contains(&f));
                calls.set(calls.get() + 1);
            })
            .unwrap();
        assert!(
            calls.get() >= 10,
            "{kind:?}: {} progress calls",
            calls.get()
        );
        assert!(trace.is_consistent());
        assert_eq!(trace.len(), scenario.sample_count());
        assert_eq!(trace.time_s[0], 0.0);
        // The one-sample delay: nothing moves before the first vector acts.
        assert_eq!(trace.speed_rpm[1], 0.0, "{kind:?}");
        let last = *trace.speed_rpm.last().unwrap();
        assert!(last > 300.0, "{kind:?} reached only {last} rpm in 40 ms");
        let limit = scenario.torque_limit_nm + 1e-12;
        assert!(
            trace.torque_ref_nm.iter().all(|t| t.abs() <= limit),
            "{kind:?}"
        );
        // The load stand follows the scenario.
        let load_at = trace
            .time_s
            .partition_point(|&t| t < scenario.load_step_at_s);
        assert!(trace.load_torque_nm[..load_at].iter().all(|&l| l == 0.0));
        assert!((trace.load_torque_nm[load_at + 1] - scenario.load_torque_nm).abs() < 1e-9);
    }
}

#[test]
fn bad_gains_are_a_setup_error() {
    let mut config = ClosedLoopConfig::paper();
    config.speed.pi.kp = -1.0;
    let err = OfflineRunner::new(config)
        .run(&short_scenario(), ControllerKind::Pi, &|_| {})
        .unwrap_err();
    assert!(
        matches!(
            err,
            RunError::Setup {
                controller: "pi",
                ..
            }
        ),
        "{err}"
    );
    let bad_scenario = Scenario {
        sample_period_s: -1.0,
        ..short_scenario()
    };
    assert!(matches!(
        OfflineRunner::paper().run(&bad_scenario, ControllerKind::Pi, &|_| {}),
        Err(RunError::Scenario(_))
    ));
}

#[test]
fn limits_of_the_paper_scenario() {
    let limits = physical_limits(&Scenario::paper(), &ClosedLoopConfig::paper()).unwrap();
    // 1000 rpm at 4 N m on J = 1.35e-4 needs at least J w / T = 3.5 ms.
    let accel_only_ms = 1.35e-4 * rpm_to_rad_s(980.0) / 4.0 * 1e3;
    assert!(limits.settling_ms_min > accel_only_ms, "{limits:?}");
    assert!(limits.settling_ms_min < 50.0, "{limits:?}");
    assert!(
        limits.drop_rpm_min > 0.0 && limits.drop_rpm_min < 76.0,
        "{limits:?}"
    );
    let f = &limits.flux;
    // 1.5 np psi_r^2 / Ls = 1.5 * 4 * 0.084^2 / 0.026.
    assert!((f.torque_at_psi_r_nm - 1.5 * 4.0 * 0.084 * 0.084 / 0.026).abs() < 1e-9);
    assert!(!f.psi_r_sufficient);
    assert!((f.flux_for_torque_limit_mtpa_wb - 0.223).abs() < 1e-3);
}

#[test]
fn two_sample_delay_applies_each_decision_one_period_later() {
    let scenario = short_scenario();
    let one = ClosedLoopConfig::paper();
    let two = ClosedLoopConfig::paper_with_delay(ActuationDelay::TwoSample);
    assert_eq!(two.drive.actuation_delay, ActuationDelay::TwoSample);
    assert_eq!(
        two.drive.dtc.delay_compensation,
        ActuationDelay::TwoSample.default_delay_compensation()
    );
    for kind in ControllerKind::ALL {
        let a = OfflineRunner::new(one)
            .run(&scenario, kind, &|_| {})
            .unwrap();
        let b = OfflineRunner::new(two)
            .run(&scenario, kind, &|_| {})
            .unwrap();
        // The first decision (taken at t_0) acts over [t_1, t_2] with one
        // sample of delay, over [t_2, t_3] with two: the motor is still at
        // rest at t_2.
        assert!(a.speed_rpm[2] > 0.0, "{kind:?}");
        assert_eq!(b.speed_rpm[2], 0.0, "{kind:?}");
        assert!(b.speed_rpm[3] > 0.0, "{kind:?}");
        // Same first decision (same controller, same sample at rest), so
        // the two-sample run at t_3 repeats the one-sample run at t_2.
        assert_eq!(b.torque_ref_nm[0], a.torque_ref_nm[0], "{kind:?}");
        assert_eq!(b.speed_rpm[3], a.speed_rpm[2], "{kind:?}");
        let last = *b.speed_rpm.last().unwrap();
        assert!(last > 300.0, "{kind:?} reached only {last} rpm in 40 ms");
    }
}
