//! The paper's experiment: a 0 -> 1000 rpm speed step and a 2 N m load step,
//! run for each speed controller, judged by the metrics of the paper's
//! Table 4 and set beside the paper's numbers and the physical limits.
//!
//! The closed loop is behind [`ClosedLoopRunner`], so the same experiment
//! runs offline (plant and controller in process) or over a bus.

pub mod experiment;
pub mod hil;
pub mod metrics;
pub mod offline;
pub mod plots;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod trace;

pub use experiment::{
    run_experiment, ControllerOutcome, ExperimentError, ExperimentPlan, SweepRun,
};
pub use metrics::{MetricsError, SpeedMetrics};
pub use plots::{write_plots, write_variant_plots, PlotError, PlotFiles};
pub use report::{
    paper_table4, ControllerReport, ExperimentReport, FluxCheck, PaperRow, PerformanceReport,
    PhysicalLimits,
};
pub use runner::{ClosedLoopRunner, ControllerKind, RunError};
pub use scenario::{LoadSweep, ReferencePoint, Scenario, ScenarioError};
pub use trace::{Trace, TracePoint};
