//! `controller`: switch the speed controller by name at run time. The loop
//! presets the new one from the running one's torque reference and
//! disturbance estimate (bumpless) and swaps it in.

use super::{applied, CmdResult};
use crate::shared::{lock, Shared};
use pmsm_api::{ErrorCode, RequestError};
use pmsm_control::ControllerKind;
use pmsm_rt::Request;
use std::sync::Arc;

pub async fn run(shared: &Arc<Shared>, id: Option<u64>, name: ControllerKind) -> CmdResult {
    // Built here, off the loop: the gains were validated at start.
    let controller = crate::rt_thread::speed_controller(&shared.config, name)
        .map_err(|e| RequestError::new(ErrorCode::InvalidRequest, e.to_string()))?;
    let _one = shared.command_lock.lock().await;
    let period = shared
        .loop_command(id, Request::SwitchController(controller))
        .await?;
    *lock(&shared.controller) = name;
    Ok(applied(period))
}
