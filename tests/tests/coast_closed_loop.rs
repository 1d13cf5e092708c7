//! `DriveController::coast` on the real plant: the paper scenario (0 -> 1000
//! rpm, 2 N m at 0.3 s, to 0.6 s, FTC+FTDO) with samples dropped the way the
//! free-running loop loses them, against the full run.
//!
//! The rig mirrors the loop (pmsm-rt) period by period: Command j carries
//! `next`; the drive advances over `[t_{j-1}, t_j]` with what it had latched
//! and latches `next`; the sample at `t_j` is either stepped on or lost.
//! - a lost Feedback: the controller coasts with the vector Command j
//!   carried and the loop sends V0 next (no decision on stale data), or,
//!   as the loop does now, it steps on the model's prediction of the lost
//!   sample (`DriveController::step_on_model`) and the next Command carries
//!   that decision;
//! - an overrun: no Command for m periods, the drive lets the last vector
//!   expire and applies V0, the controller coasts m times with V0, the next
//!   Command carries V0.
//!
//! Bounds (the measured figures are printed with `--nocapture`): in the
//! steady windows (0.2-0.3 s and 0.4-0.6 s) the worst |w - w*| exceeds the
//! full run's (15.6 rpm) by at most 3 % of the set-point (measured: 20.7,
//! 29.0, 26.4 rpm for the three patterns), and the mean over the last 0.1 s
//! is within 0.2 % of it (measured within 0.06 %). Without coasting the
//! same losses leave the estimator and observers a period behind at every
//! gap (every 3rd lost: the motor ends near standstill); that run is printed
//! beside it and must be farther from the full run.

use pmsm_control::{DriveConfig, DriveController, FtcFtdo, FtcFtdoConfig, SpeedReference};
use pmsm_core::units::{rad_s_to_rpm, rpm_to_rad_s};
use pmsm_core::VoltageVector;
use pmsm_plant::{LoadEvent, Plant, PlantConfig};

const SPEED_RPM: f64 = 1000.0;
const PERIODS: usize = 12_000; // 0.6 s
const LOAD_AT_S: f64 = 0.3;
const SETTLED_FROM: usize = 2_000; // 0.1 s
const LAST_WINDOW: usize = 2_000; // the last 0.1 s
/// Extra steady-state deviation allowed over the full run's, of the set-point.
const STEADY_EXTRA: f64 = 0.03;
const MEAN_BAND: f64 = 0.002;

/// What happens at period j.
#[derive(Clone, Copy, PartialEq)]
enum Period {
    Sampled,
    LostFeedback,
    Missed,
}

#[derive(Clone, Copy, PartialEq)]
enum Policy {
    Coast,
    /// The loop today: a lost sample is bridged by a step on the model's
    /// prediction of it (`DriveController::step_on_model`), whose decision
    /// the next Command carries; missed periods coast as with `Coast`.
    Model,
    /// The old loop: skip the controller on a gap, V0 next, no history fix.
    Skip,
}

fn drive() -> DriveController {
    let cfg = DriveConfig::default();
    let speed = FtcFtdo::new(FtcFtdoConfig::default(), &cfg.motor).unwrap();
    DriveController::new(cfg, speed.into()).unwrap()
}

/// True speed at each period, rpm.
fn run(pattern: impl Fn(usize) -> Period, policy: Policy) -> Vec<f64> {
    let mut plant = Plant::new(PlantConfig::default());
    plant
        .load_stand()
        .schedule(LoadEvent::Step {
            at_s: LOAD_AT_S,
            torque_nm: 2.0,
        })
        .unwrap();
    let mut drive = drive();
    let reference = SpeedReference {
        omega_ref_rad_s: rpm_to_rad_s(SPEED_RPM),
        omega_ref_dot_rad_s2: 0.0,
    };
    let mut next = VoltageVector::V0;
    let mut speed = Vec::with_capacity(PERIODS);
    for j in 0..PERIODS {
        let what = pattern(j);
        // No Command in a missed period: the last vector expires after its
        // period and the drive applies V0 (docs/protocol.md).
        let sent = if what == Period::Missed {
            VoltageVector::V0
        } else {
            next
        };
        if j == 0 {
            plant.advance(0.0, sent);
        } else {
            plant.advance_period(sent);
        }
        speed.push(rad_s_to_rpm(plant.state().omega_m_rad_s));
        match (what, policy) {
            (Period::LostFeedback, Policy::Model) => {
                next = drive.step_on_model(sent, &reference).vector;
            }
            (Period::Sampled, _) => {
                if policy != Policy::Skip {
                    drive.record_sent(sent);
                }
                next = drive.step(&plant.sample(), &reference).vector;
            }
            (_, Policy::Coast | Policy::Model) => {
                drive.coast(sent);
                next = VoltageVector::V0;
            }
            (_, Policy::Skip) => next = VoltageVector::V0,
        }
    }
    speed
}

/// Steady windows: before the load step, and after its recovery.
const STEADY_WINDOWS: [(usize, usize); 2] = [(4_000, 6_000), (8_000, PERIODS)];

struct Figures {
    /// Worst |w - w*| in the steady windows, rpm.
    steady_worst_rpm: f64,
    /// Mean speed over the last 0.1 s, rpm.
    final_mean_rpm: f64,
    /// Worst |w - w_full| from 0.1 s on (includes the load transient), rpm.
    from_full_worst_rpm: f64,
}

fn figures(full: &[f64], other: &[f64]) -> Figures {
    let steady_worst_rpm = STEADY_WINDOWS
        .iter()
        .flat_map(|&(a, b)| &other[a..b])
        .map(|w| (w - SPEED_RPM).abs())
        .fold(0.0, f64::max);
    let from_full_worst_rpm = full[SETTLED_FROM..]
        .iter()
        .zip(&other[SETTLED_FROM..])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let tail = &other[PERIODS - LAST_WINDOW..];
    Figures {
        steady_worst_rpm,
        final_mean_rpm: tail.iter().sum::<f64>() / tail.len() as f64,
        from_full_worst_rpm,
    }
}

fn check(name: &str, pattern: impl Fn(usize) -> Period + Copy) {
    let full_run = run(|_| Period::Sampled, Policy::Coast);
    let full = figures(&full_run, &full_run);
    let coasted = figures(&full_run, &run(pattern, Policy::Coast));
    let skipped = figures(&full_run, &run(pattern, Policy::Skip));
    for (what, f) in [
        ("full", &full),
        ("coasting", &coasted),
        ("skipping", &skipped),
    ] {
        println!(
            "{name}, {what}: steady worst {:.2} rpm, final mean {:.2} rpm, worst from the full \
             run {:.2} rpm",
            f.steady_worst_rpm, f.final_mean_rpm, f.from_full_worst_rpm
        );
    }
    assert!(
        coasted.steady_worst_rpm <= full.steady_worst_rpm + STEADY_EXTRA * SPEED_RPM,
        "{name}"
    );
    assert!(
        (coasted.final_mean_rpm - SPEED_RPM).abs() <= MEAN_BAND * SPEED_RPM,
        "{name}"
    );
    assert!(
        coasted.from_full_worst_rpm < skipped.from_full_worst_rpm,
        "{name}"
    );
}

#[test]
fn every_tenth_feedback_lost_stays_close_to_the_full_run() {
    check("every 10th lost", |j| {
        if j > 0 && j % 10 == 0 {
            Period::LostFeedback
        } else {
            Period::Sampled
        }
    });
}

#[test]
fn every_third_feedback_lost_stays_close_to_the_full_run() {
    check("every 3rd lost", |j| {
        if j > 0 && j % 3 == 0 {
            Period::LostFeedback
        } else {
            Period::Sampled
        }
    });
}

#[test]
fn overruns_of_four_periods_stay_close_to_the_full_run() {
    // 4 missed periods (200 us) every 5 ms.
    check("4 missed every 100", |j| {
        if j > 0 && j % 100 < 4 {
            Period::Missed
        } else {
            Period::Sampled
        }
    });
}

#[test]
fn recording_the_sent_vector_changes_nothing_when_it_was_the_output() {
    let with = run(|_| Period::Sampled, Policy::Coast);
    let without = run(|_| Period::Sampled, Policy::Skip);
    assert_eq!(with, without);
    assert_eq!(with.len(), PERIODS);
}

#[test]
fn bursts_of_losses_bridged_on_the_model_beat_coasting_on_v0() {
    // 40 % of the samples lost, in bursts of 4 (as under qemu TCG): on V0
    // the flux stops at every burst while the rotor turns on; decided on
    // the model, the drive keeps its torque.
    let pattern = |j: usize| {
        if j > 0 && (3..7).contains(&(j % 10)) {
            Period::LostFeedback
        } else {
            Period::Sampled
        }
    };
    let full_run = run(|_| Period::Sampled, Policy::Coast);
    let full = figures(&full_run, &full_run);
    let on_v0 = figures(&full_run, &run(pattern, Policy::Coast));
    let on_model = figures(&full_run, &run(pattern, Policy::Model));
    for (what, f) in [
        ("full", &full),
        ("coasting on V0", &on_v0),
        ("on the model", &on_model),
    ] {
        println!(
            "bursts of 4 lost, {what}: steady worst {:.2} rpm, final mean {:.2} rpm, worst from \
             the full run {:.2} rpm",
            f.steady_worst_rpm, f.final_mean_rpm, f.from_full_worst_rpm
        );
    }
    assert!(on_model.steady_worst_rpm <= full.steady_worst_rpm + STEADY_EXTRA * SPEED_RPM);
    assert!((on_model.final_mean_rpm - SPEED_RPM).abs() <= MEAN_BAND * SPEED_RPM);
    assert!(on_model.steady_worst_rpm < on_v0.steady_worst_rpm);
}
