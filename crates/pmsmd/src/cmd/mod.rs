//! One file per request; [`dispatch`] routes a parsed request to its file.

mod clear_faults;
mod controller;
mod disable;
mod dump;
mod enable;
mod load;
mod quick_stop;
pub use quick_stop::stop_motor;
mod record;
mod speed;
pub mod status;
mod subscribe;

use crate::connection::ConnectionState;
use crate::shared::Shared;
use pmsm_api::{Action, Reply, ReplyBody, Request, RequestError};
use std::sync::Arc;

/// What a request's file returns: the reply's payload, or a refusal.
pub type CmdResult = Result<ReplyBody, RequestError>;

/// The reply to `request` (commands to the loop reply once applied).
pub async fn dispatch(shared: &Arc<Shared>, conn: &mut ConnectionState, request: Request) -> Reply {
    let id = request.id;
    if id.is_some_and(|i| i >= 1 << 63) {
        return Reply::error(
            id,
            &RequestError::new(
                pmsm_api::ErrorCode::InvalidRequest,
                "\"id\" must be below 2^63 (larger ids are the daemon's own)",
            ),
        );
    }
    let result = match request.action {
        Action::Enable => enable::run(shared, id).await,
        Action::Disable => disable::run(shared, id).await,
        Action::QuickStop => quick_stop::run(shared, id).await,
        Action::ClearFaults => clear_faults::run(shared, id).await,
        Action::Speed { rpm, ramp_rpm_s } => speed::run(shared, id, rpm, ramp_rpm_s).await,
        Action::Load { nm, rise_s } => load::run(shared, id, nm, rise_s).await,
        Action::Controller { name } => controller::run(shared, id, name).await,
        Action::Status => status::run(shared),
        Action::Subscribe { rate_hz, fields } => {
            subscribe::subscribe(shared, conn, rate_hz, fields)
        }
        Action::Unsubscribe => subscribe::unsubscribe(conn),
        Action::Record {
            path,
            seconds,
            format,
            fields,
        } => record::run(shared, path, seconds, format, fields).await,
        Action::Dump { path, seconds } => dump::run(shared, path, seconds).await,
    };
    match result {
        Ok(body) => Reply::ok_with(id, body),
        Err(e) => Reply::error(id, &e),
    }
}

/// A payload that says at which period a command took effect.
fn applied(period: u64) -> ReplyBody {
    ReplyBody {
        applied_period: Some(period),
        ..ReplyBody::default()
    }
}
