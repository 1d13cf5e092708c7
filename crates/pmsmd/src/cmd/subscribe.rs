//! `subscribe` / `unsubscribe`: this connection's telemetry stream,
//! decimated to its rate. Windows that do not fit the connection's queue
//! are dropped and counted in the next window's `lost`; with a hold
//! (`pace = "max"`) a window waits for room first, so the loop runs no
//! faster than the client reads.

use super::CmdResult;
use crate::connection::ConnectionState;
use crate::shared::Shared;
use crate::window::Decimator;
use pmsm_api::{ErrorCode, Field, RequestError, ServerMessage, ALL_FIELDS};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::broadcast::error::{RecvError, TryRecvError};
use tokio::sync::mpsc::error::TrySendError;

pub fn subscribe(
    shared: &Arc<Shared>,
    conn: &mut ConnectionState,
    rate_hz: f64,
    fields: Option<Vec<Field>>,
) -> CmdResult {
    let max = shared.config.telemetry.max_rate_hz;
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= max) {
        return Err(RequestError::new(
            ErrorCode::OutOfRange,
            format!("rate_hz {rate_hz} is outside 0 < rate <= {max} Hz (telemetry.max_rate_hz)"),
        ));
    }
    let fields = fields.unwrap_or_else(|| ALL_FIELDS.to_vec());
    if fields.is_empty() {
        return Err(RequestError::new(
            ErrorCode::InvalidRequest,
            "fields is empty (leave it out for all fields)",
        ));
    }
    conn.stop_subscription();
    let mut decimator = Decimator::new(rate_hz, &fields, pmsm_core::SAMPLE_PERIOD_S);
    let mut rx = shared.fanout.subscribe();
    let mut shutdown = shared.shutdown.subscribe();
    let out = conn.out.clone();
    let mut hold = shared.config.telemetry_hold();
    // The reply is queued before the first window: this task only starts
    // sending after the dispatcher has queued it.
    let gate = conn.reply_gate();
    conn.subscription = Some(tokio::spawn(async move {
        if gate.await.is_err() {
            return;
        }
        let mut windows = Vec::new();
        loop {
            let received = tokio::select! {
                r = rx.recv() => Some(r),
                _ = shutdown.wait_for(|s| *s) => None,
            };
            let Some(received) = received else {
                // The daemon stops: send what the fan-out still holds (the
                // drive disabled), then end.
                final_windows(&mut rx, &out, &mut decimator).await;
                return;
            };
            match received {
                // A client that does not read costs no decimation.
                Ok(batch) if hold.is_none() && out.capacity() == 0 => decimator.skip_batch(&batch),
                Ok(batch) => decimator.push_batch(&batch, &mut windows),
                // Whole batches overwritten: the next batch's sequence
                // number says how many samples.
                Err(RecvError::Lagged(_)) => continue,
                Err(RecvError::Closed) => return,
            }
            if !send(&out, &mut decimator, &mut windows, &mut hold).await {
                return;
            }
        }
    }));
    Ok(Default::default())
}

pub fn unsubscribe(conn: &mut ConnectionState) -> CmdResult {
    conn.stop_subscription();
    Ok(Default::default())
}

/// Queues `windows`; one that does not fit is lost (counted), after a wait
/// of up to `hold` for room. A wait that runs out ends the holding for this
/// subscription: a client that stopped reading must not slow the loop
/// again. False when the connection is gone.
async fn send(
    out: &tokio::sync::mpsc::Sender<String>,
    decimator: &mut Decimator,
    windows: &mut Vec<pmsm_api::TelemetryWindow>,
    hold: &mut Option<Duration>,
) -> bool {
    for w in windows.drain(..) {
        let samples = w.samples;
        let Ok(mut line) = serde_json::to_string(&ServerMessage::Telemetry(w)) else {
            continue;
        };
        line.push('\n');
        match out.try_send(line) {
            Ok(()) => {}
            Err(TrySendError::Full(line)) => match *hold {
                Some(limit) => match tokio::time::timeout(limit, out.send(line)).await {
                    Ok(Ok(())) => {}
                    Ok(Err(_)) => return false,
                    Err(_) => {
                        *hold = None;
                        decimator.note_lost(samples);
                    }
                },
                None => decimator.note_lost(samples),
            },
            Err(TrySendError::Closed(_)) => return false,
        }
    }
    true
}

/// The rest of the stream at shutdown: every batch still held, the window
/// under way, each line waiting for room (briefly).
async fn final_windows(
    rx: &mut tokio::sync::broadcast::Receiver<Arc<crate::telemetry::Batch>>,
    out: &tokio::sync::mpsc::Sender<String>,
    decimator: &mut Decimator,
) {
    let mut windows = Vec::new();
    loop {
        match rx.try_recv() {
            Ok(batch) => decimator.push_batch(&batch, &mut windows),
            Err(TryRecvError::Lagged(_)) => continue,
            Err(_) => break,
        }
    }
    decimator.flush(&mut windows);
    for w in windows {
        if let Ok(mut line) = serde_json::to_string(&ServerMessage::Telemetry(w)) {
            line.push('\n');
            let _ = tokio::time::timeout(Duration::from_millis(200), out.send(line)).await;
        }
    }
}
