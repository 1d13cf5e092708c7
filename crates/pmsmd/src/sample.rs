//! One loop period as the daemon's side keeps it: the values of every
//! telemetry field (in `pmsm_api::ALL_FIELDS` order) and the drive state.
//! The only place that reads `pmsm_rt::Telemetry`.

use crate::state::DriveState;
use pmsm_api::{Field, ALL_FIELDS};
use pmsm_rt::Telemetry;

/// Number of telemetry fields.
pub const FIELD_COUNT: usize = ALL_FIELDS.len();

/// One period's telemetry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Loop period index.
    pub period: u64,
    /// Values in `ALL_FIELDS` order (NaN: none this period, e.g. a lost
    /// Feedback's currents, PI's disturbance estimate).
    pub values: [f64; FIELD_COUNT],
    /// Drive state at this period.
    pub state: DriveState,
    /// The id of the last command the loop applied, if it had one.
    pub last_command_id: Option<u64>,
    /// Fault conditions present (bit `code - 1`), faults latched since the
    /// last clear, and the warnings acting, at this period.
    pub faults: SampleFaults,
}

/// The fault masks of one period (`pmsm_rt::FaultSet`, `Warnings`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SampleFaults {
    /// Conditions present.
    pub active_mask: u32,
    /// Tripped since the last clear.
    pub latched_mask: u32,
    /// Limits acting.
    pub warnings_mask: u32,
    /// The code of the first fault since the last clear, 0 if none.
    pub first_fault: u16,
}

impl Sample {
    /// The daemon's sample of one loop telemetry record.
    pub fn from_loop(t: &Telemetry) -> Sample {
        let nan = f64::NAN;
        let currents = t.currents_a();
        let mut values = [nan; FIELD_COUNT];
        for (v, f) in values.iter_mut().zip(ALL_FIELDS.iter()) {
            *v = match f {
                Field::SpeedRpm => t.speed_rpm().unwrap_or(nan),
                Field::SpeedRefRpm => t.speed_ref_rpm,
                Field::TeNm => t.torque_nm().unwrap_or(nan),
                Field::TeRefNm => t.torque_ref_nm().unwrap_or(nan),
                Field::PsiWb => t.flux_wb().unwrap_or(nan),
                Field::DisturbanceRadS2 => t.disturbance_rad_s2().unwrap_or(nan),
                Field::IAA => currents.map_or(nan, |c| c.0),
                Field::IBA => currents.map_or(nan, |c| c.1),
                Field::Vector => f64::from(t.vector_sent.index()),
                Field::LoadNm => t.load_measured_nm,
                Field::WakeLatencyUs => t.wake_latency_ns as f64 * 1e-3,
            };
        }
        Sample {
            period: t.period,
            values,
            state: t.state,
            last_command_id: crate::rt_thread::client_id(t.last_applied_id),
            faults: SampleFaults {
                active_mask: t.active_faults.0,
                latched_mask: t.latched_faults.0,
                warnings_mask: t.warnings.0,
                first_fault: t.first_fault.map_or(0, |f| f.code.code()),
            },
        }
    }

    /// The value of `field`.
    pub fn get(&self, field: Field) -> f64 {
        self.values[field_index(field)]
    }
}

/// Position of `field` in `ALL_FIELDS`.
pub fn field_index(field: Field) -> usize {
    ALL_FIELDS.iter().position(|f| *f == field).unwrap_or(0)
}
