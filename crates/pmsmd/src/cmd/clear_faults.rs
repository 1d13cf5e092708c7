//! `clear-faults`: leave Fault for Disabled (never straight to Running).

use super::{applied, CmdResult};
use crate::shared::Shared;
use pmsm_rt::Request;
use std::sync::Arc;

pub async fn run(shared: &Arc<Shared>, id: Option<u64>) -> CmdResult {
    let _one = shared.command_lock.lock().await;
    Ok(applied(
        shared.loop_command(id, Request::ClearFaults).await?,
    ))
}
