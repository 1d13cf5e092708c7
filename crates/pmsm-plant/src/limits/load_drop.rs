//! Lower bound on the speed drop under a sudden load.

use pmsm_core::units::rad_s_to_rpm;
use pmsm_core::MotorParams;

use super::qaxis::{Drive, QAxis, QState};
use super::{check_common, check_range};
use crate::error::LimitsError;

/// Longest load ramp accepted, s.
const MAX_RISE_S: f64 = 10.0;
/// Simulated time after the dead time and the ramp before giving up.
const HORIZON_S: f64 = 1.0;

/// Result of [`load_step_drop_bound`] / [`load_ramp_drop_bound`]. Times from
/// the load onset.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DropBound {
    /// No drive can keep the speed drop below this (see the function docs).
    pub drop_rad_s: f64,
    /// `drop_rad_s` in rpm.
    pub drop_rpm: f64,
    /// The lowest speed the fastest drive reaches.
    pub min_speed_rad_s: f64,
    /// When the fastest drive reaches its lowest speed.
    pub time_of_min_s: f64,
    /// From the load onset until the drive's answer acts:
    /// `(1 + detection_delay_samples) * sample_period_s`.
    pub dead_time_s: f64,
    /// q-current slew at the end of the dead time, A/s:
    /// `(2/3 Vdc - Rs i_q - np psi_r w) / Ls`.
    pub q_current_slew_a_s: f64,
    /// The same bound with the back-EMF removed from the q voltage balance:
    /// valid for any controller with `psi_d = psi_r + Ls i_d >= 0`, also one
    /// that weakens the field (runs `|psi_s| < psi_r`, i.e. `i_d < 0`, which
    /// lowers the effective back-EMF by `w_e Ls |i_d|`).
    pub drop_without_back_emf_rad_s: f64,
    /// The load's rise time (0 for a step).
    pub load_rise_time_s: f64,
}

/// Lower bound on the speed drop when a load step of `load_nm` hits the
/// shaft at `speed_rad_s` (mechanical, > 0).
///
/// Assumptions (all favour the drive, so the result is a lower bound):
/// - before the load the drive holds the speed in steady state: torque
///   `B w`, `i_d = 0`, q voltage `Rs i_q + np psi_r w` (its ripple averaged);
/// - the load lands just before a sample, the most favourable phase; the
///   drive keeps its voltage for `dead_time_s`, which is
///   `(1 + detection_delay_samples) * sample_period_s`: the load is seen at
///   the next sample at the earliest (or `detection_delay_samples` later,
///   the samples a speed estimate needs to notice it), and the answer acts
///   one period later;
/// - then the q current rises as fast as the inverter allows: `+2/3 Vdc`
///   along q (the hexagon corner, all the time), minus `Rs i_q` and the
///   back-EMF `np psi_r w`, over `Ls`, until `|Te| = torque_limit_nm`;
/// - the speed obeys `J dw/dt = Kt i_q - TL - B w`; the minimum is where the
///   torque first matches load plus friction.
///
/// Any real drive's torque is at most this fast one's at every instant, so
/// its speed is at most this one's (up to the small back-EMF coupling: a
/// drive that is slower also has a little less back-EMF; the
/// `drop_without_back_emf_rad_s` variant has no such caveat).
pub fn load_step_drop_bound(
    motor: &MotorParams,
    dc_bus_v: f64,
    torque_limit_nm: f64,
    speed_rad_s: f64,
    load_nm: f64,
    sample_period_s: f64,
    detection_delay_samples: u32,
) -> Result<DropBound, LimitsError> {
    load_ramp_drop_bound(
        motor,
        dc_bus_v,
        torque_limit_nm,
        speed_rad_s,
        load_nm,
        0.0,
        sample_period_s,
        detection_delay_samples,
    )
}

/// [`load_step_drop_bound`] for a load that ramps linearly from zero to
/// `load_nm` over `rise_time_s` (a magnetic powder brake builds its torque
/// with its coil current). The dead time counts from the ramp's start.
#[allow(clippy::too_many_arguments)]
pub fn load_ramp_drop_bound(
    motor: &MotorParams,
    dc_bus_v: f64,
    torque_limit_nm: f64,
    speed_rad_s: f64,
    load_nm: f64,
    rise_time_s: f64,
    sample_period_s: f64,
    detection_delay_samples: u32,
) -> Result<DropBound, LimitsError> {
    check_common(motor, dc_bus_v, torque_limit_nm, sample_period_s)?;
    check_range(
        "speed_rad_s",
        speed_rad_s,
        speed_rad_s.is_finite() && speed_rad_s > 0.0,
        "finite, > 0",
    )?;
    check_range(
        "load_nm",
        load_nm,
        load_nm.is_finite() && load_nm >= 0.0,
        "finite, >= 0",
    )?;
    check_range(
        "rise_time_s",
        rise_time_s,
        (0.0..=MAX_RISE_S).contains(&rise_time_s),
        "0 ..= 10 s",
    )?;
    check_range(
        "detection_delay_samples",
        f64::from(detection_delay_samples),
        detection_delay_samples <= 10_000,
        "0 ..= 10000",
    )?;
    let needed_nm = load_nm + motor.b_nm_s_rad * speed_rad_s;
    if needed_nm >= torque_limit_nm {
        return Err(LimitsError::TorqueBelowLoad {
            limit_nm: torque_limit_nm,
            needed_nm,
        });
    }
    let dead_time_s = f64::from(1 + detection_delay_samples) * sample_period_s;
    let with_emf = QAxis::new(motor, dc_bus_v, torque_limit_nm, sample_period_s, true);
    let without_emf = QAxis::new(motor, dc_bus_v, torque_limit_nm, sample_period_s, false);
    let (min_state, slew) =
        fastest_recovery(&with_emf, speed_rad_s, load_nm, rise_time_s, dead_time_s)?;
    let (min_no_emf, _) =
        fastest_recovery(&without_emf, speed_rad_s, load_nm, rise_time_s, dead_time_s)?;
    let drop_rad_s = speed_rad_s - min_state.omega_rad_s;
    Ok(DropBound {
        drop_rad_s,
        drop_rpm: rad_s_to_rpm(drop_rad_s),
        min_speed_rad_s: min_state.omega_rad_s,
        time_of_min_s: min_state.t_s,
        dead_time_s,
        q_current_slew_a_s: slew,
        drop_without_back_emf_rad_s: speed_rad_s - min_no_emf.omega_rad_s,
        load_rise_time_s: rise_time_s,
    })
}

/// Integrate the fastest drive through the load and return the state at the
/// lowest speed, and the q-current slew at the end of the dead time.
fn fastest_recovery(
    q: &QAxis,
    w0: f64,
    load_nm: f64,
    rise_s: f64,
    dead_time_s: f64,
) -> Result<(QState, f64), LimitsError> {
    let i0 = q.b_nm_s_rad * w0 / q.kt_nm_a;
    let u0 = q.holding_voltage_v(i0, w0);
    if u0 > q.u_max_v {
        return Err(LimitsError::SpeedUnreachable { speed_rad_s: w0 });
    }
    let load = move |t: f64| {
        if rise_s > 0.0 {
            load_nm * (t / rise_s).clamp(0.0, 1.0)
        } else {
            load_nm
        }
    };
    let surplus = |s: &QState| q.kt_nm_a * s.i_q_a - load(s.t_s) - q.b_nm_s_rad * s.omega_rad_s;
    let at_cap = |s: &QState| s.i_q_a - q.i_max_a;
    let settled_after = dead_time_s.max(rise_s);
    let t_give_up = settled_after + HORIZON_S;

    let mut s = QState {
        t_s: 0.0,
        i_q_a: i0,
        omega_rad_s: w0,
    };
    let mut lowest = s;
    let mut capped = false;
    let mut slew = f64::NAN;
    while s.t_s < t_give_up {
        let drive = if s.t_s < dead_time_s {
            Drive::Voltage(u0)
        } else if capped {
            Drive::HoldCurrent
        } else {
            Drive::Voltage(q.u_max_v)
        };
        if slew.is_nan() && s.t_s >= dead_time_s {
            slew = q.di_dt(drive, s.i_q_a, s.omega_rad_s);
        }
        // Never step across the end of the dead time or of the ramp.
        let mut limit = s.t_s + q.h_s;
        for kink in [dead_time_s, rise_s] {
            if kink > s.t_s && kink < limit {
                limit = kink;
            }
        }
        let h = limit - s.t_s;
        let mut n = q.step(drive, &s, h, &load);
        n.t_s = limit;
        let mut h_taken = h;
        if drive == Drive::Voltage(q.u_max_v) && at_cap(&n) >= 0.0 {
            n = q.locate(drive, &s, h, &load, &at_cap);
            h_taken = n.t_s - s.t_s;
            capped = true;
        }
        if surplus(&s) < 0.0 && surplus(&n) >= 0.0 {
            let m = q.locate(drive, &s, h_taken, &load, &surplus);
            if m.omega_rad_s < lowest.omega_rad_s {
                lowest = m;
            }
        }
        if n.omega_rad_s < lowest.omega_rad_s {
            lowest = n;
        }
        s = n;
        // Stop once the speed rises for good: the load is complete, or the
        // torque sits at its limit (above load plus friction). Any window
        // gives a valid bound (the minimum over a window is no lower than
        // over all time); this one contains the minimum.
        if (s.t_s >= settled_after || capped) && surplus(&s) > 0.0 {
            return Ok((lowest, slew));
        }
    }
    Err(LimitsError::TorqueBelowLoad {
        limit_nm: q.i_max_a * q.kt_nm_a,
        needed_nm: load_nm + q.b_nm_s_rad * w0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_core::units::rpm_to_rad_s;

    const TS: f64 = 50e-6;

    /// Rs = 0, B = 0: both phases are harmonic oscillations about
    /// `(U / (np psi_r), TL / Kt)` with `Omega^2 = Kt np psi_r / (J Ls)`.
    #[test]
    fn step_matches_closed_form_without_losses() {
        let m = MotorParams {
            rs_ohm: 0.0,
            b_nm_s_rad: 0.0,
            ..MotorParams::PAPER_TABLE1
        };
        let (vdc, w0, tl) = (311.0, rpm_to_rad_s(1000.0), 2.0);
        for delay in [0u32, 3] {
            let got = load_step_drop_bound(&m, vdc, 4.0, w0, tl, TS, delay).unwrap();
            let kt = m.torque_constant_nm_a();
            let e = m.np() * m.psi_r_wb;
            let omega = (kt * e / (m.j_kg_m2 * m.ls_h)).sqrt();
            let td = f64::from(1 + delay) * TS;
            // Dead time: voltage e*w0 holds w0 as the centre; start at i = 0.
            let y0 = -tl / kt;
            let w_td = w0 + kt * y0 / (m.j_kg_m2 * omega) * (omega * td).sin();
            let y_td = y0 * (omega * td).cos();
            // Full voltage: centre w_inf; the minimum is where dw/dt = 0.
            let w_inf = 2.0 / 3.0 * vdc / e;
            let x = w_td - w_inf;
            let v = kt * y_td / (m.j_kg_m2 * omega);
            let tau = (v / (x * omega) * omega).atan2(1.0) / omega;
            let tau = if tau < 0.0 {
                tau + std::f64::consts::PI / omega
            } else {
                tau
            };
            let w_min = w_inf + x * (omega * tau).cos() + v * (omega * tau).sin();
            let want = w0 - w_min;
            assert!(
                (got.drop_rad_s - want).abs() < 1e-7 * want,
                "{delay}: {} vs {want}",
                got.drop_rad_s
            );
            assert!((got.time_of_min_s - (td + tau)).abs() < 1e-9);
        }
    }

    #[test]
    fn table1_two_newton_metres_at_1000_rpm() {
        let m = MotorParams::PAPER_TABLE1;
        let w0 = rpm_to_rad_s(1000.0);
        let b = load_step_drop_bound(&m, 311.0, 4.0, w0, 2.0, TS, 0).unwrap();
        // Hand estimate, linear torque rise at the initial slew:
        // drop ~ (TL td + TL^2 / (2 Kt slew)) / J.
        let kt = m.torque_constant_nm_a();
        let slew =
            (2.0 / 3.0 * 311.0 - m.rs_ohm * m.b_nm_s_rad * w0 / kt - m.np() * m.psi_r_wb * w0)
                / m.ls_h;
        // The slew is taken at the end of the dead time, after a 0.7 rad/s
        // drop that lowers the back-EMF by 0.25 V: within 0.2 %.
        assert!((b.q_current_slew_a_s - slew).abs() < 2e-3 * slew);
        assert!(b.q_current_slew_a_s > slew);
        let estimate = (2.0 * TS + 4.0 / (2.0 * kt * slew)) / m.j_kg_m2;
        // Rs i_q grows as the current rises, so the true drop is a little larger.
        assert!(
            b.drop_rad_s > estimate && b.drop_rad_s < 1.2 * estimate,
            "{} vs {estimate}",
            b.drop_rad_s
        );
        assert!(b.drop_without_back_emf_rad_s < b.drop_rad_s);
        // Later detection can only make it worse.
        let late = load_step_drop_bound(&m, 311.0, 4.0, w0, 2.0, TS, 4).unwrap();
        assert!(late.drop_rad_s > b.drop_rad_s);
    }

    #[test]
    fn ramps_soften_the_drop() {
        let m = MotorParams::PAPER_TABLE1;
        let w0 = rpm_to_rad_s(1000.0);
        let step = load_step_drop_bound(&m, 311.0, 4.0, w0, 2.0, TS, 0).unwrap();
        let ramp0 = load_ramp_drop_bound(&m, 311.0, 4.0, w0, 2.0, 0.0, TS, 0).unwrap();
        assert_eq!(step, ramp0);
        let mut last = step.drop_rad_s;
        for rise in [1e-4, 1e-3, 1e-2, 5e-2] {
            let r = load_ramp_drop_bound(&m, 311.0, 4.0, w0, 2.0, rise, TS, 0).unwrap();
            assert!(r.drop_rad_s < last, "{rise}: {} !< {last}", r.drop_rad_s);
            last = r.drop_rad_s;
        }
        // A slow ramp: the drop is what the dead time lets through, the
        // ramp's area over it, plus the short catch-up (bounded by the step
        // with the ramp's torque at the catch-up instant).
        let rise = 5e-2;
        let r = load_ramp_drop_bound(&m, 311.0, 4.0, w0, 2.0, rise, TS, 0).unwrap();
        let dead_area = 2.0 / rise * TS * TS / 2.0 / m.j_kg_m2;
        assert!(
            r.drop_rad_s > dead_area && r.drop_rad_s < 10.0 * dead_area,
            "{} vs {dead_area}",
            r.drop_rad_s
        );
    }

    #[test]
    fn refuses_impossible_requests() {
        let m = MotorParams::PAPER_TABLE1;
        let w0 = rpm_to_rad_s(1000.0);
        assert!(matches!(
            load_step_drop_bound(&m, 311.0, 4.0, w0, 4.5, TS, 0),
            Err(LimitsError::TorqueBelowLoad { .. })
        ));
        assert!(load_step_drop_bound(&m, 311.0, 4.0, f64::NAN, 2.0, TS, 0).is_err());
        assert!(load_ramp_drop_bound(&m, 311.0, 4.0, w0, 2.0, -1.0, TS, 0).is_err());
        assert!(load_step_drop_bound(&m, 311.0, 4.0, w0, 2.0, 0.0, 0).is_err());
        assert!(matches!(
            load_step_drop_bound(&m, 50.0, 4.0, w0, 2.0, TS, 0),
            Err(LimitsError::SpeedUnreachable { .. })
        ));
    }
}
