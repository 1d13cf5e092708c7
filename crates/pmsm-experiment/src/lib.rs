//! The paper's experiment: a 0 -> 1000 rpm speed step and a 2 N m load step,
//! run for each speed controller, judged by the metrics of the paper's
//! Table 4 and set beside the paper's numbers and the physical limits.
//!
//! The closed loop is behind [`ClosedLoopRunner`], so the same experiment
//! runs offline (plant and controller in process) or over a bus.
//!
//! One shortened run of the paper's scenario, offline:
//!
//! ```
//! use pmsm_experiment::offline::OfflineRunner;
//! use pmsm_experiment::{ClosedLoopRunner, ControllerKind, Scenario, SpeedMetrics};
//!
//! // 0 -> 1000 rpm, the 2 N m load at 40 ms, 60 ms in all.
//! let scenario = Scenario {
//!     duration_s: 0.06,
//!     load_step_at_s: 0.04,
//!     ripple_window_start_s: 0.03,
//!     ..Scenario::paper()
//! };
//! let trace = OfflineRunner::paper().run(&scenario, ControllerKind::PEso, &|_fraction| {})?;
//! assert_eq!(trace.len(), scenario.sample_count());
//! let m = SpeedMetrics::of_trace(&trace, &scenario)?;
//! assert!(m.settling_ms.is_some_and(|ms| ms < 20.0));
//! assert!(m.drop_rpm > 0.0 && m.recovery_ms.is_some());
//!
//! // The same run through the real-time loop (lockstep) and the emulated
//! // drive served inline on the loop's thread: the same trace, bit for bit.
//! use pmsm_experiment::hil::{HilBus, HilConfig, HilRunner};
//! let mut hil = HilRunner::new(HilConfig::paper(HilBus::Sim { emu_trace: None }));
//! assert_eq!(hil.run(&scenario, ControllerKind::PEso, &|_fraction| {})?, trace);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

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
pub use runner::{ClosedLoopRunner, ControllerKind, ErrorSource, RunError};
pub use scenario::{LoadSweep, ReferencePoint, Scenario, ScenarioError};
pub use trace::{Trace, TracePoint};
