//! The guest's payload: what each suite line builds or copies into the initramfs tree,
//! and the list of entries the guest runs (`/payload/suite.run`).
//!
//! Rust code is built static (`-C target-feature=+crt-static`, a static-pie glibc
//! binary) for `x86_64-unknown-linux-gnu` (so build scripts and proc-macros stay
//! normal host builds), release, without debug info, into its own target directory.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{bail, Context, Result};

use crate::cargo_json::{self, ArtifactKind};
use crate::host;
use crate::suite::{Entry, EntryKind, Suite};

const TRIPLE: &str = "x86_64-unknown-linux-gnu";

/// Where the payload is assembled and how it is built.
pub struct Builder<'a> {
    pub repo: &'a Path,
    /// The initramfs tree (its `/`).
    pub root: &'a Path,
    /// cargo's target directory for the static builds.
    pub target_dir: &'a Path,
}

/// What the guest runs: one line of `/payload/suite.run` each.
#[derive(Debug, PartialEq, Eq)]
pub struct GuestEntry {
    pub kind: GuestKind,
    pub name: String,
    /// The path in the guest.
    pub path: String,
    pub args: Vec<String>,
}

#[derive(Debug, PartialEq, Eq, Clone, Copy)]
pub enum GuestKind {
    Rust,
    Script,
}

impl GuestEntry {
    /// `<kind> <name> <path> [args...]`, as `init.sh` reads it.
    pub fn run_line(&self) -> String {
        let kind = match self.kind {
            GuestKind::Rust => "rust",
            GuestKind::Script => "script",
        };
        let mut words = vec![kind, &self.name, &self.path];
        words.extend(self.args.iter().map(String::as_str));
        words.join(" ")
    }
}

/// A host check (`host <path> [args]`), run after the VM.
#[derive(Debug, PartialEq, Eq)]
pub struct HostCheck {
    /// `host:<basename without .sh>`.
    pub name: String,
    pub path: String,
    pub args: Vec<String>,
}

/// The payload of one suite.
#[derive(Debug, Default)]
pub struct Payload {
    pub entries: Vec<GuestEntry>,
    pub host_checks: Vec<HostCheck>,
}

impl Payload {
    fn add(&mut self, line: usize, entry: GuestEntry) -> Result<()> {
        if self.entries.iter().any(|e| e.name == entry.name) {
            bail!("line {line}: two suite entries are named {}", entry.name);
        }
        self.entries.push(entry);
        Ok(())
    }

    /// `/payload/suite.run`.
    pub fn run_file(&self) -> String {
        self.entries.iter().map(|e| e.run_line() + "\n").collect()
    }
}

/// `name` without a trailing `.sh`, as `basename <path> .sh` gives it.
pub fn script_name(path: &str) -> &str {
    let base = path.rsplit('/').next().unwrap_or(path);
    match base.strip_suffix(".sh") {
        Some(stem) if !stem.is_empty() => stem,
        _ => base,
    }
}

fn base_name(path: &str) -> &str {
    path.rsplit('/').next().unwrap_or(path)
}

/// The absolute paths among `ldd` output: the libraries an executable loads (none for
/// a static-pie binary, for which ldd prints "statically linked").
pub fn ldd_paths(ldd_output: &str) -> Vec<PathBuf> {
    ldd_output
        .split_whitespace()
        .filter_map(|word| word.find('/').map(|at| PathBuf::from(&word[at..])))
        .collect()
}

impl Builder<'_> {
    /// Builds and copies what the suite's lines name into the tree (which must hold
    /// the initramfs skeleton) and writes `/payload/suite.run`.
    pub fn build(&self, suite: &Suite) -> Result<Payload> {
        let mut payload = Payload::default();
        for entry in &suite.entries {
            self.build_entry(entry, &mut payload)?;
        }
        host::write(&self.root.join("payload/suite.run"), payload.run_file())?;
        Ok(payload)
    }

    fn build_entry(&self, entry: &Entry, payload: &mut Payload) -> Result<()> {
        let line = entry.line;
        match &entry.kind {
            EntryKind::Test {
                package,
                features,
                args,
            } => {
                let features = features.join(",");
                println!(
                    "vcan-vm: building tests of {package} (features {features}) for the guest"
                );
                let messages = self
                    .static_cargo(&["test", "--no-run", "-p", package, "--features", &features])
                    .with_context(|| format!("building the tests of {package} failed"))?;
                let mut found = 0;
                for artifact in cargo_json::executables(&messages)? {
                    match artifact.kind {
                        ArtifactKind::Bin => self.install_bin(&artifact.executable)?,
                        ArtifactKind::TestFile => {
                            let source = host::read_to_string(&artifact.src_path)?;
                            if !cargo_json::is_gated(&source, &features_of(&features)) {
                                continue;
                            }
                            let name = format!("{package}.{}", artifact.target);
                            let guest_path = format!("/payload/tests/{name}");
                            host::install(&artifact.executable, &self.in_root(&guest_path), 0o755)?;
                            self.copy_libs(&artifact.executable)?;
                            let entry = GuestEntry {
                                kind: GuestKind::Rust,
                                name,
                                path: guest_path,
                                args: args.clone(),
                            };
                            payload.add(line, entry)?;
                            found += 1;
                        }
                    }
                }
                if found == 0 {
                    bail!("line {line}: {package} has no test file gated by #![cfg(feature = \"...\")] for {features}");
                }
            }
            EntryKind::Bin { package, features } => {
                println!("vcan-vm: building binaries of {package} for the guest");
                let mut args = vec!["build", "--bins", "-p", package];
                let features = features.join(",");
                if !features.is_empty() {
                    args.extend(["--features", &features]);
                }
                let messages = self
                    .static_cargo(&args)
                    .with_context(|| format!("building the binaries of {package} failed"))?;
                let bins: Vec<_> = cargo_json::executables(&messages)?
                    .into_iter()
                    .filter(|a| a.kind == ArtifactKind::Bin)
                    .collect();
                if bins.is_empty() {
                    bail!("line {line}: {package} has no binaries");
                }
                for bin in bins {
                    self.install_bin(&bin.executable)?;
                }
            }
            EntryKind::Script { path, args } => {
                let guest_path = format!("/payload/scripts/{}", base_name(path));
                host::install(&self.repo.join(path), &self.in_root(&guest_path), 0o755)?;
                let entry = GuestEntry {
                    kind: GuestKind::Script,
                    name: script_name(path).to_string(),
                    path: guest_path,
                    args: args.clone(),
                };
                payload.add(line, entry)?;
            }
            EntryKind::File { path } => {
                let guest_path = format!("/payload/share/{}", base_name(path));
                host::install(&self.repo.join(path), &self.in_root(&guest_path), 0o644)?;
            }
            EntryKind::Host { path, args } => payload.host_checks.push(HostCheck {
                name: format!("host:{}", script_name(path)),
                path: path.clone(),
                args: args.clone(),
            }),
        }
        Ok(())
    }

    /// Runs cargo for the guest; returns its JSON messages (diagnostics go to stderr,
    /// rendered).
    fn static_cargo(&self, args: &[&str]) -> Result<String> {
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let mut command = Command::new(cargo);
        command
            .args(args)
            .args([
                "--release",
                "--target",
                TRIPLE,
                "--message-format=json-render-diagnostics",
            ])
            .current_dir(self.repo)
            .env("CARGO_TARGET_DIR", self.target_dir)
            .env("RUSTFLAGS", "-C target-feature=+crt-static")
            // It would win over RUSTFLAGS.
            .env_remove("CARGO_ENCODED_RUSTFLAGS")
            .stdin(Stdio::null());
        if std::env::var_os("CARGO_PROFILE_RELEASE_DEBUG").is_none() {
            command.env("CARGO_PROFILE_RELEASE_DEBUG", "0");
        }
        let stdout = host::output(&mut command)?;
        String::from_utf8(stdout).context("cargo's messages are not UTF-8")
    }

    /// A binary on the guest's PATH, and at its host path too: `CARGO_BIN_EXE_<name>`
    /// in the test binaries points there.
    fn install_bin(&self, exe: &Path) -> Result<()> {
        let name = exe
            .file_name()
            .with_context(|| format!("no file name in {}", exe.display()))?
            .to_string_lossy();
        let guest_path = format!("/payload/bin/{name}");
        host::install(exe, &self.in_root(&guest_path), 0o755)?;
        self.copy_libs(exe)?;
        let link = self.in_root(&exe.to_string_lossy());
        if let Some(dir) = link.parent() {
            host::create_dir(dir)?;
        }
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&guest_path, &link)
            .with_context(|| format!("cannot link {} to {guest_path}", link.display()))
    }

    /// Copies the shared libraries an executable loads into the tree (none for the
    /// static Rust builds; the can-utils tools need theirs).
    pub fn copy_libs(&self, exe: &Path) -> Result<()> {
        // ldd fails for a static binary ("not a dynamic executable"): nothing to copy.
        let ldd = Command::new("ldd").arg(exe).stderr(Stdio::null()).output();
        let Ok(ldd) = ldd else {
            bail!("cannot run ldd (package libc-bin)");
        };
        let mut seen = BTreeSet::new();
        for lib in ldd_paths(&String::from_utf8_lossy(&ldd.stdout)) {
            let dest = self.in_root(&lib.to_string_lossy());
            if seen.insert(lib.clone()) && !dest.exists() {
                host::install(&lib, &dest, 0o755)?;
            }
        }
        Ok(())
    }

    /// A guest path inside the tree.
    pub fn in_root(&self, guest_path: &str) -> PathBuf {
        self.root.join(guest_path.trim_start_matches('/'))
    }
}

fn features_of(csv: &str) -> Vec<String> {
    csv.split(',').map(str::to_string).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_lines_as_the_guest_reads_them() {
        let mut payload = Payload::default();
        payload
            .add(
                3,
                GuestEntry {
                    kind: GuestKind::Script,
                    name: "vcan-selftest".into(),
                    path: "/payload/scripts/vcan-selftest.sh".into(),
                    args: vec![],
                },
            )
            .expect("first");
        payload
            .add(
                5,
                GuestEntry {
                    kind: GuestKind::Rust,
                    name: "pmsm-rt.vcan_loop".into(),
                    path: "/payload/tests/pmsm-rt.vcan_loop".into(),
                    args: vec!["--nocapture".into(), "--test-threads=1".into()],
                },
            )
            .expect("second");
        assert_eq!(
            payload.run_file(),
            "script vcan-selftest /payload/scripts/vcan-selftest.sh\n\
             rust pmsm-rt.vcan_loop /payload/tests/pmsm-rt.vcan_loop --nocapture --test-threads=1\n"
        );
        let twice = GuestEntry {
            kind: GuestKind::Script,
            name: "vcan-selftest".into(),
            path: "/payload/scripts/vcan-selftest.sh".into(),
            args: vec![],
        };
        let error = payload.add(9, twice).expect_err("duplicate name");
        assert_eq!(
            error.to_string(),
            "line 9: two suite entries are named vcan-selftest"
        );
    }

    #[test]
    fn script_names() {
        assert_eq!(script_name("hil/vm/hil-vcan.sh"), "hil-vcan");
        assert_eq!(script_name("hil/vm/run"), "run");
        assert_eq!(script_name("a.sh.sh"), "a.sh");
        assert_eq!(script_name(".sh"), ".sh");
    }

    #[test]
    fn libraries_from_ldd() {
        let dynamic = "\tlinux-vdso.so.1 (0x00007ffd0b3f2000)\n\
             \tlibc.so.6 => /lib/x86_64-linux-gnu/libc.so.6 (0x00007f3c1a000000)\n\
             \t/lib64/ld-linux-x86-64.so.2 (0x00007f3c1a2f0000)\n";
        assert_eq!(
            ldd_paths(dynamic),
            [
                PathBuf::from("/lib/x86_64-linux-gnu/libc.so.6"),
                PathBuf::from("/lib64/ld-linux-x86-64.so.2")
            ]
        );
        assert!(ldd_paths("\tstatically linked\n").is_empty());
        assert!(ldd_paths("").is_empty());
    }

    #[test]
    fn guest_paths_land_in_the_tree() {
        let builder = Builder {
            repo: Path::new("/r"),
            root: Path::new("/t/root"),
            target_dir: Path::new("/t"),
        };
        assert_eq!(
            builder.in_root("/payload/bin/x"),
            Path::new("/t/root/payload/bin/x")
        );
        assert_eq!(
            builder.in_root("/r/target/vm/release/pmsm-emu"),
            Path::new("/t/root/r/target/vm/release/pmsm-emu")
        );
    }
}
