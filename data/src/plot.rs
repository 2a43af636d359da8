//! Line charts as PNG (training curves, accuracy-threshold curves, refinement comparisons):
//! axes with numbered ticks, a title, axis labels and a legend, in the 3x5 font.

use crate::font::{draw_text, text_height, text_width};
use crate::visualize::Canvas;

/// One named line.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub color: [u8; 3],
    pub points: Vec<(f64, f64)>,
}

/// A chart description.
#[derive(Debug, Clone, Default)]
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Fixed axis ranges; `None` fits the data.
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    /// Legend in the lower right corner instead of the upper right.
    pub legend_at_bottom: bool,
}

/// Distinct line colours.
pub const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
];

fn nice_step(span: f64, ticks: usize) -> f64 {
    let raw = span / ticks.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let r = raw / mag;
    let k = if r < 1.5 {
        1.0
    } else if r < 3.5 {
        2.0
    } else if r < 7.5 {
        5.0
    } else {
        10.0
    };
    k * mag
}

fn fmt_tick(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    format!("{v:.decimals$}")
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    (lo, hi)
}

impl LinePlot {
    /// Renders the chart at `width` x `height` pixels.
    pub fn render(&self, width: u32, height: u32) -> Canvas {
        let (white, black, grey) = ([255, 255, 255], [0, 0, 0], [220, 220, 220]);
        let mut c = Canvas::new(width, height, white);
        let scale = 2;
        let (left, right, top, bottom) = (70.0, 20.0, 40.0, 50.0);
        let (pw, ph) = (width as f64 - left - right, height as f64 - top - bottom);
        let (x0, x1) = self.x_range.unwrap_or_else(|| {
            range(
                self.series
                    .iter()
                    .flat_map(|s| s.points.iter().map(|p| p.0)),
            )
        });
        let (y0, y1) = self.y_range.unwrap_or_else(|| {
            range(
                self.series
                    .iter()
                    .flat_map(|s| s.points.iter().map(|p| p.1)),
            )
        });
        let to_px = |x: f64, y: f64| {
            (
                left + (x - x0) / (x1 - x0) * pw,
                top + ph - (y - y0) / (y1 - y0) * ph,
            )
        };
        // Grid and ticks.
        let xs = nice_step(x1 - x0, 6);
        let mut v = (x0 / xs).ceil() * xs;
        while v <= x1 + 1e-9 * xs {
            let (px, _) = to_px(v, y0);
            c.line((px, top), (px, top + ph), grey, 1);
            let label = fmt_tick(v, xs);
            draw_text(
                &mut c,
                px as i64 - text_width(&label, scale) as i64 / 2,
                (top + ph + 8.0) as i64,
                &label,
                black,
                scale,
            );
            v += xs;
        }
        let ys = nice_step(y1 - y0, 5);
        let mut v = (y0 / ys).ceil() * ys;
        while v <= y1 + 1e-9 * ys {
            let (_, py) = to_px(x0, v);
            c.line((left, py), (left + pw, py), grey, 1);
            let label = fmt_tick(v, ys);
            draw_text(
                &mut c,
                left as i64 - 6 - text_width(&label, scale) as i64,
                py as i64 - text_height(scale) as i64 / 2,
                &label,
                black,
                scale,
            );
            v += ys;
        }
        c.line((left, top), (left, top + ph), black, 1);
        c.line((left, top + ph), (left + pw, top + ph), black, 1);
        // Lines.
        for s in &self.series {
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|&(x, y)| to_px(x.clamp(x0, x1), y.clamp(y0, y1)))
                .collect();
            for w in pts.windows(2) {
                c.line(w[0], w[1], s.color, 2);
            }
            if pts.len() == 1 {
                c.line(pts[0], pts[0], s.color, 5);
            }
        }
        // Title, labels, legend.
        draw_text(&mut c, left as i64, 12, &self.title, black, scale);
        draw_text(
            &mut c,
            (left + pw / 2.0) as i64 - text_width(&self.x_label, scale) as i64 / 2,
            height as i64 - 18,
            &self.x_label,
            black,
            scale,
        );
        draw_text(&mut c, 4, 24, &self.y_label, black, scale);
        let mut ly = if self.legend_at_bottom {
            (top + ph) as i64 - 8 - 16 * self.series.len() as i64
        } else {
            top as i64 + 8
        };
        let lx = (left + pw) as i64
            - self
                .series
                .iter()
                .map(|s| text_width(&s.name, scale) as i64)
                .max()
                .unwrap_or(0)
            - 30;
        for s in &self.series {
            c.line(
                (lx as f64, ly as f64 + 5.0),
                (lx as f64 + 16.0, ly as f64 + 5.0),
                s.color,
                3,
            );
            draw_text(&mut c, lx + 22, ly, &s.name, black, scale);
            ly += 16;
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_each_series_in_its_colour() {
        let plot = LinePlot {
            title: "test".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![
                Series {
                    name: "a".into(),
                    color: PALETTE[0],
                    points: vec![(0.0, 0.0), (1.0, 1.0)],
                },
                Series {
                    name: "b".into(),
                    color: PALETTE[3],
                    points: vec![(0.0, 1.0), (1.0, f64::NAN), (2.0, 0.5)],
                },
            ],
            ..Default::default()
        };
        let c = plot.render(400, 300);
        let count = |col: [u8; 3]| c.rgb.chunks_exact(3).filter(|p| *p == col).count();
        assert!(count(PALETTE[0]) > 200);
        assert!(count(PALETTE[3]) > 200);
        assert_eq!(count([44, 160, 44]), 0);
    }
}
