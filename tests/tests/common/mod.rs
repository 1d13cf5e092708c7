//! Shared by the closed-loop tests on the plant.

use pmsm_experiment::offline::{ClosedLoopConfig, OfflineRunner};
use pmsm_experiment::{ClosedLoopRunner, ControllerKind, Scenario, SpeedMetrics, Trace};

/// The paper's scenario offline with `config`, every controller, each on
/// its own thread (four independent debug-build runs).
pub fn run_all(config: ClosedLoopConfig) -> Vec<(ControllerKind, Trace, SpeedMetrics)> {
    let scenario = Scenario::paper();
    std::thread::scope(|scope| {
        let handles: Vec<_> = ControllerKind::ALL
            .into_iter()
            .map(|kind| {
                scope.spawn(move || {
                    let trace = OfflineRunner::new(config)
                        .run(&scenario, kind, &|_| {})
                        .unwrap_or_else(|e| panic!("{kind:?}: {e}"));
                    let metrics = SpeedMetrics::of_trace(&trace, &scenario)
                        .unwrap_or_else(|e| panic!("{kind:?}: {e}"));
                    (kind, trace, metrics)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("run thread"))
            .collect()
    })
}
