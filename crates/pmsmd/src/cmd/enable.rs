//! `enable`: follow the speed reference. The loop refuses it while a fault
//! is latched or a quick stop runs; the reply carries its reason.

use super::{applied, CmdResult};
use crate::shared::Shared;
use pmsm_rt::Request;
use std::sync::Arc;

pub async fn run(shared: &Arc<Shared>, id: Option<u64>) -> CmdResult {
    let _one = shared.command_lock.lock().await;
    Ok(applied(shared.loop_command(id, Request::Enable).await?))
}
