//! The inverter's input: one of the eight vectors, or the gates off.
//!
//! # Vectors
//!
//! An ideal two-level inverter on a stiff DC bus: the latched vector gives
//! the phase voltages `pmsm_core::VoltageVector::alpha_beta_v(dc_bus_v)` for
//! the whole period (see [`crate::plant`]). V0 and V7 are an *active short
//! circuit*: the winding is shorted through three switches, and a spinning
//! magnet drives a braking current through it,
//! `Te = -1.5 np psi_r^2 w_e Rs / (Rs^2 + (w_e Ls)^2)` at steady state
//! (0.81 N m at 1000 rpm on Table 1: the motor stops within ~20 ms).
//!
//! # Gates off (pulse inhibit)
//!
//! [`InverterCommand::GatesOff`] blocks all six switches (a disabled drive,
//! Safe Torque Off). Current can then flow only through the free-wheeling
//! diodes, and the model is an ideal-diode bridge resolved per RK4 sub-step:
//!
//! - a phase carrying current `i_x > 0` (into the motor) conducts through its
//!   lower diode (leg at the negative rail), `i_x < 0` through its upper diode
//!   (leg at the positive rail). With all three conducting, the applied
//!   vector is the one whose leg states are those signs: the vector nearest
//!   to `-i_ab`, which opposes the current, so the bus only takes energy;
//! - a conducting phase whose current would reverse within a sub-step
//!   becomes *open* where it crosses zero: the sub-step is integrated up to
//!   that instant (found by linear interpolation of the phase current), the
//!   phase current set to exactly zero (the state projected onto the plane
//!   `i_x = 0`), and the rest of the sub-step integrated with the new
//!   conduction state. With one phase open
//!   the other two conduct in series across the bus; the model integrates
//!   exactly that (the projection of the machine equations onto the plane:
//!   it depends only on the two conducting legs). With two open, no current
//!   flows and only the mechanics are integrated: the motor coasts on
//!   friction and load;
//! - an open phase starts conducting when its terminal, left floating by the
//!   diodes, would leave the rails: with every phase open, when the largest
//!   line-to-line back-EMF exceeds `Vdc` (the pair of extreme phases
//!   conducts); with the other two conducting, when its own phase back-EMF
//!   exceeds `Vdc / 3` in magnitude (its floating potential is
//!   `Vdc / 2 + 1.5 e_x`).
//!
//! Consequences: a current of `|i|` decays to zero within
//! `Ls |i| / (Vdc / sqrt 3 - psi_r w_e)` (the diode voltage opposes it by at
//! least `Vdc / sqrt 3` along the current, whether three or two phases
//! conduct), and then stays zero as long as the line-to-line back-EMF peak
//! `sqrt 3 psi_r w_e` is below the bus: below [`gates_off_limit_speed_rad_s`]
//! (5103 rpm for Table 1 at 311 V). Above it the bridge rectifies: the
//! back-EMF pushes current into the bus in pulses around the line-to-line
//! peaks (uncontrolled generation), which brakes the motor.
//!
//! Neglected: diode forward drops and reverse recovery (a real bridge
//! starts conducting ~1-2 V later and decays the current ~1 % more slowly at
//! 311 V); the error of the interpolated zero crossing (second order in the
//! sub-step; the residual is removed by the projection); a phase that
//! would start conducting inside a sub-step starts at the next one; and the
//! bus itself: it stays stiff, absorbing what the diodes return (a real DC
//! link's capacitor would charge up a little: a 1 A current at 1000 rpm
//! returns about 20 mJ).

use pmsm_core::frames::inverse_clarke;
use pmsm_core::{AlphaBeta, MotorParams, VoltageVector};

use crate::dynamics::{Electrical, MachineState};

const SQRT3: f64 = 1.732_050_807_568_877_2;
const HALF_SQRT3: f64 = 0.866_025_403_784_438_6;

/// What the inverter does from the latch on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum InverterCommand {
    /// Apply this switching state.
    Vector(VoltageVector),
    /// All switches blocked (pulse inhibit): only the diodes conduct.
    GatesOff,
}

impl Default for InverterCommand {
    /// The plant's initial latch: V0, as before any command.
    fn default() -> Self {
        InverterCommand::Vector(VoltageVector::V0)
    }
}

impl From<VoltageVector> for InverterCommand {
    fn from(v: VoltageVector) -> Self {
        InverterCommand::Vector(v)
    }
}

impl InverterCommand {
    /// Whether this is [`InverterCommand::GatesOff`].
    pub const fn is_gates_off(self) -> bool {
        matches!(self, InverterCommand::GatesOff)
    }

    /// The vector, or `None` with the gates off.
    pub const fn vector(self) -> Option<VoltageVector> {
        match self {
            InverterCommand::Vector(v) => Some(v),
            InverterCommand::GatesOff => None,
        }
    }
}

/// Mechanical speed, rad/s, above which a motor with the gates off feeds
/// current into the bus through the diodes: where the line-to-line
/// back-EMF peak `sqrt 3 psi_r np w` equals `dc_bus_v` (infinite for a
/// motor without magnet flux).
pub fn gates_off_limit_speed_rad_s(motor: &MotorParams, dc_bus_v: f64) -> f64 {
    dc_bus_v / (SQRT3 * motor.psi_r_wb * motor.np())
}

/// Unit axes of phases a, b, c in the amplitude-invariant alpha-beta frame:
/// `i_x = i_ab . axis_x`.
const PHASE_AXES: [AlphaBeta; 3] = [
    AlphaBeta::new(1.0, 0.0),
    AlphaBeta::new(-0.5, HALF_SQRT3),
    AlphaBeta::new(-0.5, -HALF_SQRT3),
];

fn phases(v: AlphaBeta) -> [f64; 3] {
    let (a, b, c) = inverse_clarke(v);
    [a, b, c]
}

/// The vector with leg states `[Sa, Sb, Sc]` (true = positive rail).
fn vector_of_legs(s: [bool; 3]) -> VoltageVector {
    match s {
        [false, false, false] => VoltageVector::V0,
        [true, false, false] => VoltageVector::V1,
        [true, true, false] => VoltageVector::V2,
        [false, true, false] => VoltageVector::V3,
        [false, true, true] => VoltageVector::V4,
        [false, false, true] => VoltageVector::V5,
        [true, false, true] => VoltageVector::V6,
        [true, true, true] => VoltageVector::V7,
    }
}

/// The diode bridge's conduction state while the gates are off.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct DiodeBridge {
    /// Phases whose current is held at zero (their diodes both block).
    open: [bool; 3],
}

/// The terminal condition of one sub-step and the leg states it assumed.
#[derive(Debug, Clone, Copy)]
pub(crate) struct DiodeStep {
    pub electrical: Electrical,
    legs: [bool; 3],
    /// Bus power at the start, W: `Vdc` times the currents leaving through
    /// upper diodes (never positive). Phases that were open count zero.
    pub start_power_w: f64,
}

impl DiodeBridge {
    /// At the instant the gates go off: every phase with current conducts.
    pub fn at_gates_off(x: &MachineState) -> DiodeBridge {
        let i = phases(AlphaBeta::new(x.i_alpha_a, x.i_beta_a));
        DiodeBridge {
            open: i.map(|ix| ix == 0.0),
        }
    }

    /// Phases conducting (0, 2 or 3).
    pub fn conducting_phases(&self) -> u8 {
        self.open.iter().filter(|&&o| !o).count() as u8
    }

    /// Phases whose diodes both block.
    pub fn open_phases(&self) -> [bool; 3] {
        self.open
    }

    /// Which phases conduct during the (rest of the) sub-step starting at
    /// `x`, and the resulting terminal condition (back-EMF taken at its
    /// start). Phases in `hold_open` do not start conducting.
    pub fn begin_step(
        &mut self,
        m: &MotorParams,
        dc_bus_v: f64,
        x: &MachineState,
        hold_open: [bool; 3],
    ) -> DiodeStep {
        let was_open = self.open;
        let i = phases(AlphaBeta::new(x.i_alpha_a, x.i_beta_a));
        let (s, c) = libm::sincos(m.np() * x.theta_m_rad);
        let w_psi = m.np() * x.omega_m_rad_s * m.psi_r_wb;
        let e = phases(AlphaBeta::new(-w_psi * s, w_psi * c));
        let open_count = self.open.iter().filter(|&&o| o).count();
        if open_count >= 2 {
            // Floating neutral: the extreme pair conducts once its
            // line-to-line EMF beats the bus.
            let hi = argmax(e);
            let lo = argmax(e.map(|v| -v));
            if e[hi] - e[lo] > dc_bus_v && !hold_open[hi] && !hold_open[lo] {
                self.open = [true; 3];
                self.open[hi] = false;
                self.open[lo] = false;
            }
        }
        if self.conducting_phases() == 2 {
            // Two legs at opposite rails put the open terminal at
            // Vdc/2 + 1.5 e_x: it conducts once that leaves the rails.
            if let Some(z) = self.open.iter().position(|&o| o) {
                if 1.5 * e[z].abs() > 0.5 * dc_bus_v && !hold_open[z] {
                    self.open[z] = false;
                }
            }
        }
        // Current out of the phase flows through the upper diode; a phase
        // starting from zero (its current is zero up to the rounding of the
        // projection) goes to the rail its back-EMF pushes it toward.
        let legs = [0, 1, 2].map(|k| {
            if was_open[k] {
                e[k] > 0.0
            } else if i[k] < 0.0 {
                true
            } else if i[k] > 0.0 {
                false
            } else {
                e[k] > 0.0
            }
        });
        let u = vector_of_legs(legs).alpha_beta_v(dc_bus_v);
        let electrical = match self.conducting_phases() {
            3 => Electrical::Voltage(u),
            2 => match self.open.iter().position(|&o| o) {
                Some(z) => Electrical::OnePhaseOpen {
                    u,
                    open_axis: PHASE_AXES[z],
                },
                None => Electrical::Voltage(u),
            },
            _ => Electrical::NoCurrent,
        };
        DiodeStep {
            electrical,
            legs,
            start_power_w: upper_power_w(was_open.map(|o| !o), legs, i, dc_bus_v),
        }
    }

    /// Bus power at `x` under `step`'s legs, W, counting the phases that
    /// conduct now (after [`DiodeBridge::end_step`], never positive).
    pub fn bus_power_w(&self, step: &DiodeStep, x: &MachineState, dc_bus_v: f64) -> f64 {
        let i = phases(AlphaBeta::new(x.i_alpha_a, x.i_beta_a));
        upper_power_w(self.open.map(|o| !o), step.legs, i, dc_bus_v)
    }

    /// The first conducting phase whose current, integrated from `x0` to
    /// `x1` under `step`, went against its diode, and the fraction of the
    /// step where it crossed zero (linear interpolation, in `[0, 1)`).
    pub fn first_reversal(
        &self,
        step: &DiodeStep,
        x0: &MachineState,
        x1: &MachineState,
    ) -> Option<(usize, f64)> {
        let i0 = phases(AlphaBeta::new(x0.i_alpha_a, x0.i_beta_a));
        let i1 = phases(AlphaBeta::new(x1.i_alpha_a, x1.i_beta_a));
        let mut first: Option<(usize, f64)> = None;
        for k in 0..3 {
            if self.open[k] || !against(step.legs[k], i1[k]) {
                continue;
            }
            // i0 is on the diode's side (or zero), i1 beyond: i0 - i1 != 0.
            let f = (i0[k] / (i0[k] - i1[k])).clamp(0.0, 1.0);
            if first.is_none_or(|(_, g)| f < g) {
                first = Some((k, f));
            }
        }
        first
    }

    /// Phase `k`'s current reached zero: its diodes block from now on.
    pub fn open_phase(&mut self, k: usize) {
        if let Some(o) = self.open.get_mut(k) {
            *o = true;
        }
    }

    /// After a (part of a) sub-step: a conducting phase whose current went
    /// against its diode is set to zero and opens; with two open, all
    /// current is zero. With one open, re-projects onto `i_x = 0` (the
    /// crossing found by interpolation leaves a remainder, and rounding).
    pub fn end_step(&mut self, step: &DiodeStep, x: &mut MachineState) {
        let i = phases(AlphaBeta::new(x.i_alpha_a, x.i_beta_a));
        for ((open, &upper), &ik) in self.open.iter_mut().zip(&step.legs).zip(&i) {
            if against(upper, ik) {
                *open = true;
            }
        }
        match self.open.iter().filter(|&&o| o).count() {
            0 => {}
            1 => {
                if let Some(z) = self.open.iter().position(|&o| o) {
                    let a = PHASE_AXES[z];
                    let along = x.i_alpha_a * a.alpha + x.i_beta_a * a.beta;
                    x.i_alpha_a -= along * a.alpha;
                    x.i_beta_a -= along * a.beta;
                }
            }
            _ => {
                self.open = [true; 3];
                x.i_alpha_a = 0.0;
                x.i_beta_a = 0.0;
            }
        }
    }
}

/// `Vdc` times the currents of the `counted` phases whose leg is at the
/// positive rail: the power the bus delivers (the others sit at zero).
fn upper_power_w(counted: [bool; 3], legs: [bool; 3], i: [f64; 3], dc_bus_v: f64) -> f64 {
    let mut p = 0.0;
    for ((c, upper), ik) in counted.into_iter().zip(legs).zip(i) {
        if c && upper {
            p += dc_bus_v * ik;
        }
    }
    p
}

/// A current in the direction its leg's diode blocks (upper diode: only
/// current out of the motor, `i < 0`; lower: only `i > 0`).
fn against(upper: bool, i: f64) -> bool {
    if upper {
        i > 0.0
    } else {
        i < 0.0
    }
}

fn argmax(v: [f64; 3]) -> usize {
    let mut best = 0;
    for k in 1..3 {
        if v[k] > v[best] {
            best = k;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legs_map_to_their_vectors() {
        for v in VoltageVector::ALL {
            assert_eq!(vector_of_legs(v.switch_states()), v);
        }
    }

    #[test]
    fn phase_axes_read_the_phase_currents() {
        let i = AlphaBeta::new(0.7, -1.3);
        let (a, b, c) = inverse_clarke(i);
        for (axis, want) in PHASE_AXES.iter().zip([a, b, c]) {
            let got = i.alpha * axis.alpha + i.beta * axis.beta;
            assert!((got - want).abs() < 1e-15);
        }
    }

    #[test]
    fn limit_speed_of_table1_at_311_v() {
        let w = gates_off_limit_speed_rad_s(&MotorParams::PAPER_TABLE1, 311.0);
        // 311 / (sqrt 3 * 0.084 * 4) = 534.4 rad/s = 5103 rpm.
        assert!(
            (pmsm_core::units::rad_s_to_rpm(w) - 5103.2).abs() < 0.5,
            "{w}"
        );
    }

    #[test]
    fn sign_legs_give_the_vector_opposing_the_current() {
        // Currents in each 60-degree sector: the diode vector points within
        // 30 degrees of -i.
        for k in 0..12 {
            let ang = (k as f64 + 0.5) * core::f64::consts::PI / 6.0;
            let i = AlphaBeta::new(libm::cos(ang), libm::sin(ang));
            let legs = phases(i).map(|ix| ix < 0.0);
            let u = vector_of_legs(legs).alpha_beta_v(300.0);
            let cos = -(u.alpha * i.alpha + u.beta * i.beta) / u.magnitude();
            assert!(cos >= libm::cos(core::f64::consts::PI / 6.0) - 1e-12, "{k}");
        }
    }
}
