//! What the control-sample benches step: FTC+FTDO on the drive defaults,
//! fed a steady 1000 rpm, 2 N m sample stream on the wire grids. Shared by
//! this crate's `control_sample` bench and pmsm-experiment's `periods`
//! group (included there by path), so both time the same work.
#![allow(dead_code)]

use pmsm_control::pmsm_core::frames::inverse_clarke;
use pmsm_control::pmsm_core::scaling::{
    angle_to_counts, counts_to_angle_rad, current_from_raw, current_to_raw,
};
use pmsm_control::pmsm_core::units::rpm_to_rad_s;
use pmsm_control::pmsm_core::{Dq, MotorParams, SensorSample, DEFAULT_DC_BUS_V, SAMPLE_PERIOD_S};
use pmsm_control::{DriveConfig, DriveController, FtcFtdo, FtcFtdoConfig, SpeedReference};

/// Samples of a steady 1000 rpm, 2 N m operating point with a little
/// current ripple, on the sensor grids.
pub fn sample_stream(m: &MotorParams, n: usize) -> Vec<SensorSample> {
    let w = rpm_to_rad_s(1000.0);
    let iq = 2.0 / m.torque_constant_nm_a();
    (0..n)
        .map(|k| {
            let t = k as f64 * SAMPLE_PERIOD_S;
            let theta_m = w * t;
            let theta_e = m.np() * theta_m;
            let ripple = 0.2 * ((k * 7919 % 13) as f64 / 13.0 - 0.5);
            let (a, b, _) = inverse_clarke(Dq::new(0.0, iq + ripple).to_alpha_beta(theta_e));
            SensorSample {
                i_a_a: current_from_raw(current_to_raw(a)),
                i_b_a: current_from_raw(current_to_raw(b)),
                theta_m_rad: counts_to_angle_rad(angle_to_counts(theta_m)),
                dc_bus_v: DEFAULT_DC_BUS_V,
            }
        })
        .collect()
}

/// FTC+FTDO on the drive defaults, and 6000 samples (0.3 s) to step it on.
pub fn ftc_ftdo_drive() -> (DriveController, Vec<SensorSample>) {
    let cfg = DriveConfig::default();
    let speed = FtcFtdo::new(FtcFtdoConfig::default(), &cfg.motor).expect("config");
    let drive = DriveController::new(cfg, speed.into()).expect("config");
    (drive, sample_stream(&cfg.motor, 6000))
}

/// A constant 1000 rpm reference.
pub fn steady_reference() -> SpeedReference {
    SpeedReference {
        omega_ref_rad_s: rpm_to_rad_s(1000.0),
        omega_ref_dot_rad_s2: 0.0,
    }
}
