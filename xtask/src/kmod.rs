//! Kernel modules: names, the dependencies a module declares, and the order to load them.
//!
//! Debian's kernel package ships no `modules.dep` (depmod writes it when the package is
//! installed, and here it is only unpacked), so each module's dependencies come from its
//! own `.modinfo` section: the `depends=a,b` string, as `modinfo -F depends` prints it.

use std::collections::{BTreeMap, BTreeSet};

use anyhow::{bail, Result};

/// The name the kernel knows a module file by: `can-raw.ko.xz` -> `can_raw`.
/// `None` for a file that is not a module.
pub fn module_name(file_name: &str) -> Option<String> {
    let (stem, suffix) = file_name.split_once(".ko")?;
    let compressed = ["", ".xz", ".gz", ".zst"].contains(&suffix);
    (compressed && !stem.is_empty()).then(|| canonical(stem))
}

/// Module names treat `-` and `_` alike (`can-dev` is `can_dev`).
pub fn canonical(name: &str) -> String {
    name.replace('-', "_")
}

/// The modules a module file declares it needs (its `.modinfo` `depends=` string; the
/// sections are NUL-separated `key=value` strings). Empty for a module that needs none.
pub fn declared_depends(module: &[u8]) -> Vec<String> {
    let value = module
        .split(|&b| b == 0 || b == b'\n')
        .find_map(|chunk| chunk.strip_prefix(b"depends="));
    let Some(value) = value else {
        return Vec::new();
    };
    String::from_utf8_lossy(value)
        .split(',')
        .filter(|name| !name.is_empty())
        .map(canonical)
        .collect()
}

/// The order to `insmod` `wanted` in: each module after the modules it depends on,
/// otherwise in the order wanted. `depends_of` gives a module's declared dependencies
/// (it is asked once per module); `available` holds every module the package has.
pub fn load_order(
    wanted: &[&str],
    available: &BTreeSet<String>,
    mut depends_of: impl FnMut(&str) -> Result<Vec<String>>,
) -> Result<Vec<String>> {
    let mut state = BTreeMap::new();
    let mut order = Vec::new();
    for name in wanted {
        visit(
            &canonical(name),
            None,
            available,
            &mut depends_of,
            &mut state,
            &mut order,
        )?;
    }
    Ok(order)
}

#[derive(PartialEq)]
enum Visit {
    InProgress,
    Done,
}

fn visit(
    name: &str,
    needed_by: Option<&str>,
    available: &BTreeSet<String>,
    depends_of: &mut impl FnMut(&str) -> Result<Vec<String>>,
    state: &mut BTreeMap<String, Visit>,
    order: &mut Vec<String>,
) -> Result<()> {
    match state.get(name) {
        Some(Visit::Done) => return Ok(()),
        Some(Visit::InProgress) => bail!("modules depend on each other in a cycle through {name}"),
        None => {}
    }
    if !available.contains(name) {
        match needed_by {
            Some(parent) => {
                bail!("module {name} (needed by {parent}) is not in the kernel package")
            }
            None => bail!("module {name} is not in the kernel package"),
        }
    }
    state.insert(name.to_string(), Visit::InProgress);
    for dependency in depends_of(name)? {
        visit(&dependency, Some(name), available, depends_of, state, order)?;
    }
    state.insert(name.to_string(), Visit::Done);
    order.push(name.to_string());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A package as a table: module -> what it depends on.
    fn package(table: &[(&str, &[&str])]) -> (BTreeSet<String>, BTreeMap<String, Vec<String>>) {
        let deps: BTreeMap<String, Vec<String>> = table
            .iter()
            .map(|(m, d)| (m.to_string(), d.iter().map(|s| s.to_string()).collect()))
            .collect();
        (deps.keys().cloned().collect(), deps)
    }

    fn order_of(wanted: &[&str], table: &[(&str, &[&str])]) -> Result<Vec<String>> {
        let (available, deps) = package(table);
        let mut asked = BTreeSet::new();
        let order = load_order(wanted, &available, |name| {
            assert!(asked.insert(name.to_string()), "asked twice for {name}");
            Ok(deps[name].clone())
        })?;
        Ok(order)
    }

    #[test]
    fn names_of_module_files() {
        assert_eq!(module_name("can.ko").as_deref(), Some("can"));
        assert_eq!(module_name("can-raw.ko.xz").as_deref(), Some("can_raw"));
        assert_eq!(module_name("can-dev.ko.zst").as_deref(), Some("can_dev"));
        assert_eq!(module_name("vcan.ko.gz").as_deref(), Some("vcan"));
        for not_module in ["modules.order", "vcan.ko.bz2", ".ko", "readme.kofi", "vcan"] {
            assert_eq!(module_name(not_module), None, "{not_module}");
        }
    }

    #[test]
    fn depends_from_modinfo_strings() {
        let module = b"\x7fELF\0\0junk\0license=GPL\0depends=can-dev,can\0retpoline=Y\0name=vcan\0";
        assert_eq!(declared_depends(module), ["can_dev", "can"]);
        assert!(declared_depends(b"\0license=GPL\0depends=\0name=can\0").is_empty());
        assert!(declared_depends(b"\0license=GPL\0name=old\0").is_empty());
        // Only the first depends= counts, as modinfo reads it.
        assert_eq!(declared_depends(b"\0depends=a\0depends=b\0"), ["a"]);
    }

    #[test]
    fn the_can_modules_load_in_the_order_wanted_without_dependencies() {
        let table: &[(&str, &[&str])] = &[
            ("can", &[]),
            ("can_raw", &["can"]),
            ("can_dev", &[]),
            ("vcan", &[]),
        ];
        let order = order_of(&["can", "can-raw", "can-dev", "vcan"], table).expect("resolves");
        assert_eq!(order, ["can", "can_raw", "can_dev", "vcan"]);
    }

    #[test]
    fn dependencies_come_first_and_once() {
        let table: &[(&str, &[&str])] = &[
            ("base", &[]),
            ("mid", &["base"]),
            ("left", &["mid", "base"]),
            ("right", &["mid"]),
            ("top", &["left", "right"]),
            ("unrelated", &[]),
        ];
        let order = order_of(&["top"], table).expect("resolves");
        assert_eq!(order, ["base", "mid", "left", "right", "top"]);
        let order = order_of(&["right", "top", "base"], table).expect("resolves");
        assert_eq!(order, ["base", "mid", "right", "left", "top"]);
    }

    #[test]
    fn a_missing_module_names_who_needs_it() {
        let table: &[(&str, &[&str])] = &[("vcan", &["can_dev"])];
        let error = order_of(&["vcan"], table).expect_err("can_dev missing");
        assert_eq!(
            error.to_string(),
            "module can_dev (needed by vcan) is not in the kernel package"
        );
        let error = order_of(&["can-gw"], table).expect_err("can_gw missing");
        assert_eq!(
            error.to_string(),
            "module can_gw is not in the kernel package"
        );
    }

    #[test]
    fn a_cycle_is_an_error() {
        let table: &[(&str, &[&str])] = &[("a", &["b"]), ("b", &["c"]), ("c", &["a"])];
        let error = order_of(&["a"], table).expect_err("cycle");
        assert!(error.to_string().contains("cycle"), "{error}");
    }

    #[test]
    fn an_unreadable_module_stops_the_resolution() {
        let (available, _) = package(&[("can", &[])]);
        let error = load_order(&["can"], &available, |_| bail!("cannot read can.ko"))
            .expect_err("read error");
        assert_eq!(error.to_string(), "cannot read can.ko");
    }
}
