//! One client connection: requests in, one reply per request in order,
//! telemetry between replies when subscribed. Output goes through a
//! bounded queue to a writer task: a client that does not read stalls only
//! its own connection (its telemetry is dropped and counted), and is
//! closed once its queue has stayed full for the stall timeout.

use crate::cmd::dispatch;
use crate::line::{Line, LineReader};
use crate::shared::Shared;
use pmsm_api::{parse_request, ErrorCode, Reply, RequestError, ServerMessage, MAX_LINE_BYTES};
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncWriteExt, BufReader};
use tokio::net::unix::OwnedWriteHalf;
use tokio::net::UnixStream;
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;

/// Most bytes the writer gathers into one write.
const WRITE_CHUNK: usize = 64 * 1024;

/// What a request handler may change about its connection.
pub struct ConnectionState {
    /// The connection's output queue.
    pub out: mpsc::Sender<String>,
    /// The telemetry task, if subscribed.
    pub subscription: Option<JoinHandle<()>>,
    gate: Option<oneshot::Sender<()>>,
}

impl ConnectionState {
    /// A signal that fires once the current request's reply is queued.
    pub fn reply_gate(&mut self) -> oneshot::Receiver<()> {
        let (tx, rx) = oneshot::channel();
        self.gate = Some(tx);
        rx
    }

    /// Ends the telemetry task, if any.
    pub fn stop_subscription(&mut self) {
        if let Some(t) = self.subscription.take() {
            t.abort();
        }
    }
}

impl Drop for ConnectionState {
    fn drop(&mut self) {
        self.stop_subscription();
    }
}

/// The id of a request that did not parse, if it has a readable one.
fn id_of(bytes: &[u8]) -> Option<u64> {
    serde_json::from_slice::<serde_json::Value>(bytes)
        .ok()?
        .get("id")?
        .as_u64()
}

fn line_of(reply: Reply) -> String {
    let mut line = serde_json::to_string(&ServerMessage::Reply(reply))
        .unwrap_or_else(|_| r#"{"type":"reply","ok":false}"#.to_string());
    line.push('\n');
    line
}

/// Serves one connection until the client leaves, stalls, or the daemon
/// shuts down.
pub async fn serve(stream: UnixStream, shared: Arc<Shared>) {
    let (rd, wr) = stream.into_split();
    let t = shared.config.telemetry;
    let stall = Duration::from_secs_f64(t.stalled_client_timeout_s);
    let (tx, rx) = mpsc::channel(t.connection_queue);
    let mut writer = tokio::spawn(write_loop(wr, rx, stall));
    let mut conn = ConnectionState {
        out: tx,
        subscription: None,
        gate: None,
    };
    let mut lines = LineReader::new(BufReader::new(rd), MAX_LINE_BYTES);
    let mut shutdown = shared.shutdown.subscribe();
    let mut writer_done = false;
    loop {
        let line = tokio::select! {
            l = lines.next_line() => l,
            _ = shutdown.wait_for(|s| *s) => break,
            _ = &mut writer => { writer_done = true; break }
        };
        let reply = match line {
            Ok(Some(Line::Complete(bytes))) => match parse_request(&bytes) {
                Ok(request) => dispatch(&shared, &mut conn, request).await,
                Err(e) => Reply::error(id_of(&bytes), &e),
            },
            Ok(Some(Line::TooLong(n))) => Reply::error(
                None,
                &RequestError::new(
                    ErrorCode::LineTooLong,
                    format!("request line of {n} bytes is longer than {MAX_LINE_BYTES}; skipped"),
                ),
            ),
            Ok(None) | Err(_) => break,
        };
        match tokio::time::timeout(stall, conn.out.send(line_of(reply))).await {
            Ok(Ok(())) => {}
            _ => break,
        }
        if let Some(g) = conn.gate.take() {
            let _ = g.send(());
        }
    }
    // At shutdown the subscription sends what the fan-out still holds.
    if let Some(t) = conn.subscription.take() {
        if shared.is_shutting_down() {
            let _ = tokio::time::timeout(Duration::from_millis(500), t).await;
        } else {
            t.abort();
        }
    }
    drop(conn);
    if !writer_done {
        // Let queued replies reach a client that reads; not forever.
        let _ = tokio::time::timeout(Duration::from_secs(1), writer).await;
    }
}

async fn write_loop(mut wr: OwnedWriteHalf, mut rx: mpsc::Receiver<String>, stall: Duration) {
    let mut buf = Vec::with_capacity(WRITE_CHUNK);
    while let Some(line) = rx.recv().await {
        buf.clear();
        buf.extend_from_slice(line.as_bytes());
        while buf.len() < WRITE_CHUNK {
            match rx.try_recv() {
                Ok(l) => buf.extend_from_slice(l.as_bytes()),
                Err(_) => break,
            }
        }
        match tokio::time::timeout(stall, wr.write_all(&buf)).await {
            Ok(Ok(())) => {}
            _ => return,
        }
    }
    let _ = wr.shutdown().await;
}
