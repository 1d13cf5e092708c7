//! send and recv allocate nothing once set up: a counting global allocator
//! counts the allocations of the threads that arm it. One test in this
//! file, so no other test's allocations get in the way.

use pmsm_bus::{
    BitTiming, CanBus, Delivery, FaultConfig, FaultyBus, IdFilter, InProcessBus, InProcessConfig,
    RawFrame, SeededFaults,
};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Barrier};
use std::thread;
use std::time::{Duration, Instant};

struct CountingAlloc;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

fn count_if_armed() {
    // try_with: the thread-local may be gone while a thread exits.
    if ARMED.try_with(|a| a.get()).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator, only counting on the side.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_if_armed();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_if_armed();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_if_armed();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn arm(on: bool) {
    ARMED.with(|a| a.set(on));
}

const ROUNDS: u32 = 5_000;

fn command(seq: u32) -> RawFrame {
    let b = seq.to_le_bytes();
    RawFrame::new(0x100, &[b[0], b[1], b[2], b[3], 1, 2, 3, 4]).unwrap()
}

/// Frames exchanged before counting starts: the first blocking receive of
/// a thread sets up crossbeam's per-thread waker context (cached after).
const WARM_UP: u32 = 100;

/// A thread's first blocking receive sets up crossbeam's per-thread wait
/// context: each thread of the test makes it at its start, as the
/// real-time loop does (the endpoints' own waiter lists are made when they
/// are created). The warm-up alone does not guarantee it: on a loaded
/// machine every early receive may find its frame already waiting.
fn prime_thread() {
    pmsm_bus::prepare_thread_for_realtime();
}

/// Ping-pong between two threads through `bus`; counts allocations of the
/// steady state, after the warm-up.
fn steady_state_allocations(config: InProcessConfig, faults: Option<FaultConfig>) -> u64 {
    let bus = InProcessBus::new(config);
    let drive: Box<dyn CanBus> = match faults {
        Some(cfg) => Box::new(FaultyBus::new(
            bus.endpoint(&[IdFilter::exact(0x200)]),
            SeededFaults::new(cfg).unwrap(),
        )),
        None => Box::new(bus.endpoint(&[IdFilter::exact(0x200)])),
    };
    let mut drive = drive;
    let mut ctl = bus.endpoint(&[IdFilter::exact(0x100)]);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    // The echo thread stops counting (and then ends) on its own, on a
    // receive timeout, after the main thread is done: what closing the bus
    // does is not part of the steady state.
    let counting = Arc::new(AtomicBool::new(true));
    let still_counting = Arc::clone(&counting);
    let echo_ready = Arc::new(Barrier::new(2));
    let ready = Arc::clone(&echo_ready);
    let echo = thread::spawn(move || {
        prime_thread();
        ready.wait();
        let mut answered = 0;
        loop {
            let deadline = Instant::now() + Duration::from_millis(1);
            match ctl.recv_deadline(deadline) {
                Ok(Some(mut f)) => {
                    f.id = 0x200;
                    if ctl.send(&f).is_err() {
                        break;
                    }
                    answered += 1;
                    if answered == WARM_UP {
                        arm(true);
                    }
                }
                Ok(None) if still_counting.load(Ordering::SeqCst) => {}
                Ok(None) | Err(_) => break,
            }
        }
        arm(false);
    });
    prime_thread();
    echo_ready.wait();
    let mut received = 0;
    for seq in 0..ROUNDS {
        drive.send(&command(seq)).unwrap();
        let deadline = Instant::now() + Duration::from_millis(2);
        if drive.recv_deadline(deadline).unwrap().is_some() {
            received += 1;
        }
        while drive.try_recv().unwrap().is_some() {
            received += 1;
        }
        if seq + 1 == WARM_UP {
            arm(true);
        }
    }
    arm(false);
    counting.store(false, Ordering::SeqCst);
    echo.join().unwrap();
    let counted = ALLOCATIONS.load(Ordering::SeqCst) - before;
    bus.close();
    assert!(received > 0);
    counted
}

#[test]
fn send_and_recv_do_not_allocate() {
    let plain = steady_state_allocations(InProcessConfig::default(), None);
    assert_eq!(plain, 0, "allocations on the immediate bus");
    let timed = steady_state_allocations(
        InProcessConfig {
            queue_capacity: 64,
            bit_timing: Some(BitTiming {
                bitrate_bps: 5_000_000,
            }),
            delivery: Delivery::AfterTransmission,
        },
        None,
    );
    assert_eq!(timed, 0, "allocations with the bit-timing model");
    let faulty = steady_state_allocations(
        InProcessConfig::default(),
        Some(FaultConfig {
            drop_probability: 0.05,
            corrupt_probability: 0.05,
            delay: Some(Duration::from_micros(100)),
            delay_probability: 0.1,
            seed: 3,
            ..Default::default()
        }),
    );
    assert_eq!(faulty, 0, "allocations through the fault hook");
    let more_faults = steady_state_allocations(
        InProcessConfig::default(),
        Some(
            "duplicate=0.05,reorder=0.05,length=0.05,silence=500+50,flood=2,seed=4"
                .parse()
                .unwrap(),
        ),
    );
    assert_eq!(
        more_faults, 0,
        "allocations through duplicate, reorder, length, silence and flood"
    );
}
