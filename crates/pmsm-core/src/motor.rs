//! Motor parameters.

/// Parameters of a surface-mounted PMSM (Ld = Lq = Ls), SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MotorParams {
    /// Pole pairs `np`.
    pub pole_pairs: u32,
    /// Stator resistance per phase, ohm.
    pub rs_ohm: f64,
    /// Synchronous inductance Ls = Ld = Lq, henry.
    pub ls_h: f64,
    /// Permanent-magnet flux linkage, weber (peak, amplitude-invariant).
    pub psi_r_wb: f64,
    /// Rotor plus load inertia, kg m^2.
    pub j_kg_m2: f64,
    /// Viscous friction, N m s / rad.
    pub b_nm_s_rad: f64,
}

impl MotorParams {
    /// The motor of the paper's Table 1 (its "kg.m2" unit for L is a
    /// misprint for henry).
    pub const PAPER_TABLE1: MotorParams = MotorParams {
        pole_pairs: 4,
        rs_ohm: 9.7,
        ls_h: 26e-3,
        psi_r_wb: 0.084,
        j_kg_m2: 1.35e-4,
        b_nm_s_rad: 7.4e-5,
    };

    /// Pole pairs as a float, for arithmetic.
    #[inline]
    pub fn np(&self) -> f64 {
        self.pole_pairs as f64
    }

    /// Torque per ampere of q-axis current: `1.5 * np * psi_r`, N m / A.
    #[inline]
    pub fn torque_constant_nm_a(&self) -> f64 {
        1.5 * self.np() * self.psi_r_wb
    }

    /// Electrical time constant `Ls / Rs`, seconds.
    pub fn electrical_time_constant_s(&self) -> f64 {
        self.ls_h / self.rs_ohm
    }
}

impl Default for MotorParams {
    fn default() -> Self {
        Self::PAPER_TABLE1
    }
}
