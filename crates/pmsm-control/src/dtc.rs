//! Direct torque control, one decision per sample: flux observer -> torque
//! estimate -> hysteresis comparators -> sector -> switching table.
//!
//! Timing (the one-sample delay of a real drive): at `t_k` the sample
//! arrives, the vector `v_k` decided now is applied during
//! `[t_{k+1}, t_{k+2}]`; during `[t_{k-1}, t_k]` the motor saw `v_{k-2}`,
//! during `[t_k, t_{k+1}]` it sees `v_{k-1}`. Without delay compensation
//! (the paper's controllers) the decision is taken on the state at `t_k`;
//! with it, flux and current are first predicted to `t_{k+1}` under
//! `v_{k-1}`, where `v_k` will start acting.
//!
//! With [`ActuationDelay::TwoSample`] everything moves one period: `v_k`
//! acts during `[t_{k+2}, t_{k+3}]`, the observer integrates `v_{k-3}`
//! (on the motor over `[t_{k-1}, t_k]`), two vectors are in flight
//! (`v_{k-2}` over `[t_k, t_{k+1}]`, `v_{k-1}` over `[t_{k+1}, t_{k+2}]`)
//! and compensation predicts through both, to `t_{k+2}`.

use crate::delay::ActuationDelay;
use crate::error::{positive, ConfigError};
use crate::flux::{FluxObserver, RotorPhasor, DEFAULT_CROSSOVER_RAD_S};
use crate::hysteresis::{FluxComparator, TorqueComparator, TorqueDemand};
use crate::limits::{bound, MAX_TORQUE_NM};
use crate::sector::sector_of_flux;
use crate::switching::switching_table_after;
use crate::torque::estimate_torque_nm;
use pmsm_core::{AlphaBeta, MotorParams, VoltageVector};

/// How the stator-flux magnitude reference is set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FluxReference {
    /// A fixed `|psi_s|*`, Wb.
    Constant(f64),
    /// Maximum torque per ampere of a surface PMSM (i_d = 0):
    /// `|psi_s|* = sqrt(psi_r^2 + (Ls Te* / (1.5 np psi_r))^2)`. At
    /// `|psi_s| = psi_r` this motor makes at most `1.5 np psi_r^2 / Ls =
    /// 1.63 N m`, less than the 2 N m load; MTPA lets it reach the limit.
    Mtpa,
}

/// DTC settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DtcConfig {
    /// Half-width of the flux hysteresis band, Wb.
    pub flux_band_wb: f64,
    /// Half-width of the torque hysteresis band, N m.
    pub torque_band_nm: f64,
    /// The flux magnitude the DTC holds, per torque reference.
    pub flux_reference: FluxReference,
    /// Decide on the state predicted one period ahead (off for the paper's
    /// controllers).
    pub delay_compensation: bool,
    /// Voltage/current model crossover of the flux observer, rad/s.
    pub flux_crossover_rad_s: f64,
}

impl Default for DtcConfig {
    /// Bands sized to one sample's worth of movement: an active vector moves
    /// the flux by `2/3 Vdc h = 10 mWb` and the torque by roughly 0.2 N m per
    /// 50 us sample, so narrower bands would only make the comparators act
    /// every sample anyway.
    fn default() -> Self {
        Self {
            flux_band_wb: 0.005,
            torque_band_nm: 0.1,
            flux_reference: FluxReference::Mtpa,
            delay_compensation: false,
            flux_crossover_rad_s: DEFAULT_CROSSOVER_RAD_S,
        }
    }
}

/// One DTC decision and what it was based on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DtcOutput {
    /// The vector to apply.
    pub vector: VoltageVector,
    /// Torque estimate at `t_k` (or predicted to where the new vector
    /// starts: `t_{k+1}`, `t_{k+2}` with two samples of delay), N m.
    pub torque_est_nm: f64,
    /// `|psi_s|` estimate at `t_k` (or predicted), Wb.
    pub flux_est_wb: f64,
    /// The flux reference of this decision, Wb.
    pub flux_ref_wb: f64,
    /// Sector 1..=6 of the flux estimate.
    pub sector: u8,
    /// The flux comparator asks for more flux.
    pub flux_up: bool,
    /// The torque comparator's demand, before the pull-out guard (which
    /// may reverse it for the table; see `Dtc::step`).
    pub torque_demand: TorqueDemand,
}

/// The DTC state machine.
#[derive(Debug, Clone, PartialEq)]
pub struct Dtc {
    config: DtcConfig,
    motor: MotorParams,
    period_s: f64,
    observer: FluxObserver,
    flux_comparator: FluxComparator,
    torque_comparator: TorqueComparator,
    delay: ActuationDelay,
    /// `[v_{k-1}, v_{k-2}, v_{k-3}]`, newest first: `v_{k-1}` was decided
    /// last sample; `history[d]` (d = the delay in periods) was on the
    /// motor during `[t_{k-1}, t_k]`, `history[..d]` are in flight.
    history: [VoltageVector; HISTORY_LEN],
}

/// Longest vector history any [`ActuationDelay`] needs.
const HISTORY_LEN: usize = 3;

impl Dtc {
    /// A DTC for the one-sample delay.
    pub fn new(
        config: DtcConfig,
        motor: &MotorParams,
        sample_period_s: f64,
    ) -> Result<Self, ConfigError> {
        Self::with_actuation_delay(config, motor, sample_period_s, ActuationDelay::OneSample)
    }

    /// A DTC whose decisions reach the motor `delay` after their sample.
    pub fn with_actuation_delay(
        config: DtcConfig,
        motor: &MotorParams,
        sample_period_s: f64,
        delay: ActuationDelay,
    ) -> Result<Self, ConfigError> {
        if let FluxReference::Constant(wb) = config.flux_reference {
            positive("flux_reference", wb)?;
        }
        if motor.pole_pairs == 0 {
            return Err(ConfigError::NotPositive {
                field: "pole_pairs",
                value: 0.0,
            });
        }
        Ok(Self {
            config,
            motor: *motor,
            period_s: positive("sample_period_s", sample_period_s)?,
            observer: FluxObserver::new(motor, sample_period_s, config.flux_crossover_rad_s)?,
            flux_comparator: FluxComparator::new(config.flux_band_wb)?,
            torque_comparator: TorqueComparator::new(config.torque_band_nm)?,
            delay,
            history: [VoltageVector::V0; HISTORY_LEN],
        })
    }

    /// The delay the DTC's history and compensation follow.
    pub fn actuation_delay(&self) -> ActuationDelay {
        self.delay
    }

    /// The vector on the motor during `[t_{k-1}, t_k]`, as seen from the
    /// next sample `t_k`.
    #[inline]
    pub fn applied_last_period(&self) -> VoltageVector {
        self.history[self.delay.periods()]
    }

    /// `[v_{k-1}, v_{k-2}, v_{k-3}]` as seen from the next sample, newest
    /// first (for analysis and tests).
    pub fn vector_history(&self) -> [VoltageVector; 3] {
        self.history
    }

    /// `|psi_s|*` for a torque reference, Wb.
    #[inline]
    pub fn flux_reference_wb(&self, torque_ref_nm: f64) -> f64 {
        match self.config.flux_reference {
            FluxReference::Constant(wb) => wb,
            FluxReference::Mtpa => {
                let m = &self.motor;
                let lq_iq = m.ls_h * bound(torque_ref_nm, MAX_TORQUE_NM) / m.torque_constant_nm_a();
                // Both terms are bounded (|lq_iq| < 1e3 Wb): sqrt, not hypot.
                libm::sqrt(m.psi_r_wb * m.psi_r_wb + lq_iq * lq_iq)
            }
        }
    }

    /// One sample: currents `i_ab` (A), electrical angle and speed from the
    /// encoder, bus voltage, torque reference. Inputs must be finite and
    /// bounded (the drive controller checks them).
    #[inline]
    pub fn step(
        &mut self,
        i_ab: AlphaBeta,
        theta_e_rad: f64,
        omega_e_rad_s: f64,
        dc_bus_v: f64,
        torque_ref_nm: f64,
    ) -> DtcOutput {
        let rotor = RotorPhasor::of(theta_e_rad);
        let psi_now = self
            .observer
            .update_at(self.applied_last_period(), dc_bus_v, i_ab, rotor);
        let (psi, current) = if self.config.delay_compensation {
            self.predict(i_ab, theta_e_rad, omega_e_rad_s, dc_bus_v)
        } else {
            (psi_now, i_ab)
        };
        let torque_est_nm = estimate_torque_nm(psi, current, &self.motor);
        // No overflow to guard against (|psi| < 1e3 Wb): sqrt, not hypot.
        let flux_est_wb = libm::sqrt(psi.alpha * psi.alpha + psi.beta * psi.beta);
        let flux_ref_wb = self.flux_reference_wb(torque_ref_nm);
        let flux_up = self.flux_comparator.update(flux_ref_wb - flux_est_wb);
        let torque_demand = self.torque_comparator.update(torque_ref_nm - torque_est_nm);
        let sector = sector_of_flux(psi);
        let rotor_then = if self.config.delay_compensation {
            RotorPhasor::of(theta_e_rad + omega_e_rad_s * self.lead_s())
        } else {
            rotor
        };
        let vector = self.choose_vector(
            psi,
            rotor_then,
            sector,
            flux_up,
            flux_ref_wb - flux_est_wb,
            torque_demand,
        );
        self.commit(vector);
        DtcOutput {
            vector,
            torque_est_nm,
            flux_est_wb,
            flux_ref_wb,
            sector,
            flux_up,
            torque_demand,
        }
    }

    /// The switching table with two guards a PMSM needs (docs/control.md,
    /// "DTC guards"):
    /// - pull-out: torque `~ sin(delta)` peaks at a load angle `delta` of
    ///   +-90 deg; beyond it, turning the flux further away lowers the torque,
    ///   the comparator asks for still more and the rotor slips poles. Past
    ///   +-90 deg a demand that would widen `delta` is reversed.
    /// - flux during `Hold`: a zero vector cannot raise the flux (it loses
    ///   `Rs i`); if the flux has sagged below its band while torque rests,
    ///   the sector's own vector V(k) raises it with little torque change.
    #[inline]
    fn choose_vector(
        &self,
        psi: AlphaBeta,
        rotor: RotorPhasor,
        sector: u8,
        flux_up: bool,
        flux_error_wb: f64,
        demand: TorqueDemand,
    ) -> VoltageVector {
        // The load angle `delta` from the rotor axis to the flux, in
        // (-pi, pi], by its cosine and sine (times |psi|): `|delta| >= 90
        // deg` is a cosine <= 0, its side the sign of the sine.
        let cos_delta = psi.alpha * rotor.cos + psi.beta * rotor.sin;
        let sin_delta = rotor.cos * psi.beta - rotor.sin * psi.alpha;
        let demand = match demand {
            TorqueDemand::Increase if cos_delta <= 0.0 && sin_delta >= 0.0 => {
                TorqueDemand::Decrease
            }
            TorqueDemand::Decrease if cos_delta <= 0.0 && sin_delta < 0.0 => TorqueDemand::Increase,
            d => d,
        };
        if demand == TorqueDemand::Hold && flux_error_wb > self.config.flux_band_wb {
            return VoltageVector::active_wrapping(i32::from(sector));
        }
        switching_table_after(self.history[0], sector, flux_up, demand)
    }

    /// Time from the sample to where the new vector starts acting, s.
    fn lead_s(&self) -> f64 {
        self.period_s * self.delay.periods() as f64
    }

    /// Flux and current where the new vector starts (`t_{k+d}`), through
    /// every vector in flight, oldest first (`v_{k-1}` alone with one
    /// sample of delay; `v_{k-2}` then `v_{k-1}` with two): flux by
    /// voltage-model steps, current by the stator equation
    /// `Ls di/dt = u - Rs i - j w_e psi_r e^{j theta_e}`, the rotor turning
    /// at `w_e` meanwhile.
    fn predict(
        &self,
        i_ab: AlphaBeta,
        theta_e_rad: f64,
        omega_e_rad_s: f64,
        dc_bus_v: f64,
    ) -> (AlphaBeta, AlphaBeta) {
        let m = &self.motor;
        let mut psi = self.observer.flux_wb();
        let mut current = i_ab;
        let mut theta = theta_e_rad;
        for n in (0..self.delay.periods()).rev() {
            let v = self.history[n];
            let u = v.alpha_beta_v(dc_bus_v);
            let psi_next = self.observer.predict_from(psi, v, dc_bus_v, current);
            let (s, c) = crate::trig::sincos(theta);
            let back_emf = AlphaBeta::new(-s, c) * (omega_e_rad_s * m.psi_r_wb);
            let di = (u - current * m.rs_ohm - back_emf) * (self.period_s / m.ls_h);
            psi = psi_next;
            current = current + di;
            theta += omega_e_rad_s * self.period_s;
        }
        (psi, current)
    }

    /// Record a vector as decided this sample without running the table
    /// (the drive commits V0 when it refuses a sample).
    #[inline]
    pub fn commit(&mut self, vector: VoltageVector) {
        self.history.copy_within(0..HISTORY_LEN - 1, 1);
        self.history[0] = vector;
    }

    /// The vector the drive really got in place of the last decision
    /// (the Command that should have carried it: Command k with one
    /// sample of delay, Command k+1 with two), told before the step or
    /// coast of sample k: it replaces the last decision, which the loop may
    /// not have sent (disabled, or V0 after a lost sample).
    pub fn record_sent(&mut self, sent: VoltageVector) {
        self.history[0] = sent;
    }

    /// Sample k missing: the flux observer integrates the vector that
    /// acted over `[t_{k-1}, t_k]`; `sent` (what the Command carrying the
    /// last decision really carried, see [`Self::record_sent`]) replaces
    /// that decision, and stands in for this sample's own, which the loop
    /// replaces by what it sends next. Comparators hold.
    pub fn coast(&mut self, sent: VoltageVector, dc_bus_v: f64) {
        self.observer.coast(self.applied_last_period(), dc_bus_v);
        self.record_sent(sent);
        self.commit(sent);
    }

    /// Back to the start-up state: observer, comparators and vector history.
    pub fn reset(&mut self) {
        self.observer.reset();
        self.flux_comparator.reset();
        self.torque_comparator.reset();
        self.history = [VoltageVector::V0; HISTORY_LEN];
    }

    /// The stator-flux observer.
    pub fn observer(&self) -> &FluxObserver {
        &self.observer
    }

    /// Its configuration.
    pub fn config(&self) -> DtcConfig {
        self.config
    }

    /// The last vector decided (`v_{k-1}` as seen from the next sample).
    pub fn last_vector(&self) -> VoltageVector {
        self.history[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::switching::switching_table;
    use pmsm_core::{Dq, SAMPLE_PERIOD_S};

    fn dtc(config: DtcConfig) -> Dtc {
        Dtc::new(config, &MotorParams::PAPER_TABLE1, SAMPLE_PERIOD_S).unwrap()
    }

    #[test]
    fn mtpa_reference_reaches_the_torque_limit() {
        let m = MotorParams::PAPER_TABLE1;
        let d = dtc(DtcConfig::default());
        assert!((d.flux_reference_wb(0.0) - m.psi_r_wb).abs() < 1e-15);
        // i_d = 0 at the reference flux: Te = 1.5 np psi_r i_q exactly.
        for te in [-4.0, 1.0, 2.0, 4.0] {
            let psi = d.flux_reference_wb(te);
            let iq = te / m.torque_constant_nm_a();
            assert!((psi - libm::hypot(m.psi_r_wb, m.ls_h * iq)).abs() < 1e-15);
        }
        // At |psi| = psi_r the maximum torque (load angle 90 deg) is
        // 1.5 np psi_r^2 / Ls = 1.63 N m: below the 2 N m load.
        let max_at_psi_r = 1.5 * m.np() * m.psi_r_wb * m.psi_r_wb / m.ls_h;
        assert!(max_at_psi_r < 2.0);
        let c = dtc(DtcConfig {
            flux_reference: FluxReference::Constant(0.1),
            ..DtcConfig::default()
        });
        assert_eq!(c.flux_reference_wb(3.0), 0.1);
    }

    #[test]
    fn standstill_torque_demand_picks_the_textbook_vector() {
        // Rotor at theta_e = 0, no current: flux = psi_r on the alpha axis,
        // sector 1. Asking for torque above psi_r's flux: V2 (flux up, T up).
        let mut d = dtc(DtcConfig::default());
        let out = d.step(AlphaBeta::default(), 0.0, 0.0, 311.0, 3.0);
        assert_eq!(out.sector, 1);
        assert!(out.flux_up);
        assert_eq!(out.torque_demand, TorqueDemand::Increase);
        assert_eq!(out.vector, VoltageVector::V2);
        // Negative torque: V6.
        let mut d = dtc(DtcConfig::default());
        let out = d.step(AlphaBeta::default(), 0.0, 0.0, 311.0, -3.0);
        assert_eq!(out.vector, VoltageVector::V6);
    }

    #[test]
    fn uses_the_vector_applied_two_samples_ago() {
        // Locked rotor, no current model pull (tiny crossover): the flux
        // moves only when the first decided vector reaches the motor, one
        // sample after it was decided.
        let cfg = DtcConfig {
            flux_crossover_rad_s: 1e-9,
            ..DtcConfig::default()
        };
        let mut d = dtc(cfg);
        let zero = AlphaBeta::default();
        let first = d.step(zero, 0.0, 0.0, 311.0, 3.0);
        let psi0 = d.observer().flux_wb();
        d.step(zero, 0.0, 0.0, 311.0, 3.0);
        assert_eq!(
            d.observer().flux_wb(),
            psi0,
            "v_0 is not on the motor before t_1"
        );
        d.step(zero, 0.0, 0.0, 311.0, 3.0);
        let moved = d.observer().flux_wb() - psi0;
        let want = first.vector.alpha_beta_v(311.0) * SAMPLE_PERIOD_S;
        assert!((moved - want).magnitude() < 1e-12);
    }

    fn two_sample(config: DtcConfig) -> Dtc {
        Dtc::with_actuation_delay(
            config,
            &MotorParams::PAPER_TABLE1,
            SAMPLE_PERIOD_S,
            ActuationDelay::TwoSample,
        )
        .unwrap()
    }

    #[test]
    fn two_sample_delay_uses_the_vector_applied_three_samples_ago() {
        // As above, one sample later: the first decision reaches the motor
        // over [t_2, t_3], so the observer sees it first at t_3.
        let cfg = DtcConfig {
            flux_crossover_rad_s: 1e-9,
            ..DtcConfig::default()
        };
        let mut d = two_sample(cfg);
        let zero = AlphaBeta::default();
        let first = d.step(zero, 0.0, 0.0, 311.0, 3.0);
        let psi0 = d.observer().flux_wb();
        for k in 1..=2 {
            let out = d.step(zero, 0.0, 0.0, 311.0, 3.0);
            assert_eq!(d.observer().flux_wb(), psi0, "nothing acted before t_{k}");
            assert_eq!(d.vector_history()[0], out.vector);
        }
        let h = d.vector_history();
        assert_eq!(d.applied_last_period(), h[2]);
        assert_eq!(h[2], first.vector, "v_0 acts over [t_2, t_3]");
        d.step(zero, 0.0, 0.0, 311.0, 3.0);
        let moved = d.observer().flux_wb() - psi0;
        let want = first.vector.alpha_beta_v(311.0) * SAMPLE_PERIOD_S;
        assert!((moved - want).magnitude() < 1e-12);
    }

    #[test]
    fn two_sample_compensation_predicts_through_both_vectors_in_flight() {
        // Turning rotor, a known history: v_{k-2} = V3 acts over
        // [t_k, t_{k+1}], v_{k-1} = V1 over [t_{k+1}, t_{k+2}]. The first
        // sample initialises the observer from the current model, so flux
        // and current at t_k are known exactly and the two explicit steps
        // can be written out here.
        let m = MotorParams::PAPER_TABLE1;
        let cfg = DtcConfig {
            delay_compensation: true,
            ..DtcConfig::default()
        };
        let (theta, omega_e, vdc) = (0.7, 400.0, 311.0);
        let i = Dq::new(0.5, 2.0).to_alpha_beta(theta);
        let mut d = two_sample(cfg);
        d.commit(VoltageVector::V3);
        d.commit(VoltageVector::V1);
        let psi0 = d.observer().current_model(i, theta);
        let out = d.step(i, theta, omega_e, vdc, 1.5);
        assert_eq!(d.observer().flux_wb(), psi0);
        let h = SAMPLE_PERIOD_S;
        let emf = |th: f64| AlphaBeta::new(-th.sin(), th.cos()) * (omega_e * m.psi_r_wb);
        let (u1, u2) = (
            VoltageVector::V3.alpha_beta_v(vdc),
            VoltageVector::V1.alpha_beta_v(vdc),
        );
        let psi1 = psi0 + (u1 - i * m.rs_ohm) * h;
        let i1 = i + (u1 - i * m.rs_ohm - emf(theta)) * (h / m.ls_h);
        let psi2 = psi1 + (u2 - i1 * m.rs_ohm) * h;
        let i2 = i1 + (u2 - i1 * m.rs_ohm - emf(theta + omega_e * h)) * (h / m.ls_h);
        let want = estimate_torque_nm(psi2, i2, &m);
        assert!(
            (out.torque_est_nm - want).abs() < 1e-9,
            "{} vs {want}",
            out.torque_est_nm
        );
        assert!((out.flux_est_wb - psi2.magnitude()).abs() < 1e-12);
        // Through V1 alone (what one sample of delay would predict) the
        // answer is different: both vectors count.
        let one_step = estimate_torque_nm(
            psi0 + (u2 - i * m.rs_ohm) * h,
            i + (u2 - i * m.rs_ohm - emf(theta)) * (h / m.ls_h),
            &m,
        );
        assert!((one_step - want).abs() > 1e-3);
        // The table continues from the last decision, V1.
        assert_eq!(d.vector_history()[1], VoltageVector::V1);
    }

    #[test]
    fn two_sample_coast_keeps_the_history_aligned() {
        // Locked rotor, no current, no current-model pull: the flux moves by
        // exactly the vector the observer integrates.
        let cfg = DtcConfig {
            flux_crossover_rad_s: 1e-9,
            ..DtcConfig::default()
        };
        let mut d = two_sample(cfg);
        let zero = AlphaBeta::default();
        d.step(zero, 0.0, 0.0, 311.0, 3.0);
        let a = d.step(zero, 0.0, 0.0, 311.0, 3.0).vector;
        let b = d.step(zero, 0.0, 0.0, 311.0, 3.0).vector;
        // Sample 3 is lost; the Command meant for b really carried V4.
        let [_, older, oldest] = d.vector_history();
        assert_eq!((older, d.vector_history()[0]), (a, b));
        let before = d.observer().flux_wb();
        d.coast(VoltageVector::V4, 311.0);
        let moved = d.observer().flux_wb() - before;
        let want = oldest.alpha_beta_v(311.0) * SAMPLE_PERIOD_S;
        assert!((moved - want).magnitude() < 1e-12, "integrated v_{{k-3}}");
        assert_eq!(
            d.vector_history(),
            [VoltageVector::V4, VoltageVector::V4, a],
            "sent replaced b and stands in for sample 3's decision"
        );
        // The next sample integrates a (on the motor over [t_3, t_4]), the
        // one after V4.
        let before = d.observer().flux_wb();
        d.step(zero, 0.0, 0.0, 311.0, 3.0);
        let moved = d.observer().flux_wb() - before;
        assert!((moved - a.alpha_beta_v(311.0) * SAMPLE_PERIOD_S).magnitude() < 1e-12);
        d.reset();
        assert_eq!(d.vector_history(), [VoltageVector::V0; 3]);
        assert_eq!(d.actuation_delay(), ActuationDelay::TwoSample);
    }

    #[test]
    fn delay_compensation_predicts_the_next_state() {
        // Steady state at speed with the exact motor currents: the predicted
        // torque under a zero vector equals the stator-equation answer.
        let m = MotorParams::PAPER_TABLE1;
        let cfg = DtcConfig {
            delay_compensation: true,
            ..DtcConfig::default()
        };
        let mut d = dtc(cfg);
        let theta = 0.3;
        let i = Dq::new(0.0, 3.0).to_alpha_beta(theta);
        let out = d.step(i, theta, 0.0, 311.0, 1.5);
        // At standstill under V0 (the first v_{k-1}), the current decays by
        // Rs i h / Ls; torque follows.
        let decay = 1.0 - m.rs_ohm * SAMPLE_PERIOD_S / m.ls_h;
        let psi_next = d.observer().flux_wb() - i * (m.rs_ohm * SAMPLE_PERIOD_S);
        let want = estimate_torque_nm(psi_next, i * decay, &m);
        assert!((out.torque_est_nm - want).abs() < 1e-12);
        assert!(out.torque_est_nm < m.torque_constant_nm_a() * 3.0);
    }

    /// A DTC whose first sample puts the observed flux at `|psi|` and load
    /// angle `delta` (rotor at theta_e = 0): the current model is exact at
    /// the first sample, so the current is what makes that flux.
    fn current_for_flux(psi_wb: f64, delta_rad: f64) -> AlphaBeta {
        let m = MotorParams::PAPER_TABLE1;
        let psi = Dq::new(psi_wb, 0.0).to_alpha_beta(delta_rad);
        (psi - AlphaBeta::new(m.psi_r_wb, 0.0)) * (1.0 / m.ls_h)
    }

    #[test]
    fn past_pull_out_the_demand_turns_back() {
        // Flux 100 deg behind the rotor: torque is negative but past its
        // peak; asking for more negative torque must not turn it further.
        let i = current_for_flux(0.2, -100f64.to_radians());
        let mut d = dtc(DtcConfig::default());
        let out = d.step(i, 0.0, 0.0, 311.0, -4.0);
        assert_eq!(out.torque_demand, TorqueDemand::Decrease);
        assert_eq!(out.sector, 5);
        assert!(out.flux_up);
        // The plain table would turn the flux back further: V(k-1) = V4.
        assert_eq!(
            switching_table_after(VoltageVector::V0, 5, true, out.torque_demand),
            VoltageVector::V4
        );
        assert_eq!(
            out.vector,
            VoltageVector::V6,
            "V(k+1): turn towards the rotor"
        );
        // Inside the pull-out angle the table is left alone.
        let i = current_for_flux(0.2, -60f64.to_radians());
        let mut d = dtc(DtcConfig::default());
        let out = d.step(i, 0.0, 0.0, 311.0, -4.0);
        assert_eq!(out.torque_demand, TorqueDemand::Decrease);
        assert_eq!(
            out.vector,
            switching_table(out.sector, out.flux_up, out.torque_demand)
        );
    }

    #[test]
    fn hold_with_sagging_flux_raises_it() {
        let m = MotorParams::PAPER_TABLE1;
        let delta = 40f64.to_radians();
        let i = current_for_flux(0.09, delta);
        let psi = Dq::new(0.09, 0.0).to_alpha_beta(delta);
        let torque = estimate_torque_nm(psi, i, &m);
        let mut d = dtc(DtcConfig::default());
        assert!(d.flux_reference_wb(torque) - 0.09 > DtcConfig::default().flux_band_wb);
        let out = d.step(i, 0.0, 0.0, 311.0, torque);
        assert_eq!(out.torque_demand, TorqueDemand::Hold);
        assert_eq!(out.sector, 2);
        assert_eq!(out.vector, VoltageVector::V2, "V(k), not a zero vector");
        // Flux inside its band: Hold rests on a zero vector as the table says.
        let psi_ok = d.flux_reference_wb(torque);
        let i = current_for_flux(psi_ok, delta);
        let torque = estimate_torque_nm(Dq::new(psi_ok, 0.0).to_alpha_beta(delta), i, &m);
        let mut d = dtc(DtcConfig::default());
        let out = d.step(i, 0.0, 0.0, 311.0, torque);
        assert_eq!(out.torque_demand, TorqueDemand::Hold);
        assert!(out.vector.is_zero());
    }

    #[test]
    fn rejects_bad_config() {
        let m = MotorParams::PAPER_TABLE1;
        let bad_band = DtcConfig {
            flux_band_wb: 0.0,
            ..DtcConfig::default()
        };
        assert!(Dtc::new(bad_band, &m, SAMPLE_PERIOD_S).is_err());
        let bad_ref = DtcConfig {
            flux_reference: FluxReference::Constant(-0.1),
            ..DtcConfig::default()
        };
        assert!(Dtc::new(bad_ref, &m, SAMPLE_PERIOD_S).is_err());
        let no_poles = MotorParams { pole_pairs: 0, ..m };
        assert!(Dtc::new(DtcConfig::default(), &no_poles, SAMPLE_PERIOD_S).is_err());
    }
}
