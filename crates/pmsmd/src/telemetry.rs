//! From the loop's telemetry ring into tokio: a plain thread takes every
//! sample the loop publishes, in batches of at most a millisecond, and
//! broadcasts them (`tokio::sync::broadcast`). A slow receiver loses whole
//! batches (the broadcast overwrites them) and is told how many samples;
//! the loop never waits for anyone, except with a hold (`pace = "max"`,
//! no schedule to keep), where this thread waits for the slowest receiver
//! and the loop for this thread. The thread also keeps the newest sample,
//! which is fresher than the loop's status snapshot.

use crate::sample::Sample;
use pmsm_rt::{RecvTimeoutError, TelemetryReceiver};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::sync::broadcast;

/// Longest a batch waits for more samples.
const BATCH_SPAN: Duration = Duration::from_millis(1);
/// Most samples in one batch.
const BATCH_MAX: usize = 1024;

/// Consecutive samples of the loop.
#[derive(Debug)]
pub struct Batch {
    /// Fan-out sequence number of the first sample (counts every sample
    /// received from the loop, from 0): a receiver that skips numbers lost
    /// them.
    pub first_seq: u64,
    /// The samples.
    pub samples: Vec<Sample>,
    /// Periods without a sample before this batch's last one, since the
    /// start (the loop's channel was full, or the loop missed the period).
    pub gaps_total: u64,
}

impl Batch {
    /// Sequence number after the last sample.
    pub fn end_seq(&self) -> u64 {
        self.first_seq + self.samples.len() as u64
    }
}

/// The newest of the loop's samples.
#[derive(Debug, Clone, Default)]
pub struct LoopView {
    /// The newest sample.
    pub latest: Option<Sample>,
    /// The newest finite measured speed, rpm.
    pub speed_rpm: f64,
    /// Samples received.
    pub samples: u64,
    /// Periods without a sample (see [`Batch::gaps_total`]).
    pub gaps: u64,
}

/// The fan-out thread and what it feeds.
pub struct Fanout {
    tx: broadcast::Sender<Arc<Batch>>,
    view: Arc<Mutex<LoopView>>,
    stop: Arc<AtomicBool>,
    /// One past the period of the last sample broadcast.
    published: Arc<AtomicU64>,
    thread: Mutex<Option<JoinHandle<()>>>,
}

impl Fanout {
    /// Starts the thread on the loop's telemetry channel (off the loop's
    /// CPU); `capacity` batches are kept for slow receivers. With `hold`,
    /// a full broadcast waits up to that long for its slowest receiver
    /// before it overwrites a batch.
    pub fn start(
        rx: TelemetryReceiver,
        capacity: usize,
        hold: Option<Duration>,
        loop_cpu: Option<usize>,
    ) -> std::io::Result<Fanout> {
        let capacity = capacity.max(1);
        let (tx, _) = broadcast::channel(capacity);
        let hold = hold.map(|limit| Hold {
            limit,
            capacity,
            gave_up: false,
        });
        let view = Arc::new(Mutex::new(LoopView::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let published = Arc::new(AtomicU64::new(0));
        let thread = {
            let (tx, view, stop, published) = (
                tx.clone(),
                Arc::clone(&view),
                Arc::clone(&stop),
                Arc::clone(&published),
            );
            std::thread::Builder::new()
                .name("pmsmd-telemetry".into())
                .spawn(move || {
                    crate::affinity::exclude_cpu(loop_cpu);
                    run(rx, tx, view, stop, published, hold)
                })?
        };
        Ok(Fanout {
            tx,
            view,
            stop,
            published,
            thread: Mutex::new(Some(thread)),
        })
    }

    /// One past the period of the last sample broadcast.
    pub fn published_until(&self) -> u64 {
        self.published.load(Ordering::Acquire)
    }

    /// A new receiver of every batch from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<Batch>> {
        self.tx.subscribe()
    }

    /// The status's view (locked briefly, never by the loop).
    pub fn view(&self) -> MutexGuard<'_, LoopView> {
        self.view.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Ends the thread (after the loop ended, its channel drains first).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
        let thread = self.thread.lock().unwrap_or_else(|p| p.into_inner()).take();
        if let Some(t) = thread {
            if t.join().is_err() {
                tracing::error!("the telemetry thread panicked");
            }
        }
    }
}

impl Drop for Fanout {
    fn drop(&mut self) {
        self.stop();
    }
}

fn run(
    rx: TelemetryReceiver,
    tx: broadcast::Sender<Arc<Batch>>,
    view: Arc<Mutex<LoopView>>,
    stop: Arc<AtomicBool>,
    published: Arc<AtomicU64>,
    mut hold: Option<Hold>,
) {
    let mut seq = 0u64;
    let mut gaps = 0u64;
    let mut next_period: Option<u64> = None;
    loop {
        let first = match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(t) => t,
            Err(RecvTimeoutError::Timeout) if stop.load(Ordering::Relaxed) => return,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => return,
        };
        let until = Instant::now() + BATCH_SPAN;
        let mut samples = Vec::with_capacity(64);
        let mut next = Some(first);
        while let Some(t) = next.take() {
            let s = Sample::from_loop(&t);
            if let Some(p) = next_period {
                gaps += s.period.saturating_sub(p);
            }
            next_period = Some(s.period + 1);
            // The newest sample is visible at once (a command's reply waits
            // for it), not only when its batch is complete.
            {
                let mut v = view.lock().unwrap_or_else(|p| p.into_inner());
                v.latest = Some(s);
                let speed = s.get(pmsm_api::Field::SpeedRpm);
                if speed.is_finite() {
                    v.speed_rpm = speed;
                }
                v.samples = seq + samples.len() as u64 + 1;
                v.gaps = gaps;
            }
            samples.push(s);
            if samples.len() < BATCH_MAX {
                next = rx.recv_deadline(until).ok();
            }
        }
        let batch = Arc::new(Batch {
            first_seq: seq,
            gaps_total: gaps,
            samples,
        });
        seq = batch.end_seq();
        let end = batch.samples.last().map_or(0, |s| s.period + 1);
        if let Some(h) = hold.as_mut() {
            h.wait_for_room(&tx, &stop);
        }
        // No receiver is fine: nobody subscribed.
        let _ = tx.send(batch);
        published.store(end, Ordering::Release);
    }
}

/// Waiting for the slowest receiver before a batch would be overwritten.
struct Hold {
    limit: Duration,
    capacity: usize,
    /// The last wait ran out: a receiver that is not reading at all must
    /// not cost every batch the whole limit, so the thread waits again only
    /// once the broadcast has drained to half.
    gave_up: bool,
}

impl Hold {
    fn wait_for_room(&mut self, tx: &broadcast::Sender<Arc<Batch>>, stop: &AtomicBool) {
        if self.gave_up {
            if tx.len() > self.capacity / 2 {
                return;
            }
            self.gave_up = false;
        }
        let until = Instant::now() + self.limit;
        while tx.receiver_count() > 0 && tx.len() >= self.capacity {
            if Instant::now() >= until || stop.load(Ordering::Relaxed) {
                self.gave_up = true;
                tracing::warn!(
                    "a telemetry reader took no batch for {:?}: it loses samples (counted)",
                    self.limit
                );
                return;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }
}
