//! In the VM (vcan exists there): the loop free-running at 20 kHz over
//! SocketCAN vcan against the emulated drive (free-running, its own socket)
//! for a few seconds, no load, on the two-sample schedule. Asserted: every
//! period is accounted for (stepped, lost or none due), one wake-up per
//! period, the drive never saw more Commands than were sent and no damaged
//! frame. Computed and printed, and asserted when `PMSM_REQUIRE_CONTROL=1`:
//! whether the loop keeps the speed in its band at steady state. The VM
//! harness asserts it where the guest's clock counts the guest's own
//! instructions (hil/vm/suite-icount.txt, qemu -icount); on plain TCG the
//! guest's clock is the shared host's and the criterion holds only when the
//! host is quiet, so there it is printed (figures:
//! docs/measurements/2026-12-17-free-running-vm.md).
//!
//! The steady-state criterion, on the drive's true speed (the emulator's
//! trace, one row per Command it answered) over the last 2 s of plant
//! time: the mean is within +-2 % of the 1000 rpm set-point, and at least
//! 90 % of the rows are within the +-5 % band. Both are about control, not
//! timing: under qemu TCG the loop misses periods (overruns) and loses
//! feedbacks; a lost sample is bridged by a step on the model, a missed
//! period coasts unpowered, a gap longer than `max_coast` resyncs the
//! controller, and a run of losses trips the loop into a lost-feedback
//! fault (gates off), left by itself here (`auto_reenable`). Rows outside the band, the longest excursion and
//! those counts are printed, with the latencies and what one period's
//! arithmetic and socket calls cost on the machine. In the VM harness the
//! drive's trace and the loop's telemetry are written to `PMSM_VM_OUT`
//! (free-running-drive.csv, free-running-loop.csv).
//!
//! Every knob is an environment variable (`PMSM_GUEST_<NAME>` on the host,
//! see docs/realtime.md). With two CPUs or more the emulator and the loop
//! spin by default (`PMSM_EMU_BUSY_POLL`, `PMSM_LOOP_BUSY_POLL`,
//! `PMSM_LOOP_SPIN_US`); with one CPU a spinner would starve the other
//! side, so by default both block (poll, sleep) and neither is pinned.
#![cfg(feature = "vcan")]

use pmsm_bus::SocketCanBus;
use pmsm_control::{ActuationDelay, DriveConfig, DriveController, FtcFtdo, FtcFtdoConfig};
use pmsm_emu::{EmuConfig, EmuLimits, EmuMode, Emulator};
use pmsm_plant::PlantConfig;
use pmsm_rt::{controller_filters, RtConfig, RtLoop, RtMode};
use std::time::Duration;

const SECONDS: f64 = 4.0;
const SPEED_RPM: f64 = 1000.0;
/// The steady-state window: the last 2 s of plant time.
const STEADY_S: f64 = 2.0;
/// The mean over the window must be within +-2 % (the paper's settling band).
const MEAN_BAND: f64 = 0.02;
/// Band for single rows: +-5 % (under TCG a stall of a few ms on V0 costs
/// a dip that the paper's hardware never sees).
const BAND: f64 = 0.05;
/// Rows of the window that must be inside `BAND`.
const MIN_IN_BAND: f64 = 0.90;

/// Linux throttles SCHED_FIFO to 95 % of each second by default; two
/// spinning real-time threads then stop for 50 ms once a second, longer
/// than any drive's watchdog. A dedicated real-time machine turns this off;
/// so does this test, for its own run, and puts the old value back.
struct RtThrottlingOff(Option<String>);

const RT_RUNTIME: &str = "/proc/sys/kernel/sched_rt_runtime_us";

impl RtThrottlingOff {
    fn new() -> RtThrottlingOff {
        let old = std::fs::read_to_string(RT_RUNTIME).ok();
        match std::fs::write(RT_RUNTIME, "-1") {
            Ok(()) => println!("vcan: RT throttling off for the run (was {old:?})"),
            Err(e) => println!("vcan: RT throttling left on ({e})"),
        }
        RtThrottlingOff(old)
    }
}

impl Drop for RtThrottlingOff {
    fn drop(&mut self) {
        if let Some(old) = &self.0 {
            let _ = std::fs::write(RT_RUNTIME, old.trim());
        }
    }
}

/// vcan delivers a frame in NET_RX softirq context on the sending CPU.
/// When softirqs are deferred to `ksoftirqd/N` (a SCHED_OTHER thread), a
/// SCHED_FIFO loop that spins starves them and its own Commands wait in
/// the backlog. A real-time drive controller gives those threads priority
/// over the loop (as PREEMPT_RT setups do for their irq threads); so does
/// this test, for its run. `PMSM_SOFTIRQ_FIFO=0` leaves them alone.
struct SoftirqPriority(Vec<i32>);

impl SoftirqPriority {
    fn raise(priority: i32) -> SoftirqPriority {
        let mut raised = Vec::new();
        if priority > 0 {
            for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
                let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
                    continue;
                };
                let comm = std::fs::read_to_string(entry.path().join("comm")).unwrap_or_default();
                if !comm.starts_with("ksoftirqd/") {
                    continue;
                }
                let param = libc::sched_param {
                    sched_priority: priority,
                };
                // SAFETY: plain syscall on a pid with a valid parameter block.
                if unsafe { libc::sched_setscheduler(pid, libc::SCHED_FIFO, &param) } == 0 {
                    raised.push(pid);
                }
            }
        }
        println!(
            "vcan: {} ksoftirqd threads at SCHED_FIFO {priority}",
            raised.len()
        );
        SoftirqPriority(raised)
    }
}

impl Drop for SoftirqPriority {
    fn drop(&mut self) {
        let param = libc::sched_param { sched_priority: 0 };
        for &pid in &self.0 {
            // SAFETY: as above; back to SCHED_OTHER.
            unsafe { libc::sched_setscheduler(pid, libc::SCHED_OTHER, &param) };
        }
    }
}

/// One period of the loop's telemetry, for the diagnostics file.
#[derive(Debug, Clone, Copy, Default)]
struct LoopRow {
    period: u64,
    feedback_period: i64,
    vector_sent: u8,
    /// CiA 402 statusword of the drive state.
    state: u16,
    wake_latency_us: f32,
    /// The Feedback due came in (false: lost, or none due).
    sampled: bool,
    stepped: bool,
    omega_est_rpm: f32,
    torque_ref_nm: f32,
    torque_est_nm: f32,
    flux_est_wb: f32,
}

impl LoopRow {
    fn of(t: &pmsm_rt::Telemetry) -> LoopRow {
        let o = t.output;
        let f = |x: Option<f64>| x.map_or(f32::NAN, |v| v as f32);
        LoopRow {
            period: t.period,
            feedback_period: t.feedback_period.map_or(-1, |p| p as i64),
            vector_sent: t.vector_sent.index(),
            state: t.state.statusword(),
            wake_latency_us: t.wake_latency_ns as f32 / 1e3,
            sampled: t.sample.is_some(),
            stepped: o.is_some(),
            omega_est_rpm: f(o.map(|o| o.omega_est_rad_s * 60.0 / (2.0 * std::f64::consts::PI))),
            torque_ref_nm: f(o.map(|o| o.torque_ref_nm)),
            torque_est_nm: f(o.map(|o| o.torque_est_nm)),
            flux_est_wb: f(o.map(|o| o.flux_est_wb)),
        }
    }
}

/// In the VM harness: the drive's true trace and the loop's telemetry as
/// CSV files in `PMSM_VM_OUT` (they come back to the host), to see where
/// and why the speed leaves its band.
fn write_diagnostics(rows: &[LoopRow], report: &pmsm_emu::EmuReport) {
    use std::fmt::Write as _;
    let Ok(dir) = std::env::var("PMSM_VM_OUT") else {
        return;
    };
    let dir = std::path::Path::new(&dir);
    if let Err(e) =
        pmsm_emu::trace::write_runs_csv(&dir.join("free-running-drive.csv"), &report.runs)
    {
        println!("vcan: drive trace not written: {e}");
    }
    let mut csv = String::from(
        "period,feedback_period,vector_sent,state,wake_latency_us,sampled,stepped,omega_est_rpm,\
         torque_ref_nm,torque_est_nm,flux_est_wb\n",
    );
    for r in rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{:.1},{},{},{:.2},{:.4},{:.4},{:.5}",
            r.period,
            r.feedback_period,
            r.vector_sent,
            r.state,
            r.wake_latency_us,
            u8::from(r.sampled),
            u8::from(r.stepped),
            r.omega_est_rpm,
            r.torque_ref_nm,
            r.torque_est_nm,
            r.flux_est_wb
        );
    }
    if let Err(e) = std::fs::write(dir.join("free-running-loop.csv"), csv) {
        println!("vcan: loop telemetry not written: {e}");
    }
}

/// FTC+FTDO from the shared loop design, at `PMSM_LOOP_SPEED_BANDWIDTH`
/// rad/s (default: the paper experiment's tuned 800 rad/s).
fn speed_config() -> FtcFtdoConfig {
    use pmsm_control::speed::design::{ftc_ftdo, LoopDesign};
    ftc_ftdo(&LoopDesign {
        bandwidth_rad_s: env_u64("PMSM_LOOP_SPEED_BANDWIDTH", 800) as f64,
        ..LoopDesign::TUNED
    })
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// What one period's arithmetic costs on this machine (under TCG,
/// floating point is emulated in software): the drive's plant advance and
/// sample, and one controller step, each timed over 2 000 periods of the
/// paper's start-up, µs per period.
fn compute_cost_us(plant_cfg: PlantConfig, drive_cfg: DriveConfig) -> (f64, f64) {
    use pmsm_control::SpeedReference;
    let n = 2000;
    let mut plant = pmsm_plant::Plant::new(plant_cfg);
    let speed = FtcFtdo::new(FtcFtdoConfig::default(), &drive_cfg.motor).unwrap();
    let mut drive = DriveController::new(drive_cfg, speed.into()).unwrap();
    let reference = SpeedReference {
        omega_ref_rad_s: pmsm_core::units::rpm_to_rad_s(SPEED_RPM),
        omega_ref_dot_rad_s2: 0.0,
    };
    let mut samples = Vec::with_capacity(n);
    let mut vectors = Vec::with_capacity(n);
    let t = std::time::Instant::now();
    let mut v = pmsm_core::VoltageVector::V0;
    for _ in 0..n {
        let s = plant.sample();
        plant.advance_period(v);
        samples.push(s);
        v = drive.step(&s, &reference).vector;
        vectors.push(v);
    }
    let both = t.elapsed();
    let t = std::time::Instant::now();
    for _ in 0..n {
        std::hint::black_box(plant.state());
    }
    let state = t.elapsed();
    let mut drive2 = drive.clone();
    drive2.reset();
    let t = std::time::Instant::now();
    for s in &samples {
        std::hint::black_box(drive2.step(s, &reference));
    }
    let control = t.elapsed();
    let per = |d: Duration| d.as_secs_f64() * 1e6 / n as f64;
    println!(
        "vcan compute: the drive's true-state record (Plant::state) {:.1} us",
        per(state)
    );
    (per(both.saturating_sub(control)), per(control))
}

/// What the socket calls cost on this machine, µs each: a non-blocking
/// read of an empty socket, and a send (on the second interface, nobody
/// listening), over 2 000 calls each.
fn socket_cost_us() -> (f64, f64) {
    use pmsm_bus::CanBus;
    let iface = std::env::var("PMSM_VCAN2").unwrap_or_else(|_| "vcan1".into());
    let n = 2000;
    let Ok(mut bus) = SocketCanBus::open(&iface, &[pmsm_bus::IdFilter::exact(0x7FF)]) else {
        return (f64::NAN, f64::NAN);
    };
    let t = std::time::Instant::now();
    for _ in 0..n {
        let _ = std::hint::black_box(bus.try_recv());
    }
    let poll = t.elapsed();
    let frame = pmsm_protocol::Frame::Heartbeat(pmsm_protocol::Heartbeat {
        state: pmsm_protocol::NodeState::Operational,
        counter: 0,
        run_id: 0,
        faults: pmsm_protocol::FaultFlags::NONE,
    })
    .encode(pmsm_protocol::NodeId::CONTROLLER);
    let t = std::time::Instant::now();
    for _ in 0..n {
        let _ = bus.send(&frame);
    }
    let send = t.elapsed();
    let per = |d: Duration| d.as_secs_f64() * 1e6 / n as f64;
    (per(poll), per(send))
}

#[test]
fn free_running_loop_keeps_control_over_vcan() {
    let _throttling = RtThrottlingOff::new();
    let _softirq = SoftirqPriority::raise(env_u64("PMSM_SOFTIRQ_FIFO", 90) as i32);
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    // Spinning needs a CPU to spare: on one CPU the drive and the loop block.
    let spare_cpu = cpus > 1;
    let spin_us = env_u64("PMSM_LOOP_SPIN_US", if spare_cpu { 40 } else { 0 });
    let require_control = env_u64("PMSM_REQUIRE_CONTROL", 0) != 0;
    let iface = std::env::var("PMSM_VCAN").unwrap_or_else(|_| "vcan0".into());
    let periods = (SECONDS * 20_000.0) as u64;
    let rt = RtConfig {
        mode: RtMode::FreeRunning,
        max_periods: Some(periods),
        // 1 ms of silence trips a lost-feedback fault; feedback coming back
        // leaves it (counted, reported below).
        max_consecutive_lost: env_u64("PMSM_LOOP_MAX_LOST", 20) as u32,
        max_coast: Duration::from_micros(env_u64("PMSM_LOOP_MAX_COAST_US", 1000)),
        auto_reenable: true,
        // Spinning for the Feedback is safe only because ksoftirqd runs
        // above the loop here (SoftirqPriority); without that the Commands
        // never reach the drive (measured: 433 of 80 000).
        feedback_busy_poll: env_u64("PMSM_LOOP_BUSY_POLL", spare_cpu as u64) != 0,
        // Two samples of delay: Feedback k-1 normally came in during period
        // k-1; waiting long for it only pushes the step into period k+1.
        feedback_timeout: Duration::from_micros(env_u64("PMSM_LOOP_FEEDBACK_TIMEOUT_US", 40)),
        // Under TCG a sleep wakes ~35 us late at the median: sleep to 40 us
        // before the deadline and spin the rest.
        spin_tail: (spin_us > 0).then(|| Duration::from_micros(spin_us)),
        cpu: spare_cpu.then_some(1),
        telemetry_capacity: 8192,
        ..RtConfig::default()
    };
    // One RK4 step per 50 us period instead of eight: under TCG the plant
    // costs the emulator ~13 us per sub-step pair (printed below), and the
    // drive must answer within the period. At w_e = 419 rad/s (0.021 rad
    // per period) and Ls/Rs = 2.7 ms one RK4 step is still far inside the
    // model's accuracy; the lockstep tests keep the default.
    let substeps = env_u64("PMSM_EMU_SUBSTEPS", 1) as u32;
    let plant_cfg = PlantConfig {
        substeps_per_period: substeps,
        ..PlantConfig::default()
    };
    let delay = ActuationDelay::from_periods(env_u64("PMSM_LOOP_ACTUATION_DELAY", 2) as usize)
        .expect("PMSM_LOOP_ACTUATION_DELAY is 1 or 2");
    let mut drive_cfg = DriveConfig::for_actuation_delay(delay);
    // A link that loses a quarter of its periods often leaves the flux
    // observer's voltage model integrating a voltage the motor did not get
    // (gates off, late Commands); the current model, exact with the encoder
    // and known parameters, is not. So the observer leans on it from
    // 1000 rad/s down instead of 10 Hz (docs/measurements/ has the runs); a
    // real drive picks this by how well it knows its motor.
    drive_cfg.dtc.flux_crossover_rad_s = env_u64("PMSM_LOOP_FLUX_CROSSOVER", 1000) as f64;
    let (plant_us, control_us) = compute_cost_us(plant_cfg, drive_cfg);
    let (poll_us, send_us) = socket_cost_us();
    println!(
        "vcan compute per 50 us period on this machine: plant ({substeps} RK4 sub-steps) + \
         sample {plant_us:.1} us, controller step ({delay:?}) {control_us:.1} us; \
         socket: empty try_recv {poll_us:.1} us, send {send_us:.1} us"
    );
    let emulator_busy_poll = env_u64("PMSM_EMU_BUSY_POLL", spare_cpu as u64) != 0;
    let emulator = Emulator::new(EmuConfig {
        node: rt.node,
        mode: EmuMode::FreeRunning,
        trace_capacity: periods as usize + 100,
        // Spinning, the drive stays SCHED_OTHER: a real-time thread that
        // never sleeps starves its CPU's ksoftirqd, and vcan delivers
        // frames in softirq context.
        rt_priority: if emulator_busy_poll { None } else { Some(79) },
        cpu: spare_cpu.then_some(0),
        busy_poll: emulator_busy_poll,
        // The drive's default 1.25 periods: longer lifetimes measured worse
        // (docs/realtime.md).
        vector_lifetime_periods: env_u64("PMSM_EMU_VECTOR_LIFETIME_QUARTERS", 5) as f64 / 4.0,
        zero_vector_grace_periods: env_u64(
            "PMSM_EMU_ZERO_GRACE_PERIODS",
            pmsm_emu::ZERO_VECTOR_GRACE_PERIODS as u64,
        ) as f64,
        plant: plant_cfg,
        ..EmuConfig::default()
    })
    .unwrap();
    let emu_socket = SocketCanBus::open(&iface, &emulator.rx_filters()).expect("emulator socket");
    let loop_socket =
        SocketCanBus::open(&iface, &controller_filters(rt.node)).expect("loop socket");
    let emu = emulator.spawn(emu_socket, EmuLimits::default()).unwrap();

    let cfg = drive_cfg;
    let speed = FtcFtdo::new(speed_config(), &cfg.motor).unwrap();
    let drive = DriveController::new(cfg, speed.into()).unwrap();
    let rt_loop = RtLoop::new(rt, loop_socket, drive).unwrap();
    let c = rt_loop.commander();
    c.set_speed(SPEED_RPM).unwrap();
    c.enable().unwrap();
    // The loop's view, period by period, for the diagnostics file: drained
    // every 100 ms (a reader that polls does not wake the loop's thread,
    // and rarely takes the drive's vCPU from it). Its
    // memory is written before the loop starts: with mlockall every new
    // page is faulted in at once, which under TCG stalls the guest.
    let mut rows = vec![LoopRow::default(); periods as usize + 16];
    let mut n_rows = 0;
    let handle = rt_loop.start().unwrap();
    let reader = handle.status_reader().clone();
    loop {
        let finished = handle.is_finished();
        for t in handle.telemetry().try_iter() {
            if let Some(row) = rows.get_mut(n_rows) {
                *row = LoopRow::of(&t);
                n_rows += 1;
            }
        }
        if finished {
            break;
        }
        std::thread::sleep(Duration::from_millis(env_u64("PMSM_READER_MS", 100)));
    }
    let stats = handle.join().unwrap();
    // What the loop latched, and what it rejected of the drive's frames:
    // a fault other than lost-feedback (which auto_reenable leaves) keeps
    // the drive disabled for the rest of the run.
    let end = reader.status();
    println!(
        "vcan faults: state {}, latched {:?}, first {:?}; feedback rejected: {} duplicate, {} stale, \
         {} inconsistent, {} enable mismatches",
        end.state,
        end.latched_faults.iter().map(|c| c.name()).collect::<Vec<_>>(),
        end.first_fault.map(|f| (f.code.name(), f.snapshot.period)),
        stats.duplicate_feedback,
        stats.stale_feedback,
        stats.inconsistent_feedback,
        stats.feedback_enable_mismatches
    );
    std::thread::sleep(Duration::from_millis(100));
    let report = emu.finish().unwrap();
    write_diagnostics(&rows[..n_rows], &report);

    let wake = stats.wake_latency_percentiles();
    let jitter = stats.period_jitter_percentiles();
    println!(
        "vcan free-running {SECONDS} s: {} periods sent, {} missed in {} overruns, {} lost \
         feedbacks (longest run {}), {} late, {} fault trips; drive: {} watchdog trips, \
         {} sequence gaps, {} Commands answered, {} vector expiries, {} gates-off expiries, {} stale Commands skipped",
        stats.periods,
        stats.missed_periods,
        stats.overruns,
        stats.lost_feedback,
        stats.max_consecutive_lost,
        stats.late_feedback,
        stats.fault_trips,
        report.stats.watchdog_trips,
        report.stats.sequence_gaps,
        report.stats.commands,
        report.stats.vector_expiries,
        report.stats.gates_off_expiries,
        report.stats.stale_commands
    );
    println!(
        "vcan controller: {} steps, {} steps on the model, {} periods coasted unpowered, {} \
         resyncs after a gap over max_coast, {} automatic re-enables; {cpus} CPUs, emulator \
         busy-polls: {}, loop busy-polls: {}, loop spin tail {} us",
        stats.controller_steps,
        stats.steps_on_model,
        stats.coasted_unpowered_periods,
        stats.controller_resyncs,
        stats.auto_reenables,
        emulator_busy_poll,
        rt.feedback_busy_poll,
        spin_us
    );
    println!(
        "vcan wake-up latency us p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1}; period jitter us p50 \
         {:.1} p99 {:.1} p99.9 {:.1} max {:.1}; round trip us p50 {:.1} p90 {:.1} p99 {:.1}",
        wake.p50_ns as f64 / 1e3,
        wake.p99_ns as f64 / 1e3,
        wake.p999_ns as f64 / 1e3,
        wake.max_ns as f64 / 1e3,
        jitter.p50_ns as f64 / 1e3,
        jitter.p99_ns as f64 / 1e3,
        jitter.p999_ns as f64 / 1e3,
        jitter.max_ns as f64 / 1e3,
        stats.round_trip.quantile_ns(0.5) as f64 / 1e3,
        stats.round_trip.quantile_ns(0.9) as f64 / 1e3,
        stats.round_trip.quantile_ns(0.99) as f64 / 1e3
    );

    // The drive's true speed over the steady-state window.
    let run = report.runs.last().expect("the emulator recorded the run");
    let end_s = run.points.last().expect("samples").time_s;
    let steady: Vec<(f64, f64)> = run
        .points
        .iter()
        .filter(|p| p.time_s >= end_s - STEADY_S)
        .map(|p| (p.time_s, p.speed_rpm))
        .collect();
    // One row per Command the drive answered: 40 000 in the window when
    // every period gets through. Far fewer say the loop hardly ran (a host
    // that took the cores): too few to call it control.
    let enough_rows = steady.len() > 1000;
    let mean = steady.iter().map(|&(_, w)| w).sum::<f64>() / steady.len() as f64;
    let outside = |w: f64| (w - SPEED_RPM).abs() > BAND * SPEED_RPM;
    let rows_outside = steady.iter().filter(|&&(_, w)| outside(w)).count();
    let in_band = 1.0 - rows_outside as f64 / steady.len() as f64;
    let worst = steady
        .iter()
        .map(|&(_, w)| (w - SPEED_RPM).abs())
        .fold(0.0, f64::max);
    // Longest stretch of plant time spent outside the band.
    let (mut longest_s, mut since) = (0.0_f64, None);
    for &(t, w) in &steady {
        match (outside(w), since) {
            (true, None) => since = Some(t),
            (false, Some(t0)) => {
                longest_s = longest_s.max(t - t0);
                since = None;
            }
            _ => {}
        }
    }
    if let Some(t0) = since {
        longest_s = longest_s.max(end_s - t0);
    }
    println!(
        "vcan steady state, last {STEADY_S} s ({} rows): mean {mean:.1} rpm, worst deviation \
         {worst:.1} rpm, {:.2} % of rows within +-{} % ({rows_outside} outside, longest \
         excursion {:.2} ms)",
        steady.len(),
        in_band * 100.0,
        BAND * 100.0,
        longest_s * 1e3
    );
    let held =
        enough_rows && (mean - SPEED_RPM).abs() <= MEAN_BAND * SPEED_RPM && in_band >= MIN_IN_BAND;
    // Asserted only where asked (below): on plain TCG a miss says "the host
    // was busy", not "the loop is wrong" (module docs, docs/realtime.md).
    println!(
        "vcan control criterion (mean within +-{} %, >= {} % of rows within +-{} %): {}",
        MEAN_BAND * 100.0,
        MIN_IN_BAND * 100.0,
        BAND * 100.0,
        if held {
            "HELD"
        } else {
            "NOT HELD under this emulation"
        }
    );
    assert!(
        held || !require_control,
        "the loop did not keep control: {} rows in the window (more than 1000 required), mean \
         {mean:.1} rpm (+-{} % allowed), {:.2} % of rows within +-{} % ({} % required)",
        steady.len(),
        MEAN_BAND * 100.0,
        in_band * 100.0,
        BAND * 100.0,
        MIN_IN_BAND * 100.0
    );
    // Accounting: one wake-up per period sent plus the one that found the
    // limit; each period sent stepped the controller, lost its feedback,
    // had none due, or held with the gates off (its Feedback came while the
    // drive was disabled or in Fault: on a host whose neighbours take the
    // CPU, deadline misses trip the loop); the drive never saw more Commands than were sent (the last, safe one
    // included; an emulator that falls behind loses some in its socket
    // buffer: those show as its sequence gaps) and no damaged frame.
    assert_eq!(stats.periods, periods);
    assert_eq!(stats.wake_latency.count(), stats.periods + 1);
    assert_eq!(
        stats.periods,
        stats.controller_steps
            + stats.lost_feedback
            + stats.no_feedback_due
            + stats.held_with_gates_off,
        "{stats:?}"
    );
    if stats.fault_trips == 0 {
        assert_eq!(stats.held_with_gates_off, 0, "gates on throughout");
    }
    assert!(report.stats.commands <= stats.periods + 1);
    assert!(report.stats.commands > 0);
    assert_eq!(report.stats.bad_frames, 0);
    assert!(stats.controller_steps > 0);
}
