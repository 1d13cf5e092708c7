//! `quick-stop`: the loop ramps the speed to zero at the quick-stop
//! deceleration, then disables. The reply comes once it is no longer in
//! QuickStop (disabled, or faulted on the way).

use super::{applied, CmdResult};
use crate::shared::{lock, Shared};
use crate::state::DriveState;
use pmsm_api::{ErrorCode, RequestError};
use pmsm_rt::Request;
use std::sync::Arc;
use std::time::Duration;

/// Periods between two looks at the state (1 ms of loop time).
const POLL_PERIODS: u64 = 20;

/// Quick stop, then wait for its end; also the first half of the daemon's
/// shutdown (`while_shutting_down`).
pub async fn stop_motor(
    shared: &Arc<Shared>,
    id: Option<u64>,
    while_shutting_down: bool,
) -> CmdResult {
    let taken = if while_shutting_down {
        shared
            .loop_command_unchecked(id, Request::QuickStop)
            .await?
    } else {
        shared.loop_command(id, Request::QuickStop).await?
    };
    lock(&shared.setpoints).speed_rpm = 0.0;
    // The ramp's length in loop time, and as long again to settle.
    let speed = shared.link.status().status().speed_ref_rpm.abs();
    let budget_s = 2.0 * speed / shared.config.limits.quick_stop_decel_rpm_s + 0.1;
    let end = taken + (budget_s / pmsm_core::SAMPLE_PERIOD_S) as u64;
    loop {
        let (state, at) = shared.drive_state_at();
        if state != DriveState::QuickStop && at > taken {
            return Ok(applied(at));
        }
        let p = shared.link.periods();
        if p >= end {
            return Err(RequestError::new(
                ErrorCode::LoopUnavailable,
                format!("the quick stop did not end within {budget_s:.2} s of loop time (state {state})"),
            ));
        }
        shared
            .wait_for_period(p + POLL_PERIODS, Duration::from_secs(2))
            .await?;
    }
}

pub async fn run(shared: &Arc<Shared>, id: Option<u64>) -> CmdResult {
    let _one = shared.command_lock.lock().await;
    stop_motor(shared, id, false).await
}
