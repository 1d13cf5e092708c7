//! The costs of one control period, side by side in one group:
//!
//! - `control_sample`: one `DriveController::step` (speed estimator, FTDO,
//!   FTC, DTC) on a 1000 rpm, 2 N m sample stream on the wire grids;
//! - `plant_period`: one `Plant::advance_period` + `Plant::sample` of a
//!   spinning, loaded plant (default configuration);
//! - `offline_period`: one period of the offline runner (sample, control,
//!   state, trace point, advance) over the paper's FTC+FTDO run;
//! - `lockstep_period`: one period of the HIL runner with the emulated
//!   drive served inline on the loop's thread (`HilBus::Sim`: Command and
//!   Feedback frames through the real-time loop and the emulated drive,
//!   lockstep, no thread hand-off), the same run;
//! - `lockstep_threaded_period`: the same over the in-process bus with the
//!   drive on a thread of its own (`HilBus::SimThreaded`: a Command and a
//!   Feedback handed between two threads every period).
//!
//! The two runners report the time of a whole run of `iters` periods
//! divided by `iters` (setup included, amortised over the run).
//!
//!   cargo bench -p pmsm-experiment --bench periods

#[path = "../../pmsm-control/benches/fixtures.rs"]
mod control_fixtures;
#[path = "../../pmsm-plant/benches/fixtures.rs"]
mod plant_fixtures;

use criterion::{criterion_group, criterion_main, Criterion};
use pmsm_experiment::hil::{HilBus, HilConfig, HilRunner};
use pmsm_experiment::offline::OfflineRunner;
use pmsm_experiment::{ClosedLoopRunner, ControllerKind, Scenario};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// The paper's scenario cut to `periods` periods (at least 8), the load
/// step on the boundary half-way.
fn scenario_of(periods: u64) -> Scenario {
    let n = periods.max(8);
    let paper = Scenario::paper();
    let h = paper.sample_period_s;
    Scenario {
        duration_s: n as f64 * h,
        load_step_at_s: (n / 2) as f64 * h,
        ripple_window_start_s: 0.0,
        ..paper
    }
}

/// Time of a `runner` run of `iters` periods, scaled to exactly `iters`.
fn run_periods(runner: &mut dyn ClosedLoopRunner, iters: u64) -> Duration {
    let scenario = scenario_of(iters);
    let n = scenario.sample_count() as u64;
    let start = Instant::now();
    let trace = runner
        .run(&scenario, ControllerKind::FtcFtdo, &|_| {})
        .expect("run");
    let elapsed = start.elapsed();
    black_box(trace);
    elapsed.mul_f64(iters as f64 / n as f64)
}

fn periods(c: &mut Criterion) {
    let mut group = c.benchmark_group("period");

    // The same work as pmsm-control's and pmsm-plant's own benches.
    let (mut drive, samples) = control_fixtures::ftc_ftdo_drive();
    let reference = control_fixtures::steady_reference();
    let mut k = 0usize;
    group.bench_function("control_sample", |b| {
        b.iter(|| {
            let out = drive.step(black_box(&samples[k]), black_box(&reference));
            k = (k + 1) % samples.len();
            black_box(out)
        })
    });

    let mut plant = plant_fixtures::running_plant();
    let mut j = 0u64;
    group.bench_function("plant_period", |b| {
        b.iter(|| {
            j += 1;
            plant.advance_period(black_box(plant_fixtures::next_vector(j)));
            black_box(plant.sample())
        })
    });

    let mut offline = OfflineRunner::paper();
    group.bench_function("offline_period", |b| {
        b.iter_custom(|iters| run_periods(&mut offline, iters))
    });

    let mut hil = HilRunner::new(HilConfig::paper(HilBus::Sim { emu_trace: None }));
    group.bench_function("lockstep_period", |b| {
        b.iter_custom(|iters| run_periods(&mut hil, iters))
    });

    let mut threaded = HilRunner::new(HilConfig::paper(HilBus::SimThreaded { emu_trace: None }));
    group.bench_function("lockstep_threaded_period", |b| {
        b.iter_custom(|iters| run_periods(&mut threaded, iters))
    });
    group.finish();
}

criterion_group!(benches, periods);
criterion_main!(benches);
