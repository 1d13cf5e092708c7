//! `pmsmctl experiment paper`: the paper's experiment in this process
//! (offline or through the real-time loop on a bus), no daemon involved.

use crate::hil::HilRunners;
use crate::progress::Progress;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use pmsm_control::{ActuationDelay, DriveConfig, DtcConfig};
use pmsm_experiment::offline::{physical_limits, ClosedLoopConfig, OfflineRunner};
use pmsm_experiment::{
    run_experiment, write_variant_plots, ClosedLoopRunner, ControllerOutcome, ExperimentPlan,
    ExperimentReport, LoadSweep, PerformanceReport, RunError,
};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Instant;

/// The experiments.
#[derive(Debug, Subcommand)]
pub enum Experiment {
    /// The paper's scenario (0 -> 1000 rpm, 2 N m load step at 0.3 s, 0.6 s)
    /// for PI, P+ESO, FTC+FTDO and FTC+FTDO+; prints the metrics beside the paper's
    /// Table 4 and the physical limits.
    Paper(PaperArgs),
}

/// Runs the experiment asked for.
pub fn run(experiment: &Experiment) -> Result<()> {
    match experiment {
        Experiment::Paper(args) => run_paper(args),
    }
}

/// Options of `experiment paper`.
#[derive(Debug, Args)]
pub struct PaperArgs {
    /// Write the report as JSON to this file.
    #[arg(long, value_name = "PATH")]
    pub json: Option<PathBuf>,
    /// Write speed.png and torque.png into this directory (created if
    /// missing).
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Where the closed loop runs: `sim` = the real-time loop against the
    /// emulated drive served inline on the loop's thread, lockstep (the
    /// whole HIL path, no thread hand-off per period); `sim-threaded` = the
    /// same with the drive on a thread of its own across the in-process bus
    /// (same trace, a thread hand-off per period slower);
    /// `none` = plant and controller in this process (offline); a SocketCAN
    /// interface such as `vcan0` = the loop against a separate
    /// `pmsm-emu --mode lockstep --bus vcan0 --trace-dir DIR` (pass the
    /// same DIR as --emu-trace-dir). Every bus runs the same plan (see
    /// --sweep).
    #[arg(long, value_name = "BUS", default_value = "sim", value_parser = BusSpec::from_str)]
    pub bus: BusSpec,
    /// Load instants per controller: `full` = the paper's eight-instant
    /// sweep (the drop and recovery figures are its mean and range);
    /// `nominal` = the nominal instant alone (8x fewer runs; the drop
    /// range is then that one run's). The same on every bus.
    #[arg(long, value_name = "full|nominal", default_value = "full", value_parser = SweepSpec::from_str)]
    pub sweep: SweepSpec,
    /// With `sim` or `sim-threaded`: write the emulator's true-state trace
    /// of every run here, in the format of `pmsm-emu --trace` (each run
    /// appended at its end).
    #[arg(long, value_name = "PATH")]
    pub emu_trace: Option<PathBuf>,
    /// With a SocketCAN bus: the directory `pmsm-emu --trace-dir` writes a
    /// file per run into; after each run the file of that run's id is read
    /// and checked (its run id, a row per period the loop ran).
    #[arg(long, value_name = "DIR")]
    pub emu_trace_dir: Option<PathBuf>,
    /// Periods from a sample to the start of the vector decided on it: 1
    /// (the paper's timing) or 2 (the real-time loop's two-sample
    /// pipeline, with the DTC's delay compensation on; docs/control.md).
    #[arg(long, value_name = "1|2", default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    pub actuation_delay: u8,
    /// Worker threads for the runs (default: the machine's cores), each with
    /// its own runner (with `sim`, its own emulated drive and loop). One on a
    /// SocketCAN bus (one drive) and with --emu-trace (one file), where the
    /// runs go one after another.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..=256))]
    pub jobs: Option<u16>,
    /// RK4 sub-steps per period of the plant (default 2; 8 is the
    /// reference of the plant's accuracy test, docs/performance.md), to see
    /// what the integrator does to the results. With `none`, `sim` and
    /// `sim-threaded` only: a drive on a SocketCAN bus integrates with its
    /// own settings.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=i64::from(pmsm_plant::MAX_SUBSTEPS_PER_PERIOD)))]
    pub plant_substeps: Option<u32>,
}

/// Which load instants each controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SweepSpec {
    /// The paper's eight-instant sweep (`LoadSweep::paper`).
    Full,
    /// The nominal instant alone (`LoadSweep::nominal_only`).
    Nominal,
}

impl FromStr for SweepSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "full" => Ok(SweepSpec::Full),
            "nominal" => Ok(SweepSpec::Nominal),
            other => Err(format!("unknown sweep '{other}': use full or nominal")),
        }
    }
}

/// Where the closed loop runs. A string rather than a fixed list: CAN
/// interface names are open-ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusSpec {
    /// No bus: the plant and the controllers run in this process.
    None,
    /// The HIL path in this process, the drive served inline.
    Sim,
    /// The HIL path in this process, the drive on a thread of its own.
    SimThreaded,
    /// The HIL path on a SocketCAN interface.
    Interface(String),
}

impl BusSpec {
    /// The name the report records for the runner.
    pub fn runner_name(&self) -> &'static str {
        match self {
            BusSpec::None => "offline",
            BusSpec::Sim => "hil-sim",
            BusSpec::SimThreaded => "hil-sim-threaded",
            BusSpec::Interface(_) => "hil-socketcan",
        }
    }
}

impl FromStr for BusSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "none" => Ok(BusSpec::None),
            "sim" => Ok(BusSpec::Sim),
            "sim-threaded" => Ok(BusSpec::SimThreaded),
            name => match pmsm_bus::check_interface_name(name) {
                Ok(()) => Ok(BusSpec::Interface(name.to_string())),
                Err(e) => Err(format!(
                    "unsupported bus '{name}': {e}; use none, sim, sim-threaded or a CAN interface name \
                     such as vcan0"
                )),
            },
        }
    }
}

/// Run the experiment, print the table, write what was asked for.
fn run_paper(args: &PaperArgs) -> Result<()> {
    // Fail on bad output paths before minutes of simulation, not after.
    if let Some(path) = &args.json {
        check_output_file(path)?;
    }
    if let Some(dir) = &args.plots {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create plot directory {}", dir.display()))?;
    }

    let delay = ActuationDelay::from_periods(usize::from(args.actuation_delay))
        .context("--actuation-delay must be 1 or 2")?;
    let started = Instant::now();
    let mut config = ClosedLoopConfig::paper_with_delay(delay);
    // The sub-steps of the plant in this process, as the report states
    // them; a drive on an interface integrates with its own.
    let plant_substeps = match (&args.bus, args.plant_substeps) {
        (BusSpec::Interface(_), Some(_)) => bail!(
            "--plant-substeps sets the plant of this process (--bus none, sim or sim-threaded); \
             the drive on {} integrates with its own settings",
            args.bus.runner_name()
        ),
        (BusSpec::Interface(_), None) => None,
        (_, n) => {
            let n = n.unwrap_or(config.plant.substeps_per_period);
            config.plant.substeps_per_period = n;
            Some(n)
        }
    };
    let compensated_config = ClosedLoopConfig {
        drive: DriveConfig {
            dtc: DtcConfig {
                delay_compensation: true,
                ..config.drive.dtc
            },
            ..config.drive
        },
        ..config
    };
    let hil = crate::hil::hil_bus(args)?.map(|bus| HilRunners::new(bus, config));
    // One plan whatever the bus: every key of the report means one thing.
    let plan = match args.sweep {
        SweepSpec::Full => ExperimentPlan::paper(),
        SweepSpec::Nominal => ExperimentPlan {
            sweep: LoadSweep::nominal_only(),
            ..ExperimentPlan::paper()
        },
    };
    let limits =
        physical_limits(&plan.scenario, &config).context("cannot compute the physical limits")?;
    if hil.is_some() {
        crate::hil::init_logging();
    }
    let workers = match hil.as_ref().and_then(HilRunners::one_at_a_time) {
        Some(why) => {
            if args.jobs.is_some_and(|n| n > 1) {
                eprintln!("note: --jobs ignored, one worker: {why}");
            }
            1
        }
        None => args
            .jobs
            .map(usize::from)
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
    };
    // The table as configured (the paper's classic DTC by default), then
    // the same on the delay-compensated DTC.
    let run_variant = |config: ClosedLoopConfig, what: &str| -> Result<Vec<ControllerOutcome>> {
        if let Some(hil) = &hil {
            hil.set_closed_loop(config);
        }
        let hil_for_runs = hil.clone();
        let make_runner = move || -> Result<Box<dyn ClosedLoopRunner + Send>, RunError> {
            Ok(match &hil_for_runs {
                Some(hil) => hil.runner(),
                None => Box::new(OfflineRunner::new(config)),
            })
        };
        let progress = Progress::new(&format!("{} runs, {what}", plan.run_count()));
        let outcomes = run_experiment(&plan, &make_runner, workers, &|f| progress.set_fraction(f));
        progress.finish();
        outcomes.with_context(|| format!("the experiment failed ({what})"))
    };
    let outcomes = run_variant(config, "classic DTC")?;
    let compensated = run_variant(compensated_config, "delay-compensated DTC")?;

    let report = ExperimentReport::new(
        &plan,
        &outcomes,
        limits,
        args.bus.runner_name(),
        plant_substeps,
    )
    .with_compensated(&compensated);
    let performance = PerformanceReport::of_runs(
        started.elapsed().as_secs_f64(),
        plan.scenario.sample_period_s,
        &[&outcomes, &compensated],
    );
    let report = report.with_performance(performance);
    print!("{}", report.render_table());
    if let Some(hil) = &hil {
        hil.print_summary();
    }
    if let Some(path) = &args.json {
        let json = report.to_json().context("cannot serialise the report")?;
        std::fs::write(path, json + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(dir) = &args.plots {
        for (outcomes, variant) in [(&outcomes, None), (&compensated, Some("compensated"))] {
            let files = write_variant_plots(dir, &plan.scenario, outcomes, variant)
                .context("cannot write the plots")?;
            eprintln!(
                "wrote {} and {}",
                files.speed.display(),
                files.torque.display()
            );
        }
    }
    Ok(())
}

/// A file we can write later: its directory exists and it is not a
/// directory itself.
fn check_output_file(path: &Path) -> Result<()> {
    if path.is_dir() {
        bail!("--json {} is a directory, not a file", path.display());
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        bail!(
            "--json {}: directory {} does not exist",
            path.display(),
            parent.display()
        );
    }
    Ok(())
}
