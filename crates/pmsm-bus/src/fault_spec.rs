//! The textual form of a [`FaultConfig`], for command lines and config
//! files: comma-separated `KEY=VALUE` parts, each key at most once.
//!
//! | key | value | fault |
//! |---|---|---|
//! | `drop` | probability | frame lost |
//! | `corrupt` | probability | one payload bit flipped |
//! | `delay` | `P@DURATION` (`3periods`, `150us`, `2ms`, `500ns`) | frame sent that much later |
//! | `duplicate` | probability | frame sent twice |
//! | `reorder` | probability | frame held back, sent after the next one |
//! | `length` | probability | DLC changed (cut, or padded with zeros) |
//! | `silence` | `FROM+COUNT`, frames | frames FROM..FROM+COUNT-1 (from 1) dropped |
//! | `flood` | frames, 0..=64 | that many foreign-id frames after each frame |
//! | `ids` | `0xID` or `0xID/0xMASK` | only frames this filter accepts are faulted |
//! | `seed` | integer | the random stream |
//!
//! Probabilities lie in [0, 1]. A period is `pmsm_core::SAMPLE_PERIOD_S`.
//! Example: `drop=0.01,delay=0.002@3periods,silence=20000+400,flood=2,seed=7`.
//! [`FaultConfig`]'s `Display` writes this form back (the fields that
//! differ from the default, and always the seed): it parses to the same
//! configuration.

use crate::fault::{FaultConfig, SilenceWindow, MAX_FLOOD_FRAMES};
use crate::IdFilter;
use std::fmt;
use std::str::FromStr;
use std::time::Duration;

/// The keys of a fault spec, in the order `Display` writes them.
pub const FAULT_SPEC_KEYS: [&str; 10] = [
    "drop",
    "corrupt",
    "delay",
    "duplicate",
    "reorder",
    "length",
    "silence",
    "flood",
    "ids",
    "seed",
];

/// Why a fault spec does not parse; the message names the part at fault.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FaultSpecError {
    /// Nothing to parse.
    #[error("empty fault spec: give KEY=VALUE parts, e.g. drop=0.01,seed=7")]
    Empty,
    /// A part between commas is empty or has no `=`.
    #[error("fault spec part `{part}`: expected KEY=VALUE")]
    NotKeyValue {
        /// The part as written.
        part: String,
    },
    /// A key the spec does not know.
    #[error("fault spec: unknown key `{key}` (known: {})", FAULT_SPEC_KEYS.join(", "))]
    UnknownKey {
        /// The key as written.
        key: String,
    },
    /// A key given twice.
    #[error("fault spec: key `{key}` given twice")]
    DuplicateKey {
        /// The key.
        key: String,
    },
    /// A value that is not the number it must be.
    #[error("fault spec `{key}={value}`: `{number}` is not {expected}")]
    NotANumber {
        /// The key.
        key: String,
        /// The whole value.
        value: String,
        /// The part of the value that does not parse.
        number: String,
        /// What it must be.
        expected: &'static str,
    },
    /// A probability outside [0, 1].
    #[error("fault spec `{key}={value}`: probability {probability} is outside [0, 1]")]
    ProbabilityOutOfRange {
        /// The key.
        key: String,
        /// The whole value.
        value: String,
        /// The probability read.
        probability: String,
    },
    /// A value whose shape or range is wrong.
    #[error("fault spec `{key}={value}`: {reason}")]
    BadValue {
        /// The key.
        key: String,
        /// The whole value.
        value: String,
        /// What is wrong and what is expected.
        reason: &'static str,
    },
}

/// Nanoseconds of one control period.
fn period_ns() -> u64 {
    (pmsm_core::SAMPLE_PERIOD_S * 1e9).round() as u64
}

struct Part<'a> {
    key: &'a str,
    value: &'a str,
}

impl Part<'_> {
    fn not_a_number(&self, number: &str, expected: &'static str) -> FaultSpecError {
        FaultSpecError::NotANumber {
            key: self.key.to_string(),
            value: self.value.to_string(),
            number: number.to_string(),
            expected,
        }
    }

    fn bad(&self, reason: &'static str) -> FaultSpecError {
        FaultSpecError::BadValue {
            key: self.key.to_string(),
            value: self.value.to_string(),
            reason,
        }
    }

    fn probability(&self, text: &str) -> Result<f64, FaultSpecError> {
        let text = text.trim();
        let p: f64 = text
            .parse()
            .map_err(|_| self.not_a_number(text, "a probability (a number in [0, 1])"))?;
        if !(0.0..=1.0).contains(&p) {
            return Err(FaultSpecError::ProbabilityOutOfRange {
                key: self.key.to_string(),
                value: self.value.to_string(),
                probability: text.to_string(),
            });
        }
        Ok(p)
    }

    fn integer(&self, text: &str, expected: &'static str) -> Result<u64, FaultSpecError> {
        let text = text.trim();
        text.parse().map_err(|_| self.not_a_number(text, expected))
    }

    fn duration(&self, text: &str) -> Result<Duration, FaultSpecError> {
        let text = text.trim();
        let digits = text
            .find(|c: char| !c.is_ascii_digit())
            .unwrap_or(text.len());
        let (count, unit) = text.split_at(digits);
        let unit_ns = match unit {
            "periods" | "period" => period_ns(),
            "ms" => 1_000_000,
            "us" => 1_000,
            "ns" => 1,
            "" => return Err(self.bad("the delay needs a unit: periods, ms, us or ns")),
            _ => return Err(self.bad("unknown delay unit: use periods, ms, us or ns")),
        };
        let count = self.integer(count, "a whole number of delay units")?;
        count
            .checked_mul(unit_ns)
            .map(Duration::from_nanos)
            .ok_or_else(|| self.bad("delay too long"))
    }

    fn id(&self, text: &str) -> Result<u16, FaultSpecError> {
        let text = text.trim();
        let hex = text
            .strip_prefix("0x")
            .or_else(|| text.strip_prefix("0X"))
            .ok_or_else(|| self.bad("ids are hexadecimal: 0xID or 0xID/0xMASK"))?;
        let id = u16::from_str_radix(hex, 16)
            .map_err(|_| self.not_a_number(text, "a hexadecimal 11-bit id"))?;
        if id > pmsm_protocol::raw::MAX_STANDARD_ID {
            return Err(self.bad("ids and masks are 11-bit (at most 0x7ff)"));
        }
        Ok(id)
    }
}

impl FromStr for FaultConfig {
    type Err = FaultSpecError;

    fn from_str(spec: &str) -> Result<FaultConfig, FaultSpecError> {
        if spec.trim().is_empty() {
            return Err(FaultSpecError::Empty);
        }
        let mut config = FaultConfig::default();
        let mut seen = [false; FAULT_SPEC_KEYS.len()];
        for raw in spec.split(',') {
            let (key, value) = raw
                .split_once('=')
                .map(|(k, v)| (k.trim(), v.trim()))
                .filter(|(k, v)| !k.is_empty() && !v.is_empty())
                .ok_or_else(|| FaultSpecError::NotKeyValue {
                    part: raw.trim().to_string(),
                })?;
            let index = FAULT_SPEC_KEYS
                .iter()
                .position(|k| *k == key)
                .ok_or_else(|| FaultSpecError::UnknownKey {
                    key: key.to_string(),
                })?;
            if std::mem::replace(&mut seen[index], true) {
                return Err(FaultSpecError::DuplicateKey {
                    key: key.to_string(),
                });
            }
            let part = Part { key, value };
            match key {
                "drop" => config.drop_probability = part.probability(value)?,
                "corrupt" => config.corrupt_probability = part.probability(value)?,
                "duplicate" => config.duplicate_probability = part.probability(value)?,
                "reorder" => config.reorder_probability = part.probability(value)?,
                "length" => config.length_probability = part.probability(value)?,
                "delay" => {
                    let (p, d) = value
                        .split_once('@')
                        .ok_or_else(|| part.bad("expected P@DURATION, e.g. 0.002@3periods"))?;
                    config.delay_probability = part.probability(p)?;
                    config.delay = Some(part.duration(d)?);
                }
                "silence" => {
                    let (from, count) = value
                        .split_once('+')
                        .ok_or_else(|| part.bad("expected FROM+COUNT frames, e.g. 20000+400"))?;
                    let window = SilenceWindow {
                        from_frame: part.integer(from, "a frame number")?,
                        frames: part.integer(count, "a number of frames")?,
                    };
                    if window.from_frame == 0 || window.frames == 0 {
                        return Err(part.bad("frames count from 1, and at least one is dropped"));
                    }
                    config.silence = Some(window);
                }
                "flood" => {
                    let frames = part.integer(value, "a number of frames")?;
                    if frames > u64::from(MAX_FLOOD_FRAMES) {
                        return Err(part.bad("a flood adds at most 64 frames after each frame"));
                    }
                    config.flood_frames = frames as u32;
                }
                "ids" => {
                    let filter = match value.split_once('/') {
                        Some((id, mask)) => IdFilter {
                            id: part.id(id)?,
                            mask: part.id(mask)?,
                        },
                        None => IdFilter::exact(part.id(value)?),
                    };
                    config.applies_to = Some(filter);
                }
                _ => config.seed = part.integer(value, "an unsigned 64-bit seed")?,
            }
        }
        Ok(config)
    }
}

impl fmt::Display for FaultConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let probabilities = [
            ("drop", self.drop_probability),
            ("corrupt", self.corrupt_probability),
        ];
        for (key, p) in probabilities {
            if p != 0.0 {
                write!(f, "{key}={p},")?;
            }
        }
        if let Some(delay) = self.delay {
            let ns = delay.as_nanos();
            let p = self.delay_probability;
            let period = u128::from(period_ns());
            if ns % period == 0 {
                write!(f, "delay={p}@{}periods,", ns / period)?;
            } else if ns % 1000 == 0 {
                write!(f, "delay={p}@{}us,", ns / 1000)?;
            } else {
                write!(f, "delay={p}@{ns}ns,")?;
            }
        }
        let probabilities = [
            ("duplicate", self.duplicate_probability),
            ("reorder", self.reorder_probability),
            ("length", self.length_probability),
        ];
        for (key, p) in probabilities {
            if p != 0.0 {
                write!(f, "{key}={p},")?;
            }
        }
        if let Some(w) = self.silence {
            write!(f, "silence={}+{},", w.from_frame, w.frames)?;
        }
        if self.flood_frames != 0 {
            write!(f, "flood={},", self.flood_frames)?;
        }
        if let Some(filter) = self.applies_to {
            write!(f, "ids={:#05x}/{:#05x},", filter.id, filter.mask)?;
        }
        write!(f, "seed={}", self.seed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn err(spec: &str) -> String {
        spec.parse::<FaultConfig>().unwrap_err().to_string()
    }

    #[test]
    fn a_full_spec_parses() {
        let c: FaultConfig = "drop=0.01, duplicate=0.001,reorder=0.002,corrupt=0.003,length=0.004,\
                              delay=0.002@3periods,silence=20000+400,flood=2,ids=0x021,seed=7"
            .parse()
            .unwrap();
        assert_eq!(c.drop_probability, 0.01);
        assert_eq!(c.duplicate_probability, 0.001);
        assert_eq!(c.reorder_probability, 0.002);
        assert_eq!(c.corrupt_probability, 0.003);
        assert_eq!(c.length_probability, 0.004);
        assert_eq!(c.delay_probability, 0.002);
        assert_eq!(c.delay, Some(Duration::from_micros(150)));
        assert_eq!(c.delay, Some(FaultConfig::delay_periods(3)));
        assert_eq!(
            c.silence,
            Some(SilenceWindow {
                from_frame: 20000,
                frames: 400
            })
        );
        assert_eq!(c.flood_frames, 2);
        assert_eq!(c.applies_to, Some(IdFilter::exact(0x021)));
        assert_eq!(c.seed, 7);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn unset_keys_keep_the_defaults() {
        let c: FaultConfig = "drop=0.5".parse().unwrap();
        assert_eq!(
            c,
            FaultConfig {
                drop_probability: 0.5,
                ..FaultConfig::default()
            }
        );
        assert_eq!(c.to_string(), "drop=0.5,seed=1");
    }

    #[test]
    fn delay_units() {
        let d = |s: &str| s.parse::<FaultConfig>().unwrap().delay.unwrap();
        assert_eq!(d("delay=1@2ms"), Duration::from_millis(2));
        assert_eq!(d("delay=1@70us"), Duration::from_micros(70));
        assert_eq!(d("delay=1@5ns"), Duration::from_nanos(5));
        assert_eq!(d("delay=1@1period"), Duration::from_micros(50));
    }

    #[test]
    fn every_malformed_part_is_named() {
        assert_eq!(err(""), FaultSpecError::Empty.to_string());
        assert!(
            err("drop").contains("`drop`: expected KEY=VALUE"),
            "{}",
            err("drop")
        );
        assert!(err("drop=0.1,").contains("expected KEY=VALUE"));
        assert!(err("=0.1").contains("expected KEY=VALUE"));
        assert!(err("loss=0.1").contains("unknown key `loss` (known: drop, corrupt"));
        assert!(err("drop=0.1,drop=0.2").contains("key `drop` given twice"));
        assert!(err("drop=abc").contains("`drop=abc`: `abc` is not a probability"));
        assert!(err("drop=1.5").contains("probability 1.5 is outside [0, 1]"));
        assert!(err("reorder=-0.1").contains("outside [0, 1]"));
        assert!(err("length=NaN").contains("outside [0, 1]"));
        assert!(err("delay=0.1").contains("expected P@DURATION"));
        assert!(err("delay=0.1@3").contains("needs a unit"));
        assert!(err("delay=0.1@3s").contains("unknown delay unit"));
        assert!(err("delay=2@3ms").contains("outside [0, 1]"));
        assert!(err("delay=0.1@99999999999999999999ms").contains("is not a whole number"));
        assert!(err("delay=0.1@18446744073709551615ms").contains("delay too long"));
        assert!(err("silence=20000").contains("expected FROM+COUNT"));
        assert!(err("silence=x+4").contains("`x` is not a frame number"));
        assert!(err("silence=0+4").contains("count from 1"));
        assert!(err("silence=3+0").contains("at least one"));
        assert!(err("flood=65").contains("at most 64"));
        assert!(err("flood=-1").contains("is not a number of frames"));
        assert!(err("ids=21").contains("hexadecimal"));
        assert!(err("ids=0x800").contains("11-bit"));
        assert!(err("ids=0x021/0xzz").contains("not a hexadecimal"));
        assert!(err("seed=-3").contains("not an unsigned 64-bit seed"));
    }

    #[test]
    fn display_writes_delays_in_the_coarsest_exact_unit() {
        let with_delay = |d: Duration| FaultConfig {
            delay: Some(d),
            delay_probability: 0.25,
            ..FaultConfig::default()
        };
        let periods = with_delay(Duration::from_micros(150)).to_string();
        assert_eq!(periods, "delay=0.25@3periods,seed=1");
        assert_eq!(
            with_delay(Duration::from_micros(70)).to_string(),
            "delay=0.25@70us,seed=1"
        );
        assert_eq!(
            with_delay(Duration::from_nanos(70)).to_string(),
            "delay=0.25@70ns,seed=1"
        );
    }

    fn probability() -> impl Strategy<Value = f64> {
        prop_oneof![Just(0.0), Just(1.0), 0.0..=1.0f64]
    }

    prop_compose! {
        fn any_config()(
            drop in probability(),
            corrupt in probability(),
            delay in proptest::option::of(0u64..10_000_000_000),
            delay_p in probability(),
            duplicate in probability(),
            reorder in probability(),
            length in probability(),
            silence in proptest::option::of((1u64..u64::MAX, 1u64..1_000_000)),
            flood in 0..=MAX_FLOOD_FRAMES,
            ids in proptest::option::of((0u16..0x800, 0u16..0x800)),
            seed in any::<u64>(),
        ) -> FaultConfig {
            FaultConfig {
                drop_probability: drop,
                corrupt_probability: corrupt,
                delay: delay.map(Duration::from_nanos),
                delay_probability: if delay.is_some() { delay_p } else { 0.0 },
                duplicate_probability: duplicate,
                reorder_probability: reorder,
                length_probability: length,
                silence: silence.map(|(from_frame, frames)| SilenceWindow { from_frame, frames }),
                flood_frames: flood,
                applies_to: ids.map(|(id, mask)| IdFilter { id, mask }),
                seed,
            }
        }
    }

    proptest! {
        #[test]
        fn parse_never_panics(spec in "\\PC{0,80}") {
            let _ = spec.parse::<FaultConfig>();
        }

        #[test]
        fn parse_never_panics_on_near_misses(
            spec in "((drop|delay|silence|flood|ids|seed|length)=[-0-9.x@+/a-z]{0,12},?){0,4}"
        ) {
            if let Ok(c) = spec.parse::<FaultConfig>() {
                prop_assert!(c.validate().is_ok());
                prop_assert_eq!(c.to_string().parse::<FaultConfig>(), Ok(c));
            }
        }

        #[test]
        fn display_and_parse_round_trip(config in any_config()) {
            let text = config.to_string();
            prop_assert_eq!(text.parse::<FaultConfig>(), Ok(config), "{}", text);
        }
    }
}
