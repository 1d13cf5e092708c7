//! The command line, as clap types.

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::str::FromStr;

/// Control and experiment tool of pmsm-hil.
#[derive(Debug, Parser)]
#[command(name = "pmsmctl", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Top-level commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run an experiment and compare it with the paper.
    #[command(subcommand)]
    Experiment(Experiment),
}

/// The experiments.
#[derive(Debug, Subcommand)]
pub enum Experiment {
    /// The paper's scenario (0 -> 1000 rpm, 2 N m load step at 0.3 s, 0.6 s)
    /// for PI, P+ESO, FTC+FTDO and FTC+FTDO+; prints the metrics beside the paper's
    /// Table 4 and the physical limits.
    Paper(PaperArgs),
}

/// Options of `experiment paper`.
#[derive(Debug, Args)]
pub struct PaperArgs {
    /// Write the report as JSON to this file.
    #[arg(long, value_name = "PATH")]
    pub json: Option<PathBuf>,
    /// Write speed.png and torque.png into this directory (created if
    /// missing).
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Where the closed loop runs: `sim` = the real-time loop against the
    /// emulated drive over an in-process bus, lockstep (the whole HIL path);
    /// `none` = plant and controller in this process (offline); a SocketCAN
    /// interface such as `vcan0` = the loop against a separate
    /// `pmsm-emu --mode lockstep --bus vcan0 --trace PATH` (pass the same
    /// PATH as --emu-trace). HIL runs the nominal load instant only.
    #[arg(long, value_name = "BUS", default_value = "sim", value_parser = BusSpec::from_str)]
    pub bus: BusSpec,
    /// The emulator's true-state trace: with a SocketCAN bus, the file
    /// `pmsm-emu --trace` writes (read back after each run); with `sim`,
    /// written here in the same format.
    #[arg(long, value_name = "PATH")]
    pub emu_trace: Option<PathBuf>,
    /// Periods from a sample to the start of the vector decided on it: 1
    /// (the paper's timing) or 2 (the real-time loop's two-sample
    /// pipeline, with the DTC's delay compensation on; docs/control.md).
    #[arg(long, value_name = "1|2", default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    pub actuation_delay: u8,
    /// Worker threads for the runs (default: the machine's cores).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..=256))]
    pub jobs: Option<u16>,
}

/// Where the closed loop runs. A string rather than a fixed list: CAN
/// interface names are open-ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusSpec {
    /// No bus: the plant and the controllers run in this process.
    None,
    /// The HIL path on an in-process bus.
    Sim,
    /// The HIL path on a SocketCAN interface.
    Interface(String),
}

impl BusSpec {
    /// The name the report records for the runner.
    pub fn runner_name(&self) -> &'static str {
        match self {
            BusSpec::None => "offline",
            BusSpec::Sim => "hil-sim",
            BusSpec::Interface(_) => "hil-socketcan",
        }
    }
}

impl FromStr for BusSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "none" => Ok(BusSpec::None),
            "sim" => Ok(BusSpec::Sim),
            name => match pmsm_bus::check_interface_name(name) {
                Ok(()) => Ok(BusSpec::Interface(name.to_string())),
                Err(e) => Err(format!(
                    "unsupported bus '{name}': {e}; use none, sim or a CAN interface name \
                     such as vcan0"
                )),
            },
        }
    }
}
