//! `dump`: the flight recorder's newest samples (full loop rate) to a
//! file; the reply comes once it is written, with what it holds and
//! what it misses.

use super::CmdResult;
use crate::shared::Shared;
use pmsm_api::{ErrorCode, ReplyBody, RequestError};
use std::path::PathBuf;
use std::sync::Arc;

pub async fn run(shared: &Arc<Shared>, path: String, seconds: Option<f64>) -> CmdResult {
    let me = Arc::clone(shared);
    // Copying and writing a few MB: off the runtime's threads.
    let summary =
        tokio::task::spawn_blocking(move || me.flight.dump_request(&PathBuf::from(path), seconds))
            .await
            .map_err(|e| {
                RequestError::new(ErrorCode::Io, format!("the dump did not complete: {e}"))
            })??;
    tracing::info!(
        "flight recorder: dump {} written: {}",
        summary.path,
        summary.describe()
    );
    Ok(ReplyBody {
        dump: Some(summary),
        ..ReplyBody::default()
    })
}
