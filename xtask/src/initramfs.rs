//! The guest's initramfs: busybox, `/init`, the CAN modules, can-utils, the payload and
//! its environment, packed as a gzip'd newc cpio archive.

use std::fs::{self, File};
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use anyhow::{bail, Context, Result};

use crate::host;
use crate::kernel::Kernel;
use crate::payload::Builder;
use crate::suite::GuestVar;

/// The guest's busybox: a static build (Debian package busybox-static).
pub const BUSYBOX: &str = "/bin/busybox";

/// can-utils in the guest, for the shell scenarios.
pub const CAN_TOOLS: [&str; 4] = ["candump", "cansend", "canplayer", "cangen"];

/// Host variables `PMSM_GUEST_<NAME>=value` become `<NAME>=value` in the guest.
const GUEST_PREFIX: &str = "PMSM_GUEST_";

/// Empties the tree and makes the directories everything else goes into.
pub fn skeleton(root: &Path) -> Result<()> {
    host::remove_dir(root)?;
    let dirs = [
        "bin",
        "sbin",
        "usr/bin",
        "usr/sbin",
        "lib/modules",
        "etc",
        "proc",
        "sys",
        "dev",
        "tmp",
        "root",
        "out",
        "payload/bin",
        "payload/tests",
        "payload/scripts",
        "payload/share",
    ];
    for dir in dirs {
        host::create_dir(&root.join(dir))?;
    }
    Ok(())
}

/// Fails unless `/bin/busybox` is static: the guest has no libraries for it.
pub fn check_busybox() -> Result<()> {
    if !Path::new(BUSYBOX).is_file() {
        bail!(
            "{BUSYBOX} not found (Debian package busybox-static; scripts/vcan-vm.sh installs it)"
        );
    }
    let ldd = Command::new("ldd")
        .arg(BUSYBOX)
        .stderr(Stdio::null())
        .output();
    if ldd.is_ok_and(|out| String::from_utf8_lossy(&out.stdout).contains("=>")) {
        bail!("{BUSYBOX} is dynamically linked; the guest needs busybox-static");
    }
    Ok(())
}

/// Puts everything but the payload into the tree: busybox and its applets, `/init`,
/// the modules in load order, can-utils, `/etc`, and `/payload/env`.
pub fn fill(builder: &Builder, kernel: &Kernel, env_file: &str) -> Result<()> {
    let root = builder.root;
    host::install(Path::new(BUSYBOX), &root.join("bin/busybox"), 0o755)?;
    let applets = host::output(Command::new(BUSYBOX).arg("--list"))?;
    for applet in String::from_utf8_lossy(&applets).split_whitespace() {
        let link = root.join("bin").join(applet);
        if fs::symlink_metadata(&link).is_err() {
            std::os::unix::fs::symlink("busybox", &link)
                .with_context(|| format!("cannot link {}", link.display()))?;
        }
    }
    host::install(
        &builder.repo.join("hil/vm/init.sh"),
        &root.join("init"),
        0o755,
    )?;

    let modules = kernel.modules()?;
    for (name, file) in &modules {
        host::install(file, &root.join(format!("lib/modules/{name}.ko")), 0o644)?;
    }
    let order: String = modules
        .iter()
        .map(|(name, _)| format!("{name}\n"))
        .collect();
    host::write(&root.join("payload/modules.order"), order)?;

    for tool in CAN_TOOLS {
        let Some(path) = host::find_on_path(tool) else {
            bail!("{tool} not found (Debian package can-utils)");
        };
        host::install(&path, &root.join("usr/bin").join(tool), 0o755)?;
        builder.copy_libs(&path)?;
    }

    host::write(&root.join("etc/passwd"), "root:x:0:0:root:/root:/bin/sh\n")?;
    host::write(&root.join("etc/group"), "root:x:0:\n")?;
    host::write(
        &root.join("etc/hosts"),
        "127.0.0.1 localhost\n::1 localhost\n",
    )?;
    host::write(&root.join("payload/env"), env_file)
}

/// `/payload/env`, sourced by `/init`: the per-entry timeout, then the suite's `env`
/// lines, then the host's `PMSM_GUEST_*` variables (so that those override the suite).
pub fn env_file(
    test_timeout_s: u32,
    suite_env: &[GuestVar],
    host_vars: &[(String, String)],
) -> Result<String> {
    let mut text = format!("PMSM_VM_TEST_TIMEOUT={test_timeout_s}\n");
    for var in suite_env {
        text += &format!("export {}={}\n", var.name, shell_quote(&var.value));
    }
    for (name, value) in host_vars {
        let Some(guest_name) = name.strip_prefix(GUEST_PREFIX) else {
            continue;
        };
        let mut chars = guest_name.chars();
        let valid = chars
            .next()
            .is_some_and(|c| c.is_ascii_uppercase() || c == '_')
            && chars.all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_');
        if !valid {
            bail!("{name}: '{guest_name}' is not a guest variable name ([A-Z_][A-Z0-9_]*)");
        }
        text += &format!("export {guest_name}={}\n", shell_quote(value));
    }
    Ok(text)
}

/// A word for sh: single-quoted, a `'` inside written as `'\''`.
fn shell_quote(value: &str) -> String {
    format!("'{}'", value.replace('\'', r"'\''"))
}

/// Packs the tree into `dest` (`busybox cpio -o -H newc | gzip -1`); returns the sizes
/// of the archive and of the files packed, in bytes.
pub fn pack(root: &Path, dest: &Path) -> Result<(u64, u64)> {
    let mut list = String::new();
    let mut unpacked_bytes = 0;
    for path in host::walk(root)? {
        let relative = path.strip_prefix(root).context("walk left the tree")?;
        if relative.as_os_str().is_empty() {
            list += ".\n";
            continue;
        }
        list += &format!("./{}\n", relative.display());
        let meta = fs::symlink_metadata(&path)
            .with_context(|| format!("cannot stat {}", path.display()))?;
        if meta.is_file() {
            unpacked_bytes += meta.len();
        }
    }
    let archive =
        File::create(dest).with_context(|| format!("cannot create {}", dest.display()))?;
    let mut cpio = Command::new(BUSYBOX)
        .args(["cpio", "-o", "-H", "newc"])
        .current_dir(root)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null()) // its "<n> blocks"
        .spawn()
        .context("cannot run busybox cpio")?;
    let archive_stream = cpio.stdout.take().context("no pipe from cpio")?;
    let mut gzip = Command::new("gzip")
        .arg("-1")
        .stdin(archive_stream)
        .stdout(archive)
        .spawn()
        .context("cannot run gzip")?;
    let mut names = cpio.stdin.take().context("no pipe to cpio")?;
    let written = names.write_all(list.as_bytes());
    drop(names);
    let cpio_status = cpio.wait().context("cpio did not finish")?;
    let gzip_status = gzip.wait().context("gzip did not finish")?;
    written.context("writing the file list to cpio")?;
    for (tool, status) in [("busybox cpio", cpio_status), ("gzip", gzip_status)] {
        if !status.success() {
            bail!("{tool} failed (exit {})", host::exit_code(status));
        }
    }
    let packed_bytes = fs::metadata(dest)
        .with_context(|| format!("cannot stat {}", dest.display()))?
        .len();
    Ok((packed_bytes, unpacked_bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_env_file_quotes_and_orders() {
        let suite = [GuestVar {
            name: "PMSM_REQUIRE_CONTROL".into(),
            value: "1".into(),
        }];
        let host = [
            ("PATH".to_string(), "/usr/bin".to_string()),
            ("PMSM_GUEST_RUN_SECS".to_string(), "4".to_string()),
            ("PMSM_GUEST_NOTE".to_string(), "it's two words".to_string()),
        ];
        assert_eq!(
            env_file(600, &suite, &host).expect("valid"),
            "PMSM_VM_TEST_TIMEOUT=600\n\
             export PMSM_REQUIRE_CONTROL='1'\n\
             export RUN_SECS='4'\n\
             export NOTE='it'\\''s two words'\n"
        );
    }

    #[test]
    fn a_guest_variable_must_be_a_shell_name() {
        for bad in ["PMSM_GUEST_", "PMSM_GUEST_1X", "PMSM_GUEST_lower"] {
            let host = [(bad.to_string(), "v".to_string())];
            let error = env_file(1, &[], &host).expect_err("rejected");
            assert!(error.to_string().starts_with(bad), "{error}");
        }
    }
}
