//! One file per verb; each has `run`.

pub mod clear;
pub mod controller;
pub mod demo;
pub mod disable;
pub mod dump;
pub mod enable;
pub mod experiment;
pub mod load;
pub mod monitor;
pub mod plot;
pub mod record;
pub mod speed;
pub mod status;
pub mod step;
pub mod stop;

use crate::cli::{Cli, Command};
use anyhow::{Context, Result};
use pmsm_api::{Action, Client};

/// Runs the verb of `cli`.
pub fn run(cli: &Cli) -> Result<()> {
    let socket = cli.socket_path();
    match &cli.command {
        Command::Speed(args) => speed::run(&socket, args),
        Command::Load(args) => load::run(&socket, args),
        Command::Enable => enable::run(&socket),
        Command::Disable => disable::run(&socket),
        Command::Stop => stop::run(&socket),
        Command::Clear => clear::run(&socket),
        Command::Controller(args) => controller::run(&socket, args),
        Command::Status(args) => status::run(&socket, args),
        Command::Monitor(args) => monitor::run(&socket, args),
        Command::Record(args) => record::run(&socket, args),
        Command::Dump(args) => dump::run(&socket, args),
        Command::Plot(args) => plot::run(args),
        Command::Step(step) => step::run(&socket, step),
        Command::Demo(args) => demo::run(args),
        Command::Experiment(e) => experiment::run(e),
    }
}

/// Sends `action` on `client`; prints `done` and the period the loop
/// applied it at. Returns that period.
pub fn apply(client: &mut Client, action: Action, done: &str) -> Result<Option<u64>> {
    let what = action_name(&action);
    // A deadline, not only the read timeout: on a subscribed connection
    // telemetry keeps arriving while the reply is awaited.
    let deadline = std::time::Instant::now() + crate::daemon::REPLY_TIMEOUT;
    let reply = client
        .request_by(action, deadline)
        .with_context(|| what.to_string())?;
    let period = reply.body.applied_period;
    match period {
        Some(p) => println!("{done} (applied at loop period {p})"),
        None => println!("{done}"),
    }
    Ok(period)
}

/// The request's name on the socket, for messages.
fn action_name(action: &Action) -> &'static str {
    match action {
        Action::Enable => "enable",
        Action::Disable => "disable",
        Action::QuickStop => "quick-stop",
        Action::ClearFaults => "clear-faults",
        Action::Speed { .. } => "speed",
        Action::Load { .. } => "load",
        Action::Controller { .. } => "controller",
        Action::Status => "status",
        Action::Subscribe { .. } => "subscribe",
        Action::Unsubscribe => "unsubscribe",
        Action::Record { .. } => "record",
        Action::Dump { .. } => "dump",
    }
}
