//! `pmsmctl`: the client of the pmsmd daemon (one verb per file in `cmd/`),
//! its demo, and the paper's experiment.

mod band;
mod chart;
mod cli;
mod cmd;
mod daemon;
mod exit;
mod figure;
mod hil;
mod interrupt;
mod progress;
mod recording;
mod step_metrics;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = match cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // --help and --version print to stdout and succeed.
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { exit::USAGE } else { 0 });
        }
    };
    if !matches!(cli.command, cli::Command::Monitor(_)) {
        // Like any Unix filter: `pmsmctl status | head -1` ends quietly when
        // head does. The monitor instead sees the closed pipe and closes its
        // CSV file first.
        // SAFETY: setting a signal's disposition has no preconditions.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    match cmd::run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let (code, message) = exit::classify(&e);
            eprintln!("error: {message}");
            ExitCode::from(code)
        }
    }
}
