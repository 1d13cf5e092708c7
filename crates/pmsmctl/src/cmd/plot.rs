//! `pmsmctl plot FILE [--out PNG]`: a recording (the daemon's `record`
//! file, a `monitor --csv` file, or a flight-recorder dump, whose trigger
//! instant is marked) as a PNG figure.

use anyhow::Result;
use std::path::PathBuf;

/// Options of `plot`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording: CSV or JSON lines with a t_s column.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// The PNG to write [default: FILE with the extension .png].
    #[arg(long, value_name = "PNG")]
    pub out: Option<PathBuf>,
}

/// Reads, draws, says where.
pub fn run(args: &Args) -> Result<()> {
    let png = args
        .out
        .clone()
        .unwrap_or_else(|| crate::figure::png_beside(&args.file));
    crate::figure::plot_file(&args.file, &png)?;
    println!("wrote {}", png.display());
    Ok(())
}
