//! `record`: every sample to a file for a duration; the reply comes when
//! the recording ends, with how many samples it wrote and lost.

use super::CmdResult;
use crate::shared::Shared;
use pmsm_api::{Field, RecordFormat, ReplyBody};
use std::sync::Arc;

pub async fn run(
    shared: &Arc<Shared>,
    path: String,
    seconds: f64,
    format: Option<RecordFormat>,
    fields: Option<Vec<Field>>,
) -> CmdResult {
    let summary = crate::recorder::record(shared, path, seconds, format, fields).await?;
    Ok(ReplyBody {
        recording: Some(summary),
        ..ReplyBody::default()
    })
}
