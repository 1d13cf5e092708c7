//! Electromagnetic torque from the estimated stator flux and the measured
//! current.

use pmsm_core::{AlphaBeta, MotorParams};

/// `Te = 1.5 * np * (psi_alpha * i_beta - psi_beta * i_alpha)`, N m
/// (amplitude-invariant Clarke, hence the 3/2).
#[inline]
pub fn estimate_torque_nm(psi_ab: AlphaBeta, i_ab: AlphaBeta, motor: &MotorParams) -> f64 {
    1.5 * motor.np() * psi_ab.cross(i_ab)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_core::Dq;

    #[test]
    fn matches_the_dq_torque_of_a_surface_pmsm() {
        let m = MotorParams::PAPER_TABLE1;
        let theta_e = 0.7;
        let i_dq = Dq::new(0.0, 4.0);
        let psi_dq = Dq::new(m.psi_r_wb + m.ls_h * i_dq.d, m.ls_h * i_dq.q);
        let te = estimate_torque_nm(
            psi_dq.to_alpha_beta(theta_e),
            i_dq.to_alpha_beta(theta_e),
            &m,
        );
        assert!((te - m.torque_constant_nm_a() * 4.0).abs() < 1e-12);
    }
}
