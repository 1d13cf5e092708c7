//! Putting it together: [`Daemon::start`] opens the drive, starts the loop
//! and the telemetry thread, binds the socket and serves it on a tokio
//! runtime of its own; [`DaemonHandle::shutdown`] ends it all in order.

use crate::config::Config;
use crate::drive::Drive;
use crate::error::DaemonError;
use crate::notify::{self, Notifier};
use crate::rt_thread::LoopLink;
use crate::shared::{BusInfo, Shared};
use crate::telemetry::Fanout;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tokio::runtime::Runtime;
use tokio::task::JoinHandle;

/// The daemon, as a library.
pub struct Daemon;

/// A running daemon (its own threads); [`DaemonHandle::shutdown`] stops it.
pub struct DaemonHandle {
    runtime: Option<Runtime>,
    shared: Arc<Shared>,
    server: Option<JoinHandle<()>>,
    sim: Option<crate::drive::sim::SimDrive>,
    socket_path: PathBuf,
    notifier: Arc<Notifier>,
}

impl Daemon {
    /// Starts the daemon; returns once the drive answered and the socket
    /// listens. Notifies systemd (`$NOTIFY_SOCKET`) READY=1 then.
    pub fn start(config: Config) -> Result<DaemonHandle, DaemonError> {
        Daemon::start_with(config, Notifier::from_env())
    }

    /// [`Daemon::start`] notifying `notifier`.
    pub fn start_with(config: Config, notifier: Notifier) -> Result<DaemonHandle, DaemonError> {
        config.validate()?;
        let socket_path = config.socket_path();
        // Refuse a live daemon before touching the drive.
        let listener = crate::server::bind(&socket_path)?;
        let remove_socket = || {
            let _ = std::fs::remove_file(&socket_path);
        };
        let started = start_parts(&config).inspect_err(|_| remove_socket())?;
        let (link, fanout, bus, sim) = started;
        let cpu = config.realtime.cpu;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("pmsmd-tokio")
            .on_thread_start(move || crate::affinity::exclude_cpu(cpu))
            .enable_all()
            .build()
            .map_err(|source| DaemonError::Runtime {
                what: "tokio runtime",
                source,
            })
            .inspect_err(|_| remove_socket())?;
        let shared = Arc::new(Shared::new(config, link, fanout, bus));
        crate::flight::watch::start(&shared)
            .map_err(|source| DaemonError::Runtime {
                what: "flight recorder thread",
                source,
            })
            .inspect_err(|_| remove_socket())?;
        let server = {
            let _guard = runtime.enter();
            runtime.spawn(crate::server::run(listener, Arc::clone(&shared)))
        };
        let notifier = Arc::new(notifier);
        notifier.notify("READY=1");
        if let Some(interval) = notify::watchdog_interval() {
            let s = Arc::clone(&shared);
            runtime.spawn(notify::watchdog(
                Arc::clone(&notifier),
                interval,
                move || s.link.periods(),
                shared.shutdown.subscribe(),
            ));
        }
        tracing::info!(
            "pmsmd ready on {} ({}, controller {})",
            socket_path.display(),
            shared.bus.interface,
            shared.config.controller.name
        );
        Ok(DaemonHandle {
            runtime: Some(runtime),
            shared,
            server: Some(server),
            sim,
            socket_path,
            notifier,
        })
    }
}

type Parts = (
    LoopLink,
    Fanout,
    BusInfo,
    Option<crate::drive::sim::SimDrive>,
);

fn start_parts(config: &Config) -> Result<Parts, DaemonError> {
    let drive = Drive::open(config)?;
    let Drive {
        bus,
        counters,
        interface,
        load_percent,
        sim,
    } = drive;
    let link = LoopLink::start(config, bus)?;
    let cpu = config.realtime.cpu;
    let fanout = Fanout::start(
        link.telemetry(),
        config.telemetry.broadcast_batches,
        config.telemetry_hold(),
        cpu,
    )
    .map_err(|source| DaemonError::Runtime {
        what: "telemetry thread",
        source,
    })?;
    Ok((
        link,
        fanout,
        BusInfo {
            interface,
            load_percent,
            counters,
        },
        sim,
    ))
}

impl DaemonHandle {
    /// The control socket's path.
    pub fn socket_path(&self) -> &Path {
        &self.socket_path
    }

    /// Fault injection on the embedded drive (`--sim`), for tests and
    /// demonstrations: while muted, the drive's heartbeat frames are
    /// dropped on the in-process bus, so the loop trips `heartbeat-lost`
    /// once its heartbeat timeout (1 s of loop time) has passed. Returns
    /// false (and does nothing) without an embedded drive.
    pub fn mute_sim_heartbeat(&self, muted: bool) -> bool {
        match &self.sim {
            Some(sim) => {
                sim.mute_heartbeat(muted);
                true
            }
            None => false,
        }
    }

    /// Blocks until SIGINT or SIGTERM, then shuts down (the binary's
    /// main loop).
    pub fn run_until_signal(self) -> Result<(), DaemonError> {
        let waited = match &self.runtime {
            Some(rt) => rt.block_on(crate::shutdown::signal()),
            None => Ok(()),
        };
        if let Err(e) = waited {
            tracing::error!("cannot wait for signals: {e}; shutting down");
        }
        self.shutdown()
    }

    /// Ramps the speed down, disables the drive, ends recordings (flushed)
    /// and connections, stops the loop and the drive, removes the socket.
    pub fn shutdown(mut self) -> Result<(), DaemonError> {
        self.notifier.notify("STOPPING=1");
        let result = match self.runtime.take() {
            Some(rt) => {
                let r = rt.block_on(crate::shutdown::graceful(&self.shared, self.server.take()));
                rt.shutdown_timeout(std::time::Duration::from_secs(1));
                r
            }
            None => Ok(()),
        };
        let stats = self.shared.link.stop_and_join();
        crate::flight::watch::stop(&self.shared.flight);
        self.shared.fanout.stop();
        if let Some(mut sim) = self.sim.take() {
            sim.stop();
        }
        let _ = std::fs::remove_file(&self.socket_path);
        match stats {
            Some(Ok(s)) => tracing::info!(
                "loop ended after {} periods ({} lost feedbacks, at most {} in a row, {} overruns)",
                s.periods,
                s.lost_feedback,
                s.max_consecutive_lost,
                s.overruns
            ),
            Some(Err(e)) => tracing::error!("{e}"),
            None => {}
        }
        result
    }
}

impl Drop for DaemonHandle {
    /// Dropped without `shutdown`: still stop the threads and remove the
    /// socket (no ramp).
    fn drop(&mut self) {
        if let Some(rt) = self.runtime.take() {
            let _ = self.shared.shutdown.send(true);
            rt.shutdown_timeout(std::time::Duration::from_millis(500));
            let _ = self.shared.link.stop_and_join();
            crate::flight::watch::stop(&self.shared.flight);
            self.shared.fanout.stop();
            if let Some(mut sim) = self.sim.take() {
                sim.stop();
            }
            let _ = std::fs::remove_file(&self.socket_path);
        }
    }
}
