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
use crate::trace::{Trace, TracePoint};
use pmsm_bus::{CanBus, InProcessBus, InProcessConfig, SocketCanBus};
use pmsm_control::DriveController;
use pmsm_core::scaling::{torque_from_raw, torque_to_raw};
use pmsm_core::SAMPLE_PERIOD_S;
use pmsm_emu::{EmuConfig, EmuLimits, EmuMode, EmuRun, Emulator, InlineBus};
use pmsm_plant::time_s_to_ps;
use pmsm_rt::{controller_filters, LoadInstant, LoopStats, RtConfig, RtHandle, RtLoop};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Where the drive is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HilBus {
    /// The emulated drive of this process served inline on the loop's
    /// thread ([`pmsm_emu::InlineBus`]); with `emu_trace`, the emulator's
    /// true-state trace of every run so far is written there after each
    /// run, in the format of `pmsm-emu --trace`.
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
    /// A SocketCAN interface; `pmsm-emu --mode lockstep --trace <emu_trace>`
    /// serves it in another process, and its trace file is read back after
    /// each run.
    SocketCan {
        /// The interface, e.g. `vcan0`.
        ifname: String,
        /// The trace file the emulator process writes.
        emu_trace: PathBuf,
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
                // A separate emulator acknowledges the end of a run only
                // after it has written its trace file, which grows with
                // each run (seconds under qemu TCG); the wait ends as soon
                // as the acknowledgement comes.
                shutdown_timeout: Duration::from_secs(30),
                ..RtConfig::lockstep()
            },
            bus,
        }
    }
}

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
    /// Median Command -> Feedback time, ns.
    pub round_trip_p50_ns: u64,
}

/// Runs the scenario through the real-time loop and the emulated drive.
#[derive(Debug, Clone)]
pub struct HilRunner {
    config: HilConfig,
    last: Option<HilRunSummary>,
    /// Every successful run's controller and transport figures.
    history: Vec<(ControllerKind, HilRunSummary)>,
    /// Runs of the in-process emulators so far (numbered as one emulator
    /// process would number them).
    sim_runs: Vec<EmuRun>,
}

impl HilRunner {
    /// A runner; nothing runs until [`ClosedLoopRunner::run`].
    pub fn new(config: HilConfig) -> HilRunner {
        HilRunner {
            config,
            last: None,
            history: Vec::new(),
            sim_runs: Vec::new(),
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &HilConfig {
        &self.config
    }

    /// Run the next runs with other plant, drive or gain settings (e.g. the
    /// delay-compensated DTC), on the same bus and drive: the history and
    /// the emulator's run numbering go on.
    pub fn set_closed_loop(&mut self, closed_loop: ClosedLoopConfig) {
        self.config.closed_loop = closed_loop;
    }

    /// The transport figures of the last successful run.
    pub fn last_run(&self) -> Option<HilRunSummary> {
        self.last
    }

    /// Every successful run so far, in order.
    pub fn history(&self) -> &[(ControllerKind, HilRunSummary)] {
        &self.history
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

impl ClosedLoopRunner for HilRunner {
    fn run(
        &mut self,
        scenario: &Scenario,
        controller: ControllerKind,
        progress: &dyn Fn(f64),
    ) -> Result<Trace, RunError> {
        scenario.validate()?;
        let load_at = load_period(scenario, controller)?;
        let cfg = &self.config;
        let drive = cfg.closed_loop.drive_controller(controller, scenario)?;
        let samples = scenario.sample_count();
        // One more period per extra sample of delay: the last sample is
        // stepped on then.
        let periods = samples + drive.config().actuation_delay.periods() - 1;
        let rt = RtConfig {
            max_periods: Some(periods as u64),
            telemetry_capacity: samples + 16,
            telemetry_decimation: 1,
            nominal_dc_bus_v: cfg.closed_loop.plant.dc_bus_v,
            ..cfg.rt
        };
        let node = rt.node;

        let emu_config = EmuConfig {
            node,
            mode: EmuMode::Lockstep,
            plant: cfg.closed_loop.plant,
            trace_capacity: periods,
            ..EmuConfig::default()
        };
        let (stats, runs, torque_ref) = match &cfg.bus {
            HilBus::Sim { .. } => {
                let emu = Emulator::new(emu_config).map_err(|e| RunError::setup(controller, e))?;
                let (bus, emulated) = InlineBus::new(emu, &controller_filters(node))
                    .map_err(|e| RunError::setup(controller, e))?;
                let result = start_loop(rt, bus, drive, scenario, load_at)
                    .and_then(|handle| join_loop(handle, samples, periods as u64));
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
                let emu = Emulator::new(emu_config).map_err(|e| RunError::setup(controller, e))?;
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
                let result = start_loop(rt, loop_endpoint, drive, scenario, load_at)
                    .and_then(|handle| follow_loop(handle, samples, periods as u64, progress));
                bus.close();
                let report = emu
                    .finish()
                    .map_err(|e| RunError::transport("the emulator thread", e))?;
                let (stats, torque_ref) = result?;
                (stats, report.runs, torque_ref)
            }
            HilBus::SocketCan { ifname, emu_trace } => {
                let socket = SocketCanBus::open(ifname, &controller_filters(node))
                    .map_err(|e| RunError::transport(format!("opening {ifname}"), e))?;
                let (stats, torque_ref) = start_loop(rt, socket, drive, scenario, load_at)
                    .and_then(|handle| follow_loop(handle, samples, periods as u64, progress))?;
                if !stats.drive_acknowledged_stop {
                    return Err(RunError::transport_failed(
                        "the drive did not acknowledge the end of the run, so its trace file \
                         cannot be trusted",
                    ));
                }
                let runs = pmsm_emu::trace::read_runs_csv(emu_trace).map_err(|e| {
                    RunError::transport(
                        format!("reading the emulator trace {}", emu_trace.display()),
                        e,
                    )
                })?;
                (stats, runs, torque_ref)
            }
        };
        let run = runs
            .last()
            .ok_or_else(|| RunError::transport_failed("the emulator recorded no run"))?;
        let trace = merge(run, &torque_ref, samples, periods, controller)?;
        if let HilBus::Sim {
            emu_trace: Some(path),
        }
        | HilBus::SimThreaded {
            emu_trace: Some(path),
        } = &self.config.bus
        {
            let mut run = run.clone();
            run.index = self.sim_runs.len() as u32;
            self.sim_runs.push(run);
            pmsm_emu::trace::write_runs_csv(path, &self.sim_runs)
                .map_err(|e| RunError::transport(format!("writing {}", path.display()), e))?;
        }
        let sim_s = samples as f64 * scenario.sample_period_s;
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
            round_trip_p50_ns: stats.round_trip.quantile_ns(0.5),
        };
        self.last = Some(summary);
        self.history.push((controller, summary));
        progress(1.0);
        Ok(trace)
    }
}

/// The loop on its thread, with the run's set-point, enable and load step
/// (sent before Command `load_at.0`, acting `load_at.1` after its
/// boundary) queued for period 0.
fn start_loop<B: CanBus + 'static>(
    rt: RtConfig,
    bus: B,
    drive: DriveController,
    scenario: &Scenario,
    load_at: (u64, LoadInstant),
) -> Result<RtHandle, RunError> {
    let rt_loop =
        RtLoop::new(rt, bus, drive).map_err(|e| RunError::transport("building the loop", e))?;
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
    let stats = handle
        .join()
        .map_err(|e| RunError::transport("the loop thread", e))?;
    let mut torque_ref = vec![f64::NAN; samples];
    for t in telemetry.try_iter() {
        file_torque_ref(&mut torque_ref, &t);
    }
    check_complete(stats, periods, torque_ref)
}

/// Follows a loop to its end, filing the torque reference of each of the
/// scenario's samples from the telemetry as it comes (filed under the
/// period of the Feedback it was computed from) and reporting progress.
fn follow_loop(
    handle: RtHandle,
    samples: usize,
    periods: u64,
    progress: &dyn Fn(f64),
) -> Result<(LoopStats, Vec<f64>), RunError> {
    let mut torque_ref = vec![f64::NAN; samples];
    let stride = progress_stride(samples) as u64;
    let mut last_seen = Instant::now();
    loop {
        match handle.telemetry().recv_timeout(Duration::from_millis(50)) {
            Ok(t) => {
                last_seen = Instant::now();
                file_torque_ref(&mut torque_ref, &t);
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
    check_complete(stats, periods, torque_ref)
}

/// A lockstep run counts only if every period ran, was answered and was
/// published.
fn check_complete(
    stats: LoopStats,
    periods: u64,
    torque_ref: Vec<f64>,
) -> Result<(LoopStats, Vec<f64>), RunError> {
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
    let mut trace = Trace::with_capacity(samples);
    for (p, &tr) in run.points.iter().zip(torque_ref).take(samples) {
        let point = TracePoint {
            time_s: p.time_s,
            speed_rpm: p.speed_rpm,
            torque_em_nm: p.torque_em_nm,
            torque_ref_nm: tr,
            load_torque_nm: p.load_torque_nm,
            flux_wb: p.flux_wb,
        };
        let finite = [
            point.speed_rpm,
            point.torque_em_nm,
            point.torque_ref_nm,
            point.flux_wb,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite {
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
        trace.push(point);
    }
    Ok(trace)
}
