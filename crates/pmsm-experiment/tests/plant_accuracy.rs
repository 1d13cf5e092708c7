//! The plant's integrator against a reference: the classic 8-sub-step RK4
//! of the machine equations with a `sincos` in every stage, kept here as
//! the plant integrated before it was made faster. Over the paper's
//! scenario, for every controller's vector sequence (recorded in closed
//! loop with the plant under test, then replayed open loop on both so the
//! two integrate the very same input), the plant stays within 1e-6 A and
//! 1e-4 rpm of the reference at every period boundary.

use pmsm_control::{ActuationDelay, ControllerKind, DriveConfig, DriveController, SpeedGains};
use pmsm_control::{SpeedReference, TorqueLimit};
use pmsm_core::units::rad_s_to_rpm;
use pmsm_core::{MotorParams, VoltageVector};
use pmsm_experiment::Scenario;
use pmsm_plant::{LoadEvent, Plant, PlantConfig};

const CURRENT_TOLERANCE_A: f64 = 1e-6;
const SPEED_TOLERANCE_RPM: f64 = 1e-4;

/// `[i_alpha, i_beta, omega_m, theta_m]`.
type State = [f64; 4];

/// The reference integrator: RK4, `substeps` equal sub-steps per period,
/// split at the load instant, the powder brake of the plant's default load
/// characteristic (1 rad/s zero-speed band).
struct ReferencePlant {
    m: MotorParams,
    dc_bus_v: f64,
    substeps: usize,
    x: State,
    time_s: f64,
    latched: VoltageVector,
    load_at_s: f64,
    load_nm: f64,
}

impl ReferencePlant {
    fn derivative(&self, u: [f64; 2], x: &State, tl_nm: f64) -> State {
        let m = &self.m;
        let np = m.np();
        let (s, c) = libm::sincos(np * x[3]);
        let emf = np * x[2] * m.psi_r_wb;
        let te = m.torque_constant_nm_a() * (-x[0] * s + x[1] * c);
        [
            (u[0] - m.rs_ohm * x[0] + emf * s) / m.ls_h,
            (u[1] - m.rs_ohm * x[1] - emf * c) / m.ls_h,
            (te - tl_nm - m.b_nm_s_rad * x[2]) / m.j_kg_m2,
            x[2],
        ]
    }

    fn load_nm(&self, omega: f64, loaded: bool) -> f64 {
        let commanded = if loaded { self.load_nm } else { 0.0 };
        commanded.abs() * omega.clamp(-1.0, 1.0)
    }

    fn rk4(&mut self, u: [f64; 2], h: f64, loaded: bool) {
        let plus = |x: &State, k: &State, h: f64| -> State {
            [
                x[0] + h * k[0],
                x[1] + h * k[1],
                x[2] + h * k[2],
                x[3] + h * k[3],
            ]
        };
        let x = self.x;
        let k1 = self.derivative(u, &x, self.load_nm(x[2], loaded));
        let x2 = plus(&x, &k1, 0.5 * h);
        let k2 = self.derivative(u, &x2, self.load_nm(x2[2], loaded));
        let x3 = plus(&x, &k2, 0.5 * h);
        let k3 = self.derivative(u, &x3, self.load_nm(x3[2], loaded));
        let x4 = plus(&x, &k3, h);
        let k4 = self.derivative(u, &x4, self.load_nm(x4[2], loaded));
        for i in 0..4 {
            self.x[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        self.time_s += h;
    }

    fn advance_period(&mut self, h_period_s: f64, next: VoltageVector) {
        let v = self.latched.alpha_beta_v(self.dc_bus_v);
        let u = [v.alpha, v.beta];
        let t0 = self.time_s;
        for k in 1..=self.substeps {
            let tb = t0 + h_period_s * k as f64 / self.substeps as f64;
            let ta = self.time_s;
            if ta < self.load_at_s && self.load_at_s < tb {
                self.rk4(u, self.load_at_s - ta, false);
                self.time_s = self.load_at_s;
                self.rk4(u, tb - self.load_at_s, true);
            } else {
                self.rk4(u, tb - ta, ta >= self.load_at_s);
            }
            self.time_s = tb;
        }
        self.latched = next;
    }
}

/// The closed loop of the offline runner, recording every decided vector.
fn vectors_of(
    kind: ControllerKind,
    scenario: &Scenario,
    plant_cfg: PlantConfig,
) -> Vec<VoltageVector> {
    let drive_cfg = DriveConfig::for_actuation_delay(ActuationDelay::OneSample);
    let speed = SpeedGains::default()
        .build(
            kind,
            &drive_cfg.motor,
            scenario.sample_period_s,
            TorqueLimit {
                max_nm: scenario.torque_limit_nm,
            },
        )
        .expect("gains");
    let mut drive = DriveController::new(drive_cfg, speed).expect("drive");
    let mut plant = Plant::new(plant_cfg);
    plant
        .load_stand()
        .schedule(LoadEvent::Step {
            at_s: scenario.load_step_at_s,
            torque_nm: scenario.load_torque_nm,
        })
        .expect("load");
    (0..scenario.sample_count())
        .map(|k| {
            let r = scenario.reference_at(scenario.time_of_sample_s(k));
            let out = drive.step(
                &plant.sample(),
                &SpeedReference {
                    omega_ref_rad_s: r.omega_ref_rad_s,
                    omega_ref_dot_rad_s2: r.omega_ref_dot_rad_s2,
                },
            );
            plant.advance_period(out.vector);
            out.vector
        })
        .collect()
}

/// Largest current (A) and speed (rpm) difference between the plant and
/// the reference over the replayed vectors.
fn max_errors(
    scenario: &Scenario,
    plant_cfg: PlantConfig,
    vectors: &[VoltageVector],
) -> (f64, f64) {
    let mut plant = Plant::new(plant_cfg);
    plant
        .load_stand()
        .schedule(LoadEvent::Step {
            at_s: scenario.load_step_at_s,
            torque_nm: scenario.load_torque_nm,
        })
        .expect("load");
    let mut reference = ReferencePlant {
        m: plant_cfg.motor,
        dc_bus_v: plant_cfg.dc_bus_v,
        substeps: 8,
        x: [0.0, 0.0, 0.0, plant_cfg.initial_theta_m_rad],
        time_s: 0.0,
        latched: VoltageVector::V0,
        load_at_s: scenario.load_step_at_s,
        load_nm: scenario.load_torque_nm,
    };
    let (mut di, mut dw) = (0.0f64, 0.0f64);
    for &v in vectors {
        plant.advance_period(v);
        reference.advance_period(scenario.sample_period_s, v);
        let s = plant.state();
        di = di
            .max((s.i_ab.alpha - reference.x[0]).abs())
            .max((s.i_ab.beta - reference.x[1]).abs());
        dw = dw.max(rad_s_to_rpm((s.omega_m_rad_s - reference.x[2]).abs()));
    }
    (di, dw)
}

fn check(scenario: &Scenario) {
    let cfg = PlantConfig::default();
    for kind in ControllerKind::ALL {
        let vectors = vectors_of(kind, scenario, cfg);
        let (di, dw) = max_errors(scenario, cfg, &vectors);
        eprintln!(
            "{kind}: load at {} s, {} sub-steps: max |di| = {di:.3e} A, max |dw| = {dw:.3e} rpm",
            scenario.load_step_at_s, cfg.substeps_per_period
        );
        assert!(di <= CURRENT_TOLERANCE_A, "{kind}: current error {di:e} A");
        assert!(dw <= SPEED_TOLERANCE_RPM, "{kind}: speed error {dw:e} rpm");
    }
}

#[test]
fn plant_matches_the_reference_rk4_over_the_paper_scenario() {
    check(&Scenario::paper());
}

#[test]
fn plant_matches_the_reference_rk4_with_a_load_step_inside_a_period() {
    let s = Scenario::paper();
    check(&s.with_load_step_at(s.load_step_at_s + 0.37 * s.sample_period_s));
}
