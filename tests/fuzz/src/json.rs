//! The control socket's JSON of `pmsm-api`.

use pmsm_api::{parse_request, ServerMessage};

/// `parse_request` on any bytes: never panics; a refusal has a reason; an
/// accepted request re-serialises to a line that parses to the same
/// request (what `pmsmctl` sends is what the daemon reads).
pub fn check_request(line: &[u8]) {
    match parse_request(line) {
        Ok(request) => {
            let again = serde_json::to_string(&request).expect("a Request serialises");
            let back = parse_request(again.as_bytes())
                .unwrap_or_else(|e| panic!("{request:?} re-serialised as {again} is refused: {e}"));
            assert_eq!(back, request, "{again}");
        }
        Err(e) => assert!(!e.reason.is_empty(), "{:?} without a reason", e.code),
    }
}

/// A line from the daemon as the client reads it: `from_str` on any text
/// never panics, and what it accepts re-serialises to a line that reads
/// back as the same line (compared as text: a telemetry value may be NaN,
/// written `null`, and NaN is not equal to itself).
pub fn check_server_message(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else {
        // The client reads lines into a String: not UTF-8 is an I/O error
        // before any parsing.
        return;
    };
    let Ok(message) = serde_json::from_str::<ServerMessage>(text) else {
        return;
    };
    let again = serde_json::to_string(&message).expect("a ServerMessage serialises");
    let back: ServerMessage = serde_json::from_str(&again)
        .unwrap_or_else(|e| panic!("{message:?} re-serialised as {again} does not read: {e}"));
    let twice = serde_json::to_string(&back).expect("a ServerMessage serialises");
    assert_eq!(twice, again, "{message:?}");
    if let ServerMessage::Reply(reply) = message {
        let _ = reply.into_result();
    }
}
