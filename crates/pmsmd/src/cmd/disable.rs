//! `disable`: gates off at once (the loop sends enable = 0).

use super::{applied, CmdResult};
use crate::shared::Shared;
use std::sync::Arc;

pub async fn run(shared: &Arc<Shared>, id: Option<u64>) -> CmdResult {
    let _one = shared.command_lock.lock().await;
    Ok(applied(shared.loop_command(id, |c| c.disable()).await?))
}
