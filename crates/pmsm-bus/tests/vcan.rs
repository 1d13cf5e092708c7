//! SocketCAN on a real vcan0 (run inside the VM harness only: the host
//! kernel has no CAN). `cargo test -p pmsm-bus --features vcan --test vcan`
#![cfg(feature = "vcan")]

use pmsm_bus::{BusMedium, CanBus, IdFilter, RawFrame, SocketCanBus};
use std::time::{Duration, Instant};

/// The interface under test: `PMSM_VCAN` (the VM harness sets it), else vcan0.
fn ifname() -> String {
    std::env::var("PMSM_VCAN").unwrap_or_else(|_| "vcan0".to_owned())
}

fn far() -> Instant {
    Instant::now() + Duration::from_secs(5)
}

fn frame(id: u16, seq: u32) -> RawFrame {
    let b = seq.to_le_bytes();
    RawFrame::new(id, &[b[0], b[1], b[2], b[3], 0xC3]).unwrap()
}

#[test]
fn a_vcan_reports_no_bit_rate() {
    let bus = SocketCanBus::open(&ifname(), &[IdFilter::ACCEPT_NONE]).unwrap();
    assert_eq!(bus.medium(), BusMedium::SocketCan { bitrate_bps: None });
}

#[test]
fn two_sockets_exchange_frames_both_ways() {
    let mut drive = SocketCanBus::open(&ifname(), &[IdFilter::exact(0x200)]).unwrap();
    let mut ctl = SocketCanBus::open(&ifname(), &[IdFilter::exact(0x100)]).unwrap();
    for seq in 0..1000 {
        drive.send(&frame(0x100, seq)).unwrap();
        assert_eq!(ctl.recv_deadline(far()).unwrap(), Some(frame(0x100, seq)));
        ctl.send(&frame(0x200, seq)).unwrap();
        assert_eq!(drive.recv_deadline(far()).unwrap(), Some(frame(0x200, seq)));
    }
    // Neither heard itself.
    assert_eq!(drive.try_recv().unwrap(), None);
    assert_eq!(ctl.try_recv().unwrap(), None);
    assert_eq!(drive.stats().frames_sent, 1000);
    assert_eq!(ctl.stats().frames_received, 1000);
    assert_eq!(drive.stats().bits_sent, ctl.stats().bits_received);
}

#[test]
fn kernel_filters_hold() {
    let mut tx = SocketCanBus::open(&ifname(), &[IdFilter::ACCEPT_NONE]).unwrap();
    let mut rx = SocketCanBus::open(
        &ifname(),
        &[IdFilter {
            id: 0x310,
            mask: 0x7F0,
        }],
    )
    .unwrap();
    // Foreign ids first: if they leaked, they would be read first.
    tx.send(&frame(0x300, 1)).unwrap();
    tx.send(&frame(0x320, 2)).unwrap();
    tx.send(&frame(0x31A, 3)).unwrap();
    assert_eq!(rx.recv_deadline(far()).unwrap(), Some(frame(0x31A, 3)));
    let soon = Instant::now() + Duration::from_millis(50);
    assert_eq!(rx.recv_deadline(soon).unwrap(), None);
    assert_eq!(tx.try_recv().unwrap(), None);
}

#[test]
fn extended_frames_never_reach_a_filtered_socket() {
    use socketcan::{CanFrame, EmbeddedFrame, ExtendedId, Socket};
    let raw_tx = socketcan::CanSocket::open(&ifname()).unwrap();
    let mut rx = SocketCanBus::open(&ifname(), &[IdFilter::exact(0x055)]).unwrap();
    let ext = CanFrame::new(ExtendedId::new(0x055).unwrap(), &[1, 2]).unwrap();
    raw_tx.write_frame(&ext).unwrap();
    let std_frame = RawFrame::new(0x055, &[9]).unwrap();
    let mut tx = SocketCanBus::open(&ifname(), &[IdFilter::ACCEPT_NONE]).unwrap();
    tx.send(&std_frame).unwrap();
    assert_eq!(rx.recv_deadline(far()).unwrap(), Some(std_frame));
    assert_eq!(
        rx.stats().rx_skipped_frames,
        0,
        "the kernel filter drops it first"
    );
}

#[test]
fn recv_deadline_times_out() {
    let mut rx = SocketCanBus::open(&ifname(), &[IdFilter::exact(0x7FE)]).unwrap();
    let deadline = Instant::now() + Duration::from_millis(20);
    assert_eq!(rx.recv_deadline(deadline).unwrap(), None);
    assert!(Instant::now() >= deadline);
    assert_eq!(rx.recv_deadline(Instant::now()).unwrap(), None);
}

#[test]
fn no_foreign_frame_slips_in_while_opening() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let stop = Arc::new(AtomicBool::new(false));
    let flooding = Arc::clone(&stop);
    let flooder = std::thread::spawn(move || {
        let mut tx = SocketCanBus::open(&ifname(), &[IdFilter::ACCEPT_NONE]).unwrap();
        let mut seq = 0;
        while !flooding.load(Ordering::Relaxed) {
            // A full queue is fine here: the point is traffic, not delivery.
            let _ = tx.send(&frame(0x111, seq));
            seq += 1;
        }
    });
    for _ in 0..50 {
        let mut rx = SocketCanBus::open(&ifname(), &[IdFilter::exact(0x222)]).unwrap();
        std::thread::sleep(Duration::from_millis(1));
        assert_eq!(rx.try_recv().unwrap(), None, "a foreign frame got in");
    }
    stop.store(true, Ordering::Relaxed);
    flooder.join().unwrap();
}

/// A receiver that does not read while 20000 frames arrive loses some
/// (the socket's receive buffer is far smaller): `SO_RXQ_OVFL` reports
/// every one of them, so received + dropped is exactly what was sent.
/// The frames go out in bursts of 100 with a pause between: vcan hands
/// each to the kernel's per-CPU backlog (`netdev_max_backlog`, 1000), and
/// a burst beyond that is dropped there, before any socket, where no
/// socket's counter sees it.
#[test]
fn receive_queue_drops_are_counted_from_so_rxq_ovfl() {
    use pmsm_bus::{BusError, BusEvents};
    let mut tx = SocketCanBus::open(&ifname(), &[IdFilter::ACCEPT_NONE]).unwrap();
    let mut rx = SocketCanBus::open(&ifname(), &[IdFilter::exact(0x300)]).unwrap();
    let mut sent = 0u64;
    for seq in 0..20_000 {
        if seq % 100 == 0 {
            std::thread::sleep(Duration::from_micros(500));
        }
        match tx.send(&frame(0x300, seq)) {
            Ok(()) => sent += 1,
            // vcan has no transmit queue to fill, but stay honest if it did.
            Err(BusError::TxOverrun) | Err(BusError::QueueFull) => {}
            Err(e) => panic!("{e}"),
        }
    }
    // The kernel reports the drops with the next frame it queues: the
    // frames kept in the full queue carry only the drops before them. So
    // the queue is read empty first (once the backlog has been delivered),
    // and then one more frame, which finds room, carries the final count.
    std::thread::sleep(Duration::from_millis(50));
    let mut received = 0u64;
    while rx.try_recv().unwrap().is_some() {
        received += 1;
    }
    tx.send(&frame(0x300, u32::MAX)).unwrap();
    sent += 1;
    while let Some(f) = rx
        .recv_deadline(Instant::now() + Duration::from_millis(200))
        .unwrap()
    {
        received += 1;
        if f == frame(0x300, u32::MAX) {
            break;
        }
    }
    let drops = rx.stats().rx_queue_full_drops;
    assert!(
        drops > 0,
        "the flood overflowed nothing: {received} received"
    );
    assert_eq!(received + drops, sent);
    assert!(rx.take_events().contains(BusEvents::RX_QUEUE_OVERFLOW));
}

/// Error frames are subscribed to, but a vcan never sends one: traffic
/// alone raises no bus event and leaves the bus error-active.
#[test]
fn a_quiet_vcan_raises_no_bus_event() {
    use pmsm_bus::{BusCondition, BusEvents};
    let mut tx = SocketCanBus::open(&ifname(), &[IdFilter::ACCEPT_NONE]).unwrap();
    let mut rx = SocketCanBus::open(&ifname(), &[IdFilter::exact(0x301)]).unwrap();
    tx.send(&frame(0x301, 1)).unwrap();
    assert_eq!(rx.recv_deadline(far()).unwrap(), Some(frame(0x301, 1)));
    assert_eq!(rx.take_events(), BusEvents::NONE);
    assert_eq!(rx.condition(), BusCondition::ErrorActive);
    assert_eq!(rx.stats().error_frames, 0);
}
