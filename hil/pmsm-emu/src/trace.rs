//! The true state the emulator records: it owns the plant, so it alone
//! knows the motor's real speed, torque and flux.

use std::io::Write;
use std::path::{Path, PathBuf};

/// True values at one sample boundary t_k (when Feedback k was sampled).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruePoint {
    /// Sequence of the Command this sample answered.
    pub sequence: u8,
    /// Plant time, s.
    pub time_s: f64,
    /// Mechanical speed, rpm.
    pub speed_rpm: f64,
    /// Electromagnetic torque, N m.
    pub torque_em_nm: f64,
    /// Shaft load torque, N m.
    pub load_torque_nm: f64,
    /// Stator flux linkage magnitude, Wb.
    pub flux_wb: f64,
}

/// One run: from the controller's boot-up heartbeat to its "stopped".
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EmuRun {
    /// Runs of one emulator count from 0.
    pub index: u32,
    /// One row per Command.
    pub points: Vec<TruePoint>,
    /// Samples not recorded because the trace was full.
    pub dropped: u64,
}

const HEADER: &str = "run,k,time_s,speed_rpm,torque_em_nm,load_torque_nm,flux_wb";

/// Writes the CSV of `runs`, one row per sample. Floats use Rust's
/// shortest round-trip form, so equal files mean bit-equal traces.
pub fn write_csv(out: &mut dyn Write, runs: &[EmuRun]) -> std::io::Result<()> {
    writeln!(out, "{HEADER}")?;
    for run in runs {
        for (k, p) in run.points.iter().enumerate() {
            writeln!(
                out,
                "{},{},{:?},{:?},{:?},{:?},{:?}",
                run.index, k, p.time_s, p.speed_rpm, p.torque_em_nm, p.load_torque_nm, p.flux_wb
            )?;
        }
    }
    Ok(())
}

/// The CSV of [`write_csv`] as a string.
pub fn runs_to_csv(runs: &[EmuRun]) -> String {
    let rows: usize = runs.iter().map(|r| r.points.len()).sum();
    let mut out = Vec::with_capacity(64 * (rows + 1));
    // Writing into a Vec cannot fail, and the CSV is ASCII.
    let _ = write_csv(&mut out, runs);
    String::from_utf8_lossy(&out).into_owned()
}

/// The temporary file the CSV is written to before it replaces `path`:
/// the same name with `.tmp` appended, in the same directory (a rename
/// does not cross file systems).
fn temporary_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".tmp");
    PathBuf::from(name)
}

/// Checks, before any run, that `path` can take a trace: not a
/// directory, in a directory where its temporary file can be created.
/// Nothing is left behind.
pub fn check_writable(path: &Path) -> std::io::Result<()> {
    if path.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::IsADirectory,
            "is a directory",
        ));
    }
    let tmp = temporary_path(path);
    std::fs::File::create(&tmp)?;
    std::fs::remove_file(&tmp)
}

/// Writes the CSV atomically (temporary file, then rename): a reader never
/// sees half a file. On failure the temporary file is removed.
pub fn write_runs_csv(path: &Path, runs: &[EmuRun]) -> std::io::Result<()> {
    if path.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::IsADirectory,
            "is a directory",
        ));
    }
    let tmp = temporary_path(path);
    let written = (|| {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        write_csv(&mut f, runs)?;
        f.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        // Best effort: the error that matters is the write's.
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Why a trace file could not be read back.
#[derive(Debug, thiserror::Error)]
pub enum TraceParseError {
    /// The file could not be read.
    #[error("cannot read the trace file")]
    Io(#[from] std::io::Error),
    /// A line is not what [`write_runs_csv`] writes.
    #[error("trace line {line}: {reason}")]
    Format {
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: &'static str,
    },
}

/// Reads a CSV written by [`write_runs_csv`] back into runs (sequence
/// numbers are not stored: they come back as `k mod 256`).
pub fn read_runs_csv(path: &Path) -> Result<Vec<EmuRun>, TraceParseError> {
    let text = std::fs::read_to_string(path)?;
    parse_runs_csv(&text)
}

/// Parses the text of a CSV written by [`write_runs_csv`].
pub fn parse_runs_csv(text: &str) -> Result<Vec<EmuRun>, TraceParseError> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h == HEADER => {}
        _ => {
            return Err(TraceParseError::Format {
                line: 1,
                reason: "missing or wrong header",
            })
        }
    }
    let mut runs: Vec<EmuRun> = Vec::new();
    for (i, line) in lines {
        let bad = |reason| TraceParseError::Format {
            line: i + 1,
            reason,
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 7 {
            return Err(bad("expected 7 fields"));
        }
        let run: u32 = f[0].parse().map_err(|_| bad("bad run index"))?;
        let k: usize = f[1].parse().map_err(|_| bad("bad sample index"))?;
        let num = |s: &str| s.parse::<f64>().map_err(|_| bad("bad number"));
        let point = TruePoint {
            // The wire's sequence counts modulo 256; `k % 256` fits.
            sequence: (k % 256) as u8,
            time_s: num(f[2])?,
            speed_rpm: num(f[3])?,
            torque_em_nm: num(f[4])?,
            load_torque_nm: num(f[5])?,
            flux_wb: num(f[6])?,
        };
        if runs.last().is_some_and(|r| run < r.index) {
            return Err(bad("run index out of order"));
        }
        if runs.last().is_none_or(|r| r.index != run) {
            runs.push(EmuRun {
                index: run,
                points: Vec::new(),
                dropped: 0,
            });
        }
        let r = runs.last_mut().ok_or(bad("no run"))?;
        if r.points.len() != k {
            return Err(bad("sample index out of order"));
        }
        r.points.push(point);
    }
    Ok(runs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trips_bit_for_bit() {
        let p = |k: u8, x: f64| TruePoint {
            sequence: k,
            time_s: f64::from(k) * 50e-6,
            speed_rpm: x,
            torque_em_nm: -x / 3.0,
            load_torque_nm: 0.1 + 0.2,
            flux_wb: 1e-300,
        };
        let runs = vec![
            EmuRun {
                index: 0,
                points: vec![p(0, 1.0 / 3.0), p(1, 999.999_999_999_9)],
                dropped: 0,
            },
            EmuRun {
                index: 1,
                points: vec![p(0, -0.0)],
                dropped: 0,
            },
        ];
        let back = parse_runs_csv(&runs_to_csv(&runs)).unwrap();
        assert_eq!(back, runs);
        assert!(parse_runs_csv("nope\n").is_err());
        let bad = format!("{HEADER}\n0,1,1,2,3,4,5\n");
        assert!(parse_runs_csv(&bad).is_err());
        let backwards = format!("{HEADER}\n1,0,1,2,3,4,5\n0,0,1,2,3,4,5\n");
        assert!(parse_runs_csv(&backwards).is_err());
    }

    #[test]
    fn a_directory_is_refused_and_nothing_is_left_behind() {
        let dir = std::env::temp_dir().join(format!("pmsm-emu-trace-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = check_writable(&dir).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::IsADirectory);
        assert!(write_runs_csv(&dir, &[]).is_err());
        assert!(!temporary_path(&dir).exists());
        // A file in it is fine, and the check leaves nothing.
        let file = dir.join("t.csv");
        check_writable(&file).unwrap();
        assert!(!file.exists() && !temporary_path(&file).exists());
        write_runs_csv(&file, &[]).unwrap();
        assert_eq!(read_runs_csv(&file).unwrap(), vec![]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
