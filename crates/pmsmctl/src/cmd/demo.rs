//! `pmsmctl demo`: the paper's scenario through the service, on any
//! machine. It starts pmsmd in this process on the embedded drive (a socket
//! in a fresh temporary directory), then acts like any client: enable,
//! 1000 rpm, a 2 N m load step 0.3 s later, 0.3 s more; it shows the run
//! live (the monitor's view), judges it with the experiment's metrics,
//! writes the windows as CSV and their figure as PNG, disables the drive
//! and stops the daemon. Exit 0 only if every check held.

use crate::cmd::monitor::View;
use crate::cmd::step::fmt_ms;
use crate::step_metrics::{load_step, speed_step, LoadStepMetrics, SpeedLog, SpeedStepMetrics};
use anyhow::{Context, Result};
use pmsm_api::{Action, Client, ControllerKind, Field, Subscription};
use pmsm_core::SAMPLE_PERIOD_S;
use pmsm_experiment::Scenario;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Options of `demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Directory for the CSV, the metrics (JSON) and the figure (created if
    /// missing).
    #[arg(long, value_name = "DIR", default_value = "pmsm-demo")]
    pub out: PathBuf,
    /// Simulated seconds per wall-clock second, or `max`: as fast as it
    /// computes.
    #[arg(long, value_name = "X|max", default_value = "1", value_parser = parse_pace)]
    pub pace: pmsmd::Pace,
    /// The speed controller: pi, p-eso, ftc-ftdo or ftc-ftdo-plus.
    #[arg(long, value_name = "NAME", default_value = "ftc-ftdo", value_parser = crate::cmd::controller::parse_controller)]
    pub controller: ControllerKind,
    /// Telemetry windows per second of loop time (each keeps its minimum
    /// and maximum, so dips and peaks are exact; times resolve to one
    /// window).
    #[arg(long, value_name = "HZ", default_value_t = 4000.0, value_parser = crate::band::positive)]
    pub rate: f64,
    /// One line per 50 ms of loop time instead of the chart, even on a
    /// terminal.
    #[arg(long)]
    pub lines: bool,
}

fn parse_pace(s: &str) -> Result<pmsmd::Pace, String> {
    s.parse()
}

/// The fields the demo follows.
const FIELDS: [Field; 6] = [
    Field::SpeedRpm,
    Field::SpeedRefRpm,
    Field::TeNm,
    Field::TeRefNm,
    Field::LoadNm,
    Field::PsiWb,
];

/// Runs the demo.
pub fn run(args: &Args) -> Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    crate::hil::init_logging();
    let scratch = Scratch::new()?;
    let mut config = pmsmd::Config::default();
    config.drive.pace = args.pace;
    config.controller.name = args.controller;
    config.socket.path = Some(scratch.0.join("pmsmd.sock"));
    config.realtime.lock_memory = false;
    // The paper's speed command is a step: let the set-point jump (the
    // torque limit bounds the acceleration).
    config.limits.accel_rpm_s = 1e6;
    // Room for every window of the run on this connection: a demo on a busy
    // machine may be descheduled for a while, and a lost window fails it.
    let windows = args.rate * Scenario::paper().duration_s;
    config.telemetry.connection_queue = (windows * 2.0).clamp(16_384.0, 1e6) as usize;
    eprintln!(
        "demo: starting pmsmd on the embedded drive (pace {}, controller {})",
        args.pace, args.controller
    );
    let daemon = pmsmd::Daemon::start(config).context("cannot start pmsmd")?;
    let wall = Instant::now();
    let run = scenario(daemon.socket_path(), args);
    let shutdown = daemon.shutdown();
    let socket_gone = !scratch.0.join("pmsmd.sock").exists();
    let mut outcome = run?;
    let wall_s = wall.elapsed().as_secs_f64();

    let mut checks = std::mem::take(&mut outcome.checks);
    checks.push(Check::new(
        "the daemon shut down cleanly and removed its socket",
        shutdown.is_ok() && socket_gone,
        match &shutdown {
            Ok(()) => String::new(),
            Err(e) => e.to_string(),
        },
    ));
    print_report(args, &outcome, wall_s);
    let metrics_path = args.out.join("metrics.json");
    let json = serde_json::json!({
        "controller": args.controller.key(),
        "pace": args.pace.to_string(),
        "speed_step": outcome.speed.ok(),
        "load_step": outcome.load.ok(),
        "wall_s": wall_s,
    });
    std::fs::write(&metrics_path, format!("{json:#}\n"))
        .with_context(|| format!("cannot write {}", metrics_path.display()))?;
    let plots = write_figures(args, &outcome.csv, outcome.step_at_s, outcome.load_after_s);
    checks.push(Check::new(
        "the figures were written",
        plots.is_ok(),
        plots
            .as_ref()
            .err()
            .map(|e| format!("{e:#}"))
            .unwrap_or_default(),
    ));
    let mut files = vec![
        outcome.csv.display().to_string(),
        metrics_path.display().to_string(),
    ];
    files.extend(plots.iter().flatten().map(|p| p.display().to_string()));
    println!("wrote {}", files.join(", "));
    let failed: Vec<&Check> = checks.iter().filter(|c| !c.ok).collect();
    for c in &checks {
        let detail = if c.detail.is_empty() {
            String::new()
        } else {
            format!(" ({})", c.detail)
        };
        println!(
            "  [{}] {}{detail}",
            if c.ok { "ok" } else { "FAILED" },
            c.what
        );
    }
    if failed.is_empty() {
        println!("demo: all {} checks passed", checks.len());
        Ok(())
    } else {
        anyhow::bail!("demo: {} of {} checks failed", failed.len(), checks.len())
    }
}

/// The paper's three views (whole run, start-up, load step; like
/// `experiment paper --plots`), time from the speed step.
fn write_figures(args: &Args, csv: &Path, step_at_s: f64, load: f64) -> Result<Vec<PathBuf>> {
    use crate::figure::{draw, Span};
    let table = crate::recording::Table::read(csv)?;
    let paper = Scenario::paper();
    let views = [
        ("demo.png", "whole run", None),
        ("demo-start-up.png", "start-up", Some((0.0, 0.025))),
        (
            "demo-load-step.png",
            "load step",
            Some((load - 0.002, load + 0.02)),
        ),
    ];
    let mut written = Vec::new();
    for (name, what, window_s) in views {
        let png = args.out.join(name);
        let title = format!(
            "{} through pmsmd, {what}: {:.0} rpm step at 0 s, {:.0} N m load at {:.4} s",
            args.controller.label(),
            paper.speed_ref_rpm,
            paper.load_torque_nm,
            load
        );
        let span = Span {
            zero_s: step_at_s,
            window_s,
        };
        draw(&table, &png, &title, span)
            .with_context(|| format!("cannot draw {}", png.display()))?;
        written.push(png);
    }
    Ok(written)
}

/// A temporary directory for the socket, removed at the end.
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> Result<Scratch> {
        let dir = std::env::temp_dir().join(format!("pmsmctl-demo-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        Ok(Scratch(dir))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// One verdict of the demo.
struct Check {
    what: &'static str,
    ok: bool,
    detail: String,
}

impl Check {
    fn new(what: &'static str, ok: bool, detail: String) -> Check {
        Check { what, ok, detail }
    }
}

/// What the scenario measured.
struct Outcome {
    speed: Result<SpeedStepMetrics, crate::step_metrics::StepError>,
    load: Result<LoadStepMetrics, crate::step_metrics::StepError>,
    csv: PathBuf,
    /// Loop time of the speed step, s.
    step_at_s: f64,
    /// The load step's loop time after the speed step, s (0.3 s plus the
    /// time the request took).
    load_after_s: f64,
    checks: Vec<Check>,
}

/// The paper's scenario through the socket at `socket`.
fn scenario(socket: &Path, args: &Args) -> Result<Outcome> {
    let paper = Scenario::paper();
    let mut client = Client::connect(socket, Some(crate::daemon::REPLY_TIMEOUT))?;
    let status = client.status().context("status")?;
    let mut sub = client
        .subscribe(args.rate, Some(FIELDS.to_vec()))
        .context("subscribe")?;
    let chart = !args.lines && std::io::stdout().is_terminal();
    let csv = args.out.join("demo.csv");
    let mut view = View::new(chart, paper.duration_s, 0.05, Some(&csv))?;
    view.set_status(&status);

    super::apply(sub.client(), Action::Enable, "enabled")?;
    let step_at = super::apply(
        sub.client(),
        Action::Speed {
            rpm: paper.speed_ref_rpm,
            ramp_rpm_s: None,
        },
        &format!("speed {} rpm", paper.speed_ref_rpm),
    )?
    .context("pmsmd did not say when it applied the speed")?;
    let periods = |s: f64| (s / SAMPLE_PERIOD_S).round() as u64;
    let mut speed_log = SpeedLog::default();
    follow(
        &mut sub,
        &mut view,
        step_at + periods(paper.load_step_at_s),
        |w| {
            speed_log.push(w, step_at);
        },
    )?;
    let load_at = super::apply(
        sub.client(),
        Action::Load {
            nm: paper.load_torque_nm,
            rise_s: None,
        },
        &format!("load {} N m", paper.load_torque_nm),
    )?
    .context("pmsmd did not say when it applied the load")?;
    let mut load_log = SpeedLog::default();
    let end = load_at + periods(paper.duration_s - paper.load_step_at_s);
    follow(&mut sub, &mut view, end, |w| {
        load_log.push(w, load_at);
    })?;
    let after = sub.client().status().context("status")?;
    view.set_status(&after);
    let summary = view.finish()?;
    eprintln!("{summary}");
    super::apply(sub.client(), Action::Disable, "disabled")?;

    let band = paper.settling_band_fraction * paper.speed_ref_rpm;
    let resolution_ms = 1e3 / args.rate;
    let ripple_window_s = paper.load_step_at_s - paper.ripple_window_start_s;
    let speed = speed_step(
        &speed_log,
        0.0,
        paper.speed_ref_rpm,
        band,
        ripple_window_s,
        resolution_ms,
    );
    let load = load_step(&load_log, paper.speed_ref_rpm, band, resolution_ms);
    let lost = speed_log.lost_samples + load_log.lost_samples;
    let l = &after.loop_status;
    let checks = vec![
        Check::new(
            "telemetry complete (no window lost)",
            lost == 0,
            format!("{lost} samples lost"),
        ),
        Check::new(
            "the speed settled within 2 % of 1000 rpm before the load step",
            speed.as_ref().is_ok_and(|m| m.settling_ms.is_some()),
            speed
                .as_ref()
                .map_or_else(|e| e.to_string(), |m| fmt_ms(m.settling_ms)),
        ),
        Check::new(
            "the speed recovered into the band after the load step",
            load.as_ref().is_ok_and(|m| m.recovery_ms.is_some()),
            load.as_ref()
                .map_or_else(|e| e.to_string(), |m| fmt_ms(m.recovery_ms)),
        ),
        Check::new(
            "the drive ran without a fault",
            after.faults.count == 0 && after.state == "running",
            format!("state {}, {} faults", after.state, after.faults.count),
        ),
        Check::new(
            "no Feedback lost or late",
            l.lost_feedback == 0 && l.late_feedback == 0,
            format!("{} lost, {} late", l.lost_feedback, l.late_feedback),
        ),
    ];
    Ok(Outcome {
        speed,
        load,
        csv,
        step_at_s: step_at as f64 * SAMPLE_PERIOD_S,
        load_after_s: load_at.saturating_sub(step_at) as f64 * SAMPLE_PERIOD_S,
        checks,
    })
}

/// Feeds windows to the view and to `each` until one ends at or after
/// period `until`.
fn follow(
    sub: &mut Subscription,
    view: &mut View,
    until: u64,
    mut each: impl FnMut(&pmsm_api::TelemetryWindow),
) -> Result<()> {
    sub.client().set_timeout(Some(Duration::from_secs(10)))?;
    loop {
        let w = sub.next_window().context("telemetry")?;
        view.push(&w)?;
        each(&w);
        if w.period >= until {
            return Ok(());
        }
    }
}

fn print_report(args: &Args, outcome: &Outcome, wall_s: f64) {
    let (speed, load) = (&outcome.speed, &outcome.load);
    println!(
        "\n{} through pmsmd (pace {}): 0 -> 1000 rpm, 2 N m {:.4} s later (the loop applied it then), 0.3 s more; {wall_s:.2} s of wall-clock time",
        args.controller.label(),
        args.pace,
        outcome.load_after_s
    );
    match speed {
        Ok(m) => println!(
            "  speed step: settling {}, overshoot {:.2} %, ripple {:.1} rpm (0.2 .. 0.3 s)",
            fmt_ms(m.settling_ms),
            m.overshoot_pct,
            m.ripple_rpm
        ),
        Err(e) => println!("  speed step: not judged: {e}"),
    }
    match load {
        Ok(m) => println!(
            "  load step:  drop {:.1} rpm, recovery {}",
            m.drop_rpm,
            fmt_ms(m.recovery_ms)
        ),
        Err(e) => println!("  load step: not judged: {e}"),
    }
    if let Some(p) = pmsm_experiment::paper_table4(args.controller) {
        println!(
            "  the paper (Table 4, its test bench): settling {} ms, overshoot {} %, ripple {} rpm, drop {} rpm, recovery {} ms",
            p.settling_ms, p.overshoot_pct, p.ripple_rpm, p.drop_rpm, p.recovery_ms
        );
    }
    println!(
        "  from the loop's speed estimate, what a drive controller sees; times resolve to one telemetry window ({:.3} ms); `pmsmctl experiment paper` measures the plant's true speed sample by sample",
        1e3 / args.rate
    );
}
