//! Errors of the emulator. A message says what failed; the cause, where
//! there is one, is its `source` (printed after it by `{:#}` chains), not
//! repeated in the message.

use pmsm_bus::BusError;
use pmsm_plant::PlantError;
use std::collections::TryReserveError;
use std::path::PathBuf;

/// Why an emulator could not be built, or stopped.
#[derive(Debug, thiserror::Error)]
pub enum EmuError {
    /// A configuration value out of range; nothing was started.
    #[error("invalid emulator configuration: {0}")]
    Config(&'static str),
    /// The plant configuration is unusable.
    #[error("invalid plant configuration: {0}")]
    Plant(PlantError),
    /// The trace buffer of `rows` rows could not be reserved.
    #[error("cannot reserve a trace of {rows} rows")]
    TraceMemory {
        /// Rows asked for.
        rows: usize,
        /// The allocator's refusal.
        #[source]
        source: TryReserveError,
    },
    /// The plant refused to advance (its clock at its end, or a step out of
    /// range): the model cannot follow the Commands any more.
    #[error("the plant stopped advancing at t = {time_s} s")]
    PlantAdvance {
        /// Plant time it stopped at, s.
        time_s: f64,
        /// The plant's refusal.
        #[source]
        source: PlantError,
    },
    /// The bus failed.
    #[error("bus error")]
    Bus(#[from] BusError),
    /// The trace file cannot be written.
    #[error("cannot write the trace file {}", path.display())]
    Trace {
        /// The file.
        path: PathBuf,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// The emulator thread could not be started.
    #[error("cannot spawn the emulator thread")]
    Spawn(#[source] std::io::Error),
    /// The emulator thread panicked (a bug).
    #[error("the emulator thread panicked")]
    Panicked,
}
