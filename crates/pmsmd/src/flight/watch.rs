//! The fault watcher: a plain thread that polls the ring's count of
//! entries into Fault (lock-free) and, with `fault_dump_dir` set, writes
//! the window around each entry once the loop has run past its end (or
//! has stopped: then with what there is, the rest counted as not
//! written). It names the file in the log and the status.

use super::{FlightService, Window};
use crate::shared::Shared;
use pmsm_api::DumpTrigger;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

/// How often the watcher looks at the ring (wall clock): the ring's slack
/// beyond the window (0.5 s by default) is far longer.
const POLL: Duration = Duration::from_millis(2);

/// Starts the watcher if fault dumps are on.
pub fn start(shared: &Arc<Shared>) -> std::io::Result<()> {
    let Some(dir) = shared.flight.config.fault_dump_dir.clone() else {
        return Ok(());
    };
    let c = &shared.flight.config;
    tracing::info!(
        "flight recorder: {} s ring; fault dumps to {} ({} s before .. {} s after)",
        c.ring_s,
        dir.display(),
        c.before_s,
        c.after_s
    );
    let me = Arc::clone(shared);
    let cpu = shared.config.realtime.cpu;
    let thread = std::thread::Builder::new()
        .name("pmsmd-flight".into())
        .spawn(move || {
            crate::affinity::exclude_cpu(cpu);
            run(&me, &dir);
        })?;
    *crate::shared::lock(&shared.flight.watcher) = Some(thread);
    Ok(())
}

/// Ends the watcher (a dump it waits for is written with what there is).
pub fn stop(flight: &FlightService) {
    flight.stop.store(true, Ordering::Relaxed);
    let thread = crate::shared::lock(&flight.watcher).take();
    if let Some(t) = thread {
        if t.join().is_err() {
            tracing::error!("the flight recorder's watcher panicked");
        }
    }
}

fn run(shared: &Shared, dir: &std::path::Path) {
    let flight = &shared.flight;
    let reader = &flight.reader;
    let period_s = reader.period_s();
    let before = (flight.config.before_s / period_s).round() as u64;
    let after = (flight.config.after_s / period_s).round() as u64;
    let mut seen = reader.fault_entries().0;
    let mut pending: Option<u64> = None;
    loop {
        let stopping = flight.stop.load(Ordering::Relaxed);
        if pending.is_none() {
            let (count, first) = reader.fault_entries();
            if count > seen {
                if count > seen + 1 {
                    tracing::warn!(
                        "flight recorder: {} entries into Fault came too close together \
                         for a dump each; dumping the latest",
                        count - seen
                    );
                }
                seen = count;
                pending = first;
            }
        }
        if let Some(trigger) = pending {
            let end = trigger + after + 1;
            if reader.written() >= end || stopping || !shared.link.is_running() {
                pending = None;
                write_fault_dump(shared, dir, trigger, before, end);
            }
        }
        if stopping && pending.is_none() {
            return;
        }
        std::thread::sleep(POLL);
    }
}

fn write_fault_dump(shared: &Shared, dir: &std::path::Path, trigger: u64, before: u64, end: u64) {
    let flight = &shared.flight;
    let window = Window {
        before_start: before.saturating_sub(trigger),
        first: trigger.saturating_sub(before),
        end,
        trigger,
        before_s: flight.config.before_s,
        after_s: flight.config.after_s,
    };
    let copied = flight.copy(window);
    // The fault's code from its first sample; else the loop's state now.
    let code = copied
        .at_trigger()
        .and_then(|s| s.state.fault())
        .or_else(|| shared.link.status().state().fault());
    let (code, name) = code.map_or((0, "unknown"), |c| (c.code(), c.name()));
    let path = FlightService::fault_dump_path(dir, copied.trigger_period(), name);
    let trigger = DumpTrigger::Fault {
        code,
        name: name.to_string(),
    };
    match flight.write(&path, &copied, trigger) {
        Ok(s) => tracing::warn!("flight recorder: dump {} written: {}", s.path, s.describe()),
        Err(e) => tracing::error!("flight recorder: fault dump failed: {e}"),
    }
}
