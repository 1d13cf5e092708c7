//! systemd's notify protocol, by hand: one datagram per state change to
//! the socket named by `$NOTIFY_SOCKET` (a path, or `@name` in the
//! abstract namespace). `READY=1` once the drive answered and the control
//! socket listens; `WATCHDOG=1` only while the loop's own heartbeat (its
//! period counter) advances; `STOPPING=1` at shutdown.

use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::Duration;

/// Where notifications go (nowhere when not started by systemd).
pub struct Notifier {
    target: Option<(UnixDatagram, SocketAddr)>,
}

impl Notifier {
    /// Notifications to `$NOTIFY_SOCKET`, if set.
    pub fn from_env() -> Notifier {
        match std::env::var("NOTIFY_SOCKET") {
            Ok(p) if !p.is_empty() => Notifier::to_socket(&p).unwrap_or_else(|e| {
                tracing::warn!("NOTIFY_SOCKET={p}: {e}; not notifying systemd");
                Notifier::none()
            }),
            _ => Notifier::none(),
        }
    }

    /// Notifies nobody.
    pub fn none() -> Notifier {
        Notifier { target: None }
    }

    /// Notifications to `path` (`@name`: abstract namespace).
    pub fn to_socket(path: &str) -> std::io::Result<Notifier> {
        let addr = if let Some(name) = path.strip_prefix('@') {
            use std::os::linux::net::SocketAddrExt;
            SocketAddr::from_abstract_name(name.as_bytes())?
        } else {
            SocketAddr::from_pathname(path)?
        };
        let socket = UnixDatagram::unbound()?;
        // Never block on a receiver that does not read: a full queue
        // drops the notification (said in the log).
        socket.set_nonblocking(true)?;
        Ok(Notifier {
            target: Some((socket, addr)),
        })
    }

    /// Whether there is anyone to notify.
    pub fn is_active(&self) -> bool {
        self.target.is_some()
    }

    /// Sends one state string (`READY=1`, ...).
    pub fn send(&self, state: &str) -> std::io::Result<()> {
        match &self.target {
            Some((socket, addr)) => socket.send_to_addr(state.as_bytes(), addr).map(|_| ()),
            None => Ok(()),
        }
    }

    /// Sends, logging a failure instead of returning it.
    pub fn notify(&self, state: &str) {
        if let Err(e) = self.send(state) {
            tracing::warn!("sd_notify {state}: {e}");
        }
    }
}

/// The watchdog interval systemd asks for (`$WATCHDOG_USEC`, if
/// `$WATCHDOG_PID` is unset or ours).
pub fn watchdog_interval() -> Option<Duration> {
    if let Ok(pid) = std::env::var("WATCHDOG_PID") {
        if pid.trim().parse::<u32>().ok() != Some(std::process::id()) {
            return None;
        }
    }
    let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.trim().parse().ok()?;
    (usec > 0).then(|| Duration::from_micros(usec))
}

/// Feeds the watchdog every half interval while `heartbeat()` advances.
pub async fn watchdog(
    notifier: std::sync::Arc<Notifier>,
    interval: Duration,
    heartbeat: impl Fn() -> u64,
    mut shutdown: tokio::sync::watch::Receiver<bool>,
) {
    let mut last = heartbeat();
    let mut stalled_said = false;
    let mut tick = tokio::time::interval(interval / 2);
    // After a stall, one look at the heartbeat, not a burst of them.
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = shutdown.wait_for(|s| *s) => return,
        }
        let now = heartbeat();
        if now > last {
            notifier.notify("WATCHDOG=1");
            stalled_said = false;
        } else if !stalled_said {
            tracing::error!(
                "the real-time loop's heartbeat stopped at period {now}: not feeding the watchdog"
            );
            stalled_said = true;
        }
        last = now;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn datagrams_reach_a_path_and_an_abstract_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let rx = UnixDatagram::bind(&path).unwrap();
        let n = Notifier::to_socket(path.to_str().unwrap()).unwrap();
        n.send("READY=1").unwrap();
        let mut buf = [0u8; 64];
        let len = rx.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"READY=1");

        use std::os::linux::net::SocketAddrExt;
        let name = format!("pmsmd-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let rx = UnixDatagram::bind_addr(&addr).unwrap();
        let n = Notifier::to_socket(&format!("@{name}")).unwrap();
        n.send("STOPPING=1").unwrap();
        let len = rx.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"STOPPING=1");
        assert!(Notifier::none().send("READY=1").is_ok());
        // A receiver that never reads does not block the sender.
        let sent = (0..10_000).filter(|_| n.send("WATCHDOG=1").is_ok()).count();
        assert!(
            sent < 10_000,
            "the queue is bounded, and a full one refuses"
        );
    }

    #[tokio::test]
    async fn the_watchdog_is_fed_only_while_the_heartbeat_advances() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let rx = UnixDatagram::bind(&path).unwrap();
        rx.set_nonblocking(true).unwrap();
        let n = std::sync::Arc::new(Notifier::to_socket(path.to_str().unwrap()).unwrap());
        let beat = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let (tx, shutdown) = tokio::sync::watch::channel(false);
        let b = beat.clone();
        let task = tokio::spawn(watchdog(
            n,
            Duration::from_millis(20),
            move || b.load(std::sync::atomic::Ordering::Relaxed),
            shutdown,
        ));
        let count = |rx: &UnixDatagram| {
            let mut buf = [0u8; 64];
            let mut n = 0;
            while let Ok(len) = rx.recv(&mut buf) {
                assert_eq!(&buf[..len], b"WATCHDOG=1");
                n += 1;
            }
            n
        };
        // Stalled heartbeat: no feed.
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert_eq!(count(&rx), 0);
        for _ in 0..10 {
            beat.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            tokio::time::sleep(Duration::from_millis(12)).await;
        }
        assert!(count(&rx) > 0);
        tx.send(true).unwrap();
        task.await.unwrap();
    }
}
