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
        if let Err(e) = crate::cmd::stop_motor(shared, None).await {
            tracing::error!("shutdown: stopping the motor failed: {}", e.reason);
        }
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
    if let Some(server) = server {
        let _ = tokio::time::timeout(Duration::from_secs(3), server).await;
    }
    Ok(())
}
