//! `cargo xtask vm`: every suite, or the one `PMSM_VM_SUITE` names, each in its own VM.
//!
//! One suite: parse it, fetch the kernel (cached), build the payload, pack the
//! initramfs, boot, then judge what the console and ttyS1 brought back and run the host
//! checks. Every run ends with the line `vm: N passed, M failed` and exits non-zero
//! unless M is 0.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use anyhow::{Context, Result};

use crate::host;
use crate::initramfs;
use crate::kernel;
use crate::payload::{Builder, HostCheck, Payload};
use crate::qemu::{self, Machine};
use crate::report::{self, Markers, Summary, Totals};
use crate::settings::Settings;
use crate::suite::Suite;

/// Every suite, in the order they run without `PMSM_VM_SUITE`.
const ALL_SUITES: [&str; 2] = ["hil/vm/suite.txt", "hil/vm/suite-icount.txt"];

pub fn main(repo: &Path) -> ExitCode {
    let home = std::env::var_os("HOME")
        .map(PathBuf::from)
        .unwrap_or_default();
    let settings = Settings::from_vars(repo, &home, |name| {
        std::env::var_os(name).map(|value| value.to_string_lossy().into_owned())
    })
    .and_then(Settings::absolute);
    let settings = match settings {
        Ok(settings) => settings,
        Err(error) => return failed_run(&error),
    };
    let failed = match &settings.suite {
        Some(suite) => run_reported(repo, &settings, suite).1,
        None => {
            let mut totals = Totals::default();
            for suite in ALL_SUITES {
                let suite = repo.join(suite);
                let name = suite_name(&suite);
                println!("vcan-vm: === suite {name}");
                let (passed, failed) = run_reported(repo, &settings, &suite);
                totals.add(&name, passed, failed);
            }
            println!("{}", totals.render());
            totals.failed()
        }
    };
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// A run that could not start counts as one failure.
fn failed_run(error: &anyhow::Error) -> ExitCode {
    eprintln!("vcan-vm: error: {error:#}");
    println!("{}", report::count_line(0, 1));
    ExitCode::FAILURE
}

/// Runs one suite and prints its summary; returns (passed, failed).
fn run_reported(repo: &Path, settings: &Settings, suite: &Path) -> (u32, u32) {
    match run_suite(repo, settings, suite) {
        Ok((summary, heading)) => {
            println!("{}", summary.render(&heading));
            (summary.passed(), summary.failed())
        }
        Err(error) => {
            let _ = failed_run(&error);
            (0, 1)
        }
    }
}

/// `suite-icount` for `hil/vm/suite-icount.txt`.
fn suite_name(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    name.strip_suffix(".txt")
        .map(str::to_string)
        .unwrap_or(name)
}

fn run_suite(repo: &Path, settings: &Settings, suite_path: &Path) -> Result<(Summary, String)> {
    let suite = read_suite(repo, suite_path)?;
    check_host_tools()?;
    let package = kernel::package_name(settings.kernel_package.as_deref());
    let kernel = kernel::prepare(&settings.cache, package.as_deref())?;
    let (payload, image) = build_image(repo, settings, &suite, &kernel)?;

    let out = settings.out_dir(&suite_name(suite_path));
    host::remove_dir(&out)?;
    host::create_dir(&out)?;
    let run = Run {
        console_log: out.join("console.log"),
        serial_file: out.join("ttyS1.bin"),
        out,
    };
    let boot = settings.boot(&suite.vm);
    let clock = match &boot.icount {
        Some(icount) => format!("-icount {icount}"),
        None => "the host clock".into(),
    };
    println!(
        "vcan-vm: booting the VM: {} CPUs, {clock} (timeout {}s); guest output follows",
        boot.cpus, settings.vm_timeout_s
    );
    let machine = Machine {
        mem_mib: settings.mem_mib,
        kernel: &kernel.vmlinuz(),
        initrd: &image,
        cmdline: &settings.cmdline,
        serial_file: &run.serial_file,
    };
    let mut ended = qemu::run(&boot, &machine, settings.vm_timeout_s, &run.console_log)?;
    // A guest kernel panic voids the boot (report::kernel_panic): boot once more, and say
    // so in the summary's heading; a second panic is judged as it is, a failure.
    let mut reboot_note = String::new();
    if let Some(panic) = console_panic(&run.console_log) {
        let voided = run.out.join("console-panicked.log");
        fs::rename(&run.console_log, &voided)
            .with_context(|| format!("cannot move {}", run.console_log.display()))?;
        let _ = fs::remove_file(&run.serial_file);
        println!(
            "vcan-vm: the guest kernel panicked ({panic}); that boot's results are void (its \
             console: {}); booting the suite once more",
            voided.display()
        );
        reboot_note = format!("; booted twice: the first boot's guest kernel panicked: {panic}");
        ended = qemu::run(&boot, &machine, settings.vm_timeout_s, &run.console_log)?;
    }
    let (summary, heading) = judge(repo, settings, &payload, &ended, &run)?;
    Ok((summary, heading + &reboot_note))
}

/// The guest kernel's panic in a console log, if any (report::kernel_panic).
fn console_panic(console_log: &Path) -> Option<String> {
    let bytes = fs::read(console_log).ok()?;
    report::kernel_panic(&String::from_utf8_lossy(&bytes))
}

/// Where one boot's results go.
struct Run {
    out: PathBuf,
    /// The guest's console (ttyS0) as qemu printed it.
    console_log: PathBuf,
    /// ttyS1: the tar.gz of the guest's files.
    serial_file: PathBuf,
}

fn read_suite(repo: &Path, suite_path: &Path) -> Result<Suite> {
    let text = fs::read_to_string(suite_path)
        .with_context(|| format!("no suite file {}", suite_path.display()))?;
    Suite::parse(&text)
        .and_then(|suite| suite.check_files(repo).map(|()| suite))
        .with_context(|| format!("suite {}", suite_path.display()))
}

fn check_host_tools() -> Result<()> {
    host::require_programs(&[
        ("qemu-system-x86_64", "qemu-system-x86"),
        ("dpkg-deb", "dpkg"),
        ("gzip", "gzip"),
        ("tar", "tar"),
        ("timeout", "coreutils"),
        ("md5sum", "coreutils"),
        ("ldd", "libc-bin"),
        ("bash", "bash"),
    ])?;
    initramfs::check_busybox()
}

/// Builds the payload and packs the initramfs; returns the payload and the image's path.
fn build_image(
    repo: &Path,
    settings: &Settings,
    suite: &Suite,
    kernel: &kernel::Kernel,
) -> Result<(Payload, PathBuf)> {
    let initramfs_dir = settings.target_dir.join("initramfs");
    let root = initramfs_dir.join("root");
    initramfs::skeleton(&root)?;
    let builder = Builder {
        repo,
        root: &root,
        target_dir: &settings.target_dir,
    };
    let payload = builder.build(suite)?;
    let host_vars = guest_vars_of_host()?;
    let env_file = initramfs::env_file(settings.test_timeout_s, &suite.env, &host_vars)?;
    initramfs::fill(&builder, kernel, &env_file)?;
    let image = initramfs_dir.join("initramfs.cpio.gz");
    let (packed_bytes, unpacked_bytes) = initramfs::pack(&root, &image)?;
    println!(
        "vcan-vm: initramfs {} ({} unpacked), kernel {}",
        mib(packed_bytes),
        mib(unpacked_bytes),
        kernel.release()
    );
    Ok((payload, image))
}

/// Judges the boot from what came back, runs the host checks; returns the summary and
/// its heading.
fn judge(
    repo: &Path,
    settings: &Settings,
    payload: &Payload,
    ended: &qemu::Ended,
    run: &Run,
) -> Result<(Summary, String)> {
    let console_bytes = fs::read(&run.console_log)
        .with_context(|| format!("cannot read {}", run.console_log.display()))?;
    let console = String::from_utf8_lossy(&console_bytes);
    let markers = Markers::from_console(&console);
    let mut summary = Summary::default();
    if let Some(problem) = ended.problem(settings.vm_timeout_s) {
        summary.problem(problem);
    }
    for problem in markers.guest_problems() {
        summary.problem(problem);
    }
    for entry in &payload.entries {
        summary.entry(
            &entry.name,
            markers.entry_end(&entry.name),
            report::test_cases(&console, &entry.name),
        );
    }
    let guest_dir = run.out.join("guest");
    let have_output = match unpack_guest_files(&markers, &run.serial_file, &guest_dir) {
        Ok(()) => true,
        Err(problem) => {
            summary.problem(problem);
            false
        }
    };
    for check in &payload.host_checks {
        if have_output {
            run_host_check(repo, check, &guest_dir, &mut summary);
        } else {
            summary.fail(format!("{} (no guest output)", check.name));
        }
    }
    let heading = format!(
        "=== vcan VM summary (qemu ran {:.1}s, guest up {}s at poweroff; console log and files in {})",
        ended.secs,
        markers.uptime().unwrap_or("?"),
        run.out.display()
    );
    Ok((summary, heading))
}

/// The host's `PMSM_GUEST_*` variables (for `initramfs::env_file`).
fn guest_vars_of_host() -> Result<Vec<(String, String)>> {
    let mut vars = Vec::new();
    for (name, value) in std::env::vars_os() {
        let Some(name) = name.to_str().filter(|n| n.starts_with("PMSM_GUEST_")) else {
            continue;
        };
        let Ok(value) = value.into_string() else {
            anyhow::bail!("{name} is not valid UTF-8");
        };
        vars.push((name.to_string(), value));
    }
    Ok(vars)
}

/// The guest's files: a tar.gz of exactly the size and md5 its OUTPUT line gives,
/// unpacked into `guest_dir`. The error is the problem to report.
fn unpack_guest_files(
    markers: &Markers,
    serial_file: &Path,
    guest_dir: &Path,
) -> Result<(), String> {
    let Some(output) = markers.output() else {
        return Err("the guest's files never came back".into());
    };
    let data = fs::read(serial_file).unwrap_or_default();
    let damaged = || {
        format!(
            "the guest's files came back damaged ({} bytes expected, {} received)",
            output.bytes,
            data.len()
        )
    };
    let Some(archive) = data.get(..output.bytes) else {
        return Err(damaged());
    };
    let md5 =
        host::pipe_through(&mut Command::new("md5sum"), archive).map_err(|e| format!("{e:#}"))?;
    let md5 = String::from_utf8_lossy(&md5);
    if md5.split_whitespace().next() != Some(output.md5.as_str()) {
        return Err(damaged());
    }
    host::create_dir(guest_dir).map_err(|e| format!("{e:#}"))?;
    host::pipe_through(
        Command::new("tar")
            .arg("-xzf")
            .arg("-")
            .arg("-C")
            .arg(guest_dir),
        archive,
    )
    .map(|_| ())
    .map_err(|e| format!("the guest's files do not unpack: {e:#}"))
}

/// Runs a host check from the repository root with the guest's files as `$1`.
fn run_host_check(repo: &Path, check: &HostCheck, guest_dir: &Path, summary: &mut Summary) {
    println!("--- {}", check.name);
    let status = Command::new("bash")
        .arg(&check.path)
        .arg(guest_dir)
        .args(&check.args)
        .current_dir(repo)
        .env("PMSM_VM_OUT", guest_dir)
        .status();
    match status {
        Ok(status) if status.success() => summary.pass(check.name.clone()),
        Ok(status) => summary.fail(format!("{} (exit {})", check.name, host::exit_code(status))),
        Err(error) => summary.fail(format!("{} (cannot run bash: {error})", check.name)),
    }
}

fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1024.0 * 1024.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_guest_files_unpack_only_when_intact() {
        let dir = std::env::temp_dir().join(format!("xtask-vm-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(dir.join("out/hil-vcan")).expect("mkdir");
        fs::write(dir.join("out/hil-vcan/emu.txt"), "lockstep\n").expect("write");
        let archive = host::output(
            Command::new("tar")
                .arg("-czf")
                .arg("-")
                .arg("-C")
                .arg(dir.join("out"))
                .arg("."),
        )
        .expect("tar");
        let md5 = host::pipe_through(&mut Command::new("md5sum"), &archive).expect("md5sum");
        let md5 = String::from_utf8_lossy(&md5)
            .split_whitespace()
            .next()
            .expect("sum")
            .to_string();
        let markers = Markers::from_console(&format!(
            "@@PMSM-VM OUTPUT bytes={} md5={md5}\r\n",
            archive.len()
        ));

        // The serial file may hold more than the archive (the UART's tail): only `bytes` count.
        let serial = dir.join("ttyS1.bin");
        fs::write(&serial, [archive.as_slice(), b"\0\0"].concat()).expect("write");
        unpack_guest_files(&markers, &serial, &dir.join("guest")).expect("intact");
        assert_eq!(
            fs::read_to_string(dir.join("guest/hil-vcan/emu.txt")).expect("unpacked"),
            "lockstep\n"
        );

        fs::write(&serial, &archive[..archive.len() - 1]).expect("write");
        let problem =
            unpack_guest_files(&markers, &serial, &dir.join("guest2")).expect_err("short");
        assert_eq!(
            problem,
            format!(
                "the guest's files came back damaged ({} bytes expected, {} received)",
                archive.len(),
                archive.len() - 1
            )
        );
        let mut flipped = archive.clone();
        flipped[20] ^= 1;
        fs::write(&serial, &flipped).expect("write");
        assert!(unpack_guest_files(&markers, &serial, &dir.join("guest3")).is_err());
        assert!(
            !dir.join("guest3").exists(),
            "nothing unpacked from a damaged archive"
        );

        let none = Markers::from_console("@@PMSM-VM SUITE-DONE passed=1 failed=0\n");
        assert_eq!(
            unpack_guest_files(&none, &serial, &dir.join("guest4")).expect_err("no OUTPUT"),
            "the guest's files never came back"
        );
        fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn suite_names() {
        assert_eq!(suite_name(Path::new("hil/vm/suite.txt")), "suite");
        assert_eq!(
            suite_name(Path::new("/r/hil/vm/suite-icount.txt")),
            "suite-icount"
        );
        assert_eq!(suite_name(Path::new("smoke")), "smoke");
    }
}
