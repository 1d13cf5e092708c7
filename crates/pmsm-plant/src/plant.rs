//! The plant: motor + inverter + sensors + load stand, advanced period by
//! period.
//!
//! # Timing: the one-sample delay lives here
//!
//! At a boundary `t_k` the drive samples ([`Plant::sample`]); the controller
//! computes `v_k` from that sample and hands it to
//! [`Plant::advance_period`]`(v_k)`. That call integrates `[t_k, t_{k+1}]`
//! with the vector latched by the *previous* call (`v_{k-1}`, V0 before the
//! first call) and then latches `v_k`, which therefore acts during
//! `[t_{k+1}, t_{k+2}]`: the computation delay of a real drive.
//!
//! The latch holds an [`InverterCommand`]: a vector
//! ([`Plant::advance_period`], [`Plant::advance`], [`Plant::try_advance`])
//! or the gates off ([`Plant::advance_period_inverter`],
//! [`Plant::try_advance_inverter`]). The same delay applies to both.
//!
//! # Inverter
//!
//! An ideal two-level inverter on a stiff DC bus: the latched vector gives
//! the phase voltages `pmsm_core::VoltageVector::alpha_beta_v(dc_bus_v)` for
//! the whole period. No dead time, no device drops, no bus ripple: with DTC
//! the vector is held a whole 50 us period, so a ~1 us dead time would
//! change the applied volt-seconds by about 2 % and only around current
//! zero crossings; the study compares speed controllers, not inverters.
//! With the gates off only the free-wheeling diodes conduct: the model and
//! what it neglects are in [`crate::inverter`].

use pmsm_core::frames::inverse_clarke;
use pmsm_core::units::wrap_angle_rad;
use pmsm_core::{scaling, AlphaBeta, Dq, RawSample, SensorSample, VoltageVector, SAMPLE_PERIOD_S};

use crate::clock::{ps_to_s, s_to_ps, span_s};
use crate::config::{CurrentSensorModel, EncoderModel, PlantConfig};
use crate::dynamics::{
    rk4_step, rk4_step_vector, Electrical, MachineState, MotorConstants, RotorTrig,
};
use crate::error::PlantError;
use crate::inverter::{DiodeBridge, InverterCommand};
use crate::load::LoadStand;

/// Longest single `advance` accepted, s (a free-running emulator that stalls
/// longer than this should resynchronise rather than integrate the gap).
pub const MAX_ADVANCE_S: f64 = 1.0;

/// True values of the plant at its present time, for logging.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantState {
    /// The plant's time, s.
    pub time_s: f64,
    /// Mechanical rotor speed.
    pub omega_m_rad_s: f64,
    /// Mechanical angle in `[0, 2 pi)`.
    pub theta_m_rad: f64,
    /// Electrical angle `np * theta_m`, in `[0, 2 pi)`.
    pub theta_e_rad: f64,
    /// d-axis current.
    pub i_d_a: f64,
    /// q-axis current.
    pub i_q_a: f64,
    /// Stator current in the alpha-beta frame, A.
    pub i_ab: AlphaBeta,
    /// Stator flux linkage `Ls i_ab + psi_r (cos th_e, sin th_e)`.
    pub psi_s_ab: AlphaBeta,
    /// Stator flux magnitude.
    pub psi_s_wb: f64,
    /// Electromagnetic torque.
    pub torque_em_nm: f64,
    /// Shaft load torque (positive opposes positive rotation).
    pub load_torque_nm: f64,
    /// The load stand's commanded torque.
    pub load_command_nm: f64,
    /// The vector the inverter applies from `time_s` on (latched by the
    /// previous advance call); V0 while `gates_off` (no vector is applied).
    pub applied_vector: VoltageVector,
    /// The latch holds [`InverterCommand::GatesOff`]: only the diodes
    /// conduct.
    pub gates_off: bool,
    /// Phases carrying current: 3 under a vector; with the gates off 3, 2
    /// (one phase open) or 0 (no current).
    pub conducting_phases: u8,
    /// The rotor is held at standstill ([`Plant::set_rotor_locked`]).
    pub rotor_locked: bool,
}

/// The emulated drive's physical side.
#[derive(Debug, Clone)]
pub struct Plant {
    cfg: PlantConfig,
    /// `cfg.motor`'s coefficients as the integrator uses them.
    consts: MotorConstants,
    /// `SAMPLE_PERIOD_S` on the clock, ps.
    period_ps: u64,
    /// What the bus-voltage sensor reads (constant: the bus is stiff), V.
    measured_dc_bus_v: f64,
    x: MachineState,
    /// The trig of the electrical angle of `x` (`np theta_m`, from one
    /// `sincos`), refreshed wherever the angle changes: the next advance
    /// starts from it and [`Plant::state`] transforms with it.
    trig: RotorTrig,
    time_ps: u64,
    latched: InverterCommand,
    /// Conduction state of the diodes; meaningful while the gates are off.
    bridge: DiodeBridge,
    /// Energy the DC bus delivered to the motor since construction, J.
    bus_energy_j: f64,
    locked: bool,
    stand: LoadStand,
}

impl Plant {
    /// A plant at rest (zero current and speed) at `initial_theta_m_rad`.
    ///
    /// # Panics
    /// On an invalid configuration. Configurations from outside (files,
    /// command lines) go through [`Plant::try_new`].
    pub fn new(cfg: PlantConfig) -> Plant {
        match Plant::try_new(cfg) {
            Ok(p) => p,
            Err(e) => panic!("invalid plant configuration: {e}"),
        }
    }

    /// Like [`Plant::new`], with a typed error for an invalid configuration.
    pub fn try_new(cfg: PlantConfig) -> Result<Plant, PlantError> {
        cfg.validate()?;
        let x = MachineState {
            theta_m_rad: wrap_angle_rad(cfg.initial_theta_m_rad),
            ..MachineState::default()
        };
        let consts = MotorConstants::new(&cfg.motor);
        Ok(Plant {
            trig: RotorTrig::of(consts.electrical_rad(x.theta_m_rad)),
            x,
            consts,
            period_ps: s_to_ps(SAMPLE_PERIOD_S).unwrap_or(50_000_000),
            measured_dc_bus_v: match cfg.current_sensor {
                CurrentSensorModel::Ideal => cfg.dc_bus_v,
                CurrentSensorModel::Quantised1mA => {
                    scaling::dc_bus_from_raw(scaling::dc_bus_to_raw(cfg.dc_bus_v))
                }
            },
            cfg,
            time_ps: 0,
            latched: InverterCommand::default(),
            bridge: DiodeBridge::default(),
            bus_energy_j: 0.0,
            locked: false,
            stand: LoadStand::new(),
        })
    }

    /// Its configuration.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// Plant time, s.
    pub fn time_s(&self) -> f64 {
        ps_to_s(self.time_ps)
    }

    /// Plant time in integer picoseconds (the clock itself, see
    /// [`crate::time_s_to_ps`]).
    pub fn time_ps(&self) -> u64 {
        self.time_ps
    }

    /// The sensors at the present boundary, through the configured models.
    pub fn sample(&self) -> SensorSample {
        self.sample_with_raw().0
    }

    /// [`Plant::sample`] with the wire's values of it
    /// ([`RawSample::of`] of the sample, bit for bit): a quantising sensor
    /// model's own counts, the scalings of an ideal one's values.
    pub fn sample_with_raw(&self) -> (SensorSample, RawSample) {
        let (ia, ib, _) = inverse_clarke(AlphaBeta::new(self.x.i_alpha_a, self.x.i_beta_a));
        let (theta, angle_counts) = match self.cfg.encoder {
            EncoderModel::Ideal => {
                let theta = wrap_angle_rad(self.x.theta_m_rad);
                (theta, scaling::angle_to_counts(theta))
            }
            EncoderModel::Quantised17 => {
                let counts = scaling::angle_to_counts(self.x.theta_m_rad);
                (scaling::counts_to_angle_rad(counts), counts)
            }
        };
        let (i_a_raw, i_b_raw) = (scaling::current_to_raw(ia), scaling::current_to_raw(ib));
        let (i_a_a, i_b_a) = match self.cfg.current_sensor {
            CurrentSensorModel::Ideal => (ia, ib),
            CurrentSensorModel::Quantised1mA => (
                scaling::current_from_raw(i_a_raw),
                scaling::current_from_raw(i_b_raw),
            ),
        };
        let raw = RawSample {
            i_a_raw,
            i_b_raw,
            angle_counts,
        };
        let dc_bus_v = self.measured_dc_bus_v;
        let sample = SensorSample {
            i_a_a,
            i_b_a,
            theta_m_rad: theta,
            dc_bus_v,
        };
        (sample, raw)
    }

    /// Integrate one control period `[t_k, t_{k+1}]` with the vector latched
    /// by the previous call, then latch `next_vector` for the period after
    /// (see the module docs). Bit for bit `advance(SAMPLE_PERIOD_S, v)`.
    pub fn advance_period(&mut self, next_vector: VoltageVector) {
        self.advance(SAMPLE_PERIOD_S, next_vector);
    }

    /// Integrate `dt_s` with the latched vector, then latch `next_vector`.
    /// Sub-steps are no longer than `SAMPLE_PERIOD_S / substeps_per_period`,
    /// shorter where the brake's zero-speed band is within reach (see
    /// `stiff_substeps`), and split at every load instant. A `dt_s` that
    /// [`Plant::try_advance`] refuses (negative, non-finite, above
    /// `MAX_ADVANCE_S`) changes nothing, not even the latch.
    pub fn advance(&mut self, dt_s: f64, next_vector: VoltageVector) {
        // The refusal is documented above; the emulator checks with try_advance.
        let _ = self.try_advance(dt_s, next_vector);
    }

    /// [`Plant::advance`] with a typed error for a refused `dt_s`. The clock
    /// resolution is 1 ps.
    pub fn try_advance(&mut self, dt_s: f64, next_vector: VoltageVector) -> Result<(), PlantError> {
        self.try_advance_inverter(dt_s, InverterCommand::Vector(next_vector))
    }

    /// [`Plant::advance_period`] for any inverter command (a vector or the
    /// gates off): bit for bit `try_advance_inverter(SAMPLE_PERIOD_S, next)`.
    pub fn advance_period_inverter(&mut self, next: InverterCommand) {
        // SAMPLE_PERIOD_S is always accepted (until the clock's 1e6 s end).
        let _ = self.try_advance_inverter(SAMPLE_PERIOD_S, next);
    }

    /// Integrate `dt_s` with the latched inverter command, then latch
    /// `next`. With a vector latched, exactly [`Plant::try_advance`]; with
    /// the gates off, the diode bridge of [`crate::inverter`]. A refused
    /// `dt_s` changes nothing, not even the latch.
    pub fn try_advance_inverter(
        &mut self,
        dt_s: f64,
        next: InverterCommand,
    ) -> Result<(), PlantError> {
        let out_of_range = PlantError::OutOfRange {
            name: "dt_s",
            value: dt_s,
            range: "0 ..= 1 s",
        };
        if dt_s.is_nan() || dt_s > MAX_ADVANCE_S {
            return Err(out_of_range);
        }
        let dt_ps = if dt_s == SAMPLE_PERIOD_S {
            self.period_ps
        } else {
            s_to_ps(dt_s).ok_or(out_of_range)?
        };
        let t0 = self.time_ps;
        let t_end = t0
            .checked_add(dt_ps)
            .filter(|&t| ps_to_s(t) <= crate::clock::MAX_TIME_S)
            .ok_or(PlantError::ClockOverflow)?;
        let period_ps = self.period_ps;
        let substeps = u64::from(self.cfg.substeps_per_period);
        let n = (dt_ps * substeps)
            .div_ceil(period_ps)
            .max(self.stiff_substeps(dt_s))
            .max(1);
        let vector = self
            .latched
            .vector()
            .map(|v| v.alpha_beta_v(self.cfg.dc_bus_v));
        // The rotor's trig, from one `sincos` per call (at the end of the
        // last), then carried from sub-step to sub-step (see `RotorTrig`).
        let mut trig = self.trig;

        let mut ta = t0;
        for k in 1..=n {
            let tb = t0 + fraction_ps(dt_ps, k, n);
            while ta < tb {
                self.stand.activate_due(ta);
                let end = match self.stand.next_breakpoint_after(ta) {
                    Some(bp) if bp < tb => bp,
                    _ => tb,
                };
                match vector {
                    Some(u) => trig = self.step(ta, end, u, trig),
                    None => self.gates_off_step(ta, end),
                }
                ta = end;
            }
        }
        self.stand.activate_due(t_end);
        self.x.theta_m_rad = wrap_angle_rad(self.x.theta_m_rad);
        self.trig = RotorTrig::of(self.consts.electrical_rad(self.x.theta_m_rad));
        // A state decaying at rest reaches subnormal floats, each operation
        // on which costs as much as a hundred normal ones (measured: 1.45 us
        // instead of 0.22 us per period); nothing physical is that small.
        for v in [
            &mut self.x.i_alpha_a,
            &mut self.x.i_beta_a,
            &mut self.x.omega_m_rad_s,
        ] {
            if v.abs() < 1e-150 {
                *v = 0.0;
            }
        }
        self.time_ps = t_end;
        self.stand.set_now(t_end, self.x.omega_m_rad_s);
        self.latch(next);
        Ok(())
    }

    /// Sub-steps `dt_s` needs so that `h |d(dw/dt)/dw| <= 1` (RK4 is stable
    /// up to 2.78) wherever the speed can get within `dt_s`: the brake's
    /// zero-speed band is stiff (2 N m over 1 rad/s on Table 1: 1.5e4 1/s,
    /// 30 N m: 2.2e5 1/s). 0 outside the band.
    fn stiff_substeps(&self, dt_s: f64) -> u64 {
        if self.locked {
            return 0;
        }
        let k = &self.consts;
        let m = &self.cfg.motor;
        // |i_alpha| + |i_beta| >= |i|: a bound without a square root.
        let i_a = self.x.i_alpha_a.abs() + self.x.i_beta_a.abs();
        // What the current can reach within dt_s, and the speed with it.
        let i_reach_a = i_a
            + (self.cfg.dc_bus_v + k.electrical_rad(self.x.omega_m_rad_s.abs()) * m.psi_r_wb)
                / m.ls_h
                * dt_s;
        let torque_reach_nm = m.torque_constant_nm_a() * i_reach_a
            + crate::load::MAX_LOAD_TORQUE_NM
            + m.b_nm_s_rad * self.x.omega_m_rad_s.abs();
        let margin_rad_s = torque_reach_nm / m.j_kg_m2 * dt_s;
        let slope = self
            .stand
            .max_slope_nm_s_rad(self.x.omega_m_rad_s, margin_rad_s);
        let rate_per_s = (slope + m.b_nm_s_rad) / m.j_kg_m2;
        let n = (dt_s * rate_per_s).ceil();
        if n.is_finite() && n > 0.0 {
            (n as u64).min(u64::from(crate::config::MAX_SUBSTEPS_PER_PERIOD) * 20_000)
        } else {
            0
        }
    }

    fn latch(&mut self, next: InverterCommand) {
        if next.is_gates_off() && !self.latched.is_gates_off() {
            self.bridge = DiodeBridge::at_gates_off(&self.x);
        }
        self.latched = next;
    }

    /// One sub-step under the vector `u`, from the rotor trig `trig` of
    /// the present state; returns the trig of the new state.
    fn step(&mut self, from_ps: u64, to_ps: u64, u: AlphaBeta, trig: RotorTrig) -> RotorTrig {
        let h = span_s(from_ps, to_ps);
        let stand = &self.stand;
        let (x, bus_j, trig) =
            rk4_step_vector(&self.consts, u, &self.x, trig, h, self.locked, |off, w| {
                stand.torque_at(from_ps, off, w)
            });
        self.x = x;
        self.bus_energy_j += bus_j;
        trig
    }

    /// One sub-step with the gates off: integrate, and where a conducting
    /// phase's current crosses zero, stop there, open the phase and go on
    /// with the rest of the sub-step (see [`crate::inverter`]).
    fn gates_off_step(&mut self, from_ps: u64, to_ps: u64) {
        let h = span_s(from_ps, to_ps);
        let mut done_s = 0.0;
        // A phase that opened in this sub-step stays open until the next.
        let mut opened = [false; 3];
        // Each pass ends the sub-step or opens a phase; the last pass takes
        // whatever is left in one piece (its end clamps any reversal).
        for pass in 0..4 {
            let rest_s = h - done_s;
            let d = self
                .bridge
                .begin_step(&self.cfg.motor, self.cfg.dc_bus_v, &self.x, opened);
            let (x1, _) = self.integrate(from_ps, done_s, rest_s, d.electrical);
            let reversal = if pass < 3 {
                self.bridge.first_reversal(&d, &self.x, &x1)
            } else {
                None
            };
            let vdc = self.cfg.dc_bus_v;
            match reversal {
                Some((k, f)) if f < 1.0 => {
                    let part_s = rest_s * f;
                    if part_s > 0.0 {
                        let (x2, _) = self.integrate(from_ps, done_s, part_s, d.electrical);
                        self.x = x2;
                    }
                    self.bridge.open_phase(k);
                    self.bridge.end_step(&d, &mut self.x);
                    let p1 = self.bridge.bus_power_w(&d, &self.x, vdc);
                    self.bus_energy_j += 0.5 * part_s * (d.start_power_w + p1);
                    done_s += part_s;
                    opened = self.bridge.open_phases();
                }
                _ => {
                    self.x = x1;
                    self.bridge.end_step(&d, &mut self.x);
                    let p1 = self.bridge.bus_power_w(&d, &self.x, vdc);
                    self.bus_energy_j += 0.5 * rest_s * (d.start_power_w + p1);
                    return;
                }
            }
        }
    }

    /// RK4 over `h_s` starting `offset_s` after `from_ps` (no load breakpoint
    /// inside), from the present state; returns the state and bus energy.
    fn integrate(
        &self,
        from_ps: u64,
        offset_s: f64,
        h_s: f64,
        e: Electrical,
    ) -> (MachineState, f64) {
        let stand = &self.stand;
        rk4_step(&self.cfg.motor, e, &self.x, h_s, self.locked, |off, w| {
            stand.torque_at(from_ps, offset_s + off, w)
        })
    }

    /// The inverter command acting from the present time on.
    pub fn latched_command(&self) -> InverterCommand {
        self.latched
    }

    /// Energy the DC bus has delivered to the motor since the plant was
    /// built, J (negative when the motor returned more than it took). Under
    /// a vector `1.5 u . i` integrated with the RK4 weights; a short circuit
    /// (V0) neither takes nor returns any. With the gates off the bus power
    /// is `Vdc` times the currents leaving through upper diodes, integrated
    /// by the trapezoid rule on the diode-consistent ends of each (part of
    /// a) sub-step: RK4's intermediate stages may dip across a current zero
    /// and would book a few nJ the diodes never let through.
    pub fn bus_energy_j(&self) -> f64 {
        self.bus_energy_j
    }

    /// True values for logging.
    pub fn state(&self) -> PlantState {
        let m = &self.cfg.motor;
        let theta_e = wrap_angle_rad(m.np() * self.x.theta_m_rad);
        let i_ab = AlphaBeta::new(self.x.i_alpha_a, self.x.i_beta_a);
        // The advance's sincos of the angle for the Park transform, the
        // magnet flux and the torque (`Te = 1.5 np psi_r i_q` of a surface
        // PMSM): `np theta_m` and `theta_e` (its wrap) differ by whole turns.
        let (s, c) = (self.trig.sin, self.trig.cos);
        let i_dq = Dq::new(
            i_ab.alpha * c + i_ab.beta * s,
            -i_ab.alpha * s + i_ab.beta * c,
        );
        let psi_s_ab = AlphaBeta::new(
            m.ls_h * i_ab.alpha + m.psi_r_wb * c,
            m.ls_h * i_ab.beta + m.psi_r_wb * s,
        );
        PlantState {
            time_s: self.time_s(),
            omega_m_rad_s: self.x.omega_m_rad_s,
            theta_m_rad: wrap_angle_rad(self.x.theta_m_rad),
            theta_e_rad: theta_e,
            i_d_a: i_dq.d,
            i_q_a: i_dq.q,
            i_ab,
            psi_s_ab,
            psi_s_wb: (psi_s_ab.alpha * psi_s_ab.alpha + psi_s_ab.beta * psi_s_ab.beta).sqrt(),
            torque_em_nm: m.torque_constant_nm_a() * i_dq.q,
            load_torque_nm: self.stand.shaft_torque_nm(),
            load_command_nm: self.stand.commanded_torque_nm(),
            applied_vector: self.latched.vector().unwrap_or(VoltageVector::V0),
            gates_off: self.latched.is_gates_off(),
            conducting_phases: if self.latched.is_gates_off() {
                self.bridge.conducting_phases()
            } else {
                3
            },
            rotor_locked: self.locked,
        }
    }

    /// The load stand, to schedule or set the load.
    pub fn load_stand(&mut self) -> &mut LoadStand {
        &mut self.stand
    }

    /// Read-only view of the load stand.
    pub fn load_stand_ref(&self) -> &LoadStand {
        &self.stand
    }

    /// Put the machine at an operating point (speed and rotor-frame
    /// currents), keeping angle, time and latch: e.g. start a load test at
    /// 1000 rpm. Non-finite or absurd values are refused.
    pub fn set_operating_point(
        &mut self,
        omega_m_rad_s: f64,
        i_dq_a: Dq,
    ) -> Result<(), PlantError> {
        let bad = |name, value| PlantError::OutOfRange {
            name,
            value,
            range: "finite, |x| <= 1e5",
        };
        let ok = |x: f64| x.is_finite() && x.abs() <= 1e5;
        if !ok(omega_m_rad_s) {
            return Err(bad("omega_m_rad_s", omega_m_rad_s));
        }
        if !ok(i_dq_a.d) || !ok(i_dq_a.q) {
            return Err(bad(
                "i_dq_a",
                if ok(i_dq_a.d) { i_dq_a.q } else { i_dq_a.d },
            ));
        }
        let theta_e = self.cfg.motor.np() * self.x.theta_m_rad;
        let i_ab = i_dq_a.to_alpha_beta(theta_e);
        self.x.i_alpha_a = i_ab.alpha;
        self.x.i_beta_a = i_ab.beta;
        self.x.omega_m_rad_s = if self.locked { 0.0 } else { omega_m_rad_s };
        if self.latched.is_gates_off() {
            // New currents: the phases carrying them conduct.
            self.bridge = DiodeBridge::at_gates_off(&self.x);
        }
        self.stand.set_now(self.time_ps, self.x.omega_m_rad_s);
        Ok(())
    }

    /// Lock (or free) the rotor: a locked rotor stands still at its present
    /// angle whatever the torque (locked-rotor tests, parameter checks).
    pub fn set_rotor_locked(&mut self, locked: bool) {
        self.locked = locked;
        if locked {
            self.x.omega_m_rad_s = 0.0;
            self.stand.set_now(self.time_ps, 0.0);
        }
    }

    /// Stored magnetic plus kinetic energy, J:
    /// `1.5 * Ls/2 * |i_ab|^2 + J/2 * w^2` (the 1.5 because the frames are
    /// amplitude-invariant: three phases of peak `|i|` store `3/2 Ls/2 |i|^2`).
    pub fn stored_energy_j(&self) -> f64 {
        let m = &self.cfg.motor;
        let i2 = self.x.i_alpha_a * self.x.i_alpha_a + self.x.i_beta_a * self.x.i_beta_a;
        0.75 * m.ls_h * i2 + 0.5 * m.j_kg_m2 * self.x.omega_m_rad_s * self.x.omega_m_rad_s
    }
}

/// `span_ps * k / n` rounded down, in u64 where the product fits (every
/// control period does) and u128 otherwise: the same value either way.
fn fraction_ps(span_ps: u64, k: u64, n: u64) -> u64 {
    match span_ps.checked_mul(k) {
        Some(p) => p / n,
        None => ((u128::from(span_ps) * u128::from(k)) / u128::from(n)) as u64,
    }
}
