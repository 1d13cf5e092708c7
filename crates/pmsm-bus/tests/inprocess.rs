//! The in-process bus between threads: what a real bus guarantees.

use pmsm_bus::{
    frame_bits, BitTiming, BusError, CanBus, Delivery, FaultAction, FaultConfig, FaultyBus,
    IdFilter, InProcessBus, InProcessConfig, RawFrame, SeededFaults,
};
use std::thread;
use std::time::{Duration, Instant};

fn frame(id: u16, seq: u32) -> RawFrame {
    let b = seq.to_le_bytes();
    RawFrame::new(id, &[b[0], b[1], b[2], b[3], 0xA5, 0x5A, id as u8, 0xFF]).unwrap()
}

fn far() -> Instant {
    Instant::now() + Duration::from_secs(30)
}

#[test]
fn frames_arrive_intact_and_in_order_across_threads() {
    const N: u32 = 20_000;
    let bus = InProcessBus::new(InProcessConfig {
        queue_capacity: 64,
        ..Default::default()
    });
    let mut drive = bus.endpoint(&[IdFilter::exact(0x100)]);
    let mut controller = bus.endpoint(&[IdFilter::exact(0x200)]);
    // The controller answers each command with a feedback frame: a round
    // trip per frame, so the small queue never overflows.
    let ctl = thread::spawn(move || {
        for seq in 0..N {
            let got = controller.recv_deadline(far()).unwrap().unwrap();
            assert_eq!(got, frame(0x200, seq));
            controller.send(&frame(0x100, seq)).unwrap();
        }
        controller.stats()
    });
    for seq in 0..N {
        drive.send(&frame(0x200, seq)).unwrap();
        let back = drive.recv_deadline(far()).unwrap().unwrap();
        assert_eq!(back, frame(0x100, seq));
    }
    let ctl_stats = ctl.join().unwrap();
    let drive_stats = drive.stats();
    assert_eq!(drive_stats.frames_sent, u64::from(N));
    assert_eq!(drive_stats.frames_received, u64::from(N));
    assert_eq!(ctl_stats.frames_received, u64::from(N));
    assert_eq!(
        drive_stats.rx_queue_full_drops + ctl_stats.rx_queue_full_drops,
        0
    );
    assert_eq!(drive_stats.bits_sent, ctl_stats.bits_received);
    assert_eq!(bus.frames_carried(), 2 * u64::from(N));
}

#[test]
fn streaming_one_way_keeps_order() {
    const N: u32 = 5_000;
    let bus = InProcessBus::new(InProcessConfig {
        queue_capacity: N as usize,
        ..Default::default()
    });
    let mut tx = bus.endpoint(&[IdFilter::ACCEPT_NONE]);
    let mut rx = bus.endpoint(&[]);
    let sender = thread::spawn(move || {
        for seq in 0..N {
            tx.send(&frame(0x300, seq)).unwrap();
        }
    });
    for seq in 0..N {
        assert_eq!(rx.recv_deadline(far()).unwrap(), Some(frame(0x300, seq)));
    }
    sender.join().unwrap();
    assert_eq!(rx.try_recv().unwrap(), None);
}

#[test]
fn filters_select_and_sender_does_not_hear_itself() {
    let bus = InProcessBus::new(InProcessConfig::default());
    let mut a = bus.endpoint(&[]); // hears everything but itself
    let mut group = bus.endpoint(&[IdFilter {
        id: 0x120,
        mask: 0x7F0,
    }]);
    let mut exact = bus.endpoint(&[IdFilter::exact(0x7FF), IdFilter::exact(0x001)]);
    for id in [0x120, 0x12F, 0x130, 0x001, 0x7FF, 0x000] {
        a.send(&frame(id, 0)).unwrap();
    }
    assert_eq!(a.try_recv().unwrap(), None, "the sender heard itself");
    let ids = |ep: &mut pmsm_bus::InProcessEndpoint| {
        let mut v = Vec::new();
        while let Some(f) = ep.try_recv().unwrap() {
            v.push(f.id);
        }
        v
    };
    assert_eq!(ids(&mut group), vec![0x120, 0x12F]);
    assert_eq!(ids(&mut exact), vec![0x001, 0x7FF]);
    // And the other way: `a` hears the others.
    exact.send(&frame(0x555, 1)).unwrap();
    assert_eq!(a.try_recv().unwrap(), Some(frame(0x555, 1)));
    assert_eq!(ids(&mut group), Vec::<u16>::new());
}

#[test]
fn a_full_queue_drops_and_counts() {
    let bus = InProcessBus::new(InProcessConfig {
        queue_capacity: 4,
        ..Default::default()
    });
    let mut tx = bus.endpoint(&[IdFilter::ACCEPT_NONE]);
    let mut slow = bus.endpoint(&[]);
    let mut fast = bus.endpoint(&[]);
    for seq in 0..10 {
        // A full receiver never stalls the sender (no back-pressure on CAN).
        tx.send(&frame(0x10, seq)).unwrap();
        assert_eq!(fast.try_recv().unwrap(), Some(frame(0x10, seq)));
    }
    assert_eq!(slow.stats().rx_queue_full_drops, 6);
    // The oldest four were kept, as a socket buffer keeps them.
    for seq in 0..4 {
        assert_eq!(slow.try_recv().unwrap(), Some(frame(0x10, seq)));
    }
    assert_eq!(slow.try_recv().unwrap(), None);
    assert_eq!(fast.stats().rx_queue_full_drops, 0);
    assert_eq!(tx.stats().frames_sent, 10);
}

#[test]
fn recv_deadline_times_out_with_none() {
    let bus = InProcessBus::new(InProcessConfig::default());
    let mut a = bus.endpoint(&[]);
    let _b = bus.endpoint(&[]);
    let deadline = Instant::now() + Duration::from_millis(5);
    assert_eq!(a.recv_deadline(deadline).unwrap(), None);
    // A deadline already past is a plain poll.
    assert_eq!(a.recv_deadline(Instant::now()).unwrap(), None);
    assert_eq!(a.try_recv().unwrap(), None);
}

#[test]
fn bit_count_of_known_frames() {
    // All-dominant frame: 34 stuffable zeros get 6 stuff bits, + 13 tail.
    assert_eq!(frame_bits(&RawFrame::new(0, &[]).unwrap()), 53);
    // 8 data bytes: 111 bits before stuffing; worst case 135.
    let f = RawFrame::new(0x101, &[0x55; 8]).unwrap();
    let bits = frame_bits(&f);
    assert!((111..=135).contains(&bits), "{bits}");
    // Alternating payload adds no stuff bits inside the data.
    assert_eq!(bits, 111 + stuff_bits_outside_data(&f));
}

/// Stuff bits of SOF..DLC and the CRC of a frame whose payload is 0x55..:
/// computed by the long way (a list of levels), for the test above.
fn stuff_bits_outside_data(f: &RawFrame) -> u32 {
    fn push(levels: &mut Vec<u8>, v: u32, w: u32) {
        (0..w).rev().for_each(|i| levels.push(((v >> i) & 1) as u8));
    }
    let mut levels: Vec<u8> = Vec::new();
    push(&mut levels, 0, 1);
    push(&mut levels, u32::from(f.id), 11);
    push(&mut levels, 0, 3);
    push(&mut levels, u32::from(f.len), 4);
    for &b in f.payload() {
        push(&mut levels, u32::from(b), 8);
    }
    let mut crc: u32 = 0;
    for &bit in levels.iter() {
        let fb = u32::from(bit) ^ ((crc >> 14) & 1);
        crc = (crc << 1) & 0x7FFF;
        if fb == 1 {
            crc ^= 0x4599;
        }
    }
    push(&mut levels, crc, 15);
    let (mut stuff, mut run, mut last) = (0, 0, 2u8);
    for &b in &levels {
        if b == last {
            run += 1;
        } else {
            last = b;
            run = 1;
        }
        if run == 5 {
            stuff += 1;
            last ^= 1;
            run = 1;
        }
    }
    stuff
}

#[test]
fn twenty_khz_command_plus_feedback_overloads_classical_can() {
    let timing = BitTiming::CLASSICAL_1M;
    let f = RawFrame::new(0x101, &[0x12, 0x34, 0x56, 0x78, 0x9A, 0xBC, 0xDE, 0xF0]).unwrap();
    let load = timing.load_at_rate(&f, 40_000.0);
    assert!(
        load > 1.0,
        "40 000 frames/s of 8 bytes fit in 1 Mbit/s? load {load}"
    );
    assert!(load > 4.0, "at least 111 bits each: {load}");
    // What the bus can carry is about 7 700 to 9 000 such frames per second.
    let max = timing.max_frame_rate(&f);
    assert!((7_400.0..=9_100.0).contains(&max), "{max}");
}

#[test]
fn accumulated_bus_time_is_exact() {
    let timing = BitTiming {
        bitrate_bps: 500_000,
    };
    let bus = InProcessBus::new(InProcessConfig {
        bit_timing: Some(timing),
        ..Default::default()
    });
    let mut a = bus.endpoint(&[]);
    let mut b = bus.endpoint(&[]);
    let mut bits = 0u64;
    for seq in 0..100 {
        let f = frame(0x42, seq);
        bits += u64::from(frame_bits(&f));
        a.send(&f).unwrap();
        assert!(b.try_recv().unwrap().is_some());
    }
    assert_eq!(bus.bits_carried(), bits);
    assert_eq!(bus.bus_time(), Some(Duration::from_nanos(bits * 2_000)));
    assert_eq!(a.stats().bits_sent, bits);
    assert_eq!(b.stats().bits_received, bits);
    let mut meter = bus.load_meter().unwrap();
    a.send(&frame(0x42, 0)).unwrap();
    thread::sleep(Duration::from_millis(2));
    let load = meter.update(bus.bits_carried(), Instant::now()).unwrap();
    // One frame in at least 2 ms on a 500 kbit/s bus: under 15 %.
    assert!(load > 0.0 && load < 0.15, "{load}");
}

#[test]
fn after_transmission_delivers_nothing_before_its_time() {
    let timing = BitTiming {
        bitrate_bps: 10_000, // slow: a frame takes >= 5 ms
    };
    let bus = InProcessBus::new(InProcessConfig {
        queue_capacity: 8,
        bit_timing: Some(timing),
        delivery: Delivery::AfterTransmission,
    });
    let mut a = bus.endpoint(&[]);
    let mut b = bus.endpoint(&[]);
    let f = frame(0x7, 7);
    let sent = Instant::now();
    a.send(&f).unwrap();
    // Right after sending, the frame is still on the wire (unless this
    // thread was descheduled for the whole frame time).
    if sent.elapsed() < timing.frame_time(&f) {
        let early = b.try_recv().unwrap();
        if sent.elapsed() < timing.frame_time(&f) {
            assert_eq!(early, None);
        }
    }
    assert_eq!(b.recv_deadline(far()).unwrap(), Some(f));
    assert!(sent.elapsed() >= timing.frame_time(&f));
}

fn faulty_pair(
    cfg: FaultConfig,
) -> (
    FaultyBus<pmsm_bus::InProcessEndpoint>,
    pmsm_bus::InProcessEndpoint,
) {
    let bus = InProcessBus::new(InProcessConfig {
        queue_capacity: 4096,
        ..Default::default()
    });
    let tx = FaultyBus::new(
        bus.endpoint(&[IdFilter::ACCEPT_NONE]),
        SeededFaults::new(cfg).unwrap(),
    );
    let rx = bus.endpoint(&[]);
    (tx, rx)
}

/// Sends frames 0..n and returns what arrived, in order.
fn run_faults(cfg: FaultConfig, n: u32) -> (Vec<RawFrame>, pmsm_bus::BusStats) {
    let (mut tx, mut rx) = faulty_pair(cfg);
    for seq in 0..n {
        tx.send(&frame(0x100, seq)).unwrap();
    }
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_millis(50);
    while got.len() < n as usize {
        // Delayed frames go out when the sender next touches the bus.
        let _ = tx.try_recv().unwrap();
        match rx
            .recv_deadline((Instant::now() + Duration::from_millis(1)).min(deadline))
            .unwrap()
        {
            Some(f) => got.push(f),
            None if Instant::now() >= deadline => break,
            None => {}
        }
    }
    (got, tx.stats())
}

#[test]
fn drops_are_deterministic_with_a_seed() {
    let cfg = FaultConfig {
        drop_probability: 0.3,
        seed: 1234,
        ..Default::default()
    };
    let (first, stats) = run_faults(cfg, 1000);
    let (second, _) = run_faults(cfg, 1000);
    assert_eq!(first, second);
    assert_eq!(stats.fault_drops as usize, 1000 - first.len());
    assert_eq!(stats.frames_sent as usize, first.len());
    assert!(
        (220..=380).contains(&stats.fault_drops),
        "{}",
        stats.fault_drops
    );
    let (other_seed, _) = run_faults(FaultConfig { seed: 99, ..cfg }, 1000);
    assert_ne!(first, other_seed);
    // What survives keeps its order.
    let seqs: Vec<u32> = first
        .iter()
        .map(|f| u32::from_le_bytes(f.data[..4].try_into().unwrap()))
        .collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]));
}

#[test]
fn corruption_is_deterministic_and_counted() {
    let cfg = FaultConfig {
        corrupt_probability: 0.25,
        seed: 5,
        ..Default::default()
    };
    let (first, stats) = run_faults(cfg, 400);
    let (second, _) = run_faults(cfg, 400);
    assert_eq!(first, second);
    assert_eq!(first.len(), 400);
    let corrupted = first
        .iter()
        .enumerate()
        .filter(|(seq, f)| **f != frame(0x100, *seq as u32))
        .count();
    assert_eq!(corrupted as u64, stats.fault_corruptions);
    assert!((60..=140).contains(&corrupted), "{corrupted}");
}

#[test]
fn delays_reorder_deterministically() {
    let cfg = FaultConfig {
        delay: Some(FaultConfig::delay_periods(40)), // 2 ms
        delay_probability: 0.2,
        seed: 77,
        ..Default::default()
    };
    let (first, stats) = run_faults(cfg, 200);
    assert_eq!(first.len(), 200, "delayed frames still arrive");
    assert!(stats.fault_delays > 10, "{}", stats.fault_delays);
    assert_eq!(stats.fault_delayed_lost, 0);
    let seqs: Vec<u32> = first
        .iter()
        .map(|f| u32::from_le_bytes(f.data[..4].try_into().unwrap()))
        .collect();
    assert!(
        seqs.windows(2).any(|w| w[0] > w[1]),
        "a delayed frame should arrive late"
    );
    let mut sorted = seqs.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, (0..200).collect::<Vec<u32>>());
    // The same seed delays the same frames: replay the decisions alone.
    let mut a = SeededFaults::new(cfg).unwrap();
    let mut b = SeededFaults::new(cfg).unwrap();
    use pmsm_bus::FaultHook;
    for seq in 0..200 {
        let (mut fa, mut fb) = (frame(0x100, seq), frame(0x100, seq));
        assert_eq!(a.on_frame(&mut fa), b.on_frame(&mut fb));
    }
}

#[test]
fn delayed_frame_wakes_recv_deadline_of_its_sender_side() {
    // A custom hook: delay the first frame by 3 ms, deliver the rest.
    let bus = InProcessBus::new(InProcessConfig::default());
    let mut first = true;
    let hook = move |_: &mut RawFrame| {
        if std::mem::take(&mut first) {
            FaultAction::Delay(Duration::from_millis(3))
        } else {
            FaultAction::Deliver
        }
    };
    let mut tx = FaultyBus::new(bus.endpoint(&[]), hook);
    let mut rx = bus.endpoint(&[]);
    tx.send(&frame(1, 0)).unwrap();
    tx.send(&frame(1, 1)).unwrap();
    assert_eq!(tx.delayed_frames(), 1);
    assert_eq!(rx.try_recv().unwrap(), Some(frame(1, 1)));
    // The sender waiting for its own replies flushes the delayed frame.
    assert_eq!(
        tx.recv_deadline(Instant::now() + Duration::from_millis(20))
            .unwrap(),
        None
    );
    assert_eq!(tx.delayed_frames(), 0);
    assert_eq!(rx.try_recv().unwrap(), Some(frame(1, 0)));
}

#[test]
fn a_full_delay_line_loses_and_counts() {
    let bus = InProcessBus::new(InProcessConfig::default());
    let hook = |_: &mut RawFrame| FaultAction::Delay(Duration::from_secs(60));
    let mut tx = FaultyBus::with_delay_capacity(bus.endpoint(&[]), hook, 2);
    let _rx = bus.endpoint(&[]);
    for seq in 0..5 {
        tx.send(&frame(1, seq)).unwrap();
    }
    let s = tx.stats();
    assert_eq!((s.fault_delays, s.fault_delayed_lost), (5, 3));
    assert!(matches!(
        tx.send(&RawFrame {
            id: 0x900,
            len: 0,
            data: [0; 8]
        }),
        Err(BusError::InvalidFrame { .. })
    ));
}

#[test]
fn injected_bus_off_fails_sends_deafens_and_restarts() {
    use pmsm_bus::{BusCondition, BusEvents};
    let bus = InProcessBus::new(InProcessConfig::default());
    let mut a = bus.endpoint(&[]);
    let mut b = bus.endpoint(&[]);
    let inject = b.fault_injector();
    assert_eq!(b.take_events(), BusEvents::NONE);
    inject.set_bus_off(true);
    // Bus-off: b hears nothing, and its sends fail as ENOBUFS would.
    a.send(&frame(0x10, 1)).unwrap();
    assert_eq!(b.try_recv().unwrap(), None);
    assert!(matches!(b.send(&frame(0x11, 1)), Err(BusError::TxOverrun)));
    assert_eq!(b.condition(), BusCondition::BusOff);
    assert_eq!(b.take_events(), BusEvents::BUS_OFF | BusEvents::TX_OVERRUN);
    assert_eq!(b.take_events(), BusEvents::NONE, "each event once");
    inject.set_bus_off(false);
    a.send(&frame(0x10, 2)).unwrap();
    assert_eq!(b.try_recv().unwrap(), Some(frame(0x10, 2)));
    assert_eq!(b.take_events(), BusEvents::RESTARTED);
    assert_eq!(b.condition(), BusCondition::ErrorActive);
    b.send(&frame(0x11, 2)).unwrap();
    let s = b.stats();
    assert_eq!(
        (s.bus_off_events, s.controller_restarts, s.tx_overruns),
        (1, 1, 1)
    );
}

#[test]
fn injected_interface_down_fails_once_on_receive_and_recovers() {
    use pmsm_bus::{BusCondition, BusEvents};
    let bus = InProcessBus::new(InProcessConfig::default());
    let mut a = bus.endpoint(&[]);
    let mut b = bus.endpoint(&[]);
    let inject = b.fault_injector();
    inject.set_interface_down(true);
    a.send(&frame(0x10, 1)).unwrap();
    assert!(matches!(
        b.try_recv(),
        Err(BusError::InterfaceDown { errno }) if errno == libc_enetdown()
    ));
    // Reported once, like a socket's pending error; then nothing arrives.
    assert_eq!(b.try_recv().unwrap(), None);
    assert!(matches!(
        b.send(&frame(0x11, 1)),
        Err(BusError::InterfaceDown { .. })
    ));
    assert_eq!(b.condition(), BusCondition::InterfaceDown);
    assert!(b.take_events().contains(BusEvents::INTERFACE_DOWN));
    inject.set_interface_down(false);
    b.send(&frame(0x11, 2)).unwrap();
    assert_eq!(b.condition(), BusCondition::ErrorActive);
    assert_eq!(a.try_recv().unwrap(), Some(frame(0x11, 2)));
    assert_eq!(b.stats().interface_down_errors, 2);
}

fn libc_enetdown() -> i32 {
    // ENETDOWN on Linux (asm-generic/errno.h).
    100
}

#[test]
fn injected_warnings_and_overruns_are_reported_and_queue_drops_raise_an_event() {
    use pmsm_bus::{BusCondition, BusEvents};
    let bus = InProcessBus::new(InProcessConfig {
        queue_capacity: 2,
        ..Default::default()
    });
    let mut a = bus.endpoint(&[]);
    let mut b = bus.endpoint(&[]);
    let inject = a.fault_injector();
    inject.raise(BusEvents::ERROR_PASSIVE);
    inject.set_tx_overrun(true);
    assert!(matches!(a.send(&frame(0x10, 1)), Err(BusError::TxOverrun)));
    assert_eq!(a.condition(), BusCondition::ErrorPassive);
    assert_eq!(
        a.take_events(),
        BusEvents::ERROR_PASSIVE | BusEvents::TX_OVERRUN
    );
    inject.set_tx_overrun(false);
    for i in 0..5 {
        a.send(&frame(0x10, i)).unwrap();
    }
    assert_eq!(b.take_events(), BusEvents::RX_QUEUE_OVERFLOW);
    assert_eq!(b.stats().rx_queue_full_drops, 3);
    assert_eq!(b.take_events(), BusEvents::NONE);
    assert_eq!(a.stats().error_passive_events, 1);
}

/// Sends frames 0..n through `spec`'s faults (no delays): every frame that
/// arrived, in order, and the sender's counters.
fn run_spec(spec: &str, n: u32) -> (Vec<RawFrame>, pmsm_bus::BusStats) {
    let (mut tx, mut rx) = faulty_pair(spec.parse().unwrap());
    for seq in 0..n {
        tx.send(&frame(0x100, seq)).unwrap();
    }
    let mut got = Vec::new();
    while let Some(f) = rx.try_recv().unwrap() {
        got.push(f);
    }
    (got, tx.stats())
}

fn seq_of(f: &RawFrame) -> u32 {
    u32::from_le_bytes(f.data[..4].try_into().unwrap())
}

#[test]
fn duplicated_frames_arrive_twice_back_to_back() {
    let (got, stats) = run_spec("duplicate=1", 10);
    let seqs: Vec<u32> = got.iter().map(seq_of).collect();
    let twice: Vec<u32> = (0..10).flat_map(|s| [s, s]).collect();
    assert_eq!(seqs, twice);
    assert_eq!((stats.fault_duplicates, stats.frames_sent), (10, 20));
    // A fraction: about p of the frames, the same ones for a seed.
    let (a, s) = run_spec("duplicate=0.1,seed=5", 2000);
    assert_eq!(a, run_spec("duplicate=0.1,seed=5", 2000).0);
    assert_eq!(a.len() as u64, 2000 + s.fault_duplicates);
    assert!((120..=280).contains(&s.fault_duplicates), "{s:?}");
}

#[test]
fn a_reordered_frame_goes_out_after_the_next_one() {
    let (got, stats) = run_spec("reorder=1", 6);
    let seqs: Vec<u32> = got.iter().map(seq_of).collect();
    assert_eq!(seqs, [1, 0, 3, 2, 5, 4]);
    assert_eq!(stats.fault_reorders, 3);
    // The last frame held waits for a next one: none comes, it stays held.
    let (got, stats) = run_spec("reorder=1", 5);
    assert_eq!(got.iter().map(seq_of).collect::<Vec<_>>(), [1, 0, 3, 2]);
    assert_eq!(stats.fault_reorders, 3);
}

#[test]
fn a_length_fault_changes_the_dlc_cutting_or_padding_with_zeros() {
    let (got, stats) = run_spec("length=1,seed=3", 500);
    assert_eq!(got.len(), 500);
    assert_eq!(stats.fault_length_changes, 500);
    assert_eq!(stats.fault_corruptions, 0);
    let mut lens = [0u32; 9];
    for (seq, f) in got.iter().enumerate() {
        let original = frame(0x100, seq as u32);
        assert_ne!(f.len, original.len);
        let kept = usize::from(f.len.min(original.len));
        assert_eq!(f.data[..kept], original.data[..kept]);
        assert!(f.data[kept..].iter().all(|&b| b == 0));
        lens[usize::from(f.len)] += 1;
    }
    // Every other length (0..=7 from 8) shows up.
    assert!(lens[..8].iter().all(|&n| n > 20), "{lens:?}");
}

#[test]
fn a_silence_window_drops_every_frame_in_it() {
    let (got, stats) = run_spec("silence=3+4", 10);
    assert_eq!(
        got.iter().map(seq_of).collect::<Vec<_>>(),
        [0, 1, 6, 7, 8, 9]
    );
    assert_eq!(stats.fault_drops, 4);
}

#[test]
fn a_flood_follows_each_frame_with_foreign_ids() {
    let bus = InProcessBus::new(InProcessConfig {
        queue_capacity: 4096,
        ..Default::default()
    });
    let mut tx = FaultyBus::new(
        bus.endpoint(&[IdFilter::ACCEPT_NONE]),
        SeededFaults::new("flood=3,seed=9".parse().unwrap()).unwrap(),
    );
    let mut all = bus.endpoint(&[]);
    let mut filtered = bus.endpoint(&[IdFilter::exact(0x100)]);
    for seq in 0..100 {
        tx.send(&frame(0x100, seq)).unwrap();
    }
    let mut got = Vec::new();
    while let Some(f) = all.try_recv().unwrap() {
        got.push(f);
    }
    assert_eq!(got.len(), 400);
    assert_eq!(tx.stats().fault_flood_frames, 300);
    for (i, chunk) in got.chunks(4).enumerate() {
        assert_eq!(seq_of(&chunk[0]), i as u32);
        for foreign in &chunk[1..] {
            assert_eq!(
                pmsm_protocol::Function::of_id(foreign.id),
                None,
                "{foreign:?}"
            );
            assert!(foreign.len <= 8);
        }
    }
    let lens: std::collections::BTreeSet<u8> = got.iter().map(|f| f.len).collect();
    assert!(lens.len() >= 8, "random lengths: {lens:?}");
    // A node whose acceptance filter takes only its ids sees none of it.
    let mut mine = 0;
    while let Some(f) = filtered.try_recv().unwrap() {
        assert_eq!(f.id, 0x100);
        mine += 1;
    }
    assert_eq!(mine, 100);
}
