//! `disable`: gates off at once (Running -> Ready, Ready -> Disabled; a
//! latched fault stays).

use super::{applied, CmdResult};
use crate::shared::Shared;
use pmsm_rt::Request;
use std::sync::Arc;

pub async fn run(shared: &Arc<Shared>, id: Option<u64>) -> CmdResult {
    let _one = shared.command_lock.lock().await;
    Ok(applied(shared.loop_command(id, Request::Disable).await?))
}
