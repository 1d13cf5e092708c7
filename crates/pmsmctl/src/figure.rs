//! A recording as a PNG figure: speed and reference on top, torques and
//! load below. The style is the experiment's (`pmsm_experiment::plots`):
//! the same size, the same embedded DejaVu Sans, the same light mesh and
//! dashed grey reference.

use crate::recording::Table;
use anyhow::{anyhow, bail, Context, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

const FONT_FAMILY: &str = "sans-serif";

fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, dejavu::sans::regular())
            .is_ok()
    });
    if ok {
        Ok(())
    } else {
        bail!("the embedded font is unusable")
    }
}

/// One curve of a panel.
struct Curve {
    label: &'static str,
    colour: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
}

/// Vertical bars (t, min, max) in one colour.
struct Band {
    colour: RGBColor,
    bars: Vec<(f64, f64, f64)>,
}

/// A panel: curves and an optional min..max band.
struct Panel {
    caption: &'static str,
    y_label: &'static str,
    curves: Vec<Curve>,
    band: Option<Band>,
}

fn points(t: &[f64], v: Option<Vec<f64>>, scale: f64) -> Vec<(f64, f64)> {
    let Some(v) = v else { return Vec::new() };
    t.iter()
        .zip(v)
        .filter(|(t, v)| t.is_finite() && v.is_finite())
        .map(|(&t, v)| (t * scale, v))
        .collect()
}

/// Which part of a recording a figure shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    /// The recording's time shown as 0, s (e.g. the instant of a step).
    pub zero_s: f64,
    /// The part shown, s after `zero_s`; None: all of it.
    pub window_s: Option<(f64, f64)>,
}

impl Span {
    /// The whole recording on its own time axis.
    pub const ALL: Span = Span {
        zero_s: 0.0,
        window_s: None,
    };
}

/// An instant marked by a vertical line in every panel (a dump's
/// trigger).
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Its time on the recording's `t_s` clock, s.
    pub t_s: f64,
    /// Its legend entry.
    pub label: String,
}

/// Draws `table` into `png`; `title` heads the figure.
pub fn draw(table: &Table, png: &Path, title: &str, span: Span) -> Result<()> {
    draw_marked(table, png, title, span, None)
}

/// [`draw`], with `marker` drawn as a vertical line.
pub fn draw_marked(
    table: &Table,
    png: &Path,
    title: &str,
    span: Span,
    marker: Option<&Marker>,
) -> Result<()> {
    let t: Vec<f64> = table
        .column("t_s")
        .or_else(|| table.column("time_s"))
        .ok_or_else(|| anyhow!("the recording has no t_s column"))?
        .into_iter()
        .map(|t| {
            let t = t - span.zero_s;
            match span.window_s {
                Some((from, until)) if t < from || t > until => f64::NAN,
                _ => t,
            }
        })
        .collect();
    let (t0, t1) = t
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !(t0.is_finite() && t1.is_finite()) {
        bail!("the recording has no finite times");
    }
    // Milliseconds for short recordings, like the experiment's figures.
    let (scale, x_label) = if t1 - t0 < 2.0 {
        (1e3, "time [ms]")
    } else {
        (1.0, "time [s]")
    };
    let speed = points(&t, table.column("speed_rpm"), scale);
    if speed.is_empty() {
        bail!("the recording has no speed_rpm values");
    }
    let band = match (table.column("speed_rpm_min"), table.column("speed_rpm_max")) {
        (Some(lo), Some(hi)) => Some(Band {
            colour: RGBColor(160, 200, 160),
            bars: t
                .iter()
                .zip(lo.iter().zip(&hi))
                .filter(|(t, (a, b))| t.is_finite() && a.is_finite() && b.is_finite())
                .map(|(&t, (&a, &b))| (t * scale, a, b))
                .collect(),
        }),
        _ => None,
    };
    let grey = RGBColor(60, 60, 60);
    let panels = [
        Panel {
            caption: "speed",
            y_label: "speed [rpm]",
            curves: vec![
                Curve {
                    label: "speed",
                    colour: RGBColor(44, 160, 44),
                    dashed: false,
                    points: speed,
                },
                Curve {
                    label: "reference",
                    colour: grey,
                    dashed: true,
                    points: points(&t, table.column("speed_ref_rpm"), scale),
                },
            ],
            band,
        },
        Panel {
            caption: "torque",
            y_label: "torque [N m]",
            curves: vec![
                Curve {
                    label: "Te (estimated)",
                    colour: RGBColor(31, 119, 180),
                    dashed: false,
                    points: points(&t, table.column("te_nm"), scale),
                },
                Curve {
                    label: "Te*",
                    colour: RGBColor(214, 39, 40),
                    dashed: false,
                    points: points(&t, table.column("te_ref_nm"), scale),
                },
                Curve {
                    label: "load",
                    colour: grey,
                    dashed: true,
                    points: points(&t, table.column("load_nm"), scale),
                },
            ],
            band: None,
        },
    ];
    register_font()?;
    let size = pmsm_experiment::plots::FIGURE_SIZE_PX;
    let root = BitMapBackend::new(png, size).into_drawing_area();
    let fail = |e: &dyn std::fmt::Display| anyhow!("cannot draw {}: {e}", png.display());
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let root = root
        .titled(title, (FONT_FAMILY, 26))
        .map_err(|e| fail(&e))?;
    let (top, bottom) = root.split_vertically(size.1 / 2 - 20);
    let mark = marker.map(|m| ((m.t_s - span.zero_s) * scale, m.label.as_str()));
    for (area, panel) in [(&top, &panels[0]), (&bottom, &panels[1])] {
        draw_panel(area, panel, (t0 * scale, t1 * scale), x_label, mark).map_err(|e| fail(&e))?;
    }
    root.present().map_err(|e| fail(&e))?;
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
    (x0, x1): (f64, f64),
    x_label: &str,
    mark: Option<(f64, &str)>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let values = panel
        .curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.1))
        .chain(
            panel
                .band
                .iter()
                .flat_map(|b| b.bars.iter().flat_map(|p| [p.1, p.2])),
        );
    let (mut lo, mut hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    let margin = ((hi - lo) * 0.06).max(1e-3);
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let ms = x_label.contains("[ms]");
    let mut chart = ChartBuilder::on(area)
        .caption(panel.caption, (FONT_FAMILY, 22))
        .margin(12)
        .margin_right(30)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(x0..x1, (lo - margin)..(hi + margin))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(panel.y_label)
        .x_label_formatter(&|v| {
            if ms {
                format!("{v:.0}")
            } else {
                format!("{v:.2}")
            }
        })
        .y_label_formatter(&|v| {
            if hi - lo > 20.0 {
                format!("{v:.0}")
            } else {
                format!("{v:.1}")
            }
        })
        .label_style((FONT_FAMILY, 16))
        .axis_desc_style((FONT_FAMILY, 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    if let Some(band) = &panel.band {
        let colour = band.colour;
        chart
            .draw_series(
                band.bars
                    .iter()
                    .map(|&(t, a, b)| PathElement::new(vec![(t, a), (t, b)], colour)),
            )?
            .label("min .. max per window")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(6))
            });
    }
    for c in &panel.curves {
        if c.points.is_empty() {
            continue;
        }
        let colour = c.colour;
        let style = colour.stroke_width(2);
        let series = if c.dashed {
            chart.draw_series(DashedLineSeries::new(c.points.iter().copied(), 8, 5, style))?
        } else {
            chart.draw_series(LineSeries::new(c.points.iter().copied(), style))?
        };
        series.label(c.label).legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
        });
    }
    if let Some((t, label)) = mark {
        let colour = RGBColor(200, 0, 160);
        let (y0, y1) = (lo - margin, hi + margin);
        chart
            .draw_series(DashedLineSeries::new(
                [(t, y0), (t, y1)],
                6,
                4,
                colour.stroke_width(2),
            ))?
            .label(label.to_string())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FONT_FAMILY, 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// The instant a recording's `first_fault` column (a `record` file, a
/// `monitor --csv` file) first turns non-zero: where the first fault since
/// the last clear latched, if it did within the recording.
pub fn first_fault_marker(table: &Table) -> Option<Marker> {
    let t = table.column("t_s")?;
    let first = table.column("first_fault")?;
    // Not the first row: a recording that begins in a fault does not show
    // when it latched.
    let at = (1..first.len()).find(|&i| first[i] > 0.0 && first[i - 1] == 0.0)?;
    let code = first[at] as u16;
    let name = pmsm_rt::FaultCode::from_code(code).map_or("unknown", |c| c.name());
    Some(Marker {
        t_s: t[at],
        label: format!("fault {code} ({name}) at {:.4} s", t[at]),
    })
}

/// The PNG beside `recording`: the same name with `.png`.
pub fn png_beside(recording: &Path) -> std::path::PathBuf {
    recording.with_extension("png")
}

/// Reads `recording` and draws it whole into `png`; a flight-recorder
/// dump with its trigger instant marked and its losses in the title.
pub fn plot_file(recording: &Path, png: &Path) -> Result<()> {
    let table = Table::read(recording)?;
    let name = recording.file_name().map_or_else(
        || recording.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let (title, marker) = match crate::recording::dump_header(recording)? {
        Some(dump) => {
            let trigger = match &dump.trigger {
                pmsm_api::DumpTrigger::Request => "dump request".to_string(),
                pmsm_api::DumpTrigger::Fault { code, name } => format!("fault {code} ({name})"),
            };
            let title = format!(
                "{name}: {trigger}, {} samples at {} Hz, {} lost",
                dump.samples, dump.sample_rate_hz, dump.lost
            );
            let marker = Marker {
                t_s: dump.trigger_t_s,
                label: format!("{trigger} at {:.4} s", dump.trigger_t_s),
            };
            (title, Some(marker))
        }
        None => (
            format!("{name}: {} rows", table.rows.len()),
            first_fault_marker(&table),
        ),
    };
    draw_marked(&table, png, &title, Span::ALL, marker.as_ref())
        .with_context(|| format!("cannot plot {}", recording.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recording_marks_where_its_first_fault_latched() {
        let table = Table::from_csv(
            "period,t_s,state,first_fault,speed_rpm\n\
             0,0,running,0,1\n\
             1,0.00005,running,0,1\n\
             2,0.0001,fault,4,1\n\
             3,0.00015,fault,4,1\n",
        )
        .unwrap();
        let m = first_fault_marker(&table).expect("a marker");
        assert_eq!(m.t_s, 0.0001);
        assert_eq!(m.label, "fault 4 (heartbeat-lost) at 0.0001 s");
        let in_fault = Table::from_csv("t_s,first_fault\n0,4\n1,4\n").unwrap();
        assert_eq!(first_fault_marker(&in_fault), None);
    }
}
