//! What the daemon sends: replies, and telemetry on subscribed connections.

use crate::dump::{DumpSummary, FlightRecorderStatus};
use crate::error::{ErrorCode, RequestError};
use crate::telemetry::TelemetryWindow;
use serde::{Deserialize, Serialize};

/// One line from the daemon, tagged by `"type"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMessage {
    /// The answer to one request, in request order.
    Reply(Reply),
    /// A telemetry window of this connection's subscription.
    Telemetry(TelemetryWindow),
}

/// The answer to one request: ok, or an error code and a reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reply {
    /// The request's id, if it had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<u64>,
    /// Whether the request was carried out. For commands to the loop: the
    /// loop applied it (not merely queued).
    pub ok: bool,
    /// Why not, when `ok` is false.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<ReplyError>,
    /// What the request returns, if anything.
    #[serde(default, flatten)]
    pub body: ReplyBody,
}

/// The refusal in a reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplyError {
    /// Machine-readable code.
    pub code: ErrorCode,
    /// One sentence for people.
    pub reason: String,
}

/// The payload fields of a reply; at most one is set.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ReplyBody {
    /// Loop period at which a command took effect.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub applied_period: Option<u64>,
    /// The reply to `status`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<Box<Status>>,
    /// The reply to `record`, when the recording has ended.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingSummary>,
    /// The reply to `dump`, once the file is written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dump: Option<DumpSummary>,
}

impl Reply {
    /// A plain ok.
    pub fn ok(id: Option<u64>) -> Reply {
        Reply {
            id,
            ok: true,
            error: None,
            body: ReplyBody::default(),
        }
    }

    /// An ok with a payload.
    pub fn ok_with(id: Option<u64>, body: ReplyBody) -> Reply {
        Reply {
            body,
            ..Reply::ok(id)
        }
    }

    /// A refusal.
    pub fn error(id: Option<u64>, e: &RequestError) -> Reply {
        Reply {
            id,
            ok: false,
            error: Some(ReplyError {
                code: e.code,
                reason: e.reason.clone(),
            }),
            body: ReplyBody::default(),
        }
    }

    /// `Ok(self)` if ok, else the refusal as an error.
    pub fn into_result(self) -> Result<Reply, RequestError> {
        match (&self.error, self.ok) {
            (_, true) => Ok(self),
            (Some(e), false) => Err(RequestError::new(e.code, e.reason.clone())),
            (None, false) => Err(RequestError::new(
                ErrorCode::InvalidRequest,
                "the daemon refused without a reason",
            )),
        }
    }
}

/// How a recording ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingSummary {
    /// The file written.
    pub path: String,
    /// Samples written.
    pub samples: u64,
    /// Samples that should be in the file and are not (the recorder fell
    /// behind, or the loop could not publish them). A recording with lost
    /// samples says so here and in its file.
    pub lost: u64,
    /// Recorded span, s.
    pub seconds: f64,
    /// False if the recording was cut short (daemon shutting down).
    pub complete: bool,
}

/// The daemon's status: `pmsmctl status --json` prints it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Drive state: `disabled`, `ready`, `running`, `quick-stop` or
    /// `fault`.
    pub state: String,
    /// The CiA 402 statusword (0x6041) equivalent of `state`.
    pub statusword: u16,
    /// The speed controller running.
    pub controller: String,
    /// Measured speed, rpm.
    pub speed_rpm: f64,
    /// Speed reference the loop follows now (ramped), rpm.
    pub speed_ref_rpm: f64,
    /// Set-point the reference ramps towards, rpm.
    pub speed_setpoint_rpm: f64,
    /// Measured load torque, N m.
    pub load_nm: f64,
    /// The id of the last command the loop applied.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_command_id: Option<u64>,
    /// Faults.
    pub faults: FaultStatus,
    /// The real-time loop's counters.
    #[serde(rename = "loop")]
    pub loop_status: LoopStatus,
    /// The bus.
    pub bus: BusStatus,
    /// `sim` (embedded emulated drive) or `can`.
    pub mode: String,
    /// Seconds since the daemon started.
    pub uptime_s: f64,
    /// The flight recorder: its ring, its fault dumps, the newest dump.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flight_recorder: Option<FlightRecorderStatus>,
}

/// Latched faults.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FaultStatus {
    /// The fault latched now, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latched: Option<FaultInfo>,
    /// Faults latched since the daemon started.
    pub count: u64,
    /// The fault conditions present now: bit `code - 1` per code
    /// (`pmsm_rt::FaultSet`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub active_mask: Option<u32>,
    /// Every fault tripped since the last clear: bit `code - 1` per code.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latched_mask: Option<u32>,
    /// The names of the active faults (a clear is refused while any is).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub active: Option<Vec<String>>,
    /// The limits acting now (non-latching warnings): `torque-limit`,
    /// `current-limit`, `speed-limit`, `voltage-limit`, `can-error-passive`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warnings: Option<Vec<String>>,
    /// The signals at the instant the first fault latched.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub snapshot: Option<FaultSnapshot>,
}

/// The signals when the first fault since the last clear latched
/// (`pmsm_rt::FaultSnapshot`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FaultSnapshot {
    /// Loop period it latched in.
    pub period: u64,
    /// Speed estimate, rpm.
    pub speed_rpm: f64,
    /// Speed reference, rpm.
    pub speed_ref_rpm: f64,
    /// Phase current a, A (null: no Feedback that period).
    pub i_a_a: Option<f64>,
    /// Phase current b, A (null: no Feedback that period).
    pub i_b_a: Option<f64>,
    /// Torque estimate Te, N m.
    pub torque_nm: f64,
    /// Torque reference Te*, N m.
    pub torque_ref_nm: f64,
    /// Stator flux estimate |psi_s|, Wb.
    pub flux_wb: f64,
    /// DC bus, V.
    pub dc_bus_v: f64,
}

/// One fault code (`docs/faults.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultInfo {
    /// Numbered code.
    pub code: u16,
    /// Its name.
    pub name: String,
    /// The CiA 402 error code (0x603F) it maps to, if one does.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cia402_error_code: Option<u16>,
    /// Loop period at which it latched.
    pub period: u64,
}

/// Wake-up latency percentiles, us. The histogram resolves latencies up
/// to `range_us`; a percentile beyond it is reported as `range_us` (a lower
/// bound) with its `*_beyond_range` flag set.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LatencyUs {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest (exact, also beyond the range).
    pub max: f64,
    /// The range the percentiles resolve, us (20 000).
    #[serde(default)]
    pub range_us: f64,
    /// Wake-ups at or beyond `range_us`.
    #[serde(default)]
    pub beyond_range: u64,
    /// `p50` lies beyond the range: it is at least `range_us`.
    #[serde(default, skip_serializing_if = "is_false")]
    pub p50_beyond_range: bool,
    /// `p99` lies beyond the range.
    #[serde(default, skip_serializing_if = "is_false")]
    pub p99_beyond_range: bool,
    /// `p999` lies beyond the range.
    #[serde(default, skip_serializing_if = "is_false")]
    pub p999_beyond_range: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl LatencyUs {
    /// A percentile for people: `">= 20000.0"` when beyond the range.
    pub fn show(value_us: f64, beyond_range: bool) -> String {
        if beyond_range {
            format!(">= {value_us:.1}")
        } else {
            format!("{value_us:.1}")
        }
    }
}

/// The loop's counters (`pmsm_rt` `LoopStats`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LoopStatus {
    /// The newest period index the daemon knows of: the index that
    /// telemetry windows and fault records carry. It counts the periods an
    /// overrun skipped: while the loop runs it is `periods +
    /// missed_periods - 1` (the index of the period being run, from 0).
    #[serde(default)]
    pub period: u64,
    /// Periods run (Commands sent).
    pub periods: u64,
    /// Wake-ups late by a period or more.
    pub overruns: u64,
    /// Periods skipped by overruns.
    pub missed_periods: u64,
    /// Feedbacks that missed their deadline.
    pub lost_feedback: u64,
    /// Feedbacks that came after their deadline.
    pub late_feedback: u64,
    /// Frames that failed to decode (the sum of `frames.bad_crc`,
    /// `bad_length`, `malformed` and `unknown_id`).
    pub bad_frames: u64,
    /// The frames the loop rejected or set aside, class by class.
    #[serde(default)]
    pub frames: FrameCounters,
    /// Periods whose Feedback came while the gates were off (disabled,
    /// ready, fault): the controller held, nothing to step.
    #[serde(default)]
    pub held_with_gates_off: u64,
    /// Wake-up latency against the absolute deadline.
    pub wake_latency_us: LatencyUs,
    /// Paced simulation: how far behind its schedule the loop is now, ms.
    pub lag_ms: f64,
    /// Paced simulation: the most it fell behind, ms.
    pub max_lag_ms: f64,
    /// Telemetry samples the loop could not publish (ring full).
    pub telemetry_dropped: u64,
    /// The drive's silence, in periods, after which the loop latches
    /// `heartbeat-lost` (its configured heartbeat timeout): a stall of the
    /// loop this long or longer is one no drive can be blamed for.
    #[serde(default)]
    pub drive_heartbeat_timeout_periods: u64,
}

/// What the loop rejected or set aside of the frames it received, class by
/// class (`pmsm_rt::FrameCounters`, docs/control-socket.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct FrameCounters {
    /// CRC-16 mismatch.
    pub bad_crc: u64,
    /// A length other than 8 bytes.
    pub bad_length: u64,
    /// A reserved bit set, or a field value with no meaning.
    pub malformed: u64,
    /// An id of no function of the protocol.
    pub unknown_id: u64,
    /// Feedbacks answering no Command in flight (stale or forged): rejected.
    pub stale_feedback: u64,
    /// Second Feedbacks for a period already answered: a conflict (fault
    /// `conflicting-frames`).
    pub duplicate_feedback: u64,
    /// Feedbacks latching another vector than their Command: rejected.
    pub inconsistent_feedback: u64,
    /// Feedbacks whose enabled bit contradicts their Command.
    pub feedback_enable_mismatches: u64,
    /// DriveStatus frames with a repeated or stale sequence: rejected.
    pub stale_drive_status: u64,
    /// DriveStatus frames whose DC bus jumped beyond the slew bound:
    /// rejected (fault `dc-bus-implausible`).
    pub implausible_drive_status: u64,
    /// Frames of other nodes, or of functions the controller does not use.
    pub ignored: u64,
    /// Restarts of the drive seen while the loop ran (its boot-up
    /// heartbeat, or its heartbeat counter going back): the loop announced
    /// itself again.
    pub drive_restarts: u64,
}

/// The bus as the loop's endpoint sees it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BusStatus {
    /// Interface name, or `in-process` for `--sim`.
    pub interface: String,
    /// Frames sent.
    pub frames_sent: u64,
    /// Frames received.
    pub frames_received: u64,
    /// Send or receive errors, and frames lost in full queues.
    pub errors: u64,
    /// Worst-case bus load of the loop's traffic at the interface's bit
    /// rate, percent; absent where the bus has no bit rate (vcan, in
    /// process).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_percent: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_round_trip_and_read_as_documented() {
        let r = ServerMessage::Reply(Reply::error(
            Some(3),
            &RequestError::new(ErrorCode::OutOfRange, "too fast"),
        ));
        let json = serde_json::to_string(&r).unwrap();
        assert_eq!(
            json,
            r#"{"type":"reply","id":3,"ok":false,"error":{"code":"out_of_range","reason":"too fast"}}"#
        );
        let back: ServerMessage = serde_json::from_str(&json).unwrap();
        assert_eq!(back, r);
        let ok = serde_json::to_string(&ServerMessage::Reply(Reply::ok(None))).unwrap();
        assert_eq!(ok, r#"{"type":"reply","ok":true}"#);
    }

    #[test]
    fn a_fault_status_without_the_new_fields_reads_and_writes_as_before() {
        // What a client of the first version sends and expects.
        let old = r#"{"count":2}"#;
        let status: FaultStatus = serde_json::from_str(old).unwrap();
        assert_eq!(
            status,
            FaultStatus {
                count: 2,
                ..FaultStatus::default()
            }
        );
        assert_eq!(serde_json::to_string(&status).unwrap(), old);
        let full = FaultStatus {
            count: 1,
            active_mask: Some(1 << 7),
            latched_mask: Some(1 << 2 | 1 << 7),
            active: Some(vec!["dc-bus-under-voltage".into()]),
            warnings: Some(vec!["torque-limit".into()]),
            snapshot: Some(FaultSnapshot {
                period: 6001,
                speed_rpm: 498.0,
                speed_ref_rpm: 500.0,
                i_a_a: None,
                i_b_a: Some(1.5),
                dc_bus_v: 150.0,
                ..FaultSnapshot::default()
            }),
            ..FaultStatus::default()
        };
        let json = serde_json::to_string(&full).unwrap();
        assert_eq!(serde_json::from_str::<FaultStatus>(&json).unwrap(), full);
    }
}
