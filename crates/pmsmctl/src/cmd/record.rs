//! `pmsmctl record FILE --seconds S`: the daemon records every sample of
//! the loop to FILE (on its machine); the summary is printed when it ends.

use anyhow::{bail, Context, Result};
use pmsm_api::{Action, Field, RecordFormat};
use std::path::{Path, PathBuf};

/// Options of `record`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The file the daemon writes (a relative path is taken from the
    /// current directory). `.csv`: CSV; otherwise JSON lines.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// How long to record, s.
    #[arg(long, value_name = "S", value_parser = crate::band::positive)]
    pub seconds: f64,
    /// File format [default: from the extension].
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Fields to record, comma-separated (e.g. speed_rpm,te_nm) [default:
    /// all].
    #[arg(long, value_name = "FIELD,...", value_delimiter = ',', value_parser = parse_field)]
    pub fields: Option<Vec<Field>>,
}

/// `--format`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Format {
    /// Comma-separated with a header line.
    Csv,
    /// One JSON object per line.
    Jsonl,
}

/// A field by its telemetry name.
pub fn parse_field(s: &str) -> Result<Field, String> {
    pmsm_api::ALL_FIELDS
        .into_iter()
        .find(|f| f.name() == s)
        .ok_or_else(|| {
            let names: Vec<&str> = pmsm_api::ALL_FIELDS.iter().map(|f| f.name()).collect();
            format!("unknown field '{s}': use {}", names.join(", "))
        })
}

/// Asks for the recording, waits for it to end, prints its summary; fails
/// if samples were lost or it was cut short.
pub fn run(socket: &Path, args: &Args) -> Result<()> {
    let path = std::path::absolute(&args.file)
        .with_context(|| format!("cannot resolve {}", args.file.display()))?;
    let Some(path_text) = path.to_str() else {
        bail!("{} is not valid UTF-8", path.display());
    };
    let mut client = crate::daemon::connect(socket)?;
    // The reply comes when the recording ends, however the daemon paces
    // its loop; the daemon's own shutdown ends it too.
    client.set_timeout(None)?;
    eprintln!("recording {} s to {} ...", args.seconds, path.display());
    let reply = client
        .request(Action::Record {
            path: path_text.to_string(),
            seconds: args.seconds,
            format: args.format.map(|f| match f {
                Format::Csv => RecordFormat::Csv,
                Format::Jsonl => RecordFormat::Jsonl,
            }),
            fields: args.fields.clone(),
        })
        .context("record")?;
    let Some(summary) = reply.body.recording else {
        bail!("pmsmd's reply to record has no summary");
    };
    println!(
        "recorded {} samples ({:.3} s) to {}, {} lost{}",
        summary.samples,
        summary.seconds,
        summary.path,
        summary.lost,
        if summary.complete { "" } else { ", cut short" }
    );
    if summary.lost > 0 {
        bail!(
            "the recording is missing {} samples (see the file's own note)",
            summary.lost
        );
    }
    if !summary.complete {
        bail!("the recording was cut short (the daemon is shutting down)");
    }
    Ok(())
}
