//! The two-sample schedule on the real plant: every speed controller, with
//! its tuned gains and the drive defaults for `ActuationDelay::TwoSample`
//! (DTC delay compensation on, see docs/control.md "Timing"), through the
//! paper's full scenario (0 -> 1000 rpm at t = 0, 2 N m at 0.3 s, to
//! 0.6 s). The decision on sample k acts during [t_{k+2}, t_{k+3}].
//!
//! Bounds, none taken from a run:
//! - reaches and holds 1000 rpm: settled before the load, and every sample
//!   of the ripple window (0.2 s .. 0.3 s) inside the paper's +-2 % band;
//! - rejects the load: back inside the band after the step and there for
//!   the whole last 100 ms of the run (0.5 s .. 0.6 s);
//! - the drop is at most that of a drive that keeps its pre-load voltage
//!   until its speed estimate has seen the load (three time constants of
//!   the speed estimator, 4000 rad/s by default: 15 samples) plus the
//!   extra period of the pipeline, and only then answers as fast as the inverter allows
//!   (`pmsm_plant::limits::load_step_drop_bound` with that dead time);
//! - the torque reference never leaves the 4 N m limit.

mod common;

use pmsm_control::ActuationDelay;
use pmsm_core::units::rpm_to_rad_s;
use pmsm_experiment::offline::ClosedLoopConfig;
use pmsm_experiment::Scenario;
use pmsm_plant::limits::load_step_drop_bound;

#[test]
fn two_sample_schedule_reaches_holds_and_recovers_1000_rpm() {
    let scenario = Scenario::paper();
    let config = ClosedLoopConfig::paper_with_delay(ActuationDelay::TwoSample);
    assert_eq!(config.drive.actuation_delay, ActuationDelay::TwoSample);
    let motor = config.plant.motor;
    let h = scenario.sample_period_s;
    let w_ref = rpm_to_rad_s(scenario.speed_ref_rpm);
    let band_rpm = scenario.settling_band_fraction * scenario.speed_ref_rpm;
    // Three estimator time constants, in samples, plus the pipeline's
    // extra period.
    let detection_samples =
        (3.0 / (config.drive.speed_estimator_bandwidth_rad_s * h)).ceil() as u32 + 1;
    let drop_bound_rpm = load_step_drop_bound(
        &motor,
        config.plant.dc_bus_v,
        scenario.torque_limit_nm,
        w_ref,
        scenario.load_torque_nm,
        h,
        detection_samples,
    )
    .expect("drop bound")
    .drop_rpm;
    for (kind, trace, m) in common::run_all(config) {
        println!("{kind:?}: {m:?} (drop bound {drop_bound_rpm:.1} rpm)");
        let settled = m
            .settling_ms
            .unwrap_or_else(|| panic!("{kind:?} never settled: {m:?}"));
        assert!(settled < scenario.load_step_at_s * 1e3, "{kind:?}");
        let within = |from_s: f64, to_s: f64| {
            trace
                .time_s
                .iter()
                .zip(&trace.speed_rpm)
                .filter(|(t, _)| (from_s..to_s).contains(*t))
                .map(|(_, w)| (w - scenario.speed_ref_rpm).abs())
                .fold(0.0f64, f64::max)
        };
        let before_load = within(scenario.ripple_window_start_s, scenario.load_step_at_s);
        assert!(
            before_load <= band_rpm,
            "{kind:?}: {before_load} rpm off before the load"
        );
        let end = within(scenario.duration_s - 0.1, scenario.duration_s);
        assert!(end <= band_rpm, "{kind:?}: {end} rpm off at the end");
        assert!(m.recovery_ms.is_some(), "{kind:?} never recovered: {m:?}");
        assert!(
            m.drop_rpm <= drop_bound_rpm,
            "{kind:?}: drop {} > {drop_bound_rpm}",
            m.drop_rpm
        );
        let limit = scenario.torque_limit_nm + 1e-12;
        assert!(
            trace.torque_ref_nm.iter().all(|t| t.abs() <= limit),
            "{kind:?}"
        );
    }
}
