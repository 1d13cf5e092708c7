//! Where a finished run's trace goes before the drive acknowledges the
//! run's end: a [`TraceSink`]. The files of `--trace-dir` and `--trace`
//! are [`FileTraceSink`]; tests put a sink of their own in its place (a
//! slow disk, a failing one) with [`crate::Emulator::set_trace_sink`].

use crate::error::EmuError;
use crate::trace::{append_run_csv, check_trace_dir, create_runs_csv, write_run_file, EmuRun};
use std::path::PathBuf;

/// Takes each finished run, once, in order.
pub trait TraceSink: Send {
    /// Puts `run` where it belongs and returns once it is there to stay
    /// (a file: written and fsync'd). The drive acknowledges the run's
    /// end only after this returned `Ok`; an error ends the emulator.
    fn write_run(&mut self, run: &EmuRun) -> Result<(), EmuError>;
}

/// The run file of each run in a directory (`run-<id>.csv`, see
/// [`crate::trace::write_run_file`]) and/or every run appended to one
/// multi-run CSV.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileTraceSink {
    dir: Option<PathBuf>,
    file: Option<PathBuf>,
}

impl FileTraceSink {
    /// A sink for `dir` (checked: a directory a file can be created in)
    /// and `file` (started here: its header alone, replacing what was
    /// there). Errors name the path.
    pub fn new(dir: Option<PathBuf>, file: Option<PathBuf>) -> Result<FileTraceSink, EmuError> {
        if let Some(d) = &dir {
            check_trace_dir(d).map_err(|source| EmuError::Trace {
                path: d.clone(),
                source,
            })?;
        }
        if let Some(f) = &file {
            create_runs_csv(f).map_err(|source| EmuError::Trace {
                path: f.clone(),
                source,
            })?;
        }
        Ok(FileTraceSink { dir, file })
    }
}

impl TraceSink for FileTraceSink {
    fn write_run(&mut self, run: &EmuRun) -> Result<(), EmuError> {
        if let Some(f) = &self.file {
            append_run_csv(f, run).map_err(|source| EmuError::Trace {
                path: f.clone(),
                source,
            })?;
        }
        if let Some(d) = &self.dir {
            write_run_file(d, run).map_err(|source| EmuError::Trace {
                path: d.join(crate::trace::run_file_name(run.run_id)),
                source,
            })?;
        }
        Ok(())
    }
}
