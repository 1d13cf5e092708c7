//! The loop's recovery policy (`pmsm_rt::policy`) on the real plant: the
//! paper scenario (0 -> 1000 rpm, 2 N m at 0.3 s, to 0.6 s, FTC+FTDO) with
//! samples lost and periods missed the way the free-running loop loses
//! them, against the full run.
//!
//! The rig runs the loop's period on the plant, one sample of delay:
//! Command j carries the last decision (enable = 0 after the policy put the
//! loop in its safe state: the gates off); the plant advances over
//! `[t_{j-1}, t_j]` with what it had latched and latches Command j; the
//! sample at `t_j` arrives or is lost. A missed period sends no Command:
//! the drive lets the vector expire and turns its gates off (no zero-vector
//! grace, the drive's default; the vector's lifetime past the period
//! boundary is not modelled), and the loop reports the run of missed
//! periods when it wakes. Every event goes to `Recovery::decide` with the
//! loop's default limits and every decision runs through `Action::apply`,
//! as in the loop: what is checked here is what the product does.
//!
//! Bounds (the measured figures are printed with
//! `cargo test -p pmsm-hil-tests --test coast_closed_loop -- --nocapture`):
//! with lost samples, in the steady windows (0.2-0.3 s and 0.4-0.6 s) the
//! worst |w - w*| exceeds the full run's (15.6 rpm) by at most 3 % of the
//! set-point (measured: 15.8, 17.9, 16.0 rpm for every 10th, every 3rd and
//! bursts of 4 lost), and the mean over the last 0.1 s is within 0.2 % of
//! it. With 4 periods missed in every 100 the gates are off 4 % of the time
//! (no torque acts, the flux observer restarts after each gap): at most 7 %
//! and 1 % (measured: 64.0 rpm, mean 994.2 rpm). The baseline beside it is a loop without a
//! recovery policy (no step on a gap, V0 next, the history not told what
//! the drive got); it must be farther from the full run.

use pmsm_control::{DriveConfig, DriveController, FtcFtdo, FtcFtdoConfig, SpeedReference};
use pmsm_core::units::{rad_s_to_rpm, rpm_to_rad_s};
use pmsm_core::VoltageVector;
use pmsm_plant::{InverterCommand, LoadCommand, Plant, PlantConfig};
use pmsm_rt::policy::{Action, Event, PolicyLimits, Recovery};
use pmsm_rt::{LoopState, RtConfig};

const SPEED_RPM: f64 = 1000.0;
const PERIODS: usize = 12_000; // 0.6 s
const LOAD_AT_S: f64 = 0.3;
const SETTLED_FROM: usize = 2_000; // 0.1 s
const LAST_WINDOW: usize = 2_000; // the last 0.1 s
/// How far a run with gaps may be from the full run.
#[derive(Clone, Copy)]
struct Bounds {
    /// Extra steady-state deviation over the full run's, of the set-point.
    steady_extra: f64,
    /// Mean over the last 0.1 s, off the set-point, of the set-point.
    mean_band: f64,
}

/// Lost samples, bridged on the model.
const LOSSES: Bounds = Bounds {
    steady_extra: 0.03,
    mean_band: 0.002,
};
/// Missed periods: the gates are off in them, so no torque acts.
const OVERRUNS: Bounds = Bounds {
    steady_extra: 0.07,
    mean_band: 0.01,
};

/// What happens at period j.
#[derive(Clone, Copy, PartialEq)]
enum Period {
    Sampled,
    LostFeedback,
    Missed,
}

/// Who decides what the controller does on a gap.
#[derive(Clone, Copy, PartialEq)]
enum Loop {
    /// The product's recovery policy.
    Policy,
    /// No policy: skip the controller on a gap, V0 next, no history fix.
    Skip,
}

fn drive() -> DriveController {
    let cfg = DriveConfig::default();
    let speed = FtcFtdo::new(FtcFtdoConfig::default(), &cfg.motor).unwrap();
    DriveController::new(cfg, speed.into()).unwrap()
}

/// The plant with the paper's load step.
fn plant() -> Plant {
    let mut plant = Plant::new(PlantConfig::default());
    plant
        .load_stand()
        .schedule(LoadCommand::Step {
            at_s: LOAD_AT_S,
            torque_nm: 2.0,
        })
        .unwrap();
    plant
}

/// The loop's side of one run: the controller, its policy and the vector
/// the next Command carries.
struct Controller {
    drive: DriveController,
    recovery: Recovery,
    state: LoopState,
    next: VoltageVector,
    reference: SpeedReference,
    mode: Loop,
}

impl Controller {
    fn new(mode: Loop) -> Controller {
        let mut recovery = Recovery::new(PolicyLimits::of(&RtConfig::default()));
        let enable = recovery.decide(LoopState::Disabled, Event::Enable);
        Controller {
            drive: drive(),
            recovery,
            state: enable.state_after(LoopState::Disabled),
            next: VoltageVector::V0,
            reference: SpeedReference {
                omega_ref_rad_s: rpm_to_rad_s(SPEED_RPM),
                omega_ref_dot_rad_s2: 0.0,
            },
            mode,
        }
    }

    /// What Command j carries to the inverter, and as a vector.
    fn command(&self) -> (InverterCommand, VoltageVector) {
        if self.state == LoopState::Running {
            (InverterCommand::Vector(self.next), self.next)
        } else {
            (InverterCommand::GatesOff, VoltageVector::V0)
        }
    }

    /// One event of the period; `sent` is what Command j carried.
    fn handle(&mut self, event: Event, sent: VoltageVector) {
        if self.mode == Loop::Skip {
            self.next = match event {
                Event::Feedback(sample) => self.drive.step(&sample, &self.reference).vector,
                _ => VoltageVector::V0,
            };
            return;
        }
        let decision = self.recovery.decide(self.state, event);
        let output = decision
            .action
            .apply(&mut self.drive, sent, &self.reference);
        self.next = decision.action.next_vector(output.as_ref(), self.next);
        self.state = decision.state_after(self.state);
        assert!(
            !matches!(decision.action, Action::Resync),
            "the patterns stay within max_coast"
        );
    }
}

/// True speed at each period, rpm.
fn run(pattern: impl Fn(usize) -> Period, mode: Loop) -> Vec<f64> {
    let mut plant = plant();
    let mut controller = Controller::new(mode);
    let mut missed = 0;
    let mut speed = Vec::with_capacity(PERIODS);
    for j in 0..PERIODS {
        let what = pattern(j);
        if what == Period::Missed {
            // No Command: the vector expires, the gates go off.
            plant.advance_period_inverter(InverterCommand::GatesOff);
            speed.push(rad_s_to_rpm(plant.state().omega_m_rad_s));
            missed += 1;
            continue;
        }
        if missed > 0 {
            controller.handle(Event::Missed { periods: missed }, VoltageVector::V0);
            missed = 0;
        }
        let (command, sent) = controller.command();
        if j == 0 {
            plant.try_advance_inverter(0.0, command).unwrap();
        } else {
            plant.advance_period_inverter(command);
        }
        speed.push(rad_s_to_rpm(plant.state().omega_m_rad_s));
        let event = match what {
            Period::Sampled => Event::Feedback(plant.sample()),
            _ => Event::Lost,
        };
        controller.handle(event, sent);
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

fn check(name: &str, bounds: Bounds, pattern: impl Fn(usize) -> Period + Copy) {
    let full_run = run(|_| Period::Sampled, Loop::Policy);
    let full = figures(&full_run, &full_run);
    let with_policy = figures(&full_run, &run(pattern, Loop::Policy));
    let skipped = figures(&full_run, &run(pattern, Loop::Skip));
    for (what, f) in [
        ("full", &full),
        ("recovery policy", &with_policy),
        ("skipping", &skipped),
    ] {
        println!(
            "{name}, {what}: steady worst {:.2} rpm, final mean {:.2} rpm, worst from the full \
             run {:.2} rpm",
            f.steady_worst_rpm, f.final_mean_rpm, f.from_full_worst_rpm
        );
    }
    assert!(
        with_policy.steady_worst_rpm <= full.steady_worst_rpm + bounds.steady_extra * SPEED_RPM,
        "{name}"
    );
    assert!(
        (with_policy.final_mean_rpm - SPEED_RPM).abs() <= bounds.mean_band * SPEED_RPM,
        "{name}"
    );
    assert!(
        with_policy.from_full_worst_rpm < skipped.from_full_worst_rpm,
        "{name}"
    );
}

#[test]
fn every_tenth_feedback_lost_stays_close_to_the_full_run() {
    check("every 10th lost", LOSSES, |j| {
        if j > 0 && j % 10 == 0 {
            Period::LostFeedback
        } else {
            Period::Sampled
        }
    });
}

#[test]
fn every_third_feedback_lost_stays_close_to_the_full_run() {
    check("every 3rd lost", LOSSES, |j| {
        if j > 0 && j % 3 == 0 {
            Period::LostFeedback
        } else {
            Period::Sampled
        }
    });
}

#[test]
fn bursts_of_four_lost_feedbacks_stay_close_to_the_full_run() {
    // 40 % of the samples lost, in bursts of 4 (as under qemu TCG).
    check("bursts of 4 lost", LOSSES, |j| {
        if j > 0 && (3..7).contains(&(j % 10)) {
            Period::LostFeedback
        } else {
            Period::Sampled
        }
    });
}

#[test]
fn overruns_of_four_periods_stay_close_to_the_full_run() {
    // 4 missed periods (200 us) every 5 ms.
    check("4 missed every 100", OVERRUNS, |j| {
        if j > 0 && j % 100 < 4 {
            Period::Missed
        } else {
            Period::Sampled
        }
    });
}

#[test]
fn recording_the_sent_vector_changes_nothing_when_it_was_the_output() {
    let with = run(|_| Period::Sampled, Loop::Policy);
    let without = run(|_| Period::Sampled, Loop::Skip);
    assert_eq!(with, without);
    assert_eq!(with.len(), PERIODS);
}
