//! `pmsm-emu`: the emulated drive on a CAN interface (or in process, for a
//! quick look at what it would put on a bus).

//!
//! Exit status: 0 when a limit, a closed bus or SIGTERM/SIGINT ended the
//! run (or whoever read the standard output closed it), 2 for a command
//! line it refuses (checked before anything runs), 1 when the run itself
//! failed.
//!
//! SIGTERM or SIGINT stops it cleanly: the serving loop sees the flag
//! within its wake-up interval (a period free-running, 20 ms lockstep),
//! the open run is closed and its trace saved marked incomplete
//! (`ended=0` in its run file), the final counts go to stderr (and the
//! summary to stdout, as at any end), exit 0. A second signal while that
//! runs ends the process at once (exit 1).

use anyhow::{anyhow, Context};
use clap::{Parser, ValueEnum};
use pmsm_bus::{
    BusStats, CanBus, FaultConfig, FaultyBus, InProcessBus, InProcessConfig, SeededFaults,
    SocketCanBus,
};
use pmsm_emu::{
    DcBusInjection, EmuConfig, EmuLimits, EmuMode, Emulator, FaultInjection, ProtectionConfig,
    SafeReaction, DEFAULT_WATCHDOG_PERIODS, MAX_TRACE_CAPACITY, VECTOR_LIFETIME_PERIODS,
    ZERO_VECTOR_GRACE_PERIODS,
};
use pmsm_plant::PlantConfig;
use pmsm_protocol::{BusBudget, BusKind, NodeId, TrafficPlan};
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Reaction {
    GatesOff,
    Brake,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    FreeRunning,
    Lockstep,
}

/// The emulated PMSM drive and load stand behind the pmsm-hil CAN protocol.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// SocketCAN interface (vcan0, can0, ...), or `sim` for an in-process bus
    /// with nobody else on it (prints the bus budget and exits at the limit).
    #[arg(long, default_value = "vcan0")]
    bus: String,
    /// Drive node id, 1..=15.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=15))]
    node: u8,
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    mode: Mode,
    /// DC-bus voltage, V.
    #[arg(long, default_value_t = pmsm_core::DEFAULT_DC_BUS_V)]
    dc_bus_v: f64,
    /// Periods without a valid Command before the drive trips (its command
    /// timeout: the --timeout-reaction, the watchdog fault latched until a
    /// Command with the fault-reset bit).
    #[arg(long, default_value_t = DEFAULT_WATCHDOG_PERIODS)]
    watchdog_periods: u32,
    /// The safe state after the command timeout: gates off (coast) or a
    /// short-circuit brake (V0).
    #[arg(long, value_enum, default_value_t = Reaction::GatesOff)]
    timeout_reaction: Reaction,
    /// Over-current trip level, A (a phase current magnitude).
    #[arg(long, default_value_t = ProtectionConfig::default().max_current_a)]
    trip_current_a: f64,
    /// DC-bus window: a bus below this trips, V.
    #[arg(long, default_value_t = ProtectionConfig::default().dc_bus_min_v)]
    trip_dc_bus_min_v: f64,
    /// DC-bus window: a bus above this trips, V.
    #[arg(long, default_value_t = ProtectionConfig::default().dc_bus_max_v)]
    trip_dc_bus_max_v: f64,
    /// Over-speed trip level, rpm.
    #[arg(long, default_value_t = ProtectionConfig::default().over_speed_rpm)]
    trip_over_speed_rpm: f64,
    /// Inject an over-current (the comparator sees 1.5 x the trip level)
    /// at this period of every run.
    #[arg(long)]
    inject_over_current_at: Option<u64>,
    /// Inject a DC-bus excursion in every run: VOLTS@PERIOD+COUNT (e.g.
    /// `150@20000+4000`: from period 20000 the bus moves towards 150 V at
    /// 0.2 V per period, holds until 4000 periods have passed, then moves
    /// back).
    #[arg(long, value_parser = parse_dc_bus_injection)]
    inject_dc_bus: Option<DcBusInjection>,
    /// Frame faults on every frame the drive sends (Feedback, DriveStatus,
    /// LoadFeedback, Heartbeat), seeded: comma-separated KEY=VALUE of drop,
    /// corrupt, delay (P@DURATION, e.g. 0.002@3periods), duplicate,
    /// reorder, length, silence (FROM+COUNT frames), flood (foreign frames
    /// after each frame), ids (0xID[/0xMASK]), seed. E.g.
    /// `drop=0.01,duplicate=0.001,silence=20000+400,seed=7`.
    #[arg(long, value_name = "SPEC")]
    inject: Option<FaultConfig>,
    /// Free-running: periods a Command's vector acts without a newer
    /// Command (>= 1); then V0 for the grace below.
    #[arg(long, default_value_t = VECTOR_LIFETIME_PERIODS)]
    vector_lifetime_periods: f64,
    /// Free-running: periods of V0 after a vector expired (>= 0); then the
    /// gates go off (pulse inhibit: the motor coasts) until the next
    /// Command.
    #[arg(long, default_value_t = ZERO_VECTOR_GRACE_PERIODS)]
    zero_vector_grace_periods: f64,
    /// Write the true-state trace of every run into this one CSV: started
    /// at launch, each run appended (fsync'd) at its end and the open one
    /// at exit.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Write each run's true-state trace to a file of its own in this
    /// (existing) directory, `run-<id>.csv` with the run id the
    /// controller's boot-up announced, complete on disk (fsync'd) before
    /// the drive acknowledges the run's end. What `pmsmctl experiment
    /// paper --bus IFACE --emu-trace-dir DIR` reads.
    #[arg(long, value_name = "DIR")]
    trace_dir: Option<PathBuf>,
    /// Stop after this many seconds (wall clock), a positive number.
    #[arg(long, value_parser = parse_duration, allow_negative_numbers = true)]
    duration: Option<Duration>,
    /// Stop after this many Commands.
    #[arg(long)]
    periods: Option<u64>,
    /// Stop after this many runs ended (controller heartbeat "stopped").
    #[arg(long)]
    runs: Option<u64>,
    /// Rows of trace reserved per run (at most 20 000 000).
    #[arg(long, default_value_t = 200_000, value_parser = parse_trace_capacity)]
    trace_capacity: usize,
    /// Serve SCHED_FIFO at this priority (1..=99).
    #[arg(long)]
    rt_priority: Option<u8>,
    /// Pin the emulator to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Free-running: spin on the socket instead of blocking in poll (a
    /// drive answers at once; costs a core).
    #[arg(long)]
    busy_poll: bool,
    /// Bit rate of the real bus the load is printed for, bit/s.
    #[arg(long, default_value_t = 1_000_000.0, value_parser = parse_bitrate,
          allow_negative_numbers = true)]
    bitrate: f64,
}

/// `--duration`: seconds, positive and finite, at most what a `Duration`
/// holds.
fn parse_duration(text: &str) -> Result<Duration, String> {
    let s: f64 = text
        .parse()
        .map_err(|_| format!("`{text}` is not a number of seconds"))?;
    if !(s.is_finite() && s > 0.0) {
        return Err(format!(
            "{text} s: must be a positive, finite number of seconds"
        ));
    }
    Duration::try_from_secs_f64(s).map_err(|_| format!("{text} s is too long"))
}

/// `--inject-dc-bus`: `VOLTS@PERIOD+COUNT`.
fn parse_dc_bus_injection(text: &str) -> Result<DcBusInjection, String> {
    let bad = || format!("`{text}`: expected VOLTS@PERIOD+COUNT, e.g. 150@20000+4000");
    let (volts, rest) = text.split_once('@').ok_or_else(bad)?;
    let (from, count) = rest.split_once('+').ok_or_else(bad)?;
    let injection = DcBusInjection {
        volts: volts.trim().parse().map_err(|_| bad())?,
        from_period: from.trim().parse().map_err(|_| bad())?,
        periods: count.trim().parse().map_err(|_| bad())?,
    };
    FaultInjection {
        dc_bus: Some(injection),
        ..FaultInjection::default()
    }
    .validate()
    .map_err(|e| format!("`{text}`: {e}"))?;
    Ok(injection)
}

/// `--trace-capacity`: rows, up to `MAX_TRACE_CAPACITY`.
fn parse_trace_capacity(text: &str) -> Result<usize, String> {
    let rows: usize = text
        .parse()
        .map_err(|_| format!("`{text}` is not a number of rows"))?;
    if rows > MAX_TRACE_CAPACITY {
        return Err(format!("{rows} rows: at most {MAX_TRACE_CAPACITY}"));
    }
    Ok(rows)
}

/// `--bitrate`: bit/s, positive and finite.
fn parse_bitrate(text: &str) -> Result<f64, String> {
    let bps: f64 = text
        .parse()
        .map_err(|_| format!("`{text}` is not a bit rate"))?;
    if !(bps.is_finite() && bps > 0.0) {
        return Err(format!("{text} bit/s: must be positive and finite"));
    }
    Ok(bps)
}

/// How the program ends when it does not succeed.
#[derive(Debug)]
enum Failure {
    /// The command line asks for something impossible: exit 2, nothing ran.
    Usage(anyhow::Error),
    /// The run failed: exit 1.
    Run(anyhow::Error),
    /// The standard output was closed (`pmsm-emu ... | head`): stop quietly.
    StdoutClosed,
}

impl From<pmsm_emu::EmuError> for Failure {
    fn from(e: pmsm_emu::EmuError) -> Failure {
        Failure::Run(e.into())
    }
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Failure {
        Failure::Run(e)
    }
}

/// A line on the standard output; a closed pipe ends the program quietly.
macro_rules! say {
    ($($arg:tt)*) => {
        writeln!(std::io::stdout(), $($arg)*).map_err(|e| {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                Failure::StdoutClosed
            } else {
                Failure::Run(anyhow!(e).context("writing to the standard output"))
            }
        })
    };
}

fn main() -> ExitCode {
    let (e, code) = match run(Args::parse()) {
        Ok(()) | Err(Failure::StdoutClosed) => return ExitCode::SUCCESS,
        Err(Failure::Usage(e)) => (e, 2),
        Err(Failure::Run(e)) => (e, 1),
    };
    let _ = writeln!(std::io::stderr(), "pmsm-emu: error: {e:#}");
    ExitCode::from(code)
}

/// Runs the drive on `bus`, behind `faults` when there are any; the bus's
/// counters (the faults' included).
fn serve<B: CanBus>(
    emu: &mut Emulator,
    bus: B,
    faults: Option<SeededFaults>,
    stop: &AtomicBool,
    limits: EmuLimits,
) -> Result<BusStats, Failure> {
    match faults {
        Some(faults) => {
            let mut bus = FaultyBus::new(bus, faults);
            emu.run(&mut bus, stop, limits)?;
            Ok(bus.stats())
        }
        None => {
            let mut bus = bus;
            emu.run(&mut bus, stop, limits)?;
            Ok(bus.stats())
        }
    }
}

/// SIGTERM and SIGINT set `stop` (and note which one came in `which`);
/// a second one while `stop` is set exits at once, status 1.
fn stop_on_signals(stop: &Arc<AtomicBool>, which: &Arc<AtomicUsize>) -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    for signal in [SIGTERM, SIGINT] {
        // Registered first, so it sees the flag as it was before this
        // signal's own handler below set it.
        signal_hook::flag::register_conditional_shutdown(signal, 1, Arc::clone(stop))?;
        signal_hook::flag::register_usize(signal, Arc::clone(which), signal as usize)?;
        signal_hook::flag::register(signal, Arc::clone(stop))?;
    }
    Ok(())
}

fn signal_name(signal: usize) -> &'static str {
    match i32::try_from(signal) {
        Ok(signal_hook::consts::SIGTERM) => "SIGTERM",
        Ok(signal_hook::consts::SIGINT) => "SIGINT",
        _ => "a signal",
    }
}

/// The final counts after a signal stopped the drive, on stderr (stdout
/// may be gone with whoever sent the signal).
/// `saved`: the traces were written (there are trace files, and saving
/// them at the end did not fail).
fn report_signal_stop(signal: usize, emu: &Emulator, saved: bool) {
    let s = emu.stats();
    let ended = emu.runs().iter().filter(|r| r.ended).count();
    let open = match (emu.closed_by_finish(), saved) {
        (Some((run_id, rows)), true) => format!(
            "run {run_id} was open: closed with {rows} rows, its trace saved marked incomplete \
             (ended=0)"
        ),
        (Some((run_id, rows)), false) => {
            format!("run {run_id} was open: closed with {rows} rows (no trace saved)")
        }
        (None, _) => "no run was open".to_owned(),
    };
    let _ = writeln!(
        std::io::stderr(),
        "pmsm-emu: stopped by {}: {} commands, {} frames sent ({} refused), {} bad frames, \
         {} runs ({} ended by the controller's stopped); faults: {} watchdog trips, {} \
         protection trips, {} plant errors; {open}",
        signal_name(signal),
        s.commands,
        s.frames_sent,
        s.send_failures,
        s.bad_frames,
        emu.runs().len(),
        ended,
        s.watchdog_trips,
        s.protection_trips,
        s.plant_errors,
    );
}

fn run(args: Args) -> Result<(), Failure> {
    let stop = Arc::new(AtomicBool::new(false));
    let which_signal = Arc::new(AtomicUsize::new(0));
    stop_on_signals(&stop, &which_signal)
        .map_err(|e| Failure::Run(anyhow!(e).context("installing the SIGTERM/SIGINT handlers")))?;
    let limits = EmuLimits {
        max_commands: args.periods,
        max_runs: args.runs,
        duration: args.duration,
    };
    if args.bus == "sim" && limits == EmuLimits::default() {
        return Err(Failure::Usage(anyhow!(
            "--bus sim needs --duration, --periods or --runs (nobody else is on that bus)"
        )));
    }
    let node = NodeId::new(args.node).map_err(|e| Failure::Usage(anyhow!("--node: {e}")))?;
    let cfg = EmuConfig {
        node,
        mode: match args.mode {
            Mode::FreeRunning => EmuMode::FreeRunning,
            Mode::Lockstep => EmuMode::Lockstep,
        },
        plant: PlantConfig {
            dc_bus_v: args.dc_bus_v,
            ..PlantConfig::default()
        },
        watchdog_periods: args.watchdog_periods,
        vector_lifetime_periods: args.vector_lifetime_periods,
        zero_vector_grace_periods: args.zero_vector_grace_periods,
        trace_capacity: if args.trace.is_some() || args.trace_dir.is_some() {
            args.trace_capacity
        } else {
            0
        },
        trace_path: args.trace.clone(),
        trace_dir: args.trace_dir.clone(),
        rt_priority: args.rt_priority,
        cpu: args.cpu,
        busy_poll: args.busy_poll,
        protection: ProtectionConfig {
            max_current_a: args.trip_current_a,
            dc_bus_min_v: args.trip_dc_bus_min_v,
            dc_bus_max_v: args.trip_dc_bus_max_v,
            over_speed_rpm: args.trip_over_speed_rpm,
            timeout_reaction: match args.timeout_reaction {
                Reaction::GatesOff => SafeReaction::GatesOff,
                Reaction::Brake => SafeReaction::Brake,
            },
        },
        inject: FaultInjection {
            over_current_at_period: args.inject_over_current_at,
            dc_bus: args.inject_dc_bus,
        },
        ..EmuConfig::default()
    };
    let mut emu = Emulator::new(cfg).map_err(|e| Failure::Usage(e.into()))?;

    let budget = BusBudget::compute(
        BusKind::Classical {
            bitrate_bps: args.bitrate,
        },
        &TrafficPlan::default(),
    );
    say!("pmsm-emu: bus load at {} bit/s: {budget}", args.bitrate)?;
    if !budget.fits() {
        say!(
            "pmsm-emu: WARNING: the 20 kHz traffic needs {:.0} % of a {} kbit/s bus: only vcan \
             or an in-process bus carries it",
            budget.load_percent_worst,
            args.bitrate / 1e3
        )?;
    }
    say!(
        "pmsm-emu: node {} on {} ({:?}), watchdog {} periods, vector lifetime {} periods, \
         then V0 for {} periods, then gates off",
        args.node,
        args.bus,
        emu.config().mode,
        args.watchdog_periods,
        args.vector_lifetime_periods,
        args.zero_vector_grace_periods
    )?;
    let filters = emu.rx_filters();
    let faults = args
        .inject
        .map(SeededFaults::new)
        .transpose()
        .map_err(|e| Failure::Usage(anyhow!("--inject: {e}")))?;
    if let Some(f) = &faults {
        say!("pmsm-emu: injecting frame faults {}", f.config())?;
    }
    let served = if args.bus == "sim" {
        let bus = InProcessBus::new(InProcessConfig::default());
        serve(&mut emu, bus.endpoint(&filters), faults, &stop, limits)
    } else {
        let socket = SocketCanBus::open(&args.bus, &filters)
            .with_context(|| format!("opening {}", args.bus))?;
        serve(&mut emu, socket, faults, &stop, limits)
    };
    let signal = which_signal.load(Ordering::Relaxed);
    if signal != 0 {
        let traced = emu.config().trace_dir.is_some() || emu.config().trace_path.is_some();
        report_signal_stop(signal, &emu, traced && served.is_ok());
    }
    let bus_stats = served?;
    let s = emu.stats();
    say!(
        "pmsm-emu: {} commands, {} runs, {} bad frames, {} sequence gaps, {} watchdog trips, \
         {} load commands ({} refused), {} resyncs, {} vector expiries ({} to gates off), \
         {} frames sent ({} refused), {} trace rows dropped, {} plant errors; bus {:?}",
        s.commands,
        s.runs_finished,
        s.bad_frames,
        s.sequence_gaps,
        s.watchdog_trips,
        s.load_commands,
        s.load_commands_refused,
        s.resyncs,
        s.vector_expiries,
        s.gates_off_expiries,
        s.frames_sent,
        s.send_failures,
        s.trace_dropped,
        s.plant_errors,
        bus_stats
    )?;
    say!(
        "pmsm-emu: rejected commands: {} repeated, {} stale sequence, {} outside a run; \
         {} receives found the interface down",
        s.repeated_commands,
        s.stale_sequence_commands,
        s.commands_outside_run,
        s.interface_down_events
    )?;
    say!(
        "pmsm-emu: run handshake: {} stopped heartbeats of another run id ignored, {} repeated \
         stops acknowledged again, {} repeated boot-ups answered",
        s.foreign_stops,
        s.repeated_stops,
        s.repeated_boot_ups
    )?;
    if let Some(d) = &args.trace_dir {
        say!(
            "pmsm-emu: a trace file per run (run-<id>.csv) in {}",
            d.display()
        )?;
    }
    if let Some(p) = &args.trace {
        say!(
            "pmsm-emu: trace of {} run(s) in {}",
            emu.runs().len(),
            p.display()
        )?;
    }
    Ok(())
}
