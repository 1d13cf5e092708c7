//! The true state the emulator records: it owns the plant, so it alone
//! knows the motor's real speed, torque and flux.
//!
//! Two files take it. The run file (`--trace-dir DIR`: `DIR/run-<id>.csv`,
//! [`run_file_name`]) holds one run, named and headed by its run id, and is
//! complete on disk (written, fsync'd, renamed into place, the directory
//! fsync'd) before the drive acknowledges the run's end: a reader that has
//! the acknowledgement of run `id` reads that run's own rows, checked
//! against its header ([`read_run_file`]): its row count, whether the
//! run ended by the controller's "stopped" (`ended=1`) or was closed by
//! the emulator's exit (`ended=0`, incomplete), and an end line after
//! the rows with their count and an FNV-1a 64 checksum of the CSV part,
//! so that a file cut short or altered is refused. The multi-run file (`--trace
//! FILE`) holds every run of the emulator in one CSV ([`write_csv`]), each
//! run appended (and fsync'd) at its end; it is the file to compare or plot
//! whole experiments with, not one a reader checks a run against.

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
    /// The run id the controller's boot-up announced (0: none). The
    /// multi-run CSV does not store it (it reads back as 0); the run file
    /// does.
    pub run_id: u16,
    /// One row per Command.
    pub points: Vec<TruePoint>,
    /// Samples not recorded because the trace was full.
    pub dropped: u64,
    /// Whether the controller's "stopped" of this run ended it. `false`:
    /// the emulator closed it without that (it exited or was stopped by a
    /// signal mid-run, or a new run's boot-up cut it short), so the run's
    /// rows end wherever the drive stopped, not where the loop did. The
    /// multi-run CSV does not store it (it reads back as `false`); the run
    /// file does (`ended=`).
    pub ended: bool,
}

const HEADER: &str = "run,k,time_s,speed_rpm,torque_em_nm,load_torque_nm,flux_wb";

/// Writes the CSV of `runs`, one row per sample. Floats use Rust's
/// shortest round-trip form, so equal files mean bit-equal traces.
pub fn write_csv(out: &mut dyn Write, runs: &[EmuRun]) -> std::io::Result<()> {
    writeln!(out, "{HEADER}")?;
    for run in runs {
        write_rows(out, run)?;
    }
    Ok(())
}

/// The rows of one run, without a header.
fn write_rows(out: &mut dyn Write, run: &EmuRun) -> std::io::Result<()> {
    for (k, p) in run.points.iter().enumerate() {
        writeln!(
            out,
            "{},{},{:?},{:?},{:?},{:?},{:?}",
            run.index, k, p.time_s, p.speed_rpm, p.torque_em_nm, p.load_torque_nm, p.flux_wb
        )?;
    }
    Ok(())
}

/// Starts the multi-run CSV at `path`: the header alone (replacing what
/// was there), fsync'd.
pub fn create_runs_csv(path: &Path) -> std::io::Result<()> {
    refuse_directory(path)?;
    let mut f = std::fs::File::create(path)?;
    writeln!(f, "{HEADER}")?;
    f.sync_all()
}

/// Appends one run's rows to the multi-run CSV [`create_runs_csv`]
/// started, fsync'd: the cost of a run's end is that run's rows, whatever
/// came before. A reader may see a run half appended; the run file is the
/// one to check a run against.
pub fn append_run_csv(path: &Path, run: &EmuRun) -> std::io::Result<()> {
    let f = std::fs::OpenOptions::new().append(true).open(path)?;
    let mut out = std::io::BufWriter::new(f);
    write_rows(&mut out, run)?;
    out.into_inner().map_err(|e| e.into_error())?.sync_data()
}

fn refuse_directory(path: &Path) -> std::io::Result<()> {
    if path.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::IsADirectory,
            "is a directory",
        ));
    }
    Ok(())
}

/// The run file of run `run_id` in a trace directory: `run-<id>.csv`,
/// the id in decimal, five digits.
pub fn run_file_name(run_id: u16) -> String {
    format!("run-{run_id:05}.csv")
}

/// First line of a run file: its run id, index, row count, and whether
/// the controller's "stopped" ended the run.
fn run_file_header(run: &EmuRun) -> String {
    format!(
        "# pmsm-emu run_id={} index={} rows={} dropped={} ended={}",
        run.run_id,
        run.index,
        run.points.len(),
        run.dropped,
        u8::from(run.ended)
    )
}

/// Last line of a run file, after the CSV part (column header and rows):
/// the run id, the row count and the FNV-1a 64 checksum of that part's
/// bytes.
fn run_file_end(run_id: u16, rows: usize, checksum: u64) -> String {
    format!("{END_PREFIX}run_id={run_id} rows={rows} fnv1a64={checksum:016x}")
}

const END_PREFIX: &str = "# end ";

/// FNV-1a 64 over bytes, continued from `hash` (start: [`FNV_OFFSET`]).
fn fnv1a64(mut hash: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        hash ^= u64::from(b);
        hash = hash.wrapping_mul(0x0000_0100_0000_01B3);
    }
    hash
}

const FNV_OFFSET: u64 = 0xCBF2_9CE4_8422_2325;

/// A writer that checksums what passes through it.
struct Checksummed<W: Write> {
    inner: W,
    hash: u64,
}

impl<W: Write> Write for Checksummed<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hash = fnv1a64(self.hash, &buf[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Writes `run` to `dir/run-<id>.csv` so that it is complete on disk when
/// this returns: a temporary file written and fsync'd, renamed into place,
/// the directory fsync'd (the rename itself durable). A reader never sees
/// half a file. Returns the file's path.
pub fn write_run_file(dir: &Path, run: &EmuRun) -> std::io::Result<PathBuf> {
    let path = dir.join(run_file_name(run.run_id));
    let tmp = dir.join(format!(".{}.tmp", run_file_name(run.run_id)));
    let written = (|| {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        writeln!(f, "{}", run_file_header(run))?;
        let mut csv = Checksummed {
            inner: f,
            hash: FNV_OFFSET,
        };
        writeln!(csv, "{HEADER}")?;
        write_rows(&mut csv, run)?;
        let (mut f, checksum) = (csv.inner, csv.hash);
        writeln!(
            f,
            "{}",
            run_file_end(run.run_id, run.points.len(), checksum)
        )?;
        f.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, &path)?;
        std::fs::File::open(dir)?.sync_all()
    })();
    if written.is_err() {
        // Best effort: the error that matters is the write's.
        let _ = std::fs::remove_file(&tmp);
    }
    written.map(|()| path)
}

/// Checks, before any run, that `dir` is a directory a run file can be
/// created in. Nothing is left behind.
pub fn check_trace_dir(dir: &Path) -> std::io::Result<()> {
    if !dir.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::NotADirectory,
            "is not a directory",
        ));
    }
    let probe = dir.join(format!(".pmsm-emu-probe-{}.tmp", std::process::id()));
    std::fs::File::create(&probe)?;
    std::fs::remove_file(&probe)
}

/// Reads a run file written by [`write_run_file`]: its header's run id
/// and `ended`, and its rows, which must be as many as the header and the
/// end line say, match the end line's checksum, and be all of one run,
/// numbered 0.. in order.
pub fn read_run_file(path: &Path) -> Result<EmuRun, TraceParseError> {
    let text = std::fs::read_to_string(path)?;
    parse_run_file(&text)
}

/// Parses the text of a run file (see [`read_run_file`]).
pub fn parse_run_file(text: &str) -> Result<EmuRun, TraceParseError> {
    let bad = |line, reason| TraceParseError::Format { line, reason };
    let (first, rest) = text.split_once('\n').ok_or(bad(1, "missing run header"))?;
    let fields = first
        .strip_prefix("# pmsm-emu ")
        .ok_or(bad(1, "not a pmsm-emu run file header"))?;
    let mut run_id = None;
    let mut index = None;
    let mut rows = None;
    let mut dropped = None;
    let mut ended = None;
    for field in fields.split(' ') {
        let (key, value) = field
            .split_once('=')
            .ok_or(bad(1, "header field without ="))?;
        let value: u64 = value
            .parse()
            .map_err(|_| bad(1, "header value not a number"))?;
        match key {
            "run_id" => run_id = u16::try_from(value).ok(),
            "index" => index = u32::try_from(value).ok(),
            "rows" => rows = Some(value),
            "dropped" => dropped = Some(value),
            "ended" => ended = (value <= 1).then_some(value == 1),
            _ => return Err(bad(1, "unknown header field")),
        }
    }
    let (Some(run_id), Some(index), Some(rows), Some(dropped), Some(ended)) =
        (run_id, index, rows, dropped, ended)
    else {
        return Err(bad(
            1,
            "header lacks run_id, index, rows, dropped or ended (0 or 1)",
        ));
    };
    // The end line: the last line, written after every row.
    let body = rest
        .strip_suffix('\n')
        .ok_or(bad(1, "no end line: the file is cut short"))?;
    let (csv, end) = match body.rsplit_once('\n') {
        Some((csv, end)) => (&rest[..csv.len() + 1], end),
        None => ("", body),
    };
    let end_line = 1 + csv.lines().count() + 1;
    let end_fields = end
        .strip_prefix(END_PREFIX)
        .ok_or(bad(end_line, "no end line: the file is cut short"))?;
    let mut end_rows = None;
    let mut end_run_id = None;
    let mut checksum = None;
    for field in end_fields.split(' ') {
        match field.split_once('=') {
            Some(("run_id", v)) => end_run_id = v.parse::<u16>().ok(),
            Some(("rows", v)) => end_rows = v.parse::<u64>().ok(),
            Some(("fnv1a64", v)) => checksum = u64::from_str_radix(v, 16).ok(),
            _ => return Err(bad(end_line, "unknown end line field")),
        }
    }
    let (Some(end_run_id), Some(end_rows), Some(checksum)) = (end_run_id, end_rows, checksum)
    else {
        return Err(bad(end_line, "end line lacks run_id, rows or fnv1a64"));
    };
    if end_run_id != run_id || end_rows != rows {
        return Err(bad(
            end_line,
            "end line of another run id or row count than the header's",
        ));
    }
    if fnv1a64(FNV_OFFSET, csv.as_bytes()) != checksum {
        return Err(bad(
            end_line,
            "the rows do not match the end line's checksum",
        ));
    }
    let mut runs = parse_runs_csv(csv).map_err(|e| match e {
        TraceParseError::Format { line, reason } => bad(line + 1, reason),
        other => other,
    })?;
    let mut run = match runs.len() {
        0 => EmuRun {
            index,
            ..EmuRun::default()
        },
        1 => runs.remove(0),
        _ => return Err(bad(1, "rows of more than one run")),
    };
    if run.index != index {
        return Err(bad(1, "rows of another run index than the header's"));
    }
    if run.points.len() as u64 != rows {
        return Err(bad(1, "fewer or more rows than the header says"));
    }
    run.run_id = run_id;
    run.dropped = dropped;
    run.ended = ended;
    Ok(run)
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
    refuse_directory(path)?;
    let tmp = temporary_path(path);
    std::fs::File::create(&tmp)?;
    std::fs::remove_file(&tmp)
}

/// Writes the CSV atomically (temporary file, then rename): a reader never
/// sees half a file. On failure the temporary file is removed.
pub fn write_runs_csv(path: &Path, runs: &[EmuRun]) -> std::io::Result<()> {
    refuse_directory(path)?;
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
                ..EmuRun::default()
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
                ..EmuRun::default()
            },
            EmuRun {
                index: 1,
                points: vec![p(0, -0.0)],
                ..EmuRun::default()
            },
        ];
        let back = parse_runs_csv(&runs_to_csv(&runs)).unwrap();
        assert_eq!(back, runs);
        assert!(parse_runs_csv("nope\n").is_err());
        let bad = format!("{HEADER}\n0,1,1,2,3,4,5\n");
        assert!(parse_runs_csv(&bad).is_err());
        let backwards = format!("{HEADER}\n1,0,1,2,3,4,5\n0,0,1,2,3,4,5\n");
        assert!(parse_runs_csv(&backwards).is_err());

        // Appended run by run, the multi-run file is the same text.
        let dir = std::env::temp_dir().join(format!("pmsm-emu-append-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("all.csv");
        create_runs_csv(&file).unwrap();
        for run in &runs {
            append_run_csv(&file, run).unwrap();
        }
        assert_eq!(std::fs::read_to_string(&file).unwrap(), runs_to_csv(&runs));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_run_file_carries_its_run_id_and_is_checked_against_its_header() {
        let dir = std::env::temp_dir().join(format!("pmsm-emu-runfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        check_trace_dir(&dir).unwrap();
        assert!(check_trace_dir(&dir.join("missing")).is_err());
        let point = TruePoint {
            sequence: 0,
            time_s: 0.0,
            speed_rpm: 1.5,
            torque_em_nm: 0.25,
            load_torque_nm: 0.0,
            flux_wb: 0.1,
        };
        let run = EmuRun {
            index: 3,
            run_id: 4660,
            points: vec![point; 3],
            dropped: 0,
            ended: true,
        };
        let path = write_run_file(&dir, &run).unwrap();
        assert_eq!(path, dir.join("run-04660.csv"));
        let back = read_run_file(&path).unwrap();
        assert_eq!(back.run_id, 4660);
        assert_eq!(back.points.len(), 3);
        assert_eq!(back.index, 3);
        assert!(back.ended);
        // Only the run file is left: no temporary.
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, [std::ffi::OsString::from("run-04660.csv")]);
        // Cut short (before or in the end line, or a row less), a second
        // run, a header or end line that lies, a row altered: refused.
        let text = std::fs::read_to_string(&path).unwrap();
        let reason = |text: &str| match parse_run_file(text) {
            Err(TraceParseError::Format { reason, .. }) => reason,
            other => panic!("expected a format error, got {other:?}"),
        };
        let without_end = text.rsplitn(3, '\n').nth(2).unwrap().to_owned() + "\n";
        assert!(reason(&without_end).contains("cut short"));
        assert!(reason(&text[..text.len() - 5]).contains("cut short"));
        let end_at = text.find(END_PREFIX).unwrap();
        let row_less =
            text[..end_at].rsplitn(3, '\n').nth(2).unwrap().to_owned() + "\n" + &text[end_at..];
        assert!(reason(&row_less).contains("checksum"));
        assert!(reason(&text.replace("rows=3 dropped", "rows=4 dropped")).contains("row count"));
        assert!(reason(&text.replace("0.25", "0.26")).contains("checksum"));
        let extra_row = text[..end_at].to_owned() + "4,0,0.0,1.5,0.25,0.0,0.1\n" + &text[end_at..];
        assert!(parse_run_file(&extra_row).is_err());
        assert!(parse_run_file(&text.replace("# pmsm-emu", "# other")).is_err());
        assert!(reason(&text.replace(" ended=1", "")).contains("ended"));
        assert!(parse_run_file("").is_err());
        // A run the emulator closed itself says so.
        let open = EmuRun {
            ended: false,
            ..run.clone()
        };
        let path = write_run_file(&dir, &open).unwrap();
        assert!(std::fs::read_to_string(&path)
            .unwrap()
            .contains(" ended=0\n"));
        assert!(!read_run_file(&path).unwrap().ended);
        std::fs::remove_dir_all(&dir).unwrap();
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
