//! Runs every controller over the nominal scenario and the load-instant
//! sweep, on worker threads, and computes the metrics.

use crate::metrics::{MetricsError, SpeedMetrics};
use crate::runner::{ClosedLoopRunner, ControllerKind, RunError};
use crate::scenario::{LoadSweep, Scenario, ScenarioError};
use crate::trace::Trace;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentPlan {
    /// The nominal scenario.
    pub scenario: Scenario,
    /// Load instants; the first offset must be 0 (the nominal run).
    pub sweep: LoadSweep,
    /// Controllers, in report order.
    pub controllers: Vec<ControllerKind>,
}

impl ExperimentPlan {
    /// The paper's scenario, its eight-instant sweep, all four controllers.
    pub fn paper() -> ExperimentPlan {
        let scenario = Scenario::paper();
        ExperimentPlan {
            sweep: LoadSweep::paper(&scenario),
            scenario,
            controllers: ControllerKind::ALL.to_vec(),
        }
    }

    /// Number of closed-loop runs the plan needs.
    pub fn run_count(&self) -> usize {
        self.controllers.len() * self.sweep.offsets_s.len()
    }

    fn validate(&self) -> Result<(), ExperimentError> {
        self.scenario.validate()?;
        if self.controllers.is_empty() {
            return Err(ExperimentError::Plan("no controller to run"));
        }
        if self.sweep.offsets_s.first() != Some(&0.0) {
            return Err(ExperimentError::Plan("the sweep must start at offset 0"));
        }
        for &offset in &self.sweep.offsets_s {
            self.scenario
                .with_load_step_at(self.scenario.load_step_at_s + offset)
                .validate()?;
        }
        Ok(())
    }
}

/// One run of the sweep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepRun {
    /// Load-step instant of this run, s.
    pub load_step_at_s: f64,
    /// Its metrics (against its own load instant).
    pub metrics: SpeedMetrics,
    /// Simulated periods of the run.
    pub periods: u64,
    /// Wall-clock time of the run (the closed loop alone, not its
    /// metrics), s.
    pub wall_s: f64,
}

/// Everything measured for one controller.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerOutcome {
    /// Which controller.
    pub controller: ControllerKind,
    /// Signals of the nominal run (for the plots).
    pub nominal_trace: Trace,
    /// Metrics of the nominal run.
    pub nominal: SpeedMetrics,
    /// Every run of the sweep, the nominal one first.
    pub sweep: Vec<SweepRun>,
}

/// Why the experiment stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExperimentError {
    /// The plan is inconsistent.
    #[error("invalid experiment plan: {0}")]
    Plan(&'static str),
    /// Its scenario is.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A run failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A run gave a trace the metrics cannot judge.
    #[error("metrics of the {controller} run: {source}")]
    Metrics {
        /// Controller key.
        controller: &'static str,
        /// What was wrong with the trace.
        source: MetricsError,
    },
}

/// Makes one runner per worker thread.
pub type RunnerFactory<'a> =
    dyn Fn() -> Result<Box<dyn ClosedLoopRunner + Send>, RunError> + Sync + 'a;

struct Job {
    controller_index: usize,
    offset_index: usize,
}

/// The nominal trace (kept for the plots), the metrics, the run's periods
/// and its wall-clock time.
type JobOutput = (Option<Trace>, SpeedMetrics, u64, f64);

/// Run `plan` on `workers` threads (at least 1), each with its own runner
/// from `make_runner`. `progress` gets the overall fraction done.
///
/// A runner that cannot run in parallel (one bus, one drive) is used with
/// `workers = 1`. The first failure stops the remaining runs and is
/// returned.
pub fn run_experiment(
    plan: &ExperimentPlan,
    make_runner: &RunnerFactory,
    workers: usize,
    progress: &(dyn Fn(f64) + Sync),
) -> Result<Vec<ControllerOutcome>, ExperimentError> {
    plan.validate()?;
    let offsets = &plan.sweep.offsets_s;
    let jobs: Vec<Job> = (0..plan.controllers.len())
        .flat_map(|c| {
            (0..offsets.len()).map(move |o| Job {
                controller_index: c,
                offset_index: o,
            })
        })
        .collect();
    let outputs: Mutex<Vec<Option<JobOutput>>> = Mutex::new(vec![None; jobs.len()]);
    // (job index, error); a runner that cannot be built counts as job 0.
    let first_error: Mutex<Option<(usize, ExperimentError)>> = Mutex::new(None);
    let record_error = |index: usize, error: ExperimentError| {
        let mut slot = first_error.lock().unwrap_or_else(|p| p.into_inner());
        if slot.as_ref().is_none_or(|(i, _)| index < *i) {
            *slot = Some((index, error));
        }
    };
    let done_fraction: Vec<AtomicU64> = jobs.iter().map(|_| AtomicU64::new(0)).collect();
    let next_job = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let report_progress = || {
        let total: f64 = done_fraction
            .iter()
            .map(|f| f64::from_bits(f.load(Ordering::Relaxed)))
            .sum();
        progress((total / jobs.len() as f64).clamp(0.0, 1.0));
    };

    let worker = || {
        let mut runner = match make_runner() {
            Ok(r) => r,
            Err(e) => {
                failed.store(true, Ordering::Relaxed);
                record_error(0, e.into());
                return;
            }
        };
        // Outside every run's time, inside the experiment's.
        runner.prepare(&plan.scenario);
        loop {
            let index = next_job.fetch_add(1, Ordering::Relaxed);
            if index >= jobs.len() || failed.load(Ordering::Relaxed) {
                return;
            }
            let job = &jobs[index];
            let controller = plan.controllers[job.controller_index];
            let scenario = plan
                .scenario
                .with_load_step_at(plan.scenario.load_step_at_s + offsets[job.offset_index]);
            let on_progress = |f: f64| {
                done_fraction[index].store(f.clamp(0.0, 1.0).to_bits(), Ordering::Relaxed);
                report_progress();
            };
            let started = Instant::now();
            let outcome = runner
                .run(&scenario, controller, &on_progress)
                .map_err(ExperimentError::from)
                .and_then(|trace| {
                    let wall_s = started.elapsed().as_secs_f64();
                    let periods = trace.len() as u64;
                    let metrics = SpeedMetrics::of_trace(&trace, &scenario).map_err(|source| {
                        ExperimentError::Metrics {
                            controller: controller.key(),
                            source,
                        }
                    })?;
                    // Only the nominal run is plotted; drop the others' traces.
                    let keep = (job.offset_index == 0).then_some(trace);
                    Ok((keep, metrics, periods, wall_s))
                });
            on_progress(1.0);
            match outcome {
                Ok(output) => {
                    outputs.lock().unwrap_or_else(|p| p.into_inner())[index] = Some(output);
                }
                Err(e) => {
                    failed.store(true, Ordering::Relaxed);
                    record_error(index, e);
                }
            }
        }
    };
    std::thread::scope(|scope| {
        for _ in 0..workers.clamp(1, jobs.len()) {
            scope.spawn(worker);
        }
    });

    if let Some((_, error)) = first_error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(error);
    }
    let mut outputs = outputs.into_inner().unwrap_or_else(|p| p.into_inner());
    let mut outcomes = Vec::with_capacity(plan.controllers.len());
    for (c, &controller) in plan.controllers.iter().enumerate() {
        let mut sweep = Vec::with_capacity(offsets.len());
        let mut nominal_trace = Trace::default();
        for (o, &offset) in offsets.iter().enumerate() {
            // Every job ran and succeeded when no error was recorded; a
            // missing output would mean a worker thread died.
            let Some((trace, metrics, periods, wall_s)) = outputs[c * offsets.len() + o].take()
            else {
                return Err(ExperimentError::Plan("a worker thread stopped early"));
            };
            if let Some(trace) = trace {
                nominal_trace = trace;
            }
            sweep.push(SweepRun {
                load_step_at_s: plan.scenario.load_step_at_s + offset,
                metrics,
                periods,
                wall_s,
            });
        }
        outcomes.push(ControllerOutcome {
            controller,
            nominal_trace,
            nominal: sweep[0].metrics,
            sweep,
        });
    }
    Ok(outcomes)
}

#[cfg(test)]
mod tests;
