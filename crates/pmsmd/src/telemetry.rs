//! From the loop's crossbeam channel into tokio: a plain thread takes every
//! sample the loop publishes, in batches of at most a millisecond, and
//! broadcasts them (`tokio::sync::broadcast`). A slow receiver loses whole
//! batches (the broadcast overwrites them) and is told how many samples;
//! the loop never waits for anyone. The thread also keeps the newest
//! sample, which is fresher than the loop's status snapshot.

use crate::sample::Sample;
use crossbeam_channel::{Receiver, RecvTimeoutError};
use pmsm_rt::Telemetry;
use std::sync::atomic::{AtomicBool, Ordering};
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
    thread: Mutex<Option<JoinHandle<()>>>,
}

impl Fanout {
    /// Starts the thread on the loop's telemetry channel (off the loop's
    /// CPU); `capacity` batches are kept for slow receivers.
    pub fn start(
        rx: Receiver<Telemetry>,
        capacity: usize,
        loop_cpu: Option<usize>,
    ) -> std::io::Result<Fanout> {
        let (tx, _) = broadcast::channel(capacity.max(1));
        let view = Arc::new(Mutex::new(LoopView::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (tx, view, stop) = (tx.clone(), Arc::clone(&view), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("pmsmd-telemetry".into())
                .spawn(move || {
                    crate::affinity::exclude_cpu(loop_cpu);
                    run(rx, tx, view, stop)
                })?
        };
        Ok(Fanout {
            tx,
            view,
            stop,
            thread: Mutex::new(Some(thread)),
        })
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
    rx: Receiver<Telemetry>,
    tx: broadcast::Sender<Arc<Batch>>,
    view: Arc<Mutex<LoopView>>,
    stop: Arc<AtomicBool>,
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
        samples.push(Sample::from_loop(&first));
        while samples.len() < BATCH_MAX {
            match rx.recv_deadline(until) {
                Ok(t) => samples.push(Sample::from_loop(&t)),
                Err(_) => break,
            }
        }
        let mut speed = None;
        for s in &samples {
            if let Some(p) = next_period {
                gaps += s.period.saturating_sub(p);
            }
            next_period = Some(s.period + 1);
            let v = s.get(pmsm_api::Field::SpeedRpm);
            if v.is_finite() {
                speed = Some(v);
            }
        }
        let batch = Arc::new(Batch {
            first_seq: seq,
            gaps_total: gaps,
            samples,
        });
        seq = batch.end_seq();
        {
            let mut v = view.lock().unwrap_or_else(|p| p.into_inner());
            v.latest = batch.samples.last().copied();
            if let Some(s) = speed {
                v.speed_rpm = s;
            }
            v.samples = seq;
            v.gaps = gaps;
        }
        // No receiver is fine: nobody subscribed.
        let _ = tx.send(batch);
    }
}
