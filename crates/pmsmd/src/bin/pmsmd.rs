//! `pmsmd`: parse the command line, start the daemon, wait for SIGINT or
//! SIGTERM, shut down. Exit codes: 0 after a clean shutdown, 1 when the
//! daemon could not start or stop cleanly, 2 for a bad configuration.

use clap::Parser;
use pmsmd::{Cli, Daemon};
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let config = match cli.config() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("pmsmd: {e}");
            return ExitCode::from(2);
        }
    };
    if cli.print_config {
        let mut effective = config.clone();
        effective.socket.path = Some(config.socket_path());
        print!("{}", effective.to_toml());
        return ExitCode::SUCCESS;
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let result = Daemon::start(config).and_then(|d| d.run_until_signal());
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            eprintln!("pmsmd: {e}");
            ExitCode::from(e.exit_code() as u8)
        }
    }
}
