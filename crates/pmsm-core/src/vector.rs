//! The eight voltage vectors of a two-level three-phase inverter.
//!
//! A switching state is three bits `(Sa, Sb, Sc)`: 1 connects the phase to
//! the positive rail, 0 to the negative rail. The six active vectors have
//! length `2/3 * Vdc` in the amplitude-invariant alpha-beta frame and sit
//! 60 degrees apart, V1 on the alpha axis:
//!
//! | vector | Sa Sb Sc | angle |
//! |---|---|---|
//! | V0 | 0 0 0 | zero |
//! | V1 | 1 0 0 | 0 deg |
//! | V2 | 1 1 0 | 60 deg |
//! | V3 | 0 1 0 | 120 deg |
//! | V4 | 0 1 1 | 180 deg |
//! | V5 | 0 0 1 | 240 deg |
//! | V6 | 1 0 1 | 300 deg |
//! | V7 | 1 1 1 | zero |

use crate::frames::AlphaBeta;

/// One switching state of the inverter; the discriminant is the vector index
/// used on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[repr(u8)]
pub enum VoltageVector {
    /// All lower switches on: a zero vector, an active short circuit of the
    /// winding (not the drive's safe state, which is gates off).
    #[default]
    V0 = 0,
    /// Sa Sb Sc = 1 0 0, at 0 degrees.
    V1 = 1,
    /// Sa Sb Sc = 1 1 0, at 60 degrees.
    V2 = 2,
    /// Sa Sb Sc = 0 1 0, at 120 degrees.
    V3 = 3,
    /// Sa Sb Sc = 0 1 1, at 180 degrees.
    V4 = 4,
    /// Sa Sb Sc = 0 0 1, at 240 degrees.
    V5 = 5,
    /// Sa Sb Sc = 1 0 1, at 300 degrees.
    V6 = 6,
    /// All upper switches on: the other zero vector.
    V7 = 7,
}

impl VoltageVector {
    /// All eight, in index order.
    pub const ALL: [VoltageVector; 8] = [
        VoltageVector::V0,
        VoltageVector::V1,
        VoltageVector::V2,
        VoltageVector::V3,
        VoltageVector::V4,
        VoltageVector::V5,
        VoltageVector::V6,
        VoltageVector::V7,
    ];

    /// The six active vectors V1..V6.
    pub const ACTIVE: [VoltageVector; 6] = [
        VoltageVector::V1,
        VoltageVector::V2,
        VoltageVector::V3,
        VoltageVector::V4,
        VoltageVector::V5,
        VoltageVector::V6,
    ];

    /// The vector with this wire index, or `None` above 7.
    pub const fn from_index(index: u8) -> Option<VoltageVector> {
        match index {
            0 => Some(VoltageVector::V0),
            1 => Some(VoltageVector::V1),
            2 => Some(VoltageVector::V2),
            3 => Some(VoltageVector::V3),
            4 => Some(VoltageVector::V4),
            5 => Some(VoltageVector::V5),
            6 => Some(VoltageVector::V6),
            7 => Some(VoltageVector::V7),
            _ => None,
        }
    }

    /// Active vector `k` in 1..=6, wrapping any integer onto that ring
    /// (k = 0 gives V6, k = 7 gives V1).
    #[inline]
    pub const fn active_wrapping(k: i32) -> VoltageVector {
        match (k - 1).rem_euclid(6) {
            0 => VoltageVector::V1,
            1 => VoltageVector::V2,
            2 => VoltageVector::V3,
            3 => VoltageVector::V4,
            4 => VoltageVector::V5,
            _ => VoltageVector::V6,
        }
    }

    /// The vector index 0..=7 (the wire code).
    pub const fn index(self) -> u8 {
        self as u8
    }

    /// V0 or V7: no voltage across the winding.
    pub const fn is_zero(self) -> bool {
        matches!(self, VoltageVector::V0 | VoltageVector::V7)
    }

    /// Switch states `[Sa, Sb, Sc]`, true = upper switch on.
    #[inline]
    pub const fn switch_states(self) -> [bool; 3] {
        match self {
            VoltageVector::V0 => [false, false, false],
            VoltageVector::V1 => [true, false, false],
            VoltageVector::V2 => [true, true, false],
            VoltageVector::V3 => [false, true, false],
            VoltageVector::V4 => [false, true, true],
            VoltageVector::V5 => [false, false, true],
            VoltageVector::V6 => [true, false, true],
            VoltageVector::V7 => [true, true, true],
        }
    }

    /// Phase-to-neutral voltages of a balanced wye load, in volts:
    /// `v_a = Vdc/3 * (2 Sa - Sb - Sc)` and cyclic.
    #[inline]
    pub fn phase_voltages_v(self, dc_bus_v: f64) -> [f64; 3] {
        // `2 Sa - Sb - Sc` and cyclic per vector: small integers, so the
        // products are those of the switch-state formula bit for bit.
        const PATTERNS: [[f64; 3]; 8] = {
            let mut p = [[0.0; 3]; 8];
            let mut i = 0;
            while i < 8 {
                let s = match VoltageVector::from_index(i as u8) {
                    Some(v) => v.switch_states(),
                    None => [false; 3],
                };
                let [sa, sb, sc] = [s[0] as u8 as f64, s[1] as u8 as f64, s[2] as u8 as f64];
                p[i] = [2.0 * sa - sb - sc, 2.0 * sb - sa - sc, 2.0 * sc - sa - sb];
                i += 1;
            }
            p
        };
        let k = dc_bus_v / 3.0;
        let [a, b, c] = PATTERNS[self.index() as usize];
        [k * a, k * b, k * c]
    }

    /// The vector in the amplitude-invariant alpha-beta frame, in volts.
    #[inline]
    pub fn alpha_beta_v(self, dc_bus_v: f64) -> AlphaBeta {
        let [a, b, c] = self.phase_voltages_v(dc_bus_v);
        crate::frames::clarke(a, b, c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn active_vectors_are_hexagon_corners() {
        for (k, v) in VoltageVector::ACTIVE.iter().enumerate() {
            let ab = v.alpha_beta_v(300.0);
            assert!((ab.magnitude() - 200.0).abs() < 1e-9, "{v:?}");
            let want = k as f64 * PI / 3.0;
            let diff = crate::units::wrap_delta_rad(ab.angle_rad() - want);
            assert!(diff.abs() < 1e-12, "{v:?}");
        }
        assert_eq!(VoltageVector::V0.alpha_beta_v(300.0).magnitude(), 0.0);
        assert_eq!(VoltageVector::V7.alpha_beta_v(300.0).magnitude(), 0.0);
    }

    #[test]
    fn index_round_trip_and_wrapping() {
        for v in VoltageVector::ALL {
            assert_eq!(VoltageVector::from_index(v.index()), Some(v));
        }
        assert_eq!(VoltageVector::from_index(8), None);
        assert_eq!(VoltageVector::active_wrapping(0), VoltageVector::V6);
        assert_eq!(VoltageVector::active_wrapping(7), VoltageVector::V1);
        assert_eq!(VoltageVector::active_wrapping(-1), VoltageVector::V5);
    }
}
