//! `pmsmctl step speed RPM` and `pmsmctl step load NM`: a step against the
//! running daemon, measured from its telemetry with the experiment's
//! metrics (settling time and overshoot; drop and recovery).

use crate::band::default_band_rpm;
use crate::step_metrics::{load_step, speed_step, SpeedLog};
use anyhow::{bail, Context, Result};
use pmsm_api::{Action, Field, Subscription};
use pmsm_core::SAMPLE_PERIOD_S;
use std::path::Path;
use std::time::{Duration, Instant};

/// The two steps.
#[derive(Debug, clap::Subcommand)]
pub enum Step {
    /// A speed step from the present set-point: settling time, overshoot.
    #[command(after_help = crate::cli::EXIT_CODES)]
    Speed(SpeedArgs),
    /// A load step at the present speed: speed drop, recovery time.
    #[command(after_help = crate::cli::EXIT_CODES)]
    Load(LoadArgs),
}

/// What both steps share.
#[derive(Debug, clap::Args)]
pub struct Common {
    /// Loop time to measure after the step, s.
    #[arg(long, value_name = "S", default_value_t = 0.3, value_parser = crate::band::positive)]
    pub seconds: f64,
    /// Half-width of the band, rpm [default: 2 % of the speed, at least 5].
    #[arg(long, value_name = "RPM", value_parser = crate::band::positive)]
    pub band: Option<f64>,
    /// Telemetry windows per second of loop time (each window keeps its
    /// minimum and maximum; the times are resolved to one window).
    #[arg(long, value_name = "HZ", default_value_t = 4000.0, value_parser = crate::band::positive)]
    pub rate: f64,
    /// Give up after this many seconds of wall-clock time: exit code 4.
    #[arg(long, value_name = "S", default_value_t = 60.0, value_parser = crate::band::positive)]
    pub timeout: f64,
    /// Print the metrics as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Options of `step speed`.
#[derive(Debug, clap::Args)]
pub struct SpeedArgs {
    /// The new set-point, rpm.
    #[arg(value_name = "RPM", allow_negative_numbers = true, value_parser = crate::band::finite)]
    pub rpm: f64,
    /// Ramp rate of the step, rpm/s [default: the daemon's acceleration
    /// limit].
    #[arg(long, value_name = "RPM_S", allow_negative_numbers = true, value_parser = crate::band::positive)]
    pub ramp: Option<f64>,
    #[command(flatten)]
    pub common: Common,
}

/// Options of `step load`.
#[derive(Debug, clap::Args)]
pub struct LoadArgs {
    /// The new load torque, N m.
    #[arg(value_name = "NM", allow_negative_numbers = true, value_parser = crate::band::finite)]
    pub nm: f64,
    #[command(flatten)]
    pub common: Common,
}

/// Runs the step and prints its metrics.
pub fn run(socket: &Path, step: &Step) -> Result<()> {
    let common = match step {
        Step::Speed(a) => &a.common,
        Step::Load(a) => &a.common,
    };
    let mut client = crate::daemon::connect(socket)?;
    let status = client.status().context("status")?;
    if status.state != "running" {
        bail!(
            "the drive is {}, not running: `pmsmctl enable` and a speed first",
            status.state
        );
    }
    let mut sub = client
        .subscribe(common.rate, Some(vec![Field::SpeedRpm, Field::SpeedRefRpm]))
        .context("subscribe")?;
    let resolution_ms = 1e3 / common.rate;
    let json = match step {
        Step::Speed(a) => {
            let from = status.speed_setpoint_rpm;
            let band = common.band.unwrap_or_else(|| default_band_rpm(a.rpm));
            let action = Action::Speed {
                rpm: a.rpm,
                ramp_rpm_s: a.ramp,
            };
            let log = measure(&mut sub, action, common)?;
            // The ripple over the last third of the measurement (the
            // paper: 0.2 .. 0.3 s of a 0.3 s settle).
            let m = speed_step(&log, from, a.rpm, band, common.seconds / 3.0, resolution_ms)?;
            println!(
                "speed step {from} -> {} rpm (band +- {band} rpm, telemetry windows of {resolution_ms:.3} ms): settling {}, overshoot {:.2} %, ripple {:.1} rpm",
                a.rpm,
                fmt_ms(m.settling_ms),
                m.overshoot_pct,
                m.ripple_rpm
            );
            serde_json::to_string(&m)
        }
        Step::Load(a) => {
            let reference = status.speed_setpoint_rpm;
            let band = common.band.unwrap_or_else(|| default_band_rpm(reference));
            if (status.speed_rpm - reference).abs() > band {
                eprintln!(
                    "warning: the speed ({:.1} rpm) is not in the band of its set-point ({reference} +- {band} rpm): not at steady state",
                    status.speed_rpm
                );
            }
            let action = Action::Load {
                nm: a.nm,
                rise_s: None,
            };
            let log = measure(&mut sub, action, common)?;
            let m = load_step(&log, reference, band, resolution_ms)?;
            println!(
                "load step {} -> {} N m at {reference} rpm (band +- {band} rpm, telemetry windows of {resolution_ms:.3} ms): drop {:.1} rpm, recovery {}",
                status.load_nm,
                a.nm,
                m.drop_rpm,
                fmt_ms(m.recovery_ms)
            );
            serde_json::to_string(&m)
        }
    };
    if common.json {
        println!("{}", json.context("cannot serialise the metrics")?);
    }
    Ok(())
}

/// `12.34 ms`, or `never (within the measurement)`.
pub fn fmt_ms(ms: Option<f64>) -> String {
    match ms {
        Some(ms) => format!("{ms:.2} ms"),
        None => "never (within the measurement)".to_string(),
    }
}

/// Sends `action` and logs the speed for `common.seconds` of loop time
/// from the period it was applied at.
fn measure(sub: &mut Subscription, action: Action, common: &Common) -> Result<SpeedLog> {
    let deadline = Instant::now() + crate::daemon::REPLY_TIMEOUT;
    let reply = sub.client().request_by(action, deadline).context("step")?;
    let Some(applied) = reply.body.applied_period else {
        bail!("pmsmd did not say at which period it applied the step");
    };
    let until = applied + (common.seconds / SAMPLE_PERIOD_S).round() as u64;
    let deadline = Instant::now() + Duration::from_secs_f64(common.timeout);
    let mut log = SpeedLog::default();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(crate::exit::Failure::Timeout(format!(
                "measured {:.3} s of the {} s asked for within {} s",
                log.span_s(),
                common.seconds,
                common.timeout
            ))
            .into());
        }
        sub.client().set_timeout(Some(left))?;
        let w = sub.next_window().context("telemetry")?;
        log.push(&w, applied);
        if w.period >= applied && w.state != "running" {
            bail!(
                "the drive left running during the step: it is {} (fault {})",
                w.state,
                w.fault_code
            );
        }
        if w.period >= until {
            return Ok(log);
        }
    }
}
