//! `pmsmctl controller NAME`: switch the speed controller at run time.

use anyhow::Result;
use pmsm_api::{Action, ControllerKind};
use std::path::Path;

/// Options of `controller`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// pi, p-eso, ftc-ftdo or ftc-ftdo-plus.
    #[arg(value_name = "NAME", value_parser = parse_controller)]
    pub name: ControllerKind,
}

/// A controller by name, for clap.
pub fn parse_controller(s: &str) -> Result<ControllerKind, String> {
    s.parse::<ControllerKind>().map_err(|_| {
        let names: Vec<&str> = ControllerKind::ALL.iter().map(|k| k.key()).collect();
        format!("unknown controller '{s}': use one of {}", names.join(", "))
    })
}

/// Sends the switch and says when the loop applied it.
pub fn run(socket: &Path, args: &Args) -> Result<()> {
    let mut client = crate::daemon::connect(socket)?;
    super::apply(
        &mut client,
        Action::Controller { name: args.name },
        &format!("controller {}", args.name),
    )?;
    Ok(())
}
