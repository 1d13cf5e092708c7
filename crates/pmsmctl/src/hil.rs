//! `--bus sim|IFACE`: the paper's scenario through the real-time loop and
//! the emulated drive (pmsm_experiment::hil).

use crate::cmd::experiment::{BusSpec, PaperArgs};
use anyhow::{bail, Result};
use pmsm_experiment::hil::{HilBus, HilConfig, HilRunSummary, HilRunner};
use pmsm_experiment::offline::ClosedLoopConfig;
use pmsm_experiment::{ClosedLoopRunner, ControllerKind, RunError, Scenario, Trace};
use std::sync::{Arc, Mutex};

/// The HIL bus for the arguments, or `None` for the offline run.
pub fn hil_bus(args: &PaperArgs) -> Result<Option<HilBus>> {
    Ok(match &args.bus {
        BusSpec::None => None,
        BusSpec::Sim | BusSpec::SimThreaded if args.emu_trace_dir.is_some() => bail!(
            "--emu-trace-dir is for a SocketCAN bus (where pmsm-emu writes it); with --bus sim \
             the emulator's trace goes to --emu-trace PATH"
        ),
        BusSpec::Sim => Some(HilBus::Sim {
            emu_trace: args.emu_trace.clone(),
        }),
        BusSpec::SimThreaded => Some(HilBus::SimThreaded {
            emu_trace: args.emu_trace.clone(),
        }),
        BusSpec::Interface(ifname) => match (&args.emu_trace_dir, &args.emu_trace) {
            (Some(dir), None) => Some(HilBus::SocketCan {
                ifname: ifname.clone(),
                trace_dir: dir.clone(),
            }),
            (_, Some(_)) => bail!(
                "--bus {ifname} reads the emulator's trace of each run from --emu-trace-dir DIR \
                 (`pmsm-emu --mode lockstep --bus {ifname} --trace-dir DIR`), not --emu-trace"
            ),
            (None, None) => bail!(
                "--bus {ifname} needs --emu-trace-dir DIR: the true speed comes from the emulator \
                 (`pmsm-emu --mode lockstep --bus {ifname} --trace-dir DIR`), which owns the plant"
            ),
        },
    })
}

/// The loop's log goes to stderr: its warnings (real-time scheduling
/// refused, a real bus over budget) and, once, the budget of the bus in use
/// (`RUST_LOG` overrides).
pub fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
                tracing_subscriber::EnvFilter::new("warn,pmsm_rt::bus_budget=info")
            }),
        )
        .try_init();
}

/// The HIL runners of an experiment, and the transport figures of every
/// run they made.
///
/// One drive on a SocketCAN bus, or one trace file that the in-process
/// emulators number their runs in (`--emu-trace`): one runner, its runs one
/// after another. In-process drives without a trace file: each worker
/// builds a runner of its own (an emulator, a loop and buffers of its own),
/// so the runs go side by side as the offline ones do.
#[derive(Clone)]
pub struct HilRunners {
    mode: Mode,
    /// Why the runs go one after another (`None`: a runner per worker).
    one_at_a_time: Option<&'static str>,
    /// Every successful run's controller and figures, in the order the
    /// runs ended.
    history: Arc<Mutex<Vec<(ControllerKind, HilRunSummary)>>>,
}

#[derive(Clone)]
enum Mode {
    /// One runner, every run on it in turn.
    Shared(Arc<Mutex<HilRunner>>),
    /// The settings each worker builds its own runner from.
    PerWorker(Arc<Mutex<HilConfig>>),
}

impl HilRunners {
    pub fn new(bus: HilBus, closed_loop: ClosedLoopConfig) -> HilRunners {
        let one_at_a_time = match &bus {
            HilBus::Sim { emu_trace } | HilBus::SimThreaded { emu_trace } => emu_trace
                .is_some()
                .then_some("the runs are written one after another into one --emu-trace file"),
            HilBus::SocketCan { .. } => Some("one drive on the bus runs one run at a time"),
        };
        let config = HilConfig {
            closed_loop,
            ..HilConfig::paper(bus)
        };
        let mode = if one_at_a_time.is_some() {
            Mode::Shared(Arc::new(Mutex::new(HilRunner::new(config))))
        } else {
            Mode::PerWorker(Arc::new(Mutex::new(config)))
        };
        HilRunners {
            mode,
            one_at_a_time,
            history: Arc::default(),
        }
    }

    /// Why the runs must go one after another, if they must.
    pub fn one_at_a_time(&self) -> Option<&'static str> {
        self.one_at_a_time
    }

    /// The next runs use `closed_loop` (see `HilRunner::set_closed_loop`).
    pub fn set_closed_loop(&self, closed_loop: ClosedLoopConfig) {
        match &self.mode {
            Mode::Shared(shared) => lock(shared).set_closed_loop(closed_loop),
            Mode::PerWorker(config) => lock(config).closed_loop = closed_loop,
        }
    }

    /// A runner for one worker.
    pub fn runner(&self) -> Box<dyn ClosedLoopRunner + Send> {
        let runner = match &self.mode {
            Mode::Shared(shared) => Runner::Shared(shared.clone()),
            Mode::PerWorker(config) => Runner::Own(Box::new(HilRunner::new(lock(config).clone()))),
        };
        Box::new(WorkerHil {
            runner,
            history: self.history.clone(),
        })
    }

    /// Per run: transport counts and lockstep throughput.
    pub fn print_summary(&self) {
        for (kind, s) in lock(&self.history).iter() {
            let round_trip = match s.round_trip_p50_ns {
                Some(ns) => format!("round trip p50 {:.1} us", ns as f64 / 1e3),
                None => "round trip not timed (drive served inline)".to_string(),
            };
            println!(
                "hil {:<9} {} periods, {} lost, {} late, {} bad frames; {:.3} s wall, \
                 throughput {:.3} simulated s per wall-clock s; {round_trip}",
                kind.key(),
                s.periods,
                s.lost_feedback,
                s.late_feedback,
                s.bad_frames,
                s.wall_time_s,
                s.throughput,
            );
        }
    }
}

/// Taken over if poisoned: a worker that panicked ends the experiment with
/// its panic anyway (the workers' scope passes it on), before anything is
/// printed.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// What one worker runs on.
enum Runner {
    Shared(Arc<Mutex<HilRunner>>),
    Own(Box<HilRunner>),
}

/// One worker's runner, filing each run's figures in the common history.
struct WorkerHil {
    runner: Runner,
    history: Arc<Mutex<Vec<(ControllerKind, HilRunSummary)>>>,
}

impl WorkerHil {
    fn with_runner<R>(&mut self, f: impl FnOnce(&mut HilRunner) -> R) -> R {
        match &mut self.runner {
            Runner::Shared(shared) => f(&mut lock(shared)),
            Runner::Own(own) => f(own),
        }
    }
}

impl ClosedLoopRunner for WorkerHil {
    fn run(
        &mut self,
        scenario: &Scenario,
        controller: ControllerKind,
        progress: &dyn Fn(f64),
    ) -> Result<Trace, RunError> {
        let (trace, summary) = self.with_runner(|runner| {
            let trace = runner.run(scenario, controller, progress)?;
            Ok::<_, RunError>((trace, runner.last_run()))
        })?;
        if let Some(summary) = summary {
            lock(&self.history).push((controller, summary));
        }
        Ok(trace)
    }

    fn prepare(&mut self, scenario: &Scenario) {
        self.with_runner(|runner| runner.prepare(scenario));
    }
}
