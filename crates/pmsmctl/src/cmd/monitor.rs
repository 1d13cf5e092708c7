//! `pmsmctl monitor`: a live view of the telemetry. On a terminal, a
//! braille chart of speed and reference over the last seconds under a few
//! lines of state; otherwise one line per window. `--csv FILE` records the
//! windows meanwhile.

use crate::chart::{self, Colour};
use crate::exit::Failure;
use anyhow::{Context, Result};
use pmsm_api::{ClientError, Field, FieldStat, Status, TelemetryWindow, ALL_FIELDS};
use std::collections::VecDeque;
use std::fmt::Write as _;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Longest silence of the telemetry before the monitor gives up.
const SILENCE: Duration = Duration::from_secs(5);
/// How often the chart is redrawn at most.
const FRAME: Duration = Duration::from_millis(50);
/// How often the monitor asks for the status (controller, loop counters).
const STATUS_EVERY: Duration = Duration::from_secs(1);

/// Options of `monitor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Telemetry windows per second of loop time.
    #[arg(long, value_name = "HZ", default_value_t = 20.0, value_parser = crate::band::positive)]
    pub rate: f64,
    /// Seconds of loop time the chart shows.
    #[arg(long, value_name = "S", default_value_t = 5.0, value_parser = crate::band::positive)]
    pub span: f64,
    /// Also write every window to this CSV file (last, min and max of each
    /// field).
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Stop after this many seconds (wall clock) [default: until Ctrl-C].
    #[arg(long, value_name = "S", value_parser = crate::band::positive)]
    pub seconds: Option<f64>,
    /// Stop after this many telemetry windows (whatever pace the loop runs
    /// at; with `--seconds`, whichever comes first).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub windows: Option<u64>,
    /// One line per window even on a terminal.
    #[arg(long)]
    pub lines: bool,
}

/// Follows the telemetry until Ctrl-C, `--seconds` or `--windows`.
pub fn run(socket: &Path, args: &Args) -> Result<()> {
    crate::interrupt::catch();
    let mut client = crate::daemon::connect(socket)?;
    let status = client.status().context("status")?;
    let mut sub = client.subscribe(args.rate, None).context("subscribe")?;
    sub.client().set_timeout(Some(Duration::from_millis(250)))?;
    let chart = !args.lines && std::io::stdout().is_terminal();
    let mut view = View::new(chart, args.span, 1.0 / args.rate, args.csv.as_deref())?;
    view.set_status(&status);
    let started = Instant::now();
    let until = args.seconds.map(Duration::from_secs_f64);
    let mut last_window = Instant::now();
    let mut last_status = Instant::now();
    let mut received: u64 = 0;
    let outcome = loop {
        if crate::interrupt::interrupted()
            || view.stdout_closed()
            || until.is_some_and(|u| started.elapsed() >= u)
            || args.windows.is_some_and(|n| received >= n)
        {
            break Ok(());
        }
        match sub.next_window() {
            Ok(w) => {
                last_window = Instant::now();
                received += 1;
                if let Err(e) = view.push(&w) {
                    break Err(e);
                }
            }
            Err(ClientError::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                if last_window.elapsed() >= SILENCE {
                    break Err(Failure::Timeout(format!(
                        "no telemetry from pmsmd for {} s",
                        SILENCE.as_secs()
                    ))
                    .into());
                }
            }
            Err(e) => break Err(anyhow::Error::new(e).context("telemetry")),
        }
        if last_status.elapsed() >= STATUS_EVERY {
            last_status = Instant::now();
            let deadline = Instant::now() + crate::daemon::REPLY_TIMEOUT;
            match sub.client().request_by(pmsm_api::Action::Status, deadline) {
                Ok(reply) => {
                    if let Some(s) = reply.body.status {
                        view.set_status(&s);
                    }
                }
                Err(e) => break Err(anyhow::Error::new(e).context("status")),
            }
        }
    };
    let summary = view.finish()?;
    eprintln!("{summary}");
    outcome
}

/// One point of the chart's history.
#[derive(Debug, Clone, Copy)]
struct Point {
    t_s: f64,
    speed: FieldStat,
    reference: f64,
}

/// The live view: a chart redrawn in place, or lines; and the CSV.
pub struct View {
    chart: bool,
    span_s: f64,
    line_every_s: f64,
    history: VecDeque<Point>,
    latest: Option<TelemetryWindow>,
    status: Option<Status>,
    csv: Option<(PathBuf, std::io::BufWriter<std::fs::File>)>,
    last_line_t_s: f64,
    last_frame: Option<Instant>,
    windows: u64,
    lost: u64,
    loop_dropped: u64,
    stdout_closed: bool,
}

impl View {
    /// A chart (`chart`, on a terminal) of the last `span_s` of loop time,
    /// or a line every `line_every_s` of loop time; every window into
    /// `csv` if given.
    pub fn new(chart: bool, span_s: f64, line_every_s: f64, csv: Option<&Path>) -> Result<View> {
        let csv = match csv {
            Some(path) => {
                let file = std::fs::File::create(path)
                    .with_context(|| format!("cannot create {}", path.display()))?;
                let mut w = std::io::BufWriter::new(file);
                writeln!(w, "{}", csv_header())
                    .with_context(|| format!("cannot write {}", path.display()))?;
                Some((path.to_path_buf(), w))
            }
            None => None,
        };
        if chart {
            // Clear the screen, hide the cursor.
            print!("\x1b[2J\x1b[?25l");
        }
        Ok(View {
            chart,
            span_s,
            line_every_s,
            history: VecDeque::new(),
            latest: None,
            status: None,
            csv,
            last_line_t_s: f64::NEG_INFINITY,
            last_frame: None,
            windows: 0,
            lost: 0,
            loop_dropped: 0,
            stdout_closed: false,
        })
    }

    /// True once stdout is closed (e.g. `monitor | head`): time to stop.
    pub fn stdout_closed(&self) -> bool {
        self.stdout_closed
    }

    /// The latest status (controller, counters) for the header.
    pub fn set_status(&mut self, status: &Status) {
        self.status = Some(status.clone());
    }

    /// Takes one window: into the CSV and the history; a line or a frame
    /// when one is due.
    pub fn push(&mut self, w: &TelemetryWindow) -> Result<()> {
        self.windows += 1;
        self.lost += w.lost;
        self.loop_dropped += w.loop_dropped;
        if let Some((path, file)) = &mut self.csv {
            writeln!(file, "{}", csv_row(w))
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        if let Some(&speed) = w.values.get(&Field::SpeedRpm) {
            let reference = w
                .values
                .get(&Field::SpeedRefRpm)
                .map_or(f64::NAN, |s| s.last);
            self.history.push_back(Point {
                t_s: w.t_s,
                speed,
                reference,
            });
        }
        while self
            .history
            .front()
            .is_some_and(|p| p.t_s < w.t_s - self.span_s)
        {
            self.history.pop_front();
        }
        self.latest = Some(w.clone());
        if self.chart {
            if self.last_frame.is_none_or(|f| f.elapsed() >= FRAME) {
                self.last_frame = Some(Instant::now());
                self.draw();
            }
        } else if w.t_s >= self.last_line_t_s + self.line_every_s * 0.999 {
            self.last_line_t_s = w.t_s;
            let mut out = std::io::stdout().lock();
            if writeln!(out, "{}", line(w))
                .and_then(|()| out.flush())
                .is_err()
            {
                self.stdout_closed = true;
            }
        }
        Ok(())
    }

    fn draw(&self) {
        let Some(w) = &self.latest else { return };
        let (cols, rows) = terminal_size();
        let mut frame = String::from("\x1b[H");
        let controller = self
            .status
            .as_ref()
            .map_or("?".to_string(), |s| s.controller.clone());
        let mut header = vec![format!(
            "pmsmd  t = {:.3} s   state {}   controller {}   fault {}   faults {}",
            w.t_s,
            w.state,
            controller,
            if w.fault_code == 0 {
                "none".to_string()
            } else {
                w.fault_code.to_string()
            },
            fault_column(w).unwrap_or_else(|| "none".to_string())
        )];
        header.push(values_line(w));
        if let Some(s) = &self.status {
            let l = &s.loop_status;
            header.push(format!(
                "loop {} periods, {} overruns, feedback {} lost / {} late, wake-up p99 {} us; telemetry lost {} here, {} in the loop",
                l.periods,
                l.overruns,
                l.lost_feedback,
                l.late_feedback,
                pmsm_api::LatencyUs::show(l.wake_latency_us.p99, l.wake_latency_us.p99_beyond_range),
                self.lost,
                self.loop_dropped
            ));
        }
        let t_to = w.t_s;
        let t_from = t_to - self.span_s;
        let speed: Vec<(f64, f64)> = self.history.iter().map(|p| (p.t_s, p.speed.last)).collect();
        let envelope: Vec<(f64, f64)> = self
            .history
            .iter()
            .map(|p| (p.speed.min, p.speed.max))
            .collect();
        let reference: Vec<(f64, f64)> =
            self.history.iter().map(|p| (p.t_s, p.reference)).collect();
        let chart_rows = rows.saturating_sub(header.len() + 3).max(4);
        let lines = chart::render(
            &[
                chart::Series {
                    points: &reference,
                    colour: Colour::Yellow,
                    envelope: None,
                },
                chart::Series {
                    points: &speed,
                    colour: Colour::Green,
                    envelope: Some(&envelope),
                },
            ],
            (t_from, t_to),
            cols,
            chart_rows,
            true,
        );
        for l in header.iter() {
            let _ = write!(frame, "{}\x1b[K\r\n", truncate(l, cols));
        }
        for l in lines {
            let _ = write!(frame, "{l}\x1b[K\r\n");
        }
        let _ = write!(
            frame,
            "speed [rpm] over the last {:.1} s of loop time: \x1b[32mspeed\x1b[0m (\x1b[36mmin..max\x1b[0m per window), \x1b[33mreference\x1b[0m   Ctrl-C quits\x1b[K\x1b[J",
            self.span_s
        );
        let mut out = std::io::stdout().lock();
        let _ = out.write_all(frame.as_bytes());
        let _ = out.flush();
    }

    /// Restores the terminal, closes the CSV; returns a one-line summary.
    pub fn finish(mut self) -> Result<String> {
        if self.chart {
            self.draw();
            print!("\x1b[?25h\r\n");
            let _ = std::io::stdout().flush();
        }
        let mut summary = format!(
            "monitor: {} windows, {} lost by this client, {} dropped by the loop",
            self.windows, self.lost, self.loop_dropped
        );
        if let Some((path, mut file)) = self.csv.take() {
            file.flush()
                .with_context(|| format!("cannot write {}", path.display()))?;
            let _ = write!(summary, "; wrote {}", path.display());
        }
        Ok(summary)
    }
}

fn truncate(s: &str, cols: usize) -> String {
    s.chars().take(cols).collect()
}

fn value(w: &TelemetryWindow, f: Field) -> f64 {
    w.values.get(&f).map_or(f64::NAN, |s| s.last)
}

/// The drive's figures of one window, one line.
fn values_line(w: &TelemetryWindow) -> String {
    let speed = w.values.get(&Field::SpeedRpm);
    let (min, max) = speed.map_or((f64::NAN, f64::NAN), |s| (s.min, s.max));
    format!(
        "speed {:.1} rpm [{:.1} .. {:.1}]  ref {:.1} rpm  Te {:.2} N m (Te* {:.2})  load {:.2} N m  |psi| {:.3} Wb",
        value(w, Field::SpeedRpm),
        min,
        max,
        value(w, Field::SpeedRefRpm),
        value(w, Field::TeNm),
        value(w, Field::TeRefNm),
        value(w, Field::LoadNm),
        value(w, Field::PsiWb),
    )
}

/// The line printed per window when stdout is not a terminal; the fault
/// column last, present when a mask or the first fault is non-zero.
pub fn line(w: &TelemetryWindow) -> String {
    let mut l = format!(
        "t={:.4}s state={} fault={} {} lost={}",
        w.t_s,
        w.state,
        w.fault_code,
        values_line(w),
        w.lost
    );
    if let Some(f) = fault_column(w) {
        let _ = write!(l, " faults={f}");
    }
    l
}

/// The names of the codes in `mask` (bit `code - 1`), comma-separated;
/// a bit no code has is shown as its number.
fn mask_names(mask: u32) -> String {
    (0..32)
        .filter(|b| mask & 1 << b != 0)
        .map(|b| code_name(b as u16 + 1))
        .collect::<Vec<_>>()
        .join(",")
}

fn code_name(code: u16) -> String {
    pmsm_rt::FaultCode::from_code(code).map_or_else(|| format!("code-{code}"), |c| c.name().into())
}

/// `active:NAMES;latched:NAMES;first:NAME` of the parts that are
/// non-zero, `None` when all are (or the daemon sends no masks).
pub fn fault_column(w: &TelemetryWindow) -> Option<String> {
    let mut parts = Vec::new();
    if let Some(m) = w.active_mask.filter(|m| *m != 0) {
        parts.push(format!("active:{}", mask_names(m)));
    }
    if let Some(m) = w.latched_mask.filter(|m| *m != 0) {
        parts.push(format!("latched:{}", mask_names(m)));
    }
    if let Some(c) = w.first_fault.filter(|c| *c != 0) {
        parts.push(format!("first:{}", code_name(c)));
    }
    (!parts.is_empty()).then(|| parts.join(";"))
}

fn csv_header() -> String {
    let mut h = String::from(
        "t_s,period,state,fault_code,active_mask,latched_mask,first_fault,samples,lost,loop_dropped",
    );
    for f in ALL_FIELDS {
        let _ = write!(h, ",{0},{0}_min,{0}_max", f.name());
    }
    h
}

fn csv_row(w: &TelemetryWindow) -> String {
    let opt = |v: Option<u32>| v.map_or(String::new(), |v| v.to_string());
    let mut r = format!(
        "{},{},{},{},{},{},{},{},{},{}",
        w.t_s,
        w.period,
        w.state,
        w.fault_code,
        opt(w.active_mask),
        opt(w.latched_mask),
        opt(w.first_fault.map(u32::from)),
        w.samples,
        w.lost,
        w.loop_dropped
    );
    for f in ALL_FIELDS {
        match w.values.get(&f) {
            Some(s) => {
                let _ = write!(r, ",{},{},{}", s.last, s.min, s.max);
            }
            None => r.push_str(",,,"),
        }
    }
    r
}

/// Columns and rows of the terminal on stdout (80 x 24 if unknown).
fn terminal_size() -> (usize, usize) {
    // SAFETY: TIOCGWINSZ writes one winsize into the struct we pass.
    let mut ws: libc::winsize = unsafe { std::mem::zeroed() };
    let ok = unsafe { libc::ioctl(libc::STDOUT_FILENO, libc::TIOCGWINSZ, &mut ws) } == 0;
    if ok && ws.ws_col > 0 && ws.ws_row > 0 {
        (usize::from(ws.ws_col), usize::from(ws.ws_row))
    } else {
        (80, 24)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn csv_rows_have_the_header_columns() {
        let w = TelemetryWindow {
            seq: 3,
            period: 2000,
            t_s: 0.1,
            samples: 1000,
            lost: 0,
            loop_dropped: 0,
            state: "running".into(),
            fault_code: 0,
            active_mask: None,
            latched_mask: None,
            warnings_mask: None,
            first_fault: None,
            last_command_id: Some(2),
            values: [(Field::SpeedRpm, FieldStat::new(999.0))].into(),
        };
        assert_eq!(
            csv_row(&w).split(',').count(),
            csv_header().split(',').count()
        );
        assert!(line(&w).starts_with("t=0.1000s state=running fault=0 speed 999.0 rpm"));
        assert!(!line(&w).contains("faults="), "{}", line(&w));
    }

    #[test]
    fn the_fault_column_names_the_codes_of_the_masks() {
        let w = TelemetryWindow {
            seq: 0,
            period: 0,
            t_s: 0.0,
            samples: 1,
            lost: 0,
            loop_dropped: 0,
            state: "fault".into(),
            fault_code: 23,
            active_mask: Some(1 << 8),
            latched_mask: Some(1 << 8 | 1 << 22 | 1 << 31),
            warnings_mask: Some(0),
            first_fault: Some(23),
            last_command_id: None,
            values: BTreeMap::new(),
        };
        assert!(
            line(&w).ends_with(
                " faults=active:over-current;latched:over-current,drive-reported-fault,code-32;first:drive-reported-fault"
            ),
            "{}",
            line(&w)
        );
        let row = csv_row(&w);
        assert!(row.starts_with("0,0,fault,23,256,"), "{row}");
        assert_eq!(row.split(',').count(), csv_header().split(',').count());
    }
}
