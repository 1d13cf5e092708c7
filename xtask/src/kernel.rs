//! The guest's kernel: Debian's stock package, downloaded once and unpacked into a cache.
//!
//! Cache layout (`PMSM_VM_CACHE`): `<package>_<version>.deb` and `<package>/` with
//! `vmlinuz`, `release` (the module directory's name), `modules/<name>.ko` (unpacked),
//! `modules.order` (load order, one name a line) and `modules.wanted` (the modules asked
//! for; another list unpacks again).

use std::cmp::Ordering;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{bail, Context, Result};

use crate::host;
use crate::kmod;

/// The modules the guest loads: vcan and the CAN core it needs.
pub const GUEST_MODULES: [&str; 4] = ["can", "can-raw", "can-dev", "vcan"];

/// An unpacked kernel in the cache.
pub struct Kernel {
    pub dir: PathBuf,
}

impl Kernel {
    pub fn vmlinuz(&self) -> PathBuf {
        self.dir.join("vmlinuz")
    }

    /// `modules/<name>.ko` of each module, in load order.
    pub fn modules(&self) -> Result<Vec<(String, PathBuf)>> {
        let order = host::read_to_string(&self.dir.join("modules.order"))?;
        Ok(order
            .lines()
            .filter(|name| !name.is_empty())
            .map(|name| {
                (
                    name.to_string(),
                    self.dir.join("modules").join(format!("{name}.ko")),
                )
            })
            .collect())
    }

    pub fn release(&self) -> String {
        fs::read_to_string(self.dir.join("release"))
            .map(|r| r.trim().to_string())
            .unwrap_or_else(|_| "?".into())
    }
}

/// The kernel package to use: `chosen` (PMSM_VM_KERNEL_PKG), else what the metapackage
/// linux-image-amd64 depends on; `None` when apt cannot say (offline, no lists).
pub fn package_name(chosen: Option<&str>) -> Option<String> {
    if let Some(name) = chosen {
        return Some(name.to_string());
    }
    let output = Command::new("apt-cache")
        .args(["depends", "linux-image-amd64"])
        .stderr(Stdio::null())
        .output()
        .ok()?;
    depended_kernel(&String::from_utf8_lossy(&output.stdout))
}

/// The `linux-image-<version>` package among `apt-cache depends` output.
fn depended_kernel(apt_output: &str) -> Option<String> {
    apt_output.lines().find_map(|line| {
        let mut words = line.split_whitespace();
        let (Some("Depends:"), Some(package)) = (words.next(), words.next()) else {
            return None;
        };
        let version = package.strip_prefix("linux-image-")?;
        version
            .starts_with(|c: char| c.is_ascii_digit())
            .then(|| package.to_string())
    })
}

/// The unpacked kernel of `package`, downloading and unpacking it when the cache lacks
/// it; with no package (apt unavailable), the newest kernel already cached.
pub fn prepare(cache: &Path, package: Option<&str>) -> Result<Kernel> {
    host::create_dir(cache)?;
    for leftover in names_in(cache)?.iter().filter(|n| n.starts_with(".x.")) {
        host::remove_dir(&cache.join(leftover))?; // left by an interrupted run
    }
    let Some(package) = package else {
        let cached = names_in(cache)?
            .into_iter()
            .filter(|n| {
                n.starts_with("linux-image-") && !n.ends_with(".deb") && !n.ends_with(".new")
            })
            .filter(|n| cache.join(n).join("vmlinuz").is_file());
        let Some(newest) = cached.max_by(|a, b| version_cmp(a, b)) else {
            bail!(
                "cannot find the kernel package (apt lists?) and nothing is cached in {}",
                cache.display()
            );
        };
        println!("vcan-vm: apt unavailable; using cached {newest}");
        return Ok(Kernel {
            dir: cache.join(newest),
        });
    };
    let dest = cache.join(package);
    let wanted = GUEST_MODULES.join(" ");
    let cached_wanted = fs::read_to_string(dest.join("modules.wanted")).unwrap_or_default();
    if dest.join("vmlinuz").is_file()
        && dest.join("modules.order").is_file()
        && cached_wanted.trim() == wanted
    {
        return Ok(Kernel { dir: dest });
    }
    let deb = match newest_deb(cache, package)? {
        Some(deb) => deb,
        None => download(cache, package)?,
    };
    let fresh = cache.join(format!("{package}.new"));
    host::remove_dir(&fresh)?;
    unpack(&deb, cache, &fresh)?;
    host::remove_dir(&dest)?;
    fs::rename(&fresh, &dest)
        .with_context(|| format!("cannot rename {} to {}", fresh.display(), dest.display()))?;
    Ok(Kernel { dir: dest })
}

fn names_in(dir: &Path) -> Result<Vec<String>> {
    let entries = fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))?;
    let mut names = Vec::new();
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot list {}", dir.display()))?;
        names.push(entry.file_name().to_string_lossy().into_owned());
    }
    Ok(names)
}

fn newest_deb(cache: &Path, package: &str) -> Result<Option<PathBuf>> {
    let prefix = format!("{package}_");
    let newest = names_in(cache)?
        .into_iter()
        .filter(|n| n.starts_with(&prefix) && n.ends_with(".deb"))
        .max_by(|a, b| version_cmp(a, b));
    Ok(newest.map(|name| cache.join(name)))
}

/// `apt-get download` into the cache; a newer kernel ABI replaces the cached one.
fn download(cache: &Path, package: &str) -> Result<PathBuf> {
    println!(
        "vcan-vm: downloading {package} (about 70 MB, once) into {}",
        cache.display()
    );
    host::run(
        Command::new("apt-get")
            .args(["download", "-qq", "-o", "APT::Sandbox::User=root", package])
            .current_dir(cache)
            .stdin(Stdio::null()),
    )?;
    let Some(deb) = newest_deb(cache, package)? else {
        bail!(
            "apt-get download left no {package}_*.deb in {}",
            cache.display()
        );
    };
    let deb_name = deb.file_name().map(|n| n.to_string_lossy().into_owned());
    for old in names_in(cache)? {
        if old.starts_with("linux-image-") && Some(&old) != deb_name.as_ref() && old != package {
            let path = cache.join(&old);
            if path.is_dir() {
                host::remove_dir(&path)?;
            } else {
                fs::remove_file(&path)
                    .with_context(|| format!("cannot remove {}", path.display()))?;
            }
        }
    }
    Ok(deb)
}

/// Unpacks vmlinuz and the guest's modules (with their dependencies, decompressed) from
/// `deb` into `dest`, through a scratch directory in the cache.
fn unpack(deb: &Path, cache: &Path, dest: &Path) -> Result<()> {
    let scratch = cache.join(format!(".x.{}", std::process::id()));
    host::remove_dir(&scratch)?;
    host::run(Command::new("dpkg-deb").arg("-x").arg(deb).arg(&scratch))?;
    let result = unpack_from(&scratch, deb, dest);
    host::remove_dir(&scratch)?;
    result
}

fn unpack_from(tree: &Path, deb: &Path, dest: &Path) -> Result<()> {
    let modules_root = tree.join("lib/modules");
    let release = names_in(&modules_root)
        .ok()
        .and_then(|names| names.into_iter().min())
        .with_context(|| format!("no lib/modules in {}", deb.display()))?;
    let vmlinuz = names_in(&tree.join("boot"))?
        .into_iter()
        .find(|n| n.starts_with("vmlinuz-"))
        .with_context(|| format!("no boot/vmlinuz-* in {}", deb.display()))?;
    host::create_dir(&dest.join("modules"))?;
    host::install(
        &tree.join("boot").join(vmlinuz),
        &dest.join("vmlinuz"),
        0o644,
    )?;
    host::write(&dest.join("release"), format!("{release}\n"))?;

    let mut files = BTreeMap::new();
    for path in host::walk(&modules_root.join(&release).join("kernel"))? {
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(kmod::module_name);
        if let Some(name) = name {
            files.insert(name, path);
        }
    }
    let available: BTreeSet<String> = files.keys().cloned().collect();
    let order = kmod::load_order(&GUEST_MODULES, &available, |name| {
        let plain = dest.join("modules").join(format!("{name}.ko"));
        decompress(&files[name], &plain)?;
        let bytes = fs::read(&plain).with_context(|| format!("cannot read {}", plain.display()))?;
        Ok(kmod::declared_depends(&bytes))
    })?;
    host::write(&dest.join("modules.order"), order.join("\n") + "\n")?;
    host::write(&dest.join("modules.wanted"), GUEST_MODULES.join(" ") + "\n")
}

/// A module file as the kernel loads it (`.ko`), whatever the package compressed it with.
fn decompress(src: &Path, plain: &Path) -> Result<()> {
    let name = src.to_string_lossy();
    let tool = if name.ends_with(".ko") {
        return host::install(src, plain, 0o644);
    } else if name.ends_with(".ko.xz") {
        ["xz", "-dc"]
    } else if name.ends_with(".ko.gz") {
        ["gzip", "-dc"]
    } else if name.ends_with(".ko.zst") {
        ["zstd", "-qdc"]
    } else {
        bail!("unknown module compression: {name}");
    };
    let out =
        fs::File::create(plain).with_context(|| format!("cannot create {}", plain.display()))?;
    host::run(Command::new(tool[0]).arg(tool[1]).arg(src).stdout(out))
}

/// Orders names as `sort -V` does: runs of digits compare as numbers.
fn version_cmp(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a.as_bytes(), b.as_bytes());
    loop {
        match (a.first(), b.first()) {
            (None, None) => return Ordering::Equal,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let (na, ra) = split_digits(a);
                let (nb, rb) = split_digits(b);
                let na = trim_zeros(na);
                let nb = trim_zeros(nb);
                let by_number = na.len().cmp(&nb.len()).then_with(|| na.cmp(nb));
                if by_number != Ordering::Equal {
                    return by_number;
                }
                (a, b) = (ra, rb);
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(y);
                }
                (a, b) = (&a[1..], &b[1..]);
            }
        }
    }
}

fn split_digits(s: &[u8]) -> (&[u8], &[u8]) {
    let end = s
        .iter()
        .position(|c| !c.is_ascii_digit())
        .unwrap_or(s.len());
    s.split_at(end)
}

fn trim_zeros(digits: &[u8]) -> &[u8] {
    let start = digits
        .iter()
        .position(|&c| c != b'0')
        .unwrap_or(digits.len());
    &digits[start..]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kernel_the_metapackage_depends_on() {
        let apt =
            "linux-image-amd64\n  Depends: linux-image-6.1.0-58-amd64\n  Recommends: firmware\n";
        assert_eq!(
            depended_kernel(apt).as_deref(),
            Some("linux-image-6.1.0-58-amd64")
        );
        let apt = "linux-image-amd64\n  Depends: linux-image-amd64-signed-template\n  Depends: linux-image-6.1.0-9-amd64\n";
        assert_eq!(
            depended_kernel(apt).as_deref(),
            Some("linux-image-6.1.0-9-amd64")
        );
        assert_eq!(depended_kernel(""), None);
        assert_eq!(depended_kernel("E: No packages found\n"), None);
    }

    #[test]
    fn version_order_compares_numbers() {
        let mut names = vec![
            "linux-image-6.1.0-58-amd64_6.1.194-1_amd64.deb",
            "linux-image-6.1.0-9-amd64_6.1.27-1_amd64.deb",
            "linux-image-6.1.0-10-amd64_6.1.38-1_amd64.deb",
        ];
        names.sort_by(|a, b| version_cmp(a, b));
        assert_eq!(
            names,
            [
                "linux-image-6.1.0-9-amd64_6.1.27-1_amd64.deb",
                "linux-image-6.1.0-10-amd64_6.1.38-1_amd64.deb",
                "linux-image-6.1.0-58-amd64_6.1.194-1_amd64.deb",
            ]
        );
        assert_eq!(version_cmp("a-07", "a-7"), Ordering::Equal);
        assert_eq!(version_cmp("a", "a-1"), Ordering::Less);
    }

    /// A package tree as dpkg-deb unpacks it, with fake modules carrying `.modinfo` strings.
    fn package_tree(dir: &Path, modules: &[(&str, &str)]) {
        let kernel = dir.join("lib/modules/6.1.0-58-amd64/kernel");
        fs::create_dir_all(dir.join("boot")).expect("mkdir");
        fs::write(dir.join("boot/vmlinuz-6.1.0-58-amd64"), "kernel image").expect("write");
        for (path, depends) in modules {
            let path = kernel.join(path);
            fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
            fs::write(
                &path,
                format!("\x7fELF\0license=GPL\0depends={depends}\0name=x\0"),
            )
            .expect("write");
        }
    }

    #[test]
    fn unpacking_resolves_the_guest_modules() {
        let dir = std::env::temp_dir().join(format!("xtask-unpack-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let tree = dir.join("tree");
        package_tree(
            &tree,
            &[
                ("net/can/can.ko", ""),
                ("net/can/can-raw.ko", "can"),
                ("net/can/can-gw.ko", "can"),
                ("drivers/net/can/dev/can-dev.ko", ""),
                ("drivers/net/can/vcan.ko", "can-dev"),
            ],
        );
        let dest = dir.join("dest");
        unpack_from(&tree, Path::new("k.deb"), &dest).expect("unpacks");
        let kernel = Kernel { dir: dest.clone() };
        let names: Vec<String> = kernel
            .modules()
            .expect("order")
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        assert_eq!(names, ["can", "can_raw", "can_dev", "vcan"]);
        assert_eq!(kernel.release(), "6.1.0-58-amd64");
        assert_eq!(
            fs::read_to_string(kernel.vmlinuz()).expect("vmlinuz"),
            "kernel image"
        );
        assert!(dest.join("modules/can_dev.ko").is_file());
        assert!(
            !dest.join("modules/can_gw.ko").exists(),
            "only what the guest needs"
        );
        assert_eq!(
            fs::read_to_string(dest.join("modules.wanted")).expect("wanted"),
            "can can-raw can-dev vcan\n"
        );

        // vcan needs a module the package does not have.
        let tree = dir.join("tree2");
        package_tree(
            &tree,
            &[
                ("net/can/can.ko", ""),
                ("net/can/can-raw.ko", "can"),
                ("drivers/net/can/vcan.ko", "can-dev"),
            ],
        );
        let error = unpack_from(&tree, Path::new("k.deb"), &dir.join("dest2"))
            .expect_err("can_dev missing");
        assert_eq!(
            error.to_string(),
            "module can_dev is not in the kernel package"
        );
        fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn a_cached_kernel_is_used_as_it_is() {
        let cache = std::env::temp_dir().join(format!("xtask-kernel-{}", std::process::id()));
        let dir = cache.join("linux-image-6.1.0-58-amd64");
        fs::create_dir_all(dir.join("modules")).expect("mkdir");
        fs::write(dir.join("vmlinuz"), "k").expect("write");
        fs::write(dir.join("modules.order"), "can\ncan_raw\n").expect("write");
        fs::write(dir.join("modules.wanted"), "can can-raw can-dev vcan\n").expect("write");
        fs::create_dir_all(cache.join(".x.123")).expect("leftover");
        let kernel = prepare(&cache, Some("linux-image-6.1.0-58-amd64")).expect("cached");
        assert_eq!(kernel.dir, dir);
        assert!(!cache.join(".x.123").exists(), "leftover scratch removed");
        let names: Vec<String> = kernel
            .modules()
            .expect("order")
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        assert_eq!(names, ["can", "can_raw"]);
        // Offline: the newest cached kernel.
        let older = cache.join("linux-image-6.1.0-9-amd64");
        fs::create_dir_all(&older).expect("mkdir");
        fs::write(older.join("vmlinuz"), "k").expect("write");
        assert_eq!(prepare(&cache, None).expect("cached").dir, dir);
        fs::remove_dir_all(&cache).expect("cleanup");
        let error = prepare(&cache, None).err().expect("empty cache");
        assert!(error.to_string().contains("nothing is cached"), "{error}");
        fs::remove_dir_all(&cache).expect("cleanup");
    }
}
