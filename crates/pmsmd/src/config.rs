//! The daemon's configuration: a TOML file (unknown keys refused), every
//! key also on the command line, and one validation that names the key at
//! fault. `docs/service.md` lists every key with its default and unit.

use pmsm_control::{
    ControllerKind, FtcFtdoConfig, FtcFtdoPlusConfig, PEsoConfig, PiConfig, SpeedGains,
};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// Longest the loop, the fan-out or a subscription waits at one point for
/// a reader at `pace = "max"` before it drops (and counts) what did not
/// fit: a stalled client costs the run this once, never a hang.
pub const TELEMETRY_HOLD: std::time::Duration = std::time::Duration::from_secs(1);

/// Everything `pmsmd` runs from. `Default` is the embedded drive (`sim`)
/// at real-time pace, the paper's FTC+FTDO controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Where the drive is and how the loop is paced.
    pub drive: DriveSection,
    /// The control socket.
    pub socket: SocketSection,
    /// The speed controller at start.
    pub controller: ControllerSection,
    /// Gains of every speed controller (switching at run time uses these).
    pub gains: GainsSection,
    /// Limits the control socket enforces.
    pub limits: LimitsSection,
    /// Scheduling of the real-time thread.
    pub realtime: RealtimeSection,
    /// Telemetry on the socket.
    pub telemetry: TelemetrySection,
    /// The loop's flight recorder and its dumps.
    pub flight_recorder: FlightRecorderSection,
}

/// `sim` (embedded emulated drive, served inline on the loop's thread) or
/// `can` (SocketCAN).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DriveMode {
    /// The embedded emulated drive, lockstep, paced.
    #[default]
    Sim,
    /// A drive on a SocketCAN interface, free-running.
    Can,
}

/// `[drive]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveSection {
    /// `sim` or `can`.
    pub mode: DriveMode,
    /// SocketCAN interface (mode `can`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interface: Option<String>,
    /// Simulated seconds per wall-clock second (mode `sim`), or `"max"`.
    pub pace: Pace,
    /// Start even if the loop's traffic does not fit the bus's bit rate.
    pub allow_overload: bool,
    /// The drive's CAN node id, 1..=15.
    pub node: u8,
    /// Periods from a sample to the vector decided on it: 1 (the paper's
    /// timing: the Feedback must come back within the period) or 2 (the
    /// loop's two-sample pipeline, for round trips longer than a period;
    /// docs/realtime.md). Absent: 1 in `sim`, 2 in `can`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actuation_delay: Option<u8>,
    /// Frame faults on every frame the embedded drive sends (mode `sim`
    /// only): a `pmsm_bus::FaultConfig` spec, e.g. `"drop=0.01,seed=7"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inject: Option<InjectSpec>,
}

/// `drive.inject`: a fault spec, kept as its parsed configuration and
/// written back in its textual form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InjectSpec(pub pmsm_bus::FaultConfig);

impl FromStr for InjectSpec {
    type Err = pmsm_bus::FaultSpecError;
    fn from_str(s: &str) -> Result<InjectSpec, Self::Err> {
        s.parse().map(InjectSpec)
    }
}

impl fmt::Display for InjectSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl Serialize for InjectSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for InjectSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<InjectSpec, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}

impl Default for DriveSection {
    fn default() -> Self {
        DriveSection {
            mode: DriveMode::Sim,
            interface: None,
            pace: Pace::Factor(1.0),
            allow_overload: false,
            node: 1,
            actuation_delay: None,
            inject: None,
        }
    }
}

/// How fast the simulation runs against the wall clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// This many simulated seconds per wall-clock second.
    Factor(f64),
    /// As fast as it computes.
    Max,
}

impl fmt::Display for Pace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Pace::Factor(x) => write!(f, "{x}"),
            Pace::Max => f.write_str("max"),
        }
    }
}

impl FromStr for Pace {
    type Err = String;
    fn from_str(s: &str) -> Result<Pace, String> {
        if s == "max" {
            return Ok(Pace::Max);
        }
        match s.parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(Pace::Factor(x)),
            _ => Err(format!(
                "pace must be a positive number or \"max\", got {s:?}"
            )),
        }
    }
}

impl Serialize for Pace {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Pace::Factor(x) => s.serialize_f64(*x),
            Pace::Max => s.serialize_str("max"),
        }
    }
}

impl<'de> Deserialize<'de> for Pace {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Pace, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Repr {
            Number(f64),
            Word(String),
        }
        let text = match Repr::deserialize(d)? {
            Repr::Number(x) => x.to_string(),
            Repr::Word(w) => w,
        };
        text.parse().map_err(serde::de::Error::custom)
    }
}

/// `[socket]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SocketSection {
    /// Path of the Unix socket; absent: `pmsm_api::default_socket_path()`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path: Option<PathBuf>,
}

/// `[controller]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// `pi`, `p-eso`, `ftc-ftdo` or `ftc-ftdo-plus`.
    pub name: ControllerKind,
}

impl Default for ControllerSection {
    fn default() -> Self {
        ControllerSection {
            name: ControllerKind::FtcFtdo,
        }
    }
}

/// `[gains.*]`: the tuned defaults of `pmsm-control` unless changed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct GainsSection {
    /// `[gains.pi]`.
    pub pi: PiGains,
    /// `[gains.p_eso]`.
    pub p_eso: PEsoGains,
    /// `[gains.ftc_ftdo]`.
    pub ftc_ftdo: FtcFtdoGains,
    /// `[gains.ftc_ftdo_plus]`.
    pub ftc_ftdo_plus: FtcFtdoPlusGains,
}

/// PI: `kp` 1/s, `ki` 1/s^2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PiGains {
    /// 1/s.
    pub kp: f64,
    /// 1/s^2.
    pub ki: f64,
}

impl Default for PiGains {
    fn default() -> Self {
        let d = PiConfig::default();
        PiGains { kp: d.kp, ki: d.ki }
    }
}

/// P+ESO.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PEsoGains {
    /// 1/s.
    pub kp: f64,
    /// Observer pole, rad/s.
    pub observer_pole_rad_s: f64,
}

impl Default for PEsoGains {
    fn default() -> Self {
        let d = PEsoConfig::default();
        PEsoGains {
            kp: d.kp,
            observer_pole_rad_s: d.observer_pole_rad_s,
        }
    }
}

/// FTC+FTDO (the paper's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FtcFtdoGains {
    /// 1/s.
    pub kp: f64,
    /// 0 < alpha <= 1.
    pub alpha: f64,
    /// Normalising speed, rad/s.
    pub e0_rad_s: f64,
    /// FTDO gain (dimensionless).
    pub lambda1: f64,
    /// FTDO gain (dimensionless).
    pub lambda2: f64,
    /// FTDO Lipschitz bound, rad/s^3.
    pub l: f64,
}

impl Default for FtcFtdoGains {
    fn default() -> Self {
        let d = FtcFtdoConfig::default();
        FtcFtdoGains {
            kp: d.kp,
            alpha: d.alpha,
            e0_rad_s: d.e0_rad_s,
            lambda1: d.lambda1,
            lambda2: d.lambda2,
            l: d.l,
        }
    }
}

/// FTC+FTDO+ (ours); its set-point shaper keeps `pmsm-control`'s default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FtcFtdoPlusGains {
    /// Linear gain, 1/s.
    pub kp: f64,
    /// Fractional-power gain, 1/s.
    pub kf: f64,
    /// 0 < alpha <= 1.
    pub alpha: f64,
    /// Normalising speed, rad/s.
    pub e0_rad_s: f64,
    /// FTDO gain (dimensionless).
    pub lambda1: f64,
    /// FTDO gain (dimensionless).
    pub lambda2: f64,
    /// FTDO Lipschitz bound, rad/s^3.
    pub l: f64,
    /// Samples the feed-forward leads the feedback reference.
    pub lead_samples: usize,
}

impl Default for FtcFtdoPlusGains {
    fn default() -> Self {
        let d = FtcFtdoPlusConfig::default();
        FtcFtdoPlusGains {
            kp: d.kp,
            kf: d.kf,
            alpha: d.alpha,
            e0_rad_s: d.e0_rad_s,
            lambda1: d.lambda1,
            lambda2: d.lambda2,
            l: d.l,
            lead_samples: d.lead_samples,
        }
    }
}

impl GainsSection {
    /// The gains as `pmsm-control` takes them (limits are set per build).
    pub fn speed_gains(&self) -> SpeedGains {
        let d = SpeedGains::default();
        SpeedGains {
            pi: PiConfig {
                kp: self.pi.kp,
                ki: self.pi.ki,
                ..d.pi
            },
            p_eso: PEsoConfig {
                kp: self.p_eso.kp,
                observer_pole_rad_s: self.p_eso.observer_pole_rad_s,
                ..d.p_eso
            },
            ftc_ftdo: FtcFtdoConfig {
                kp: self.ftc_ftdo.kp,
                alpha: self.ftc_ftdo.alpha,
                e0_rad_s: self.ftc_ftdo.e0_rad_s,
                lambda1: self.ftc_ftdo.lambda1,
                lambda2: self.ftc_ftdo.lambda2,
                l: self.ftc_ftdo.l,
                ..d.ftc_ftdo
            },
            ftc_ftdo_plus: FtcFtdoPlusConfig {
                kp: self.ftc_ftdo_plus.kp,
                kf: self.ftc_ftdo_plus.kf,
                alpha: self.ftc_ftdo_plus.alpha,
                e0_rad_s: self.ftc_ftdo_plus.e0_rad_s,
                lambda1: self.ftc_ftdo_plus.lambda1,
                lambda2: self.ftc_ftdo_plus.lambda2,
                l: self.ftc_ftdo_plus.l,
                lead_samples: self.ftc_ftdo_plus.lead_samples,
                ..d.ftc_ftdo_plus
            },
        }
    }
}

/// `[limits]`: what the control socket accepts (refused beyond, never
/// clamped) and the ramps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsSection {
    /// Largest |speed set-point|, rpm.
    pub max_speed_rpm: f64,
    /// Torque-reference limit of every speed controller, N m.
    pub max_torque_nm: f64,
    /// Largest |load torque| the load stand is commanded, N m.
    pub max_load_nm: f64,
    /// Speed ramp when a `speed` request gives none, and the largest one
    /// accepted, rpm/s.
    pub accel_rpm_s: f64,
    /// Quick-stop deceleration, rpm/s.
    pub quick_stop_decel_rpm_s: f64,
}

impl Default for LimitsSection {
    fn default() -> Self {
        LimitsSection {
            max_speed_rpm: 3000.0,
            max_torque_nm: 4.0,
            max_load_nm: 10.0,
            accel_rpm_s: 20_000.0,
            quick_stop_decel_rpm_s: 20_000.0,
        }
    }
}

/// `[realtime]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeSection {
    /// SCHED_FIFO priority of the loop thread, 1..=99.
    pub priority: u8,
    /// CPU the loop thread is pinned to; tokio's threads keep off it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu: Option<usize>,
    /// `mlockall` before the loop starts.
    pub lock_memory: bool,
    /// Refuse to start when SCHED_FIFO, the affinity or mlockall is
    /// refused (instead of warning and running on).
    pub require: bool,
}

impl Default for RealtimeSection {
    fn default() -> Self {
        RealtimeSection {
            priority: 80,
            cpu: None,
            lock_memory: true,
            require: false,
        }
    }
}

/// `[telemetry]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetrySection {
    /// Highest subscription rate accepted, windows per simulated second
    /// (the loop rate, 20 000, is one sample per window).
    pub max_rate_hz: f64,
    /// Lines queued per connection before its telemetry is dropped
    /// (counted in the next window's `lost`).
    pub connection_queue: usize,
    /// Batches of samples the fan-out keeps for slow readers.
    pub broadcast_batches: usize,
    /// A connection whose queue stays full this long is closed, s.
    pub stalled_client_timeout_s: f64,
}

impl Default for TelemetrySection {
    fn default() -> Self {
        TelemetrySection {
            max_rate_hz: 20_000.0,
            connection_queue: 256,
            broadcast_batches: 1024,
            stalled_client_timeout_s: 10.0,
        }
    }
}

/// `[flight_recorder]`: the loop keeps its last `ring_s` of samples at
/// full rate; on a fault, with `fault_dump_dir` set, the window
/// `before_s .. after_s` around it goes to a file there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlightRecorderSection {
    /// Loop time the ring holds, s (memory: `ring_s` x 20 000 x 112
    /// bytes, allocated at start-up). Longer than `before_s + after_s`
    /// by the time a dump may take to copy it out.
    pub ring_s: f64,
    /// Window of a fault dump before the fault, s.
    pub before_s: f64,
    /// Window of a fault dump after the fault, s.
    pub after_s: f64,
    /// Directory fault dumps are written to (it must exist); absent: no
    /// fault dumps (`dump` requests still work).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fault_dump_dir: Option<PathBuf>,
}

impl Default for FlightRecorderSection {
    fn default() -> Self {
        FlightRecorderSection {
            ring_s: 2.5,
            before_s: 1.5,
            after_s: 0.5,
            fault_dump_dir: None,
        }
    }
}

impl FlightRecorderSection {
    /// Periods the ring holds.
    pub fn ring_periods(&self) -> usize {
        (self.ring_s / pmsm_core::SAMPLE_PERIOD_S).round() as usize
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let max_s = pmsm_rt::MAX_FLIGHT_RECORDER_PERIODS as f64 * pmsm_core::SAMPLE_PERIOD_S;
        if !(self.ring_s.is_finite() && self.ring_s > 0.0 && self.ring_s <= max_s) {
            return Err(bad(
                "flight_recorder.ring_s",
                format!("must be 0 < ring_s <= {max_s}, got {}", self.ring_s),
            ));
        }
        for (key, v) in [
            ("flight_recorder.before_s", self.before_s),
            ("flight_recorder.after_s", self.after_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(key, format!("must be 0 or more, got {v}")));
            }
        }
        let window_s = self.before_s + self.after_s;
        if window_s <= 0.0 || window_s > self.ring_s {
            return Err(bad(
                "flight_recorder.before_s",
                format!(
                    "before_s + after_s = {window_s} s must be positive and fit the ring \
                     (ring_s = {} s)",
                    self.ring_s
                ),
            ));
        }
        if let Some(dir) = &self.fault_dump_dir {
            if !dir.is_dir() {
                return Err(bad(
                    "flight_recorder.fault_dump_dir",
                    format!("{} is not a directory", dir.display()),
                ));
            }
        }
        Ok(())
    }
}

/// A configuration that cannot run; the message names the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

fn bad(key: &str, why: impl fmt::Display) -> ConfigError {
    ConfigError(format!("config key {key}: {why}"))
}

impl Config {
    /// Parses a TOML text (`source` names it in errors).
    pub fn from_toml(text: &str, source: &str) -> Result<Config, ConfigError> {
        toml::from_str(text).map_err(|e| toml_error(text, source, &e))
    }

    /// Reads a TOML file.
    pub fn from_file(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError(format!("config file {}: {e}", path.display())))?;
        Config::from_toml(&text, &path.display().to_string())
    }

    /// As TOML (what `--print-config` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot print the configuration: {e}\n"))
    }

    /// The socket path this configuration listens on.
    pub fn socket_path(&self) -> PathBuf {
        self.socket
            .path
            .clone()
            .unwrap_or_else(pmsm_api::default_socket_path)
    }

    /// The drive's actuation delay: `drive.actuation_delay`, else one
    /// sample on the embedded drive and two over CAN.
    pub fn actuation_delay(&self) -> pmsm_control::ActuationDelay {
        use pmsm_control::ActuationDelay;
        match (self.drive.actuation_delay, self.drive.mode) {
            (Some(2), _) | (None, DriveMode::Can) => ActuationDelay::TwoSample,
            _ => ActuationDelay::OneSample,
        }
    }

    /// How long the telemetry chain may hold the loop for a slow reader:
    /// only the embedded drive at `pace = "max"`, which has no schedule to
    /// keep, so a stream there is complete whatever the host's load
    /// (docs/service.md, "Telemetry"). `None`: readers that fall behind
    /// lose samples, counted; the loop never waits.
    pub fn telemetry_hold(&self) -> Option<std::time::Duration> {
        (self.drive.mode == DriveMode::Sim && self.drive.pace == Pace::Max)
            .then_some(TELEMETRY_HOLD)
    }

    /// Checks every value; the daemon only runs a validated configuration.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let d = &self.drive;
        match (d.mode, &d.interface) {
            (DriveMode::Can, None) => {
                return Err(bad("drive.interface", "mode \"can\" needs an interface"))
            }
            (DriveMode::Can, Some(i)) => {
                if let Err(e) = pmsm_bus::check_interface_name(i) {
                    return Err(bad("drive.interface", e.to_string()));
                }
            }
            _ => {}
        }
        if let Pace::Factor(x) = d.pace {
            if !(x.is_finite() && x > 0.0) {
                return Err(bad("drive.pace", format!("must be positive, got {x}")));
            }
        }
        if !(1..=15).contains(&d.node) {
            return Err(bad("drive.node", format!("must be 1..=15, got {}", d.node)));
        }
        if d.inject.is_some() && d.mode != DriveMode::Sim {
            return Err(bad(
                "drive.inject",
                "fault injection needs the embedded drive (mode \"sim\"): on a CAN interface \
                 the drive is another process (use `pmsm-emu --inject SPEC` there)",
            ));
        }
        if let Some(n) = d.actuation_delay.filter(|n| !(1..=2).contains(n)) {
            return Err(bad(
                "drive.actuation_delay",
                format!("must be 1 or 2, got {n}"),
            ));
        }
        if let Some(p) = &self.socket.path {
            if p.as_os_str().is_empty() {
                return Err(bad("socket.path", "is empty"));
            }
            // sun_path holds 108 bytes with its terminating NUL.
            if p.as_os_str().len() > 107 {
                return Err(bad(
                    "socket.path",
                    "is longer than a Unix socket path may be (107 bytes)",
                ));
            }
        }
        let l = &self.limits;
        for (key, v) in [
            ("limits.max_speed_rpm", l.max_speed_rpm),
            ("limits.max_torque_nm", l.max_torque_nm),
            ("limits.max_load_nm", l.max_load_nm),
            ("limits.accel_rpm_s", l.accel_rpm_s),
            ("limits.quick_stop_decel_rpm_s", l.quick_stop_decel_rpm_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key, format!("must be positive and finite, got {v}")));
            }
        }
        if l.max_load_nm > 32.767 {
            return Err(bad(
                "limits.max_load_nm",
                format!(
                    "{} N m is beyond what a LoadCommand frame carries (32.767 N m)",
                    l.max_load_nm
                ),
            ));
        }
        let r = &self.realtime;
        if !(1..=99).contains(&r.priority) {
            return Err(bad(
                "realtime.priority",
                format!("must be 1..=99 (SCHED_FIFO), got {}", r.priority),
            ));
        }
        if let Some(cpu) = r.cpu {
            let online = online_cpus();
            if cpu >= online {
                return Err(bad(
                    "realtime.cpu",
                    format!("CPU {cpu} does not exist (this machine has {online})"),
                ));
            }
        }
        let t = &self.telemetry;
        if !(t.max_rate_hz.is_finite() && t.max_rate_hz > 0.0) {
            return Err(bad(
                "telemetry.max_rate_hz",
                format!("must be positive, got {}", t.max_rate_hz),
            ));
        }
        if t.connection_queue == 0 {
            return Err(bad("telemetry.connection_queue", "must be at least 1"));
        }
        if t.broadcast_batches == 0 {
            return Err(bad("telemetry.broadcast_batches", "must be at least 1"));
        }
        if !(t.stalled_client_timeout_s.is_finite() && t.stalled_client_timeout_s > 0.0) {
            return Err(bad(
                "telemetry.stalled_client_timeout_s",
                format!("must be positive, got {}", t.stalled_client_timeout_s),
            ));
        }
        self.flight_recorder.validate()?;
        // Every controller must build: a switch at run time cannot fail on
        // its gains.
        let gains = self.gains.speed_gains();
        let motor = pmsm_core::MotorParams::PAPER_TABLE1;
        let limit = pmsm_control::TorqueLimit {
            max_nm: l.max_torque_nm,
        };
        for kind in ControllerKind::ALL {
            gains
                .build(kind, &motor, pmsm_core::SAMPLE_PERIOD_S, limit)
                .map_err(|e| bad(&format!("gains.{}", gains_key(kind)), e))?;
        }
        Ok(())
    }
}

/// The `[gains.*]` table of a controller.
pub fn gains_key(kind: ControllerKind) -> &'static str {
    match kind {
        ControllerKind::Pi => "pi",
        ControllerKind::PEso => "p_eso",
        ControllerKind::FtcFtdo => "ftc_ftdo",
        ControllerKind::FtcFtdoPlus => "ftc_ftdo_plus",
    }
}

/// CPUs online (at least 1).
pub fn online_cpus() -> usize {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if n < 1 {
        1
    } else {
        n as usize
    }
}

/// One line from a TOML error: the table and key it is about, and what.
fn toml_error(text: &str, source: &str, e: &toml::de::Error) -> ConfigError {
    let Some(span) = e.span() else {
        return ConfigError(format!("{source}: {}", e.message()));
    };
    let before = &text[..span.start.min(text.len())];
    let line_no = before.matches('\n').count() + 1;
    let line = text.lines().nth(line_no - 1).unwrap_or("").trim();
    let table = before
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('[') && l.ends_with(']'))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']'));
    let key = line
        .split('=')
        .next()
        .map(str::trim)
        .filter(|k| !k.is_empty() && !k.starts_with('['));
    let what = match (table, key) {
        (Some(t), Some(k)) => format!("config key {t}.{k}"),
        (None, Some(k)) => format!("config key {k}"),
        (Some(t), None) => format!("config table [{t}]"),
        (None, None) => "config".to_string(),
    };
    ConfigError(format!(
        "{source}:{line_no}: {what}: {}",
        e.message().trim()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_prints_and_reads_back() {
        let c = Config::default();
        c.validate().unwrap();
        let text = c.to_toml();
        assert_eq!(Config::from_toml(&text, "printed").unwrap(), c);
        assert!(text.contains("pace = 1.0"), "{text}");
    }

    #[test]
    fn pace_reads_numbers_and_max() {
        let c = Config::from_toml("[drive]\npace = \"max\"\n", "t").unwrap();
        assert_eq!(c.drive.pace, Pace::Max);
        let c = Config::from_toml("[drive]\npace = 10\n", "t").unwrap();
        assert_eq!(c.drive.pace, Pace::Factor(10.0));
        let e = Config::from_toml("[drive]\npace = \"fast\"\n", "t").unwrap_err();
        assert!(e.0.contains("drive.pace"), "{e}");
    }

    #[test]
    fn errors_name_the_key_in_one_line() {
        let e = Config::from_toml("[gains.pi]\nkp = 1\nkpp = 2\n", "f.toml").unwrap_err();
        assert!(e.0.contains("gains.pi.kpp"), "{e}");
        assert!(!e.0.contains('\n'), "{e}");
        let e = Config::from_toml("[limits]\nmax_speed_rpm = \"fast\"\n", "f.toml").unwrap_err();
        assert!(e.0.contains("limits.max_speed_rpm"), "{e}");
        let e = Config::from_toml("[warp]\n", "f.toml").unwrap_err();
        assert!(e.0.contains("warp"), "{e}");
        let mut c = Config::default();
        c.limits.max_speed_rpm = -1.0;
        assert!(c.validate().unwrap_err().0.contains("limits.max_speed_rpm"));
        let mut c = Config::default();
        c.gains.ftc_ftdo.alpha = 3.0;
        assert!(c.validate().unwrap_err().0.contains("gains.ftc_ftdo"));
        let mut c = Config::default();
        c.drive.mode = DriveMode::Can;
        assert!(c.validate().unwrap_err().0.contains("drive.interface"));
    }

    #[test]
    fn flight_recorder_windows_must_fit_the_ring() {
        let c = Config::default();
        assert_eq!(c.flight_recorder.ring_periods(), 50_000);
        let mut c = Config::default();
        c.flight_recorder.after_s = 1.5;
        let e = c.validate().unwrap_err();
        assert!(e.0.contains("flight_recorder.before_s"), "{e}");
        let mut c = Config::default();
        c.flight_recorder.ring_s = 0.0;
        assert!(c
            .validate()
            .unwrap_err()
            .0
            .contains("flight_recorder.ring_s"));
        let mut c = Config::default();
        c.flight_recorder.fault_dump_dir = Some("/nonexistent/pmsmd-dumps".into());
        let e = c.validate().unwrap_err();
        assert!(e.0.contains("flight_recorder.fault_dump_dir"), "{e}");
        let c =
            Config::from_toml("[flight_recorder]\nring_s = 1.0\nbefore_s = 0.5\n", "t").unwrap();
        assert_eq!(c.flight_recorder.ring_periods(), 20_000);
        assert_eq!(c.flight_recorder.after_s, 0.5);
    }
}
