//! `quick-stop`: ramp the speed to zero at the quick-stop deceleration,
//! then disable. The reply comes once the drive is disabled.

use super::{applied, CmdResult};
use crate::shared::{lock, Shared};
use crate::state::DriveState;
use std::sync::Arc;
use std::time::Duration;

/// Below this |speed| the motor counts as stopped, rpm.
pub const STOPPED_RPM: f64 = 20.0;

/// Runs the quick stop; also the first half of the daemon's shutdown.
pub async fn stop_motor(shared: &Arc<Shared>, id: Option<u64>) -> CmdResult {
    if !matches!(shared.drive_state(), DriveState::Running) {
        return Ok(applied(shared.loop_command(id, |c| c.disable()).await?));
    }
    *lock(&shared.state_override) = Some(DriveState::QuickStop);
    let result = ramp_down_then_disable(shared, id).await;
    *lock(&shared.state_override) = None;
    result
}

/// Periods between two steps of the daemon-side ramp (1 ms).
const RAMP_STEP_PERIODS: u64 = 20;

/// Steps the set-point towards zero every millisecond of loop time at the
/// quick-stop deceleration (in loop periods, so at any pace), waits for
/// the speed to settle, then disables.
async fn ramp_down_then_disable(shared: &Arc<Shared>, id: Option<u64>) -> CmdResult {
    let decel = shared.config.limits.quick_stop_decel_rpm_s;
    let step_rpm = decel * RAMP_STEP_PERIODS as f64 * pmsm_core::SAMPLE_PERIOD_S;
    let mut setpoint = lock(&shared.setpoints).speed_rpm;
    while setpoint != 0.0 {
        setpoint = if setpoint.abs() <= step_rpm {
            0.0
        } else {
            setpoint - step_rpm.copysign(setpoint)
        };
        let p = shared.loop_command(None, |c| c.set_speed(setpoint)).await?;
        lock(&shared.setpoints).speed_rpm = setpoint;
        shared
            .wait_for_period(p + RAMP_STEP_PERIODS, Duration::from_secs(2))
            .await?;
    }
    // Settle: at most 0.1 s of loop time.
    let until = shared.link.periods() + 2000;
    while shared.link.periods() < until && shared.fanout.view().speed_rpm.abs() >= STOPPED_RPM {
        let next = shared.link.periods() + RAMP_STEP_PERIODS;
        shared.wait_for_period(next, Duration::from_secs(2)).await?;
    }
    Ok(applied(shared.loop_command(id, |c| c.disable()).await?))
}

pub async fn run(shared: &Arc<Shared>, id: Option<u64>) -> CmdResult {
    let _one = shared.command_lock.lock().await;
    stop_motor(shared, id).await
}
