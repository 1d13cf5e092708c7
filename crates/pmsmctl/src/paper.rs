//! `pmsmctl experiment paper`.

use crate::cli::PaperArgs;
use crate::hil::SharedHil;
use crate::progress::Progress;
use anyhow::{bail, Context, Result};
use pmsm_control::ActuationDelay;
use pmsm_experiment::offline::{physical_limits, ClosedLoopConfig, OfflineRunner};
use pmsm_experiment::{
    run_experiment, write_plots, ClosedLoopRunner, ExperimentPlan, ExperimentReport, LoadSweep,
    RunError,
};
use std::path::Path;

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
    let config = ClosedLoopConfig::paper_with_delay(delay);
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
            1
        }
        None => args
            .jobs
            .map(usize::from)
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
    };
    let hil_for_runs = hil.clone();
    let make_runner = move || -> Result<Box<dyn ClosedLoopRunner + Send>, RunError> {
        Ok(match &hil_for_runs {
            Some(shared) => Box::new(shared.clone()),
            None => Box::new(OfflineRunner::new(config)),
        })
    };
    let progress = Progress::new(&format!("{} runs", plan.run_count()));
    let outcomes = run_experiment(&plan, &make_runner, workers, &|f| progress.set_fraction(f));
    progress.finish();
    let outcomes = outcomes.context("the experiment failed")?;

    let report = ExperimentReport::new(&plan, &outcomes, limits, args.bus.runner_name());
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
        let files =
            write_plots(dir, &plan.scenario, &outcomes).context("cannot write the plots")?;
        eprintln!(
            "wrote {} and {}",
            files.speed.display(),
            files.torque.display()
        );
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
