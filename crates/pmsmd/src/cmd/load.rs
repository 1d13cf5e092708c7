//! `load`: command the load stand (its CAN frame), refused outside the
//! configured limit.

use super::{applied, CmdResult};
use crate::shared::{lock, Shared};
use pmsm_api::{ErrorCode, RequestError};
use pmsm_rt::Request;
use std::sync::Arc;

/// Longest rise time a LoadCommand frame carries, s (u16 ms).
const MAX_RISE_S: f64 = 65.535;

pub async fn run(shared: &Arc<Shared>, id: Option<u64>, nm: f64, rise_s: Option<f64>) -> CmdResult {
    let max = shared.config.limits.max_load_nm;
    if !(nm.is_finite() && nm.abs() <= max) {
        return Err(RequestError::new(
            ErrorCode::OutOfRange,
            format!("load {nm} N m is outside +-{max} N m (limits.max_load_nm)"),
        ));
    }
    let rise = rise_s.unwrap_or(0.0);
    if !(rise.is_finite() && (0.0..=MAX_RISE_S).contains(&rise)) {
        return Err(RequestError::new(
            ErrorCode::OutOfRange,
            format!("rise_s {rise} is outside 0 ..= {MAX_RISE_S} s"),
        ));
    }
    let _one = shared.command_lock.lock().await;
    let period = shared
        .loop_command(
            id,
            Request::Load {
                torque_nm: nm,
                rise_time_s: rise,
                at_period: None,
                instant: pmsm_rt::LoadInstant::BOUNDARY,
            },
        )
        .await?;
    lock(&shared.setpoints).load_nm = nm;
    Ok(applied(period))
}
