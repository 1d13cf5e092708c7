//! Reference frames and the Clarke/Park transforms.
//!
//! Clarke is amplitude-invariant: for balanced sinusoidal phase quantities of
//! peak `X`, the alpha-beta vector has length `X`. Power and torque therefore
//! carry the factor 3/2: `Te = 1.5 * np * (psi_a * i_b - psi_b * i_a)`.

use core::f64::consts::FRAC_1_SQRT_2;

const INV_SQRT3: f64 = 0.577_350_269_189_625_8;
const SQRT3: f64 = 1.732_050_807_568_877_2;

/// A vector in the stationary alpha-beta frame (alpha on the phase-a axis).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AlphaBeta {
    /// Component on the alpha (phase-a) axis.
    pub alpha: f64,
    /// Component on the beta axis, 90 degrees ahead of alpha.
    pub beta: f64,
}

/// A vector in the rotor d-q frame (d on the magnet axis).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Dq {
    /// Component on the d (magnet) axis.
    pub d: f64,
    /// Component on the q axis, 90 degrees ahead of d.
    pub q: f64,
}

/// Three phase currents in amperes; positive into the motor terminal.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseCurrents {
    /// Phase a current, A.
    pub a_a: f64,
    /// Phase b current, A.
    pub b_a: f64,
    /// Phase c current, A.
    pub c_a: f64,
}

impl AlphaBeta {
    /// A vector from its two components.
    pub const fn new(alpha: f64, beta: f64) -> Self {
        Self { alpha, beta }
    }

    /// Euclidean length of the vector.
    #[inline]
    pub fn magnitude(self) -> f64 {
        libm::hypot(self.alpha, self.beta)
    }

    /// Angle from the alpha axis, in `(-pi, pi]`.
    pub fn angle_rad(self) -> f64 {
        libm::atan2(self.beta, self.alpha)
    }

    /// Park transform into a frame rotated by `theta_e_rad`.
    pub fn to_dq(self, theta_e_rad: f64) -> Dq {
        let (s, c) = libm::sincos(theta_e_rad);
        Dq {
            d: self.alpha * c + self.beta * s,
            q: -self.alpha * s + self.beta * c,
        }
    }

    /// The z-component of `self x other` (alpha*beta' - beta*alpha').
    #[inline]
    pub fn cross(self, other: AlphaBeta) -> f64 {
        self.alpha * other.beta - self.beta * other.alpha
    }
}

impl core::ops::Add for AlphaBeta {
    type Output = AlphaBeta;
    #[inline]
    fn add(self, o: AlphaBeta) -> AlphaBeta {
        AlphaBeta::new(self.alpha + o.alpha, self.beta + o.beta)
    }
}

impl core::ops::Sub for AlphaBeta {
    type Output = AlphaBeta;
    #[inline]
    fn sub(self, o: AlphaBeta) -> AlphaBeta {
        AlphaBeta::new(self.alpha - o.alpha, self.beta - o.beta)
    }
}

impl core::ops::Mul<f64> for AlphaBeta {
    type Output = AlphaBeta;
    #[inline]
    fn mul(self, k: f64) -> AlphaBeta {
        AlphaBeta::new(self.alpha * k, self.beta * k)
    }
}

impl Dq {
    /// A vector from its two components.
    pub const fn new(d: f64, q: f64) -> Self {
        Self { d, q }
    }

    /// Inverse Park transform from a frame at `theta_e_rad`.
    pub fn to_alpha_beta(self, theta_e_rad: f64) -> AlphaBeta {
        let (s, c) = libm::sincos(theta_e_rad);
        AlphaBeta {
            alpha: self.d * c - self.q * s,
            beta: self.d * s + self.q * c,
        }
    }
}

impl PhaseCurrents {
    /// Phase currents from two measured phases of a wye winding with no
    /// neutral connection (`i_c = -i_a - i_b`).
    #[inline]
    pub fn from_two(a_a: f64, b_a: f64) -> Self {
        Self {
            a_a,
            b_a,
            c_a: -a_a - b_a,
        }
    }

    /// Amplitude-invariant Clarke transform; the zero-sequence part is dropped.
    #[inline]
    pub fn to_alpha_beta(self) -> AlphaBeta {
        clarke(self.a_a, self.b_a, self.c_a)
    }
}

/// Amplitude-invariant Clarke transform of any three-phase quantity.
#[inline]
pub fn clarke(a: f64, b: f64, c: f64) -> AlphaBeta {
    AlphaBeta {
        alpha: (2.0 * a - b - c) / 3.0,
        beta: (b - c) * INV_SQRT3,
    }
}

/// Inverse amplitude-invariant Clarke transform (no zero sequence).
pub fn inverse_clarke(v: AlphaBeta) -> (f64, f64, f64) {
    let a = v.alpha;
    let b = -0.5 * v.alpha + 0.5 * SQRT3 * v.beta;
    let c = -0.5 * v.alpha - 0.5 * SQRT3 * v.beta;
    (a, b, c)
}

/// RMS of a sinusoid of the given peak; handy in reports.
pub fn peak_to_rms(peak: f64) -> f64 {
    peak * FRAC_1_SQRT_2
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn clarke_is_amplitude_invariant() {
        for k in 0..36 {
            let th = k as f64 * PI / 18.0;
            let i =
                PhaseCurrents::from_two(2.0 * libm::cos(th), 2.0 * libm::cos(th - 2.0 * PI / 3.0));
            let ab = i.to_alpha_beta();
            assert!((ab.magnitude() - 2.0).abs() < 1e-12);
            assert!((ab.alpha - 2.0 * libm::cos(th)).abs() < 1e-12);
            assert!((ab.beta - 2.0 * libm::sin(th)).abs() < 1e-12);
        }
    }

    #[test]
    fn park_round_trip_and_alignment() {
        let v = AlphaBeta::new(0.3, -1.2);
        let th = 1.234;
        let back = v.to_dq(th).to_alpha_beta(th);
        assert!((back.alpha - v.alpha).abs() < 1e-12 && (back.beta - v.beta).abs() < 1e-12);
        // A vector along the rotor axis has only a d component.
        let along = Dq::new(1.0, 0.0).to_alpha_beta(th);
        let dq = along.to_dq(th);
        assert!((dq.d - 1.0).abs() < 1e-12 && dq.q.abs() < 1e-12);
    }

    #[test]
    fn inverse_clarke_round_trip() {
        let v = AlphaBeta::new(0.7, 0.2);
        let (a, b, c) = inverse_clarke(v);
        let back = clarke(a, b, c);
        assert!((back.alpha - v.alpha).abs() < 1e-12 && (back.beta - v.beta).abs() < 1e-12);
        assert!((a + b + c).abs() < 1e-12);
    }
}
