//! Figures of the service (not tests): `cargo bench -p pmsmd --bench service`.
//!
//! - status round trip p50 / p99 (pace 1);
//! - a `speed` request's round trip until the loop's ack (an upper bound of
//!   the time from request to the loop applying it), p50 / p99;
//! - telemetry samples per second one full-rate subscriber receives
//!   (pace max);
//! - the loop's wake-up latency p50 / p99 / p99.9 / max at pace 1 with no
//!   client, and with ten full-rate subscribers plus a client asking for
//!   status in a tight loop, side by side, beside the baseline of this
//!   host: `cyclictest -m -t1 -p80 -i50` for as many periods (rt-tests; the
//!   baseline row says so when it is not installed), with each row's ratio
//!   to it.
//!
//! Optional argument: seconds per latency phase (default 5).

use pmsm_api::{Action, Client, LatencyUs, Request};
use pmsmd::{Config, Daemon, Pace};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn config(dir: &Path, name: &str, pace: Pace) -> Config {
    let mut c = Config::default();
    c.drive.pace = pace;
    c.socket.path = Some(dir.join(name));
    c
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn percentiles_us(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    (quantile(&v, 0.5), quantile(&v, 0.99), quantile(&v, 1.0))
}

fn connect(path: &Path) -> Client {
    Client::connect(path, Some(Duration::from_secs(10))).expect("connects")
}

fn round_trips(dir: &Path) {
    let d = Daemon::start(config(dir, "rt.sock", Pace::Factor(1.0))).expect("daemon");
    let mut c = connect(d.socket_path());
    let mut status_us = Vec::new();
    for _ in 0..2000 {
        let t = Instant::now();
        c.status().expect("status");
        status_us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    c.request(Action::Enable).expect("enable");
    let mut speed_us = Vec::new();
    for i in 0..500u64 {
        let t = Instant::now();
        let r = c
            .request_with_id(Request {
                id: Some(i + 1),
                action: Action::Speed {
                    rpm: 500.0 + (i % 2) as f64,
                    ramp_rpm_s: None,
                },
            })
            .expect("speed");
        assert!(r.ok, "{r:?}");
        speed_us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let st = c.status().expect("status");
    let (p50, p99, max) = percentiles_us(status_us);
    println!("status round trip (2000, pace 1): p50 {p50:.0} us, p99 {p99:.0} us, max {max:.0} us");
    let (p50, p99, max) = percentiles_us(speed_us);
    println!(
        "speed request until the loop applied it (500 round trips, pace 1): p50 {p50:.0} us, p99 {p99:.0} us, max {max:.0} us (loop lag at the end {:.2} ms)",
        st.loop_status.lag_ms
    );
    d.shutdown().expect("shutdown");
}

fn full_rate_subscriber(dir: &Path) {
    let d = Daemon::start(config(dir, "sub.sock", Pace::Max)).expect("daemon");
    let mut sub = connect(d.socket_path())
        .subscribe(20_000.0, None)
        .expect("subscribe");
    let (mut samples, mut lost) = (0u64, 0u64);
    let first = sub.next_window().expect("window");
    let t = Instant::now();
    let mut last = first.period;
    while t.elapsed() < Duration::from_secs(3) {
        let w = sub.next_window().expect("window");
        samples += w.samples;
        lost += w.lost;
        last = w.period;
    }
    let wall = t.elapsed().as_secs_f64();
    let loop_periods = last - first.period;
    println!(
        "one full-rate subscriber (pace max, all fields): {:.0} samples/s received, {:.0} lost/s, loop ran {:.0} periods/s",
        samples as f64 / wall,
        lost as f64 / wall,
        loop_periods as f64 / wall
    );
    drop(sub);
    d.shutdown().expect("shutdown");
}

fn latency_phase(
    dir: &Path,
    name: &str,
    seconds: f64,
    load: bool,
    cpu: Option<usize>,
) -> (LatencyUs, f64, u64) {
    let mut c = config(dir, name, Pace::Factor(1.0));
    c.realtime.cpu = cpu;
    let d = Daemon::start(c).expect("daemon");
    let path = d.socket_path().to_path_buf();
    let stop = Arc::new(AtomicBool::new(false));
    let mut threads = Vec::new();
    let received = Arc::new(std::sync::atomic::AtomicU64::new(0));
    if load {
        for _ in 0..10 {
            let (path, stop, received) = (path.clone(), stop.clone(), received.clone());
            threads.push(std::thread::spawn(move || {
                // Clients keep off the loop's CPU, as on a controller that
                // reserves it.
                pmsmd::affinity::exclude_cpu(cpu);
                let mut sub = connect(&path).subscribe(20_000.0, None).expect("subscribe");
                while !stop.load(Ordering::Relaxed) {
                    if let Ok(w) = sub.next_window() {
                        received.fetch_add(w.samples, Ordering::Relaxed);
                    }
                }
            }));
        }
        let (path, stop) = (path.clone(), stop.clone());
        threads.push(std::thread::spawn(move || {
            pmsmd::affinity::exclude_cpu(cpu);
            let mut c = connect(&path);
            while !stop.load(Ordering::Relaxed) {
                let _ = c.status();
            }
        }));
    }
    std::thread::sleep(Duration::from_secs_f64(seconds));
    let st = connect(&path).status().expect("status");
    stop.store(true, Ordering::Relaxed);
    d.shutdown().expect("shutdown");
    for t in threads {
        let _ = t.join();
    }
    (
        st.loop_status.wake_latency_us,
        st.loop_status.max_lag_ms,
        received.load(Ordering::Relaxed),
    )
}

/// The kernel's wake-up latency at the loop's period on this host, the
/// floor the loop's figures are read against: `cyclictest` at SCHED_FIFO
/// 80, 50 us, for `periods` periods; p50, p99, p99.9 and max in us.
fn cyclictest_us(periods: u64, cpu: Option<usize>) -> Result<[f64; 4], String> {
    let mut command = std::process::Command::new("cyclictest");
    command.args(["-m", "-t1", "-p80", "-i50", "-q", "-h", "20000", "-l"]);
    command.arg(periods.to_string());
    if let Some(cpu) = cpu {
        command.arg(format!("-a{cpu}"));
    }
    let out = command
        .output()
        .map_err(|e| format!("cyclictest: {e} (install rt-tests)"))?;
    if !out.status.success() {
        return Err(format!(
            "cyclictest failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let (mut bins, mut overflow, mut max_us) = (Vec::new(), 0u64, None);
    for line in text.lines().map(str::trim) {
        if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            overflow = rest
                .split_whitespace()
                .next()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
        } else if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max_us = rest
                .split_whitespace()
                .next()
                .and_then(|v| v.parse::<f64>().ok());
        } else if !line.starts_with('#') {
            let mut f = line.split_whitespace();
            if let (Some(Ok(us)), Some(Ok(n))) = (
                f.next().map(str::parse::<f64>),
                f.next().map(str::parse::<u64>),
            ) {
                bins.push((us, n));
            }
        }
    }
    let max_us = max_us.ok_or("cyclictest printed no maximum")?;
    let total = bins.iter().map(|b| b.1).sum::<u64>() + overflow;
    let q = |p: f64| {
        let rank = p * total as f64;
        let mut seen = 0;
        for &(us, n) in &bins {
            seen += n;
            if seen as f64 >= rank {
                return us;
            }
        }
        max_us
    };
    Ok([q(0.5), q(0.99), q(0.999), max_us])
}

fn main() {
    let seconds: f64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(5.0);
    let dir = tempfile::tempdir().expect("temp dir");
    round_trips(dir.path());
    full_rate_subscriber(dir.path());
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    // Unpinned, then (with two CPUs or more) the loop and cyclictest on the
    // last CPU, the daemon's other threads and the clients off it.
    let placements: Vec<Option<usize>> = if cpus >= 2 {
        vec![None, Some(cpus - 1)]
    } else {
        vec![None]
    };
    let mut got = 0;
    for cpu in placements {
        let baseline = cyclictest_us((seconds * 20_000.0) as u64, cpu);
        let (quiet, quiet_lag, _) = latency_phase(dir.path(), "quiet.sock", seconds, false, cpu);
        let (busy, busy_lag, received) = latency_phase(dir.path(), "busy.sock", seconds, true, cpu);
        got = received;
        match cpu {
            None => println!("loop wake-up latency at pace 1, {seconds} s each, no CPU pinned (us; ratio to cyclictest):"),
            Some(c) => println!("loop wake-up latency at pace 1, {seconds} s each, loop and cyclictest on CPU {c}, clients and the daemon's other threads off it (us; ratio to cyclictest):"),
        }
        println!("| clients | p50 | p99 | p99.9 | max | max lag ms |");
        println!("|---|---|---|---|---|---|");
        match &baseline {
            Ok(b) => println!(
                "| cyclictest -m -p80 -i50 (baseline) | {:.1} | {:.1} | {:.1} | {:.1} | |",
                b[0], b[1], b[2], b[3]
            ),
            Err(e) => println!("| cyclictest (baseline) | {e} | | | | |"),
        }
        for (name, l, lag) in [
            ("none", &quiet, quiet_lag),
            ("10 full-rate subscribers + status loop", &busy, busy_lag),
        ] {
            let v = [l.p50, l.p99, l.p999, l.max];
            let cell = |i: usize| match &baseline {
                Ok(b) if b[i] > 0.0 => format!("{:.1} ({:.2}x)", v[i], v[i] / b[i]),
                _ => format!("{:.1}", v[i]),
            };
            println!(
                "| {name} | {} | {} | {} | {} | {lag:.2} |",
                cell(0),
                cell(1),
                cell(2),
                cell(3)
            );
        }
    }
    println!(
        "(the ten subscribers received {:.0} samples/s together)",
        got as f64 / seconds
    );
}
