//! The loop: setup, the periodic body, shutdown.

use crate::clock::MonoClock;
use crate::command::{RtCommand, RtCommander, MAX_COMMANDS_PER_PERIOD};
use crate::config::{RtConfig, RtMode};
use crate::error::RtError;
use crate::sched::RealtimeSetup;
use crate::stats::{LoopStats, StopReason};
use crate::telemetry::{LoopState, Telemetry};
use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError};
use pmsm_bus::{BusError, CanBus, IdFilter};
use pmsm_control::{ActuationDelay, DriveController, SpeedReference};
use pmsm_core::scaling::{dc_bus_from_raw, dc_bus_to_raw};
use pmsm_core::units::rpm_to_rad_s;
use pmsm_core::VoltageVector;
use pmsm_protocol::{
    controller_rx_filters, BusBudget, BusKind, Command, Feedback, Frame, Heartbeat, LoadCommand,
    NodeId, NodeState, TrafficPlan,
};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Longest lost-feedback safe state (gates off) the controller is coasted
/// through with `auto_reenable`: 20 ms. Unpowered, the motor only feels
/// friction and load, which the estimators predict well that long.
pub const MAX_SAFE_COAST_PERIODS: u64 = 400;

/// The acceptance filters of the controller's bus endpoint for one drive:
/// Feedback, DriveStatus, LoadFeedback, Heartbeat of that node.
pub fn controller_filters(node: NodeId) -> [IdFilter; 4] {
    controller_rx_filters(node)
}

/// Shared with the handle: progress and state, written with relaxed
/// stores by the loop (no lock).
#[derive(Debug, Default)]
struct Monitor {
    periods: AtomicU64,
    state: AtomicU8,
}

/// A loop, configured but not started: commands sent through its
/// [`RtCommander`] now are taken at period 0.
pub struct RtLoop<B: CanBus + 'static> {
    config: RtConfig,
    bus: B,
    controller: DriveController,
    commands_tx: Sender<RtCommand>,
    commands_rx: Receiver<RtCommand>,
    telemetry_tx: Sender<Telemetry>,
    telemetry_rx: Receiver<Telemetry>,
}

/// A running loop.
pub struct RtHandle {
    commander: RtCommander,
    telemetry: Receiver<Telemetry>,
    monitor: Arc<Monitor>,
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
        let (commands_tx, commands_rx) = crossbeam_channel::bounded(config.command_capacity);
        let (telemetry_tx, telemetry_rx) = crossbeam_channel::bounded(config.telemetry_capacity);
        Ok(RtLoop {
            config,
            bus,
            controller,
            commands_tx,
            commands_rx,
            telemetry_tx,
            telemetry_rx,
        })
    }

    pub fn commander(&self) -> RtCommander {
        RtCommander::new(self.commands_tx.clone(), self.config.max_speed_rpm)
    }

    pub fn telemetry(&self) -> Receiver<Telemetry> {
        self.telemetry_rx.clone()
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

    /// Prints the bus budget, then runs the loop on its own thread.
    pub fn start(self) -> Result<RtHandle, RtError> {
        self.log_bus_budget();
        let commander = self.commander();
        let telemetry = self.telemetry();
        let monitor = Arc::new(Monitor::default());
        let m = Arc::clone(&monitor);
        let thread = std::thread::Builder::new()
            .name("pmsm-rt".into())
            .spawn(move || self.run(&m))
            .map_err(RtError::Spawn)?;
        Ok(RtHandle {
            commander,
            telemetry,
            monitor,
            thread,
        })
    }

    /// Runs the loop on the calling thread until it stops (the thread's
    /// scheduling is changed as configured).
    pub fn run_here(self) -> Result<LoopStats, RtError> {
        self.log_bus_budget();
        self.run(&Monitor::default())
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

    fn run(self, monitor: &Monitor) -> Result<LoopStats, RtError> {
        let realtime = RealtimeSetup::apply(&self.config)?;
        pmsm_bus::prepare_thread_for_realtime();
        let RtLoop {
            config,
            bus,
            controller,
            commands_rx,
            telemetry_tx,
            ..
        } = self;
        // Dropping our own sender lets the loop see when every commander is gone.
        drop(self.commands_tx);
        let mut core = Core::new(config, bus, controller, commands_rx, telemetry_tx, monitor);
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
    pub fn commander(&self) -> &RtCommander {
        &self.commander
    }

    pub fn telemetry(&self) -> &Receiver<Telemetry> {
        &self.telemetry
    }

    /// Commands sent so far.
    pub fn periods_done(&self) -> u64 {
        self.monitor.periods.load(Ordering::Relaxed)
    }

    pub fn state(&self) -> LoopState {
        state_from_code(self.monitor.state.load(Ordering::Relaxed))
    }

    pub fn is_finished(&self) -> bool {
        self.thread.is_finished()
    }

    /// Waits for the loop to end (send `stop` first, or set `max_periods`).
    pub fn join(self) -> Result<LoopStats, RtError> {
        self.thread.join().map_err(|_| RtError::Panicked)?
    }
}

fn state_code(s: LoopState) -> u8 {
    match s {
        LoopState::Disabled => 0,
        LoopState::Running => 1,
        LoopState::SafeStateLostFeedback => 2,
    }
}

fn state_from_code(c: u8) -> LoopState {
    match c {
        1 => LoopState::Running,
        2 => LoopState::SafeStateLostFeedback,
        _ => LoopState::Disabled,
    }
}

#[derive(Debug, Clone, Copy)]
struct PendingLoad {
    torque_nm: f64,
    rise_time_ms: u16,
    at_period: Option<u64>,
}

/// Everything the periodic body touches, owned by the loop thread.
struct Core<'m, B: CanBus> {
    config: RtConfig,
    bus: B,
    controller: DriveController,
    commands: Receiver<RtCommand>,
    telemetry: Sender<Telemetry>,
    monitor: &'m Monitor,
    clock: MonoClock,
    stats: LoopStats,
    state: LoopState,
    speed_ref_rpm: f64,
    next_vector: VoltageVector,
    dc_bus_v: f64,
    load_measured_nm: f64,
    pending_load: Option<PendingLoad>,
    load_sequence: u8,
    command_sequence: u8,
    heartbeat_counter: u32,
    consecutive_lost: u32,
    /// Periods coasted unpowered in the lost-feedback safe state (the
    /// drive's gates are off), and whether the whole spell was: then an
    /// automatic re-enable needs no resync.
    safe_coasted: u64,
    safe_bridged: bool,
    stepped_since_reset: bool,
    stop: Option<StopReason>,
    /// Two-sample schedule: a Feedback that answered the Command just sent
    /// and arrived while the loop still waited for the previous one; it is
    /// the one due next period.
    early_feedback: Option<Feedback>,
    /// Two-sample schedule, after the last period: the sequence of the
    /// last Command, whose Feedback no period steps on (not late).
    unanswered_last: Option<u8>,
}

/// The Command whose Feedback the loop steps on next (two-sample schedule).
#[derive(Debug, Clone, Copy)]
struct Due {
    period: u64,
    sequence: u8,
    sent_ns: u64,
}

/// What waiting for Feedback k gave.
enum Wait {
    Feedback(pmsm_protocol::Feedback),
    Lost,
    Closed,
}

impl<'m, B: CanBus> Core<'m, B> {
    fn new(
        config: RtConfig,
        bus: B,
        controller: DriveController,
        commands: Receiver<RtCommand>,
        telemetry: Sender<Telemetry>,
        monitor: &'m Monitor,
    ) -> Self {
        Core {
            dc_bus_v: dc_bus_from_raw(dc_bus_to_raw(config.nominal_dc_bus_v)),
            config,
            bus,
            controller,
            commands,
            telemetry,
            monitor,
            clock: MonoClock::new(),
            stats: LoopStats::default(),
            state: LoopState::Disabled,
            speed_ref_rpm: 0.0,
            next_vector: VoltageVector::V0,
            load_measured_nm: 0.0,
            pending_load: None,
            load_sequence: 0,
            command_sequence: 0,
            heartbeat_counter: 0,
            consecutive_lost: 0,
            safe_coasted: 0,
            safe_bridged: false,
            stepped_since_reset: false,
            stop: None,
            early_feedback: None,
            unanswered_last: None,
        }
    }

    fn node(&self) -> NodeId {
        self.config.node
    }

    fn send(&mut self, frame: Frame, node: NodeId) {
        match self.bus.send(&frame.encode(node)) {
            Ok(()) => {}
            Err(BusError::Closed) => self.stop = Some(StopReason::BusClosed),
            Err(_) => self.stats.send_failures += 1,
        }
    }

    fn send_heartbeat(&mut self, state: NodeState) {
        let hb = Heartbeat {
            state,
            counter: self.heartbeat_counter,
        };
        self.heartbeat_counter = self.heartbeat_counter.wrapping_add(1);
        self.send(Frame::Heartbeat(hb), NodeId::CONTROLLER);
    }

    /// Handles any frame but the awaited Feedback; returns the drive's
    /// heartbeat state if it was one.
    fn handle_other(&mut self, node: NodeId, frame: Frame) -> Option<NodeState> {
        if node != self.node() {
            self.stats.ignored_frames += 1;
            return None;
        }
        match frame {
            Frame::DriveStatus(s) => {
                self.dc_bus_v = s.dc_bus_v();
                self.stats.last_drive_status = Some(s);
            }
            Frame::LoadFeedback(l) => self.load_measured_nm = l.torque_measured_nm(),
            Frame::Heartbeat(h) => {
                self.stats.drive_heartbeats += 1;
                return Some(h.state);
            }
            Frame::Feedback(fb) => {
                if self.unanswered_last != Some(fb.sequence) {
                    self.stats.late_feedback += 1;
                }
            }
            Frame::Command(_) | Frame::LoadCommand(_) => self.stats.ignored_frames += 1,
        }
        None
    }

    /// Waits for a drive heartbeat satisfying `accept` until `deadline`,
    /// resending ours every 100 ms. Outside the periodic body.
    fn wait_for_drive_heartbeat(
        &mut self,
        ours: NodeState,
        deadline: Instant,
        accept: impl Fn(NodeState) -> bool,
    ) -> Result<bool, RtError> {
        let mut resend_at = Instant::now();
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            if now >= resend_at {
                self.send_heartbeat(ours);
                resend_at = now + Duration::from_millis(100);
            }
            match self.bus.recv_deadline(resend_at.min(deadline)) {
                Ok(Some(raw)) => match Frame::decode(&raw) {
                    Ok((node, frame)) => {
                        if let Some(state) = self.handle_other(node, frame) {
                            if accept(state) {
                                return Ok(true);
                            }
                        }
                    }
                    Err(_) => self.stats.bad_frames += 1,
                },
                Ok(None) => {}
                Err(e) => return Err(e.into()),
            }
        }
    }

    /// Boot-up handshake: our heartbeat (boot-up) tells the drive a run
    /// begins; its heartbeat answers. Lockstep insists on the drive's
    /// boot-up answer (it resets the emulator's run), free-running takes
    /// any heartbeat of the drive.
    fn startup(&mut self) -> Result<(), RtError> {
        let lockstep = self.config.mode == RtMode::Lockstep;
        let deadline = Instant::now() + self.config.startup_timeout;
        let answered = self.wait_for_drive_heartbeat(NodeState::BootUp, deadline, |s| {
            !lockstep || s == NodeState::BootUp
        })?;
        if !answered {
            return Err(RtError::DriveNotResponding {
                node: self.node().get(),
                timeout_ms: self.config.startup_timeout.as_millis() as u64,
            });
        }
        Ok(())
    }

    /// End of run: in free-running one last disabled Command (the drive goes
    /// to V0 at once), then our heartbeat "stopped", acknowledged by the
    /// drive's "stopped".
    fn shutdown(&mut self) {
        if self.stop == Some(StopReason::BusClosed) {
            return;
        }
        if self.config.mode == RtMode::FreeRunning {
            let c = Command::safe(self.command_sequence);
            self.send(Frame::Command(c), self.node());
        }
        let deadline = Instant::now() + self.config.shutdown_timeout;
        self.stats.drive_acknowledged_stop = self
            .wait_for_drive_heartbeat(NodeState::Stopped, deadline, |s| s == NodeState::Stopped)
            .unwrap_or(false);
    }

    fn set_state(&mut self, s: LoopState) {
        self.state = s;
        self.monitor.state.store(state_code(s), Ordering::Relaxed);
    }

    /// Takes at most MAX_COMMANDS_PER_PERIOD commands, without blocking.
    fn drain_commands(&mut self) {
        for _ in 0..MAX_COMMANDS_PER_PERIOD {
            let c = match self.commands.try_recv() {
                Ok(c) => c,
                Err(TryRecvError::Empty) => return,
                Err(TryRecvError::Disconnected) => {
                    self.stop.get_or_insert(StopReason::CommandChannelClosed);
                    return;
                }
            };
            self.stats.commands_received += 1;
            match c {
                RtCommand::SetSpeed { speed_rpm } => self.speed_ref_rpm = speed_rpm,
                RtCommand::LoadStep {
                    torque_nm,
                    rise_time_ms,
                    at_period,
                } => {
                    self.pending_load = Some(PendingLoad {
                        torque_nm,
                        rise_time_ms,
                        at_period,
                    })
                }
                RtCommand::Enable => {
                    if self.state != LoopState::Running {
                        // A fresh start: no integrator or observer state
                        // from before the drive was disabled.
                        if self.stepped_since_reset {
                            self.controller.reset();
                            self.stepped_since_reset = false;
                        }
                        self.next_vector = VoltageVector::V0;
                        self.consecutive_lost = 0;
                        self.set_state(LoopState::Running);
                    }
                }
                RtCommand::Disable => self.set_state(LoopState::Disabled),
                RtCommand::Stop => {
                    self.stop.get_or_insert(StopReason::StopCommand);
                }
            }
        }
    }

    /// Waits for Feedback `sequence` until `deadline_ns`, handling every
    /// other frame on the way. A Feedback of `early_sequence` (two-sample
    /// schedule: the answer to the Command just sent) is kept for the next
    /// period, and ends the wait: the one awaited, older, cannot follow it.
    /// What is already queued is taken even past the deadline.
    fn wait_feedback(
        &mut self,
        sequence: u8,
        deadline_ns: u64,
        sent_ns: u64,
        early_sequence: Option<u8>,
    ) -> Wait {
        let deadline = self.clock.instant_at(deadline_ns);
        let busy_poll = self.config.feedback_busy_poll;
        loop {
            let received = if busy_poll {
                match self.bus.try_recv() {
                    Ok(None) if self.clock.now_ns() < deadline_ns => {
                        core::hint::spin_loop();
                        continue;
                    }
                    other => other,
                }
            } else if self.clock.now_ns() >= deadline_ns {
                self.bus.try_recv()
            } else {
                self.bus.recv_deadline(deadline)
            };
            let raw = match received {
                Ok(Some(raw)) => raw,
                Ok(None) => return Wait::Lost,
                Err(BusError::Closed) => return Wait::Closed,
                Err(_) => {
                    self.stats.bus_errors += 1;
                    return Wait::Lost;
                }
            };
            match Frame::decode(&raw) {
                Ok((node, Frame::Feedback(fb))) if node == self.node() => {
                    if fb.sequence == sequence {
                        let rtt = self.clock.now_ns().saturating_sub(sent_ns);
                        self.stats.round_trip.record(rtt);
                        return Wait::Feedback(fb);
                    }
                    if Some(fb.sequence) == early_sequence {
                        self.early_feedback = Some(fb);
                        return Wait::Lost;
                    }
                    // An answer to a period already given up on.
                    self.stats.late_feedback += 1;
                }
                Ok((node, frame)) => {
                    self.handle_other(node, frame);
                }
                Err(_) => self.stats.bad_frames += 1,
            }
        }
    }

    /// The set-point as the controller takes it: a step, no feed-forward
    /// of its rate.
    fn speed_reference(&self) -> SpeedReference {
        SpeedReference {
            omega_ref_rad_s: rpm_to_rad_s(self.speed_ref_rpm),
            omega_ref_dot_rad_s2: 0.0,
        }
    }

    /// Two-sample schedule: the Feedback of `due`, from the early slot or
    /// the bus (until `deadline_ns`).
    fn take_due_feedback(&mut self, due: Due, deadline_ns: u64, just_sent: u8) -> Wait {
        if let Some(fb) = self.early_feedback.take() {
            if fb.sequence == due.sequence {
                let rtt = self.clock.now_ns().saturating_sub(due.sent_ns);
                self.stats.round_trip.record(rtt);
                return Wait::Feedback(fb);
            }
            self.stats.late_feedback += 1;
        }
        self.wait_feedback(due.sequence, deadline_ns, due.sent_ns, Some(just_sent))
    }

    /// An overrun skipped `missed` periods: no Command went out, and the
    /// drive let the last vector expire after one period and applied V0
    /// (docs/protocol.md, "Watchdog and safe state"). Coast the controller
    /// through them with V0 if it is running
    /// and the gap is short enough to predict across, else reset it
    /// (counted). Either way the next Command carries V0: the last decision
    /// is stale.
    fn bridge_missed_periods(&mut self, missed: u64, max_coast_periods: u64) {
        if self.state != LoopState::Running || !self.stepped_since_reset {
            return;
        }
        if missed <= max_coast_periods {
            // No Command: the drive's vector expired and its gates went
            // off, so no torque acted in these periods.
            for _ in 0..missed {
                self.controller.coast_unpowered();
            }
            self.stats.coasted_periods += missed;
            // Past the vector's lifetime the drive applied V0 and then put
            // its gates off, whose voltage the flux observer's voltage
            // model never saw: restart it from the current model (exact
            // with the encoder) on the next sample.
            self.controller.restart_dtc();
        } else {
            // Too long to predict across: a bumpless restart from the next
            // sample (the rotor kept turning; docs/realtime.md).
            self.controller.resync();
            self.stats.controller_resets += 1;
            self.stepped_since_reset = false;
        }
        self.next_vector = VoltageVector::V0;
    }

    /// A Feedback arrived in the lost-feedback safe state: with
    /// `auto_reenable`, the controller goes on from this sample: with only
    /// its flux observer restarted if it was coasted through the whole
    /// spell (at most `MAX_SAFE_COAST_PERIODS`), else resynced.
    fn auto_reenable(&mut self) -> bool {
        if !(self.config.auto_reenable && self.state == LoopState::SafeStateLostFeedback) {
            return false;
        }
        if self.safe_bridged {
            // Coasted through the spell: the observers restart (the gates
            // were off, the angle prediction is long), the speed loop keeps
            // its state.
            self.controller.restart_observers();
        } else {
            self.controller.resync();
        }
        self.safe_bridged = false;
        self.stats.auto_reenables += 1;
        self.set_state(LoopState::Running);
        true
    }

    /// Sends the pending load command if it is due at period `k`.
    fn send_due_load(&mut self, k: u64) {
        let Some(load) = self.pending_load else {
            return;
        };
        if load.at_period.is_some_and(|at| k < at) {
            return;
        }
        self.pending_load = None;
        let cmd = LoadCommand::new(load.torque_nm, load.rise_time_ms, true, self.load_sequence);
        self.load_sequence = self.load_sequence.wrapping_add(1);
        self.send(Frame::LoadCommand(cmd), self.node());
    }

    /// The periodic body. Per period, one sample of delay: wait for t_k,
    /// drain commands, send (load command,) Command k (, heartbeat), wait
    /// for Feedback k, one controller step, telemetry. Two samples of delay
    /// (the controller's [`ActuationDelay`]): the same, but the step is on
    /// Feedback k-1 (period 0 has none: nothing to step), whose deadline
    /// is `feedback_timeout` after t_k, and its vector goes out with
    /// Command k+1. Allocation-, lock- and log-free.
    fn periodic(&mut self) {
        let period_ns = self.config.period_ns();
        let spin_ns = self.config.spin_tail.map_or(0, |d| d.as_nanos() as u64);
        let timeout_ns = self.config.feedback_timeout.as_nanos() as u64;
        let free_running = self.config.mode == RtMode::FreeRunning;
        let max_coast_periods = self.config.max_coast.as_nanos() as u64 / period_ns;
        let two_sample = self.controller.config().actuation_delay == ActuationDelay::TwoSample;
        let t0 = self.clock.now_ns() + period_ns;
        let mut k: u64 = 0;
        let mut last_wake: Option<(u64, u64)> = None;
        // Two samples of delay: the last Command sent, whose Feedback the
        // next period steps on.
        let mut due: Option<Due> = None;
        loop {
            let deadline = t0 + k * period_ns;
            let woke = if free_running {
                self.clock.sleep_until(deadline, spin_ns)
            } else {
                self.clock.now_ns()
            };
            let mut wake_latency_ns = 0;
            // Missed periods to coast through once the due Feedback (which
            // is older than them) has been stepped on: two samples of delay.
            let mut missed_after_step = 0;
            let mut deadline = deadline;
            if free_running {
                wake_latency_ns = woke - deadline;
                self.stats.wake_latency.record(wake_latency_ns);
                if let Some((prev_k, prev_woke)) = last_wake {
                    let expected = (k - prev_k) * period_ns;
                    self.stats
                        .period_jitter
                        .record((woke - prev_woke).abs_diff(expected));
                }
                if wake_latency_ns >= period_ns {
                    // Whole periods missed: skip them, keep the grid.
                    let missed = wake_latency_ns / period_ns;
                    self.stats.overruns += 1;
                    self.stats.missed_periods += missed;
                    k += missed;
                    deadline += missed * period_ns;
                    wake_latency_ns -= missed * period_ns;
                    if two_sample {
                        // The last decision is stale either way.
                        self.next_vector = VoltageVector::V0;
                        missed_after_step = missed;
                    } else {
                        self.bridge_missed_periods(missed, max_coast_periods);
                    }
                }
                last_wake = Some((k, woke));
            }

            self.drain_commands();
            if self
                .config
                .max_periods
                .is_some_and(|n| self.stats.periods >= n)
            {
                self.stop.get_or_insert(StopReason::PeriodLimit);
            }
            if self.stop.is_some() {
                self.unanswered_last = due.map(|d| d.sequence);
                return;
            }

            self.send_due_load(k);
            let enabled = self.state == LoopState::Running;
            let vector_sent = if enabled {
                self.next_vector
            } else {
                VoltageVector::V0
            };
            let sequence = self.command_sequence;
            let sent_ns = self.clock.now_ns();
            self.send(
                Frame::Command(Command::new(vector_sent, enabled, sequence)),
                self.node(),
            );
            if k.is_multiple_of(u64::from(self.config.heartbeat_every_periods)) {
                self.send_heartbeat(NodeState::Operational);
            }
            self.stats.periods += 1;
            self.command_sequence = sequence.wrapping_add(1);

            let (feedback_period, wait) = if two_sample {
                let this = Due {
                    period: k,
                    sequence,
                    sent_ns,
                };
                match due.replace(this) {
                    None => {
                        // Period 0: no Command before this one, nothing to
                        // step on.
                        self.stats.no_feedback_due += 1;
                        (None, None)
                    }
                    Some(d) => {
                        // Feedback k-1 has had since Command k-1 left: almost
                        // two periods. In lockstep t_k means nothing: the
                        // deadline runs from Command k's departure.
                        let from = if free_running { deadline } else { sent_ns };
                        let w = self.take_due_feedback(d, from + timeout_ns, sequence);
                        (Some(d.period), Some(w))
                    }
                }
            } else {
                // Measured from the Command's departure: the drive's answer
                // time does not shrink because the loop woke late.
                let w = self.wait_feedback(sequence, sent_ns + timeout_ns, sent_ns, None);
                (Some(k), Some(w))
            };
            let (sample, output) = match wait {
                None => (None, None),
                Some(Wait::Feedback(fb)) => {
                    self.consecutive_lost = 0;
                    let sample = fb.to_sample(self.dc_bus_v);
                    let enabled = enabled || self.auto_reenable();
                    if enabled {
                        let reference = self.speed_reference();
                        // The history must hold what the drive got (V0 after a
                        // loss or while disabled), not what was decided: the
                        // Command just sent carried the last decision.
                        self.controller.record_sent(vector_sent);
                        let out = self.controller.step(&sample, &reference);
                        self.stepped_since_reset = true;
                        self.stats.controller_steps += 1;
                        self.next_vector = out.vector;
                        (Some(sample), Some(out))
                    } else {
                        (Some(sample), None)
                    }
                }
                Some(Wait::Closed) => {
                    self.stop = Some(StopReason::BusClosed);
                    (None, None)
                }
                Some(Wait::Lost) => {
                    // No step on stale data: the next period gets the zero
                    // vector, and a run of losses disables the drive.
                    self.stats.lost_feedback += 1;
                    self.consecutive_lost += 1;
                    self.stats.max_consecutive_lost =
                        self.stats.max_consecutive_lost.max(self.consecutive_lost);
                    self.next_vector = VoltageVector::V0;
                    let mut on_model = None;
                    if enabled && self.stepped_since_reset {
                        if u64::from(self.consecutive_lost) <= max_coast_periods {
                            // The period passed for the drive, which got
                            // Command k: decide on the model's prediction
                            // of the lost sample rather than leave the
                            // drive on V0, which at speed stops the flux
                            // while the rotor turns on (docs/realtime.md).
                            let reference = self.speed_reference();
                            let out = self.controller.step_on_model(vector_sent, &reference);
                            self.next_vector = out.vector;
                            self.stats.coasted_periods += 1;
                            on_model = Some(out);
                        } else {
                            // Predicted too long: restart bumplessly from
                            // the next sample, as after a long overrun.
                            self.controller.resync();
                            self.stats.controller_resets += 1;
                            self.stepped_since_reset = false;
                        }
                    }
                    if self.state == LoopState::SafeStateLostFeedback && self.safe_bridged {
                        // The gates are off: the motor coasts on friction and
                        // load, which the controller predicts for a while.
                        if self.safe_coasted < MAX_SAFE_COAST_PERIODS {
                            self.controller.coast_unpowered();
                            self.safe_coasted += 1;
                            self.stats.coasted_periods += 1;
                        } else {
                            self.safe_bridged = false;
                        }
                    }
                    if self.consecutive_lost >= self.config.max_consecutive_lost
                        && self.state == LoopState::Running
                    {
                        self.stats.safe_state_trips += 1;
                        self.set_state(LoopState::SafeStateLostFeedback);
                        self.safe_coasted = 0;
                        self.safe_bridged = self.config.auto_reenable && self.stepped_since_reset;
                    }
                    (None, on_model)
                }
            };
            if missed_after_step > 0 {
                self.bridge_missed_periods(missed_after_step, max_coast_periods);
            }

            if k.is_multiple_of(u64::from(self.config.telemetry_decimation)) {
                let t = Telemetry {
                    period: k,
                    sequence,
                    vector_sent,
                    feedback_period,
                    sample,
                    output,
                    speed_ref_rpm: self.speed_ref_rpm,
                    load_measured_nm: self.load_measured_nm,
                    wake_latency_ns,
                    state: self.state,
                };
                match self.telemetry.try_send(t) {
                    Ok(()) => self.stats.telemetry_sent += 1,
                    Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                        self.stats.telemetry_dropped += 1
                    }
                }
            }
            self.monitor
                .periods
                .store(self.stats.periods, Ordering::Relaxed);
            k += 1;
        }
    }
}
