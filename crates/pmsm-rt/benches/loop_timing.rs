//! Benchmark (not a test): the loop free-running at 20 kHz on the
//! in-process bus against the emulated drive (free-running too), on this
//! host, for N periods. Prints wake-up latency and period jitter
//! percentiles in the form scripts/bench-timing.sh reads.
//!
//!   cargo bench -p pmsm-rt --bench loop_timing -- [periods] [spin_tail_us] [delay]
//!
//! `delay` is the actuation delay in samples (default 2, the free-running
//! schedule: Command k goes out at t_k, the step runs on Feedback k-1, so
//! the round trip has almost two periods; with 1 the loop waits for
//! Feedback k inside period k, and on a host where waking the other
//! thread takes 20-40 us the wait itself overruns the period, which then
//! shows up as late wake-ups of the next one).

use pmsm_bus::{InProcessBus, InProcessConfig};
use pmsm_control::{ActuationDelay, DriveConfig, DriveController, FtcFtdo, FtcFtdoConfig};
use pmsm_emu::{EmuConfig, EmuLimits, EmuMode, Emulator};
use pmsm_rt::{controller_filters, Percentiles, RtConfig, RtMode};
use std::time::Duration;

/// ">=" before a percentile that lies beyond the histogram's range.
fn at_least(p: &Percentiles, q: f64) -> &'static str {
    if p.beyond_range(q) {
        ">="
    } else {
        ""
    }
}

fn line(name: &str, p: &Percentiles) {
    let us = |ns: u64| ns as f64 / 1e3;
    println!(
        "{name} count {} p50 {}{:.1} p99 {}{:.1} p999 {}{:.1} max {:.1} beyond {:.0}: {}",
        p.count,
        at_least(p, 0.5),
        us(p.p50_ns),
        at_least(p, 0.99),
        us(p.p99_ns),
        at_least(p, 0.999),
        us(p.p999_ns),
        us(p.max_ns),
        us(Percentiles::RANGE_NS),
        p.overflow
    );
}

fn main() {
    // `cargo bench` passes --bench; skip flags.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let periods: u64 = args.first().and_then(|a| a.parse().ok()).unwrap_or(100_000);
    let spin_us: u64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(0);
    let delay = args
        .get(2)
        .and_then(|a| a.parse().ok())
        .and_then(ActuationDelay::from_periods)
        .unwrap_or(ActuationDelay::TwoSample);

    let bus = InProcessBus::new(InProcessConfig {
        queue_capacity: 4096,
        ..InProcessConfig::default()
    });
    let rt = RtConfig {
        mode: RtMode::FreeRunning,
        max_periods: Some(periods),
        spin_tail: (spin_us > 0).then(|| Duration::from_micros(spin_us)),
        // Keep control through this host's hiccups; they are counted.
        max_consecutive_lost: u32::MAX,
        telemetry_capacity: 16,
        cpu: Some(1),
        ..RtConfig::default()
    };
    let emulator = Emulator::new(EmuConfig {
        node: rt.node,
        mode: EmuMode::FreeRunning,
        // The drive side answers like hardware would: at once.
        rt_priority: Some(79),
        cpu: Some(0),
        ..EmuConfig::default()
    })
    .expect("emulator");
    let emu_endpoint = bus.endpoint(&emulator.rx_filters());
    let loop_endpoint = bus.endpoint(&controller_filters(rt.node));
    let emu = emulator
        .spawn(emu_endpoint, EmuLimits::default())
        .expect("emulator thread");
    std::thread::sleep(Duration::from_millis(50));
    let cfg = DriveConfig::for_actuation_delay(delay);
    let speed = FtcFtdo::new(FtcFtdoConfig::default(), &cfg.motor).expect("controller");
    let drive = DriveController::new(cfg, speed.into()).expect("drive");
    let rt_loop = pmsm_rt::RtLoop::new(rt, loop_endpoint, drive).expect("loop");
    let c = rt_loop.commander();
    c.set_speed(1000.0).expect("speed");
    c.enable().expect("enable");
    let stats = rt_loop.start().expect("start").join().expect("loop");
    bus.close();
    let report = emu.finish().expect("emulator");

    println!(
        "loop periods {} missed_periods {} overruns {} lost_feedback {} late_feedback {} \
         fault_trips {} wall_s {:.3} actuation_delay {:?} spin_tail_us {spin_us}",
        stats.periods,
        stats.missed_periods,
        stats.overruns,
        stats.lost_feedback,
        stats.late_feedback,
        stats.fault_trips,
        stats.wall_time_s,
        delay
    );
    println!(
        "loop realtime fifo {:?} affinity {:?} mlock {:?}",
        stats.realtime.fifo, stats.realtime.affinity, stats.realtime.memory_lock
    );
    println!(
        "emu commands {} watchdog_trips {} resyncs {}",
        report.stats.commands, report.stats.watchdog_trips, report.stats.resyncs
    );
    line("wake_latency_us", &stats.wake_latency_percentiles());
    line("period_jitter_us", &stats.period_jitter_percentiles());
    line("round_trip_us", &stats.round_trip.percentiles());
}
