//! The emulator's receive loop on a bus, on the calling thread or its own.

use crate::config::EmuMode;
use crate::drive::{EmuStats, Emulator, Event};
use crate::error::EmuError;
use crate::trace::EmuRun;
use pmsm_bus::{BusError, BusStats, CanBus, RawFrame};
use pmsm_core::SAMPLE_PERIOD_S;
use pmsm_sched::{RealtimeRequest, RealtimeSetup, ReportRefusals};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// When [`Emulator::run`] returns by itself (besides a closed bus or the
/// stop flag).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EmuLimits {
    /// After this many Commands in all.
    pub max_commands: Option<u64>,
    /// After this many runs ended (controller heartbeat "stopped").
    pub max_runs: Option<u64>,
    /// After this much wall-clock time.
    pub duration: Option<Duration>,
}

/// What an emulator thread leaves behind.
#[derive(Debug, Clone, Default)]
pub struct EmuReport {
    /// The emulator's counters.
    pub stats: EmuStats,
    /// Every finished run with its trace.
    pub runs: Vec<EmuRun>,
    /// The bus endpoint's counters.
    pub bus: BusStats,
}

impl Emulator {
    /// Serves the bus until a limit, the stop flag or a closed bus ends it.
    /// Free-running, it first announces its start (a boot-up heartbeat,
    /// counter 0: [`Emulator::announce`]), then wakes at least once a
    /// period for the watchdog and the slow frames. Each run's trace (if
    /// configured) is saved at its end, before the end is acknowledged,
    /// and the open run's at exit, marked not ended ([`EmuRun::ended`]):
    /// the stop flag is how `pmsm-emu` stops on SIGTERM/SIGINT.
    pub fn run<B: CanBus>(
        &mut self,
        bus: &mut B,
        stop: &AtomicBool,
        limits: EmuLimits,
    ) -> Result<(), EmuError> {
        let request = RealtimeRequest {
            fifo_priority: self.config().rt_priority,
            cpu: self.config().cpu,
            lock_memory: false,
        };
        let Ok(_) = RealtimeSetup::apply(&ReportRefusals::new(request, "pmsm-emu"));
        pmsm_bus::prepare_thread_for_realtime();
        let base = Instant::now();
        let now_ns = || u64::try_from(base.elapsed().as_nanos()).unwrap_or(u64::MAX);
        // When the frame just received reached the drive: the bus's
        // arrival stamp (SocketCAN), else now. A drive samples at its
        // SYNC's arrival; the moment this process got to read the frame
        // (on a loaded or one-CPU host, after the sender's whole period)
        // is no instant of the drive's.
        let arrival_ns = |bus: &B| match bus.last_arrival() {
            Some(at) => {
                u64::try_from(at.saturating_duration_since(base).as_nanos()).unwrap_or(u64::MAX)
            }
            None => now_ns(),
        };
        let free_running = self.config().mode == EmuMode::FreeRunning;
        let wake_every = if free_running {
            Duration::from_secs_f64(SAMPLE_PERIOD_S)
        } else {
            Duration::from_millis(20)
        };
        let busy_poll = free_running && self.config().busy_poll;
        let period_ns = u64::try_from(wake_every.as_nanos()).unwrap_or(u64::MAX);
        let mut last_tick_ns = 0;
        let mut down_since: Option<Instant> = None;
        if free_running {
            self.announce(&mut |f: &RawFrame| bus.send(f).is_ok());
        }
        let result = 'serve: loop {
            if stop.load(Ordering::Relaxed)
                || limits.duration.is_some_and(|d| base.elapsed() >= d)
                || limits
                    .max_commands
                    .is_some_and(|n| self.stats().commands >= n)
                || limits
                    .max_runs
                    .is_some_and(|n| self.stats().runs_finished >= n)
            {
                break Ok(());
            }
            let polled = if busy_poll {
                bus.try_recv()
            } else {
                bus.recv_deadline(Instant::now() + wake_every)
            };
            let received = match polled {
                Ok(r) => {
                    if r.is_some() {
                        if let Some(since) = down_since.take() {
                            eprintln!(
                                "pmsm-emu: the interface is back after {} ms",
                                since.elapsed().as_millis()
                            );
                        }
                    }
                    r
                }
                Err(BusError::Closed) => break Ok(()),
                // A pulled cable does not end a drive: it waits for the
                // interface (its watchdog puts the gates off meanwhile).
                Err(BusError::InterfaceDown { errno }) => {
                    self.note_interface_down();
                    if down_since.is_none() {
                        eprintln!(
                            "pmsm-emu: the interface is down ({}): waiting for it",
                            std::io::Error::from_raw_os_error(errno)
                        );
                        down_since = Some(Instant::now());
                    }
                    std::thread::sleep(wake_every);
                    None
                }
                Err(e) => break Err(EmuError::Bus(e)),
            };
            if let Some(raw) = received {
                // Free-running, a drive acts on the newest Command: after a
                // stall, Commands queued behind a newer one are skipped
                // (counted), else the drive would answer each one a backlog
                // late, for ever, at one Command per period. Each frame is
                // served at its arrival, where the bus knows it.
                let mut command = None;
                let mut next = Some((raw, arrival_ns(bus)));
                while let Some((raw, at_ns)) = next {
                    if free_running && self.is_own_command(&raw) {
                        if command.replace((raw, at_ns)).is_some() {
                            self.note_stale_command();
                        }
                    } else {
                        // Order is kept: a Command queued before this
                        // frame (the run's last one before "stopped")
                        // is served first.
                        if let Some((held, held_at_ns)) = command.take() {
                            if let Err(e) = self.serve(bus, &held, held_at_ns) {
                                break 'serve Err(e);
                            }
                        }
                        if let Err(e) = self.serve(bus, &raw, at_ns) {
                            break 'serve Err(e);
                        }
                    }
                    next = if free_running && command.is_some() {
                        match bus.try_recv() {
                            Ok(r) => r.map(|raw| (raw, arrival_ns(bus))),
                            Err(BusError::Closed) => None,
                            Err(BusError::InterfaceDown { .. }) => {
                                self.note_interface_down();
                                None
                            }
                            Err(e) => break 'serve Err(EmuError::Bus(e)),
                        }
                    } else {
                        None
                    };
                }
                if let Some((raw, at_ns)) = command {
                    if let Err(e) = self.serve(bus, &raw, at_ns) {
                        break Err(e);
                    }
                }
            }
            let mut send = |f: &pmsm_bus::RawFrame| bus.send(f).is_ok();
            if free_running {
                // Spinning, the housekeeping still runs about once a period.
                let now = now_ns();
                if !busy_poll || received.is_some() || now - last_tick_ns >= period_ns {
                    if let Err(e) = self.tick(now, &mut send) {
                        break Err(e);
                    }
                    last_tick_ns = now;
                } else {
                    core::hint::spin_loop();
                }
            }
        };
        // Whatever ended the run, the runs so far are saved; the first
        // error is the one reported.
        self.finish();
        let saved = self.save_trace();
        result.and(saved)
    }

    /// One frame: handled, answered, and at a run's end its trace saved
    /// (complete on disk) before the end is acknowledged.
    fn serve<B: CanBus>(
        &mut self,
        bus: &mut B,
        raw: &RawFrame,
        now_ns: u64,
    ) -> Result<(), EmuError> {
        let mut send = |f: &RawFrame| bus.send(f).is_ok();
        if self.handle_frame(raw, now_ns, &mut send)? == Event::RunEnded {
            self.save_trace()?;
            self.acknowledge_stop(&mut send);
        }
        Ok(())
    }

    /// Runs on its own thread, on `bus`.
    pub fn spawn<B: CanBus + 'static>(
        mut self,
        mut bus: B,
        limits: EmuLimits,
    ) -> Result<EmuHandle, EmuError> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("pmsm-emu".into())
            .spawn(move || {
                let result = self.run(&mut bus, &flag, limits);
                let report = EmuReport {
                    stats: self.stats(),
                    bus: bus.stats(),
                    runs: self.into_runs(),
                };
                result.map(|()| report)
            })
            .map_err(EmuError::Spawn)?;
        Ok(EmuHandle { stop, thread })
    }
}

/// An emulator on its own thread.
pub struct EmuHandle {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Result<EmuReport, EmuError>>,
}

impl EmuHandle {
    /// Asks the thread to end (within one wake-up interval).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Waits for the thread to end by itself (a limit or a closed bus).
    pub fn join(self) -> Result<EmuReport, EmuError> {
        self.thread.join().map_err(|_| EmuError::Panicked)?
    }

    /// Stop, then join.
    pub fn finish(self) -> Result<EmuReport, EmuError> {
        self.stop();
        self.join()
    }
}
