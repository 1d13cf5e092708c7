//! `pmsmctl speed RPM [--ramp RPM_S] [--wait [--band RPM] [--timeout S]]`.

use crate::band::{default_band_rpm, SpeedBand, Verdict};
use crate::exit::Failure;
use anyhow::{Context, Result};
use pmsm_api::{Action, ClientError, Field, Subscription};
use pmsm_core::SAMPLE_PERIOD_S;
use std::path::Path;
use std::time::{Duration, Instant};

/// Telemetry rate while waiting, windows per second of loop time.
const WAIT_RATE_HZ: f64 = 500.0;

/// Options of `speed`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Speed set-point, mechanical rpm (refused outside the daemon's limit).
    #[arg(value_name = "RPM", allow_negative_numbers = true, value_parser = crate::band::finite)]
    pub rpm: f64,
    /// Ramp towards it at this rate, rpm/s [default: the daemon's
    /// acceleration limit].
    #[arg(long, value_name = "RPM_S", allow_negative_numbers = true, value_parser = crate::band::positive)]
    pub ramp: Option<f64>,
    /// Return only when the speed is within the band (every sample of a
    /// telemetry window, and the reference); print how long it took.
    #[arg(long)]
    pub wait: bool,
    /// Half-width of the band, rpm [default: 2 % of RPM, at least 5].
    #[arg(long, value_name = "RPM", requires = "wait", value_parser = crate::band::positive)]
    pub band: Option<f64>,
    /// Give up waiting after this many seconds (wall clock): exit code 4.
    #[arg(long, value_name = "S", default_value_t = 30.0, requires = "wait", value_parser = crate::band::positive)]
    pub timeout: f64,
}

/// Sends the set-point; with `--wait`, follows the telemetry until the
/// speed is in its band.
pub fn run(socket: &Path, args: &Args) -> Result<()> {
    let action = Action::Speed {
        rpm: args.rpm,
        ramp_rpm_s: args.ramp,
    };
    let done = format!("speed set-point {} rpm", args.rpm);
    let client = crate::daemon::connect(socket)?;
    if !args.wait {
        let mut client = client;
        super::apply(&mut client, action, &done)?;
        return Ok(());
    }
    let band = SpeedBand {
        setpoint_rpm: args.rpm,
        band_rpm: args.band.unwrap_or_else(|| default_band_rpm(args.rpm)),
    };
    let mut sub = client
        .subscribe(
            WAIT_RATE_HZ,
            Some(vec![Field::SpeedRpm, Field::SpeedRefRpm]),
        )
        .context("subscribe")?;
    let started = Instant::now();
    let applied = super::apply(sub.client(), action, &done)?.unwrap_or(0);
    let reached = wait_in_band(
        &mut sub,
        band,
        applied,
        Duration::from_secs_f64(args.timeout),
    )?;
    println!(
        "in band ({} +- {} rpm) after {:.4} s of loop time ({:.3} s wall clock)",
        band.setpoint_rpm,
        band.band_rpm,
        reached.loop_s,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// When the speed got there.
#[derive(Debug, Clone, Copy)]
pub struct Reached {
    /// Loop time from the command to the end of the first window inside the
    /// band, s.
    pub loop_s: f64,
}

/// Reads windows of `sub` until one lies in `band`, counting loop time from
/// period `from_period`; fails if the drive stops running, times out with
/// [`Failure::Timeout`] after `timeout` of wall-clock time.
pub fn wait_in_band(
    sub: &mut Subscription,
    band: SpeedBand,
    from_period: u64,
    timeout: Duration,
) -> Result<Reached> {
    let deadline = Instant::now() + timeout;
    let mut last_speed = None;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(timed_out(band, timeout, last_speed));
        }
        sub.client().set_timeout(Some(left))?;
        let w = match sub.next_window() {
            Ok(w) => w,
            Err(ClientError::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return Err(timed_out(band, timeout, last_speed));
            }
            Err(e) => return Err(e).context("telemetry"),
        };
        if w.period < from_period {
            continue;
        }
        last_speed = w.values.get(&Field::SpeedRpm).map(|s| s.last);
        match band.judge(&w) {
            Verdict::Inside => {
                return Ok(Reached {
                    loop_s: (w.period - from_period) as f64 * SAMPLE_PERIOD_S,
                })
            }
            Verdict::Outside => {}
            Verdict::NotRunning(why) => anyhow::bail!(
                "{why}: the speed cannot reach {} rpm (`pmsmctl enable` first; `pmsmctl status` for faults)",
                band.setpoint_rpm
            ),
        }
    }
}

fn timed_out(band: SpeedBand, timeout: Duration, last_speed: Option<f64>) -> anyhow::Error {
    let last = last_speed
        .map(|v| format!("; last speed {v:.1} rpm"))
        .unwrap_or_else(|| "; no telemetry".into());
    Failure::Timeout(format!(
        "the speed was not within {} +- {} rpm after {:.1} s{last}",
        band.setpoint_rpm,
        band.band_rpm,
        timeout.as_secs_f64()
    ))
    .into()
}
