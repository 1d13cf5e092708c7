//! `--bus sim|IFACE`: the paper's scenario through the real-time loop and
//! the emulated drive (pmsm_experiment::hil).

use crate::cmd::experiment::{BusSpec, PaperArgs};
use anyhow::{bail, Result};
use pmsm_experiment::hil::{HilBus, HilConfig, HilRunner};
use pmsm_experiment::offline::ClosedLoopConfig;
use pmsm_experiment::{ClosedLoopRunner, ControllerKind, RunError, Scenario, Trace};
use std::sync::{Arc, Mutex};

/// The HIL bus for the arguments, or `None` for the offline run.
pub fn hil_bus(args: &PaperArgs) -> Result<Option<HilBus>> {
    Ok(match &args.bus {
        BusSpec::None => None,
        BusSpec::Sim | BusSpec::SimThreaded if args.emu_trace_dir.is_some() => bail!(
            "--emu-trace-dir is for a SocketCAN bus (where pmsm-emu writes it); with --bus sim \
             the emulator's trace goes to --emu-trace PATH"
        ),
        BusSpec::Sim => Some(HilBus::Sim {
            emu_trace: args.emu_trace.clone(),
        }),
        BusSpec::SimThreaded => Some(HilBus::SimThreaded {
            emu_trace: args.emu_trace.clone(),
        }),
        BusSpec::Interface(ifname) => match (&args.emu_trace_dir, &args.emu_trace) {
            (Some(dir), None) => Some(HilBus::SocketCan {
                ifname: ifname.clone(),
                trace_dir: dir.clone(),
            }),
            (_, Some(_)) => bail!(
                "--bus {ifname} reads the emulator's trace of each run from --emu-trace-dir DIR \
                 (`pmsm-emu --mode lockstep --bus {ifname} --trace-dir DIR`), not --emu-trace"
            ),
            (None, None) => bail!(
                "--bus {ifname} needs --emu-trace-dir DIR: the true speed comes from the emulator \
                 (`pmsm-emu --mode lockstep --bus {ifname} --trace-dir DIR`), which owns the plant"
            ),
        },
    })
}

/// The loop's log goes to stderr: its warnings (real-time scheduling
/// refused, a real bus over budget) and, once, the budget of the bus in use
/// (`RUST_LOG` overrides).
pub fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
                tracing_subscriber::EnvFilter::new("warn,pmsm_rt::bus_budget=info")
            }),
        )
        .try_init();
}

/// One HIL runner for the whole experiment (one drive: runs one after
/// another), shared by the runner factory so its figures outlive the runs.
#[derive(Clone)]
pub struct SharedHil(Arc<Mutex<HilRunner>>);

impl SharedHil {
    pub fn new(bus: HilBus, closed_loop: ClosedLoopConfig) -> SharedHil {
        SharedHil(Arc::new(Mutex::new(HilRunner::new(HilConfig {
            closed_loop,
            ..HilConfig::paper(bus)
        }))))
    }

    /// The next runs use `closed_loop` (see `HilRunner::set_closed_loop`).
    pub fn set_closed_loop(&self, closed_loop: ClosedLoopConfig) {
        let mut runner = self.0.lock().unwrap_or_else(|p| p.into_inner());
        runner.set_closed_loop(closed_loop);
    }

    /// Per run: transport counts and lockstep throughput.
    pub fn print_summary(&self) {
        let runner = self.0.lock().unwrap_or_else(|p| p.into_inner());
        for (kind, s) in runner.history() {
            let round_trip = match s.round_trip_p50_ns {
                Some(ns) => format!("round trip p50 {:.1} us", ns as f64 / 1e3),
                None => "round trip not timed (drive served inline)".to_string(),
            };
            println!(
                "hil {:<9} {} periods, {} lost, {} late, {} bad frames; {:.3} s wall, \
                 throughput {:.3} simulated s per wall-clock s; {round_trip}",
                kind.key(),
                s.periods,
                s.lost_feedback,
                s.late_feedback,
                s.bad_frames,
                s.wall_time_s,
                s.throughput,
            );
        }
    }
}

impl ClosedLoopRunner for SharedHil {
    fn run(
        &mut self,
        scenario: &Scenario,
        controller: ControllerKind,
        progress: &dyn Fn(f64),
    ) -> Result<Trace, RunError> {
        let mut runner = self.0.lock().unwrap_or_else(|p| p.into_inner());
        runner.run(scenario, controller, progress)
    }

    fn prepare(&mut self, scenario: &Scenario) {
        let mut runner = self.0.lock().unwrap_or_else(|p| p.into_inner());
        runner.prepare(scenario);
    }
}
