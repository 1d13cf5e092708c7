//! `enable`: follow the speed reference. Refused while a fault is latched
//! (clear it first: `clear-faults` leaves Fault for Disabled).

use super::{applied, CmdResult};
use crate::shared::Shared;
use crate::state::DriveState;
use pmsm_api::{ErrorCode, RequestError};
use std::sync::Arc;

pub async fn run(shared: &Arc<Shared>, id: Option<u64>) -> CmdResult {
    let _one = shared.command_lock.lock().await;
    match shared.drive_state() {
        DriveState::Fault(f) => Err(RequestError::new(
            ErrorCode::Refused,
            format!(
                "fault {} ({}) is latched: send clear-faults first, then enable",
                f.code(),
                f.name()
            ),
        )),
        DriveState::Running => Ok(applied(shared.link.periods())),
        _ => Ok(applied(shared.loop_command(id, |c| c.enable()).await?)),
    }
}
