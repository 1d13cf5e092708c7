//! Exit codes, and the message printed for each failure.
//!
//! 0 ok; 1 refused by the daemon or failed; 2 bad command line (clap's
//! own code too); 3 cannot reach the daemon; 4 timed out.

use pmsm_api::ClientError;

/// Refused by the daemon, or failed.
pub const FAILED: u8 = 1;
/// Bad command line.
pub const USAGE: u8 = 2;
/// No daemon on the socket.
pub const UNREACHABLE: u8 = 3;
/// No answer in time, or `--wait` ran out.
pub const TIMEOUT: u8 = 4;

/// A failure that is not the daemon's refusal or a broken connection.
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    /// Waited long enough.
    #[error("{0}")]
    Timeout(String),
}

/// The exit code and the message for `error`.
pub fn classify(error: &anyhow::Error) -> (u8, String) {
    for cause in error.chain() {
        if let Some(f) = cause.downcast_ref::<Failure>() {
            let code = match f {
                Failure::Timeout(_) => TIMEOUT,
            };
            return (code, render(error));
        }
        if let Some(c) = cause.downcast_ref::<ClientError>() {
            return match c {
                ClientError::Unreachable { .. } => (UNREACHABLE, render(error)),
                ClientError::Io(io)
                    if matches!(
                        io.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    (
                        TIMEOUT,
                        format!("{} (pmsmd did not answer in time)", render(error)),
                    )
                }
                ClientError::Refused(r) => {
                    let code = serde_json::to_value(r.code)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_owned))
                        .unwrap_or_else(|| format!("{:?}", r.code));
                    let context: Vec<String> = error
                        .chain()
                        .take_while(|c| c.downcast_ref::<ClientError>().is_none())
                        .map(|c| c.to_string())
                        .collect();
                    let prefix = if context.is_empty() {
                        String::new()
                    } else {
                        format!("{}: ", context.join(": "))
                    };
                    (
                        FAILED,
                        format!("{prefix}pmsmd refused: {} [{code}]", r.reason),
                    )
                }
                _ => (FAILED, render(error)),
            };
        }
    }
    (FAILED, render(error))
}

/// The error and its causes, `: `-separated, without repeating a cause
/// that an outer message already quotes.
fn render(error: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in error.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;
    use pmsm_api::{ErrorCode, RequestError};

    #[test]
    fn each_failure_has_its_code() {
        let unreachable = anyhow::Error::new(ClientError::Unreachable {
            path: "/x.sock".into(),
            source: std::io::Error::from(std::io::ErrorKind::NotFound),
        });
        let (code, message) = classify(&unreachable);
        assert_eq!(code, UNREACHABLE);
        assert!(
            message.contains("/x.sock") && message.contains("pmsmd"),
            "{message}"
        );

        let refused = Err::<(), _>(ClientError::Refused(RequestError::new(
            ErrorCode::OutOfRange,
            "speed 9000 rpm is outside the limit",
        )))
        .context("speed")
        .unwrap_err();
        assert_eq!(
            classify(&refused),
            (
                FAILED,
                "speed: pmsmd refused: speed 9000 rpm is outside the limit [out_of_range]".into()
            )
        );

        let timed_out = anyhow::Error::new(ClientError::Io(std::io::Error::from(
            std::io::ErrorKind::WouldBlock,
        )));
        assert_eq!(classify(&timed_out).0, TIMEOUT);
        assert_eq!(
            classify(&anyhow::Error::new(Failure::Timeout("waited".into()))).0,
            TIMEOUT
        );
        assert_eq!(
            classify(&anyhow::anyhow!("other")),
            (FAILED, "other".into())
        );
    }
}
