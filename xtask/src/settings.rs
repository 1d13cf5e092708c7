//! The `PMSM_VM_*` environment of `cargo xtask vm` (and `scripts/vcan-vm.sh`).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::suite::{positive, VmSettings};

/// Guest CPUs when neither the environment nor the suite says.
const DEFAULT_CPUS: u32 = 2;

/// What the environment sets; every variable is optional.
#[derive(Debug, PartialEq, Eq)]
pub struct Settings {
    /// `PMSM_VM_SUITE`: one suite file; `None` runs every suite.
    pub suite: Option<PathBuf>,
    /// `PMSM_VM_CACHE`: where the kernel package and its unpacked files are kept.
    pub cache: PathBuf,
    /// `PMSM_VM_TARGET_DIR`: cargo's target directory for the guest's static build.
    pub target_dir: PathBuf,
    /// `PMSM_VM_OUT`: the results directory for every suite (default: one per suite).
    pub out: Option<PathBuf>,
    /// `PMSM_VM_TIMEOUT`: seconds for boot and suite.
    pub vm_timeout_s: u32,
    /// `PMSM_VM_TEST_TIMEOUT`: seconds for one guest entry.
    pub test_timeout_s: u32,
    /// `PMSM_VM_MEM`: guest memory.
    pub mem_mib: u32,
    /// `PMSM_VM_CPUS`: wins over the suite's `vm cpus=`.
    pub cpus: Option<u32>,
    /// `PMSM_VM_ICOUNT`: when set (even empty, meaning none) wins over `vm icount=`.
    pub icount: Option<String>,
    /// `PMSM_VM_CMDLINE`: extra guest kernel parameters.
    pub cmdline: String,
    /// `PMSM_VM_KERNEL_PKG`: the kernel package (default: what linux-image-amd64 depends on).
    pub kernel_package: Option<String>,
}

/// How one suite's VM boots: the environment over the suite over the defaults.
#[derive(Debug, PartialEq, Eq)]
pub struct Boot {
    pub cpus: u32,
    /// The qemu `-icount` argument; `None` runs on the host's clock.
    pub icount: Option<String>,
}

impl Settings {
    /// Reads the settings through `var` (the process environment in `main`).
    pub fn from_vars(
        repo: &Path,
        home: &Path,
        var: impl Fn(&str) -> Option<String>,
    ) -> Result<Settings> {
        // An empty variable counts as unset, except PMSM_VM_ICOUNT and PMSM_VM_CMDLINE.
        let set = |name: &str| var(name).filter(|v| !v.is_empty());
        let number = |name: &str, default: u32| -> Result<u32> {
            match set(name) {
                None => Ok(default),
                Some(text) => match positive(&text) {
                    Some(n) => Ok(n),
                    None => bail!("{name} must be a positive integer (got '{text}')"),
                },
            }
        };
        let cpus = match set("PMSM_VM_CPUS") {
            None => None,
            Some(_) => Some(number("PMSM_VM_CPUS", DEFAULT_CPUS)?),
        };
        Ok(Settings {
            suite: set("PMSM_VM_SUITE").map(PathBuf::from),
            cache: set("PMSM_VM_CACHE")
                .map(PathBuf::from)
                .unwrap_or_else(|| home.join(".cache/pmsm-hil/vm")),
            target_dir: set("PMSM_VM_TARGET_DIR")
                .map(PathBuf::from)
                .unwrap_or_else(|| repo.join("target/vm")),
            out: set("PMSM_VM_OUT").map(PathBuf::from),
            vm_timeout_s: number("PMSM_VM_TIMEOUT", 900)?,
            test_timeout_s: number("PMSM_VM_TEST_TIMEOUT", 600)?,
            mem_mib: number("PMSM_VM_MEM", 512)?,
            cpus,
            icount: var("PMSM_VM_ICOUNT"),
            cmdline: var("PMSM_VM_CMDLINE").unwrap_or_default(),
            kernel_package: set("PMSM_VM_KERNEL_PKG"),
        })
    }

    /// The same settings with every path made absolute against the working directory,
    /// so that cargo (run from the repository) and the harness mean the same files.
    pub fn absolute(self) -> Result<Settings> {
        let absolute = |path: PathBuf| -> Result<PathBuf> {
            std::path::absolute(&path).with_context(|| format!("cannot resolve {}", path.display()))
        };
        Ok(Settings {
            suite: self.suite.map(absolute).transpose()?,
            cache: absolute(self.cache)?,
            target_dir: absolute(self.target_dir)?,
            out: self.out.map(absolute).transpose()?,
            ..self
        })
    }

    /// How a suite with these `vm` lines boots.
    pub fn boot(&self, suite: &VmSettings) -> Boot {
        let icount = match &self.icount {
            Some(from_env) => Some(from_env.clone()).filter(|v| !v.is_empty()),
            None => suite.icount.clone(),
        };
        Boot {
            cpus: self.cpus.or(suite.cpus).unwrap_or(DEFAULT_CPUS),
            icount,
        }
    }

    /// Where a suite's results go: `<target>/out` for `suite.txt`, `<target>/out-<name>`
    /// for `suite-<name>.txt`, unless `PMSM_VM_OUT` says.
    pub fn out_dir(&self, suite_name: &str) -> PathBuf {
        if let Some(out) = &self.out {
            return out.clone();
        }
        match suite_name {
            "suite" => self.target_dir.join("out"),
            name => {
                let short = name.strip_prefix("suite-").unwrap_or(name);
                self.target_dir.join(format!("out-{short}"))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    fn settings(vars: &[(&str, &str)]) -> Result<Settings> {
        let vars: BTreeMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        Settings::from_vars(Path::new("/repo"), Path::new("/home/u"), |name| {
            vars.get(name).cloned()
        })
    }

    #[test]
    fn defaults() {
        let s = settings(&[]).expect("defaults");
        assert_eq!(s.suite, None);
        assert_eq!(s.cache, Path::new("/home/u/.cache/pmsm-hil/vm"));
        assert_eq!(s.target_dir, Path::new("/repo/target/vm"));
        assert_eq!(
            (s.vm_timeout_s, s.test_timeout_s, s.mem_mib),
            (900, 600, 512)
        );
        assert_eq!(s.cmdline, "");
        assert_eq!(s.out_dir("suite"), Path::new("/repo/target/vm/out"));
        assert_eq!(
            s.out_dir("suite-icount"),
            Path::new("/repo/target/vm/out-icount")
        );
        assert_eq!(s.out_dir("smoke"), Path::new("/repo/target/vm/out-smoke"));
        assert_eq!(
            s.boot(&VmSettings::default()),
            Boot {
                cpus: 2,
                icount: None
            }
        );
    }

    #[test]
    fn the_suite_sets_the_boot_unless_the_environment_does() {
        let suite = VmSettings {
            cpus: Some(1),
            icount: Some("shift=0,sleep=off".into()),
        };
        let s = settings(&[]).expect("defaults");
        assert_eq!(
            s.boot(&suite),
            Boot {
                cpus: 1,
                icount: Some("shift=0,sleep=off".into())
            }
        );
        let s = settings(&[("PMSM_VM_CPUS", "4"), ("PMSM_VM_ICOUNT", "shift=1")]).expect("set");
        assert_eq!(
            s.boot(&suite),
            Boot {
                cpus: 4,
                icount: Some("shift=1".into())
            }
        );
        // An empty PMSM_VM_ICOUNT turns the suite's icount off; an empty PMSM_VM_CPUS is unset.
        let s = settings(&[("PMSM_VM_CPUS", ""), ("PMSM_VM_ICOUNT", "")]).expect("set");
        assert_eq!(
            s.boot(&suite),
            Boot {
                cpus: 1,
                icount: None
            }
        );
    }

    #[test]
    fn explicit_paths_and_values() {
        let s = settings(&[
            ("PMSM_VM_SUITE", "hil/vm/suite-icount.txt"),
            ("PMSM_VM_OUT", "/tmp/o"),
            ("PMSM_VM_TARGET_DIR", "/t"),
            ("PMSM_VM_CACHE", "/c"),
            ("PMSM_VM_TIMEOUT", "60"),
            ("PMSM_VM_CMDLINE", "nohz_full=1"),
            ("PMSM_VM_KERNEL_PKG", "linux-image-6.1.0-9-amd64"),
        ])
        .expect("valid");
        assert_eq!(
            s.suite.as_deref(),
            Some(Path::new("hil/vm/suite-icount.txt"))
        );
        assert_eq!(s.out_dir("suite-icount"), Path::new("/tmp/o"));
        assert_eq!(s.cache, Path::new("/c"));
        assert_eq!(s.target_dir, Path::new("/t"));
        assert_eq!(s.vm_timeout_s, 60);
        assert_eq!(s.cmdline, "nohz_full=1");
        assert_eq!(
            s.kernel_package.as_deref(),
            Some("linux-image-6.1.0-9-amd64")
        );
    }

    #[test]
    fn counts_must_be_positive_integers() {
        for name in [
            "PMSM_VM_TIMEOUT",
            "PMSM_VM_TEST_TIMEOUT",
            "PMSM_VM_MEM",
            "PMSM_VM_CPUS",
        ] {
            for bad in ["0", "-1", "abc", "1.5", "08"] {
                let error = settings(&[(name, bad)]).expect_err("rejected");
                assert_eq!(
                    error.to_string(),
                    format!("{name} must be a positive integer (got '{bad}')")
                );
            }
        }
    }
}
