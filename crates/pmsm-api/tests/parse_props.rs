//! Properties of the control socket's parsers on any input (the fuzz
//! targets in tests/fuzz run the same checks coverage-guided): nothing
//! panics, every refusal has a code and a reason, and what a client sends
//! or the daemon answers reads back as it was sent.

use pmsm_api::{
    parse_request, Action, ControllerKind, ErrorCode, Field, FieldStat, RecordFormat, Reply,
    Request, RequestError, ServerMessage, TelemetryWindow, ALL_FIELDS, MAX_LINE_BYTES,
};
use proptest::prelude::*;
use std::collections::BTreeMap;

fn field() -> impl Strategy<Value = Field> {
    proptest::sample::select(ALL_FIELDS.to_vec())
}

fn fields() -> impl Strategy<Value = Option<Vec<Field>>> {
    proptest::option::of(proptest::collection::vec(field(), 0..12))
}

/// Finite numbers of every magnitude, as a client may send them.
fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1e4..1e4f64,
        any::<f64>().prop_filter("finite", |v| v.is_finite()),
    ]
}

fn positive() -> impl Strategy<Value = f64> {
    finite().prop_map(f64::abs).prop_filter("> 0", |v| *v > 0.0)
}

fn action() -> impl Strategy<Value = Action> {
    prop_oneof![
        Just(Action::Enable),
        Just(Action::Disable),
        Just(Action::QuickStop),
        Just(Action::ClearFaults),
        Just(Action::Status),
        Just(Action::Unsubscribe),
        (finite(), proptest::option::of(positive()))
            .prop_map(|(rpm, ramp_rpm_s)| Action::Speed { rpm, ramp_rpm_s }),
        (finite(), proptest::option::of(finite().prop_map(f64::abs)))
            .prop_map(|(nm, rise_s)| Action::Load { nm, rise_s }),
        proptest::sample::select(vec![
            ControllerKind::Pi,
            ControllerKind::PEso,
            ControllerKind::FtcFtdo,
            ControllerKind::FtcFtdoPlus,
        ])
        .prop_map(|name| Action::Controller { name }),
        (positive(), fields()).prop_map(|(rate_hz, fields)| Action::Subscribe { rate_hz, fields }),
        (
            "[a-zA-Z0-9_./ \u{e9}\u{1F600}\\\\\"-]{1,40}",
            positive(),
            proptest::option::of(prop_oneof![
                Just(RecordFormat::Csv),
                Just(RecordFormat::Jsonl)
            ]),
            fields()
        )
            .prop_map(|(path, seconds, format, fields)| Action::Record {
                path,
                seconds,
                format,
                fields
            }),
        ("[a-z/._-]{1,40}", proptest::option::of(positive()))
            .prop_map(|(path, seconds)| Action::Dump { path, seconds }),
    ]
}

fn request() -> impl Strategy<Value = Request> {
    (proptest::option::of(any::<u64>()), action()).prop_map(|(id, action)| Request { id, action })
}

/// Lines that look like requests: JSON fragments, keys and values of the
/// real requests, glued at random.
fn request_like_line() -> impl Strategy<Value = String> {
    let token = proptest::sample::select(vec![
        "{",
        "}",
        "[",
        "]",
        ",",
        ":",
        "\"",
        "\"cmd\"",
        "\"id\"",
        "\"speed\"",
        "\"rpm\"",
        "\"ramp_rpm_s\"",
        "\"load\"",
        "\"nm\"",
        "\"rise_s\"",
        "\"record\"",
        "\"dump\"",
        "\"path\"",
        "\"seconds\"",
        "\"format\"",
        "\"csv\"",
        "\"fields\"",
        "\"subscribe\"",
        "\"rate_hz\"",
        "\"controller\"",
        "\"name\"",
        "\"pi\"",
        "\"speed_rpm\"",
        "null",
        "true",
        "1",
        "-1",
        "0",
        "1e308",
        "1e309",
        "-0.0",
        "18446744073709551616",
        "1.5",
        "\"\\u0000\"",
        " ",
        "\\",
        "\u{ff}",
    ]);
    proptest::collection::vec(token, 0..40).prop_map(|t| t.concat())
}

fn same_number(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// Equality with NaN equal to NaN (telemetry fields may be NaN).
fn same_window(a: &TelemetryWindow, b: &TelemetryWindow) -> bool {
    let stat = |x: &FieldStat, y: &FieldStat| {
        same_number(x.last, y.last) && same_number(x.min, y.min) && same_number(x.max, y.max)
    };
    a.seq == b.seq
        && a.period == b.period
        && same_number(a.t_s, b.t_s)
        && a.samples == b.samples
        && a.lost == b.lost
        && a.loop_dropped == b.loop_dropped
        && a.state == b.state
        && a.fault_code == b.fault_code
        && a.last_command_id == b.last_command_id
        && a.values.len() == b.values.len()
        && a.values
            .iter()
            .zip(&b.values)
            .all(|((fa, sa), (fb, sb))| fa == fb && stat(sa, sb))
}

/// A field's value: finite, or NaN (a signal with no value now, such as
/// PI's disturbance estimate).
fn telemetry_value() -> impl Strategy<Value = f64> {
    prop_oneof![4 => finite(), 1 => Just(f64::NAN)]
}

fn telemetry_window() -> impl Strategy<Value = TelemetryWindow> {
    (
        any::<(u64, u64, u64, u64, u64)>(),
        finite().prop_map(f64::abs),
        "[a-z-]{0,12}",
        any::<u16>(),
        proptest::option::of(any::<u64>()),
        proptest::option::of(any::<(u32, u32, u32)>()),
        proptest::collection::btree_map(
            field(),
            (telemetry_value(), telemetry_value(), telemetry_value())
                .prop_map(|(last, min, max)| FieldStat { last, min, max }),
            0..12,
        ),
    )
        .prop_map(
            |(
                (seq, period, samples, lost, loop_dropped),
                t_s,
                state,
                fault_code,
                last_command_id,
                masks,
                values,
            )| {
                TelemetryWindow {
                    seq,
                    period,
                    t_s,
                    samples,
                    lost,
                    loop_dropped,
                    state,
                    fault_code,
                    active_mask: masks.map(|m| m.0),
                    latched_mask: masks.map(|m| m.1),
                    warnings_mask: masks.map(|m| m.2),
                    first_fault: masks.map(|m| m.0 as u16),
                    last_command_id,
                    values: values.into_iter().collect::<BTreeMap<_, _>>(),
                }
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn any_bytes_parse_or_are_refused_with_a_reason(line in proptest::collection::vec(any::<u8>(), 0..256)) {
        if let Err(e) = parse_request(&line) {
            prop_assert!(!e.reason.is_empty());
        }
    }

    #[test]
    fn request_like_lines_parse_or_are_refused_with_a_reason(line in request_like_line()) {
        match parse_request(line.as_bytes()) {
            Ok(r) => {
                let again = serde_json::to_string(&r).unwrap();
                prop_assert_eq!(parse_request(again.as_bytes()).unwrap(), r);
            }
            Err(e) => prop_assert!(!e.reason.is_empty()),
        }
    }

    #[test]
    fn every_valid_request_round_trips(r in request()) {
        let line = serde_json::to_string(&r).unwrap();
        prop_assert!(line.len() <= MAX_LINE_BYTES);
        let back = parse_request(line.as_bytes());
        prop_assert_eq!(back, Ok(r), "{}", line);
    }

    #[test]
    fn any_text_reads_as_a_server_message_or_an_error(text in "\\PC{0,200}") {
        if let Ok(m) = serde_json::from_str::<ServerMessage>(&text) {
            let again = serde_json::to_string(&m).unwrap();
            prop_assert_eq!(serde_json::from_str::<ServerMessage>(&again).unwrap(), m);
        }
    }

    #[test]
    fn every_telemetry_window_reads_back(w in telemetry_window()) {
        let line = serde_json::to_string(&ServerMessage::Telemetry(w.clone())).unwrap();
        let back: ServerMessage = serde_json::from_str(&line)
            .map_err(|e| TestCaseError::fail(format!("{e}: {line}")))?;
        let ServerMessage::Telemetry(back) = back else {
            return Err(TestCaseError::fail(format!("not telemetry: {line}")));
        };
        prop_assert!(same_window(&back, &w), "{:?} != {:?}", back, w);
    }

    #[test]
    fn every_refusal_reads_back(id in proptest::option::of(any::<u64>()), reason in "\\PC{1,80}") {
        let m = ServerMessage::Reply(Reply::error(id, &RequestError::new(ErrorCode::Refused, reason)));
        let line = serde_json::to_string(&m).unwrap();
        prop_assert_eq!(serde_json::from_str::<ServerMessage>(&line).unwrap(), m);
    }
}
