//! The paper's Figs. 3 and 4 for the model: speed and torque of every
//! controller, as PNG figures of three panels each.
//!
//! Text uses DejaVu Sans embedded in the binary, so the plots need no system
//! fonts.

use crate::experiment::ControllerOutcome;
use crate::runner::ControllerKind;
use crate::scenario::Scenario;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Width and height of each figure, pixels.
pub const FIGURE_SIZE_PX: (u32, u32) = (1400, 1000);
const FONT_FAMILY: &str = "sans-serif";

/// Why the plots could not be written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlotError {
    /// The output directory cannot be created or is not a directory.
    #[error("cannot use plot directory {path}: {reason}")]
    Directory {
        /// The directory.
        path: PathBuf,
        /// What the OS said.
        reason: String,
    },
    /// Nothing to plot.
    #[error("no controller outcome has a trace to plot")]
    NoData,
    /// Drawing or encoding the PNG failed.
    #[error("cannot draw {path}: {reason}")]
    Drawing {
        /// The file.
        path: PathBuf,
        /// What plotters said.
        reason: String,
    },
    /// The embedded font did not load.
    #[error("the embedded font is unusable")]
    Font,
}

/// Paths of the figures written by [`write_plots`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlotFiles {
    /// Speed figure.
    pub speed: PathBuf,
    /// Torque figure.
    pub torque: PathBuf,
}

fn register_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, dejavu::sans::regular())
            .is_ok()
    });
    ok.then_some(()).ok_or(PlotError::Font)
}

/// Colour of each controller in every figure.
pub fn controller_colour(kind: ControllerKind) -> RGBColor {
    match kind {
        ControllerKind::Pi => RGBColor(214, 39, 40),
        ControllerKind::PEso => RGBColor(31, 119, 180),
        ControllerKind::FtcFtdo => RGBColor(44, 160, 44),
        ControllerKind::FtcFtdoPlus => RGBColor(0, 0, 0),
    }
}

/// Which signal a figure shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Quantity {
    Speed,
    Torque,
}

impl Quantity {
    fn values(self, outcome: &ControllerOutcome) -> &[f64] {
        match self {
            Quantity::Speed => &outcome.nominal_trace.speed_rpm,
            Quantity::Torque => &outcome.nominal_trace.torque_em_nm,
        }
    }

    fn axis_label(self) -> &'static str {
        match self {
            Quantity::Speed => "speed [rpm]",
            Quantity::Torque => "electromagnetic torque [N m]",
        }
    }

    fn title(self) -> &'static str {
        match self {
            Quantity::Speed => "Speed response (true rotor speed)",
            Quantity::Torque => "Electromagnetic torque (true)",
        }
    }
}

/// A time window of one panel, s.
#[derive(Debug, Clone, Copy)]
struct Panel {
    caption: &'static str,
    from_s: f64,
    until_s: f64,
}

/// A corner the curves of that panel leave empty.
fn legend_position(quantity: Quantity, panel: Panel) -> SeriesLabelPosition {
    match (quantity, panel.from_s) {
        // Start-up torque falls to about zero at the right.
        (Quantity::Torque, from) if from == 0.0 && panel.until_s < 0.2 => {
            SeriesLabelPosition::UpperRight
        }
        _ => SeriesLabelPosition::LowerRight,
    }
}

fn panels(scenario: &Scenario) -> [Panel; 3] {
    let load = scenario.load_step_at_s;
    [
        Panel {
            caption: "(a) whole run",
            from_s: 0.0,
            until_s: scenario.duration_s,
        },
        Panel {
            caption: "(b) start-up",
            from_s: 0.0,
            // The tuned loops settle within about 15 ms.
            until_s: (load / 3.0).min(0.025),
        },
        Panel {
            caption: "(c) load step",
            // Drops last a few ms; PI's recovery about 12 ms.
            from_s: load - 0.002,
            until_s: (load + 0.02).min(scenario.duration_s),
        },
    ]
}

/// Write `speed.png` and `torque.png` into `dir` (created if missing).
pub fn write_plots(
    dir: &Path,
    scenario: &Scenario,
    outcomes: &[ControllerOutcome],
) -> Result<PlotFiles, PlotError> {
    write_variant_plots(dir, scenario, outcomes, None)
}

/// [`write_plots`] for a named variant of the table: `speed-<name>.png`
/// and `torque-<name>.png`, the name in the titles (e.g. `compensated`).
/// `None` is [`write_plots`].
pub fn write_variant_plots(
    dir: &Path,
    scenario: &Scenario,
    outcomes: &[ControllerOutcome],
    variant: Option<&str>,
) -> Result<PlotFiles, PlotError> {
    if outcomes.iter().all(|o| o.nominal_trace.is_empty()) {
        return Err(PlotError::NoData);
    }
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Directory {
        path: dir.to_path_buf(),
        reason: e.to_string(),
    })?;
    register_font()?;
    let file = |stem: &str| match variant {
        Some(v) => dir.join(format!("{stem}-{v}.png")),
        None => dir.join(format!("{stem}.png")),
    };
    let files = PlotFiles {
        speed: file("speed"),
        torque: file("torque"),
    };
    draw_figure(&files.speed, Quantity::Speed, scenario, outcomes, variant)?;
    draw_figure(&files.torque, Quantity::Torque, scenario, outcomes, variant)?;
    Ok(files)
}

fn draw_figure(
    path: &Path,
    quantity: Quantity,
    scenario: &Scenario,
    outcomes: &[ControllerOutcome],
    variant: Option<&str>,
) -> Result<(), PlotError> {
    let drawing_error = |e: &dyn std::fmt::Display| PlotError::Drawing {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let root = BitMapBackend::new(path, FIGURE_SIZE_PX).into_drawing_area();
    root.fill(&WHITE).map_err(|e| drawing_error(&e))?;
    let title = format!(
        "{}{}: {:.0} rpm step at 0 s, {:.0} N m load at {:.2} s, torque limit {:.0} N m",
        quantity.title(),
        variant.map_or(String::new(), |v| format!(" ({v} DTC)")),
        scenario.speed_ref_rpm,
        scenario.load_torque_nm,
        scenario.load_step_at_s,
        scenario.torque_limit_nm
    );
    let root = root
        .titled(&title, (FONT_FAMILY, 26))
        .map_err(|e| drawing_error(&e))?;
    let (top, bottom) = root.split_vertically(FIGURE_SIZE_PX.1 / 2 - 20);
    let (left, right) = bottom.split_horizontally(FIGURE_SIZE_PX.0 / 2);
    let [whole, startup, load] = panels(scenario);
    for (area, panel) in [(&top, whole), (&left, startup), (&right, load)] {
        draw_panel(area, panel, quantity, scenario, outcomes).map_err(|e| drawing_error(&e))?;
    }
    root.present().map_err(|e| drawing_error(&e))?;
    Ok(())
}

/// Range of `values` at the times within the panel, with a margin.
fn value_range(
    panel: Panel,
    quantity: Quantity,
    scenario: &Scenario,
    outcomes: &[ControllerOutcome],
) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for o in outcomes {
        let t = &o.nominal_trace.time_s;
        for (&tk, &v) in t.iter().zip(quantity.values(o)) {
            if tk >= panel.from_s && tk <= panel.until_s && v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    // Keep the reference lines in view.
    match quantity {
        Quantity::Speed => {
            lo = lo.min(scenario.speed_ref_rpm);
            hi = hi.max(scenario.speed_ref_rpm);
        }
        Quantity::Torque => {
            lo = lo.min(0.0);
            hi = hi.max(scenario.load_torque_nm);
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let margin = ((hi - lo) * 0.06).max(1e-3);
    (lo - margin, hi + margin)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: Panel,
    quantity: Quantity,
    scenario: &Scenario,
    outcomes: &[ControllerOutcome],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (y_lo, y_hi) = value_range(panel, quantity, scenario, outcomes);
    let x_ms = (panel.from_s * 1e3, panel.until_s * 1e3);
    let mut chart = ChartBuilder::on(area)
        .caption(panel.caption, (FONT_FAMILY, 22))
        .margin(12)
        .margin_right(30)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(x_ms.0..x_ms.1, y_lo..y_hi)?;
    chart
        .configure_mesh()
        .x_desc("time [ms]")
        .y_desc(quantity.axis_label())
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| match quantity {
            Quantity::Speed => format!("{v:.0}"),
            Quantity::Torque => format!("{v:.1}"),
        })
        .label_style((FONT_FAMILY, 16))
        .axis_desc_style((FONT_FAMILY, 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;

    // DTC torque is a dense hysteresis ripple: thin lines keep it legible.
    let line_width = match quantity {
        Quantity::Speed => 2,
        Quantity::Torque => 1,
    };
    for o in outcomes {
        let colour = controller_colour(o.controller);
        let points = o
            .nominal_trace
            .time_s
            .iter()
            .zip(quantity.values(o))
            .filter(|(&t, _)| t >= panel.from_s && t <= panel.until_s)
            .map(|(&t, &v)| (t * 1e3, v));
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(line_width)))?
            .label(o.controller.label())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
            });
    }
    // The reference (speed) or the load torque (torque), dashed, on top.
    let grey = RGBColor(60, 60, 60);
    let (reference_label, reference): (&str, Vec<(f64, f64)>) = match quantity {
        Quantity::Speed => (
            "reference",
            vec![
                (x_ms.0, scenario.speed_ref_rpm),
                (x_ms.1, scenario.speed_ref_rpm),
            ],
        ),
        Quantity::Torque => {
            let load_ms = scenario.load_step_at_s * 1e3;
            let mut steps = vec![(x_ms.0, 0.0)];
            if load_ms > x_ms.0 && load_ms < x_ms.1 {
                steps.push((load_ms, 0.0));
                steps.push((load_ms, scenario.load_torque_nm));
            }
            steps.push((x_ms.1, scenario.load_torque_at_nm(panel.until_s)));
            ("load torque", steps)
        }
    };
    chart
        .draw_series(DashedLineSeries::new(reference, 8, 5, grey.stroke_width(2)))?
        .label(reference_label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], grey.stroke_width(2)));

    chart
        .configure_series_labels()
        .position(legend_position(quantity, panel))
        .label_font((FONT_FAMILY, 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::SpeedMetrics;
    use crate::trace::{Trace, TracePoint};

    fn outcome(kind: ControllerKind, tau_s: f64) -> ControllerOutcome {
        let scenario = Scenario::paper();
        let mut trace = Trace::with_capacity(scenario.sample_count());
        for k in 0..scenario.sample_count() {
            let t = scenario.time_of_sample_s(k);
            let dip = if t >= 0.3 {
                -40.0 * ((t - 0.3) / tau_s) * (1.0 - (t - 0.3) / tau_s).exp()
            } else {
                0.0
            };
            trace.push(TracePoint {
                time_s: t,
                speed_rpm: 1000.0 * (1.0 - (-t / tau_s).exp()) + dip,
                torque_em_nm: 4.0 * (-t / tau_s).exp() + scenario.load_torque_at_nm(t),
                torque_ref_nm: 0.0,
                load_torque_nm: scenario.load_torque_at_nm(t),
                flux_wb: 0.1,
            });
        }
        let metrics = SpeedMetrics::of_trace(&trace, &scenario).unwrap();
        ControllerOutcome {
            controller: kind,
            nominal_trace: trace,
            nominal: metrics,
            sweep: vec![],
        }
    }

    #[test]
    fn writes_two_pngs_of_the_agreed_size() {
        let dir = std::env::temp_dir().join(format!("pmsm-plots-{}", std::process::id()));
        let outcomes = [
            outcome(ControllerKind::Pi, 8e-3),
            outcome(ControllerKind::PEso, 5e-3),
            outcome(ControllerKind::FtcFtdo, 3e-3),
        ];
        let files = write_plots(&dir.join("nested"), &Scenario::paper(), &outcomes).unwrap();
        for path in [&files.speed, &files.torque] {
            let bytes = std::fs::read(path).unwrap();
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
            // IHDR: width and height, big-endian, at bytes 16..24.
            let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
            let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
            assert_eq!((w, h), FIGURE_SIZE_PX);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_file_in_place_of_the_directory_is_an_error() {
        let file = std::env::temp_dir().join(format!("pmsm-plots-file-{}", std::process::id()));
        std::fs::write(&file, b"not a directory").unwrap();
        let outcomes = [outcome(ControllerKind::Pi, 5e-3)];
        let err = write_plots(&file, &Scenario::paper(), &outcomes).unwrap_err();
        assert!(matches!(err, PlotError::Directory { .. }), "{err}");
        std::fs::remove_file(&file).unwrap();
        assert_eq!(
            write_plots(&file, &Scenario::paper(), &[]),
            Err(PlotError::NoData)
        );
    }
}
