//! `pmsmctl dump FILE [--seconds S]`: the daemon writes its flight
//! recorder's newest samples (every period) to FILE (on its machine);
//! `pmsmctl plot FILE` draws it with the trigger instant marked.

use anyhow::{bail, Context, Result};
use pmsm_api::Action;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How long the daemon may take to copy and write a dump (a few MB).
const DUMP_TIMEOUT: Duration = Duration::from_secs(60);

/// Options of `dump`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The file the daemon writes (a relative path is taken from the
    /// current directory): CSV with a `# flight-recorder {...}` header
    /// line.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// How far back, s of loop time [default: the daemon's fault window,
    /// flight_recorder.before_s + after_s]. At most the ring's length.
    #[arg(long, value_name = "S", value_parser = crate::band::positive)]
    pub seconds: Option<f64>,
}

/// Asks for the dump, prints what it holds; warns if samples of the
/// window are missing (the file's header says how many and why).
pub fn run(socket: &Path, args: &Args) -> Result<()> {
    let path = std::path::absolute(&args.file)
        .with_context(|| format!("cannot resolve {}", args.file.display()))?;
    let Some(path_text) = path.to_str() else {
        bail!("{} is not valid UTF-8", path.display());
    };
    let mut client = crate::daemon::connect(socket)?;
    client.set_timeout(Some(DUMP_TIMEOUT))?;
    let reply = client
        .request(Action::Dump {
            path: path_text.to_string(),
            seconds: args.seconds,
        })
        .context("dump")?;
    let Some(summary) = reply.body.dump else {
        bail!("pmsmd's reply to dump has no summary");
    };
    println!("wrote {}: {}", summary.path, summary.describe());
    if summary.lost > 0 {
        eprintln!(
            "warning: {} samples of the window are missing (marked in the file)",
            summary.lost
        );
    }
    Ok(())
}
