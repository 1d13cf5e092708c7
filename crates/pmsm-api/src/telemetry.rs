//! Telemetry on the socket: windows of the loop's samples, each field with
//! its last value and its minimum and maximum over the window, so that a
//! short dip survives decimation.

use serde::{Deserialize, Deserializer, Serialize};
use std::collections::BTreeMap;

/// A signal of the loop's telemetry. Names (JSON keys and CSV columns) carry
/// their unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Field {
    /// Measured (estimated) mechanical speed, rpm.
    SpeedRpm,
    /// Speed reference the loop follows (after the ramp), rpm.
    SpeedRefRpm,
    /// Estimated electromagnetic torque Te, N m.
    TeNm,
    /// Torque reference Te*, N m.
    TeRefNm,
    /// Estimated stator-flux magnitude |psi_s|, Wb.
    PsiWb,
    /// The speed controller's disturbance estimate (FTDO, ESO), rad/s^2
    /// (NaN for PI, which has none).
    DisturbanceRadS2,
    /// Phase-a current, A.
    IAA,
    /// Phase-b current, A.
    IBA,
    /// Voltage vector index sent (0..=7; 0 and 7 are zero vectors).
    Vector,
    /// Measured load torque of the load stand, N m.
    LoadNm,
    /// How late the loop woke for the period, us.
    WakeLatencyUs,
}

/// Every field, in column order.
pub const ALL_FIELDS: [Field; 11] = [
    Field::SpeedRpm,
    Field::SpeedRefRpm,
    Field::TeNm,
    Field::TeRefNm,
    Field::PsiWb,
    Field::DisturbanceRadS2,
    Field::IAA,
    Field::IBA,
    Field::Vector,
    Field::LoadNm,
    Field::WakeLatencyUs,
];

impl Field {
    /// Its JSON key and CSV column name.
    pub fn name(self) -> &'static str {
        match self {
            Field::SpeedRpm => "speed_rpm",
            Field::SpeedRefRpm => "speed_ref_rpm",
            Field::TeNm => "te_nm",
            Field::TeRefNm => "te_ref_nm",
            Field::PsiWb => "psi_wb",
            Field::DisturbanceRadS2 => "disturbance_rad_s2",
            Field::IAA => "i_a_a",
            Field::IBA => "i_b_a",
            Field::Vector => "vector",
            Field::LoadNm => "load_nm",
            Field::WakeLatencyUs => "wake_latency_us",
        }
    }
}

/// One field over one window. A value that is NaN (a signal with none
/// now, such as PI's disturbance estimate) is written as `null`, as
/// serde_json writes every NaN, and read back as NaN.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FieldStat {
    /// The window's last value.
    #[serde(deserialize_with = "f64_or_nan")]
    pub last: f64,
    /// Its smallest value.
    #[serde(deserialize_with = "f64_or_nan")]
    pub min: f64,
    /// Its largest value.
    #[serde(deserialize_with = "f64_or_nan")]
    pub max: f64,
}

/// A number, or `null` for NaN: without this a window holding a NaN is
/// written fine and then refused by every reader.
fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl FieldStat {
    /// A window of one value.
    pub fn new(v: f64) -> FieldStat {
        FieldStat {
            last: v,
            min: v,
            max: v,
        }
    }

    /// Adds a later value to the window (NaN values do not move min/max).
    pub fn push(&mut self, v: f64) {
        self.last = v;
        if v < self.min || self.min.is_nan() {
            self.min = v;
        }
        if v > self.max || self.max.is_nan() {
            self.max = v;
        }
    }
}

/// One telemetry message: the samples of one window at the subscriber's
/// rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TelemetryWindow {
    /// Window counter of this subscription, from 0.
    pub seq: u64,
    /// Loop period index of the window's last sample.
    pub period: u64,
    /// Time of the window's last sample since the loop started, s
    /// (period x 50 us).
    pub t_s: f64,
    /// Samples the window summarises.
    pub samples: u64,
    /// Samples this subscriber lost since the previous window because it
    /// read too slowly (0 when it keeps up).
    pub lost: u64,
    /// Samples the loop itself could not publish since the previous window
    /// (its telemetry channel was full).
    pub loop_dropped: u64,
    /// The drive state at the last sample (`running`, `fault`, ...).
    pub state: String,
    /// Fault code latched at the last sample, 0 if none.
    pub fault_code: u16,
    /// The fault conditions present at the last sample: bit `code - 1`
    /// per code (`pmsm_rt::FaultSet`, docs/faults.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub active_mask: Option<u32>,
    /// Every fault tripped since the last clear, at the last sample: bit
    /// `code - 1` per code.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latched_mask: Option<u32>,
    /// The limits acting at the last sample (non-latching warnings): bit 0
    /// torque, 1 current, 2 speed, 3 voltage, 4 CAN error-passive
    /// (`pmsm_rt::Warning`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warnings_mask: Option<u32>,
    /// The code of the first fault since the last clear, at the last
    /// sample (0: none; docs/faults.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_fault: Option<u16>,
    /// The id of the last command the loop applied, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_command_id: Option<u64>,
    /// The subscribed fields.
    pub values: BTreeMap<Field, FieldStat>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_dip_survives_the_window() {
        let mut s = FieldStat::new(1000.0);
        for v in [999.0, 950.0, 998.0, 1000.0] {
            s.push(v);
        }
        assert_eq!(
            s,
            FieldStat {
                last: 1000.0,
                min: 950.0,
                max: 1000.0
            }
        );
    }

    #[test]
    fn a_nan_value_reads_back_as_nan() {
        let json = serde_json::to_string(&FieldStat::new(f64::NAN)).unwrap();
        assert_eq!(json, r#"{"last":null,"min":null,"max":null}"#);
        let back: FieldStat = serde_json::from_str(&json).unwrap();
        assert!(back.last.is_nan() && back.min.is_nan() && back.max.is_nan());
        assert!(serde_json::from_str::<FieldStat>(r#"{"last":1,"min":0}"#).is_err());
    }

    #[test]
    fn field_names_are_the_serde_names() {
        for f in ALL_FIELDS {
            let json = serde_json::to_string(&f).unwrap();
            assert_eq!(json, format!("\"{}\"", f.name()));
        }
    }
}
