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

use criterion::{criterion_group, criterion_main, Criterion};
use pmsm_control::pmsm_core::frames::inverse_clarke;
use pmsm_control::pmsm_core::scaling::{
    angle_to_counts, counts_to_angle_rad, current_from_raw, current_to_raw,
};
use pmsm_control::pmsm_core::units::rpm_to_rad_s;
use pmsm_control::pmsm_core::{Dq, MotorParams, SensorSample, DEFAULT_DC_BUS_V, SAMPLE_PERIOD_S};
use pmsm_control::{DriveConfig, DriveController, FtcFtdo, FtcFtdoConfig, SpeedReference};
use pmsm_core::VoltageVector;
use pmsm_experiment::hil::{HilBus, HilConfig, HilRunner};
use pmsm_experiment::offline::OfflineRunner;
use pmsm_experiment::{ClosedLoopRunner, ControllerKind, Scenario};
use pmsm_plant::{LoadEvent, Plant, PlantConfig};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Samples of a steady 1000 rpm, 2 N m operating point with a little
/// current ripple, on the sensor grids.
fn sample_stream(m: &MotorParams, n: usize) -> Vec<SensorSample> {
    let w = rpm_to_rad_s(1000.0);
    let iq = 2.0 / m.torque_constant_nm_a();
    (0..n)
        .map(|k| {
            let t = k as f64 * SAMPLE_PERIOD_S;
            let theta_m = w * t;
            let theta_e = m.np() * theta_m;
            let ripple = 0.2 * ((k * 7919 % 13) as f64 / 13.0 - 0.5);
            let (a, b, _) = inverse_clarke(Dq::new(0.0, iq + ripple).to_alpha_beta(theta_e));
            SensorSample {
                i_a_a: current_from_raw(current_to_raw(a)),
                i_b_a: current_from_raw(current_to_raw(b)),
                theta_m_rad: counts_to_angle_rad(angle_to_counts(theta_m)),
                dc_bus_v: DEFAULT_DC_BUS_V,
            }
        })
        .collect()
}

/// A spinning, loaded plant.
fn running_plant() -> Plant {
    let mut plant = Plant::new(PlantConfig::default());
    plant
        .set_operating_point(104.7, Dq::new(0.0, 4.0))
        .expect("valid operating point");
    plant
        .load_stand()
        .schedule(LoadEvent::Step {
            at_s: 1e-3,
            torque_nm: 2.0,
        })
        .expect("valid load");
    plant
}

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

    let cfg = DriveConfig::default();
    let speed = FtcFtdo::new(FtcFtdoConfig::default(), &cfg.motor).expect("config");
    let mut drive = DriveController::new(cfg, speed.into()).expect("config");
    let samples = sample_stream(&cfg.motor, 6000);
    let reference = SpeedReference {
        omega_ref_rad_s: rpm_to_rad_s(1000.0),
        omega_ref_dot_rad_s2: 0.0,
    };
    let mut k = 0usize;
    group.bench_function("control_sample", |b| {
        b.iter(|| {
            let out = drive.step(black_box(&samples[k]), black_box(&reference));
            k = (k + 1) % samples.len();
            black_box(out)
        })
    });

    let mut plant = running_plant();
    let mut j = 0u64;
    group.bench_function("plant_period", |b| {
        b.iter(|| {
            j += 1;
            plant.advance_period(black_box(VoltageVector::ALL[(j % 8) as usize]));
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
