//! Shared by the daemon's integration tests: a daemon in this process on a
//! socket of the test's own, and helpers that read the motor from
//! telemetry.
#![allow(dead_code)]

use pmsm_api::{Client, Field, Subscription, TelemetryWindow};
use pmsmd::{Config, Daemon, DaemonHandle, Pace};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Replies and windows are waited for at most this long.
pub const TIMEOUT: Duration = Duration::from_secs(20);

/// The test configuration: the embedded drive at `pace`, a socket in
/// `dir`, no mlockall (a test process need not pin its memory).
pub fn config(dir: &Path, pace: Pace) -> Config {
    let mut c = Config::default();
    c.drive.pace = pace;
    c.socket.path = Some(dir.join("pmsmd.sock"));
    c.realtime.lock_memory = false;
    c
}

/// A daemon in this process.
pub fn start(dir: &Path, pace: Pace) -> DaemonHandle {
    Daemon::start(config(dir, pace)).expect("daemon starts")
}

pub fn client(path: &Path) -> Client {
    Client::connect(path, Some(TIMEOUT)).expect("connects")
}

pub fn socket(dir: &Path) -> PathBuf {
    dir.join("pmsmd.sock")
}

/// Reads windows until `pred` holds for `hold` consecutive ones; returns
/// the loop time it took (from the first window) and the windows read.
pub fn wait_until(
    sub: &mut Subscription,
    max_windows: usize,
    hold: usize,
    pred: impl Fn(&TelemetryWindow) -> bool,
) -> Option<(f64, Vec<TelemetryWindow>)> {
    let mut seen = Vec::new();
    let mut run = 0;
    for _ in 0..max_windows {
        let w = sub.next_window().expect("a telemetry window");
        run = if pred(&w) { run + 1 } else { 0 };
        seen.push(w);
        if run >= hold {
            let t = seen.last().map_or(0.0, |w| w.t_s) - seen[0].t_s;
            return Some((t, seen));
        }
    }
    None
}

/// The window's speed lies within `band_rpm` of `rpm` throughout (its min
/// and max, so a dip between windows counts).
pub fn in_band(w: &TelemetryWindow, rpm: f64, band_rpm: f64) -> bool {
    let s = w.values[&Field::SpeedRpm];
    (s.min - rpm).abs() <= band_rpm && (s.max - rpm).abs() <= band_rpm
}
