//! What the guest reported on its console, and the summary the host prints.
//!
//! The guest's `/init` (`hil/vm/init.sh`) prints marker lines `@@PMSM-VM ...` on ttyS0.
//! The host counts only what it sees there: an entry without its `END` line failed. The
//! last line of every summary is `vm: N passed, M failed`; `scripts/test.sh` reads it.

/// The prefix of the guest's protocol lines.
pub const MARKER: &str = "@@PMSM-VM";

/// The guest kernel's panic, if the console shows one: its `Kernel panic` line with the
/// instruction it died at (the last `RIP:` line before it), timestamps removed. Nothing of
/// the project runs in the guest kernel, so a panic is the emulator's or that kernel's
/// failure, which voids the boot rather than judging the tests.
pub fn kernel_panic(console: &str) -> Option<String> {
    let lines: Vec<&str> = console.lines().collect();
    let at = lines
        .iter()
        .position(|l| l.contains("Kernel panic - not syncing"))?;
    let text = |line: &str| {
        let line = line.trim_end_matches('\r');
        match line.find("] ") {
            Some(end) if line.trim_start().starts_with('[') => line[end + 2..].to_string(),
            _ => line.trim().to_string(),
        }
    };
    let rip = lines[..at]
        .iter()
        .rev()
        .find(|l| l.contains("RIP: 0010:"))
        .map(|l| format!(" at {}", text(l)));
    Some(format!("{}{}", text(lines[at]), rip.unwrap_or_default()))
}

/// The marker lines of a console log, each from its marker to the end of its line (a
/// kernel message may share the line), carriage returns removed.
pub struct Markers(Vec<String>);

impl Markers {
    pub fn from_console(console: &str) -> Markers {
        let tails = console
            .lines()
            .filter_map(|line| line.find(MARKER).map(|at| line[at..].replace('\r', "")))
            .collect();
        Markers(tails)
    }

    /// The rest of the first marker line of this kind (`"SETUP-FAILED"`, ...).
    fn first(&self, kind: &str) -> Option<&str> {
        self.0.iter().find_map(|line| rest_of(line, kind))
    }

    /// The rest of the last marker line of this kind.
    fn last(&self, kind: &str) -> Option<&str> {
        self.0.iter().rev().find_map(|line| rest_of(line, kind))
    }

    /// What went wrong in the guest as a whole.
    pub fn guest_problems(&self) -> Vec<String> {
        let mut problems = Vec::new();
        if let Some(why) = self.first("SETUP-FAILED") {
            problems.push(format!("guest setup failed: {why}"));
        }
        if self.first("SUITE-DONE").is_none() {
            problems.push("the guest never reported the end of the suite".into());
        }
        problems
    }

    /// The end of one guest entry, if the guest reported it.
    pub fn entry_end(&self, name: &str) -> Option<EntryEnd> {
        let fields = self.last(&format!("END {name}"))?;
        let rc = field(fields, "rc")?;
        Some(EntryEnd {
            rc: rc.parse().ok(),
            secs: field(fields, "secs").unwrap_or("?").to_string(),
        })
    }

    /// `OUTPUT bytes=<n> md5=<hex>`: the size and checksum of the guest's files on ttyS1.
    pub fn output(&self) -> Option<OutputMarker> {
        let fields = self.last("OUTPUT")?;
        Some(OutputMarker {
            bytes: field(fields, "bytes")?.parse().ok()?,
            md5: field(fields, "md5")?.to_string(),
        })
    }

    /// The guest's uptime at power-off, as it printed it.
    pub fn uptime(&self) -> Option<&str> {
        field(self.last("POWEROFF")?, "uptime")
    }
}

/// `line` is `@@PMSM-VM <kind> <rest>` (or just `@@PMSM-VM <kind>`): the rest.
fn rest_of<'a>(line: &'a str, kind: &str) -> Option<&'a str> {
    let rest = line
        .strip_prefix(MARKER)?
        .strip_prefix(' ')?
        .strip_prefix(kind)?;
    if rest.is_empty() {
        return Some(rest);
    }
    rest.strip_prefix(' ')
}

/// The value of `key=value` among space-separated words.
fn field<'a>(words: &'a str, key: &str) -> Option<&'a str> {
    words
        .split_whitespace()
        .find_map(|word| word.strip_prefix(key)?.strip_prefix('='))
}

/// `@@PMSM-VM END <name> rc=<n> secs=<s>`.
#[derive(Debug, PartialEq, Eq)]
pub struct EntryEnd {
    /// `None` if the guest printed something that is not an exit code.
    pub rc: Option<u32>,
    pub secs: String,
}

#[derive(Debug, PartialEq, Eq)]
pub struct OutputMarker {
    pub bytes: usize,
    pub md5: String,
}

/// The libtest results an entry printed between its BEGIN and END lines: (passed, failed)
/// summed over its `test result:` lines, `None` if it printed none (a script).
pub fn test_cases(console: &str, name: &str) -> Option<(u64, u64)> {
    let begin = format!("{MARKER} BEGIN {name}");
    let end = format!("{MARKER} END {name} rc=");
    let mut inside = false;
    let mut totals = None;
    for line in console.lines() {
        let line = line.replace('\r', "");
        if line.find(&begin).is_some_and(|at| line[at..] == begin) {
            inside = true;
            continue;
        }
        if line.contains(&end) {
            inside = false;
        }
        if inside && line.starts_with("test result:") {
            let (passed, failed) = totals.get_or_insert((0, 0));
            let words: Vec<&str> = line.split_whitespace().collect();
            for pair in words.windows(2) {
                let Ok(count) = pair[0].parse::<u64>() else {
                    continue;
                };
                if pair[1].starts_with("passed;") {
                    *passed += count;
                } else if pair[1].starts_with("failed;") {
                    *failed += count;
                }
            }
        }
    }
    totals
}

/// The line that ends every summary; `scripts/test.sh` greps for it.
pub fn count_line(passed: u32, failed: u32) -> String {
    format!("vm: {passed} passed, {failed} failed")
}

/// The outcome of one suite: one line per entry and host check, and what went wrong
/// besides.
#[derive(Debug, Default)]
pub struct Summary {
    passed: u32,
    failed: u32,
    lines: Vec<String>,
    problems: Vec<String>,
}

impl Summary {
    pub fn pass(&mut self, what: String) {
        self.passed += 1;
        self.lines.push(format!("pass  {what}"));
    }

    pub fn fail(&mut self, what: String) {
        self.failed += 1;
        self.lines.push(format!("FAIL  {what}"));
    }

    pub fn problem(&mut self, problem: String) {
        self.problems.push(problem);
    }

    /// One guest entry, judged by its END line.
    pub fn entry(&mut self, name: &str, end: Option<EntryEnd>, cases: Option<(u64, u64)>) {
        let Some(end) = end else {
            self.fail(format!("{name} (did not finish)"));
            return;
        };
        let cases = match cases {
            Some((passed, failed)) => format!(", {passed} of {} tests passed", passed + failed),
            None => String::new(),
        };
        match end.rc {
            Some(0) => self.pass(format!("{name} ({}s{cases})", end.secs)),
            Some(rc) => self.fail(format!("{name} (exit {rc}, {}s{cases})", end.secs)),
            None => self.fail(format!("{name} (exit ?, {}s{cases})", end.secs)),
        }
    }

    pub fn passed(&self) -> u32 {
        self.passed
    }

    /// Failed entries; a broken run with every entry accounted for still failed once.
    pub fn failed(&self) -> u32 {
        if self.failed == 0 && !self.problems.is_empty() {
            1
        } else {
            self.failed
        }
    }

    /// The summary block under `heading`, ending in the count line.
    pub fn render(&self, heading: &str) -> String {
        let mut text = format!("\n{heading}\n");
        for line in &self.lines {
            text += &format!("  {line}\n");
        }
        for problem in &self.problems {
            text += &format!("  PROBLEM: {problem}\n");
        }
        text + &count_line(self.passed(), self.failed())
    }
}

/// The counts of several suites, one VM each.
#[derive(Debug, Default)]
pub struct Totals {
    passed: u32,
    failed: u32,
    lines: Vec<String>,
}

impl Totals {
    pub fn add(&mut self, suite_name: &str, passed: u32, failed: u32) {
        self.passed += passed;
        self.failed += failed;
        let exit = u8::from(failed > 0);
        self.lines.push(format!(
            "{suite_name}: {} (exit {exit})",
            count_line(passed, failed)
        ));
    }

    pub fn failed(&self) -> u32 {
        self.failed
    }

    pub fn render(&self) -> String {
        let mut text = String::from("\n=== vcan VM suites\n");
        for line in &self.lines {
            text += &format!("  {line}\n");
        }
        text + &count_line(self.passed, self.failed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kernel_panic_is_found_with_where_it_died() {
        let console = "[   15.259887] double fault: 0000 [#1] PREEMPT SMP NOPTI\r\n\
             [   15.259903] RIP: 0010:__kmem_cache_alloc_node+0x14d/0x2a0\r\n\
             [   15.260352] RIP: 0033:0x7f432530d350\r\n\
             [   15.260717] Kernel panic - not syncing: Fatal exception in interrupt\r\n";
        assert_eq!(
            kernel_panic(console).as_deref(),
            Some(
                "Kernel panic - not syncing: Fatal exception in interrupt at \
                 RIP: 0010:__kmem_cache_alloc_node+0x14d/0x2a0"
            )
        );
        assert_eq!(
            kernel_panic("@@PMSM-VM SUITE-DONE passed=1 failed=0\n"),
            None
        );
    }

    /// A console log as the guest writes it: CRLF line ends, kernel noise between.
    const CONSOLE: &str = "\
[    0.000000] Linux version 6.1.0\r\n\
@@PMSM-VM BOOT kernel=6.1.0-58-amd64 uptime=1.20 cpus=2\r\n\
@@PMSM-VM BEGIN vcan-selftest\r\n\
vcan-selftest: PASS\r\n\
@@PMSM-VM END vcan-selftest rc=0 secs=3.41\r\n\
@@PMSM-VM BEGIN pmsm-bus.vcan_bus\r\n\
running 3 tests\r\n\
test result: ok. 3 passed; 0 failed; 0 ignored; 0 measured; 0 filtered out; finished in 0.20s\r\n\
@@PMSM-VM END pmsm-bus.vcan_bus rc=0 secs=1.02\r\n\
@@PMSM-VM BEGIN pmsm-rt.vcan_loop\r\n\
test result: FAILED. 4 passed; 1 failed; 0 ignored; 0 measured; 0 filtered out; finished in 9.00s\r\n\
test result: ok. 2 passed; 0 failed; 0 ignored; 0 measured; 0 filtered out; finished in 1.00s\r\n\
[   12.5] random: crng init done@@PMSM-VM END pmsm-rt.vcan_loop rc=101 secs=10.50\r\n\
@@PMSM-VM BEGIN hung\r\n\
@@PMSM-VM SUITE-DONE passed=2 failed=1\r\n\
@@PMSM-VM OUTPUT bytes=2048 md5=0123456789abcdef0123456789abcdef\r\n\
@@PMSM-VM POWEROFF uptime=15.02 3.90\r\n";

    #[test]
    fn entries_by_their_end_lines() {
        let markers = Markers::from_console(CONSOLE);
        assert_eq!(
            markers.entry_end("vcan-selftest"),
            Some(EntryEnd {
                rc: Some(0),
                secs: "3.41".into()
            })
        );
        // A marker after kernel noise on the same line still counts.
        assert_eq!(
            markers.entry_end("pmsm-rt.vcan_loop"),
            Some(EntryEnd {
                rc: Some(101),
                secs: "10.50".into()
            })
        );
        assert_eq!(markers.entry_end("hung"), None);
        // A name that is a prefix of another is not that other.
        assert_eq!(markers.entry_end("pmsm-rt"), None);
        assert!(markers.guest_problems().is_empty());
        assert_eq!(
            markers.output(),
            Some(OutputMarker {
                bytes: 2048,
                md5: "0123456789abcdef0123456789abcdef".into()
            })
        );
        assert_eq!(markers.uptime(), Some("15.02"));
    }

    #[test]
    fn test_cases_are_summed_between_begin_and_end() {
        assert_eq!(test_cases(CONSOLE, "pmsm-bus.vcan_bus"), Some((3, 0)));
        assert_eq!(test_cases(CONSOLE, "pmsm-rt.vcan_loop"), Some((6, 1)));
        assert_eq!(test_cases(CONSOLE, "vcan-selftest"), None);
        assert_eq!(test_cases(CONSOLE, "pmsm-bus"), None);
    }

    #[test]
    fn the_summary_of_a_run() {
        let markers = Markers::from_console(CONSOLE);
        let mut summary = Summary::default();
        for name in [
            "vcan-selftest",
            "pmsm-bus.vcan_bus",
            "pmsm-rt.vcan_loop",
            "hung",
        ] {
            summary.entry(name, markers.entry_end(name), test_cases(CONSOLE, name));
        }
        summary.pass("host:check-vcan-selftest".into());
        assert_eq!((summary.passed(), summary.failed()), (3, 2));
        assert_eq!(
            summary.render("=== vcan VM summary"),
            "\n=== vcan VM summary\n\
             \x20 pass  vcan-selftest (3.41s)\n\
             \x20 pass  pmsm-bus.vcan_bus (1.02s, 3 of 3 tests passed)\n\
             \x20 FAIL  pmsm-rt.vcan_loop (exit 101, 10.50s, 6 of 7 tests passed)\n\
             \x20 FAIL  hung (did not finish)\n\
             \x20 pass  host:check-vcan-selftest\n\
             vm: 3 passed, 2 failed"
        );
    }

    #[test]
    fn a_broken_run_fails_even_with_every_entry_passed() {
        let console = "@@PMSM-VM BEGIN a\n@@PMSM-VM END a rc=0 secs=1.00\n";
        let markers = Markers::from_console(console);
        let mut summary = Summary::default();
        summary.entry("a", markers.entry_end("a"), None);
        for problem in markers.guest_problems() {
            summary.problem(problem);
        }
        assert_eq!((summary.passed(), summary.failed()), (1, 1));
        assert!(summary.render("h").ends_with(
            "  PROBLEM: the guest never reported the end of the suite\nvm: 1 passed, 1 failed"
        ));
        assert_eq!(markers.output(), None);
        assert_eq!(markers.uptime(), None);
    }

    #[test]
    fn setup_failure_is_reported_with_its_reason() {
        let markers = Markers::from_console(
            "@@PMSM-VM BOOT x\n@@PMSM-VM SETUP-FAILED insmod can_raw\n@@PMSM-VM POWEROFF uptime=2.00 1.00\n",
        );
        assert_eq!(
            markers.guest_problems(),
            [
                "guest setup failed: insmod can_raw",
                "the guest never reported the end of the suite"
            ]
        );
    }

    #[test]
    fn a_garbled_end_line_is_a_failure() {
        let markers = Markers::from_console("@@PMSM-VM END a rc=x\n@@PMSM-VM END b secs=1\n");
        let mut summary = Summary::default();
        summary.entry("a", markers.entry_end("a"), None);
        summary.entry("b", markers.entry_end("b"), None);
        assert_eq!(summary.failed(), 2);
        assert!(summary.render("h").contains("FAIL  a (exit ?, ?s)"));
        assert!(summary.render("h").contains("FAIL  b (did not finish)"));
    }

    #[test]
    fn totals_over_suites() {
        let mut totals = Totals::default();
        totals.add("suite", 5, 0);
        totals.add("suite-icount", 0, 1);
        assert_eq!(totals.failed(), 1);
        assert_eq!(
            totals.render(),
            "\n=== vcan VM suites\n\
             \x20 suite: vm: 5 passed, 0 failed (exit 0)\n\
             \x20 suite-icount: vm: 0 passed, 1 failed (exit 1)\n\
             vm: 5 passed, 1 failed"
        );
    }
}
