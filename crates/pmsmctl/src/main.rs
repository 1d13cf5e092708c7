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
    let cli = cli::Cli::parse();
    match cmd::run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let (code, message) = exit::classify(&e);
            eprintln!("error: {message}");
            ExitCode::from(code)
        }
    }
}
