//! `speed`: a new set-point, reached along a ramp (the request's, or the
//! configured acceleration). Refused, never clamped, outside the limits.

use super::{applied, CmdResult};
use crate::shared::{lock, Shared};
use pmsm_api::{ErrorCode, RequestError};
use pmsm_rt::Request;
use std::sync::Arc;

pub async fn run(
    shared: &Arc<Shared>,
    id: Option<u64>,
    rpm: f64,
    ramp_rpm_s: Option<f64>,
) -> CmdResult {
    let limits = &shared.config.limits;
    if !(rpm.is_finite() && rpm.abs() <= limits.max_speed_rpm) {
        return Err(RequestError::new(
            ErrorCode::OutOfRange,
            format!(
                "speed {rpm} rpm is outside +-{} rpm (limits.max_speed_rpm)",
                limits.max_speed_rpm
            ),
        ));
    }
    if let Some(r) = ramp_rpm_s {
        if !(r.is_finite() && r > 0.0 && r <= limits.accel_rpm_s) {
            return Err(RequestError::new(
                ErrorCode::OutOfRange,
                format!(
                    "ramp {r} rpm/s is outside 0 < ramp <= {} rpm/s (limits.accel_rpm_s)",
                    limits.accel_rpm_s
                ),
            ));
        }
    }
    let _one = shared.command_lock.lock().await;
    let period = shared
        .loop_command(
            id,
            Request::SetSpeed {
                speed_rpm: rpm,
                ramp_rpm_s,
            },
        )
        .await?;
    lock(&shared.setpoints).speed_rpm = rpm;
    Ok(applied(period))
}
