//! The FTC's `sig(x)^a = sign(x) |x|^a` for a fixed exponent `a`, from
//! tables made once for that `a`.
//!
//! `|x| = 2^k m` with `m` in `[1, 2)`; `m = c_i (1 + t)` with `c_i` the
//! centre of the `1/128`-wide interval holding `m` (its top 7 fraction
//! bits), so `|t| < 2^-8`. Then `|x|^a = 2^(k a) c_i^a (1 + t)^a`: the first
//! two factors from tables (`libm::pow` of exact arguments, each within an
//! ulp), the third the binomial series to `t^6` (the rest is below
//! `2^-56`). Relative error within `4 eps` of the exact power (tested
//! against `libm::pow` at `6 eps`, its own error included); outside
//! `2^-64 <= |x| < 2^64` the general [`crate::limits::sig_pow`] answers.

use crate::limits::sig_pow;

/// Table rows: the binary exponents `-64..64` and the 128 mantissa
/// intervals.
const EXPONENTS: usize = 128;
const EXPONENT_MIN: i64 = -64;
const INTERVALS: usize = 128;
/// Terms of the binomial series after the 1.
const SERIES_TERMS: usize = 6;

/// `c_i = 1 + (2 i + 1) / 256`, exact.
const CENTRES: [f64; INTERVALS] = {
    let mut c = [0.0; INTERVALS];
    let mut i = 0;
    while i < INTERVALS {
        c[i] = 1.0 + (2 * i + 1) as f64 / 256.0;
        i += 1;
    }
    c
};

/// `1 / c_i`, rounded.
const INV_CENTRES: [f64; INTERVALS] = {
    let mut c = [0.0; INTERVALS];
    let mut i = 0;
    while i < INTERVALS {
        c[i] = 1.0 / CENTRES[i];
        i += 1;
    }
    c
};

/// `sig(x)^a` for one `a`.
#[derive(Clone, PartialEq)]
pub(crate) struct SignedPower {
    alpha: f64,
    /// `(2^k)^a` for `k = -64..64`.
    pow2: [f64; EXPONENTS],
    /// `c_i^a`.
    pow_centres: [f64; INTERVALS],
    /// `binom(a, j)` for `j = 1..=6`.
    binomial: [f64; SERIES_TERMS],
}

impl core::fmt::Debug for SignedPower {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SignedPower")
            .field("alpha", &self.alpha)
            .finish_non_exhaustive()
    }
}

impl SignedPower {
    /// The tables for the exponent `alpha` (finite; the controllers check
    /// their range).
    pub(crate) fn new(alpha: f64) -> SignedPower {
        let mut pow2 = [0.0; EXPONENTS];
        for (j, p) in pow2.iter_mut().enumerate() {
            let k = j as i64 + EXPONENT_MIN;
            *p = libm::pow(f64::from_bits(((k + 1023) as u64) << 52), alpha);
        }
        let mut pow_centres = [0.0; INTERVALS];
        for (p, c) in pow_centres.iter_mut().zip(CENTRES) {
            *p = libm::pow(c, alpha);
        }
        let mut binomial = [0.0; SERIES_TERMS];
        let mut b = 1.0;
        for (j, coefficient) in binomial.iter_mut().enumerate() {
            b *= (alpha - j as f64) / (j as f64 + 1.0);
            *coefficient = b;
        }
        SignedPower {
            alpha,
            pow2,
            pow_centres,
            binomial,
        }
    }

    /// `sign(x) |x|^a`; 0 at 0.
    #[inline]
    pub(crate) fn eval(&self, x: f64) -> f64 {
        let bits = x.to_bits() & !(1u64 << 63);
        let k = (bits >> 52) as i64 - 1023;
        if !(EXPONENT_MIN..EXPONENT_MIN + EXPONENTS as i64).contains(&k) {
            // Zero, tiny, huge, infinite or NaN.
            return sig_pow(x, self.alpha);
        }
        let i = ((bits >> 45) & 0x7f) as usize;
        let m = f64::from_bits((bits & ((1u64 << 52) - 1)) | (1023u64 << 52));
        // m - c_i is exact (both in [1, 2), c_i on the 2^-8 grid).
        let t = (m - CENTRES[i]) * INV_CENTRES[i];
        let b = &self.binomial;
        let series =
            1.0 + t * (b[0] + t * (b[1] + t * (b[2] + t * (b[3] + t * (b[4] + t * b[5])))));
        (self.pow2[(k - EXPONENT_MIN) as usize] * self.pow_centres[i] * series).copysign(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_six_eps_of_libm_pow() {
        for a in [0.6, 0.2, 0.5, 1.0 / 3.0, 0.999, 0.001, 1.0] {
            let p = SignedPower::new(a);
            let mut x = 2.0f64.powi(-64);
            let mut worst: f64 = 0.0;
            while x < 2.0f64.powi(64) {
                for v in [x, libm::nextafter(x, 1.0e300)] {
                    let want = libm::pow(v, a);
                    let got = p.eval(v);
                    let rel = ((got - want) / want).abs() / f64::EPSILON;
                    worst = worst.max(rel);
                    assert!(rel <= 6.0, "{v:e}^{a}: {got:e} vs {want:e} ({rel} eps)");
                    assert_eq!(p.eval(-v), -got);
                }
                x *= 1.000_173;
            }
            std::println!("alpha {a}: worst {worst:.2} eps against libm::pow");
        }
    }

    #[test]
    fn outside_the_tables_is_the_general_power() {
        let p = SignedPower::new(0.6);
        assert_eq!(p.eval(0.0), 0.0);
        assert_eq!(p.eval(-0.0), 0.0);
        for v in [1e-30, -1e-30, 1e30, -3e300, 5e-324, f64::INFINITY] {
            assert_eq!(p.eval(v).to_bits(), sig_pow(v, 0.6).to_bits(), "{v:e}");
        }
        assert_eq!(p.eval(f64::NAN).to_bits(), sig_pow(f64::NAN, 0.6).to_bits());
    }
}
