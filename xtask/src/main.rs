//! Developer tasks of pmsm-hil, run as `cargo xtask <task>` (the alias is in
//! `.cargo/config.toml`).
//!
//! - `vm`: the vcan test suites in qemu VMs (`hil/vm/README.md`); `scripts/vcan-vm.sh`
//!   installs the host tools and runs this.

mod cargo_json;
mod host;
mod initramfs;
mod kernel;
mod kmod;
mod payload;
mod qemu;
mod report;
mod settings;
mod suite;
mod vm;

use std::path::Path;
use std::process::ExitCode;

const USAGE: &str = "usage: cargo xtask vm    (the vcan VM suites; settings: PMSM_VM_* variables, see hil/vm/README.md)";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let words: Vec<&str> = args.iter().map(String::as_str).collect();
    match words.as_slice() {
        ["vm"] => vm::main(repo_root()),
        ["help" | "-h" | "--help"] | [] => {
            println!("{USAGE}");
            ExitCode::SUCCESS
        }
        _ => {
            eprintln!("xtask: unknown arguments: {}\n{USAGE}", args.join(" "));
            ExitCode::from(2)
        }
    }
}

/// The workspace root: this crate's parent directory.
fn repo_root() -> &'static Path {
    let manifest_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest_dir.parent().unwrap_or(manifest_dir)
}
