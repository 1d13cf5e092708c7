//! Small helpers for files and external commands on the host.

use std::fs;
use std::io::Write;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};

use anyhow::{bail, Context, Result};

/// `program`'s path on PATH, as `command -v` finds it.
pub fn find_on_path(program: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join(program))
        .find(|candidate| {
            fs::metadata(candidate)
                .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        })
}

/// Fails unless every program is on PATH, naming the package that has it.
pub fn require_programs(programs: &[(&str, &str)]) -> Result<()> {
    for (program, package) in programs {
        if find_on_path(program).is_none() {
            bail!("{program} not found (Debian package {package}; scripts/vcan-vm.sh installs it)");
        }
    }
    Ok(())
}

/// An exit status as a shell reports it (128 + the signal for a killed process).
pub fn exit_code(status: ExitStatus) -> i32 {
    status
        .code()
        .or_else(|| status.signal().map(|signal| 128 + signal))
        .unwrap_or(-1)
}

/// Runs a command to completion; a failure names the command.
pub fn run(command: &mut Command) -> Result<()> {
    let status = command
        .status()
        .with_context(|| format!("cannot run {}", describe(command)))?;
    if !status.success() {
        bail!("{} failed (exit {})", describe(command), exit_code(status));
    }
    Ok(())
}

/// Runs a command and returns its standard output (its errors go to ours).
pub fn output(command: &mut Command) -> Result<Vec<u8>> {
    let result = command
        .stderr(Stdio::inherit())
        .output()
        .with_context(|| format!("cannot run {}", describe(command)))?;
    if !result.status.success() {
        bail!(
            "{} failed (exit {})",
            describe(command),
            exit_code(result.status)
        );
    }
    Ok(result.stdout)
}

/// Runs a command with `input` on its standard input and returns its standard output.
pub fn pipe_through(command: &mut Command, input: &[u8]) -> Result<Vec<u8>> {
    let mut child = command
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("cannot run {}", describe(command)))?;
    let mut stdin = child.stdin.take().context("no stdin pipe")?;
    let written = std::thread::scope(|scope| {
        let writer = scope.spawn(move || stdin.write_all(input));
        let result = child.wait_with_output();
        (writer.join(), result)
    });
    let (write_result, result) = written;
    let result = result.with_context(|| format!("{} did not finish", describe(command)))?;
    if !result.status.success() {
        bail!(
            "{} failed (exit {})",
            describe(command),
            exit_code(result.status)
        );
    }
    match write_result {
        Ok(Ok(())) => Ok(result.stdout),
        Ok(Err(error)) => Err(error).with_context(|| format!("writing to {}", describe(command))),
        Err(_) => bail!("the writer to {} panicked", describe(command)),
    }
}

fn describe(command: &Command) -> String {
    let mut words = vec![command.get_program().to_string_lossy().into_owned()];
    words.extend(command.get_args().map(|a| a.to_string_lossy().into_owned()));
    words.join(" ")
}

/// Copies `src` to `dest` with `mode`, creating `dest`'s directory, like `install -m`.
pub fn install(src: &Path, dest: &Path, mode: u32) -> Result<()> {
    if let Some(dir) = dest.parent() {
        create_dir(dir)?;
    }
    // Replace rather than write through: dest may be a symlink or a running binary.
    let _ = fs::remove_file(dest);
    fs::copy(src, dest)
        .with_context(|| format!("cannot copy {} to {}", src.display(), dest.display()))?;
    fs::set_permissions(dest, fs::Permissions::from_mode(mode))
        .with_context(|| format!("cannot chmod {}", dest.display()))
}

pub fn create_dir(dir: &Path) -> Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))
}

pub fn write(path: &Path, contents: impl AsRef<[u8]>) -> Result<()> {
    fs::write(path, contents).with_context(|| format!("cannot write {}", path.display()))
}

pub fn read_to_string(path: &Path) -> Result<String> {
    fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Removes a directory tree if it exists.
pub fn remove_dir(dir: &Path) -> Result<()> {
    match fs::remove_dir_all(dir) {
        Err(error) if error.kind() != std::io::ErrorKind::NotFound => {
            Err(error).with_context(|| format!("cannot remove {}", dir.display()))
        }
        _ => Ok(()),
    }
}

/// Every path under `dir` (not following symlinks), each directory before what it
/// holds, in name order: `dir` itself first.
pub fn walk(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut paths = vec![dir.to_path_buf()];
    let mut index = 0;
    while index < paths.len() {
        let path = paths[index].clone();
        index += 1;
        let is_dir = fs::symlink_metadata(&path)
            .with_context(|| format!("cannot stat {}", path.display()))?
            .is_dir();
        if !is_dir {
            continue;
        }
        let mut children = fs::read_dir(&path)
            .with_context(|| format!("cannot list {}", path.display()))?
            .map(|entry| entry.map(|e| e.path()))
            .collect::<std::io::Result<Vec<_>>>()
            .with_context(|| format!("cannot list {}", path.display()))?;
        children.sort();
        // Depth first keeps each directory's contents right after it.
        let tail = paths.split_off(index);
        paths.extend(children);
        paths.extend(tail);
    }
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("xtask-host-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).expect("scratch dir");
        dir
    }

    #[test]
    fn walk_lists_directories_before_their_contents() {
        let dir = scratch("walk");
        for path in ["b/z", "a/y/x", "c"] {
            let path = dir.join(path);
            fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
            fs::write(&path, "x").expect("write");
        }
        std::os::unix::fs::symlink("/nonexistent", dir.join("a/link")).expect("symlink");
        let relative: Vec<String> = walk(&dir)
            .expect("walk")
            .iter()
            .map(|p| p.strip_prefix(&dir).expect("inside").display().to_string())
            .collect();
        assert_eq!(
            relative,
            ["", "a", "a/link", "a/y", "a/y/x", "b", "b/z", "c"]
        );
        fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn install_sets_the_mode_and_replaces_a_symlink() {
        let dir = scratch("install");
        fs::write(dir.join("src"), "payload").expect("write");
        fs::create_dir_all(dir.join("sub")).expect("mkdir");
        std::os::unix::fs::symlink("/nonexistent", dir.join("sub/dest")).expect("symlink");
        install(&dir.join("src"), &dir.join("sub/dest"), 0o755).expect("install");
        let meta = fs::symlink_metadata(dir.join("sub/dest")).expect("stat");
        assert!(meta.is_file());
        assert_eq!(meta.permissions().mode() & 0o777, 0o755);
        fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn commands_report_their_failures() {
        assert_eq!(
            pipe_through(&mut Command::new("cat"), b"abc").expect("cat"),
            b"abc"
        );
        let error = run(Command::new("false").arg("x")).expect_err("false fails");
        assert_eq!(error.to_string(), "false x failed (exit 1)");
        let error = output(&mut Command::new("/nonexistent/tool")).expect_err("no such tool");
        assert!(
            error
                .to_string()
                .starts_with("cannot run /nonexistent/tool"),
            "{error}"
        );
    }
}
