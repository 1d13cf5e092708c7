//! `sincos` of the angles a sample carries, inlined.
//!
//! [`sincos`]: a table of `(sin, cos)` at the 128 multiples of `pi / 64`
//! and the addition theorem with short Taylor series of the remainder
//! (`|r| <= pi / 128`), for `0 <= x < 32 pi`. Each result is within
//! `1.2e-16` of the exact value (the table's rounding, the last addition's
//! rounding and below `1e-17` from the rest; tested against `libm::sincos`
//! at `1 eps = 2.2e-16`), against libm's `sincos` at 90 instructions
//! about 40. Any other argument goes to [`sincos_libm`].
//!
//! [`sincos_libm`]: libm's `sincos` (fdlibm's argument reduction by one to
//! three parts of `pi / 2` and its sine and cosine kernels) step for step
//! for `2^-27 sqrt 2 <= x <= 9 pi / 4`, so bit for bit libm's (tested),
//! inlined; the NaN, tiny and large-argument paths stay with
//! `libm::sincos`.

// fdlibm's constants as it writes them (to the last digit given).
#![allow(clippy::excessive_precision, clippy::approx_constant)]

/// Table steps over a turn.
const STEPS: usize = 128;
/// `pi / 64` in two parts: `PIO2_1 / 32` (33 bits, so `n` times it is
/// exact for `n < 2^20`) and `PIO2_1T / 32`.
const STEP_HI: f64 = PIO2_1 / 32.0;
const STEP_LO: f64 = PIO2_1T / 32.0;
/// `64 / pi`.
const INV_STEP: f64 = INV_PIO2 * 32.0;

/// `(sin, cos)` of `k pi / 64` for `k = 0..128`, each rounded to nearest
/// (generated with 50-digit arithmetic).
#[allow(clippy::excessive_precision, clippy::approx_constant)]
const TABLE: [(f64, f64); STEPS] = [
    (0.0, 1.0),
    (0.049067674327418015, 0.9987954562051724),
    (0.0980171403295606, 0.9951847266721969),
    (0.14673047445536175, 0.989176509964781),
    (0.19509032201612828, 0.9807852804032304),
    (0.2429801799032639, 0.970031253194544),
    (0.2902846772544624, 0.9569403357322088),
    (0.33688985339222005, 0.9415440651830208),
    (0.3826834323650898, 0.9238795325112867),
    (0.4275550934302821, 0.9039892931234433),
    (0.47139673682599764, 0.881921264348355),
    (0.5141027441932218, 0.8577286100002721),
    (0.5555702330196022, 0.8314696123025452),
    (0.5956993044924334, 0.8032075314806449),
    (0.6343932841636455, 0.773010453362737),
    (0.6715589548470184, 0.7409511253549591),
    (0.7071067811865476, 0.7071067811865476),
    (0.7409511253549591, 0.6715589548470184),
    (0.773010453362737, 0.6343932841636455),
    (0.8032075314806449, 0.5956993044924334),
    (0.8314696123025452, 0.5555702330196022),
    (0.8577286100002721, 0.5141027441932218),
    (0.881921264348355, 0.47139673682599764),
    (0.9039892931234433, 0.4275550934302821),
    (0.9238795325112867, 0.3826834323650898),
    (0.9415440651830208, 0.33688985339222005),
    (0.9569403357322088, 0.2902846772544624),
    (0.970031253194544, 0.2429801799032639),
    (0.9807852804032304, 0.19509032201612828),
    (0.989176509964781, 0.14673047445536175),
    (0.9951847266721969, 0.0980171403295606),
    (0.9987954562051724, 0.049067674327418015),
    (1.0, -5.053478687678417e-52),
    (0.9987954562051724, -0.049067674327418015),
    (0.9951847266721969, -0.0980171403295606),
    (0.989176509964781, -0.14673047445536175),
    (0.9807852804032304, -0.19509032201612828),
    (0.970031253194544, -0.2429801799032639),
    (0.9569403357322088, -0.2902846772544624),
    (0.9415440651830208, -0.33688985339222005),
    (0.9238795325112867, -0.3826834323650898),
    (0.9039892931234433, -0.4275550934302821),
    (0.881921264348355, -0.47139673682599764),
    (0.8577286100002721, -0.5141027441932218),
    (0.8314696123025452, -0.5555702330196022),
    (0.8032075314806449, -0.5956993044924334),
    (0.773010453362737, -0.6343932841636455),
    (0.7409511253549591, -0.6715589548470184),
    (0.7071067811865476, -0.7071067811865476),
    (0.6715589548470184, -0.7409511253549591),
    (0.6343932841636455, -0.773010453362737),
    (0.5956993044924334, -0.8032075314806449),
    (0.5555702330196022, -0.8314696123025452),
    (0.5141027441932218, -0.8577286100002721),
    (0.47139673682599764, -0.881921264348355),
    (0.4275550934302821, -0.9039892931234433),
    (0.3826834323650898, -0.9238795325112867),
    (0.33688985339222005, -0.9415440651830208),
    (0.2902846772544624, -0.9569403357322088),
    (0.2429801799032639, -0.970031253194544),
    (0.19509032201612828, -0.9807852804032304),
    (0.14673047445536175, -0.989176509964781),
    (0.0980171403295606, -0.9951847266721969),
    (0.049067674327418015, -0.9987954562051724),
    (-1.0106957375356833e-51, -1.0),
    (-0.049067674327418015, -0.9987954562051724),
    (-0.0980171403295606, -0.9951847266721969),
    (-0.14673047445536175, -0.989176509964781),
    (-0.19509032201612828, -0.9807852804032304),
    (-0.2429801799032639, -0.970031253194544),
    (-0.2902846772544624, -0.9569403357322088),
    (-0.33688985339222005, -0.9415440651830208),
    (-0.3826834323650898, -0.9238795325112867),
    (-0.4275550934302821, -0.9039892931234433),
    (-0.47139673682599764, -0.881921264348355),
    (-0.5141027441932218, -0.8577286100002721),
    (-0.5555702330196022, -0.8314696123025452),
    (-0.5956993044924334, -0.8032075314806449),
    (-0.6343932841636455, -0.773010453362737),
    (-0.6715589548470184, -0.7409511253549591),
    (-0.7071067811865476, -0.7071067811865476),
    (-0.7409511253549591, -0.6715589548470184),
    (-0.773010453362737, -0.6343932841636455),
    (-0.8032075314806449, -0.5956993044924334),
    (-0.8314696123025452, -0.5555702330196022),
    (-0.8577286100002721, -0.5141027441932218),
    (-0.881921264348355, -0.47139673682599764),
    (-0.9039892931234433, -0.4275550934302821),
    (-0.9238795325112867, -0.3826834323650898),
    (-0.9415440651830208, -0.33688985339222005),
    (-0.9569403357322088, -0.2902846772544624),
    (-0.970031253194544, -0.2429801799032639),
    (-0.9807852804032304, -0.19509032201612828),
    (-0.989176509964781, -0.14673047445536175),
    (-0.9951847266721969, -0.0980171403295606),
    (-0.9987954562051724, -0.049067674327418015),
    (-1.0, 4.188808316395721e-51),
    (-0.9987954562051724, 0.049067674327418015),
    (-0.9951847266721969, 0.0980171403295606),
    (-0.989176509964781, 0.14673047445536175),
    (-0.9807852804032304, 0.19509032201612828),
    (-0.970031253194544, 0.2429801799032639),
    (-0.9569403357322088, 0.2902846772544624),
    (-0.9415440651830208, 0.33688985339222005),
    (-0.9238795325112867, 0.3826834323650898),
    (-0.9039892931234433, 0.4275550934302821),
    (-0.881921264348355, 0.47139673682599764),
    (-0.8577286100002721, 0.5141027441932218),
    (-0.8314696123025452, 0.5555702330196022),
    (-0.8032075314806449, 0.5956993044924334),
    (-0.773010453362737, 0.6343932841636455),
    (-0.7409511253549591, 0.6715589548470184),
    (-0.7071067811865476, 0.7071067811865476),
    (-0.6715589548470184, 0.7409511253549591),
    (-0.6343932841636455, 0.773010453362737),
    (-0.5956993044924334, 0.8032075314806449),
    (-0.5555702330196022, 0.8314696123025452),
    (-0.5141027441932218, 0.8577286100002721),
    (-0.47139673682599764, 0.881921264348355),
    (-0.4275550934302821, 0.9039892931234433),
    (-0.3826834323650898, 0.9238795325112867),
    (-0.33688985339222005, 0.9415440651830208),
    (-0.2902846772544624, 0.9569403357322088),
    (-0.2429801799032639, 0.970031253194544),
    (-0.19509032201612828, 0.9807852804032304),
    (-0.14673047445536175, 0.989176509964781),
    (-0.0980171403295606, 0.9951847266721969),
    (-0.049067674327418015, 0.9987954562051724),
];

/// `(sin x, cos x)` within `1.2e-16` (module docs).
#[inline]
pub(crate) fn sincos(x: f64) -> (f64, f64) {
    if !(0.0..16.0 * core::f64::consts::TAU).contains(&x) {
        return sincos_libm(x);
    }
    let f_n = (x * INV_STEP + TO_INT) - TO_INT;
    let n = f_n as i64;
    // Exact (Sterbenz) for n >= 1, and x itself for n = 0.
    let r = (x - f_n * STEP_HI) - f_n * STEP_LO;
    let r2 = r * r;
    // sin r and 1 - cos r to r^7 and r^8: the rest is below 1e-20.
    let sin_r = r + r * r2 * (-1.0 / 6.0 + r2 * (1.0 / 120.0 + r2 * (-1.0 / 5040.0)));
    let one_minus_cos_r =
        r2 * (0.5 - r2 * (1.0 / 24.0 - r2 * (1.0 / 720.0 - r2 * (1.0 / 40_320.0))));
    let (s, c) = TABLE[(n as usize) & (STEPS - 1)];
    (
        s + (c * sin_r - s * one_minus_cos_r),
        c - (s * sin_r + c * one_minus_cos_r),
    )
}

/// `pi / 2` in parts, as fdlibm splits it: the first 33 bits, the next 33
/// bits, and the rest.
const INV_PIO2: f64 = 6.366_197_723_675_813_824_33e-1;
const PIO2_1: f64 = 1.570_796_326_734_125_614_17e0;
const PIO2_1T: f64 = 6.077_100_506_506_192_249_32e-11;
const PIO2_2: f64 = 6.077_100_506_303_965_976_60e-11;
const PIO2_2T: f64 = 2.022_266_248_795_950_631_54e-21;
const PIO2_3: f64 = 2.022_266_248_711_166_455_80e-21;
const PIO2_3T: f64 = 8.478_427_660_368_899_569_97e-32;
/// `1.5 / eps`: adding it rounds to an integer.
const TO_INT: f64 = 1.5 / f64::EPSILON;

/// `(sin x, cos x)`, bit for bit `libm::sincos(x)`.
#[inline]
pub(crate) fn sincos_libm(x: f64) -> (f64, f64) {
    // The high word with its sign: a negative x is above the range.
    let ix = (x.to_bits() >> 32) as u32;
    if !(0x3e46_a09e..=0x401c_463b).contains(&ix) {
        return libm::sincos(x);
    }
    if ix <= 0x3fe9_21fb {
        return (k_sin(x, 0.0, false), k_cos(x, 0.0));
    }
    let (n, y0, y1) = rem_pio2(x, ix);
    let s = k_sin(y0, y1, true);
    let c = k_cos(y0, y1);
    match n & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// `x - n pi/2` as `y0 + y1` for `pi/4 < x <= 9 pi/4`, with fdlibm's choice
/// of `n` (by the high word) and of the reduction per quadrant.
#[inline]
fn rem_pio2(x: f64, ix: u32) -> (i32, f64, f64) {
    if ix <= 0x400f_6a7a {
        if (ix & 0xfffff) == 0x921fb {
            return medium(x, ix);
        }
        if ix <= 0x4002_d97c {
            fixed::<1>(x)
        } else {
            fixed::<2>(x)
        }
    } else if ix <= 0x4015_fdbc {
        if ix == 0x4012_d97c {
            return medium(x, ix);
        }
        fixed::<3>(x)
    } else {
        if ix == 0x4019_21fb {
            return medium(x, ix);
        }
        fixed::<4>(x)
    }
}

/// One reduction by `N pi/2` (good to 85 bits away from a multiple).
#[inline]
fn fixed<const N: i32>(x: f64) -> (i32, f64, f64) {
    let n = N as f64;
    let z = x - n * PIO2_1;
    let y0 = z - n * PIO2_1T;
    let y1 = (z - y0) - n * PIO2_1T;
    (N, y0, y1)
}

/// Near a multiple of `pi/2`: up to three rounds of reduction.
#[cold]
fn medium(x: f64, ix: u32) -> (i32, f64, f64) {
    let f_n = (x * INV_PIO2 + TO_INT) - TO_INT;
    let n = f_n as i32;
    let mut r = x - f_n * PIO2_1;
    let mut w = f_n * PIO2_1T;
    let mut y0 = r - w;
    let ex = (ix >> 20) as i32;
    let ey = (y0.to_bits() >> 52) as i32 & 0x7ff;
    if ex - ey > 16 {
        let t = r;
        w = f_n * PIO2_2;
        r = t - w;
        w = f_n * PIO2_2T - ((t - r) - w);
        y0 = r - w;
        let ey = (y0.to_bits() >> 52) as i32 & 0x7ff;
        if ex - ey > 49 {
            let t = r;
            w = f_n * PIO2_3;
            r = t - w;
            w = f_n * PIO2_3T - ((t - r) - w);
            y0 = r - w;
        }
    }
    let y1 = (r - y0) - w;
    (n, y0, y1)
}

/// fdlibm's sine kernel on `[-pi/4, pi/4]`, `y` the tail of `x`.
#[inline]
#[allow(clippy::excessive_precision)]
fn k_sin(x: f64, y: f64, has_tail: bool) -> f64 {
    const S1: f64 = -1.666_666_666_666_663_243_48e-1;
    const S2: f64 = 8.333_333_333_322_489_461_24e-3;
    const S3: f64 = -1.984_126_982_985_794_931_34e-4;
    const S4: f64 = 2.755_731_370_707_006_767_89e-6;
    const S5: f64 = -2.505_076_025_340_686_341_95e-8;
    const S6: f64 = 1.589_690_995_211_550_102_21e-10;
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * x;
    if has_tail {
        x - ((z * (0.5 * y - v * r) - y) - v * S1)
    } else {
        x + v * (S1 + z * r)
    }
}

/// fdlibm's cosine kernel on `[-pi/4, pi/4]`, `y` the tail of `x`.
#[inline]
#[allow(clippy::excessive_precision)]
fn k_cos(x: f64, y: f64) -> f64 {
    const C1: f64 = 4.166_666_666_666_660_190_37e-2;
    const C2: f64 = -1.388_888_888_887_410_957_49e-3;
    const C3: f64 = 2.480_158_728_947_672_941_78e-5;
    const C4: f64 = -2.755_731_435_139_066_330_35e-7;
    const C5: f64 = 2.087_572_321_298_174_827_90e-9;
    const C6: f64 = -1.135_964_755_778_819_482_65e-11;
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    w + (((1.0 - w) - hz) + (z * r - x * y))
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::{FRAC_PI_2, PI, TAU};

    fn same(x: f64) {
        let (s, c) = sincos_libm(x);
        let (ls, lc) = libm::sincos(x);
        assert_eq!(
            (s.to_bits(), c.to_bits()),
            (ls.to_bits(), lc.to_bits()),
            "{x:e}"
        );
    }

    #[test]
    fn table_sincos_is_within_one_eps_of_libm() {
        let mut worst: f64 = 0.0;
        let mut check = |x: f64| {
            let (s, c) = sincos(x);
            let (ls, lc) = libm::sincos(x);
            let e = (s - ls).abs().max((c - lc).abs());
            worst = worst.max(e);
            assert!(e <= f64::EPSILON, "{x:e}: {e:e}");
        };
        let mut x = 0.0;
        while x < 16.0 * TAU {
            check(x);
            x += 7.3e-6;
        }
        for k in 0..=2048 {
            let c = k as f64 * PI / 64.0;
            for v in [
                c,
                libm::nextafter(c, 1e3),
                libm::nextafter(c, -1.0).max(0.0),
            ] {
                check(v);
                check(v + PI / 128.0);
                check((v - PI / 128.0).max(0.0));
            }
        }
        let mut seed = 0x1405_7b7e_f767_814fu64;
        for _ in 0..300_000 {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            check((seed >> 11) as f64 / (1u64 << 53) as f64 * TAU);
        }
        std::println!("table sincos: worst {worst:e} against libm::sincos");
        // Outside the table's range: libm's, bit for bit.
        for v in [-0.5, -TAU, 16.0 * TAU, 1e300] {
            assert_eq!(sincos(v), libm::sincos(v), "{v}");
        }
        assert!(sincos(f64::NAN).0.is_nan());
    }

    #[test]
    fn equals_libm_sincos_bit_for_bit() {
        // A dense sweep over [0, 2.3 pi], around every multiple of pi/4 and
        // every high-word threshold of the reduction, and random arguments.
        let mut x = 0.0;
        while x < 2.3 * PI {
            same(x);
            x += 1.3e-5;
        }
        for k in 0..=9 {
            let c = k as f64 * FRAC_PI_2 / 2.0;
            let mut v = c;
            let mut u = c;
            for _ in 0..2000 {
                same(v);
                same(u);
                v = libm::nextafter(v, 10.0);
                u = libm::nextafter(u, -10.0);
            }
        }
        for hi in [
            0x3e46_a09eu64,
            0x3fe9_21fb,
            0x4002_d97c,
            0x400f_6a7a,
            0x4012_d97c,
            0x4015_fdbc,
            0x4019_21fb,
            0x401c_463b,
        ] {
            for lo in [0u64, 1, 0x5444_2d18, 0xffff_ffff] {
                let v = f64::from_bits((hi << 32) | lo);
                same(v);
                same(libm::nextafter(f64::from_bits((hi + 1) << 32), 0.0));
            }
        }
        let mut seed = 0x853c_49e6_748f_ea9bu64;
        for _ in 0..300_000 {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            same(u * TAU);
            same((u - 0.5) * 40.0);
        }
        for v in [
            0.0,
            -0.0,
            1e-300,
            1e-9,
            1e300,
            f64::NAN,
            f64::INFINITY,
            -TAU,
        ] {
            let (s, c) = sincos_libm(v);
            let (ls, lc) = libm::sincos(v);
            assert!(s.to_bits() == ls.to_bits() || (s.is_nan() && ls.is_nan()));
            assert!(c.to_bits() == lc.to_bits() || (c.is_nan() && lc.is_nan()));
        }
    }
}
