//! The emulated drive's frame handling (`pmsm-emu`): any sequence of frames
//! at any times, on one drive, in either mode.

use crate::frames::{raw_frame_from_bytes, RAW_FRAME_INPUT_LEN};
use pmsm_emu::{EmuConfig, EmuMode, Emulator, Event};
use pmsm_protocol::{Frame, NodeId, RawFrame};

/// Bytes of one step: a raw frame (see [`raw_frame_from_bytes`]), the time
/// since the previous step (u16 LE, in 10 ns: at most 655 us, 13 periods),
/// and a flag byte.
pub const STEP_LEN: usize = RAW_FRAME_INPUT_LEN + 3;
/// Steps read from one input, at most. Each Command advances the plant by
/// the time since the last one: with the bounded time step an input costs
/// at most a few thousand periods of the model, so the fuzzer runs
/// thousands of inputs a second. (A stall of over a second, which the
/// emulator cuts to one, is its unit tests' business: one such advance
/// costs 20 000 periods.)
pub const MAX_STEPS: usize = 256;
/// Flag bit: call `tick` (free-running housekeeping) before the frame.
pub const FLAG_TICK: u8 = 1 << 0;

/// The node the fuzzed drive is.
pub const DRIVE_NODE: u8 = 1;

/// Feeds the steps of `input` (byte 0: mode, bit 0 set = free-running) to
/// one emulator. Never panics; sends only frames that decode, from its own
/// node; and a frame it must not act on — one that does not decode, or is
/// for another node, or of a function a drive does not take — changes
/// nothing: no frame sent, the plant neither advanced nor given another
/// vector (a lockstep watchdog trip on bad Commands may put the gates off,
/// which is its safe reaction, never a vector).
pub fn check_emulator(input: &[u8]) {
    let Some((&mode, steps)) = input.split_first() else {
        return;
    };
    let node = NodeId::new(DRIVE_NODE).expect("a drive node");
    let cfg = EmuConfig {
        node,
        mode: if mode & 1 != 0 {
            EmuMode::FreeRunning
        } else {
            EmuMode::Lockstep
        },
        // Small, so that runs outgrow their trace too.
        trace_capacity: 64,
        // Short, so that fuzzed inputs reach the trip and its recovery.
        watchdog_periods: 4,
        ..EmuConfig::default()
    };
    let mut emu = Emulator::new(cfg).expect("the default config with a drive node is valid");
    let mut now_ns: u64 = 1_000_000_000;
    let mut sent: Vec<RawFrame> = Vec::new();
    for step in steps.chunks(STEP_LEN).take(MAX_STEPS) {
        let raw = raw_frame_from_bytes(step);
        let byte = |i: usize| step.get(i).copied().unwrap_or(0);
        let dt_ns = u64::from(u16::from_le_bytes([byte(11), byte(12)])) * 10;
        let flags = byte(13);
        now_ns += dt_ns;
        let mut send = |f: &RawFrame| {
            sent.push(*f);
            true
        };
        if flags & FLAG_TICK != 0 && emu.tick(now_ns, &mut send).is_err() {
            // The plant refused the advance (a run failing loudly is an
            // outcome, not a crash): this input ends here.
            return;
        }
        check_sent(&sent, node);
        sent.clear();

        let acted_on = match Frame::decode(&raw) {
            Ok((n, Frame::Command(_) | Frame::LoadCommand(_))) => n == node,
            Ok((n, Frame::Heartbeat(_))) => n == NodeId::CONTROLLER,
            _ => false,
        };
        let before = (emu.plant().time_s(), emu.plant().sample());
        let latched_before = emu.plant().latched_command();
        let stats_before = emu.stats();
        let mut send = |f: &RawFrame| {
            sent.push(*f);
            true
        };
        let event = emu.handle_frame(&raw, now_ns, &mut send);
        if !acted_on {
            assert!(matches!(event, Ok(Event::None)), "{raw:?}: {event:?}");
            assert!(sent.is_empty(), "answered {raw:?} with {sent:?}");
            assert_eq!(
                (emu.plant().time_s(), emu.plant().sample()),
                before,
                "the plant moved on {raw:?}"
            );
            let latched = emu.plant().latched_command();
            assert!(
                latched == latched_before || latched.is_gates_off(),
                "{raw:?} changed the inverter from {latched_before:?} to {latched:?}"
            );
            let stats = emu.stats();
            assert_eq!(stats.commands, stats_before.commands, "{raw:?}");
            assert_eq!(stats.load_commands, stats_before.load_commands, "{raw:?}");
        }
        let Ok(event) = event else {
            // A frame the drive acted on made the plant refuse to advance.
            return;
        };
        if event == Event::RunEnded {
            emu.acknowledge_stop(&mut |f: &RawFrame| {
                sent.push(*f);
                true
            });
        }
        check_sent(&sent, node);
        sent.clear();
    }
    emu.finish();
}

/// What the drive sends decodes, and comes from its own node.
fn check_sent(sent: &[RawFrame], node: NodeId) {
    for f in sent {
        match Frame::decode(f) {
            Ok((n, _)) => assert_eq!(n, node, "sent {f:?} as node {n}"),
            Err(e) => panic!("the drive sent {f:?}, which does not decode: {e}"),
        }
    }
}
