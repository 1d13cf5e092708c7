//! Booting the guest: qemu under TCG (KVM hangs on these machines), no disk, no network,
//! ttyS0 the console (shown and logged), ttyS1 a plain file for the guest's files.

use std::ffi::OsString;
use std::fs::File;
use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{Context, Result};

use crate::host;
use crate::settings::Boot;

/// What qemu needs besides the boot settings.
pub struct Machine<'a> {
    pub mem_mib: u32,
    pub kernel: &'a Path,
    pub initrd: &'a Path,
    /// Extra guest kernel parameters (`PMSM_VM_CMDLINE`).
    pub cmdline: &'a str,
    /// Where ttyS1 goes.
    pub serial_file: &'a Path,
}

/// How qemu ended.
pub struct Ended {
    /// Its exit code; 124 or 137 when `timeout` stopped it.
    pub exit_code: i32,
    pub secs: f64,
}

impl Ended {
    pub fn problem(&self, timeout_s: u32) -> Option<String> {
        match self.exit_code {
            0 => None,
            124 | 137 => Some(format!("qemu ran past the {timeout_s}s timeout")),
            code => Some(format!("qemu exited with {code}")),
        }
    }
}

/// The guest kernel's command line. `preempt=full`: the guest kernel (Debian's,
/// PREEMPT_DYNAMIC) boots with voluntary preemption otherwise, and a long
/// non-preemptible kernel path in a process start or exit then holds off the
/// SCHED_FIFO loop and drive for a millisecond or more; a drive controller runs a
/// fully preemptible (or PREEMPT_RT) kernel.
pub fn kernel_cmdline(extra: &str) -> String {
    let base = "console=ttyS0 quiet panic=-1 mitigations=off preempt=full";
    match extra.trim() {
        "" => base.to_string(),
        extra => format!("{base} {extra}"),
    }
}

/// qemu-system-x86_64's arguments.
pub fn arguments(boot: &Boot, machine: &Machine) -> Vec<OsString> {
    let mut args: Vec<OsString> = ["-accel", "tcg", "-cpu", "max", "-m"]
        .map(OsString::from)
        .into();
    args.push(machine.mem_mib.to_string().into());
    args.push("-smp".into());
    args.push(boot.cpus.to_string().into());
    if let Some(icount) = &boot.icount {
        args.push("-icount".into());
        args.push(icount.into());
    }
    for word in [
        "-display",
        "none",
        "-monitor",
        "none",
        "-no-reboot",
        "-nic",
        "none",
        "-kernel",
    ] {
        args.push(word.into());
    }
    args.push(machine.kernel.into());
    args.push("-initrd".into());
    args.push(machine.initrd.into());
    args.push("-append".into());
    args.push(kernel_cmdline(machine.cmdline).into());
    args.push("-serial".into());
    args.push("stdio".into());
    args.push("-serial".into());
    let mut file = OsString::from("file:");
    file.push(machine.serial_file);
    args.push(file);
    args
}

/// Boots the VM under `timeout` and waits for it to power off; its console (and
/// qemu's own messages) is shown on stdout and copied to `console_log`.
pub fn run(boot: &Boot, machine: &Machine, timeout_s: u32, console_log: &Path) -> Result<Ended> {
    let (mut console, console_writer) = std::io::pipe().context("cannot make a pipe")?;
    let mut command = Command::new("timeout");
    command
        .args(["--foreground", "-k", "10"])
        .arg(timeout_s.to_string())
        .arg("qemu-system-x86_64")
        .args(arguments(boot, machine))
        .stdin(Stdio::null())
        .stdout(
            console_writer
                .try_clone()
                .context("cannot share the pipe")?,
        )
        .stderr(console_writer);
    let mut log = File::create(console_log)
        .with_context(|| format!("cannot create {}", console_log.display()))?;
    let start = Instant::now();
    let mut child = command
        .spawn()
        .context("cannot run timeout qemu-system-x86_64")?;
    drop(command); // its copies of the pipe's write end: EOF comes when qemu exits
    let copied = copy_console(&mut console, &mut log);
    if copied.is_err() {
        let _ = child.kill();
    }
    let status = child.wait().context("waiting for qemu");
    copied?;
    Ok(Ended {
        exit_code: host::exit_code(status?),
        secs: start.elapsed().as_secs_f64(),
    })
}

/// Copies the console to the log and to stdout until qemu closes it.
fn copy_console(console: &mut impl Read, log: &mut File) -> Result<()> {
    let mut stdout = std::io::stdout();
    let mut buffer = [0_u8; 8192];
    loop {
        let n = console.read(&mut buffer).context("reading the console")?;
        if n == 0 {
            return Ok(());
        }
        log.write_all(&buffer[..n])
            .context("writing the console log")?;
        // A closed stdout (a pager quit) must not stop the VM run or its report.
        let _ = stdout.write_all(&buffer[..n]).and_then(|()| stdout.flush());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(args: &[OsString]) -> Vec<String> {
        args.iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect()
    }

    #[test]
    fn the_command_line_follows_the_boot_settings() {
        let machine = Machine {
            mem_mib: 512,
            kernel: Path::new("/c/vmlinuz"),
            initrd: Path::new("/t/initramfs.cpio.gz"),
            cmdline: "",
            serial_file: Path::new("/o/ttyS1.bin"),
        };
        let plain = words(&arguments(
            &Boot {
                cpus: 2,
                icount: None,
            },
            &machine,
        ));
        assert_eq!(
            plain.join(" "),
            "-accel tcg -cpu max -m 512 -smp 2 -display none -monitor none -no-reboot -nic none \
             -kernel /c/vmlinuz -initrd /t/initramfs.cpio.gz \
             -append console=ttyS0 quiet panic=-1 mitigations=off preempt=full \
             -serial stdio -serial file:/o/ttyS1.bin"
        );
        let icount = Boot {
            cpus: 1,
            icount: Some("shift=0,sleep=off".into()),
        };
        let counted = words(&arguments(
            &icount,
            &Machine {
                cmdline: "nohz_full=1 ",
                ..machine
            },
        ));
        let at = counted
            .iter()
            .position(|w| w == "-icount")
            .expect("-icount");
        assert_eq!(counted[at + 1], "shift=0,sleep=off");
        assert_eq!(counted[at - 1], "1", "-smp 1 before it");
        let append = counted
            .iter()
            .position(|w| w == "-append")
            .expect("-append");
        assert_eq!(
            counted[append + 1],
            "console=ttyS0 quiet panic=-1 mitigations=off preempt=full nohz_full=1"
        );
    }

    #[test]
    fn timeouts_and_failures_are_problems() {
        let ended = |exit_code| Ended {
            exit_code,
            secs: 1.0,
        };
        assert_eq!(ended(0).problem(900), None);
        assert_eq!(
            ended(124).problem(900).as_deref(),
            Some("qemu ran past the 900s timeout")
        );
        assert_eq!(
            ended(137).problem(60).as_deref(),
            Some("qemu ran past the 60s timeout")
        );
        assert_eq!(ended(1).problem(900).as_deref(), Some("qemu exited with 1"));
    }
}
