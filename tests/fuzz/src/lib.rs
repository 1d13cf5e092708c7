//! The checks behind the fuzz targets in `fuzz_targets/`: each target is a
//! one-line `fuzz_target!` around one function here, so a crash input can
//! also be replayed from a unit test or a debugger without libFuzzer.
//!
//! Every check panics (that is how libFuzzer sees a failure) only when the
//! code under test broke a property: it panicked itself, or it accepted an
//! input and then did not round-trip it.

pub mod emu;
pub mod frames;
pub mod json;
