//! What a client may ask: one JSON object per line.

use crate::error::{ErrorCode, RequestError};
use crate::telemetry::Field;
use pmsm_control::ControllerKind;
use serde::{Deserialize, Serialize};

/// Longest request line the daemon reads, in bytes (the newline
/// excluded). A longer line is refused with [`ErrorCode::LineTooLong`] and
/// skipped to its end; the connection stays usable.
pub const MAX_LINE_BYTES: usize = 16 * 1024;

/// One request: an optional id, echoed by its reply, and the action.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Request {
    /// Chosen by the client; the reply carries it back, and the status
    /// reports the id of the last command the loop applied.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub id: Option<u64>,
    /// What to do.
    #[serde(flatten)]
    pub action: Action,
}

/// The requests, tagged by `"cmd"`. Unknown fields are refused, so a typo
/// in a field name is an error rather than a silently ignored option.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Action {
    /// Enable the drive (CiA 402 "enable operation"): refused while a fault
    /// is latched.
    Enable,
    /// Disable the drive: gates off.
    Disable,
    /// Ramp the speed to zero at the configured quick-stop deceleration,
    /// then disable.
    QuickStop,
    /// Leave the Fault state for Disabled (never straight to Running);
    /// refused while the cause is still active.
    ClearFaults,
    /// New speed set-point.
    Speed {
        /// Set-point, mechanical rpm; refused outside the configured limit.
        rpm: f64,
        /// Ramp rate towards it, rpm/s; absent: the configured acceleration
        /// limit.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ramp_rpm_s: Option<f64>,
    },
    /// Command the load stand (sent to it as its CAN frame).
    Load {
        /// Load torque, N m, opposing positive speed.
        nm: f64,
        /// Rise time of the ramp to it, s; absent or 0: a step.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        rise_s: Option<f64>,
    },
    /// Switch the speed controller at run time, bumplessly.
    Controller {
        /// `pi`, `p-eso`, `ftc-ftdo` or `ftc-ftdo-plus`.
        name: ControllerKind,
    },
    /// The daemon's status (one [`crate::Status`] in the reply).
    Status,
    /// Stream telemetry on this connection, decimated to `rate_hz`.
    Subscribe {
        /// Windows per second (each window's last, min and max).
        rate_hz: f64,
        /// Fields to send; absent: all of them.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        fields: Option<Vec<Field>>,
    },
    /// Stop this connection's telemetry stream.
    Unsubscribe,
    /// Record every sample (full loop rate) to a file for a duration. The
    /// reply comes when the recording ends.
    Record {
        /// File to write, on the daemon's machine.
        path: String,
        /// How long, s.
        seconds: f64,
        /// `csv` or `jsonl`; absent: from the file's extension (`.csv`,
        /// else JSON lines).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        format: Option<RecordFormat>,
        /// Fields to record; absent: all of them.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        fields: Option<Vec<Field>>,
    },
    /// Write the flight recorder's newest samples (full loop rate) to a
    /// file. The reply comes once it is written.
    Dump {
        /// File to write, on the daemon's machine (CSV with a header line).
        path: String,
        /// How far back, s of loop time; absent: the configured fault
        /// window (`before_s + after_s`). Refused beyond the ring.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        seconds: Option<f64>,
    },
}

/// File format of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RecordFormat {
    /// Comma-separated, one header line.
    Csv,
    /// One JSON object per line.
    Jsonl,
}

impl RecordFormat {
    /// The format a file name asks for: `.csv` is CSV, anything else JSON
    /// lines.
    pub fn for_path(path: &str) -> RecordFormat {
        if path.to_ascii_lowercase().ends_with(".csv") {
            RecordFormat::Csv
        } else {
            RecordFormat::Jsonl
        }
    }
}

/// Parses one request line (without its newline). Every refusal is a
/// [`RequestError`] with a code and a reason naming what was wrong; no
/// input panics.
pub fn parse_request(line: &[u8]) -> Result<Request, RequestError> {
    if line.len() > MAX_LINE_BYTES {
        return Err(RequestError::new(
            ErrorCode::LineTooLong,
            format!(
                "request line of {} bytes is longer than {MAX_LINE_BYTES}",
                line.len()
            ),
        ));
    }
    let text = std::str::from_utf8(line).map_err(|e| {
        RequestError::new(ErrorCode::Malformed, format!("request is not UTF-8: {e}"))
    })?;
    // serde_json bounds nesting (128 levels): deep input is an error, not a
    // stack overflow.
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| {
        RequestError::new(ErrorCode::Malformed, format!("request is not JSON: {e}"))
    })?;
    let serde_json::Value::Object(mut object) = value else {
        return Err(RequestError::new(
            ErrorCode::InvalidRequest,
            "a request is a JSON object with a \"cmd\" field",
        ));
    };
    let id = match object.remove("id") {
        None | Some(serde_json::Value::Null) => None,
        Some(v) => Some(v.as_u64().ok_or_else(|| {
            RequestError::new(
                ErrorCode::InvalidRequest,
                format!("\"id\" must be an integer 0 ..= 2^64-1, got {v}"),
            )
        })?),
    };
    let action: Action =
        serde_json::from_value(serde_json::Value::Object(object)).map_err(|e| {
            RequestError::new(ErrorCode::InvalidRequest, format!("invalid request: {e}"))
        })?;
    action.check_numbers()?;
    Ok(Request { id, action })
}

impl Action {
    /// Numbers that no configuration allows: NaN, infinite, negative times
    /// and rates. Limits that depend on the configuration are the daemon's.
    fn check_numbers(&self) -> Result<(), RequestError> {
        // One shape for every number: finite, and within what `ok` allows.
        let check = |name: &str, v: f64, ok: fn(f64) -> bool, must: &str| {
            if !v.is_finite() {
                Err(format!("{name} must be a finite number, got {v}"))
            } else if !ok(v) {
                Err(format!("{name} must be {must}, got {v}"))
            } else {
                Ok(())
            }
            .map_err(|reason| RequestError::new(ErrorCode::OutOfRange, reason))
        };
        let finite = |name: &str, v: f64| check(name, v, |_| true, "");
        let positive = |name: &str, v: f64| check(name, v, |v| v > 0.0, "positive");
        let non_negative = |name: &str, v: f64| check(name, v, |v| v >= 0.0, "0 or more");
        match self {
            Action::Speed { rpm, ramp_rpm_s } => {
                finite("rpm", *rpm)?;
                if let Some(r) = ramp_rpm_s {
                    positive("ramp_rpm_s", *r)?;
                }
            }
            Action::Load { nm, rise_s } => {
                finite("nm", *nm)?;
                if let Some(r) = rise_s {
                    non_negative("rise_s", *r)?;
                }
            }
            Action::Subscribe { rate_hz, .. } => positive("rate_hz", *rate_hz)?,
            Action::Record { seconds, path, .. } => {
                positive("seconds", *seconds)?;
                if path.is_empty() {
                    return Err(RequestError::new(
                        ErrorCode::InvalidRequest,
                        "path is empty",
                    ));
                }
            }
            Action::Dump { seconds, path } => {
                if let Some(s) = seconds {
                    positive("seconds", *s)?;
                }
                if path.is_empty() {
                    return Err(RequestError::new(
                        ErrorCode::InvalidRequest,
                        "path is empty",
                    ));
                }
            }
            _ => {}
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn code(line: &[u8]) -> ErrorCode {
        parse_request(line).unwrap_err().code
    }

    #[test]
    fn each_number_check_names_its_field_and_rule() {
        let reason = |line: &[u8]| parse_request(line).unwrap_err().reason;
        assert_eq!(
            reason(br#"{"cmd":"load","nm":1,"rise_s":-0.5}"#),
            "rise_s must be 0 or more, got -0.5"
        );
        assert_eq!(
            reason(br#"{"cmd":"speed","rpm":100,"ramp_rpm_s":0}"#),
            "ramp_rpm_s must be positive, got 0"
        );
        assert_eq!(
            reason(br#"{"cmd":"record","path":"x.csv","seconds":-1}"#),
            "seconds must be positive, got -1"
        );
        assert!(parse_request(br#"{"cmd":"load","nm":1,"rise_s":0}"#).is_ok());
    }

    #[test]
    fn every_request_parses_and_round_trips() {
        let lines = [
            r#"{"cmd":"enable"}"#,
            r#"{"id":1,"cmd":"disable"}"#,
            r#"{"cmd":"quick-stop"}"#,
            r#"{"cmd":"clear-faults"}"#,
            r#"{"id":2,"cmd":"speed","rpm":1000.0}"#,
            r#"{"cmd":"speed","rpm":-500.0,"ramp_rpm_s":2000.0}"#,
            r#"{"cmd":"load","nm":2.0,"rise_s":0.01}"#,
            r#"{"cmd":"controller","name":"ftc-ftdo-plus"}"#,
            r#"{"cmd":"status"}"#,
            r#"{"cmd":"subscribe","rate_hz":100.0,"fields":["speed_rpm","te_nm"]}"#,
            r#"{"cmd":"unsubscribe"}"#,
            r#"{"cmd":"record","path":"/tmp/r.csv","seconds":2.0,"format":"csv"}"#,
            r#"{"cmd":"dump","path":"/tmp/d.csv"}"#,
            r#"{"id":3,"cmd":"dump","path":"/tmp/d.csv","seconds":0.5}"#,
        ];
        for line in lines {
            let r = parse_request(line.as_bytes()).unwrap_or_else(|e| panic!("{line}: {e}"));
            let back = serde_json::to_string(&r).unwrap();
            assert_eq!(parse_request(back.as_bytes()).unwrap(), r, "{line}");
        }
    }

    #[test]
    fn bad_lines_get_their_own_codes() {
        assert_eq!(code(b"not json"), ErrorCode::Malformed);
        assert_eq!(code(b"{\"cmd\":\"status\"\xff}"), ErrorCode::Malformed);
        assert_eq!(code(b"[1,2]"), ErrorCode::InvalidRequest);
        assert_eq!(code(br#"{"cmd":"warp"}"#), ErrorCode::InvalidRequest);
        assert_eq!(code(br#"{"rpm":5}"#), ErrorCode::InvalidRequest);
        assert_eq!(code(br#"{"cmd":"speed"}"#), ErrorCode::InvalidRequest);
        assert_eq!(
            code(br#"{"cmd":"speed","rpm":"fast"}"#),
            ErrorCode::InvalidRequest
        );
        assert_eq!(
            code(br#"{"cmd":"speed","rpm":1,"ramp":5}"#),
            ErrorCode::InvalidRequest
        );
        assert_eq!(
            code(br#"{"cmd":"speed","rpm":1e999}"#),
            ErrorCode::Malformed
        );
        assert_eq!(code(br#"{"cmd":"speed","rpm":NaN}"#), ErrorCode::Malformed);
        assert_eq!(
            code(br#"{"cmd":"speed","rpm":1,"ramp_rpm_s":0}"#),
            ErrorCode::OutOfRange
        );
        assert_eq!(
            code(br#"{"cmd":"load","nm":1,"rise_s":-1}"#),
            ErrorCode::OutOfRange
        );
        assert_eq!(
            code(br#"{"cmd":"subscribe","rate_hz":0}"#),
            ErrorCode::OutOfRange
        );
        assert_eq!(
            code(br#"{"cmd":"controller","name":"pid"}"#),
            ErrorCode::InvalidRequest
        );
        assert_eq!(
            code(br#"{"id":-1,"cmd":"status"}"#),
            ErrorCode::InvalidRequest
        );
        assert_eq!(
            code(br#"{"id":1.5,"cmd":"status"}"#),
            ErrorCode::InvalidRequest
        );
        let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
        assert_eq!(code(deep.as_bytes()), ErrorCode::LineTooLong);
        let deep = format!("{}{}", "[".repeat(5_000), "]".repeat(5_000));
        assert_eq!(code(deep.as_bytes()), ErrorCode::Malformed);
        assert_eq!(
            code(br#"{"cmd":"dump","path":"/tmp/d.csv","seconds":0}"#),
            ErrorCode::OutOfRange
        );
        assert_eq!(
            code(br#"{"cmd":"dump","path":""}"#),
            ErrorCode::InvalidRequest
        );
        assert_eq!(code(br#"{"cmd":"dump"}"#), ErrorCode::InvalidRequest);
        let long = vec![b' '; MAX_LINE_BYTES + 1];
        assert_eq!(code(&long), ErrorCode::LineTooLong);
    }

    #[test]
    fn record_format_follows_the_extension() {
        assert_eq!(RecordFormat::for_path("a.CSV"), RecordFormat::Csv);
        assert_eq!(RecordFormat::for_path("a.jsonl"), RecordFormat::Jsonl);
    }
}
