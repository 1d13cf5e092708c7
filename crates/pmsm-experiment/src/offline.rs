//! The closed loop in process: the plant of `pmsm-plant` and the drive
//! controller of `pmsm-control`, period by period, with the one-sample delay
//! of a real drive (the plant applies `v_k` during `[t_{k+1}, t_{k+2}]`).
//! With [`ActuationDelay::TwoSample`] in `ClosedLoopConfig::drive` each
//! decision waits one more period in a one-element FIFO (V0 first) before
//! the plant latches it, so `v_k` acts during `[t_{k+2}, t_{k+3}]`: the
//! real-time loop's two-sample schedule, in process.

use crate::report::{FluxCheck, PhysicalLimits};
use crate::runner::{progress_stride, ClosedLoopRunner, ControllerKind, RunError};
use crate::scenario::Scenario;
use crate::trace::{Trace, TracePoint};
use pmsm_control::{
    ActuationDelay, DriveConfig, DriveController, FluxReference, SpeedGains, SpeedReference,
    TorqueLimit,
};
use pmsm_core::units::{rad_s_to_rpm, rpm_to_rad_s};
use pmsm_core::VoltageVector;
use pmsm_plant::limits::{
    flux_for_torque_mtpa, flux_torque_capability, load_step_drop_bound, time_optimal_settling,
};
use pmsm_plant::{LimitsError, LoadEvent, Plant, PlantConfig};

/// Everything a closed-loop run is built from, offline or through the HIL
/// path: the plant the (emulated) drive runs, the drive controller's
/// settings, and the gains of every speed controller. The torque limit of
/// every speed controller is replaced by the scenario's, so all share one
/// limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosedLoopConfig {
    /// Motor, bus, sensors and integration of the plant.
    pub plant: PlantConfig,
    /// DTC, speed estimator and sample period of the controller side.
    pub drive: DriveConfig,
    /// Gains of PI, P+ESO, FTC+FTDO and FTC+FTDO+.
    pub speed: SpeedGains,
}

impl ClosedLoopConfig {
    /// The defaults of the plant and control crates: the tuned gains live
    /// there, next to the controllers.
    pub fn paper() -> ClosedLoopConfig {
        ClosedLoopConfig::paper_with_delay(ActuationDelay::OneSample)
    }

    /// [`ClosedLoopConfig::paper`] with the drive's actuation `delay` (and the
    /// DTC's delay compensation measured best for it,
    /// `DriveConfig::for_actuation_delay`).
    pub fn paper_with_delay(delay: ActuationDelay) -> ClosedLoopConfig {
        ClosedLoopConfig {
            plant: PlantConfig::default(),
            drive: DriveConfig::for_actuation_delay(delay),
            speed: SpeedGains::default(),
        }
    }

    /// The drive controller of a `kind` run of `scenario`: the shared drive
    /// settings at the scenario's sample period, and that speed controller
    /// with the scenario's torque limit. Offline and HIL runs both build it
    /// here, so they run the very same controller.
    pub(crate) fn drive_controller(
        &self,
        kind: ControllerKind,
        scenario: &Scenario,
    ) -> Result<DriveController, RunError> {
        let drive = DriveConfig {
            sample_period_s: scenario.sample_period_s,
            ..self.drive
        };
        let limit = TorqueLimit {
            max_nm: scenario.torque_limit_nm,
        };
        let speed = self
            .speed
            .build(kind, &self.drive.motor, scenario.sample_period_s, limit)
            .map_err(|e| RunError::setup(kind, e))?;
        DriveController::new(drive, speed).map_err(|e| RunError::setup(kind, e))
    }
}

/// Plant and controller in this process.
#[derive(Debug, Clone)]
pub struct OfflineRunner {
    config: ClosedLoopConfig,
}

impl OfflineRunner {
    /// A runner with these settings.
    pub fn new(config: ClosedLoopConfig) -> OfflineRunner {
        OfflineRunner { config }
    }

    /// A runner with [`ClosedLoopConfig::paper`].
    pub fn paper() -> OfflineRunner {
        OfflineRunner::new(ClosedLoopConfig::paper())
    }

    /// Its settings.
    pub fn config(&self) -> &ClosedLoopConfig {
        &self.config
    }
}

impl ClosedLoopRunner for OfflineRunner {
    fn run(
        &mut self,
        scenario: &Scenario,
        controller: ControllerKind,
        progress: &dyn Fn(f64),
    ) -> Result<Trace, RunError> {
        scenario.validate()?;
        let cfg = &self.config;
        let mut drive = cfg.drive_controller(controller, scenario)?;
        let mut plant = Plant::try_new(cfg.plant).map_err(|e| RunError::setup(controller, e))?;
        plant
            .load_stand()
            .schedule(LoadEvent::Step {
                at_s: scenario.load_step_at_s,
                torque_nm: scenario.load_torque_nm,
            })
            .map_err(|e| RunError::setup(controller, e))?;

        let samples = scenario.sample_count();
        let stride = progress_stride(samples);
        let mut trace = Trace::with_capacity(samples);
        let two_sample = cfg.drive.actuation_delay == ActuationDelay::TwoSample;
        // The decision of the last sample, not yet latched (two-sample delay).
        let mut in_flight = VoltageVector::V0;
        for k in 0..samples {
            let t_s = scenario.time_of_sample_s(k);
            let sample = plant.sample();
            let r = scenario.reference_at(t_s);
            let out = drive.step(
                &sample,
                &SpeedReference {
                    omega_ref_rad_s: r.omega_ref_rad_s,
                    omega_ref_dot_rad_s2: r.omega_ref_dot_rad_s2,
                },
            );
            let state = plant.state();
            let point = TracePoint {
                time_s: state.time_s,
                speed_rpm: rad_s_to_rpm(state.omega_m_rad_s),
                torque_em_nm: state.torque_em_nm,
                torque_ref_nm: out.torque_ref_nm,
                load_torque_nm: state.load_torque_nm,
                flux_wb: state.psi_s_wb,
            };
            if let Some(what) = first_non_finite(&point) {
                return Err(RunError::Diverged {
                    controller: controller.key(),
                    t_s,
                    what,
                });
            }
            trace.push(point);
            // The plant latches this for [t_{k+1}, t_{k+2}].
            let latched = if two_sample {
                std::mem::replace(&mut in_flight, out.vector)
            } else {
                out.vector
            };
            plant
                .try_advance(scenario.sample_period_s, latched)
                .map_err(|e| RunError::setup(controller, e))?;
            if k % stride == 0 {
                progress(k as f64 / samples as f64);
            }
        }
        progress(1.0);
        Ok(trace)
    }
}

fn first_non_finite(p: &TracePoint) -> Option<&'static str> {
    [
        (p.speed_rpm, "speed"),
        (p.torque_em_nm, "torque"),
        (p.torque_ref_nm, "torque reference"),
        (p.flux_wb, "stator flux"),
    ]
    .into_iter()
    .find(|(v, _)| !v.is_finite())
    .map(|(_, what)| what)
}

/// The bounds of `pmsm_plant::limits` for `scenario` on the motor, bus and
/// DTC flux reference of `config`.
pub fn physical_limits(
    scenario: &Scenario,
    config: &ClosedLoopConfig,
) -> Result<PhysicalLimits, LimitsError> {
    let motor = &config.plant.motor;
    let dc_bus_v = config.plant.dc_bus_v;
    let limit_nm = scenario.torque_limit_nm;
    let speed_ref_rad_s = rpm_to_rad_s(scenario.speed_ref_rpm);
    let settling = time_optimal_settling(
        motor,
        dc_bus_v,
        limit_nm,
        speed_ref_rad_s,
        scenario.settling_band_fraction,
        scenario.sample_period_s,
    )?;
    // Detection delay 0: the load is seen at the very next sample, the most
    // favourable case, so the bound holds for any speed estimator.
    let drop = load_step_drop_bound(
        motor,
        dc_bus_v,
        limit_nm,
        speed_ref_rad_s,
        scenario.load_torque_nm,
        scenario.sample_period_s,
        0,
    )?;
    // The same bound when the load is noticed 0, 1 or 2 samples late: a
    // speed estimate from a 17-bit encoder cannot see the first sample's
    // deceleration (0.5 a h^2 = 1.9e-5 rad for 2 N m, below one count).
    let mut by_delay = [0.0; 3];
    for (samples, slot) in (0u32..).zip(by_delay.iter_mut()) {
        *slot = load_step_drop_bound(
            motor,
            dc_bus_v,
            limit_nm,
            speed_ref_rad_s,
            scenario.load_torque_nm,
            scenario.sample_period_s,
            samples,
        )?
        .drop_rpm;
    }
    let (reference_name, flux_ref_wb) = match config.drive.dtc.flux_reference {
        FluxReference::Mtpa => ("MTPA".to_string(), flux_for_torque_mtpa(motor, limit_nm)),
        FluxReference::Constant(psi) => (format!("constant {psi:.4} Wb"), psi),
    };
    let torque_at_psi_r_nm = flux_torque_capability(motor, motor.psi_r_wb);
    let torque_at_flux_ref_nm = flux_torque_capability(motor, flux_ref_wb);
    Ok(PhysicalLimits {
        settling_ms_min: settling.settling_s * 1e3,
        drop_rpm_min: drop.drop_rpm,
        drop_rpm_min_by_detection_delay: by_delay,
        flux: FluxCheck {
            psi_r_wb: motor.psi_r_wb,
            torque_at_psi_r_nm,
            torque_limit_nm: limit_nm,
            psi_r_sufficient: torque_at_psi_r_nm >= limit_nm,
            dtc_flux_reference: reference_name,
            flux_ref_at_torque_limit_wb: flux_ref_wb,
            torque_at_flux_ref_nm,
            sufficient: torque_at_flux_ref_nm >= limit_nm,
            flux_for_torque_limit_mtpa_wb: flux_for_torque_mtpa(motor, limit_nm),
        },
        assumptions: vec![
            "settling: bang-bang q current from standstill after the one-sample delay, \
             +-2/3 Vdc along q at any instant, |Te| <= the torque limit, i_d = 0, friction, \
             braking in time to peak inside the band"
                .to_string(),
            "drop: steady state before the load, the load lands just before a sample and is \
             seen at once, the answer acts one period later, then the q current rises at \
             2/3 Vdc up to the torque limit"
                .to_string(),
        ],
    })
}

#[cfg(test)]
mod tests;
