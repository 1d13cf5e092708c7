//! The drive and load stand behind the protocol: one [`Emulator`] handles
//! the frames addressed to its node and answers them. Everything it sends
//! goes through a caller's `send` callback, so the same code runs on any
//! bus and in unit tests.
//!
//! Per Command k (the period's SYNC, docs/protocol.md): (1) advance the
//! plant to "now" with the vector latched by Command k-1 (lockstep: exactly
//! one period; free-running: the wall-clock time from the last advance to
//! the Command's arrival, [`pmsm_bus::CanBus::last_arrival`]),
//! (2) latch Command k's vector (the gates off when disabled or tripped),
//! (3) sample, answer Feedback k, record the true state. A LoadCommand takes
//! effect its instant (`LoadCommand::instant`, inside the period) after the
//! boundary the next Command's advance ends at.
//!
//! Every "no decision" case blocks the gate pulses (pulse inhibit) rather
//! than applying V0: V0 is an active short circuit that brakes a spinning
//! motor with ~0.8 N m at 1000 rpm (Table 1), while with the gates off the
//! current dies in a fraction of a millisecond and the motor coasts on
//! friction and load (below the speed where the line-to-line back-EMF
//! reaches the bus; `pmsm_plant::inverter`). Free-running, a Command's
//! vector expires in stages ([`expiry`]).
//!
//! One job per piece: [`expiry`] (the stages of an expiring vector),
//! [`slow_frames`] (when DriveStatus, LoadFeedback and Heartbeat go out),
//! [`recorder`] (the true-state trace), [`run_state`] (what a run starts
//! afresh), [`stats`] (the counters); this module handles the frames.

mod expiry;
mod protection;
mod recorder;
mod run_state;
mod slow_frames;
mod stats;

pub use expiry::{VECTOR_LIFETIME_PERIODS, ZERO_VECTOR_GRACE_PERIODS};
pub use protection::{
    DcBusInjection, FaultInjection, ProtectionConfig, SafeReaction, DC_BUS_SLEW_V_PER_PERIOD,
};
pub use stats::EmuStats;

use crate::config::{EmuConfig, EmuMode};
use crate::error::EmuError;
use crate::sink::{FileTraceSink, TraceSink};
use crate::trace::{EmuRun, TruePoint};
use expiry::{Expiry, VectorExpiry};
use pmsm_core::scaling::{dc_bus_to_raw, torque_to_raw};
use pmsm_core::{SensorSample, VoltageVector, SAMPLE_PERIOD_S};
use pmsm_plant::{
    time_s_to_ps, InverterCommand, LoadError, Plant, PlantError, PlantState, MAX_ADVANCE_S,
};
use pmsm_protocol::{
    Command, DriveState, DriveStatus, FaultFlags, Feedback, Frame, Freshness, Function, Heartbeat,
    LoadFeedback, LoadState, NodeId, NodeState, RawFrame,
};
use protection::{Measured, Protection};
use recorder::TrueStateRecorder;
use run_state::RunState;
use slow_frames::{SlowFrame, SlowFrameSchedule};

/// The emulated drive n and its load stand.
pub struct Emulator {
    cfg: EmuConfig,
    plant: Plant,
    expiry: VectorExpiry,
    run: RunState,
    /// The run's trips and latched faults.
    protection: Protection,
    slow_frames: SlowFrameSchedule,
    recorder: TrueStateRecorder,
    /// Node lifetime: watchdog trips and bad frames as DriveStatus reports
    /// them (saturating), the last LoadCommand the stand took, the
    /// heartbeat counter (0 only in the boot-up on start, `announce`).
    watchdog_trips: u8,
    bad_frames_reported: u8,
    status_sequence: u8,
    last_load_sequence: u8,
    heartbeat_counter: u16,
    /// The run id of the last boot-up taken (0 before any): the open run's
    /// while `run.booted`, else the last run's, whose end a repeated
    /// "stopped" is acknowledged again for.
    run_id: u16,
    runs: Vec<EmuRun>,
    /// Runs of `runs` the sink has taken (the first `saved`).
    saved: usize,
    /// Where finished runs go before their end is acknowledged.
    sink: Option<Box<dyn TraceSink>>,
    /// The open run `finish` closed (run id, rows), if any.
    closed_by_finish: Option<(u16, usize)>,
    stats: EmuStats,
}

/// What a frame asked of the caller beyond the frames sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Nothing more to do.
    None,
    /// The run ended (controller heartbeat "stopped" with its run id; or
    /// a repeat of it for a run already ended): the caller saves the trace
    /// ([`Emulator::save_trace`]), then calls [`Emulator::acknowledge_stop`].
    RunEnded,
}

/// Where a frame's answers go: `true` if the bus took the frame.
pub type SendFrame<'a> = dyn FnMut(&RawFrame) -> bool + 'a;

impl Emulator {
    /// A drive at rest with its gates off, from a configuration that
    /// [`EmuConfig::validate`] accepts; the trace buffer is reserved, the
    /// trace directory checked and the multi-run trace file started here,
    /// before any run.
    pub fn new(cfg: EmuConfig) -> Result<Emulator, EmuError> {
        cfg.validate()?;
        let sink: Option<Box<dyn TraceSink>> =
            if cfg.trace_dir.is_some() || cfg.trace_path.is_some() {
                Some(Box::new(FileTraceSink::new(
                    cfg.trace_dir.clone(),
                    cfg.trace_path.clone(),
                )?))
            } else {
                None
            };
        let mut plant = Plant::try_new(cfg.plant).map_err(EmuError::Plant)?;
        // Disabled until the first Command: gates off.
        plant
            .try_advance_inverter(0.0, InverterCommand::GatesOff)
            .map_err(EmuError::Plant)?;
        let recorder =
            TrueStateRecorder::new(cfg.trace_capacity).map_err(|source| EmuError::TraceMemory {
                rows: cfg.trace_capacity,
                source,
            })?;
        Ok(Emulator {
            plant,
            expiry: VectorExpiry::from_periods(
                cfg.vector_lifetime_periods,
                cfg.zero_vector_grace_periods,
            ),
            run: RunState::new(),
            protection: Protection::new(cfg.protection, cfg.inject),
            slow_frames: SlowFrameSchedule::new(
                cfg.status_every_periods,
                cfg.load_feedback_every_periods,
                cfg.heartbeat_every_periods,
            ),
            recorder,
            watchdog_trips: 0,
            bad_frames_reported: 0,
            status_sequence: 0,
            last_load_sequence: 0,
            heartbeat_counter: 1,
            run_id: 0,
            runs: Vec::new(),
            saved: 0,
            sink,
            closed_by_finish: None,
            stats: EmuStats::default(),
            cfg,
        })
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &EmuConfig {
        &self.cfg
    }

    /// Counters so far, the present run's dropped trace rows included.
    pub fn stats(&self) -> EmuStats {
        EmuStats {
            trace_dropped: self.stats.trace_dropped + self.recorder.dropped(),
            ..self.stats
        }
    }

    /// The motor model as it is now.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Finished runs with their traces.
    pub fn runs(&self) -> &[EmuRun] {
        &self.runs
    }

    /// The finished runs (call [`Emulator::finish`] first to close the
    /// present one).
    pub fn into_runs(self) -> Vec<EmuRun> {
        self.runs
    }

    /// Records the present run, if it has no row yet, into `buffer` (a
    /// finished run's `points`, handed back) instead of the buffer it
    /// reserved, if `buffer` holds `EmuConfig::trace_capacity` rows: its
    /// pages are written already, so filling it costs no page faults.
    pub fn reuse_trace_buffer(&mut self, buffer: Vec<TruePoint>) {
        self.recorder.reuse_buffer(buffer);
    }

    /// Closes the present run, if it has any Command, as the controller's
    /// "stopped" would, but marked not ended ([`EmuRun::ended`] false):
    /// the drive stopped before the run did.
    pub fn finish(&mut self) {
        if self.run.commands > 0 || !self.recorder.is_empty() {
            self.closed_by_finish = Some((self.run_id, self.recorder.len()));
        }
        self.finish_run(false);
    }

    /// The run id and rows of the run [`Emulator::finish`] closed, if it
    /// closed one (the run the drive stopped in the middle of).
    pub fn closed_by_finish(&self) -> Option<(u16, usize)> {
        self.closed_by_finish
    }

    /// Puts `sink` in place of the trace files of the configuration: each
    /// finished run not yet saved goes there (tests: a slow or failing
    /// disk).
    pub fn set_trace_sink(&mut self, sink: Box<dyn TraceSink>) {
        self.sink = Some(sink);
    }

    /// Hands every finished run not yet saved to the trace sink, in order,
    /// each complete when this returns `Ok`. Without a sink, nothing.
    pub fn save_trace(&mut self) -> Result<(), EmuError> {
        let Some(sink) = self.sink.as_mut() else {
            self.saved = self.runs.len();
            return Ok(());
        };
        while let Some(run) = self.runs.get(self.saved) {
            sink.write_run(run)?;
            self.saved += 1;
        }
        Ok(())
    }

    /// The run id of the open run, or of the last one (0 before any
    /// boot-up).
    pub fn run_id(&self) -> u16 {
        self.run_id
    }

    /// Frames this emulator wants: its Commands and LoadCommands, and the
    /// controller's heartbeat.
    pub fn rx_filters(&self) -> [pmsm_bus::IdFilter; 3] {
        let n = self.cfg.node;
        let [command, heartbeat] = pmsm_protocol::drive_rx_filters(n);
        let load = pmsm_protocol::can_id(Function::LoadCommand, n);
        [command, heartbeat, pmsm_bus::IdFilter::exact(load)]
    }

    fn emit(&mut self, frame: Frame, send: &mut SendFrame<'_>) {
        if send(&frame.encode(self.cfg.node)) {
            self.stats.frames_sent += 1;
        } else {
            self.stats.send_failures += 1;
        }
    }

    /// Whether `raw` is a Command addressed to this drive (by id alone).
    pub fn is_own_command(&self, raw: &RawFrame) -> bool {
        Function::of_id(raw.id) == Some(Function::Command) && NodeId::of_id(raw.id) == self.cfg.node
    }

    /// A Command was skipped because a newer one was already queued.
    pub fn note_stale_command(&mut self) {
        self.stats.stale_commands += 1;
    }

    /// Counts a receive that found the interface down or gone.
    pub fn note_interface_down(&mut self) {
        self.stats.interface_down_events += 1;
    }

    /// Handles one received frame that arrived at CLOCK_MONOTONIC time
    /// `now_ns` (its arrival where the bus stamps it, else now). An
    /// error means the model could not follow (the plant refused to
    /// advance): the emulation is no longer true and must end.
    pub fn handle_frame(
        &mut self,
        raw: &RawFrame,
        now_ns: u64,
        send: &mut SendFrame<'_>,
    ) -> Result<Event, EmuError> {
        let ours = NodeId::of_id(raw.id) == self.cfg.node;
        let function = Function::of_id(raw.id);
        match Frame::decode(raw) {
            Ok((node, Frame::Command(c))) if node == self.cfg.node => {
                self.on_command(c, now_ns, send)?;
                Ok(Event::None)
            }
            Ok((node, Frame::LoadCommand(l))) if node == self.cfg.node => {
                self.stats.load_commands += 1;
                self.run.pending_load = Some(l);
                Ok(Event::None)
            }
            Ok((NodeId::CONTROLLER, Frame::Heartbeat(h))) => self.on_controller_heartbeat(h, send),
            Ok(_) => {
                self.stats.ignored_frames += 1;
                Ok(Event::None)
            }
            Err(_) => {
                // Bad only if it was meant for us (the filters pass only
                // those ids on SocketCAN; the in-process bus may pass more).
                let for_us = match function {
                    Some(Function::Command) | Some(Function::LoadCommand) => ours,
                    Some(Function::Heartbeat) => NodeId::of_id(raw.id) == NodeId::CONTROLLER,
                    _ => false,
                };
                if for_us {
                    self.on_bad_frame(function == Some(Function::Command), now_ns)?;
                } else {
                    self.stats.ignored_frames += 1;
                }
                Ok(Event::None)
            }
        }
    }

    /// The plant refused an advance: counted, and the frame's handling
    /// fails with the plant time it stopped at.
    fn plant_failed(&mut self, source: PlantError) -> EmuError {
        self.stats.plant_errors += 1;
        EmuError::PlantAdvance {
            time_s: self.plant.time_s(),
            source,
        }
    }

    fn on_bad_frame(&mut self, was_command: bool, now_ns: u64) -> Result<(), EmuError> {
        self.stats.bad_frames += 1;
        self.bad_frames_reported = self.bad_frames_reported.wrapping_add(1);
        self.run.faults.insert(FaultFlags::BAD_FRAME);
        if was_command {
            self.no_valid_command(now_ns)?;
        }
        Ok(())
    }

    /// Lockstep has no wall clock: a Command that fails to decode, or
    /// that is rejected, is a period without a valid Command.
    fn no_valid_command(&mut self, now_ns: u64) -> Result<(), EmuError> {
        if self.cfg.mode == EmuMode::Lockstep {
            self.run.consecutive_invalid += 1;
            if self.run.consecutive_invalid >= self.cfg.watchdog_periods
                && !self.protection.watchdog_tripped()
            {
                self.trip(now_ns)?;
            }
        }
        Ok(())
    }

    /// Whether Command `c` may be acted on: a run is open (the controller
    /// booted it) and its sequence is ahead of the last one acted on. A
    /// repeated or stale sequence is a duplicate, a replay or a forgery:
    /// rejected and counted, and the period has no valid Command (the
    /// watchdog counts it; its trip forgets the phase, so a controller
    /// that lost more than half the sequence circle is taken again).
    fn accept_command(&mut self, c: &Command, now_ns: u64) -> Result<bool, EmuError> {
        if !self.run.booted {
            self.stats.commands_outside_run += 1;
            return Ok(false);
        }
        match self.run.command_sequence.check(c.sequence) {
            Freshness::First | Freshness::Next => Ok(true),
            Freshness::Gap { .. } => {
                self.stats.sequence_gaps += 1;
                self.run.faults.insert(FaultFlags::SEQUENCE_GAP);
                Ok(true)
            }
            verdict @ (Freshness::Repeated | Freshness::Stale) => {
                if verdict == Freshness::Repeated {
                    self.stats.repeated_commands += 1;
                } else {
                    self.stats.stale_sequence_commands += 1;
                }
                self.run.faults.insert(FaultFlags::SEQUENCE_GAP);
                self.no_valid_command(now_ns)?;
                Ok(false)
            }
        }
    }

    /// The command timeout: latched, and the configured safe reaction
    /// from now on; the sequence phase is forgotten (a controller that lost
    /// more than half the sequence circle is taken again).
    fn trip(&mut self, now_ns: u64) -> Result<(), EmuError> {
        self.protection.trip_watchdog();
        self.run.command_sequence.forget_phase();
        self.latch_safe(now_ns)?;
        self.watchdog_trips = self.watchdog_trips.wrapping_add(1);
        self.stats.watchdog_trips += 1;
        Ok(())
    }

    /// A latched fault: the safe state from now on (free-running: the
    /// latched command acted until `now_ns`).
    fn latch_safe(&mut self, now_ns: u64) -> Result<(), EmuError> {
        self.run.enabled = false;
        let safe = self.protection.safe_command();
        if self.cfg.mode == EmuMode::FreeRunning {
            self.advance_to(now_ns, safe)
        } else {
            self.relatch(safe)
        }
    }

    /// The run's period `period` as the protection measures it.
    fn measure(&self, period: u64) -> Measured {
        self.measured(period, &self.plant.state(), &self.plant.sample())
    }

    /// The same from the plant's state and sample of now.
    fn measured(&self, period: u64, state: &PlantState, sample: &SensorSample) -> Measured {
        Measured {
            period,
            i_a_a: sample.i_a_a,
            i_b_a: sample.i_b_a,
            speed_rpm: pmsm_core::units::rad_s_to_rpm(state.omega_m_rad_s),
            dc_bus_v: self.measured_dc_bus_v(period),
        }
    }

    /// The DC bus the drive measures (an injected excursion, or the
    /// plant's bus).
    fn measured_dc_bus_v(&self, period: u64) -> f64 {
        self.protection
            .injection()
            .dc_bus_v(period, self.cfg.plant.dc_bus_v)
    }

    /// Replaces the latched command without advancing (lockstep trip).
    fn relatch(&mut self, next: InverterCommand) -> Result<(), EmuError> {
        self.plant
            .try_advance_inverter(0.0, next)
            .map_err(|e| self.plant_failed(e))
    }

    /// Free-running: advance the plant from its clock time to `now_ns` with
    /// the latched command (and its expiry stages), then latch `next`. A
    /// `now_ns` before the plant's time advances nothing.
    fn advance_to(&mut self, now_ns: u64, next: InverterCommand) -> Result<(), EmuError> {
        let dt_s = match self.run.plant_at_ns {
            Some(at) => now_ns.saturating_sub(at) as f64 * 1e-9,
            None => 0.0,
        };
        let dt_s = if dt_s > MAX_ADVANCE_S {
            self.stats.resyncs += 1;
            MAX_ADVANCE_S
        } else {
            dt_s
        };
        self.schedule_pending_load(dt_s);
        match self.expiry.advance(&mut self.plant, dt_s, next) {
            Ok(Expiry::None) => {}
            Ok(Expiry::ZeroVector) => self.stats.vector_expiries += 1,
            Ok(Expiry::GatesOff) => {
                self.stats.vector_expiries += 1;
                self.stats.gates_off_expiries += 1;
            }
            Err(e) => return Err(self.plant_failed(e)),
        }
        // A frame served at its arrival may come after housekeeping that
        // ran later: the plant's time never goes back.
        self.run.plant_at_ns = Some(self.run.plant_at_ns.map_or(now_ns, |at| at.max(now_ns)));
        Ok(())
    }

    /// A LoadCommand received since the last Command acts its instant
    /// after the end of the advance about to run (the boundary of this
    /// Command): scheduled on the plant clock in integer picoseconds, where
    /// the offline runner's `LoadEvent` at the same instant lands, so the
    /// plant splits its integration at the very same picosecond.
    fn schedule_pending_load(&mut self, dt_s: f64) {
        let Some(l) = self.run.pending_load.take() else {
            return;
        };
        let torque_nm = if l.enable { l.torque_target_nm() } else { 0.0 };
        let rise_time_s = f64::from(l.rise_time_ms) * 1e-3;
        let at_ps = time_s_to_ps(dt_s).and_then(|dt_ps| {
            self.plant
                .time_ps()
                .checked_add(dt_ps)?
                .checked_add(u64::from(l.instant.ns()) * 1_000)
        });
        let scheduled = match at_ps {
            Some(at_ps) => self
                .plant
                .load_stand()
                .schedule_at_ps(at_ps, torque_nm, rise_time_s),
            None => Err(LoadError::Time(self.plant.time_s() + dt_s)),
        };
        match scheduled {
            Ok(()) => {
                self.last_load_sequence = l.sequence;
                self.run.load_refused = false;
            }
            Err(_) => {
                self.stats.load_commands_refused += 1;
                self.run.load_refused = true;
            }
        }
    }

    fn on_command(
        &mut self,
        c: Command,
        now_ns: u64,
        send: &mut SendFrame<'_>,
    ) -> Result<(), EmuError> {
        self.stats.commands += 1;
        if !self.accept_command(&c, now_ns)? {
            return Ok(());
        }
        self.run.consecutive_invalid = 0;
        if c.fault_reset && self.protection.tripped() {
            self.stats.fault_resets += 1;
            let now = self.measure(self.run.commands);
            self.protection.reset(&now);
        }
        // Enable alone clears nothing: a latched fault keeps the safe state.
        self.run.enabled = c.enable && !self.protection.tripped();
        let next = if self.run.enabled {
            InverterCommand::Vector(c.vector)
        } else if self.protection.tripped() {
            self.protection.safe_command()
        } else {
            InverterCommand::GatesOff
        };
        match self.cfg.mode {
            EmuMode::Lockstep => {
                let dt_s = if self.run.commands == 0 {
                    0.0
                } else {
                    SAMPLE_PERIOD_S
                };
                self.schedule_pending_load(dt_s);
                if dt_s > 0.0 {
                    self.plant
                        .try_advance_inverter(SAMPLE_PERIOD_S, next)
                        .map_err(|e| self.plant_failed(e))?;
                } else {
                    self.relatch(next)?;
                }
            }
            EmuMode::FreeRunning => {
                self.run.epoch_ns.get_or_insert(now_ns);
                self.advance_to(now_ns, next)?;
                self.run.last_valid_ns = Some(now_ns);
            }
        }
        // The protection checks what this Command's advance led to: a trip
        // acts from this instant (within the period it occurred in).
        let period = self.run.commands;
        self.run.commands += 1;
        // The state and sample after the advance serve the protection, the
        // Feedback and the trace row alike (each costs a rotation of the
        // plant's currents): taken again only if a trip moved the plant.
        let mut state = self.plant.state();
        let (sample, mut raw) = self.plant.sample_with_raw();
        let measured = self.measured(period, &state, &sample);
        if !self.protection.check(&measured).is_empty() {
            self.stats.protection_trips += 1;
            self.latch_safe(now_ns)?;
            state = self.plant.state();
            raw = self.plant.sample_with_raw().1;
        }
        let next = if self.run.enabled {
            next
        } else {
            self.plant.latched_command()
        };

        // The wire has no code for "gates off": a disabled drive reports V0
        // with enabled = 0.
        let fb = Feedback::from_raw(
            &raw,
            next.vector().unwrap_or(VoltageVector::V0),
            self.run.enabled,
            // Latched faults only (bad frame and sequence gap are events).
            self.protection.tripped(),
            c.sequence,
        );
        self.emit(Frame::Feedback(fb), send);
        self.recorder.record(c.sequence, &state);
        if self.cfg.mode == EmuMode::Lockstep {
            // Slow frames on the period count: deterministic, after the
            // period's Feedback.
            self.slow_frames(self.run.commands - 1, send);
        }
        Ok(())
    }

    /// Sends the slow frame due in period `tick`, if any.
    fn slow_frames(&mut self, tick: u64, send: &mut SendFrame<'_>) {
        match self.slow_frames.due(tick) {
            Some(SlowFrame::Status) => self.send_status(send),
            Some(SlowFrame::LoadFeedback) => self.send_load_feedback(send),
            Some(SlowFrame::Heartbeat) => {
                let state = if self.run.enabled {
                    NodeState::Operational
                } else {
                    NodeState::PreOperational
                };
                self.send_heartbeat(state, send);
            }
            None => {}
        }
    }

    fn send_status(&mut self, send: &mut SendFrame<'_>) {
        let status = DriveStatus {
            dc_bus_raw: dc_bus_to_raw(self.measured_dc_bus_v(self.run.commands.saturating_sub(1))),
            faults: self.run.faults.union(self.protection.latched()),
            state: if self.run.enabled {
                DriveState::Enabled
            } else {
                DriveState::Safe
            },
            watchdog_trips: self.watchdog_trips,
            bad_frames: self.bad_frames_reported,
            sequence: self.status_sequence,
        };
        self.status_sequence = self.status_sequence.wrapping_add(1);
        self.emit(Frame::DriveStatus(status), send);
        // Event bits are latched until reported once; the trips stay
        // latched until a fault reset finds their cause gone.
        self.run.faults.remove(FaultFlags::BAD_FRAME);
        self.run.faults.remove(FaultFlags::SEQUENCE_GAP);
    }

    fn send_load_feedback(&mut self, send: &mut SendFrame<'_>) {
        let stand = self.plant.load_stand_ref();
        let commanded = stand.commanded_torque_nm();
        let target = stand.target_torque_nm();
        let state = if self.run.load_refused {
            LoadState::Fault
        } else if commanded != target {
            LoadState::Ramping
        } else if target == 0.0 {
            LoadState::Off
        } else {
            LoadState::Holding
        };
        let fb = LoadFeedback {
            torque_measured_raw: torque_to_raw(stand.measured_torque_nm()),
            torque_target_raw: torque_to_raw(target),
            state,
            sequence: self.last_load_sequence,
        };
        self.emit(Frame::LoadFeedback(fb), send);
    }

    fn send_heartbeat(&mut self, state: NodeState, send: &mut SendFrame<'_>) {
        // Never "no error" while a fault is latched.
        let hb = Heartbeat {
            state,
            counter: self.heartbeat_counter,
            run_id: self.run_id,
            faults: self.protection.latched(),
        };
        // Counter 0 is the boot-up on start's alone: the wrap skips it.
        self.heartbeat_counter = self.heartbeat_counter.wrapping_add(1).max(1);
        self.emit(Frame::Heartbeat(hb), send);
    }

    /// The boot-up a node sends when it starts (CANopen): a heartbeat
    /// "boot-up" with counter 0, the one heartbeat that carries 0. A
    /// controller already running knows from it that the drive lost its
    /// state and announces itself (its boot-up opens a run). [`Emulator::run`]
    /// sends it when it starts free-running; a lockstep drive is slaved to
    /// the controller's handshake and sends it only when told to.
    pub fn announce(&mut self, send: &mut SendFrame<'_>) {
        let hb = Heartbeat {
            state: NodeState::BootUp,
            counter: 0,
            // No run is open: the controller's next boot-up names one.
            run_id: 0,
            faults: self.protection.latched(),
        };
        self.emit(Frame::Heartbeat(hb), send);
    }

    fn on_controller_heartbeat(
        &mut self,
        h: Heartbeat,
        send: &mut SendFrame<'_>,
    ) -> Result<Event, EmuError> {
        match h.state {
            NodeState::BootUp if self.run.booted && h.run_id == self.run_id => {
                // The open run's own boot-up again (a resend whose answer
                // crossed it, or a replay): answered, nothing reset.
                self.stats.repeated_boot_ups += 1;
                self.send_status(send);
                self.send_heartbeat(NodeState::BootUp, send);
                Ok(Event::None)
            }
            NodeState::BootUp => {
                // A new run: fresh plant and counters; status first, so the
                // controller knows the DC bus before its first period. A
                // run still open is cut short here (saved with the next).
                if self.run.commands > 0 {
                    self.finish_run(false);
                }
                self.reset_run()?;
                self.run.booted = true;
                self.run_id = h.run_id;
                self.send_status(send);
                self.send_heartbeat(NodeState::BootUp, send);
                Ok(Event::None)
            }
            NodeState::Stopped if h.run_id != self.run_id => {
                // Not the end of this run (another run's, a stale or a
                // forged one): counted, and the run goes on.
                self.stats.foreign_stops += 1;
                Ok(Event::None)
            }
            NodeState::Stopped if !self.run.booted => {
                // The run has ended already: the controller did not hear
                // the acknowledgement; it is given again once saved.
                self.stats.repeated_stops += 1;
                Ok(Event::RunEnded)
            }
            NodeState::Stopped => {
                // The controller ended its run: gates off, trace out.
                self.run.enabled = false;
                self.relatch(InverterCommand::GatesOff)?;
                self.finish_run(true);
                self.reset_run()?;
                Ok(Event::RunEnded)
            }
            NodeState::Operational | NodeState::PreOperational => Ok(Event::None),
        }
    }

    /// After the caller saved the trace of an ended run: tell the
    /// controller (heartbeat "stopped", with the run's id).
    pub fn acknowledge_stop(&mut self, send: &mut SendFrame<'_>) {
        self.send_heartbeat(NodeState::Stopped, send);
    }

    /// Files the present run; `ended`: by the controller's "stopped".
    fn finish_run(&mut self, ended: bool) {
        if self.run.commands == 0 && self.recorder.is_empty() {
            return;
        }
        // Fewer than 2^32 runs fit in memory, each with its trace.
        let index = u32::try_from(self.runs.len()).unwrap_or(u32::MAX);
        let mut run = self.recorder.take_run(index);
        run.run_id = self.run_id;
        run.ended = ended;
        self.stats.trace_dropped += run.dropped;
        self.runs.push(run);
        self.stats.runs_finished += 1;
        self.run.commands = 0;
    }

    fn reset_run(&mut self) -> Result<(), EmuError> {
        // The config was validated at construction.
        self.plant = Plant::try_new(self.cfg.plant).map_err(EmuError::Plant)?;
        self.stats.runs_started += 1;
        self.run = RunState::new();
        self.protection = Protection::new(self.cfg.protection, self.cfg.inject);
        self.slow_frames.restart();
        // Disabled until the first Command: gates off (at rest, with no
        // current, the same motion as V0).
        self.relatch(InverterCommand::GatesOff)
    }

    /// Free-running housekeeping at `now_ns`, called whenever the emulator
    /// wakes: the watchdog, and the slow frames on the wall clock. An error
    /// is a plant that refused to advance, as for [`Emulator::handle_frame`].
    pub fn tick(&mut self, now_ns: u64, send: &mut SendFrame<'_>) -> Result<(), EmuError> {
        if self.cfg.mode != EmuMode::FreeRunning {
            return Ok(());
        }
        let period_ns = (SAMPLE_PERIOD_S * 1e9) as u64;
        if let Some(last) = self.run.last_valid_ns {
            let silent = now_ns.saturating_sub(last);
            if !self.protection.watchdog_tripped()
                && silent > u64::from(self.cfg.watchdog_periods) * period_ns
            {
                self.trip(now_ns)?;
            } else if self.protection.tripped()
                && self
                    .run
                    .plant_at_ns
                    .is_some_and(|at| now_ns.saturating_sub(at) >= period_ns)
            {
                // Tripped: the motor coasts (or brakes) in real time.
                let safe = self.protection.safe_command();
                self.advance_to(now_ns, safe)?;
            }
        }
        let epoch = *self.run.epoch_ns.get_or_insert(now_ns);
        let p = now_ns.saturating_sub(epoch) / period_ns;
        self.slow_frames(p, send);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(seq: u8) -> RawFrame {
        Frame::Command(Command::new(VoltageVector::V2, true, seq)).encode(EmuConfig::default().node)
    }

    /// A free-running drive the controller's boot-up has opened run 1 on.
    fn free_running_in_a_run() -> Emulator {
        let mut e = Emulator::new(EmuConfig {
            mode: EmuMode::FreeRunning,
            ..EmuConfig::default()
        })
        .unwrap();
        let boot = Frame::Heartbeat(Heartbeat {
            state: NodeState::BootUp,
            counter: 0,
            run_id: 1,
            faults: FaultFlags::NONE,
        })
        .encode(NodeId::CONTROLLER);
        e.handle_frame(&boot, 0, &mut |_: &RawFrame| true).unwrap();
        e
    }

    /// Free-running, frames are served at their arrival, which may be
    /// before housekeeping that ran later: such a frame advances nothing,
    /// and the next advance starts where the plant is, not at the stamp.
    #[test]
    fn an_arrival_before_the_plant_time_advances_nothing() {
        let mut e = free_running_in_a_run();
        let mut send = |_: &RawFrame| true;
        let period_ns = 50_000;
        e.handle_frame(&command(0), 10 * period_ns, &mut send)
            .unwrap();
        e.handle_frame(&command(1), 12 * period_ns, &mut send)
            .unwrap();
        let at_s = e.plant().time_s();
        assert!((at_s - 2.0 * SAMPLE_PERIOD_S).abs() < 1e-12, "{at_s}");
        // Stamped before the last advance ended: no time passes.
        e.handle_frame(&command(2), 11 * period_ns, &mut send)
            .unwrap();
        assert_eq!(e.plant().time_s(), at_s);
        // The next one advances from the plant's time (12 periods), once.
        e.handle_frame(&command(3), 13 * period_ns, &mut send)
            .unwrap();
        let after_s = e.plant().time_s();
        assert!((after_s - 3.0 * SAMPLE_PERIOD_S).abs() < 1e-12, "{after_s}");
        assert_eq!(e.stats().commands, 4);
    }

    #[test]
    fn a_plant_that_cannot_advance_fails_the_frame_and_is_counted() {
        let mut e = free_running_in_a_run();
        let mut send = |_: &RawFrame| true;
        e.handle_frame(&command(0), 0, &mut send).unwrap();
        // A lifetime the configuration would refuse makes the plant refuse
        // the expiry's first stage, as its clock at its end would.
        e.expiry = VectorExpiry::from_periods(f64::NAN, 0.0);
        let period_ns = 50_000;
        let err = e.handle_frame(&command(1), 3 * period_ns, &mut send);
        assert!(matches!(err, Err(EmuError::PlantAdvance { .. })), "{err:?}");
        assert_eq!(e.stats().plant_errors, 1);
        assert!(matches!(
            e.tick(10_000 * period_ns, &mut send),
            Err(EmuError::PlantAdvance { .. })
        ));
        assert_eq!(e.stats().plant_errors, 2);
    }
}
