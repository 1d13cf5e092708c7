//! The command line, as clap types. Each verb's options live beside its
//! code in `cmd/`; this file only lists the verbs.

use crate::cmd;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Client of the pmsmd daemon, and the paper's experiment.
///
/// Exit codes: 0 ok; 1 refused by the daemon or failed; 2 bad command
/// line; 3 cannot reach the daemon; 4 timed out (no answer, or --wait ran
/// out).
#[derive(Debug, Parser)]
#[command(name = "pmsmctl", version, about, long_about = None, after_help = EXIT_CODES)]
pub struct Cli {
    /// The daemon's control socket [default: $PMSMD_SOCKET, else
    /// /run/pmsmd/pmsmd.sock if /run/pmsmd exists, else
    /// $XDG_RUNTIME_DIR/pmsmd.sock, else /tmp/pmsmd-UID.sock].
    #[arg(long, global = true, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Shown under every `--help`.
pub const EXIT_CODES: &str = "Exit codes: 0 ok, 1 refused or failed, 2 bad command line, \
3 cannot reach the daemon, 4 timed out.";

impl Cli {
    /// The control socket to use.
    pub fn socket_path(&self) -> PathBuf {
        self.socket
            .clone()
            .unwrap_or_else(pmsm_api::default_socket_path)
    }
}

/// The verbs.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Set the speed; with --wait, return once it is reached.
    #[command(after_help = EXIT_CODES)]
    Speed(cmd::speed::Args),
    /// Command the load stand's torque.
    #[command(after_help = EXIT_CODES)]
    Load(cmd::load::Args),
    /// Enable the drive (refused while a fault is latched).
    #[command(after_help = EXIT_CODES)]
    Enable,
    /// Disable the drive: gates off (running -> ready; ready -> disabled).
    #[command(after_help = EXIT_CODES)]
    Disable,
    /// Quick stop: ramp to zero at the configured deceleration, then
    /// disable.
    #[command(after_help = EXIT_CODES)]
    Stop,
    /// Clear a latched fault (the drive goes to Disabled, never straight
    /// back to Running).
    #[command(after_help = EXIT_CODES)]
    Clear,
    /// Switch the speed controller at run time (bumpless).
    #[command(after_help = EXIT_CODES)]
    Controller(cmd::controller::Args),
    /// The daemon's status.
    #[command(after_help = EXIT_CODES)]
    Status(cmd::status::Args),
    /// A live view: speed and reference over the last seconds, state,
    /// torque, load, faults. Lines instead of a chart when stdout is not a
    /// terminal. Ctrl-C ends it.
    #[command(after_help = EXIT_CODES)]
    Monitor(cmd::monitor::Args),
    /// Ask the daemon to record every sample to a file.
    #[command(after_help = EXIT_CODES)]
    Record(cmd::record::Args),
    /// Ask the daemon to write its flight recorder (the last seconds at
    /// full rate) to a file.
    #[command(after_help = EXIT_CODES)]
    Dump(cmd::dump::Args),
    /// Draw a recording (CSV or JSON lines) or a flight-recorder dump as a
    /// PNG figure.
    #[command(after_help = EXIT_CODES)]
    Plot(cmd::plot::Args),
    /// A speed or load step against the running daemon, measured from
    /// telemetry with the experiment's metrics.
    #[command(subcommand, after_help = EXIT_CODES)]
    Step(cmd::step::Step),
    /// The main job on a fresh machine: starts the daemon on the embedded
    /// drive, runs the paper's scenario through the control socket, shows
    /// it live, prints the metrics, writes the plots, stops the daemon.
    /// (Its daemon listens in a temporary directory: --socket is not used.)
    #[command(after_help = EXIT_CODES)]
    Demo(cmd::demo::Args),
    /// Run an experiment and compare it with the paper.
    #[command(subcommand)]
    Experiment(cmd::experiment::Experiment),
}
