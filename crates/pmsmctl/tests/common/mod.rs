//! What the end-to-end tests of the binary share: running it, a scratch
//! directory, its output as text.
#![allow(dead_code)] // each test file uses its own part

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs the built `pmsmctl` with `args` to its end.
pub fn pmsmctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pmsmctl"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// A fresh scratch directory per test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pmsmctl-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The run's stderr, as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The run's stdout, as text.
pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}
