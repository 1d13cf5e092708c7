//! The control socket of `pmsmd`: what a client may ask, what the daemon
//! answers, and a small blocking [`Client`].
//!
//! The socket is a Unix domain stream socket carrying newline-delimited
//! JSON: one [`Request`] per line from the client, one [`ServerMessage`]
//! per line from the daemon. Every request gets exactly one
//! [`ServerMessage::Reply`], in order; a subscribed connection also gets
//! [`ServerMessage::Telemetry`] lines between replies. The full reference,
//! with an example of every request and reply, is `docs/control-socket.md`.
//!
//! ```
//! use pmsm_api::{parse_request, Action, Request};
//! let r = parse_request(br#"{"id": 7, "cmd": "speed", "rpm": 1000, "ramp_rpm_s": 2000}"#).unwrap();
//! assert_eq!(r.id, Some(7));
//! assert!(matches!(r.action, Action::Speed { rpm, ramp_rpm_s: Some(_) } if rpm == 1000.0));
//! assert!(parse_request(b"{\"cmd\": \"warp\"}").is_err());
//! ```
#![deny(missing_docs)]

mod client;
mod dump;
mod error;
mod reply;
mod request;
mod socket_path;
mod telemetry;

pub use client::{Client, ClientError, Subscription};
pub use dump::{DumpSummary, DumpTrigger, FlightRecorderStatus, DUMP_HEADER_PREFIX};
pub use error::{ErrorCode, RequestError};
pub use reply::{
    BusStatus, FaultInfo, FaultSnapshot, FaultStatus, FrameCounters, LatencyUs, LoopStatus,
    RecordingSummary, Reply, ReplyBody, ReplyError, ServerMessage, Status,
};
pub use request::{parse_request, Action, RecordFormat, Request, MAX_LINE_BYTES};
pub use socket_path::default_socket_path;
pub use telemetry::{Field, FieldStat, TelemetryWindow, ALL_FIELDS};

pub use pmsm_control::ControllerKind;
