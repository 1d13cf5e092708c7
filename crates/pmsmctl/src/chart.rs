//! A line chart in the terminal drawn with braille characters: each cell
//! holds 2 x 4 dots, so a chart of W x H cells has 2W x 4H dots.

use std::fmt::Write as _;

/// A colour of a series (ANSI foreground code).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Colour {
    /// The measured speed.
    Green,
    /// The reference.
    Yellow,
    /// The envelope of each window (min to max).
    Cyan,
}

impl Colour {
    fn ansi(self) -> &'static str {
        match self {
            Colour::Green => "\x1b[32m",
            Colour::Yellow => "\x1b[33m",
            Colour::Cyan => "\x1b[36m",
        }
    }
}

/// Dots set per cell, and the colour the cell is drawn in.
pub struct Canvas {
    width: usize,
    height: usize,
    cells: Vec<u8>,
    colours: Vec<Option<Colour>>,
}

/// Bit of the braille dot at column `dx` (0, 1) and row `dy` (0..4) of a
/// cell (Unicode braille patterns, U+2800).
fn dot_bit(dx: usize, dy: usize) -> u8 {
    match (dx, dy) {
        (0, 0) => 0x01,
        (0, 1) => 0x02,
        (0, 2) => 0x04,
        (1, 0) => 0x08,
        (1, 1) => 0x10,
        (1, 2) => 0x20,
        (0, _) => 0x40,
        _ => 0x80,
    }
}

impl Canvas {
    /// An empty canvas of `width` x `height` cells.
    pub fn new(width: usize, height: usize) -> Canvas {
        let (width, height) = (width.max(1), height.max(1));
        Canvas {
            width,
            height,
            cells: vec![0; width * height],
            colours: vec![None; width * height],
        }
    }

    /// Dots across.
    pub fn dots_x(&self) -> usize {
        self.width * 2
    }

    /// Dots down.
    pub fn dots_y(&self) -> usize {
        self.height * 4
    }

    /// Sets dot (`x`, `y`), `y` = 0 at the top; off-canvas dots are ignored.
    pub fn set(&mut self, x: i64, y: i64, colour: Colour) {
        if x < 0 || y < 0 || x as usize >= self.dots_x() || y as usize >= self.dots_y() {
            return;
        }
        let (x, y) = (x as usize, y as usize);
        let cell = (y / 4) * self.width + x / 2;
        self.cells[cell] |= dot_bit(x % 2, y % 4);
        self.colours[cell] = Some(colour);
    }

    /// A straight line of dots between two points.
    pub fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), colour: Colour) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        // Bounded: a line never has more dots than its longer side.
        for _ in 0..=(dx.max(-dy) + 1) {
            self.set(x, y, colour);
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    /// The rows as text; with `ansi`, each cell in its colour.
    pub fn rows(&self, ansi: bool) -> Vec<String> {
        (0..self.height)
            .map(|row| {
                let mut s = String::new();
                let mut current: Option<Colour> = None;
                for col in 0..self.width {
                    let k = row * self.width + col;
                    if ansi && self.colours[k] != current && self.cells[k] != 0 {
                        current = self.colours[k];
                        if let Some(c) = current {
                            s.push_str(c.ansi());
                        }
                    }
                    s.push(char::from_u32(0x2800 + u32::from(self.cells[k])).unwrap_or(' '));
                }
                if ansi && current.is_some() {
                    s.push_str("\x1b[0m");
                }
                s
            })
            .collect()
    }
}

/// One series to draw: points (t, v), in time order.
pub struct Series<'a> {
    /// The points.
    pub points: &'a [(f64, f64)],
    /// Its colour.
    pub colour: Colour,
    /// Vertical bars (min, max) at each point, drawn under the line.
    pub envelope: Option<&'a [(f64, f64)]>,
}

/// A chart of `series` over `t_from ..= t_to`, `width` x `height` cells
/// plus a y axis of labels on the left.
pub fn render(
    series: &[Series<'_>],
    (t_from, t_to): (f64, f64),
    width: usize,
    height: usize,
    ansi: bool,
) -> Vec<String> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for s in series {
        let envelope = s.envelope.unwrap_or(&[]).iter().flat_map(|&(a, b)| [a, b]);
        for v in s.points.iter().map(|p| p.1).chain(envelope) {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    let margin = ((hi - lo) * 0.08).max(1.0);
    let (lo, hi) = (lo - margin, hi + margin);
    const LABEL: usize = 8;
    let mut canvas = Canvas::new(width.saturating_sub(LABEL + 1).max(10), height.max(2));
    let span = (t_to - t_from).max(1e-9);
    let (dots_x, dots_y) = (canvas.dots_x(), canvas.dots_y());
    let x_of = |t: f64| ((t - t_from) / span * (dots_x - 1) as f64).round() as i64;
    let y_of = |v: f64| ((hi - v) / (hi - lo) * (dots_y - 1) as f64).round() as i64;
    for s in series {
        if let Some(envelope) = s.envelope {
            for (&(t, _), &(a, b)) in s.points.iter().zip(envelope) {
                if a.is_finite() && b.is_finite() {
                    canvas.line((x_of(t), y_of(a)), (x_of(t), y_of(b)), Colour::Cyan);
                }
            }
        }
        let finite = s.points.iter().filter(|p| p.1.is_finite() && p.0 >= t_from);
        let mut previous: Option<(i64, i64)> = None;
        for &(t, v) in finite {
            let p = (x_of(t), y_of(v));
            match previous {
                Some(q) => canvas.line(q, p, s.colour),
                None => canvas.set(p.0, p.1, s.colour),
            }
            previous = Some(p);
        }
    }
    let rows = canvas.rows(ansi);
    let last = rows.len().saturating_sub(1);
    rows.into_iter()
        .enumerate()
        .map(|(k, row)| {
            let mut line = String::new();
            let label = if k == 0 {
                format!("{hi:>LABEL$.0}")
            } else if k == last {
                format!("{lo:>LABEL$.0}")
            } else if k == last / 2 {
                format!("{:>LABEL$.0}", (hi + lo) / 2.0)
            } else {
                " ".repeat(LABEL)
            };
            let _ = write!(line, "{label}\u{2502}{row}");
            line
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rising_line_fills_the_corners() {
        let points = [(0.0, 0.0), (1.0, 100.0)];
        let rows = render(
            &[Series {
                points: &points,
                colour: Colour::Green,
                envelope: None,
            }],
            (0.0, 1.0),
            30,
            4,
            false,
        );
        assert_eq!(rows.len(), 4);
        let cells: Vec<Vec<char>> = rows
            .iter()
            .map(|r| r.split('\u{2502}').nth(1).unwrap().chars().collect())
            .collect();
        // Bottom left and top right hold dots, top left and bottom right none.
        assert_ne!(cells[3][0], '\u{2800}');
        assert_ne!(*cells[0].last().unwrap(), '\u{2800}');
        assert_eq!(cells[0][0], '\u{2800}');
        assert_eq!(*cells[3].last().unwrap(), '\u{2800}');
        assert!(rows[0].trim_start().starts_with("108"), "{}", rows[0]);
    }

    #[test]
    fn dots_map_to_the_braille_bits() {
        let mut c = Canvas::new(1, 1);
        c.set(0, 0, Colour::Green);
        c.set(1, 3, Colour::Green);
        c.set(5, 5, Colour::Green); // off the canvas: ignored
        assert_eq!(c.rows(false), vec!["\u{2881}".to_string()]);
        assert!(c.rows(true)[0].starts_with("\x1b[32m"));
    }
}
