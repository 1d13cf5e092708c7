//! The machine equations and one RK4 step.
//!
//! Surface PMSM (Ld = Lq = Ls), integrated in the stationary alpha-beta
//! frame, where the inverter voltage is constant over a period and only the
//! back-EMF rotates (amplitude-invariant quantities):
//!
//! ```text
//! Ls di_ab/dt = u_ab - Rs i_ab - w_e psi_r (-sin th_e, cos th_e)
//! J  dw/dt    = Te - TL(t, w) - B w,   Te = 1.5 np psi_r i_q
//! dth_m/dt    = w,                     th_e = np th_m, w_e = np w
//! ```
//!
//! The model is exact for an SPMSM: no saturation, no iron loss, no slot
//! harmonics, sinusoidal back-EMF, balanced wye with floating neutral (the
//! zero sequence carries no current, so V0 and V7 are the same vector).
//!
//! With the gates off (see [`crate::inverter`]) a phase may be open: its
//! current is held at zero and the state moves in the plane `i_x = 0`
//! ([`Electrical::OnePhaseOpen`]), or no current flows at all
//! ([`Electrical::NoCurrent`]).

use pmsm_core::{AlphaBeta, MotorParams};

/// The motor's coefficients as the integrator uses them, computed once per
/// plant instead of in every derivative.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MotorConstants {
    np: f64,
    rs_ohm: f64,
    inv_ls: f64,
    /// `np psi_r`, V s/rad: back-EMF per mechanical rad/s.
    emf_wb: f64,
    /// `1.5 np psi_r`, N m/A.
    torque_constant_nm_a: f64,
    inv_j: f64,
    b_nm_s_rad: f64,
}

impl MotorConstants {
    pub fn new(m: &MotorParams) -> MotorConstants {
        MotorConstants {
            np: m.np(),
            rs_ohm: m.rs_ohm,
            inv_ls: 1.0 / m.ls_h,
            emf_wb: m.np() * m.psi_r_wb,
            torque_constant_nm_a: m.torque_constant_nm_a(),
            inv_j: 1.0 / m.j_kg_m2,
            b_nm_s_rad: m.b_nm_s_rad,
        }
    }

    /// Electrical angle of a mechanical angle, rad.
    pub fn electrical_rad(&self, theta_m_rad: f64) -> f64 {
        self.np * theta_m_rad
    }
}

/// `(sin, cos)` of the electrical angle `np theta_m` of a state, carried
/// from stage to stage by small rotations instead of a `sincos` each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RotorTrig {
    pub sin: f64,
    pub cos: f64,
}

/// Largest rotation [`RotorTrig::rotated`] takes by series, rad: there the
/// first omitted terms (`d^11 / 11!`, `d^12 / 12!`) are below 3e-19, far
/// under the rounding of the result. Larger ones (above ~40 000 rpm per
/// sub-step at 20 kHz / 8) fall back to `sincos`.
const SERIES_MAX_RAD: f64 = 0.1;
const SIN_3: f64 = -1.0 / 6.0;
const SIN_5: f64 = 1.0 / 120.0;
const SIN_7: f64 = -1.0 / 5040.0;
const SIN_9: f64 = 1.0 / 362_880.0;
const COS_2: f64 = -0.5;
const COS_4: f64 = 1.0 / 24.0;
const COS_6: f64 = -1.0 / 720.0;
const COS_8: f64 = 1.0 / 40_320.0;
const COS_10: f64 = -1.0 / 3_628_800.0;

impl RotorTrig {
    pub fn of(electrical_rad: f64) -> RotorTrig {
        let (sin, cos) = libm::sincos(electrical_rad);
        RotorTrig { sin, cos }
    }

    /// The trig of the angle `delta_rad` further on.
    #[inline(always)]
    pub fn rotated(self, delta_rad: f64) -> RotorTrig {
        let (sd, cd) = if delta_rad.abs() <= SERIES_MAX_RAD {
            let d2 = delta_rad * delta_rad;
            // Taylor series to d^9 and d^10, Horner form, by multiplication.
            let sd =
                delta_rad + delta_rad * d2 * (SIN_3 + d2 * (SIN_5 + d2 * (SIN_7 + d2 * SIN_9)));
            let cd = 1.0 + d2 * (COS_2 + d2 * (COS_4 + d2 * (COS_6 + d2 * (COS_8 + d2 * COS_10))));
            (sd, cd)
        } else {
            libm::sincos(delta_rad)
        };
        RotorTrig {
            sin: self.sin * cd + self.cos * sd,
            cos: self.cos * cd - self.sin * sd,
        }
    }
}

/// The integrated state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct MachineState {
    pub i_alpha_a: f64,
    pub i_beta_a: f64,
    pub omega_m_rad_s: f64,
    pub theta_m_rad: f64,
}

impl MachineState {
    fn plus(&self, k: &MachineState, h: f64) -> MachineState {
        MachineState {
            i_alpha_a: self.i_alpha_a + h * k.i_alpha_a,
            i_beta_a: self.i_beta_a + h * k.i_beta_a,
            omega_m_rad_s: self.omega_m_rad_s + h * k.omega_m_rad_s,
            theta_m_rad: self.theta_m_rad + h * k.theta_m_rad,
        }
    }

    /// The classic RK4 increment over a step, `sixth` = h / 6:
    /// sixth (k1 + 2 k2 + 2 k3 + k4), component by component.
    #[inline(always)]
    fn rk4_increment(
        sixth: f64,
        k1: &MachineState,
        k2: &MachineState,
        k3: &MachineState,
        k4: &MachineState,
    ) -> MachineState {
        let weigh = |a: f64, b: f64, c: f64, d: f64| sixth * (a + 2.0 * b + 2.0 * c + d);
        MachineState {
            i_alpha_a: weigh(k1.i_alpha_a, k2.i_alpha_a, k3.i_alpha_a, k4.i_alpha_a),
            i_beta_a: weigh(k1.i_beta_a, k2.i_beta_a, k3.i_beta_a, k4.i_beta_a),
            omega_m_rad_s: weigh(
                k1.omega_m_rad_s,
                k2.omega_m_rad_s,
                k3.omega_m_rad_s,
                k4.omega_m_rad_s,
            ),
            theta_m_rad: weigh(
                k1.theta_m_rad,
                k2.theta_m_rad,
                k3.theta_m_rad,
                k4.theta_m_rad,
            ),
        }
    }

    fn plus_increment(&self, d: &MachineState) -> MachineState {
        MachineState {
            i_alpha_a: self.i_alpha_a + d.i_alpha_a,
            i_beta_a: self.i_beta_a + d.i_beta_a,
            omega_m_rad_s: self.omega_m_rad_s + d.omega_m_rad_s,
            theta_m_rad: self.theta_m_rad + d.theta_m_rad,
        }
    }
}

/// Energy the step draws from the DC bus, J: the power 1.5 u.i at the
/// four RK4 stages, weighed as RK4 weighs them (`sixth` = h / 6).
#[inline(always)]
fn rk4_bus_energy_j(u: AlphaBeta, sixth: f64, stages: [&MachineState; 4]) -> f64 {
    let p = |y: &MachineState| 1.5 * (u.alpha * y.i_alpha_a + u.beta * y.i_beta_a);
    let [x1, x2, x3, x4] = stages;
    sixth * (p(x1) + 2.0 * p(x2) + 2.0 * p(x3) + p(x4))
}

/// What the terminals impose on the winding during one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Electrical {
    /// All three phases at a rail: the voltage `u_ab` (a vector).
    Voltage(AlphaBeta),
    /// Two phases at opposite rails, the third open: the current stays in
    /// the plane perpendicular to the open phase's unit axis `open_axis`
    /// (the open phase's leg state in `u` does not matter: the projection
    /// removes it).
    OnePhaseOpen { u: AlphaBeta, open_axis: AlphaBeta },
    /// Every phase open: no current, no torque.
    NoCurrent,
}

impl Electrical {
    fn voltage(self) -> AlphaBeta {
        match self {
            Electrical::Voltage(u) | Electrical::OnePhaseOpen { u, .. } => u,
            Electrical::NoCurrent => AlphaBeta::new(0.0, 0.0),
        }
    }
}

/// Time derivative of the state under the terminal condition `e` and load
/// torque `tl_nm`.
#[inline(always)]
fn derivative(
    m: &MotorParams,
    e: Electrical,
    x: &MachineState,
    tl_nm: f64,
    locked: bool,
) -> MachineState {
    let np = m.np();
    let (s, c) = libm::sincos(np * x.theta_m_rad);
    let emf_scale = np * x.omega_m_rad_s * m.psi_r_wb;
    let inv_ls = 1.0 / m.ls_h;
    let (di_alpha, di_beta) = match e {
        Electrical::Voltage(u) => (
            (u.alpha - m.rs_ohm * x.i_alpha_a + emf_scale * s) * inv_ls,
            (u.beta - m.rs_ohm * x.i_beta_a - emf_scale * c) * inv_ls,
        ),
        Electrical::OnePhaseOpen { u, open_axis: a } => {
            let da = (u.alpha - m.rs_ohm * x.i_alpha_a + emf_scale * s) * inv_ls;
            let db = (u.beta - m.rs_ohm * x.i_beta_a - emf_scale * c) * inv_ls;
            let along = da * a.alpha + db * a.beta;
            (da - along * a.alpha, db - along * a.beta)
        }
        Electrical::NoCurrent => (0.0, 0.0),
    };
    let (domega, dtheta) = if locked {
        (0.0, 0.0)
    } else {
        let te = m.torque_constant_nm_a() * (-x.i_alpha_a * s + x.i_beta_a * c);
        (
            (te - tl_nm - m.b_nm_s_rad * x.omega_m_rad_s) / m.j_kg_m2,
            x.omega_m_rad_s,
        )
    };
    MachineState {
        i_alpha_a: di_alpha,
        i_beta_a: di_beta,
        omega_m_rad_s: domega,
        theta_m_rad: dtheta,
    }
}

/// One classic RK4 step of length `h_s`. `load(offset_s, omega)` gives the
/// load torque `offset_s` into the step; it must be smooth over the step
/// (the caller splits the step at load breakpoints).
///
/// Returns the new state and the energy the DC bus delivered during the
/// step, J: `1.5 u . i` integrated with the same RK4 weights (what RK4 of
/// the system augmented with that integral gives). `u` is constant over
/// the step, and with an open phase its current is zero, so `1.5 u . i` is
/// the bus power `Vdc * sum(S_x i_x)` in every mode.
pub(crate) fn rk4_step(
    m: &MotorParams,
    e: Electrical,
    x: &MachineState,
    h_s: f64,
    locked: bool,
    load: impl Fn(f64, f64) -> f64,
) -> (MachineState, f64) {
    // One copy of the step per terminal condition: the emulator's answer
    // time is on the loop's critical path, and a per-derivative match on
    // `e` costs the vector case about half its speed.
    match e {
        Electrical::Voltage(u) => rk4_step_in(m, Electrical::Voltage(u), x, h_s, locked, load),
        Electrical::OnePhaseOpen { u, open_axis } => rk4_step_in(
            m,
            Electrical::OnePhaseOpen { u, open_axis },
            x,
            h_s,
            locked,
            load,
        ),
        Electrical::NoCurrent => rk4_step_in(m, Electrical::NoCurrent, x, h_s, locked, load),
    }
}

#[inline(always)]
fn rk4_step_in(
    m: &MotorParams,
    e: Electrical,
    x: &MachineState,
    h_s: f64,
    locked: bool,
    load: impl Fn(f64, f64) -> f64,
) -> (MachineState, f64) {
    let half = 0.5 * h_s;
    let k1 = derivative(m, e, x, load(0.0, x.omega_m_rad_s), locked);
    let x2 = x.plus(&k1, half);
    let k2 = derivative(m, e, &x2, load(half, x2.omega_m_rad_s), locked);
    let x3 = x.plus(&k2, half);
    let k3 = derivative(m, e, &x3, load(half, x3.omega_m_rad_s), locked);
    let x4 = x.plus(&k3, h_s);
    let k4 = derivative(m, e, &x4, load(h_s, x4.omega_m_rad_s), locked);
    let sixth = h_s / 6.0;
    let bus_energy_j = rk4_bus_energy_j(e.voltage(), sixth, [x, &x2, &x3, &x4]);
    let next = x.plus_increment(&MachineState::rk4_increment(sixth, &k1, &k2, &k3, &k4));
    (next, bus_energy_j)
}

/// Time derivative of the state under an applied vector `u`, with the
/// rotor's trig given (the hot path of [`rk4_step_vector`]).
#[inline(always)]
fn derivative_vector(
    k: &MotorConstants,
    u: AlphaBeta,
    x: &MachineState,
    trig: RotorTrig,
    tl_nm: f64,
    locked: bool,
) -> MachineState {
    let emf_scale = k.emf_wb * x.omega_m_rad_s;
    let di_alpha = (u.alpha - k.rs_ohm * x.i_alpha_a + emf_scale * trig.sin) * k.inv_ls;
    let di_beta = (u.beta - k.rs_ohm * x.i_beta_a - emf_scale * trig.cos) * k.inv_ls;
    let (domega, dtheta) = if locked {
        (0.0, 0.0)
    } else {
        let te = k.torque_constant_nm_a * (-x.i_alpha_a * trig.sin + x.i_beta_a * trig.cos);
        (
            (te - tl_nm - k.b_nm_s_rad * x.omega_m_rad_s) * k.inv_j,
            x.omega_m_rad_s,
        )
    };
    MachineState {
        i_alpha_a: di_alpha,
        i_beta_a: di_beta,
        omega_m_rad_s: domega,
        theta_m_rad: dtheta,
    }
}

/// [`rk4_step`] under an applied vector `u`, the integrator of every
/// powered period: the same classic RK4 (same stages, same weights, same
/// bus-energy quadrature), with the motor's coefficients precomputed and
/// the stage angles' trig obtained by rotating `trig` (that of `x`)
/// instead of calling `sincos` four times. Returns the new state, the bus
/// energy and the trig of the new state's angle.
pub(crate) fn rk4_step_vector(
    k: &MotorConstants,
    u: AlphaBeta,
    x: &MachineState,
    trig: RotorTrig,
    h_s: f64,
    locked: bool,
    load: impl Fn(f64, f64) -> f64,
) -> (MachineState, f64, RotorTrig) {
    let half = 0.5 * h_s;
    let k1 = derivative_vector(k, u, x, trig, load(0.0, x.omega_m_rad_s), locked);
    let x2 = x.plus(&k1, half);
    let t2 = trig.rotated(k.np * (half * k1.theta_m_rad));
    let k2 = derivative_vector(k, u, &x2, t2, load(half, x2.omega_m_rad_s), locked);
    let x3 = x.plus(&k2, half);
    let t3 = trig.rotated(k.np * (half * k2.theta_m_rad));
    let k3 = derivative_vector(k, u, &x3, t3, load(half, x3.omega_m_rad_s), locked);
    let x4 = x.plus(&k3, h_s);
    let t4 = trig.rotated(k.np * (h_s * k3.theta_m_rad));
    let k4 = derivative_vector(k, u, &x4, t4, load(h_s, x4.omega_m_rad_s), locked);
    let sixth = h_s / 6.0;
    let bus_energy_j = rk4_bus_energy_j(u, sixth, [x, &x2, &x3, &x4]);
    let increment = MachineState::rk4_increment(sixth, &k1, &k2, &k3, &k4);
    let next = x.plus_increment(&increment);
    (
        next,
        bus_energy_j,
        trig.rotated(k.np * increment.theta_m_rad),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotated_trig_matches_sincos() {
        // Bases up to 8 pi, the electrical angle range; the tolerance is the
        // rounding of `base + d` there (ulp(25) = 3.6e-15).
        for &base in &[0.0, 0.3, 1.7, -2.9, 5.5, 25.0] {
            let t = RotorTrig::of(base);
            for &d in &[0.0, 1e-9, -3e-4, 2.6e-3, 0.05, -0.1, 0.1000001, 0.7, -2.0] {
                let r = t.rotated(d);
                let (s, c) = libm::sincos(base + d);
                assert!((r.sin - s).abs() < 4e-15, "{base} {d}: {} vs {s}", r.sin);
                assert!((r.cos - c).abs() < 4e-15, "{base} {d}: {} vs {c}", r.cos);
            }
        }
    }
}
