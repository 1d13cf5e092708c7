//! Property tests: whatever finite values arrive, in any order, the
//! controllers answer with finite numbers, a torque within the limit and a
//! valid vector, and never panic.

use pmsm_control::pmsm_core::{MotorParams, SensorSample, VoltageVector};
use pmsm_control::{
    ActuationDelay, AnySpeedController, DriveConfig, DriveController, DtcConfig, FluxReference,
    FtcFtdo, FtcFtdoConfig, FtcFtdoPlus, FtcFtdoPlusConfig, PEso, PEsoConfig, Pi, PiConfig,
    SpeedController, SpeedLoopInput, SpeedReference,
};
use proptest::prelude::*;

/// Finite values of every magnitude, mixed with realistic ones so that
/// sequences also visit the normal operating region.
fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -200.0..200.0f64,
        1 => prop::num::f64::NORMAL,
        1 => prop::num::f64::SUBNORMAL | prop::num::f64::ZERO,
        1 => Just(f64::MAX),
        1 => Just(f64::MIN),
    ]
}

fn controllers(m: &MotorParams) -> [AnySpeedController; 4] {
    [
        FtcFtdoPlus::new(FtcFtdoPlusConfig::default(), m)
            .unwrap()
            .into(),
        Pi::new(PiConfig::default(), m).unwrap().into(),
        PEso::new(PEsoConfig::default(), m).unwrap().into(),
        FtcFtdo::new(FtcFtdoConfig::default(), m).unwrap().into(),
    ]
}

fn speed_input() -> impl Strategy<Value = SpeedLoopInput> {
    (finite(), finite(), finite()).prop_map(|(r, rd, w)| SpeedLoopInput {
        omega_ref_rad_s: r,
        omega_ref_dot_rad_s2: rd,
        omega_meas_rad_s: w,
    })
}

fn sample() -> impl Strategy<Value = SensorSample> {
    (finite(), finite(), finite(), finite()).prop_map(|(a, b, th, v)| SensorSample {
        i_a_a: a,
        i_b_a: b,
        theta_m_rad: th,
        dc_bus_v: v,
    })
}

fn reference() -> impl Strategy<Value = SpeedReference> {
    (finite(), finite()).prop_map(|(r, rd)| SpeedReference {
        omega_ref_rad_s: r,
        omega_ref_dot_rad_s2: rd,
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn speed_controllers_stay_finite_and_limited(inputs in prop::collection::vec(speed_input(), 1..200)) {
        let m = MotorParams::PAPER_TABLE1;
        for mut c in controllers(&m) {
            let limit = c.limit().max_nm;
            for input in &inputs {
                let te = c.step(input);
                prop_assert!(te.is_finite(), "{}: {te} for {input:?}", c.name());
                prop_assert!(te.abs() <= limit, "{}: {te} for {input:?}", c.name());
                if let Some(d) = c.disturbance_estimate_rad_s2() {
                    prop_assert!(d.is_finite(), "{}: d = {d}", c.name());
                }
            }
        }
    }

    #[test]
    fn drive_controller_stays_finite_and_valid(
        steps in prop::collection::vec((sample(), reference()), 1..200),
        delay_compensation in any::<bool>(),
        mtpa in any::<bool>(),
        two_sample in any::<bool>(),
    ) {
        let m = MotorParams::PAPER_TABLE1;
        let dtc = DtcConfig {
            delay_compensation,
            flux_reference: if mtpa { FluxReference::Mtpa } else { FluxReference::Constant(0.1) },
            ..DtcConfig::default()
        };
        let actuation_delay = if two_sample { ActuationDelay::TwoSample } else { ActuationDelay::OneSample };
        let cfg = DriveConfig { dtc, actuation_delay, ..DriveConfig::default() };
        for speed in controllers(&m) {
            let has_disturbance = speed.disturbance_estimate_rad_s2().is_some();
            let limit = speed.limit().max_nm;
            let mut drive = DriveController::new(cfg, speed).unwrap();
            for (s, r) in &steps {
                let out = drive.step(s, r);
                prop_assert!(VoltageVector::from_index(out.vector.index()) == Some(out.vector));
                prop_assert!((1..=6).contains(&out.sector), "{out:?}");
                prop_assert!(out.torque_ref_nm.is_finite() && out.torque_ref_nm.abs() <= limit, "{out:?}");
                prop_assert!(out.torque_est_nm.is_finite(), "{out:?}");
                prop_assert!(out.flux_est_wb.is_finite() && out.flux_est_wb >= 0.0, "{out:?}");
                prop_assert!(out.flux_ref_wb.is_finite() && out.flux_ref_wb > 0.0, "{out:?}");
                prop_assert!(out.omega_est_rad_s.is_finite(), "{out:?}");
                prop_assert_eq!(out.disturbance_est_rad_s2.is_finite(), has_disturbance, "{:?}", out);
            }
        }
    }

    #[test]
    fn drive_controller_survives_non_finite_samples(
        steps in prop::collection::vec((sample(), reference(), 0usize..8), 1..100),
    ) {
        let m = MotorParams::PAPER_TABLE1;
        let speed = FtcFtdo::new(FtcFtdoConfig::default(), &m).unwrap();
        let mut drive = DriveController::new(DriveConfig::default(), speed.into()).unwrap();
        let mut refused = 0u64;
        for (s, r, poison) in &steps {
            let (mut s, mut r) = (*s, *r);
            // Poison one field in some of the steps.
            match poison {
                0 => s.i_a_a = f64::NAN,
                1 => s.theta_m_rad = f64::INFINITY,
                2 => s.dc_bus_v = f64::NEG_INFINITY,
                3 => r.omega_ref_rad_s = f64::NAN,
                _ => {}
            }
            let out = drive.step(&s, &r);
            if *poison <= 3 {
                refused += 1;
                prop_assert_eq!(out.vector, VoltageVector::V0);
            }
            prop_assert!(out.torque_ref_nm.abs() <= 4.0 && out.torque_est_nm.is_finite());
        }
        prop_assert_eq!(drive.rejected_samples(), refused);
    }
}
