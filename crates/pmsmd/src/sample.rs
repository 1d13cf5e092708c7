//! One loop period as the daemon's side keeps it: the values of every
//! telemetry field (in `pmsm_api::ALL_FIELDS` order) and the drive state.
//! The only place that reads `pmsm_rt::Telemetry`.

use crate::state::DriveState;
use pmsm_api::{Field, ALL_FIELDS};
use pmsm_core::units::rad_s_to_rpm;
use pmsm_rt::Telemetry;

/// Number of telemetry fields.
pub const FIELD_COUNT: usize = ALL_FIELDS.len();

/// One period's telemetry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Loop period index.
    pub period: u64,
    /// Values in `ALL_FIELDS` order (NaN: none this period, e.g. a lost
    /// Feedback's currents).
    pub values: [f64; FIELD_COUNT],
    /// Drive state at this period.
    pub state: DriveState,
    /// Whether the Feedback due this period was lost.
    pub feedback_lost: bool,
    /// Wake-up latency, ns.
    pub wake_latency_ns: u64,
    /// The id of the last command the loop applied, if known.
    pub last_command_id: Option<u64>,
}

impl Sample {
    /// The daemon's sample of one loop telemetry record.
    pub fn from_loop(t: &Telemetry) -> Sample {
        let nan = f64::NAN;
        let out = t.output.as_ref();
        let s = t.sample.as_ref();
        let mut values = [nan; FIELD_COUNT];
        for (i, f) in ALL_FIELDS.iter().enumerate() {
            values[i] = match f {
                Field::SpeedRpm => out.map_or(nan, |o| rad_s_to_rpm(o.omega_est_rad_s)),
                Field::SpeedRefRpm => t.speed_ref_rpm,
                Field::TeNm => out.map_or(nan, |o| o.torque_est_nm),
                Field::TeRefNm => out.map_or(nan, |o| o.torque_ref_nm),
                Field::PsiWb => out.map_or(nan, |o| o.flux_est_wb),
                Field::DisturbanceRadS2 => out.map_or(nan, |o| o.disturbance_est_rad_s2),
                Field::IAA => s.map_or(nan, |s| s.i_a_a),
                Field::IBA => s.map_or(nan, |s| s.i_b_a),
                Field::Vector => f64::from(t.vector_sent.index()),
                Field::LoadNm => t.load_measured_nm,
                Field::WakeLatencyUs => t.wake_latency_ns as f64 * 1e-3,
            };
        }
        Sample {
            period: t.period,
            values,
            state: DriveState::from_loop(t.state),
            feedback_lost: t.feedback_period.is_some() && t.sample.is_none(),
            wake_latency_ns: t.wake_latency_ns,
            last_command_id: None,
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
