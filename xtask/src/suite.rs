//! The suite language of `hil/vm/suite*.txt`: one entry a line, `#` starts a comment.
//!
//! The format is documented at the top of `hil/vm/suite.txt`. [`Suite::parse`] turns a
//! file into typed entries and settings, or an error naming the line; it touches no files,
//! so [`Suite::check_files`] checks the paths against the repository separately.

use std::fmt;
use std::path::Path;

/// One suite file, parsed.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Suite {
    /// The `test`, `bin`, `script`, `file` and `host` lines, in file order.
    pub entries: Vec<Entry>,
    /// The `vm` lines (a later setting wins).
    pub vm: VmSettings,
    /// The `env` lines, exported in the guest in this order.
    pub env: Vec<GuestVar>,
}

/// A line that puts something into the guest or runs something.
#[derive(Debug, PartialEq, Eq)]
pub struct Entry {
    /// 1-based line number in the suite file.
    pub line: usize,
    pub kind: EntryKind,
}

#[derive(Debug, PartialEq, Eq)]
pub enum EntryKind {
    /// `test <package> <features> [-- <args>]`: the package's test files gated by one of
    /// the features run in the guest, one entry each.
    Test {
        package: String,
        features: Vec<String>,
        args: Vec<String>,
    },
    /// `bin <package> [<features>]`: the package's binaries on the guest's PATH.
    Bin {
        package: String,
        features: Vec<String>,
    },
    /// `script <path> [<args>]`: a busybox sh script run in the guest.
    Script { path: String, args: Vec<String> },
    /// `file <path>`: data copied to `/payload/share/<basename>`.
    File { path: String },
    /// `host <path> [<args>]`: a check run on the host after the VM.
    Host { path: String, args: Vec<String> },
}

/// How the suite's VM boots (`vm cpus=<n> icount=<arg>`); `None` means the default.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct VmSettings {
    pub cpus: Option<u32>,
    pub icount: Option<String>,
}

/// `env NAME=value`.
#[derive(Debug, PartialEq, Eq)]
pub struct GuestVar {
    pub name: String,
    pub value: String,
}

/// A suite file that cannot be run, with the line at fault (if one is).
#[derive(Debug, PartialEq, Eq)]
pub struct SuiteError {
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for SuiteError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "line {line}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

impl std::error::Error for SuiteError {}

impl Suite {
    /// Parses a suite file's text.
    pub fn parse(text: &str) -> Result<Suite, SuiteError> {
        let mut suite = Suite::default();
        for (index, raw) in text.lines().enumerate() {
            let line = index + 1;
            let code = raw.split('#').next().unwrap_or_default();
            let words: Vec<&str> = code.split_whitespace().collect();
            let Some((&kind, rest)) = words.split_first() else {
                continue;
            };
            let fail = |message: String| SuiteError {
                line: Some(line),
                message,
            };
            match kind {
                "vm" => parse_vm(rest, &mut suite.vm).map_err(fail)?,
                "env" => suite.env.push(parse_env(rest).map_err(fail)?),
                _ => {
                    let kind = parse_entry(kind, rest).map_err(fail)?;
                    suite.entries.push(Entry { line, kind });
                }
            }
        }
        let runs_in_guest = suite.entries.iter().any(|entry| {
            matches!(
                entry.kind,
                EntryKind::Test { .. } | EntryKind::Script { .. }
            )
        });
        if !runs_in_guest {
            return Err(SuiteError {
                line: None,
                message: "no guest entries (no 'test' or 'script' line)".into(),
            });
        }
        Ok(suite)
    }

    /// Checks that every path the suite names is a file of the repository.
    pub fn check_files(&self, repo: &Path) -> Result<(), SuiteError> {
        for entry in &self.entries {
            let path = match &entry.kind {
                EntryKind::Script { path, .. }
                | EntryKind::File { path }
                | EntryKind::Host { path, .. } => path,
                EntryKind::Test { .. } | EntryKind::Bin { .. } => continue,
            };
            if !repo.join(path).is_file() {
                return Err(SuiteError {
                    line: Some(entry.line),
                    message: format!("no file '{path}' in the repository"),
                });
            }
        }
        Ok(())
    }
}

fn parse_entry(kind: &str, words: &[&str]) -> Result<EntryKind, String> {
    match kind {
        "test" => {
            let [package, features, rest @ ..] = words else {
                return Err(
                    "'test' needs a package and features: test <package> <features> [-- <args>]"
                        .into(),
                );
            };
            let package = package_name(package)?;
            let features = feature_list(features)?;
            let args = match rest {
                [] => Vec::new(),
                ["--", args @ ..] => checked_args(args)?,
                _ => return Err("test arguments go after '--'".into()),
            };
            Ok(EntryKind::Test {
                package,
                features,
                args,
            })
        }
        "bin" => match words {
            [package] => Ok(EntryKind::Bin {
                package: package_name(package)?,
                features: Vec::new(),
            }),
            [package, features] => Ok(EntryKind::Bin {
                package: package_name(package)?,
                // "-" keeps a placeholder column readable: no features.
                features: if *features == "-" {
                    Vec::new()
                } else {
                    feature_list(features)?
                },
            }),
            _ => Err(
                "'bin' takes a package and optional features: bin <package> [<features>]".into(),
            ),
        },
        "script" | "host" => {
            let [path, args @ ..] = words else {
                return Err(format!("'{kind}' needs a path: {kind} <path> [<args>]"));
            };
            let path = repo_path(path)?;
            let args = checked_args(args)?;
            Ok(if kind == "script" {
                EntryKind::Script { path, args }
            } else {
                EntryKind::Host { path, args }
            })
        }
        "file" => match words {
            [path] => Ok(EntryKind::File {
                path: repo_path(path)?,
            }),
            _ => Err("'file' takes one path: file <path>".into()),
        },
        _ => Err(format!("unknown entry kind '{kind}'")),
    }
}

fn parse_vm(words: &[&str], vm: &mut VmSettings) -> Result<(), String> {
    if words.is_empty() {
        return Err("'vm' takes key=value words: vm [cpus=<n>] [icount=<arg>]".into());
    }
    for word in words {
        let Some((key, value)) = word.split_once('=').filter(|(_, v)| !v.is_empty()) else {
            return Err(format!("'vm' takes key=value words, not '{word}'"));
        };
        match key {
            "cpus" => vm.cpus = Some(positive(value).ok_or("vm cpus must be a positive integer")?),
            "icount" => vm.icount = Some(value.to_string()),
            _ => return Err(format!("unknown vm setting '{key}'")),
        }
    }
    Ok(())
}

fn parse_env(words: &[&str]) -> Result<GuestVar, String> {
    let usage = "'env' takes one NAME=value (no spaces or quotes)";
    let [word] = words else {
        return Err(usage.into());
    };
    let Some((name, value)) = word.split_once('=') else {
        return Err(usage.into());
    };
    let mut chars = name.chars();
    let name_ok = chars.next().is_some_and(|c| c.is_ascii_uppercase())
        && chars.all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_');
    if !name_ok || has_quote(value) {
        return Err(usage.into());
    }
    Ok(GuestVar {
        name: name.to_string(),
        value: value.to_string(),
    })
}

/// A positive decimal integer without sign or leading zero (as the suite and the
/// environment write counts).
pub fn positive(text: &str) -> Option<u32> {
    let digits_only = !text.is_empty() && text.bytes().all(|b| b.is_ascii_digit());
    if !digits_only || text.starts_with('0') {
        return None;
    }
    text.parse().ok()
}

fn package_name(word: &str) -> Result<String, String> {
    if word.starts_with('-') {
        return Err(format!("'{word}' is not a package name"));
    }
    Ok(word.to_string())
}

fn feature_list(word: &str) -> Result<Vec<String>, String> {
    let features: Vec<String> = word.split(',').map(str::to_string).collect();
    if features.iter().any(|f| f.is_empty() || f.starts_with('-')) {
        return Err(format!("'{word}' is not a comma-separated feature list"));
    }
    Ok(features)
}

fn repo_path(word: &str) -> Result<String, String> {
    if word.starts_with('/') {
        return Err(format!(
            "'{word}': paths are relative to the repository root"
        ));
    }
    Ok(word.to_string())
}

/// The guest splits arguments at spaces (busybox sh `$args`): a quote would not group.
fn checked_args(words: &[&str]) -> Result<Vec<String>, String> {
    match words.iter().find(|w| has_quote(w)) {
        Some(word) => Err(format!(
            "arguments are split at spaces in the guest; quotes do not group them: {word}"
        )),
        None => Ok(words.iter().map(|w| w.to_string()).collect()),
    }
}

fn has_quote(text: &str) -> bool {
    text.contains(['\'', '"', '\\'])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_err(text: &str) -> SuiteError {
        Suite::parse(text).expect_err("the suite must be rejected")
    }

    fn strings(words: &[&str]) -> Vec<String> {
        words.iter().map(|w| w.to_string()).collect()
    }

    #[test]
    fn parses_every_kind_of_line_in_order() {
        let suite = Suite::parse(
            "# a comment\n\
             \n\
             script hil/vm/a.sh x y   # trailing comment\n\
             host hil/vm/check.sh\n\
             test pmsm-bus vcan\n\
             test pmsm-rt vcan,fd -- --nocapture --test-threads=1\n\
             bin pmsm-emu\n\
             bin pmsmctl - \n\
             bin pmsm-x extra\n\
             file docs/x.dbc\n\
             vm cpus=1 icount=shift=0,sleep=off\n\
             env PMSM_REQUIRE_CONTROL=1\n\
             env EMPTY=\n",
        )
        .expect("valid suite");
        let kinds: Vec<(usize, &EntryKind)> =
            suite.entries.iter().map(|e| (e.line, &e.kind)).collect();
        assert_eq!(
            kinds,
            [
                (
                    3,
                    &EntryKind::Script {
                        path: "hil/vm/a.sh".into(),
                        args: strings(&["x", "y"])
                    }
                ),
                (
                    4,
                    &EntryKind::Host {
                        path: "hil/vm/check.sh".into(),
                        args: vec![]
                    }
                ),
                (
                    5,
                    &EntryKind::Test {
                        package: "pmsm-bus".into(),
                        features: strings(&["vcan"]),
                        args: vec![]
                    }
                ),
                (
                    6,
                    &EntryKind::Test {
                        package: "pmsm-rt".into(),
                        features: strings(&["vcan", "fd"]),
                        args: strings(&["--nocapture", "--test-threads=1"])
                    }
                ),
                (
                    7,
                    &EntryKind::Bin {
                        package: "pmsm-emu".into(),
                        features: vec![]
                    }
                ),
                (
                    8,
                    &EntryKind::Bin {
                        package: "pmsmctl".into(),
                        features: vec![]
                    }
                ),
                (
                    9,
                    &EntryKind::Bin {
                        package: "pmsm-x".into(),
                        features: strings(&["extra"])
                    }
                ),
                (
                    10,
                    &EntryKind::File {
                        path: "docs/x.dbc".into()
                    }
                ),
            ]
        );
        assert_eq!(
            suite.vm,
            VmSettings {
                cpus: Some(1),
                icount: Some("shift=0,sleep=off".into())
            }
        );
        assert_eq!(
            suite.env,
            [
                GuestVar {
                    name: "PMSM_REQUIRE_CONTROL".into(),
                    value: "1".into()
                },
                GuestVar {
                    name: "EMPTY".into(),
                    value: String::new()
                },
            ]
        );
    }

    #[test]
    fn the_repository_suites_parse() {
        let vm_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../hil/vm");
        for name in ["suite.txt", "suite-icount.txt", "suite-soak.txt"] {
            let text = std::fs::read_to_string(vm_dir.join(name)).expect("suite file");
            let suite = Suite::parse(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
            suite
                .check_files(&vm_dir.join("../.."))
                .unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn a_later_vm_setting_wins() {
        let suite = Suite::parse("vm cpus=4\nvm cpus=1\nscript a.sh\n").expect("valid");
        assert_eq!(suite.vm.cpus, Some(1));
        assert_eq!(suite.vm.icount, None);
    }

    #[test]
    fn errors_name_the_line() {
        let cases = [
            (
                "script a.sh\n\nfrobnicate x\n",
                3,
                "unknown entry kind 'frobnicate'",
            ),
            (
                "script a.sh\ntest pmsm-rt\n",
                2,
                "'test' needs a package and features",
            ),
            (
                "test pmsm-rt vcan --nocapture\n",
                1,
                "test arguments go after '--'",
            ),
            (
                "test pmsm-rt -- x\n",
                1,
                "not a comma-separated feature list",
            ),
            (
                "test pmsm-rt vcan,,x\n",
                1,
                "not a comma-separated feature list",
            ),
            ("bin a b c\nscript a.sh\n", 1, "'bin' takes a package"),
            ("bin\n", 1, "'bin' takes a package"),
            ("script\n", 1, "'script' needs a path"),
            ("script /abs/a.sh\n", 1, "relative to the repository root"),
            ("script a.sh 'two words'\n", 1, "quotes do not group"),
            ("file a b\n", 1, "'file' takes one path"),
            ("vm\n", 1, "'vm' takes key=value words"),
            ("vm cpus\n", 1, "not 'cpus'"),
            ("vm cpus=\n", 1, "not 'cpus='"),
            ("vm cpus=0\n", 1, "positive integer"),
            ("vm cpus=-1\n", 1, "positive integer"),
            ("vm cpus=01\n", 1, "positive integer"),
            ("vm memory=512\n", 1, "unknown vm setting 'memory'"),
            ("env lower=1\n", 1, "'env' takes one NAME=value"),
            ("env A=1 B=2\n", 1, "'env' takes one NAME=value"),
            ("env A='x'\n", 1, "'env' takes one NAME=value"),
            ("env 1A=x\n", 1, "'env' takes one NAME=value"),
            ("env NOVALUE\n", 1, "'env' takes one NAME=value"),
        ];
        for (text, line, message) in cases {
            let error = parse_err(text);
            assert_eq!(error.line, Some(line), "{text:?}: {error}");
            assert!(error.message.contains(message), "{text:?}: {error}");
        }
    }

    #[test]
    fn a_suite_without_guest_entries_is_rejected() {
        for text in [
            "",
            "# only a comment\n",
            "bin pmsm-emu\nhost c.sh\nvm cpus=1\n",
        ] {
            let error = parse_err(text);
            assert_eq!(error.line, None);
            assert!(error.message.contains("no guest entries"), "{error}");
        }
    }

    #[test]
    fn missing_files_name_their_line() {
        let suite =
            Suite::parse("test p vcan\nscript Cargo.toml\nhost no/such/check.sh\n").expect("valid");
        let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let error = suite.check_files(&repo).expect_err("missing host check");
        assert_eq!(error.line, Some(3));
        assert_eq!(
            error.to_string(),
            "line 3: no file 'no/such/check.sh' in the repository"
        );
        // A directory is not a file.
        let suite = Suite::parse("script crates\n").expect("valid");
        assert!(suite.check_files(&repo).is_err());
    }

    #[test]
    fn positive_accepts_only_plain_positive_integers() {
        assert_eq!(positive("1"), Some(1));
        assert_eq!(positive("900"), Some(900));
        for bad in [
            "",
            "0",
            "007",
            "+5",
            "-5",
            "1.5",
            "1e3",
            " 5",
            "99999999999",
        ] {
            assert_eq!(positive(bad), None, "{bad:?}");
        }
    }
}
