//! The closed loop through the whole HIL path: the real-time loop of
//! `pmsm-rt` (lockstep) against the emulated drive of `pmsm-emu`, in this
//! process (`sim`: the drive served inline on the loop's own thread, or on
//! a thread of its own) or over a SocketCAN interface where a separate
//! `pmsm-emu --mode lockstep` process serves.
//!
//! The emulator owns the plant, so the true signals of the trace come from
//! it; the torque reference comes from the loop's telemetry. Same frames,
//! same arithmetic as [`crate::offline`]: in this process the trace is bit
//! for bit the offline one, whichever thread serves the drive.
//!
//! With the drive served inline ([`pmsm_emu::InlineBus`]) the loop's Command
//! is handed to the emulator inside the loop's `send` and its Feedback
//! queued for the loop's next receive: no thread waits for another, so a
//! period costs a small multiple of an offline period, not a thread
//! hand-off (docs/performance.md).
//! The loop then runs to its end on its thread and its telemetry (a channel
//! that holds the whole run) is read afterwards: progress is reported per
//! run. A drive on its own thread or process answers across a thread
//! hand-off per period; there the telemetry is read while the loop runs.
//!
//! Actuation delay: the loop follows the drive controller's
//! (`ClosedLoopConfig::drive`). With two samples it steps on Feedback k in
//! period k+1, so a run of N samples takes N+1 periods; the trace keeps
//! the first N (the emulator's extra row is the state at t_N).
//!
//! Each run has a run id (drawn per runner, +1 per run), announced in the
//! loop's boot-up heartbeat; the drive echoes it in its answers, its
//! "stopped" acknowledgement and its trace. A run counts only if the drive
//! acknowledged its end (a "stopped" of another run id does not count)
//! within `ACK_WAIT_BASE + periods * ACK_WAIT_PER_PERIOD`, and its trace
//! carries its run id and one row per period the loop ran: anything else
//! fails the run with an error that says what was missing.
//!
//! Load instants: the load command travels just before Command k and
//! carries its instant within the period (`pmsm_protocol::LoadInstant`,
//! 500 ns/LSB); the drive applies it that long after the boundary t_k, on
//! its plant clock in integer picoseconds, where the offline runner's
//! scheduled step lands. So every instant of the load-instant sweep runs
//! over the bus, bit for bit the offline run; an instant off the frame's
//! grid (or a torque off its 1 mN m grid) is refused, never moved.

use crate::offline::ClosedLoopConfig;
use crate::runner::{progress_stride, ClosedLoopRunner, ControllerKind, RunError};
use crate::scenario::Scenario;
use crate::trace::Trace;
use pmsm_bus::{CanBus, InProcessBus, InProcessConfig, SocketCanBus};
use pmsm_control::{ActuationDelay, DriveController};
use pmsm_core::scaling::{torque_from_raw, torque_to_raw};
use pmsm_core::SAMPLE_PERIOD_S;
use pmsm_emu::{EmuConfig, EmuLimits, EmuMode, EmuRun, Emulator, InlineBus, TruePoint};
use pmsm_plant::time_s_to_ps;
use pmsm_rt::{
    controller_filters, LoadInstant, LoopStats, RtConfig, RtHandle, RtLoop, StopReason,
    TelemetryChannel,
};
use std::num::NonZeroU16;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Where the drive is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HilBus {
    /// The emulated drive of this process served inline on the loop's
    /// thread ([`pmsm_emu::InlineBus`]); with `emu_trace`, the emulator's
    /// true-state trace of every run is appended there after each run, in
    /// the format of `pmsm-emu --trace`.
    Sim {
        /// Where to write the emulator's trace, if anywhere.
        emu_trace: Option<PathBuf>,
    },
    /// The same drive on a thread of its own, across an in-process bus
    /// ([`pmsm_bus::InProcessBus`]): a Command and a Feedback handed
    /// between two threads every period, as to a drive elsewhere. Same
    /// trace as `Sim`, a thread hand-off per period slower.
    SimThreaded {
        /// Where to write the emulator's trace, if anywhere.
        emu_trace: Option<PathBuf>,
    },
    /// A SocketCAN interface; `pmsm-emu --mode lockstep --trace-dir
    /// <trace_dir>` serves it in another process, and after each run the
    /// file of that run (`run-<id>.csv`) is read back and checked: its
    /// run id, its rows against the periods the loop ran.
    SocketCan {
        /// The interface, e.g. `vcan0`.
        ifname: String,
        /// The directory the emulator process writes its run files into.
        trace_dir: PathBuf,
    },
}

/// Everything a HIL run is built from.
#[derive(Debug, Clone)]
pub struct HilConfig {
    /// Plant (for the in-process emulator), drive and gains: the same
    /// settings the offline runner takes.
    pub closed_loop: ClosedLoopConfig,
    /// The loop's settings; mode, period limit and telemetry capacity are
    /// set per run.
    pub rt: RtConfig,
    /// Where the drive is.
    pub bus: HilBus,
}

impl HilConfig {
    /// The paper's settings on `bus`.
    pub fn paper(bus: HilBus) -> HilConfig {
        HilConfig {
            closed_loop: ClosedLoopConfig::paper(),
            rt: RtConfig {
                // A separate emulator process may still be starting (qemu TCG).
                startup_timeout: Duration::from_secs(10),
                // The drive acknowledges the end of a run once the run's
                // trace is on disk: the wait grows with the run's rows
                // (see ACK_WAIT_PER_PERIOD); it ends as soon as the
                // acknowledgement comes.
                shutdown_timeout: ACK_WAIT_BASE,
                shutdown_timeout_per_period: ACK_WAIT_PER_PERIOD,
                // The runner reads every period's telemetry and never the
                // flight recorder, whose ring (2.5 s of periods) would be
                // written whole, page by page, to build each run's loop.
                flight_recorder_periods: 0,
                ..RtConfig::lockstep()
            },
            bus,
        }
    }
}

/// The fixed part of the wait for the drive's acknowledgement of a run's
/// end: a busy host, an fsync.
pub const ACK_WAIT_BASE: Duration = Duration::from_secs(5);

/// The part of that wait per period the run ran (one trace row each): a
/// row is about 100 bytes of CSV; under qemu TCG the emulator wrote about
/// 20 us per row (0.2 s for a run of 12 000 rows), so 100 us leaves five
/// times that. The wait is `ACK_WAIT_BASE + periods * ACK_WAIT_PER_PERIOD`
/// (6.2 s for the paper's 12 000 periods).
pub const ACK_WAIT_PER_PERIOD: Duration = Duration::from_micros(100);

/// What the last run measured about its transport.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HilRunSummary {
    /// Periods the loop ran.
    pub periods: u64,
    /// Periods whose Feedback missed its deadline.
    pub lost_feedback: u64,
    /// Feedbacks that arrived after their period was given up on.
    pub late_feedback: u64,
    /// Frames that failed to decode.
    pub bad_frames: u64,
    /// Wall-clock time of the periodic part, s.
    pub wall_time_s: f64,
    /// Simulated seconds per wall-clock second.
    pub throughput: f64,
    /// Median Command -> Feedback time, ns; `None` where it is not timed:
    /// the drive served inline answers inside the loop's send, and the
    /// loop times no round trip there (`LoopStats::round_trip`).
    pub round_trip_p50_ns: Option<u64>,
}

/// Runs the scenario through the real-time loop and the emulated drive.
#[derive(Debug, Clone)]
pub struct HilRunner {
    config: HilConfig,
    last: Option<HilRunSummary>,
    /// Runs the in-process emulators appended to `emu_trace` so far
    /// (numbered as one emulator process would number them).
    sim_runs_written: u32,
    /// The run id of the next run (never 0): drawn at random when the
    /// runner is built, then +1 per run, so that neither a run of this
    /// runner nor, but by a 1 in 65 535 chance, one of an earlier process
    /// shares it.
    next_run_id: u16,
    /// The telemetry channel of the in-process runs, kept from run to run.
    telemetry: KeptTelemetry,
    /// The last in-process run's true-state rows, handed to the next
    /// run's emulator to record into (its pages are written already).
    spare_points: KeptPoints,
}

/// A finished run's trace buffer, for the next run; a clone of the
/// runner starts without one.
#[derive(Debug, Default)]
struct KeptPoints(Vec<TruePoint>);

impl Clone for KeptPoints {
    fn clone(&self) -> KeptPoints {
        KeptPoints::default()
    }
}

/// A telemetry channel that holds a whole inline run, built once and kept
/// for the runner's next runs (drained after each): a fresh one per run
/// would write, and so fault in, every slot again. A clone of the runner
/// builds its own, so that two runners never share one.
#[derive(Debug, Default)]
struct KeptTelemetry(Option<TelemetryChannel>);

impl Clone for KeptTelemetry {
    fn clone(&self) -> KeptTelemetry {
        KeptTelemetry(None)
    }
}

impl KeptTelemetry {
    /// The kept channel if it holds `capacity` samples, else a new one of
    /// the next power of two (runs of growing length rebuild it rarely).
    fn of_capacity(&mut self, capacity: usize) -> &TelemetryChannel {
        if self.0.as_ref().is_none_or(|c| c.capacity() < capacity) {
            self.0 = None;
        }
        self.0.get_or_insert_with(|| {
            TelemetryChannel::bounded(capacity.checked_next_power_of_two().unwrap_or(capacity))
        })
    }
}

impl HilRunner {
    /// A runner; nothing runs until [`ClosedLoopRunner::run`].
    pub fn new(config: HilConfig) -> HilRunner {
        HilRunner {
            config,
            last: None,
            sim_runs_written: 0,
            next_run_id: first_run_id(),
            telemetry: KeptTelemetry::default(),
            spare_points: KeptPoints::default(),
        }
    }

    /// The run id for the next run, and the one after it set aside.
    fn take_run_id(&mut self) -> NonZeroU16 {
        let id = NonZeroU16::new(self.next_run_id).unwrap_or(NonZeroU16::MIN);
        self.next_run_id = id.get().checked_add(1).unwrap_or(1);
        id
    }

    /// One run against a lockstep drive served by someone else on `bus`
    /// (another process over SocketCAN, as [`HilBus::SocketCan`] does, or
    /// a thread of this one), which writes each run's trace into
    /// `trace_dir` (`pmsm-emu --trace-dir`): the run's own file is read
    /// after the drive acknowledged the run's end, and checked.
    pub fn run_against<B: CanBus + 'static>(
        &mut self,
        bus: B,
        trace_dir: &Path,
        scenario: &Scenario,
        controller: ControllerKind,
        progress: &dyn Fn(f64),
    ) -> Result<Trace, RunError> {
        let plan = self.plan(scenario, controller)?;
        // A file of this run id left by an earlier process is no record
        // of this run: gone before the run starts, so that the one read
        // after the acknowledgement was written for it.
        let path = trace_dir.join(pmsm_emu::trace::run_file_name(plan.run_id.get()));
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(RunError::transport(
                    format!("removing a stale trace {}", path.display()),
                    e,
                ))
            }
        }
        let (stats, torque_ref) = plan.against(bus, scenario, progress)?;
        let run = read_acknowledged_run(&stats, trace_dir, plan.periods)?;
        self.conclude(plan, scenario, stats, &run, &torque_ref, progress)
    }

    /// Its configuration.
    pub fn config(&self) -> &HilConfig {
        &self.config
    }

    /// Run the next runs with other plant, drive or gain settings (e.g. the
    /// delay-compensated DTC), on the same bus and drive: the emulator's
    /// run numbering goes on.
    pub fn set_closed_loop(&mut self, closed_loop: ClosedLoopConfig) {
        self.config.closed_loop = closed_loop;
    }

    /// The transport figures of the last successful run.
    pub fn last_run(&self) -> Option<HilRunSummary> {
        self.last
    }
}

/// Where the scenario's load step lands as the LoadCommand frame carries
/// it: the period k whose Command it travels before, and its instant after
/// the boundary t_k. Exact on the plant clock (integer picoseconds, as the
/// offline plant schedules the step), or refused.
fn load_period(scenario: &Scenario, kind: ControllerKind) -> Result<(u64, LoadInstant), RunError> {
    if scenario.sample_period_s != SAMPLE_PERIOD_S {
        return Err(RunError::setup(
            kind,
            format!(
                "the emulated drive runs {SAMPLE_PERIOD_S} s periods, the scenario {} s",
                scenario.sample_period_s
            ),
        ));
    }
    let (Some(at_ps), Some(period_ps)) = (
        time_s_to_ps(scenario.load_step_at_s),
        time_s_to_ps(scenario.sample_period_s),
    ) else {
        return Err(RunError::setup(
            kind,
            format!(
                "the load instant {} s is not on the plant clock",
                scenario.load_step_at_s
            ),
        ));
    };
    let (period, within_ps) = (at_ps / period_ps, at_ps % period_ps);
    let instant = within_ps
        .is_multiple_of(1_000)
        .then(|| LoadInstant::from_ns(within_ps / 1_000))
        .flatten()
        .ok_or_else(|| {
            RunError::setup(
                kind,
                format!(
                    "the load instant {} s is {within_ps} ps into period {period}: the \
                     LoadCommand frame carries instants within the period in steps of {} ns \
                     only, and a load is never moved",
                    scenario.load_step_at_s,
                    LoadInstant::LSB_NS
                ),
            )
        })?;
    if torque_from_raw(torque_to_raw(scenario.load_torque_nm)) != scenario.load_torque_nm {
        return Err(RunError::setup(
            kind,
            "the load torque must lie on the 1 mN m grid of the LoadCommand frame",
        ));
    }
    Ok((period, instant))
}

/// The first run id of a runner: drawn from the clock and the process id
/// (never 0).
fn first_run_id() -> u16 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos() ^ d.as_secs() as u32);
    let mixed = (nanos ^ std::process::id().rotate_left(16)).wrapping_mul(0x9E37_79B1);
    match (mixed >> 16) as u16 {
        0 => 1,
        id => id,
    }
}

/// Periods a run of `samples` takes: one more per extra sample of delay
/// (the last sample is stepped on then).
fn run_periods(samples: usize, delay: ActuationDelay) -> usize {
    samples + delay.periods() - 1
}

/// Samples the telemetry channel of a run of `samples` holds: every
/// period's, with room to spare.
fn telemetry_capacity(samples: usize) -> usize {
    samples + 16
}

/// What one run is made of, before it runs.
struct RunPlan {
    rt: RtConfig,
    drive: DriveController,
    samples: usize,
    periods: usize,
    load_at: (u64, LoadInstant),
    controller: ControllerKind,
    run_id: NonZeroU16,
    emu_config: EmuConfig,
}

impl RunPlan {
    /// The loop against a drive served elsewhere on `bus`, to its end and
    /// the drive's acknowledgement (or the wait's end).
    fn against<B: CanBus + 'static>(
        &self,
        bus: B,
        scenario: &Scenario,
        progress: &dyn Fn(f64),
    ) -> Result<(LoopStats, Vec<f64>), RunError> {
        start_loop(
            self.rt,
            bus,
            self.drive.clone(),
            scenario,
            self.load_at,
            None,
        )
        .and_then(|handle| follow_loop(handle, self.samples, self.periods as u64, progress))
    }
}

impl HilRunner {
    /// Checks the scenario and builds the run's loop, drive and emulator
    /// settings, with a fresh run id.
    fn plan(
        &mut self,
        scenario: &Scenario,
        controller: ControllerKind,
    ) -> Result<RunPlan, RunError> {
        scenario.validate()?;
        let load_at = load_period(scenario, controller)?;
        let run_id = self.take_run_id();
        let cfg = &self.config;
        let drive = cfg.closed_loop.drive_controller(controller, scenario)?;
        let samples = scenario.sample_count();
        let periods = run_periods(samples, drive.config().actuation_delay);
        let rt = RtConfig {
            max_periods: Some(periods as u64),
            telemetry_capacity: telemetry_capacity(samples),
            telemetry_decimation: 1,
            nominal_dc_bus_v: cfg.closed_loop.plant.dc_bus_v,
            run_id: Some(run_id),
            ..cfg.rt
        };
        let emu_config = EmuConfig {
            node: rt.node,
            mode: EmuMode::Lockstep,
            plant: cfg.closed_loop.plant,
            trace_capacity: periods,
            ..EmuConfig::default()
        };
        Ok(RunPlan {
            rt,
            drive,
            samples,
            periods,
            load_at,
            controller,
            run_id,
            emu_config,
        })
    }

    /// The trace of a run whose loop ended well and whose drive's record
    /// is `run`: checked to be that run's own and whole, merged, filed.
    fn conclude(
        &mut self,
        plan: RunPlan,
        scenario: &Scenario,
        stats: LoopStats,
        run: &EmuRun,
        torque_ref: &[f64],
        progress: &dyn Fn(f64),
    ) -> Result<Trace, RunError> {
        check_own_run(run, plan.run_id, plan.periods)?;
        let trace = merge(run, torque_ref, plan.samples, plan.periods, plan.controller)?;
        if let HilBus::Sim {
            emu_trace: Some(path),
        }
        | HilBus::SimThreaded {
            emu_trace: Some(path),
        } = &self.config.bus
        {
            let mut run = run.clone();
            run.index = self.sim_runs_written;
            let written = if run.index == 0 {
                pmsm_emu::trace::create_runs_csv(path)
            } else {
                Ok(())
            };
            written
                .and_then(|()| pmsm_emu::trace::append_run_csv(path, &run))
                .map_err(|e| RunError::transport(format!("writing {}", path.display()), e))?;
            self.sim_runs_written += 1;
        }
        let sim_s = plan.samples as f64 * scenario.sample_period_s;
        let summary = HilRunSummary {
            periods: stats.periods,
            lost_feedback: stats.lost_feedback,
            late_feedback: stats.late_feedback,
            bad_frames: stats.bad_frames,
            wall_time_s: stats.wall_time_s,
            throughput: if stats.wall_time_s > 0.0 {
                sim_s / stats.wall_time_s
            } else {
                f64::INFINITY
            },
            round_trip_p50_ns: (stats.round_trip.count() > 0)
                .then(|| stats.round_trip.quantile_ns(0.5)),
        };
        self.last = Some(summary);
        progress(1.0);
        Ok(trace)
    }
}

impl ClosedLoopRunner for HilRunner {
    /// The telemetry channel that holds a run and the emulator's trace
    /// rows, at the sizes of a run of `scenario`, every page written: the
    /// first run would otherwise build both (a few MB, about a thousand
    /// page faults: a third of a run's time). A drive over SocketCAN has
    /// its trace elsewhere: nothing to build.
    fn prepare(&mut self, scenario: &Scenario) {
        if matches!(self.config.bus, HilBus::SocketCan { .. }) {
            return;
        }
        let samples = scenario.sample_count();
        // As `plan` sizes them: the channel, and a row per period of the
        // longer run (two samples of delay).
        self.telemetry.of_capacity(telemetry_capacity(samples));
        let rows = run_periods(samples, ActuationDelay::TwoSample);
        if self.spare_points.0.capacity() < rows {
            let zero = TruePoint {
                sequence: 0,
                time_s: 0.0,
                speed_rpm: 0.0,
                torque_em_nm: 0.0,
                load_torque_nm: 0.0,
                flux_wb: 0.0,
            };
            let mut points = vec![zero; rows];
            points.clear();
            self.spare_points.0 = points;
        }
    }

    fn run(
        &mut self,
        scenario: &Scenario,
        controller: ControllerKind,
        progress: &dyn Fn(f64),
    ) -> Result<Trace, RunError> {
        if let HilBus::SocketCan { ifname, trace_dir } = &self.config.bus {
            let (ifname, trace_dir) = (ifname.clone(), trace_dir.clone());
            let socket = SocketCanBus::open(&ifname, &controller_filters(self.config.rt.node))
                .map_err(|e| RunError::transport(format!("opening {ifname}"), e))?;
            return self.run_against(socket, &trace_dir, scenario, controller, progress);
        }
        let plan = self.plan(scenario, controller)?;
        let node = plan.rt.node;
        let (samples, periods) = (plan.samples, plan.periods as u64);
        let (stats, mut runs, torque_ref) = match &self.config.bus {
            HilBus::Sim { .. } => {
                let mut emu = Emulator::new(plan.emu_config.clone())
                    .map_err(|e| RunError::setup(controller, e))?;
                emu.reuse_trace_buffer(std::mem::take(&mut self.spare_points.0));
                let (bus, emulated) = InlineBus::new(emu, &controller_filters(node))
                    .map_err(|e| RunError::setup(controller, e))?;
                let telemetry = self.telemetry.of_capacity(plan.rt.telemetry_capacity);
                let result = start_loop(
                    plan.rt,
                    bus,
                    plan.drive.clone(),
                    scenario,
                    plan.load_at,
                    Some(telemetry),
                )
                .and_then(|handle| join_loop(handle, samples, periods));
                // The loop owned the bus: it is dropped, the report left.
                let report = emulated
                    .take_report()
                    .ok_or_else(|| RunError::transport_failed("the emulated drive left no report"))?
                    .map_err(|e| RunError::transport("the emulated drive", e))?;
                let (stats, torque_ref) = result?;
                (stats, report.runs, torque_ref)
            }
            HilBus::SimThreaded { .. } => {
                let bus = InProcessBus::new(InProcessConfig {
                    queue_capacity: 4096,
                    ..InProcessConfig::default()
                });
                let mut emu = Emulator::new(plan.emu_config.clone())
                    .map_err(|e| RunError::setup(controller, e))?;
                emu.reuse_trace_buffer(std::mem::take(&mut self.spare_points.0));
                let emu_endpoint = bus.endpoint(&emu.rx_filters());
                let loop_endpoint = bus.endpoint(&controller_filters(node));
                let emu = emu
                    .spawn(
                        emu_endpoint,
                        EmuLimits {
                            max_runs: Some(1),
                            ..EmuLimits::default()
                        },
                    )
                    .map_err(|e| RunError::transport("starting the emulator thread", e))?;
                let result = start_loop(
                    plan.rt,
                    loop_endpoint,
                    plan.drive.clone(),
                    scenario,
                    plan.load_at,
                    None,
                )
                .and_then(|handle| follow_loop(handle, samples, periods, progress));
                bus.close();
                let report = emu
                    .finish()
                    .map_err(|e| RunError::transport("the emulator thread", e))?;
                let (stats, torque_ref) = result?;
                (stats, report.runs, torque_ref)
            }
            // Served above, by `run_against`.
            HilBus::SocketCan { .. } => {
                return Err(RunError::transport_failed(
                    "a SocketCAN run reached the in-process path (a bug)",
                ))
            }
        };
        if !stats.drive_acknowledged_stop {
            return Err(not_acknowledged(&stats));
        }
        let run = runs
            .pop()
            .ok_or_else(|| RunError::transport_failed("the emulator recorded no run"))?;
        let trace = self.conclude(plan, scenario, stats, &run, &torque_ref, progress);
        self.spare_points.0 = run.points;
        trace
    }
}

/// Why a run whose drive did not acknowledge its end cannot be trusted,
/// naming what the loop waited for and how long.
fn not_acknowledged(stats: &LoopStats) -> RunError {
    RunError::transport_failed(format!(
        "the drive did not acknowledge the end of run {id} (a heartbeat \"stopped\" echoing run \
         id {id}) within {wait:.3} s (the wait for a run of {periods} periods); {foreign} \
         heartbeats of another run id ignored: the trace of run {id} cannot be trusted",
        id = stats.run_id,
        wait = stats.shutdown_wait.as_secs_f64(),
        periods = stats.periods,
        foreign = stats.foreign_run_heartbeats,
    ))
}

/// After a run against a drive elsewhere: its acknowledgement, then its
/// own run file from `trace_dir`, waited for (see [`wait_for_run_file`]).
fn read_acknowledged_run(
    stats: &LoopStats,
    trace_dir: &Path,
    periods: usize,
) -> Result<EmuRun, RunError> {
    if !stats.drive_acknowledged_stop {
        return Err(not_acknowledged(stats));
    }
    let path = trace_dir.join(pmsm_emu::trace::run_file_name(stats.run_id));
    let run = wait_for_run_file(&path, stats.shutdown_wait, stats.run_id)?;
    if !run.ended {
        return Err(RunError::transport_failed(format!(
            "the trace of run {} ({}) is marked incomplete (ended=0): the drive closed the run \
             with {} rows when it stopped (a signal or its exit), not at this run's \
             \"stopped\"; the loop ran {periods} periods",
            stats.run_id,
            path.display(),
            run.points.len()
        )));
    }
    if run.points.len() != periods {
        return Err(RunError::transport_failed(format!(
            "the trace of run {} ({}) has {} rows, but the loop ran {periods} periods",
            stats.run_id,
            path.display(),
            run.points.len()
        )));
    }
    Ok(run)
}

/// How often the reader looks for a run file not there yet.
const RUN_FILE_POLL: Duration = Duration::from_millis(10);

/// The run file at `path`, once it is there. A drive writes it whole
/// (renamed into place) before it acknowledges the run's end, but an
/// acknowledgement with the run's own id can come from elsewhere (any
/// node can forge it, or replay the drive's), before the drive has
/// written: so a file not there yet is waited for, up to `wait` (the
/// acknowledgement's own wait, sized to the run's rows), then the run
/// fails naming what is missing. A file that is there but not whole
/// (cut short, checksum wrong) fails at once: a drive never renames such
/// a file into place.
fn wait_for_run_file(path: &Path, wait: Duration, run_id: u16) -> Result<EmuRun, RunError> {
    use pmsm_emu::trace::TraceParseError;
    let deadline = Instant::now() + wait;
    loop {
        match pmsm_emu::trace::read_run_file(path) {
            Ok(run) => return Ok(run),
            Err(TraceParseError::Io(e))
                if e.kind() == std::io::ErrorKind::NotFound && Instant::now() < deadline =>
            {
                std::thread::sleep(RUN_FILE_POLL);
            }
            Err(TraceParseError::Io(e)) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(RunError::transport_failed(format!(
                    "the trace of run {run_id} ({}) is not there {:.3} s after the \
                     acknowledgement of its end (the wait for its rows): the acknowledgement \
                     was not the drive's (a forged or replayed \"stopped\" with this run's id) \
                     or the drive did not save the run, so the run has no trace to vouch for it",
                    path.display(),
                    wait.as_secs_f64()
                )))
            }
            Err(e) => {
                return Err(RunError::transport(
                    format!(
                        "reading the trace of run {run_id} ({}) after the acknowledgement of \
                         its end",
                        path.display()
                    ),
                    e,
                ))
            }
        }
    }
}

/// The drive's record must be of the run this loop ran (its run id) and
/// whole: a trace of another run is never taken for this one.
fn check_own_run(run: &EmuRun, run_id: NonZeroU16, periods: usize) -> Result<(), RunError> {
    if run.run_id != run_id.get() {
        return Err(RunError::transport_failed(format!(
            "the drive's trace is of run {}, not of run {} that the loop ran",
            run.run_id, run_id
        )));
    }
    if run.points.len() != periods || run.dropped > 0 {
        return Err(RunError::transport_failed(format!(
            "the drive's trace of run {run_id} has {} of {periods} rows ({} dropped)",
            run.points.len(),
            run.dropped
        )));
    }
    Ok(())
}

/// The loop on its thread, with the run's set-point, enable and load step
/// (sent before Command `load_at.0`, acting `load_at.1` after its
/// boundary) queued for period 0; publishing into `telemetry` if given
/// (empty), else into a channel of its own.
fn start_loop<B: CanBus + 'static>(
    rt: RtConfig,
    bus: B,
    drive: DriveController,
    scenario: &Scenario,
    load_at: (u64, LoadInstant),
    telemetry: Option<&TelemetryChannel>,
) -> Result<RtHandle, RunError> {
    let rt_loop = match telemetry {
        Some(channel) => RtLoop::with_telemetry(rt, bus, drive, channel),
        None => RtLoop::new(rt, bus, drive),
    }
    .map_err(|e| RunError::transport("building the loop", e))?;
    let commander = rt_loop.commander();
    let queued = commander
        .set_speed(scenario.speed_ref_rpm)
        .and_then(|()| commander.enable())
        .and_then(|()| {
            commander.load_step_within(scenario.load_torque_nm, 0.0, Some(load_at.0), load_at.1)
        });
    queued.map_err(|e| RunError::transport("queueing the run's commands", e))?;
    rt_loop
        .start()
        .map_err(|e| RunError::transport("starting the loop", e))
}

/// Waits for a loop whose drive needs nothing from this thread, then
/// files the torque reference from its telemetry (the channel holds the
/// whole run, so nothing was dropped; nobody waits on it while the loop
/// runs, so its sends wake no one).
fn join_loop(
    handle: RtHandle,
    samples: usize,
    periods: u64,
) -> Result<(LoopStats, Vec<f64>), RunError> {
    let telemetry = handle.telemetry().clone();
    let joined = handle.join();
    // Drained whatever the loop's end, so that a kept channel is empty
    // for the next run.
    let mut torque_ref = vec![f64::NAN; samples];
    for t in telemetry.try_iter() {
        file_torque_ref(&mut torque_ref, &t);
    }
    let stats = joined.map_err(|e| RunError::transport("the loop thread", e))?;
    check_complete(stats, periods, torque_ref)
}

/// Follows a loop to its end, filing the torque reference of each of the
/// scenario's samples from the telemetry as it comes (filed under the
/// period of the Feedback it was computed from) and reporting progress.
/// A lost Feedback loses the lockstep run: the loop is stopped there
/// (else each further period would wait its feedback timeout for a drive
/// that may be gone) and the run fails naming the period.
fn follow_loop(
    handle: RtHandle,
    samples: usize,
    periods: u64,
    progress: &dyn Fn(f64),
) -> Result<(LoopStats, Vec<f64>), RunError> {
    let mut torque_ref = vec![f64::NAN; samples];
    let stride = progress_stride(samples) as u64;
    let mut last_seen = Instant::now();
    let mut first_lost: Option<u64> = None;
    loop {
        match handle.telemetry().recv_timeout(Duration::from_millis(50)) {
            Ok(t) => {
                last_seen = Instant::now();
                file_torque_ref(&mut torque_ref, &t);
                if let (Some(due), None, None) = (t.feedback_period, t.sample, first_lost) {
                    first_lost = Some(due);
                    let _ = handle.commander().stop();
                }
                if t.period % stride == 0 {
                    progress(t.period as f64 / samples as f64);
                }
            }
            Err(_) if handle.is_finished() => {
                while let Ok(t) = handle.telemetry().try_recv() {
                    file_torque_ref(&mut torque_ref, &t);
                }
                break;
            }
            Err(_) => {
                // A wedged loop is a bug, not a result: give up loudly.
                if last_seen.elapsed() > Duration::from_secs(60) {
                    let _ = handle.commander().stop();
                }
            }
        }
    }
    let stats = handle
        .join()
        .map_err(|e| RunError::transport("the loop thread", e))?;
    if let Some(period) = first_lost {
        return Err(RunError::transport_failed(format!(
            "lockstep run {} incomplete: the drive's Feedback of period {period} did not come \
             within the feedback timeout, so the run was given up there ({} of {periods} \
             periods ran, {} lost feedbacks)",
            stats.run_id, stats.periods, stats.lost_feedback
        )));
    }
    check_complete(stats, periods, torque_ref)
}

/// A lockstep run counts only if every period ran, was answered and was
/// published.
fn check_complete(
    stats: LoopStats,
    periods: u64,
    torque_ref: Vec<f64>,
) -> Result<(LoopStats, Vec<f64>), RunError> {
    if stats.stop_reason == StopReason::DriveEndedRun {
        return Err(RunError::transport_failed(format!(
            "the drive ended run {} after {} of {periods} periods: a heartbeat \"stopped\" with \
             this run's id reached it (or came in its name) while the run was going on, so the \
             run is incomplete",
            stats.run_id, stats.periods
        )));
    }
    if stats.lost_feedback > 0 || stats.periods != periods || stats.telemetry_dropped > 0 {
        return Err(RunError::transport_failed(format!(
            "lockstep run incomplete: {} of {periods} periods, {} lost feedbacks, {} telemetry \
             samples dropped",
            stats.periods, stats.lost_feedback, stats.telemetry_dropped
        )));
    }
    Ok((stats, torque_ref))
}

fn file_torque_ref(torque_ref: &mut [f64], t: &pmsm_rt::Telemetry) {
    let slot = t
        .feedback_period
        .and_then(|p| torque_ref.get_mut(usize::try_from(p).ok()?));
    if let (Some(out), Some(slot)) = (t.output, slot) {
        *slot = out.torque_ref_nm;
    }
}

/// The emulator's true signals (one row per Command, `periods` of them)
/// with the loop's torque reference, for the first `samples`.
fn merge(
    run: &EmuRun,
    torque_ref: &[f64],
    samples: usize,
    periods: usize,
    controller: ControllerKind,
) -> Result<Trace, RunError> {
    if run.points.len() != periods || run.dropped > 0 {
        return Err(RunError::transport_failed(format!(
            "the emulator recorded {} of {periods} samples ({} dropped)",
            run.points.len(),
            run.dropped
        )));
    }
    let rows = samples.min(run.points.len()).min(torque_ref.len());
    let (points, torque_ref) = (&run.points[..rows], &torque_ref[..rows]);
    let diverged = points
        .iter()
        .zip(torque_ref)
        .find(|&(p, &tr)| !row_is_finite(p, tr));
    if let Some((p, &tr)) = diverged {
        return Err(RunError::Diverged {
            controller: controller.key(),
            t_s: p.time_s,
            what: if tr.is_nan() {
                "torque reference (missing telemetry)"
            } else {
                "true state"
            },
        });
    }
    // Column by column: one pass per column instead of six pushes a row.
    let column = |of: fn(&TruePoint) -> f64| points.iter().map(of).collect::<Vec<f64>>();
    Ok(Trace {
        time_s: column(|p| p.time_s),
        speed_rpm: column(|p| p.speed_rpm),
        torque_em_nm: column(|p| p.torque_em_nm),
        torque_ref_nm: torque_ref.to_vec(),
        load_torque_nm: column(|p| p.load_torque_nm),
        flux_wb: column(|p| p.flux_wb),
    })
}

/// Whether a merged row's speed, torques and flux are all finite.
fn row_is_finite(p: &TruePoint, torque_ref_nm: f64) -> bool {
    [p.speed_rpm, p.torque_em_nm, torque_ref_nm, p.flux_wb]
        .iter()
        .all(|v| v.is_finite())
}

#[cfg(test)]
mod tests;
