//! The experiment's results beside the paper's Table 4 and the physical
//! limits: a serialisable report and its terminal table.

use crate::experiment::{ControllerOutcome, ExperimentPlan};
use crate::runner::ControllerKind;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// One controller's row of the paper's Table 4 (experiment at 1000 rpm,
/// 2 N m load step).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperRow {
    /// Settling time, ms.
    pub settling_ms: f64,
    /// Overshoot, %.
    pub overshoot_pct: f64,
    /// Speed ripple, rpm.
    pub ripple_rpm: f64,
    /// Speed drop at the load step, rpm.
    pub drop_rpm: f64,
    /// Recovery time after the load step, ms.
    pub recovery_ms: f64,
}

/// The paper's experimental numbers for `controller`; `None` for ours,
/// which the paper does not have.
pub fn paper_table4(controller: ControllerKind) -> Option<PaperRow> {
    let row = match controller {
        ControllerKind::Pi => PaperRow {
            settling_ms: 41.0,
            overshoot_pct: 5.2,
            ripple_rpm: 17.0,
            drop_rpm: 76.0,
            recovery_ms: 140.0,
        },
        ControllerKind::PEso => PaperRow {
            settling_ms: 22.0,
            overshoot_pct: 3.8,
            ripple_rpm: 15.0,
            drop_rpm: 42.0,
            recovery_ms: 30.0,
        },
        ControllerKind::FtcFtdo => PaperRow {
            settling_ms: 12.0,
            overshoot_pct: 1.3,
            ripple_rpm: 9.0,
            drop_rpm: 20.0,
            recovery_ms: 20.0,
        },
        ControllerKind::FtcFtdoPlus => return None,
    };
    Some(row)
}

/// Whether the DTC's flux reference leaves room for the torque limit.
///
/// A DTC fixes `|psi_s|`, which caps the torque (at a 90 degree load angle).
/// Regulating `|psi_s|` to the magnet flux `psi_r`, the obvious choice, may
/// not allow the torque limit; the check says so and states what the
/// configured reference gives.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FluxCheck {
    /// Magnet flux, Wb.
    pub psi_r_wb: f64,
    /// Largest torque at `|psi_s| = psi_r`, N m.
    pub torque_at_psi_r_nm: f64,
    /// The scenario's torque limit, N m.
    pub torque_limit_nm: f64,
    /// `torque_at_psi_r_nm >= torque_limit_nm`.
    pub psi_r_sufficient: bool,
    /// The DTC's flux reference as configured (e.g. "MTPA").
    pub dtc_flux_reference: String,
    /// That reference when the torque reference is at the limit, Wb.
    pub flux_ref_at_torque_limit_wb: f64,
    /// Largest torque at that flux, N m.
    pub torque_at_flux_ref_nm: f64,
    /// `torque_at_flux_ref_nm >= torque_limit_nm`.
    pub sufficient: bool,
    /// Stator flux the limit torque needs at maximum torque per ampere, Wb.
    pub flux_for_torque_limit_mtpa_wb: f64,
}

/// Bounds no controller can beat on this motor under the scenario's torque
/// limit (see `pmsm_plant::limits` for the assumptions).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhysicalLimits {
    /// Time-optimal settling time into the band, ms.
    pub settling_ms_min: f64,
    /// Smallest possible speed drop at the load step, rpm.
    pub drop_rpm_min: f64,
    /// `drop_rpm_min` when the load is noticed 0, 1 and 2 samples after the
    /// first sample it could be seen in, rpm.
    pub drop_rpm_min_by_detection_delay: [f64; 3],
    /// The flux-reference check.
    pub flux: FluxCheck,
    /// What the bounds assume, one sentence each.
    pub assumptions: Vec<String>,
}

/// The summary of one controller, as in the JSON report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerReport {
    /// Name as the paper prints it.
    pub label: &'static str,
    /// Settling time of the nominal run, ms; `null` if it never settled.
    pub settling_ms: Option<f64>,
    /// `settling_ms` is a number.
    pub settled: bool,
    /// Overshoot of the nominal run, %.
    pub overshoot_pct: f64,
    /// Ripple of the nominal run, rpm (peak to peak).
    pub ripple_rpm: f64,
    /// Speed drop, mean over the load-instant sweep, rpm.
    pub drop_rpm: f64,
    /// Smallest drop of the sweep, rpm.
    pub drop_rpm_min: f64,
    /// Largest drop of the sweep, rpm.
    pub drop_rpm_max: f64,
    /// Drop of the nominal run, rpm.
    pub drop_rpm_nominal: f64,
    /// Recovery time of the nominal run, ms; `null` if it never recovered.
    pub recovery_ms: Option<f64>,
    /// `recovery_ms` is a number.
    pub recovered: bool,
    /// Shortest recovery of the sweep, ms; `null` if no run recovered.
    pub recovery_ms_min: Option<f64>,
    /// Longest recovery of the sweep, ms; `null` if any run did not recover.
    pub recovery_ms_max: Option<f64>,
    /// Number of runs in the sweep.
    pub sweep_runs: usize,
    /// Largest |torque reference| of the nominal run, N m.
    pub torque_ref_max_abs_nm: f64,
}

impl ControllerReport {
    /// Summarise one controller's outcome.
    pub fn from_outcome(outcome: &ControllerOutcome) -> ControllerReport {
        let drops: Vec<f64> = outcome.sweep.iter().map(|r| r.metrics.drop_rpm).collect();
        let recoveries: Vec<Option<f64>> = outcome
            .sweep
            .iter()
            .map(|r| r.metrics.recovery_ms)
            .collect();
        let recovered: Vec<f64> = recoveries.iter().flatten().copied().collect();
        let all_recovered = recovered.len() == recoveries.len();
        let n = drops.len().max(1) as f64;
        let nominal = &outcome.nominal;
        ControllerReport {
            label: outcome.controller.label(),
            settling_ms: nominal.settling_ms,
            settled: nominal.settling_ms.is_some(),
            overshoot_pct: nominal.overshoot_pct,
            ripple_rpm: nominal.ripple_rpm,
            drop_rpm: drops.iter().sum::<f64>() / n,
            drop_rpm_min: drops.iter().copied().fold(f64::INFINITY, f64::min),
            drop_rpm_max: drops.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            drop_rpm_nominal: nominal.drop_rpm,
            recovery_ms: nominal.recovery_ms,
            recovered: nominal.recovery_ms.is_some(),
            recovery_ms_min: recovered.iter().copied().reduce(f64::min),
            recovery_ms_max: if all_recovered {
                recovered.iter().copied().reduce(f64::max)
            } else {
                None
            },
            sweep_runs: outcome.sweep.len(),
            torque_ref_max_abs_nm: outcome
                .nominal_trace
                .torque_ref_nm
                .iter()
                .fold(0.0, |m: f64, t| m.max(t.abs())),
        }
    }
}

/// Each outcome's summary, by controller key.
fn controller_reports(outcomes: &[ControllerOutcome]) -> BTreeMap<String, ControllerReport> {
    outcomes
        .iter()
        .map(|o| {
            (
                o.controller.key().to_string(),
                ControllerReport::from_outcome(o),
            )
        })
        .collect()
}

/// The scenario as the JSON report states it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioReport {
    /// Speed reference (step at t = 0), rpm.
    pub speed_ref_rpm: f64,
    /// Nominal load-step instant, s.
    pub load_step_at_s: f64,
    /// Load torque, N m.
    pub load_torque_nm: f64,
    /// Run length, s.
    pub duration_s: f64,
    /// Torque limit of every speed controller, N m.
    pub torque_limit_nm: f64,
    /// Sample period, s.
    pub sample_period_s: f64,
    /// Samples per run.
    pub samples: usize,
    /// Settling and recovery band, +- % of the reference.
    pub band_pct: f64,
    /// Ripple window `[start, end)`, s.
    pub ripple_window_s: [f64; 2],
    /// Offsets of the load instants of the sweep from the nominal one, s.
    pub load_sweep_offsets_s: Vec<f64>,
    /// Which closed loop ran: "offline", "hil-sim", "hil-sim-threaded" or
    /// "hil-socketcan".
    pub runner: String,
    /// RK4 sub-steps per period of the plant the runs integrated; `None`
    /// where the plant is not this process's (a drive on a SocketCAN bus
    /// integrates with its own settings).
    pub plant_substeps: Option<u32>,
}

/// How fast the experiment ran on this machine.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PerformanceReport {
    /// Wall-clock time of the whole experiment (every run of every
    /// variant, the metrics and the report), s.
    pub wall_s: f64,
    /// Simulated periods, all runs.
    pub periods: u64,
    /// Simulated seconds per wall-clock second of one run, the slowest
    /// run's.
    pub throughput_x: f64,
    /// The same, the median run's (the mean of the middle two for an even
    /// number of runs). On a shared host the slowest run is the one the
    /// host's other work hit hardest; the median says what a run costs.
    pub throughput_x_median: f64,
    /// Wall-clock time of a run per simulated period, over all runs (the
    /// cost of one period on one core, whatever the number of workers), ns.
    pub ns_per_period: f64,
}

impl PerformanceReport {
    /// The figures of the runs of `variants` (each a whole table's
    /// outcomes), with `wall_s` the whole experiment's wall-clock time and
    /// `sample_period_s` the simulated length of one period.
    pub fn of_runs(
        wall_s: f64,
        sample_period_s: f64,
        variants: &[&[ControllerOutcome]],
    ) -> PerformanceReport {
        let runs = || {
            variants
                .iter()
                .flat_map(|v| v.iter())
                .flat_map(|o| o.sweep.iter())
        };
        let periods: u64 = runs().map(|r| r.periods).sum();
        let run_wall_s: f64 = runs().map(|r| r.wall_s).sum();
        let mut throughputs: Vec<f64> = runs()
            .map(|r| r.periods as f64 * sample_period_s / r.wall_s)
            .collect();
        throughputs.sort_by(f64::total_cmp);
        let throughput_x = throughputs.first().copied().unwrap_or(f64::INFINITY);
        let throughput_x_median = match throughputs.len() {
            0 => f64::INFINITY,
            n if n % 2 == 1 => throughputs[n / 2],
            n => (throughputs[n / 2 - 1] + throughputs[n / 2]) / 2.0,
        };
        PerformanceReport {
            wall_s,
            periods,
            throughput_x,
            throughput_x_median,
            ns_per_period: if periods > 0 {
                run_wall_s / periods as f64 * 1e9
            } else {
                0.0
            },
        }
    }
}

/// Everything the experiment prints or writes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExperimentReport {
    /// The scenario.
    pub scenario: ScenarioReport,
    /// Per controller key ("pi", "p-eso", "ftc-ftdo", "ftc-ftdo-plus"), the
    /// drive's DTC as configured: the paper's classic DTC by default.
    pub controllers: BTreeMap<String, ControllerReport>,
    /// The same controllers, tuning and sweep on the delay-compensated DTC
    /// (it decides on the state predicted to where its vector starts).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compensated: Option<BTreeMap<String, ControllerReport>>,
    /// How fast it ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub performance: Option<PerformanceReport>,
    /// Physical limits and the flux check.
    pub limits: PhysicalLimits,
    /// The paper's Table 4, per controller key.
    pub paper: BTreeMap<String, PaperRow>,
    /// Table order of the controller keys.
    #[serde(skip)]
    pub order: Vec<ControllerKind>,
}

impl ExperimentReport {
    /// Build the report of a finished experiment.
    pub fn new(
        plan: &ExperimentPlan,
        outcomes: &[ControllerOutcome],
        limits: PhysicalLimits,
        runner: &str,
        plant_substeps: Option<u32>,
    ) -> ExperimentReport {
        let s = &plan.scenario;
        let controllers = controller_reports(outcomes);
        let paper = outcomes
            .iter()
            .filter_map(|o| Some((o.controller.key().to_string(), paper_table4(o.controller)?)))
            .collect();
        ExperimentReport {
            scenario: ScenarioReport {
                speed_ref_rpm: s.speed_ref_rpm,
                load_step_at_s: s.load_step_at_s,
                load_torque_nm: s.load_torque_nm,
                duration_s: s.duration_s,
                torque_limit_nm: s.torque_limit_nm,
                sample_period_s: s.sample_period_s,
                samples: s.sample_count(),
                band_pct: s.settling_band_fraction * 100.0,
                ripple_window_s: [s.ripple_window_start_s, s.load_step_at_s],
                load_sweep_offsets_s: plan.sweep.offsets_s.clone(),
                runner: runner.to_string(),
                plant_substeps,
            },
            controllers,
            compensated: None,
            performance: None,
            limits,
            paper,
            order: outcomes.iter().map(|o| o.controller).collect(),
        }
    }

    /// Add the table of the delay-compensated DTC.
    pub fn with_compensated(mut self, outcomes: &[ControllerOutcome]) -> ExperimentReport {
        self.compensated = Some(controller_reports(outcomes));
        self
    }

    /// Add the performance figures.
    pub fn with_performance(mut self, performance: PerformanceReport) -> ExperimentReport {
        self.performance = Some(performance);
        self
    }

    /// The report as pretty JSON.
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string_pretty(self)
    }

    /// One table: model vs paper per controller of `controllers`, and the
    /// physical limits; `title` (if any) above it.
    fn render_variant(
        &self,
        out: &mut String,
        title: &str,
        controllers: &BTreeMap<String, ControllerReport>,
        any_below_limit: &mut bool,
        any_never: &mut bool,
    ) {
        let limits = &self.limits;
        let below = |paper: f64, limit: f64| paper < limit;
        if !title.is_empty() {
            let _ = writeln!(out, "{title}");
        }

        let _ = write!(out, "{:<22}", "");
        for kind in &self.order {
            let _ = write!(out, "| {:^19} ", kind.label());
        }
        let _ = writeln!(out, "| {:^10}", "physical");
        let _ = write!(out, "{:<22}", "metric");
        for _ in &self.order {
            let _ = write!(out, "| {:>9} {:>9} ", "model", "paper");
        }
        let _ = writeln!(out, "| {:^10}", "limit");
        let width = 22 + self.order.len() * 22 + 12;
        let _ = writeln!(out, "{}", "-".repeat(width));

        let mut row = |name: &str,
                       model: &dyn Fn(&ControllerReport) -> String,
                       paper: &dyn Fn(&PaperRow) -> Option<(f64, bool)>,
                       limit: Option<f64>| {
            let _ = write!(out, "{name:<22}");
            for kind in &self.order {
                let key = kind.key();
                let model_cell = controllers.get(key).map_or("-".into(), model);
                let paper_cell = match self.paper.get(key).and_then(paper) {
                    None => String::new(),
                    Some((value, true)) => format!("{value:.1}*"),
                    Some((value, false)) => format!("{value:.1} "),
                };
                let _ = write!(out, "| {model_cell:>9} {paper_cell:>9} ");
            }
            let limit_cell = limit.map_or(String::new(), |l| format!(">= {l:.1}"));
            let _ = writeln!(out, "| {limit_cell:>10}");
        };
        let never = |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{v:.1}"));

        row(
            "settling [ms]",
            &|c| never(c.settling_ms),
            &|p| Some((p.settling_ms, below(p.settling_ms, limits.settling_ms_min))),
            Some(limits.settling_ms_min),
        );
        row(
            "overshoot [%]",
            &|c| format!("{:.2}", c.overshoot_pct),
            &|p| Some((p.overshoot_pct, false)),
            None,
        );
        row(
            "ripple [rpm p-p]",
            &|c| format!("{:.1}", c.ripple_rpm),
            &|p| Some((p.ripple_rpm, false)),
            None,
        );
        row(
            "drop [rpm] mean",
            &|c| format!("{:.1}", c.drop_rpm),
            &|p| Some((p.drop_rpm, below(p.drop_rpm, limits.drop_rpm_min))),
            Some(limits.drop_rpm_min),
        );
        row(
            "drop [rpm] min..max",
            &|c| format!("{:.0}..{:.0}", c.drop_rpm_min, c.drop_rpm_max),
            &|_| None,
            None,
        );
        row(
            "recovery [ms]",
            &|c| never(c.recovery_ms),
            &|p| Some((p.recovery_ms, false)),
            None,
        );
        let _ = writeln!(out, "{}", "-".repeat(width));

        for kind in &self.order {
            if let Some(p) = self.paper.get(kind.key()) {
                *any_below_limit |= below(p.settling_ms, limits.settling_ms_min)
                    || below(p.drop_rpm, limits.drop_rpm_min);
            }
            if let Some(c) = controllers.get(kind.key()) {
                *any_never |= !c.settled || !c.recovered;
            }
        }
    }

    /// The terminal table: model vs paper per controller, the physical
    /// limits, footnotes and the flux check.
    pub fn render_table(&self) -> String {
        let mut out = String::new();
        let mut any_below_limit = false;
        let mut any_never = false;
        let classic_title = if self.compensated.is_some() {
            "classic DTC (the paper's)"
        } else {
            ""
        };
        self.render_variant(
            &mut out,
            classic_title,
            &self.controllers,
            &mut any_below_limit,
            &mut any_never,
        );
        if let Some(compensated) = &self.compensated {
            let _ = writeln!(out);
            self.render_variant(
                &mut out,
                "delay-compensated DTC",
                compensated,
                &mut any_below_limit,
                &mut any_never,
            );
        }
        let limits = &self.limits;
        let s = &self.scenario;
        let _ = writeln!(
            out,
            "model: true speed of the {} plant{}; band +-{:.0} % of {:.0} rpm; ripple over {:.2}..{:.2} s; \
             drop over {} load instants",
            s.runner,
            s.plant_substeps
                .map_or(String::new(), |n| format!(
                    " (RK4, {n} sub-step{} a period)",
                    if n == 1 { "" } else { "s" }
                )),
            s.band_pct, s.speed_ref_rpm, s.ripple_window_s[0], s.ripple_window_s[1],
            s.load_sweep_offsets_s.len()
        );
        if any_below_limit {
            let _ = writeln!(
                out,
                "* the paper's figure is below the physical limit of this motor under the {:.1} N m \
                 torque limit: no controller can reach it here",
                s.torque_limit_nm
            );
        }
        if any_never {
            let _ = writeln!(
                out,
                "never: the speed was still outside the band at the end of its window"
            );
        }
        let f = &limits.flux;
        let _ = writeln!(
            out,
            "flux reference check: at |psi_s| = psi_r = {:.4} Wb the motor gives at most {:.2} N m \
             ({} the {:.2} N m limit); the DTC's reference ({}) is {:.4} Wb at the limit, \
             good for {:.2} N m: {} (MTPA needs {:.4} Wb)",
            f.psi_r_wb,
            f.torque_at_psi_r_nm,
            if f.psi_r_sufficient { "enough for" } else { "BELOW" },
            f.torque_limit_nm,
            f.dtc_flux_reference,
            f.flux_ref_at_torque_limit_wb,
            f.torque_at_flux_ref_nm,
            if f.sufficient { "OK" } else { "INSUFFICIENT" },
            f.flux_for_torque_limit_mtpa_wb
        );
        let d = &limits.drop_rpm_min_by_detection_delay;
        let _ = writeln!(
            out,
            "drop bound with the load noticed 0 / 1 / 2 samples late: {:.1} / {:.1} / {:.1} rpm",
            d[0], d[1], d[2]
        );
        if let Some(p) = &self.performance {
            let _ = writeln!(
                out,
                "performance: {:.3} s wall for {} simulated periods ({:.0} ns per period and \
                 core), slowest run at {:.1}x real time, median run at {:.1}x",
                p.wall_s, p.periods, p.ns_per_period, p.throughput_x, p.throughput_x_median
            );
        }
        out
    }
}

#[cfg(test)]
mod tests;
