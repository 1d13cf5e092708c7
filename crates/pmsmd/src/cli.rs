//! The command line: every configuration key as a flag (the common ones by
//! name, any key with `--set KEY=VALUE`), over the file given by
//! `--config`.

use crate::config::{Config, ConfigError, DriveMode, InjectSpec, Pace};
use clap::Parser;
use pmsm_control::ControllerKind;
use std::path::PathBuf;

/// pmsmd: the pmsm-hil service. Runs the 20 kHz loop against the embedded
/// emulated drive (`--sim`, the default) or a drive on SocketCAN
/// (`--can IFACE`), and serves the control socket (`pmsmctl` is its
/// client). Logs go to stderr, filtered by RUST_LOG (default `info`).
#[derive(Debug, Parser, Default)]
#[command(name = "pmsmd", version)]
pub struct Cli {
    /// TOML configuration file (keys: docs/service.md); flags override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// The embedded emulated drive, served on the loop's thread (default).
    #[arg(long, conflicts_with = "can")]
    pub sim: bool,
    /// A drive on this SocketCAN interface (free-running).
    #[arg(long, value_name = "IFACE")]
    pub can: Option<String>,
    /// Simulation pace: simulated seconds per wall second, or `max`.
    #[arg(long, value_name = "X|max")]
    pub pace: Option<Pace>,
    /// Start even if the loop's traffic does not fit the bus's bit rate.
    #[arg(long)]
    pub allow_overload: bool,
    /// Periods from a sample to its vector: 1 or 2 (default: 1 with the
    /// embedded drive, 2 over CAN).
    #[arg(long, value_name = "1|2", value_parser = clap::value_parser!(u8).range(1..=2))]
    pub actuation_delay: Option<u8>,
    /// Frame faults on every frame the embedded drive sends (`--sim`
    /// only; `drive.inject`): a fault spec, e.g. `drop=0.01,seed=7`
    /// (keys: docs/faults.md).
    #[arg(long, value_name = "SPEC")]
    pub inject: Option<InjectSpec>,
    /// The drive's CAN node id (1..=15).
    #[arg(long, value_name = "N")]
    pub node: Option<u8>,
    /// Control socket path.
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// Speed controller at start: pi, p-eso, ftc-ftdo, ftc-ftdo-plus.
    #[arg(long, value_name = "NAME")]
    pub controller: Option<ControllerKind>,
    /// Largest |speed set-point| accepted, rpm.
    #[arg(long, value_name = "RPM")]
    pub max_speed_rpm: Option<f64>,
    /// Torque-reference limit of the speed controllers, N m.
    #[arg(long, value_name = "NM")]
    pub max_torque_nm: Option<f64>,
    /// Largest |load torque| accepted, N m.
    #[arg(long, value_name = "NM")]
    pub max_load_nm: Option<f64>,
    /// Default (and largest) speed ramp, rpm/s.
    #[arg(long, value_name = "RPM_S")]
    pub accel_rpm_s: Option<f64>,
    /// Quick-stop deceleration, rpm/s.
    #[arg(long, value_name = "RPM_S")]
    pub quick_stop_decel_rpm_s: Option<f64>,
    /// SCHED_FIFO priority of the loop thread (1..=99).
    #[arg(long, value_name = "P")]
    pub rt_priority: Option<u8>,
    /// Pin the loop thread to this CPU (tokio keeps off it).
    #[arg(long, value_name = "CPU")]
    pub rt_cpu: Option<usize>,
    /// Do not mlockall.
    #[arg(long)]
    pub no_mlock: bool,
    /// Refuse to start without SCHED_FIFO, the affinity and mlockall.
    #[arg(long)]
    pub require_realtime: bool,
    /// Highest telemetry subscription rate, Hz.
    #[arg(long, value_name = "HZ")]
    pub telemetry_max_rate_hz: Option<f64>,
    /// Write a flight-recorder dump into DIR whenever the loop enters
    /// Fault (`flight_recorder.fault_dump_dir`).
    #[arg(long, value_name = "DIR")]
    pub fault_dump_dir: Option<PathBuf>,
    /// Any configuration key, e.g. `--set gains.pi.kp=40` (TOML value).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl Cli {
    /// The configuration these arguments give: the file (or the
    /// defaults), then `--set`, then the named flags; validated.
    pub fn config(&self) -> Result<Config, ConfigError> {
        let (text, source) = match &self.config {
            Some(path) => (
                std::fs::read_to_string(path)
                    .map_err(|e| ConfigError(format!("config file {}: {e}", path.display())))?,
                path.display().to_string(),
            ),
            None => (String::new(), "defaults".to_string()),
        };
        let mut c = if self.set.is_empty() {
            Config::from_toml(&text, &source)?
        } else {
            let mut table: toml::Table = toml::from_str(&text)
                .map_err(|e| ConfigError(format!("{source}: {}", e.message().trim())))?;
            for s in &self.set {
                apply_set(&mut table, s)?;
            }
            let merged = toml::to_string(&table).map_err(|e| ConfigError(format!("--set: {e}")))?;
            Config::from_toml(&merged, &format!("{source} with --set"))?
        };
        self.apply_flags(&mut c);
        c.validate()?;
        Ok(c)
    }

    fn apply_flags(&self, c: &mut Config) {
        if self.sim {
            c.drive.mode = DriveMode::Sim;
        }
        if let Some(i) = &self.can {
            c.drive.mode = DriveMode::Can;
            c.drive.interface = Some(i.clone());
        }
        if let Some(p) = self.pace {
            c.drive.pace = p;
        }
        if self.allow_overload {
            c.drive.allow_overload = true;
        }
        if let Some(n) = self.actuation_delay {
            c.drive.actuation_delay = Some(n);
        }
        if let Some(n) = self.node {
            c.drive.node = n;
        }
        if let Some(spec) = self.inject {
            c.drive.inject = Some(spec);
        }
        if let Some(p) = &self.socket {
            c.socket.path = Some(p.clone());
        }
        if let Some(d) = &self.fault_dump_dir {
            c.flight_recorder.fault_dump_dir = Some(d.clone());
        }
        if let Some(k) = self.controller {
            c.controller.name = k;
        }
        let l = &mut c.limits;
        for (flag, key) in [
            (self.max_speed_rpm, &mut l.max_speed_rpm),
            (self.max_torque_nm, &mut l.max_torque_nm),
            (self.max_load_nm, &mut l.max_load_nm),
            (self.accel_rpm_s, &mut l.accel_rpm_s),
            (self.quick_stop_decel_rpm_s, &mut l.quick_stop_decel_rpm_s),
            (self.telemetry_max_rate_hz, &mut c.telemetry.max_rate_hz),
        ] {
            if let Some(v) = flag {
                *key = v;
            }
        }
        if let Some(p) = self.rt_priority {
            c.realtime.priority = p;
        }
        if let Some(cpu) = self.rt_cpu {
            c.realtime.cpu = Some(cpu);
        }
        if self.no_mlock {
            c.realtime.lock_memory = false;
        }
        if self.require_realtime {
            c.realtime.require = true;
        }
    }
}

/// `a.b.c=value`: value read as TOML (a bare word is a string).
fn apply_set(table: &mut toml::Table, assignment: &str) -> Result<(), ConfigError> {
    let Some((key, value)) = assignment.split_once('=') else {
        return Err(ConfigError(format!(
            "--set {assignment:?}: expected KEY=VALUE"
        )));
    };
    let key = key.trim();
    let parsed: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(value.into())),
        Err(_) => toml::Value::String(value.trim().to_string()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(ConfigError(format!("--set {assignment:?}: empty key part")));
    }
    let (last, path) = parts
        .split_last()
        .ok_or_else(|| ConfigError(format!("--set {assignment:?}: empty key")))?;
    let mut t = table;
    for p in path {
        let entry = t
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = entry.as_table_mut().ok_or_else(|| {
            ConfigError(format!(
                "--set {assignment:?}: config key {p} is not a table"
            ))
        })?;
    }
    t.insert(last.to_string(), parsed);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cli(args: &[&str]) -> Cli {
        let mut v = vec!["pmsmd"];
        v.extend_from_slice(args);
        Cli::try_parse_from(v).unwrap()
    }

    #[test]
    fn flags_and_set_reach_the_config() {
        let c = cli(&[
            "--pace",
            "max",
            "--controller",
            "pi",
            "--set",
            "gains.pi.kp=40",
            "--set",
            "limits.max_speed_rpm=2000",
        ])
        .config()
        .unwrap();
        assert_eq!(c.drive.pace, Pace::Max);
        assert_eq!(c.controller.name, ControllerKind::Pi);
        assert_eq!(c.gains.pi.kp, 40.0);
        assert_eq!(c.limits.max_speed_rpm, 2000.0);
        let c = cli(&["--can", "vcan0"]).config().unwrap();
        assert_eq!(c.drive.mode, DriveMode::Can);
    }

    #[test]
    fn a_bad_set_names_its_key() {
        let e = cli(&["--set", "gains.pi.kq=1"]).config().unwrap_err();
        assert!(e.0.contains("gains.pi.kq"), "{e}");
        let e = cli(&["--set", "limits.max_speed_rpm=-5"])
            .config()
            .unwrap_err();
        assert!(e.0.contains("limits.max_speed_rpm"), "{e}");
        assert!(Cli::try_parse_from(["pmsmd", "--pace", "0"]).is_err());
    }

    #[test]
    fn inject_reaches_the_config_and_needs_the_embedded_drive() {
        let c = cli(&["--inject", "drop=0.01,seed=7"]).config().unwrap();
        let spec = c.drive.inject.expect("the spec").0;
        assert_eq!((spec.drop_probability, spec.seed), (0.01, 7));
        let e = cli(&["--can", "vcan0", "--inject", "drop=0.01"])
            .config()
            .unwrap_err();
        assert!(e.0.contains("config key drive.inject"), "{e}");
        assert!(e.0.contains("needs the embedded drive"), "{e}");
        let e = Cli::try_parse_from(["pmsmd", "--inject", "drop=2"]).unwrap_err();
        assert!(
            e.to_string().contains("probability 2 is outside [0, 1]"),
            "{e}"
        );
        // The file's key, and its text form written back.
        let c = Config::from_toml("[drive]\ninject = \"flood=2, seed=3\"\n", "t").unwrap();
        assert!(
            c.to_toml().contains("inject = \"flood=2,seed=3\""),
            "{}",
            c.to_toml()
        );
        assert_eq!(Config::from_toml(&c.to_toml(), "again").unwrap(), c);
        let e = Config::from_toml("[drive]\ninject = \"loss=1\"\n", "t").unwrap_err();
        assert!(e.0.contains("unknown key `loss`"), "{e}");
    }
}
