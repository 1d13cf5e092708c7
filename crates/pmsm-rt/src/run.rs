//! The loop: setup, the handle, shutdown.

use crate::command::{command_queue, Ack, CommandLimits, CommandQueue, Envelope, RtCommander};
use crate::config::RtConfig;
use crate::error::RtError;
use crate::flight::{FlightReader, FlightRing};
use crate::loop_core::{Channels, Core};
use crate::ring::{ring, RingReceiver, RingSender};
use crate::sched::{LoopScheduling, RealtimeSetup};
use crate::state::LoopState;
use crate::stats::LoopStats;
use crate::status::{LoopStatus, StatusBoard, StatusReader};
use crate::telemetry::{Telemetry, TelemetryChannel, TelemetryReceiver};
use pmsm_bus::{CanBus, IdFilter};
use pmsm_control::DriveController;
use pmsm_protocol::{controller_rx_filters, BusBudget, BusKind, NodeId, TrafficPlan};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

/// The acceptance filters of the controller's bus endpoint for one drive:
/// Feedback, DriveStatus, LoadFeedback, Heartbeat of that node.
pub fn controller_filters(node: NodeId) -> [IdFilter; 4] {
    controller_rx_filters(node)
}

/// The reading end of the loop's ack ring (`crate::ring`).
pub type AckReceiver = RingReceiver<Ack>;

/// A loop, configured but not started: commands sent through its
/// [`RtCommander`] now are taken at period 0.
pub struct RtLoop<B: CanBus + 'static> {
    config: RtConfig,
    bus: B,
    controller: DriveController,
    commands_tx: CommandQueue,
    commands_rx: rtrb::Consumer<Envelope>,
    telemetry_tx: RingSender<Telemetry>,
    telemetry_rx: TelemetryReceiver,
    acks_tx: RingSender<Ack>,
    acks_rx: AckReceiver,
    board: Arc<StatusBoard>,
    flight: Arc<FlightRing>,
}

/// A running loop.
pub struct RtHandle {
    commander: RtCommander,
    telemetry: TelemetryReceiver,
    acks: AckReceiver,
    status: StatusReader,
    flight: FlightReader,
    thread: JoinHandle<Result<LoopStats, RtError>>,
}

impl<B: CanBus + 'static> RtLoop<B> {
    /// Checks the configuration; `bus` should be opened with
    /// [`controller_filters`] for `config.node`.
    pub fn new(
        config: RtConfig,
        bus: B,
        controller: DriveController,
    ) -> Result<RtLoop<B>, RtError> {
        config.validate()?;
        let (tx, rx) = ring(config.telemetry_capacity);
        Self::build(config, bus, controller, tx, rx)
    }

    /// As [`RtLoop::new`], publishing into `telemetry`, a channel the
    /// caller keeps across loops (one loop at a time; the loop's
    /// `telemetry_capacity` is the channel's). Refused unless the channel
    /// is empty, so that no sample of an earlier loop reads as this one's.
    pub fn with_telemetry(
        config: RtConfig,
        bus: B,
        controller: DriveController,
        telemetry: &TelemetryChannel,
    ) -> Result<RtLoop<B>, RtError> {
        config.validate()?;
        if !telemetry.receiver().is_empty() {
            return Err(RtError::Config(
                "the telemetry channel still holds samples of an earlier loop",
            ));
        }
        let Some(tx) = telemetry.ring.sender() else {
            return Err(RtError::Config(
                "the telemetry channel serves another loop (one at a time)",
            ));
        };
        let config = RtConfig {
            telemetry_capacity: telemetry.capacity(),
            ..config
        };
        Self::build(config, bus, controller, tx, telemetry.receiver().clone())
    }

    fn build(
        config: RtConfig,
        bus: B,
        controller: DriveController,
        telemetry_tx: RingSender<Telemetry>,
        telemetry_rx: TelemetryReceiver,
    ) -> Result<RtLoop<B>, RtError> {
        let (commands_tx, commands_rx) = command_queue(config.command_capacity);
        let (acks_tx, acks_rx) = ring(config.ack_capacity);
        let initial = LoopStatus::initial(controller.speed_controller().kind());
        Ok(RtLoop {
            config,
            bus,
            controller,
            commands_tx,
            commands_rx,
            telemetry_tx,
            telemetry_rx,
            acks_tx,
            acks_rx,
            board: Arc::new(StatusBoard::new(&initial)),
            // Allocated here, before the loop runs (and before mlockall).
            flight: Arc::new(FlightRing::new(
                config.flight_recorder_periods,
                config.period_ns(),
            )),
        })
    }

    /// A checked way to command the loop; commands sent before `start`
    /// are taken at period 0.
    pub fn commander(&self) -> RtCommander {
        let limits = CommandLimits {
            max_speed_rpm: self.config.max_speed_rpm,
            max_acceleration_rpm_s: self.config.max_acceleration_rpm_s,
        };
        RtCommander::new(self.commands_tx.clone(), limits)
    }

    /// The loop's telemetry (bounded; a full ring drops samples,
    /// counted in `LoopStats::telemetry_dropped`).
    pub fn telemetry(&self) -> TelemetryReceiver {
        self.telemetry_rx.clone()
    }

    /// The outcome of every command sent with an id (bounded; a full
    /// ring drops acks, counted in `LoopStats::acks_dropped`).
    pub fn acks(&self) -> AckReceiver {
        self.acks_rx.clone()
    }

    /// The loop's live status and heartbeat, readable from any thread.
    pub fn status_reader(&self) -> StatusReader {
        StatusReader::new(Arc::clone(&self.board))
    }

    /// The loop's flight recorder, readable from any thread.
    pub fn flight_recorder(&self) -> FlightReader {
        FlightReader::new(Arc::clone(&self.flight))
    }

    /// The bus budget of this loop's traffic at the bit rate of its bus
    /// (`bus.medium()`), or at `bus_bitrate_bps` where the bus has none.
    pub fn bus_budget(&self) -> BusBudget {
        let bitrate_bps = self
            .bus
            .medium()
            .bitrate_bps()
            .map_or(self.config.bus_bitrate_bps, f64::from);
        BusBudget::compute(
            BusKind::Classical { bitrate_bps },
            &TrafficPlan {
                loop_rate_hz: 1e9 / self.config.period_ns() as f64,
                ..TrafficPlan::default()
            },
        )
    }

    /// Logs the bus budget, then runs the loop on its own thread.
    pub fn start(self) -> Result<RtHandle, RtError> {
        self.log_bus_budget();
        let commander = self.commander();
        let telemetry = self.telemetry();
        let acks = self.acks();
        let status = self.status_reader();
        let flight = self.flight_recorder();
        let thread = std::thread::Builder::new()
            .name("pmsm-rt".into())
            .spawn(move || self.run())
            .map_err(RtError::Spawn)?;
        Ok(RtHandle {
            commander,
            telemetry,
            acks,
            status,
            flight,
            thread,
        })
    }

    /// Runs the loop on the calling thread until it stops (the thread's
    /// scheduling is changed as configured).
    pub fn run_here(self) -> Result<LoopStats, RtError> {
        self.log_bus_budget();
        self.run()
    }

    /// Once per process (a program that runs many loops says it once),
    /// for the bus in use: a warning only where a real bit rate is
    /// exceeded or cannot be read. Target `pmsm_rt::bus_budget`.
    fn log_bus_budget(&self) {
        static LOGGED: AtomicBool = AtomicBool::new(false);
        if LOGGED.swap(true, Ordering::Relaxed) {
            return;
        }
        let medium = self.bus.medium();
        let budget = self.bus_budget();
        match medium {
            pmsm_bus::BusMedium::SocketCanUnreadable => tracing::warn!(
                target: "pmsm_rt::bus_budget",
                "{medium}: cannot check that it carries the loop; at an assumed \
                 {} kbit/s: {budget}",
                self.config.bus_bitrate_bps / 1e3
            ),
            _ if medium.has_real_bitrate() && !budget.fits() => {
                tracing::warn!(target: "pmsm_rt::bus_budget", "{medium}: {budget}")
            }
            _ if medium.bitrate_bps().is_some() => {
                tracing::info!(target: "pmsm_rt::bus_budget", "{medium}: {budget}")
            }
            _ => tracing::info!(
                target: "pmsm_rt::bus_budget",
                "{medium}: {:.0} frames/s controller->drives, {:.0} frames/s drives->controller",
                budget.controller_tx_frames_per_s,
                budget.controller_rx_frames_per_s
            ),
        }
    }

    fn run(self) -> Result<LoopStats, RtError> {
        let realtime = RealtimeSetup::apply(&LoopScheduling {
            config: &self.config,
            answers_inline: self.bus.answers_inline(),
        })?;
        pmsm_bus::prepare_thread_for_realtime();
        let RtLoop {
            config,
            bus,
            controller,
            commands_rx,
            telemetry_tx,
            acks_tx,
            board,
            flight,
            ..
        } = self;
        // Dropping our own sender lets the loop see when every commander is gone.
        drop(self.commands_tx);
        let channels = Channels {
            commands: commands_rx,
            telemetry: telemetry_tx,
            acks: acks_tx,
            board: &board,
            flight: &flight,
        };
        let mut core = Core::new(config, bus, controller, channels);
        core.stats.realtime = realtime;
        core.startup()?;
        let started = Instant::now();
        core.periodic();
        core.stats.wall_time_s = started.elapsed().as_secs_f64();
        core.stats.stop_reason = core.stop.unwrap_or_default();
        core.shutdown();
        core.stats.bus = core.bus.stats();
        Ok(core.stats)
    }
}

impl RtHandle {
    /// The loop's commander.
    pub fn commander(&self) -> &RtCommander {
        &self.commander
    }

    /// The loop's telemetry.
    pub fn telemetry(&self) -> &TelemetryReceiver {
        &self.telemetry
    }

    /// The outcome of every command sent with an id.
    pub fn acks(&self) -> &AckReceiver {
        &self.acks
    }

    /// The loop's live status and heartbeat (clone it for other threads).
    pub fn status_reader(&self) -> &StatusReader {
        &self.status
    }

    /// The loop's flight recorder (clone it for other threads).
    pub fn flight_recorder(&self) -> &FlightReader {
        &self.flight
    }

    /// The last status snapshot.
    pub fn status(&self) -> LoopStatus {
        self.status.status()
    }

    /// Commands sent so far: the loop's heartbeat.
    pub fn periods_done(&self) -> u64 {
        self.status.periods_done()
    }

    /// The drive state, as of its last change.
    pub fn state(&self) -> LoopState {
        self.status.state()
    }

    /// The loop thread has ended.
    pub fn is_finished(&self) -> bool {
        self.thread.is_finished()
    }

    /// Waits for the loop to end (send `stop` first, or set `max_periods`).
    pub fn join(self) -> Result<LoopStats, RtError> {
        self.thread.join().map_err(|_| RtError::Panicked)?
    }
}
