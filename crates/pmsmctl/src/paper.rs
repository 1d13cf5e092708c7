//! `pmsmctl experiment paper`.

use crate::cli::PaperArgs;
use crate::hil::SharedHil;
use crate::progress::Progress;
use anyhow::{bail, Context, Result};
use pmsm_control::{ActuationDelay, DriveConfig, DtcConfig};
use pmsm_experiment::offline::{physical_limits, ClosedLoopConfig, OfflineRunner};
use pmsm_experiment::{
    run_experiment, write_variant_plots, ClosedLoopRunner, ControllerOutcome, ExperimentPlan,
    ExperimentReport, LoadSweep, PerformanceReport, RunError,
};
use std::path::Path;
use std::time::Instant;

/// Run the experiment, print the table, write what was asked for.
pub fn run(args: &PaperArgs) -> Result<()> {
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
    let config = ClosedLoopConfig::paper_with_delay(delay);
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
    let hil = crate::hil::hil_bus(args)?.map(|bus| SharedHil::new(bus, config));
    let plan = if hil.is_some() {
        ExperimentPlan {
            sweep: LoadSweep::nominal_only(),
            ..ExperimentPlan::paper()
        }
    } else {
        ExperimentPlan::paper()
    };
    let limits =
        physical_limits(&plan.scenario, &config).context("cannot compute the physical limits")?;
    let workers = match &hil {
        // One drive on the bus: its runs go one after another.
        Some(_) => {
            crate::hil::init_logging();
            crate::hil::print_bus_budget(args.bitrate)?;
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
        if let Some(shared) = &hil {
            shared.set_closed_loop(config);
        }
        let hil_for_runs = hil.clone();
        let make_runner = move || -> Result<Box<dyn ClosedLoopRunner + Send>, RunError> {
            Ok(match &hil_for_runs {
                Some(shared) => Box::new(shared.clone()),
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

    let report = ExperimentReport::new(&plan, &outcomes, limits, args.bus.runner_name())
        .with_compensated(&compensated);
    let performance = PerformanceReport::of_runs(
        started.elapsed().as_secs_f64(),
        plan.scenario.sample_period_s,
        &[&outcomes, &compensated],
    );
    let report = report.with_performance(performance);
    print!("{}", report.render_table());
    if let Some(shared) = &hil {
        shared.print_summary();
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
