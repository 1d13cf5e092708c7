//! Time-optimal bound on the speed step.

use pmsm_core::MotorParams;

use super::qaxis::{Drive, QAxis, QState};
use super::{check_common, check_range};
use crate::error::LimitsError;

/// Horizon of the search: a speed not reached in this time is "unreachable".
const HORIZON_S: f64 = 1.0;

/// Result of [`time_optimal_settling`]. Times from the reference step at
/// `t = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SettlingBound {
    /// No drive of this motor, bus and torque limit can be inside the band
    /// `[(1-b), (1+b)] * ref` to stay before this time: the earliest first
    /// entry into the band of any trajectory that never leaves it again.
    pub settling_s: f64,
    /// Earliest first crossing of `(1-b) * ref` at full acceleration,
    /// ignoring the need to stop (always `<= settling_s`).
    pub unconstrained_entry_s: f64,
    /// Latest instant the torque may start to fall so that the speed peaks
    /// no higher than `(1+b) * ref`.
    pub torque_reduction_start_s: f64,
    /// Speed where the torque has fallen back to friction (the peak).
    pub peak_rad_s: f64,
    /// From `t = 0` until the first vector chosen for the new reference acts
    /// (one sample period).
    pub dead_time_s: f64,
    /// From the end of the dead time until the torque reaches its limit.
    pub torque_rise_s: f64,
    /// Lower edge of the band.
    pub band_lower_rad_s: f64,
    /// Upper edge of the band.
    pub band_upper_rad_s: f64,
}

/// Time-optimal bound on a speed step from standstill to `speed_ref_rad_s`.
///
/// What it bounds: the settling time into a band of `band_fraction` (0.02 for
/// the usual 2 %) as "the first instant the speed is inside the band and
/// stays inside it". No controller driving this motor from this inverter with
/// this torque limit can do better, because the bound is computed for a
/// relaxed, more capable drive:
/// - the reference steps at `t = 0`; the sample at `t = 0` sees it, and the
///   vector computed from it acts one period later (the one-sample delay);
///   before that the inverter applies V0 at standstill, so nothing moves;
/// - then the q current rises under the best q voltage, `+2/3 Vdc` along q
///   all the time, minus `Rs i_q` and the back-EMF `np psi_r w`, over `Ls`,
///   with `i_d = 0`, until `|Te| = torque_limit_nm`, and is held there while
///   the voltage allows;
/// - at the latest admissible instant the current falls as fast as
///   possible (`-2/3 Vdc` along q) until the torque equals friction `B w`:
///   that is where the speed peaks, and it must not exceed the upper band
///   edge; holding friction torque from then on keeps it in the band;
/// - friction `B w` acts throughout; no load. Voltage changes are allowed at
///   any instant, not only at period boundaries (optimistic again).
///
/// The bisection on the torque-reduction instant is monotone: a later start
/// reaches the band sooner and peaks higher.
pub fn time_optimal_settling(
    motor: &MotorParams,
    dc_bus_v: f64,
    torque_limit_nm: f64,
    speed_ref_rad_s: f64,
    band_fraction: f64,
    sample_period_s: f64,
) -> Result<SettlingBound, LimitsError> {
    check_common(motor, dc_bus_v, torque_limit_nm, sample_period_s)?;
    check_range(
        "speed_ref_rad_s",
        speed_ref_rad_s,
        speed_ref_rad_s.is_finite() && speed_ref_rad_s != 0.0,
        "finite, non-zero",
    )?;
    check_range(
        "band_fraction",
        band_fraction,
        band_fraction > 0.0 && band_fraction < 0.5,
        "0 < b < 0.5",
    )?;

    // The machine is symmetric: a negative reference is the mirror image.
    let reference = speed_ref_rad_s.abs();
    let lower = (1.0 - band_fraction) * reference;
    let upper = (1.0 + band_fraction) * reference;
    let q = QAxis::new(motor, dc_bus_v, torque_limit_nm, sample_period_s, true);
    let unreachable = LimitsError::SpeedUnreachable {
        speed_rad_s: speed_ref_rad_s,
    };
    // Steady state at full voltage and friction torque: the no-load ceiling.
    let ceiling = q.u_max_v / (q.emf_v_s + q.rs_ohm * q.b_nm_s_rad / q.kt_nm_a);
    if upper >= ceiling || q.b_nm_s_rad * upper >= torque_limit_nm {
        return Err(unreachable);
    }
    let no_load = |_: f64| 0.0;
    let dead_time_s = sample_period_s;
    let start = QState {
        t_s: dead_time_s,
        i_q_a: 0.0,
        omega_rad_s: 0.0,
    };

    // Full acceleration until `t_end` or `event`: rise, then hold the limit.
    let accelerate = |t_end: f64, event: &dyn Fn(&QState) -> f64| -> (QState, bool) {
        let cap_or_event = |s: &QState| (s.i_q_a - q.i_max_a).max(event(s));
        let (s, fired) = q.run(
            Drive::Voltage(q.u_max_v),
            start,
            t_end,
            None,
            &no_load,
            &cap_or_event,
        );
        if !fired || event(&s) >= 0.0 {
            return (s, fired);
        }
        q.run(Drive::HoldCurrent, s, t_end, None, &no_load, event)
    };
    let never = |_: &QState| -1.0;
    let (entry, reached) = accelerate(HORIZON_S, &|s: &QState| s.omega_rad_s - lower);
    let (_, reached_upper) = accelerate(HORIZON_S, &|s: &QState| s.omega_rad_s - upper);
    if !reached || !reached_upper {
        return Err(unreachable);
    }
    let (capped, _) = q.run(
        Drive::Voltage(q.u_max_v),
        start,
        HORIZON_S,
        None,
        &no_load,
        &|s: &QState| s.i_q_a - q.i_max_a,
    );

    // Cut the torque at `t_s`: the speed where it peaks.
    let fall_from = |t_s: f64| accelerate(t_s, &never).0;
    let fall = Drive::Voltage(-q.u_max_v);
    let torque_at_friction = |s: &QState| q.b_nm_s_rad * s.omega_rad_s - q.kt_nm_a * s.i_q_a;
    let peak_after = |t_s: f64| {
        let s = fall_from(t_s);
        q.run(
            fall,
            s,
            s.t_s + HORIZON_S,
            None,
            &no_load,
            &torque_at_friction,
        )
        .0
        .omega_rad_s
    };

    let (switch_s, peak_rad_s, settling_s) = if peak_after(entry.t_s) <= upper {
        (entry.t_s, peak_after(entry.t_s), entry.t_s)
    } else {
        let (mut lo, mut hi) = (dead_time_s, entry.t_s);
        for _ in 0..80 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if peak_after(mid) <= upper {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let s = fall_from(lo);
        let (crossing, _) = q.run(fall, s, s.t_s + HORIZON_S, None, &no_load, &|s: &QState| {
            s.omega_rad_s - lower
        });
        (lo, peak_after(lo), crossing.t_s)
    };

    Ok(SettlingBound {
        settling_s,
        unconstrained_entry_s: entry.t_s,
        torque_reduction_start_s: switch_s,
        peak_rad_s,
        dead_time_s,
        torque_rise_s: capped.t_s - dead_time_s,
        band_lower_rad_s: lower,
        band_upper_rad_s: upper,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_core::units::rpm_to_rad_s;

    const TS: f64 = 50e-6;

    /// With Rs = 0 and B = 0 the relaxed model is a harmonic oscillator:
    /// `w'' = Omega^2 (w_inf - w)`, `Omega^2 = Kt np psi_r / (J Ls)`,
    /// `w_inf = U / (np psi_r)`, which gives every phase in closed form.
    #[test]
    fn matches_closed_form_without_losses() {
        let m = MotorParams {
            rs_ohm: 0.0,
            b_nm_s_rad: 0.0,
            ..MotorParams::PAPER_TABLE1
        };
        let (vdc, t_max, reference, band) = (311.0, 4.0, rpm_to_rad_s(1000.0), 0.02);
        let got = time_optimal_settling(&m, vdc, t_max, reference, band, TS).unwrap();

        let kt = m.torque_constant_nm_a();
        let e = m.np() * m.psi_r_wb;
        let u = 2.0 / 3.0 * vdc;
        let omega = (kt * e / (m.j_kg_m2 * m.ls_h)).sqrt();
        let w_inf = u / e;
        // Rise: w = w_inf (1 - cos Omega t), Te = J w_inf Omega sin Omega t.
        let rise = (t_max / (m.j_kg_m2 * w_inf * omega)).asin() / omega;
        let w_cap = w_inf * (1.0 - (omega * rise).cos());
        let accel = t_max / m.j_kg_m2;
        let (lower, upper) = ((1.0 - band) * reference, (1.0 + band) * reference);
        let entry = TS + rise + (lower - w_cap) / accel;
        // Fall under -U from (w_s, i_max): circle about (-w_inf, 0) of
        // radius sqrt((w_s + w_inf)^2 + (Te/(J Omega))^2); the peak is where
        // the torque is zero.
        let y = t_max / (m.j_kg_m2 * omega);
        let w_s = ((upper + w_inf).powi(2) - y * y).sqrt() - w_inf;
        let switch = TS + rise + (w_s - w_cap) / accel;
        let radius = upper + w_inf;
        let phase = y.atan2(w_s + w_inf);
        let to_lower = (phase - ((lower + w_inf) / radius).acos()) / omega;
        let settling = if w_s >= lower {
            entry
        } else {
            switch + to_lower
        };

        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 + 1e-7 * b.abs();
        assert!(
            close(got.torque_rise_s, rise),
            "{} vs {rise}",
            got.torque_rise_s
        );
        assert!(
            close(got.unconstrained_entry_s, entry),
            "{} vs {entry}",
            got.unconstrained_entry_s
        );
        assert!(
            close(got.torque_reduction_start_s, switch),
            "{} vs {switch}",
            got.torque_reduction_start_s
        );
        assert!(
            close(got.settling_s, settling),
            "{} vs {settling}",
            got.settling_s
        );
        assert!(close(got.peak_rad_s, upper));
        assert!(w_s < lower, "the stop constraint binds for Table 1");
    }

    #[test]
    fn table1_bound_is_physical() {
        let m = MotorParams::PAPER_TABLE1;
        let b = time_optimal_settling(&m, 311.0, 4.0, rpm_to_rad_s(1000.0), 0.02, TS).unwrap();
        // Lower limit from the ideal constant-torque ramp alone.
        let ramp_only = m.j_kg_m2 * b.band_lower_rad_s / 4.0;
        assert!(b.settling_s > ramp_only + TS);
        assert!(b.settling_s >= b.unconstrained_entry_s);
        assert!(
            b.settling_s < 0.012,
            "below the paper's 12 ms: {}",
            b.settling_s
        );
        assert!((b.peak_rad_s - b.band_upper_rad_s).abs() < 1e-6);
        // Mirror symmetry.
        let neg = time_optimal_settling(&m, 311.0, 4.0, -rpm_to_rad_s(1000.0), 0.02, TS).unwrap();
        assert_eq!(neg.settling_s, b.settling_s);
        // More torque or more bus is never slower.
        let more = time_optimal_settling(&m, 311.0, 6.0, rpm_to_rad_s(1000.0), 0.02, TS).unwrap();
        assert!(more.settling_s < b.settling_s);
        let wider = time_optimal_settling(&m, 311.0, 4.0, rpm_to_rad_s(1000.0), 0.05, TS).unwrap();
        assert!(wider.settling_s < b.settling_s);
    }

    #[test]
    fn refuses_bad_or_unreachable_requests() {
        let m = MotorParams::PAPER_TABLE1;
        assert!(time_optimal_settling(&m, 311.0, 4.0, f64::NAN, 0.02, TS).is_err());
        assert!(time_optimal_settling(&m, 311.0, 4.0, 100.0, 0.0, TS).is_err());
        assert!(time_optimal_settling(&m, 311.0, -1.0, 100.0, 0.02, TS).is_err());
        // No-load speed on 311 V is about 2/3*311/(np psi_r) = 617 rad/s.
        assert_eq!(
            time_optimal_settling(&m, 311.0, 4.0, 700.0, 0.02, TS),
            Err(LimitsError::SpeedUnreachable { speed_rad_s: 700.0 })
        );
    }
}
