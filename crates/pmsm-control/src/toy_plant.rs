//! Test-only mechanical toy plant `J dw/dt = Te - TL` for the speed loops.

use crate::speed::{SpeedController, SpeedLoopInput};
use pmsm_core::SAMPLE_PERIOD_S;

const SUBSTEPS: usize = 20;

/// Result of one run of the project scenario on the toy plant.
#[derive(Debug, Clone, Copy)]
pub struct ScenarioResult {
    pub max_abs_torque_nm: f64,
    pub speed_at_load_rad_s: f64,
    pub min_speed_after_load_rad_s: f64,
    pub final_speed_rad_s: f64,
    /// Worst |w* - w| over the last 50 ms.
    pub final_band_rad_s: f64,
}

/// 0 -> `omega_ref` at t = 0, `load_nm` from 0.3 s, run to 0.6 s. The torque
/// computed at `t_k` acts over `[t_{k+1}, t_{k+2}]` (one-sample delay), the
/// speed is measured exactly.
pub fn run_scenario(
    ctrl: &mut dyn SpeedController,
    j_kg_m2: f64,
    omega_ref_rad_s: f64,
    load_nm: f64,
) -> ScenarioResult {
    run_scenario_with_delay(ctrl, j_kg_m2, omega_ref_rad_s, load_nm, 1)
}

/// [`run_scenario`] with the torque computed at `t_k` acting over
/// `[t_{k+d}, t_{k+d+1}]`, `d` = `delay_periods` (1 or 2).
pub fn run_scenario_with_delay(
    ctrl: &mut dyn SpeedController,
    j_kg_m2: f64,
    omega_ref_rad_s: f64,
    load_nm: f64,
    delay_periods: usize,
) -> ScenarioResult {
    assert!((1..=2).contains(&delay_periods));
    let h = SAMPLE_PERIOD_S;
    let n = (0.6 / h) as usize;
    let k_load = (0.3 / h) as usize;
    let mut w = 0.0;
    let mut applied_nm = 0.0;
    // The torque that acts after `applied_nm` (two-sample delay only).
    let mut in_flight_nm = 0.0;
    let mut r = ScenarioResult {
        max_abs_torque_nm: 0.0,
        speed_at_load_rad_s: 0.0,
        min_speed_after_load_rad_s: f64::INFINITY,
        final_speed_rad_s: 0.0,
        final_band_rad_s: 0.0,
    };
    for k in 0..n {
        let input = SpeedLoopInput {
            omega_ref_rad_s,
            omega_ref_dot_rad_s2: 0.0,
            omega_meas_rad_s: w,
        };
        let te = ctrl.step(&input);
        r.max_abs_torque_nm = r.max_abs_torque_nm.max(te.abs());
        let tl = if k >= k_load { load_nm } else { 0.0 };
        if k == k_load {
            r.speed_at_load_rad_s = w;
        }
        if k >= k_load {
            r.min_speed_after_load_rad_s = r.min_speed_after_load_rad_s.min(w);
        }
        if k as f64 * h >= 0.55 {
            r.final_band_rad_s = r.final_band_rad_s.max((omega_ref_rad_s - w).abs());
        }
        for _ in 0..SUBSTEPS {
            w += h / SUBSTEPS as f64 * (applied_nm - tl) / j_kg_m2;
        }
        // te_k acts over [t_{k+d}, t_{k+d+1}].
        if delay_periods == 1 {
            applied_nm = te;
        } else {
            applied_nm = in_flight_nm;
            in_flight_nm = te;
        }
    }
    r.final_speed_rad_s = w;
    r
}
