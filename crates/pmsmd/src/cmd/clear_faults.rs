//! `clear-faults`: leave Fault for Disabled (never straight to Running).

use super::{applied, CmdResult};
use crate::shared::Shared;
use crate::state::DriveState;
use std::sync::Arc;

pub async fn run(shared: &Arc<Shared>, id: Option<u64>) -> CmdResult {
    let _one = shared.command_lock.lock().await;
    match shared.drive_state() {
        // Leaving the loop's safe state goes through Disable.
        DriveState::Fault(_) => Ok(applied(shared.loop_command(id, |c| c.disable()).await?)),
        _ => Ok(applied(shared.link.periods())),
    }
}
