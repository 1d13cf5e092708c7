//! `controller`: switch the speed controller by name at run time.

use super::{applied, CmdResult};
use crate::shared::{lock, Shared};
use pmsm_api::{ErrorCode, RequestError};
use pmsm_control::ControllerKind;
use std::sync::Arc;

pub async fn run(shared: &Arc<Shared>, _id: Option<u64>, name: ControllerKind) -> CmdResult {
    let _one = shared.command_lock.lock().await;
    if *lock(&shared.controller) == name {
        return Ok(applied(shared.link.periods()));
    }
    Err(RequestError::new(
        ErrorCode::LoopUnavailable,
        format!(
            "this loop cannot switch controllers while it runs (running: {})",
            lock(&shared.controller)
        ),
    ))
}
