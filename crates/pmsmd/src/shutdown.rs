//! The way out: on SIGINT/SIGTERM, ramp the speed down and disable the
//! drive (the quick stop), then end recordings (flushed, marked
//! incomplete) and connections.

use crate::shared::Shared;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use tokio::task::JoinHandle;

/// How long recordings get to flush.
const RECORDING_FLUSH_TIMEOUT: Duration = Duration::from_secs(5);

/// Periods of telemetry after the drive was disabled that subscribers
/// get before their connections close (10 ms): they see it disabled.
const TELEMETRY_TAIL_PERIODS: u64 = 200;

/// Waits (at most a second) until the fan-out has broadcast `period`;
/// subscribers and recordings take what the broadcast still holds when
/// they end.
async fn telemetry_caught_up(shared: &Arc<Shared>, period: u64) {
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        while shared.fanout.published_until() <= period {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    })
    .await;
    tokio::time::sleep(Duration::from_millis(20)).await;
}

/// Waits for SIGINT or SIGTERM.
pub async fn signal() -> std::io::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    tokio::select! {
        _ = term.recv() => tracing::info!("SIGTERM: shutting down"),
        _ = int.recv() => tracing::info!("SIGINT: shutting down"),
    }
    Ok(())
}

/// Stops the motor, then everything that serves clients.
pub async fn graceful(
    shared: &Arc<Shared>,
    server: Option<JoinHandle<()>>,
) -> Result<(), crate::DaemonError> {
    {
        // Holding the command lock: no client command slips in between.
        let _one = shared.command_lock.lock().await;
        tracing::debug!("shutdown: quick stop");
        match crate::cmd::stop_motor(shared, None, true).await {
            Ok(body) => {
                let disabled_at = body.applied_period.unwrap_or(0);
                telemetry_caught_up(shared, disabled_at + TELEMETRY_TAIL_PERIODS).await;
            }
            Err(e) => tracing::error!("shutdown: stopping the motor failed: {}", e.reason),
        }
        tracing::debug!("shutdown: closing connections and recordings");
        let _ = shared.shutdown.send(true);
    }
    let _ = tokio::time::timeout(RECORDING_FLUSH_TIMEOUT, async {
        while shared.recordings.load(Ordering::Acquire) > 0 {
            let done = shared.recording_done.notified();
            if shared.recordings.load(Ordering::Acquire) == 0 {
                break;
            }
            let _ = tokio::time::timeout(Duration::from_millis(50), done).await;
        }
    })
    .await;
    tracing::debug!("shutdown: recordings flushed");
    if let Some(server) = server {
        let _ = tokio::time::timeout(Duration::from_secs(3), server).await;
    }
    Ok(())
}
