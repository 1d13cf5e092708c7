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
#[inline]
pub(crate) fn bound(x: f64, limit: f64) -> f64 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(-limit, limit)
    }
}

/// Wrap any finite angle exactly into `[0, 2 pi)`. `fmod` is exact, so even
/// 1e300 lands in range (the floor-based wrap loses all digits there).
///
/// The angles of a sample (encoder, electrical, the estimator's prediction
/// and innovation) are in `(-2 pi, 16 (2 pi))`: they take the two short
/// paths, which give what the general one gives bit for bit (tested).
#[inline]
pub(crate) fn wrap_angle_exact(angle_rad: f64) -> f64 {
    if (0.0..TAU).contains(&angle_rad) {
        return angle_rad;
    }
    if (0.0..16.0 * TAU).contains(&angle_rad) {
        // fmod_tau's subtractions; the sign is already the result's.
        return reduce_below_16_tau(angle_rad);
    }
    if angle_rad < 0.0 && angle_rad > -TAU {
        // fmod of |x| < 2 pi is x itself.
        let r = angle_rad + TAU;
        return if r >= TAU { 0.0 } else { r };
    }
    wrap_angle_general(angle_rad)
}

/// [`wrap_angle_exact`] through `fmod_tau` for any angle.
fn wrap_angle_general(angle_rad: f64) -> f64 {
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

/// `fmod(r, 2 pi)` for `0 <= r < 16 (2 pi)`: each subtraction takes an `r`
/// in `[m 2 pi, 2m 2 pi)` and is exact (Sterbenz).
#[inline]
fn reduce_below_16_tau(mut r: f64) -> f64 {
    if r >= 8.0 * TAU {
        r -= 8.0 * TAU;
    }
    if r >= 4.0 * TAU {
        r -= 4.0 * TAU;
    }
    if r >= 2.0 * TAU {
        r -= 2.0 * TAU;
    }
    if r >= TAU {
        r -= TAU;
    }
    r
}

fn fmod_tau(x: f64) -> f64 {
    let a = libm::fabs(x);
    if a.is_nan() || a >= 16.0 * TAU {
        return libm::fmod(x, TAU);
    }
    let mut r = a;
    if r >= TAU {
        if r >= 8.0 * TAU {
            r -= 8.0 * TAU;
        }
        if r >= 4.0 * TAU {
            r -= 4.0 * TAU;
        }
        if r >= 2.0 * TAU {
            r -= 2.0 * TAU;
        }
        if r >= TAU {
            r -= TAU;
        }
    }
    libm::copysign(r, x)
}

#[inline]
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
        pow_positive(x.abs(), a).copysign(x)
    }
}

/// `x^a` for `x > 0` as `exp(a ln x)`, by series where `|a ln x| < 700`,
/// and by `libm::pow` beyond. The rounding of `y = a ln x` makes the
/// relative error up to `(4 + 2 |y|) eps`: 1e-15 for the speed laws'
/// `|e / e0|^0.2` over `1e-10 ..= 1e10`, at a quarter of libm's cost.
fn pow_positive(x: f64, a: f64) -> f64 {
    let y = a * ln_positive(x);
    if y.is_finite() && y.abs() < 700.0 {
        exp_bounded(y)
    } else {
        libm::pow(x, a)
    }
}

/// `ln x` for a finite `x > 0` (subnormals and others go to `libm::log`):
/// fdlibm's `e_log` without its special cases: `x = (1 + f) 2^k` with
/// `1 + f` in `[sqrt(1/2), sqrt 2)`, `s = f / (2 + f)`, and its minimax
/// polynomial in `s^2` (error below 2^-58.45), evaluated in two
/// interleaved halves to shorten the dependency chain.
// The constants as fdlibm publishes them.
#[allow(clippy::excessive_precision)]
fn ln_positive(x: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
    const LG1: f64 = 6.666_666_666_666_735_130e-1;
    const LG2: f64 = 3.999_999_999_940_941_908e-1;
    const LG3: f64 = 2.857_142_874_366_239_149e-1;
    const LG4: f64 = 2.222_219_843_214_978_396e-1;
    const LG5: f64 = 1.818_357_216_161_805_012e-1;
    const LG6: f64 = 1.531_383_769_920_937_332e-1;
    const LG7: f64 = 1.479_819_860_511_658_591e-1;
    let bits = x.to_bits();
    let exponent = ((bits >> 52) & 0x7ff) as i64;
    if exponent == 0 || exponent == 0x7ff || x <= 0.0 {
        return libm::log(x);
    }
    // Mantissa in [1, 2), then moved to [sqrt(1/2), sqrt 2).
    let mut m = f64::from_bits((bits & ((1u64 << 52) - 1)) | (1023u64 << 52));
    let mut k = exponent - 1023;
    if m > core::f64::consts::SQRT_2 {
        m *= 0.5;
        k += 1;
    }
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    let hfsq = 0.5 * f * f;
    let kf = k as f64;
    kf * LN2_HI - ((hfsq - (s * (hfsq + t1 + t2) + kf * LN2_LO)) - f)
}

/// `e^y` for `|y| < 700`: `y = k ln 2 + r` with `|r| <= ln 2 / 2` (Cody and
/// Waite's two-part `ln 2`), `e^r` by its Taylor series to `r^13` (the
/// first omitted term is below 5e-18) in Estrin's scheme (a dependency
/// chain of 7 operations instead of Horner's 26), scaled by `2^k` in the
/// exponent.
#[allow(clippy::excessive_precision)]
fn exp_bounded(y: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
    // 1/n! for n = 0..=13.
    const C: [f64; 14] = [
        1.0,
        1.0,
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    // Round to nearest by the 1.5 * 2^52 shift (exact for |t| < 2^51).
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let kf = (y * core::f64::consts::LOG2_E + SHIFT) - SHIFT;
    let r = (y - kf * LN2_HI) - kf * LN2_LO;
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = C[0] + C[1] * r;
    let p23 = C[2] + C[3] * r;
    let p45 = C[4] + C[5] * r;
    let p67 = C[6] + C[7] * r;
    let p89 = C[8] + C[9] * r;
    let p1011 = C[10] + C[11] * r;
    let p1213 = C[12] + C[13] * r;
    let low = (p01 + p23 * r2) + (p45 + p67 * r2) * r4;
    let high = (p89 + p1011 * r2) + p1213 * r4;
    let p = low + high * r8;
    // |k| <= 1010: 2^k is a normal float.
    let scale = f64::from_bits(((kf as i64 + 1023) as u64) << 52);
    p * scale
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
    fn short_wrap_paths_equal_the_general_wrap_bit_for_bit() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let edges = [
            0.0,
            -0.0,
            TAU,
            -TAU,
            16.0 * TAU,
            8.0 * TAU,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            1e-300,
            -1e-300,
            1e300,
            f64::NAN,
            f64::INFINITY,
        ];
        for x in edges {
            for v in [x, libm::nextafter(x, 1e308), libm::nextafter(x, -1e308)] {
                assert_eq!(
                    wrap_angle_exact(v).to_bits(),
                    wrap_angle_general(v).to_bits(),
                    "{v:e}"
                );
            }
        }
        for _ in 0..400_000 {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            for v in [
                (u - 0.1) * 17.0 * TAU,
                (u - 0.5) * 2.2 * TAU,
                u * 1e-6 - 5e-7,
            ] {
                assert_eq!(
                    wrap_angle_exact(v).to_bits(),
                    wrap_angle_general(v).to_bits(),
                    "{v:e}"
                );
            }
        }
    }

    #[test]
    fn fmod_tau_is_fmod_bit_for_bit() {
        let mut x = 1.0e-300f64;
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..200_000 {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            let y = (u - 0.5) * 220.0;
            for v in [
                x,
                -x,
                y,
                y * TAU,
                16.0 * TAU - 1e-13,
                16.0 * TAU,
                8.0 * TAU,
                -TAU,
            ] {
                assert_eq!(fmod_tau(v).to_bits(), libm::fmod(v, TAU).to_bits(), "{v:e}");
            }
            x *= 1.003;
        }
    }

    #[test]
    fn pow_positive_is_libm_pow_to_the_rounding_of_a_ln_x() {
        let mut x = 1.0e-12f64;
        while x < 1.0e12 {
            for a in [0.2, 0.5, 0.6, 1.0 / 3.0, 0.999, 0.001] {
                let want = libm::pow(x, a);
                let got = pow_positive(x, a);
                let y = a * libm::log(x);
                assert!(
                    ((got - want) / want).abs() <= (4.0 + 2.0 * y.abs()) * f64::EPSILON,
                    "{x:e}^{a}: {got:e} vs {want:e}"
                );
            }
            x *= 1.000_37;
        }
        assert_eq!(pow_positive(1.0, 0.2), 1.0);
        // A subnormal, and a power beyond the series' range.
        let tiny = pow_positive(1e-320, 0.2) / libm::pow(1e-320, 0.2);
        assert!((tiny - 1.0).abs() < 1e-13, "{tiny}");
        assert_eq!(pow_positive(1e300, 3.0), f64::INFINITY);
    }

    #[test]
    fn sig_pow_is_odd() {
        assert_eq!(sig_pow(0.0, 0.2), 0.0);
        assert!((sig_pow(-32.0, 0.2) + 2.0).abs() < 1e-12);
        assert!((sig_pow(32.0, 0.2) - 2.0).abs() < 1e-12);
    }
}
