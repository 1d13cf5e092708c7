//! `pmsmctl load NM [--rise S]`: the load stand's torque.

use anyhow::Result;
use pmsm_api::Action;
use std::path::Path;

/// Options of `load`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Load torque, N m, opposing positive speed.
    #[arg(value_name = "NM", allow_negative_numbers = true, value_parser = crate::band::finite)]
    pub nm: f64,
    /// Rise time of the ramp to it, s [default: a step].
    #[arg(long, value_name = "S", allow_negative_numbers = true, value_parser = crate::band::non_negative)]
    pub rise: Option<f64>,
}

/// Sends the load and says when the loop applied it.
pub fn run(socket: &Path, args: &Args) -> Result<()> {
    let mut client = crate::daemon::connect(socket)?;
    let done = match args.rise {
        Some(r) if r > 0.0 => format!("load {} N m, rising in {r} s", args.nm),
        _ => format!("load {} N m", args.nm),
    };
    super::apply(
        &mut client,
        Action::Load {
            nm: args.nm,
            rise_s: args.rise,
        },
        &done,
    )?;
    Ok(())
}
