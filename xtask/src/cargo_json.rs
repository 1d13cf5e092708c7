//! Which executables a cargo build made, from its `--message-format=json` messages, and
//! which test files the guest runs.

use std::path::PathBuf;

use anyhow::{anyhow, Context, Result};
use serde_json::Value;

/// An executable cargo built.
#[derive(Debug, PartialEq, Eq)]
pub struct Artifact {
    pub kind: ArtifactKind,
    /// The cargo target's name (a test file's stem, a binary's name).
    pub target: String,
    /// The target's root source file.
    pub src_path: PathBuf,
    pub executable: PathBuf,
}

#[derive(Debug, PartialEq, Eq, Clone, Copy)]
pub enum ArtifactKind {
    /// An integration-test file (`tests/<name>.rs`) compiled as a test binary.
    TestFile,
    /// A binary target (`src/main.rs`, `src/bin/*`), not its unit-test build.
    Bin,
}

/// The executables among cargo's messages (one JSON object a line; other lines, such
/// as a build script's output, are skipped). Library unit-test binaries, examples and
/// benches are left out: the guest runs only integration-test files and binaries.
pub fn executables(messages: &str) -> Result<Vec<Artifact>> {
    let mut artifacts = Vec::new();
    for (index, line) in messages.lines().enumerate() {
        let Ok(message) = serde_json::from_str::<Value>(line) else {
            continue;
        };
        if message["reason"] != "compiler-artifact" {
            continue;
        }
        let Some(executable) = message["executable"].as_str() else {
            continue; // a library, or a build script's compilation
        };
        let artifact = artifact(&message, executable).with_context(|| {
            format!("cargo message {}: unexpected compiler-artifact", index + 1)
        })?;
        artifacts.extend(artifact);
    }
    Ok(artifacts)
}

fn artifact(message: &Value, executable: &str) -> Result<Option<Artifact>> {
    let target = &message["target"];
    let kinds = target["kind"]
        .as_array()
        .ok_or_else(|| anyhow!("no target.kind"))?;
    let has_kind = |name: &str| kinds.iter().any(|k| k == name);
    let test_profile = message["profile"]["test"]
        .as_bool()
        .ok_or_else(|| anyhow!("no profile.test"))?;
    let kind = if has_kind("test") {
        ArtifactKind::TestFile
    } else if has_kind("bin") && !test_profile {
        ArtifactKind::Bin
    } else {
        return Ok(None);
    };
    let field = |name: &str| {
        target[name]
            .as_str()
            .ok_or_else(|| anyhow!("no target.{name}"))
    };
    Ok(Some(Artifact {
        kind,
        target: field("name")?.to_string(),
        src_path: PathBuf::from(field("src_path")?),
        executable: PathBuf::from(executable),
    }))
}

/// Whether a test file's source is gated on one of `features` by an inner attribute
/// such as `#![cfg(feature = "vcan")]` (also inside `all(...)`/`any(...)`): such a file
/// needs the VM, the others run on the host already.
pub fn is_gated(source: &str, features: &[String]) -> bool {
    source
        .lines()
        .map(str::trim_start)
        .filter(|line| line.starts_with("#![cfg("))
        .any(|line| {
            let mut rest = line;
            while let Some(at) = rest.find("feature") {
                rest = &rest[at + "feature".len()..];
                let Some(value) = rest.trim_start().strip_prefix('=') else {
                    continue;
                };
                let Some(value) = value.trim_start().strip_prefix('"') else {
                    continue;
                };
                if features.iter().any(|f| {
                    value
                        .strip_prefix(f.as_str())
                        .is_some_and(|v| v.starts_with('"'))
                }) {
                    return true;
                }
            }
            false
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn artifact_line(
        kind: &str,
        name: &str,
        test_profile: bool,
        executable: Option<&str>,
    ) -> String {
        let executable = match executable {
            Some(path) => format!("\"{path}\""),
            None => "null".into(),
        };
        format!(
            r#"{{"reason":"compiler-artifact","package_id":"path+file:///r/crates/pmsm-rt#0.1.0","target":{{"kind":["{kind}"],"crate_types":["{kind}"],"name":"{name}","src_path":"/r/crates/pmsm-rt/{name}.rs","edition":"2021","doctest":false,"test":true}},"profile":{{"opt_level":"3","debuginfo":0,"debug_assertions":false,"overflow_checks":false,"test":{test_profile}}},"features":["vcan"],"filenames":["/t/{name}"],"executable":{executable},"fresh":true}}"#
        )
    }

    #[test]
    fn picks_test_files_and_binaries_only() {
        let messages = [
            r#"{"reason":"build-script-executed","package_id":"x","linked_libs":[],"linked_paths":[],"cfgs":[],"env":[],"out_dir":"/t/out"}"#.to_string(),
            artifact_line("lib", "pmsm_rt", false, None),
            // The library's unit tests: a test-profile lib build, not a test file.
            artifact_line("lib", "pmsm_rt", true, Some("/t/deps/pmsm_rt-1")),
            artifact_line("test", "vcan_loop", true, Some("/t/deps/vcan_loop-2")),
            artifact_line("bin", "pmsmctl", false, Some("/t/release/pmsmctl")),
            // The binary's own unit tests.
            artifact_line("bin", "pmsmctl", true, Some("/t/deps/pmsmctl-3")),
            artifact_line("bench", "loop", true, Some("/t/deps/loop-4")),
            artifact_line("example", "demo", false, Some("/t/examples/demo")),
            "not json: a line some tool printed".to_string(),
            r#"{"reason":"build-finished","success":true}"#.to_string(),
        ]
        .join("\n");
        let found = executables(&messages).expect("valid messages");
        assert_eq!(
            found,
            [
                Artifact {
                    kind: ArtifactKind::TestFile,
                    target: "vcan_loop".into(),
                    src_path: "/r/crates/pmsm-rt/vcan_loop.rs".into(),
                    executable: "/t/deps/vcan_loop-2".into(),
                },
                Artifact {
                    kind: ArtifactKind::Bin,
                    target: "pmsmctl".into(),
                    src_path: "/r/crates/pmsm-rt/pmsmctl.rs".into(),
                    executable: "/t/release/pmsmctl".into(),
                },
            ]
        );
    }

    #[test]
    fn a_malformed_artifact_is_an_error_not_a_skip() {
        let message = r#"{"reason":"compiler-artifact","target":{"name":"x"},"profile":{"test":true},"executable":"/t/x"}"#;
        let error = executables(message).expect_err("no target.kind");
        assert!(format!("{error:#}").contains("no target.kind"), "{error:#}");
    }

    #[test]
    fn no_messages_no_executables() {
        assert_eq!(executables("").expect("empty"), []);
    }

    #[test]
    fn gate_detection() {
        let vcan = ["vcan".to_string()];
        let gated = [
            "#![cfg(feature = \"vcan\")]\nuse x;",
            "//! docs\n  #![cfg(feature=\"vcan\")]\n",
            "#![cfg(all(target_os = \"linux\", feature = \"vcan\"))]",
            "#![cfg(any(feature = \"other\", feature = \"vcan\"))]",
        ];
        for source in gated {
            assert!(is_gated(source, &vcan), "{source:?}");
        }
        let not_gated = [
            "use x;\n#[cfg(feature = \"vcan\")]\nfn f() {}", // an outer attribute
            "// #![cfg(feature = \"vcan\")]",                // a comment
            "#![cfg(feature = \"vcan-fd\")]",                // another feature
            "#![cfg(feature = \"xvcan\")]",                  // another feature
            "#![cfg(not(feature_x = 1))]\n#![allow(dead_code)]", // no feature at all
            "",
        ];
        for source in not_gated {
            assert!(!is_gated(source, &vcan), "{source:?}");
        }
        let two = ["fd".to_string(), "vcan".to_string()];
        assert!(is_gated("#![cfg(feature = \"vcan\")]", &two));
        assert!(is_gated("#![cfg(feature = \"fd\")]", &two));
    }
}
