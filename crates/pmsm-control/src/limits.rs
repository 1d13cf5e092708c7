//! Plausibility bounds applied to every finite input before it reaches a
//! filter state. They are far beyond anything this motor can do, so they
//! never act in normal operation; they only keep states finite when a
//! corrupted frame carries a value like 1e300.

use core::f64::consts::TAU;

/// Mechanical speed bound, rad/s (about 95,000 rpm).
pub(crate) const MAX_SPEED_RAD_S: f64 = 1.0e4;
/// Acceleration / disturbance bound, rad/s^2.
pub(crate) const MAX_ACCEL_RAD_S2: f64 = 1.0e7;
/// Phase-current bound, A (the wire format spans only +-32.767 A).
pub(crate) const MAX_CURRENT_A: f64 = 1.0e3;
/// DC-bus voltage bound, V.
pub(crate) const MAX_DC_BUS_V: f64 = 2.0e3;
/// Torque bound for references entering the DTC, N m.
pub(crate) const MAX_TORQUE_NM: f64 = 1.0e3;

/// Clamp a finite value; NaN maps to 0 (callers reject NaN before this).
pub(crate) fn bound(x: f64, limit: f64) -> f64 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(-limit, limit)
    }
}

/// Wrap any finite angle exactly into `[0, 2 pi)`. `fmod` is exact, so even
/// 1e300 lands in range (the floor-based wrap loses all digits there).
pub(crate) fn wrap_angle_exact(angle_rad: f64) -> f64 {
    if !angle_rad.is_finite() {
        return 0.0;
    }
    let r = fmod_tau(angle_rad);
    let r = if r < 0.0 { r + TAU } else { r };
    if r >= TAU {
        0.0
    } else {
        r
    }
}

/// Wrap an angle difference into `(-pi, pi]`, exactly for any finite input.
/// `libm::fmod(x, TAU)`, bit for bit, without its bit-by-bit loop for
/// the angles a drive sees (`|x| < 16 TAU`): binary long division by `TAU`,
/// where each subtraction of `m TAU` (m = 8, 4, 2, 1) from an `r` in
/// `[m TAU, 2 m TAU)` is exact (Sterbenz), so the remainder is the exact
/// one, as fmod's.
fn fmod_tau(x: f64) -> f64 {
    let a = libm::fabs(x);
    if a.is_nan() || a >= 16.0 * TAU {
        return libm::fmod(x, TAU);
    }
    let mut r = a;
    for m in [8.0, 4.0, 2.0, 1.0] {
        if r >= m * TAU {
            r -= m * TAU;
        }
    }
    libm::copysign(r, x)
}

pub(crate) fn wrap_delta_exact(delta_rad: f64) -> f64 {
    let w = wrap_angle_exact(delta_rad);
    if w > core::f64::consts::PI {
        w - TAU
    } else {
        w
    }
}

/// `|x|^a * sign(x)`.
pub(crate) fn sig_pow(x: f64, a: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        libm::copysign(libm::pow(libm::fabs(x), a), x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_wrap_handles_huge_and_negative() {
        for x in [0.0, 1.0, -1.0, 7.0, -7.0, 1e300, -1e300, 1e17, f64::MAX] {
            let w = wrap_angle_exact(x);
            assert!((0.0..TAU).contains(&w), "{x} -> {w}");
            let d = wrap_delta_exact(x);
            assert!(d > -core::f64::consts::PI - 1e-12 && d <= core::f64::consts::PI);
        }
        assert!((wrap_angle_exact(-0.5) - (TAU - 0.5)).abs() < 1e-12);
        assert!(
            (wrap_delta_exact(1.5 * core::f64::consts::PI) + 0.5 * core::f64::consts::PI).abs()
                < 1e-12
        );
    }

    #[test]
    fn fmod_tau_is_fmod_bit_for_bit() {
        let mut x = 1.0e-300f64;
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..200_000 {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            let y = (u - 0.5) * 220.0;
            for v in [x, -x, y, y * TAU, 16.0 * TAU - 1e-13, 16.0 * TAU, 8.0 * TAU, -TAU] {
                assert_eq!(fmod_tau(v).to_bits(), libm::fmod(v, TAU).to_bits(), "{v:e}");
            }
            x *= 1.003;
        }
    }

    #[test]
    fn sig_pow_is_odd() {
        assert_eq!(sig_pow(0.0, 0.2), 0.0);
        assert!((sig_pow(-32.0, 0.2) + 2.0).abs() < 1e-12);
        assert!((sig_pow(32.0, 0.2) - 2.0).abs() < 1e-12);
    }
}
