//! The drive and load stand behind the protocol: one [`Emulator`] handles
//! the frames addressed to its node and answers them. Everything it sends
//! goes through a caller's `send` callback, so the same code runs on any
//! bus and in unit tests.
//!
//! Per Command k (the period's SYNC, docs/protocol.md): (1) advance the
//! plant to "now" with the vector latched by Command k-1 (lockstep: exactly
//! one period; free-running: the wall-clock time since the last advance),
//! (2) latch Command k's vector (the gates off when disabled or tripped),
//! (3) sample, answer Feedback k, record the true state. A LoadCommand takes
//! effect at the boundary the next Command's advance ends at.
//!
//! Every "no decision" case blocks the gate pulses (pulse inhibit) rather
//! than applying V0: V0 is an active short circuit that brakes a spinning
//! motor with ~0.8 N m at 1000 rpm (Table 1), while with the gates off the
//! current dies in a fraction of a millisecond and the motor coasts on
//! friction and load (below the speed where the line-to-line back-EMF
//! reaches the bus; `pmsm_plant::inverter`). Free-running, a Command's
//! vector expires in stages: the vector for `vector_lifetime_periods`, V0
//! for `zero_vector_grace_periods` (none by default), then the gates off
//! until the next valid Command.

use crate::config::{EmuConfig, EmuMode};
use crate::error::EmuError;
use crate::trace::{EmuRun, TruePoint};
use pmsm_core::scaling::{dc_bus_to_raw, torque_to_raw};
use pmsm_core::units::rad_s_to_rpm;
use pmsm_core::{VoltageVector, SAMPLE_PERIOD_S};
use pmsm_plant::{InverterCommand, LoadEvent as PlantLoad, Plant, MAX_ADVANCE_S};

/// Free-running: how long a Command's vector acts without a newer Command,
/// by default, in periods (one period plus 25 % for a late SYNC); then V0.
pub const VECTOR_LIFETIME_PERIODS: f64 = 1.25;
/// Free-running: how long the drive applies V0 after a vector expired, by
/// default, in periods; then the gates go off. None: at speed V0 brakes
/// while the gates off let the motor coast, and the controller restarts
/// its flux observer after a gap either way (docs/protocol.md has the
/// measurements behind the choice).
pub const ZERO_VECTOR_GRACE_PERIODS: f64 = 0.0;
use pmsm_protocol::{
    Command, DriveState, DriveStatus, FaultFlags, Feedback, Frame, Function, Heartbeat,
    LoadCommand, LoadFeedback, LoadState, NodeId, NodeState, RawFrame, SequenceTracker,
};

/// Counters of an emulator since it was built.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmuStats {
    pub commands: u64,
    /// Frames to this node that failed to decode (counted, ignored).
    pub bad_frames: u64,
    /// Frames not addressed to this node, or of functions a drive ignores.
    pub ignored_frames: u64,
    /// Commands that arrived out of sequence.
    pub sequence_gaps: u64,
    pub watchdog_trips: u64,
    pub load_commands: u64,
    /// LoadCommands the stand refused (beyond its rating).
    pub load_commands_refused: u64,
    pub runs_started: u64,
    pub runs_finished: u64,
    pub frames_sent: u64,
    /// Sends the bus refused (queue full).
    pub send_failures: u64,
    /// Free-running advances longer than the plant takes in one call
    /// (a stall of over 1 s): the gap was cut to 1 s.
    pub resyncs: u64,
    /// Free-running: Commands found queued behind a newer one and skipped
    /// (the drive acts on the newest SYNC, like a CAN mailbox that a new
    /// frame overwrites; an old one would apply a stale vector late).
    pub stale_commands: u64,
    /// Trace rows not recorded (trace full).
    pub trace_dropped: u64,
    /// Free-running: periods where no new Command came within
    /// `EmuConfig::vector_lifetime_periods`, so the drive fell back to V0.
    pub vector_expiries: u64,
    /// Free-running: of those, the ones where no Command came within the
    /// further `EmuConfig::zero_vector_grace_periods` either, so the drive
    /// put its gates off.
    pub gates_off_expiries: u64,
}

/// The emulated drive n and its load stand.
pub struct Emulator {
    cfg: EmuConfig,
    plant: Plant,
    /// Commands handled in the present run.
    run_commands: u64,
    /// Following commands (enable = 1 and not tripped).
    enabled: bool,
    tripped: bool,
    faults: FaultFlags,
    watchdog_trips: u16,
    bad_frames_reported: u16,
    tracker: SequenceTracker,
    consecutive_invalid: u32,
    pending_load: Option<LoadCommand>,
    last_load_sequence: u8,
    load_refused: bool,
    heartbeat_counter: u32,
    /// Free-running: CLOCK time (ns) the plant is at, and of the last valid
    /// Command.
    plant_at_ns: Option<u64>,
    last_valid_ns: Option<u64>,
    /// Free-running: next slow-frame ticks, in periods since `epoch_ns`.
    epoch_ns: Option<u64>,
    next_status_tick: u64,
    next_load_tick: u64,
    next_heartbeat_tick: u64,
    /// The period that carried the last slow frame (one per period).
    slow_frame_tick: Option<u64>,
    trace: Vec<TruePoint>,
    trace_dropped: u64,
    runs: Vec<EmuRun>,
    stats: EmuStats,
}

/// What a frame asked of the caller beyond the frames sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    None,
    /// A run ended (controller heartbeat "stopped"); the caller writes the
    /// trace, then calls [`Emulator::acknowledge_stop`].
    RunEnded,
}

impl Emulator {
    pub fn new(cfg: EmuConfig) -> Result<Emulator, EmuError> {
        cfg.validate()?;
        let mut plant = Plant::try_new(cfg.plant).map_err(EmuError::Plant)?;
        // Disabled until the first Command: gates off.
        plant
            .try_advance_inverter(0.0, InverterCommand::GatesOff)
            .map_err(EmuError::Plant)?;
        Ok(Emulator {
            trace: Vec::with_capacity(cfg.trace_capacity),
            plant,
            cfg,
            run_commands: 0,
            enabled: false,
            tripped: false,
            faults: FaultFlags::NONE,
            watchdog_trips: 0,
            bad_frames_reported: 0,
            tracker: SequenceTracker::new(),
            consecutive_invalid: 0,
            pending_load: None,
            last_load_sequence: 0,
            load_refused: false,
            heartbeat_counter: 0,
            plant_at_ns: None,
            last_valid_ns: None,
            epoch_ns: None,
            next_status_tick: 0,
            next_load_tick: 0,
            next_heartbeat_tick: 0,
            slow_frame_tick: None,
            trace_dropped: 0,
            runs: Vec::new(),
            stats: EmuStats::default(),
        })
    }

    pub fn config(&self) -> &EmuConfig {
        &self.cfg
    }

    pub fn stats(&self) -> EmuStats {
        EmuStats {
            trace_dropped: self.stats.trace_dropped + self.trace_dropped,
            ..self.stats
        }
    }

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

    /// Closes the present run, if it has any Command, as if the controller
    /// had said "stopped".
    pub fn finish(&mut self) {
        self.finish_run();
    }

    /// Frames this emulator wants: its Commands and LoadCommands, and the
    /// controller's heartbeat.
    pub fn rx_filters(&self) -> [pmsm_bus::IdFilter; 3] {
        let n = self.cfg.node;
        let f = pmsm_protocol::drive_rx_filters(n);
        let load = pmsm_protocol::can_id(Function::LoadCommand, n);
        [
            pmsm_bus::IdFilter {
                id: f[0].id,
                mask: f[0].mask,
            },
            pmsm_bus::IdFilter {
                id: f[1].id,
                mask: f[1].mask,
            },
            pmsm_bus::IdFilter::exact(load),
        ]
    }

    fn emit(&mut self, frame: Frame, node: NodeId, send: &mut dyn FnMut(&RawFrame) -> bool) {
        if send(&frame.encode(node)) {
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

    /// Handles one received frame at CLOCK_MONOTONIC time `now_ns`.
    pub fn handle_frame(
        &mut self,
        raw: &RawFrame,
        now_ns: u64,
        send: &mut dyn FnMut(&RawFrame) -> bool,
    ) -> Event {
        let ours = NodeId::of_id(raw.id) == self.cfg.node;
        let function = Function::of_id(raw.id);
        match Frame::decode(raw) {
            Ok((node, Frame::Command(c))) if node == self.cfg.node => {
                self.on_command(c, now_ns, send);
                Event::None
            }
            Ok((node, Frame::LoadCommand(l))) if node == self.cfg.node => {
                self.stats.load_commands += 1;
                self.pending_load = Some(l);
                Event::None
            }
            Ok((NodeId::CONTROLLER, Frame::Heartbeat(h))) => self.on_controller_heartbeat(h, send),
            Ok(_) => {
                self.stats.ignored_frames += 1;
                Event::None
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
                    self.on_bad_frame(function == Some(Function::Command), now_ns);
                } else {
                    self.stats.ignored_frames += 1;
                }
                Event::None
            }
        }
    }

    fn on_bad_frame(&mut self, was_command: bool, now_ns: u64) {
        self.stats.bad_frames += 1;
        self.bad_frames_reported = self.bad_frames_reported.saturating_add(1);
        self.faults.insert(FaultFlags::BAD_FRAME);
        // Lockstep has no wall clock: a Command that fails to decode is a
        // period without a valid Command.
        if was_command && self.cfg.mode == EmuMode::Lockstep {
            self.consecutive_invalid += 1;
            if self.consecutive_invalid >= self.cfg.watchdog_periods && !self.tripped {
                self.trip(now_ns);
            }
        }
    }

    fn trip(&mut self, now_ns: u64) {
        if self.cfg.mode == EmuMode::FreeRunning {
            // The old vector and its expiry stages acted until now; the
            // gates are off from here on.
            self.advance_to(now_ns, InverterCommand::GatesOff);
        } else {
            self.relatch(InverterCommand::GatesOff);
        }
        self.tripped = true;
        self.enabled = false;
        self.faults.insert(FaultFlags::WATCHDOG);
        self.watchdog_trips = self.watchdog_trips.saturating_add(1);
        self.stats.watchdog_trips += 1;
    }

    /// Replaces the latched command without advancing (lockstep trip).
    fn relatch(&mut self, next: InverterCommand) {
        let _ = self.plant.try_advance_inverter(0.0, next);
    }

    /// Free-running: advance the plant from its clock time to `now_ns` with
    /// the latched command (and its expiry stages), then latch `next`.
    fn advance_to(&mut self, now_ns: u64, next: InverterCommand) {
        let dt_s = match self.plant_at_ns {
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
        // A Command's vector is good for one PWM period (plus a tolerance for
        // a late SYNC): a drive that hears nothing new applies the zero
        // vector rather than holding an active one, which on a DTC drive
        // would drive a DC current through the winding until the watchdog.
        // After its zero-vector grace (none by default: at speed V0 brakes,
        // docs/protocol.md) the drive blocks its gates.
        let lifetime_s = self.cfg.vector_lifetime_periods * SAMPLE_PERIOD_S;
        let grace_s = self.cfg.zero_vector_grace_periods * SAMPLE_PERIOD_S;
        let expires = !self.plant.latched_command().is_gates_off() && dt_s > lifetime_s;
        if expires {
            self.stats.vector_expiries += 1;
            let zero_s = (dt_s - lifetime_s).min(grace_s);
            // Below the plant clock's 1 ps there is no gates-off stage.
            let off_s = dt_s - lifetime_s - zero_s;
            let _ = self.plant.try_advance(lifetime_s, VoltageVector::V0);
            if off_s >= 1e-12 {
                self.stats.gates_off_expiries += 1;
                let _ = self
                    .plant
                    .try_advance_inverter(zero_s, InverterCommand::GatesOff);
                let _ = self.plant.try_advance_inverter(off_s, next);
            } else {
                let _ = self.plant.try_advance_inverter(dt_s - lifetime_s, next);
            }
        } else {
            let _ = self.plant.try_advance_inverter(dt_s, next);
        }
        self.plant_at_ns = Some(now_ns);
    }

    /// A LoadCommand received since the last Command acts from the end of
    /// the advance about to run (the boundary of this Command).
    fn schedule_pending_load(&mut self, dt_s: f64) {
        let Some(l) = self.pending_load.take() else {
            return;
        };
        let at_s = self.plant.time_s() + dt_s;
        let torque_nm = if l.enable { l.torque_target_nm() } else { 0.0 };
        let cmd = if l.rise_time_ms == 0 {
            PlantLoad::Step { at_s, torque_nm }
        } else {
            PlantLoad::Ramp {
                at_s,
                torque_nm,
                rise_time_s: f64::from(l.rise_time_ms) * 1e-3,
            }
        };
        match self.plant.load_stand().schedule(cmd) {
            Ok(()) => {
                self.last_load_sequence = l.sequence;
                self.load_refused = false;
            }
            Err(_) => {
                self.stats.load_commands_refused += 1;
                self.load_refused = true;
            }
        }
    }

    fn on_command(&mut self, c: Command, now_ns: u64, send: &mut dyn FnMut(&RawFrame) -> bool) {
        self.stats.commands += 1;
        self.consecutive_invalid = 0;
        if self.tracker.observe(c.sequence).is_err() {
            self.stats.sequence_gaps += 1;
            self.faults.insert(FaultFlags::SEQUENCE_GAP);
        }
        if c.enable && self.tripped {
            self.tripped = false;
            self.faults.remove(FaultFlags::WATCHDOG);
        }
        self.enabled = c.enable && !self.tripped;
        let next = if self.enabled {
            InverterCommand::Vector(c.vector)
        } else {
            InverterCommand::GatesOff
        };
        match self.cfg.mode {
            EmuMode::Lockstep => {
                let dt_s = if self.run_commands == 0 {
                    0.0
                } else {
                    SAMPLE_PERIOD_S
                };
                self.schedule_pending_load(dt_s);
                if dt_s > 0.0 {
                    self.plant.advance_period_inverter(next);
                } else {
                    self.relatch(next);
                }
            }
            EmuMode::FreeRunning => {
                self.epoch_ns.get_or_insert(now_ns);
                self.advance_to(now_ns, next);
                self.last_valid_ns = Some(now_ns);
            }
        }
        self.run_commands += 1;

        let sample = self.plant.sample();
        // The wire has no code for "gates off": a disabled drive reports V0
        // with enabled = 0.
        let fb = Feedback::from_sample(
            &sample,
            next.vector().unwrap_or(VoltageVector::V0),
            self.enabled,
            !self.faults.is_empty(),
            c.sequence,
        );
        self.emit(Frame::Feedback(fb), self.cfg.node, send);
        self.record(c.sequence);
        if self.cfg.mode == EmuMode::Lockstep {
            // Slow frames on the period count: deterministic, after the
            // period's Feedback.
            self.slow_frames(self.run_commands - 1, send);
        }
    }

    fn record(&mut self, sequence: u8) {
        if self.cfg.trace_capacity == 0 {
            return;
        }
        if self.trace.len() == self.trace.capacity() {
            self.trace_dropped += 1;
            return;
        }
        let s = self.plant.state();
        self.trace.push(TruePoint {
            sequence,
            time_s: s.time_s,
            speed_rpm: rad_s_to_rpm(s.omega_m_rad_s),
            torque_em_nm: s.torque_em_nm,
            load_torque_nm: s.load_torque_nm,
            flux_wb: s.psi_s_wb,
        });
    }

    /// Sends a slow frame whose time has come; `tick` counts periods. At
    /// most one per period, besides the Feedback: when several are due the
    /// others wait for the next periods (status first, then load, then
    /// heartbeat), so that no period carries a burst (on a real bus, and in
    /// the drive's own time budget: under emulation one send costs several
    /// microseconds of the 50). Each interval restarts from the period its
    /// frame went out, so colliding intervals drift apart and stay apart.
    fn slow_frames(&mut self, tick: u64, send: &mut dyn FnMut(&RawFrame) -> bool) {
        if self.slow_frame_tick == Some(tick) {
            return;
        }
        if tick >= self.next_status_tick {
            self.slow_frame_tick = Some(tick);
            self.next_status_tick = tick + u64::from(self.cfg.status_every_periods);
            self.send_status(send);
        } else if tick >= self.next_load_tick {
            self.slow_frame_tick = Some(tick);
            self.next_load_tick = tick + u64::from(self.cfg.load_feedback_every_periods);
            self.send_load_feedback(send);
        } else if tick >= self.next_heartbeat_tick {
            self.slow_frame_tick = Some(tick);
            self.next_heartbeat_tick = tick + u64::from(self.cfg.heartbeat_every_periods);
            let state = if self.enabled {
                NodeState::Operational
            } else {
                NodeState::PreOperational
            };
            self.send_heartbeat(state, send);
        }
    }

    fn send_status(&mut self, send: &mut dyn FnMut(&RawFrame) -> bool) {
        let status = DriveStatus {
            dc_bus_raw: dc_bus_to_raw(self.cfg.plant.dc_bus_v),
            faults: self.faults,
            state: if self.enabled {
                DriveState::Enabled
            } else {
                DriveState::Safe
            },
            watchdog_trips: self.watchdog_trips,
            bad_frames: self.bad_frames_reported,
        };
        self.emit(Frame::DriveStatus(status), self.cfg.node, send);
        // Event bits are latched until reported once; the watchdog bit
        // stays until Commands resume with enable.
        self.faults.remove(FaultFlags::BAD_FRAME);
        self.faults.remove(FaultFlags::SEQUENCE_GAP);
    }

    fn send_load_feedback(&mut self, send: &mut dyn FnMut(&RawFrame) -> bool) {
        let stand = self.plant.load_stand_ref();
        let commanded = stand.commanded_torque_nm();
        let target = stand.target_torque_nm();
        let state = if self.load_refused {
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
        self.emit(Frame::LoadFeedback(fb), self.cfg.node, send);
    }

    fn send_heartbeat(&mut self, state: NodeState, send: &mut dyn FnMut(&RawFrame) -> bool) {
        let hb = Heartbeat {
            state,
            counter: self.heartbeat_counter,
        };
        self.heartbeat_counter = self.heartbeat_counter.wrapping_add(1);
        self.emit(Frame::Heartbeat(hb), self.cfg.node, send);
    }

    fn on_controller_heartbeat(
        &mut self,
        h: Heartbeat,
        send: &mut dyn FnMut(&RawFrame) -> bool,
    ) -> Event {
        match h.state {
            NodeState::BootUp => {
                // A new run: fresh plant and counters; status first, so the
                // controller knows the DC bus before its first period.
                if self.run_commands > 0 {
                    self.finish_run();
                }
                self.reset_run();
                self.send_status(send);
                self.send_heartbeat(NodeState::BootUp, send);
                Event::None
            }
            NodeState::Stopped => {
                // The controller ended its run: gates off, trace out.
                self.enabled = false;
                self.relatch(InverterCommand::GatesOff);
                if self.run_commands > 0 {
                    self.finish_run();
                    self.reset_run();
                    Event::RunEnded
                } else {
                    self.send_heartbeat(NodeState::Stopped, send);
                    Event::None
                }
            }
            NodeState::Operational | NodeState::PreOperational => Event::None,
        }
    }

    /// After the caller saved the trace of an ended run: tell the
    /// controller (heartbeat "stopped").
    pub fn acknowledge_stop(&mut self, send: &mut dyn FnMut(&RawFrame) -> bool) {
        self.send_heartbeat(NodeState::Stopped, send);
    }

    fn finish_run(&mut self) {
        if self.run_commands == 0 && self.trace.is_empty() {
            return;
        }
        let points =
            std::mem::replace(&mut self.trace, Vec::with_capacity(self.cfg.trace_capacity));
        self.runs.push(EmuRun {
            index: self.runs.len() as u32,
            points,
            dropped: self.trace_dropped,
        });
        self.stats.trace_dropped += self.trace_dropped;
        self.trace_dropped = 0;
        self.stats.runs_finished += 1;
        self.run_commands = 0;
    }

    fn reset_run(&mut self) {
        // The config was validated at construction: try_new cannot fail.
        if let Ok(p) = Plant::try_new(self.cfg.plant) {
            self.plant = p;
        }
        self.stats.runs_started += 1;
        self.run_commands = 0;
        self.enabled = false;
        self.tripped = false;
        self.faults = FaultFlags::NONE;
        self.tracker = SequenceTracker::new();
        self.consecutive_invalid = 0;
        self.pending_load = None;
        self.load_refused = false;
        self.plant_at_ns = None;
        self.last_valid_ns = None;
        self.epoch_ns = None;
        self.next_status_tick = 0;
        self.next_load_tick = 0;
        self.next_heartbeat_tick = 0;
        self.slow_frame_tick = None;
        // Disabled until the first Command: gates off (at rest, with no
        // current, the same motion as V0).
        self.relatch(InverterCommand::GatesOff);
    }

    /// Free-running housekeeping at `now_ns`, called whenever the emulator
    /// wakes: the watchdog, and the slow frames on the wall clock.
    pub fn tick(&mut self, now_ns: u64, send: &mut dyn FnMut(&RawFrame) -> bool) {
        if self.cfg.mode != EmuMode::FreeRunning {
            return;
        }
        let period_ns = (SAMPLE_PERIOD_S * 1e9) as u64;
        if let Some(last) = self.last_valid_ns {
            let silent = now_ns.saturating_sub(last);
            if !self.tripped && silent > u64::from(self.cfg.watchdog_periods) * period_ns {
                self.trip(now_ns);
            } else if self.tripped
                && self
                    .plant_at_ns
                    .is_some_and(|at| now_ns.saturating_sub(at) >= period_ns)
            {
                // Tripped: the motor coasts in real time, gates off.
                self.advance_to(now_ns, InverterCommand::GatesOff);
            }
        }
        let epoch = *self.epoch_ns.get_or_insert(now_ns);
        let p = now_ns.saturating_sub(epoch) / period_ns;
        self.slow_frames(p, send);
    }
}
