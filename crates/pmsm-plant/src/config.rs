//! Plant configuration and its validation.

use pmsm_core::{MotorParams, DEFAULT_DC_BUS_V};

use crate::error::PlantError;

/// Upper bound on RK4 sub-steps per 50 us period.
pub const MAX_SUBSTEPS_PER_PERIOD: u32 = 4096;
/// Default RK4 sub-steps per control period.
pub const DEFAULT_SUBSTEPS_PER_PERIOD: u32 = 2;
/// Highest DC-bus voltage the status frame can carry (0.1 V LSB in a `u16`).
pub const MAX_DC_BUS_V: f64 = 6000.0;

/// The rotor-angle sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum EncoderModel {
    /// The true mechanical angle, wrapped into `[0, 2 pi)`.
    Ideal,
    /// A 17-bit absolute encoder: the angle floors to the line it has passed
    /// (`pmsm_core::scaling::angle_to_counts` / `counts_to_angle_rad`), the
    /// grid the protocol carries.
    #[default]
    Quantised17,
}

/// The phase-current sensors (and the DC-bus voltage reading of the same
/// measurement board).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum CurrentSensorModel {
    /// True phase currents and the configured bus voltage.
    Ideal,
    /// Phase currents rounded to 1 mA and saturating at +-32.767 A
    /// (`scaling::current_to_raw` / `current_from_raw`); the bus voltage on
    /// the 0.1 V grid of the status frame. A run over the bus therefore sees
    /// exactly the values of an in-process run.
    #[default]
    Quantised1mA,
}

/// Everything that defines a plant.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PlantConfig {
    /// Motor parameters; default the paper's Table 1.
    pub motor: MotorParams,
    /// DC-bus voltage, V; default 311 V. Held constant (stiff bus, no ripple).
    pub dc_bus_v: f64,
    /// RK4 sub-steps inside each 50 us period (>= 1); default 2. A
    /// free-running `advance(dt)` uses steps no longer than
    /// `SAMPLE_PERIOD_S / substeps`, and shorter ones where the load stand's
    /// brake band is stiff (see `Plant::advance`). Over the paper's scenario
    /// the default stays within 4e-9 A and 6e-7 rpm of 8 sub-steps
    /// (`pmsm-experiment`'s `plant_accuracy` test; RK4's error falls as the
    /// fourth power of the step: 1 sub-step is within 7e-8 A and 9e-6 rpm).
    pub substeps_per_period: u32,
    /// The encoder's resolution.
    pub encoder: EncoderModel,
    /// The current sensors' grid and range.
    pub current_sensor: CurrentSensorModel,
    /// Mechanical rotor angle at t = 0, rad (any finite value; wrapped).
    pub initial_theta_m_rad: f64,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            motor: MotorParams::PAPER_TABLE1,
            dc_bus_v: DEFAULT_DC_BUS_V,
            substeps_per_period: DEFAULT_SUBSTEPS_PER_PERIOD,
            encoder: EncoderModel::default(),
            current_sensor: CurrentSensorModel::default(),
            initial_theta_m_rad: 0.0,
        }
    }
}

impl PlantConfig {
    /// Ideal sensors (true angle and currents): for tests and references.
    pub fn ideal_sensors(mut self) -> Self {
        self.encoder = EncoderModel::Ideal;
        self.current_sensor = CurrentSensorModel::Ideal;
        self
    }

    /// Check every field; the plant only ever holds a validated config.
    pub fn validate(&self) -> Result<(), PlantError> {
        validate_motor(&self.motor)?;
        check(
            "dc_bus_v",
            self.dc_bus_v,
            (0.0..=MAX_DC_BUS_V).contains(&self.dc_bus_v),
            "0 ..= 6000 V",
        )?;
        if self.substeps_per_period == 0 || self.substeps_per_period > MAX_SUBSTEPS_PER_PERIOD {
            return Err(PlantError::Substeps(self.substeps_per_period));
        }
        check(
            "initial_theta_m_rad",
            self.initial_theta_m_rad,
            self.initial_theta_m_rad.is_finite(),
            "finite",
        )
    }
}

/// Check that motor parameters describe a physical machine: `np` in 1..=64,
/// `Ls`, `J` positive, `Rs`, `psi_r`, `B` non-negative, all finite and of a
/// sane size (the integrator is explicit, so absurd values are refused).
pub fn validate_motor(m: &MotorParams) -> Result<(), PlantError> {
    if m.pole_pairs == 0 || m.pole_pairs > 64 {
        return Err(PlantError::OutOfRange {
            name: "pole_pairs",
            value: m.pole_pairs as f64,
            range: "1 ..= 64",
        });
    }
    let nonneg = |x: f64| x.is_finite() && (0.0..=1e6).contains(&x);
    let positive = |x: f64| x.is_finite() && x > 0.0 && x <= 1e12;
    check("rs_ohm", m.rs_ohm, nonneg(m.rs_ohm), "0 ..= 1e6")?;
    check(
        "ls_h",
        m.ls_h,
        positive(m.ls_h) && m.ls_h >= 1e-7,
        "1e-7 ..= 1e12",
    )?;
    check("psi_r_wb", m.psi_r_wb, nonneg(m.psi_r_wb), "0 ..= 1e6")?;
    check(
        "j_kg_m2",
        m.j_kg_m2,
        positive(m.j_kg_m2) && m.j_kg_m2 >= 1e-9,
        "1e-9 ..= 1e12",
    )?;
    check(
        "b_nm_s_rad",
        m.b_nm_s_rad,
        nonneg(m.b_nm_s_rad),
        "0 ..= 1e6",
    )
}

fn check(name: &'static str, value: f64, ok: bool, range: &'static str) -> Result<(), PlantError> {
    if ok {
        Ok(())
    } else {
        Err(PlantError::OutOfRange { name, value, range })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_bad_fields_are_named() {
        assert_eq!(PlantConfig::default().validate(), Ok(()));
        let mut c = PlantConfig::default();
        c.motor.ls_h = 0.0;
        assert!(matches!(
            c.validate(),
            Err(PlantError::OutOfRange { name: "ls_h", .. })
        ));
        let c = PlantConfig {
            substeps_per_period: 0,
            ..PlantConfig::default()
        };
        assert_eq!(c.validate(), Err(PlantError::Substeps(0)));
        let c = PlantConfig {
            dc_bus_v: f64::NAN,
            ..PlantConfig::default()
        };
        assert!(matches!(
            c.validate(),
            Err(PlantError::OutOfRange {
                name: "dc_bus_v",
                ..
            })
        ));
        let mut c = PlantConfig::default();
        c.motor.pole_pairs = 0;
        assert!(c.validate().is_err());
    }
}
