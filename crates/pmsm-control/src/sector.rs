//! Stator-flux sector: sector k is centred on active vector Vk.

use crate::limits::wrap_angle_exact;
use core::f64::consts::PI;
use pmsm_core::AlphaBeta;

/// Sector 1..=6 of an angle (rad, any finite value, wrapped exactly).
/// Sector k spans `[(k-1)*60 - 30, (k-1)*60 + 30)` degrees, so sector 1 is
/// `[-30, 30)` and a boundary belongs to the sector it opens. A non-finite
/// angle gives sector 1 (callers reject such samples before this).
pub fn sector_of(angle_rad: f64) -> u8 {
    // Shift by +30 deg so each sector starts at a multiple of 60 deg.
    let shifted = wrap_angle_exact(angle_rad + PI / 6.0);
    let k = libm::floor(shifted / (PI / 3.0));
    if k.is_nan() || k < 0.0 {
        1
    } else if k >= 5.0 {
        6
    } else {
        k as u8 + 1
    }
}

/// [`sector_of`] of the flux vector's angle, from three comparisons instead
/// of an `atan2`: the lines at 30, 90 and 150 degrees split the plane into
/// the six sectors. Equal to `sector_of(psi.angle_rad())` but within a
/// rounding of a boundary; the zero vector is sector 1 (`atan2(0, 0) = 0`).
#[inline]
pub fn sector_of_flux(psi: AlphaBeta) -> u8 {
    const COS_30: f64 = 0.866_025_403_784_438_6;
    let (a, b) = (psi.alpha, psi.beta);
    // Angle in [30, 210), [90, 270), [150, 330) degrees.
    let from_30 = COS_30 * b - 0.5 * a >= 0.0;
    let from_90 = a <= 0.0;
    let from_150 = -COS_30 * b - 0.5 * a >= 0.0;
    match (from_30, from_90, from_150) {
        _ if a == 0.0 && b == 0.0 => 1,
        (false, false, false) => 1,
        (true, false, false) => 2,
        (true, true, false) => 3,
        (true, true, true) => 4,
        (false, true, true) => 5,
        (false, false, true) => 6,
        // Only a NaN or a rounding at the origin gets here.
        _ => sector_of(psi.angle_rad()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deg(d: f64) -> f64 {
        d * PI / 180.0
    }

    #[test]
    fn centres_and_boundaries() {
        for k in 1..=6u8 {
            let centre = (k as f64 - 1.0) * 60.0;
            assert_eq!(sector_of(deg(centre)), k, "centre of {k}");
            assert_eq!(sector_of(deg(centre - 30.0)), k, "opening edge of {k}");
            assert_eq!(
                sector_of(deg(centre - 30.0 - 1e-9)),
                if k == 1 { 6 } else { k - 1 }
            );
            assert_eq!(
                sector_of(deg(centre + 29.999_999)),
                k,
                "just before closing edge of {k}"
            );
        }
    }

    #[test]
    fn flux_sector_is_the_angle_sector() {
        assert_eq!(sector_of_flux(AlphaBeta::new(0.0, 0.0)), 1);
        for k in 0..36_000 {
            let ang = deg(k as f64 * 0.01 + 0.005);
            for r in [1e-6, 0.084, 0.2, 3.0] {
                let psi = AlphaBeta::new(r * libm::cos(ang), r * libm::sin(ang));
                assert_eq!(sector_of_flux(psi), sector_of(psi.angle_rad()), "{k} {r}");
            }
        }
    }

    #[test]
    fn wraps_any_angle() {
        assert_eq!(sector_of(deg(-30.0)), 1);
        assert_eq!(sector_of(deg(330.0)), 1);
        assert_eq!(sector_of(deg(-31.0)), 6);
        assert_eq!(sector_of(deg(720.0 + 125.0)), 3);
        assert_eq!(sector_of(-PI), 4);
        assert_eq!(sector_of(PI), 4);
        assert!((1..=6).contains(&sector_of(1e300)));
        assert_eq!(sector_of(f64::NAN), 1);
    }
}
