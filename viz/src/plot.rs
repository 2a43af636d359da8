//! Line charts as PNG (training curves, accuracy-threshold curves, refinement comparisons),
//! drawn with plotters into memory: axes with ticks, a title, axis labels and a legend, in the
//! Hack typeface embedded by `epaint_default_fonts` (no system fonts are read).

use std::sync::Once;

use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::visualize::Canvas;

/// One named line.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// Line colour, RGB8.
    pub color: [u8; 3],
    /// (x, y) points, drawn in this order.
    pub points: Vec<(f64, f64)>,
}

/// A chart description.
#[derive(Debug, Clone, Default)]
pub struct LinePlot {
    /// Title above the chart.
    pub title: String,
    /// Text under the x axis.
    pub x_label: String,
    /// Text beside the y axis.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Fixed axis ranges; `None` fits the data.
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range; `None` fits the data.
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

/// The font family every chart's text is set in.
const FAMILY: &str = "sans-serif";
/// Text sizes, pixels: title, tick labels, axis labels and legend.
const TITLE_PX: u32 = 20;
const TICK_PX: u32 = 14;
const LABEL_PX: u32 = 16;
/// About how many ticks each axis gets.
const X_TICKS: usize = 7;
const Y_TICKS: usize = 6;

/// Registers the embedded typeface once per process (plotters keeps a global font table).
fn register_typeface() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font shipped by the crate: registering cannot fail
        // unless the crate is broken, and then the chart is drawn without text.
        let _ = register_font(
            FAMILY,
            FontStyle::Normal,
            epaint_default_fonts::HACK_REGULAR,
        );
    });
}

/// The tick spacing plotters will choose for `span` with about `ticks` ticks (1, 2 or 5 times
/// a power of ten), for the number of decimals the labels need.
fn tick_step(span: f64, ticks: usize) -> f64 {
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

/// A tick label with as many decimals as the step needs (`10`, `0.25`), the same on the whole
/// axis.
fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    let s = format!("{v:.decimals$}");
    // No "-0".
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// The range of the finite values, widened when empty or flat.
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
        register_typeface();
        let mut rgb = vec![255u8; (width as usize) * (height as usize) * 3];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
            if let Err(e) = self.draw(&root) {
                // Only a missing font can fail a drawing in memory: keep what was drawn.
                eprintln!("plot {:?}: {e}", self.title);
            }
        }
        Canvas { width, height, rgb }
    }

    fn draw(
        &self,
        root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    ) -> Result<(), Box<dyn std::error::Error + '_>> {
        root.fill(&WHITE)?;
        let all = || self.series.iter().flat_map(|s| s.points.iter());
        let (x0, x1) = self.x_range.unwrap_or_else(|| range(all().map(|p| p.0)));
        let (y0, y1) = self.y_range.unwrap_or_else(|| range(all().map(|p| p.1)));
        let (x_step, y_step) = (
            tick_step(x1 - x0, X_TICKS) / 2.0,
            tick_step(y1 - y0, Y_TICKS) / 2.0,
        );
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FAMILY, TITLE_PX))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(self.x_label.as_str())
            .y_desc(self.y_label.as_str())
            .label_style((FAMILY, TICK_PX))
            .axis_desc_style((FAMILY, LABEL_PX))
            .x_labels(X_TICKS)
            .y_labels(Y_TICKS)
            .x_label_formatter(&|v| tick_label(*v, x_step))
            .y_label_formatter(&|v| tick_label(*v, y_step))
            .light_line_style(RGBColor(240, 240, 240))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()?;
        for s in &self.series {
            let color = RGBColor(s.color[0], s.color[1], s.color[2]);
            // Non-finite points are left out (the line joins their neighbours); points outside
            // a fixed range are drawn on its edge.
            let points: Vec<(f64, f64)> = s
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|&(x, y)| (x.clamp(x0, x1), y.clamp(y0, y1)))
                .collect();
            let drawn = if points.len() == 1 {
                chart.draw_series(std::iter::once(Circle::new(points[0], 3, color.filled())))?
            } else {
                chart.draw_series(LineSeries::new(points, color.stroke_width(2)))?
            };
            drawn.label(s.name.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(3))
            });
        }
        if !self.series.is_empty() {
            chart
                .configure_series_labels()
                .position(if self.legend_at_bottom {
                    SeriesLabelPosition::LowerRight
                } else {
                    SeriesLabelPosition::UpperRight
                })
                .label_font((FAMILY, TICK_PX))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .draw()?;
        }
        root.present()?;
        Ok(())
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

    #[test]
    fn a_png_curve_rises_where_its_data_rises() {
        // Data up from x = 0 to 4, then down to x = 8: decoded from the PNG, the curve's
        // topmost pixel per column climbs (smaller rows) over the first half and falls over
        // the second, and its peak column is near x = 4.
        let plot = LinePlot {
            title: "rise and fall".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![Series {
                name: "a".into(),
                color: PALETTE[2],
                points: (0..=8)
                    .map(|i| (i as f64, 4.0 - (i as f64 - 4.0).abs()))
                    .collect(),
            }],
            legend_at_bottom: true,
            ..Default::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        plot.render(480, 320).save_png(&path).unwrap();
        let image = morefusion_data::imageio::read_rgb(&path).unwrap();
        assert_eq!((image.width, image.height), (480, 320));
        let top: Vec<(u32, u32)> = (0..image.width)
            .filter_map(|x| {
                (0..image.height)
                    .find(|&y| {
                        let i = ((y * image.width + x) * 3) as usize;
                        image.data[i..i + 3] == PALETTE[2]
                    })
                    .map(|y| (x, y))
            })
            .collect();
        assert!(
            top.len() > 200,
            "the curve spans the plot: {} columns",
            top.len()
        );
        let (first, last) = (top[0].0, top[top.len() - 1].0);
        let row_at = |f: f64| {
            let x = first + ((last - first) as f64 * f) as u32;
            top.iter().find(|(c, _)| *c >= x).unwrap().1
        };
        assert!(
            row_at(0.05) > row_at(0.25) + 20,
            "rises over the first half"
        );
        assert!(row_at(0.25) > row_at(0.45) + 20, "still rising");
        assert!(
            row_at(0.95) > row_at(0.75) + 20,
            "falls over the second half"
        );
        let peak = top.iter().min_by_key(|(_, y)| *y).unwrap().0;
        let peak_at = (peak - first) as f64 / (last - first) as f64;
        assert!((peak_at - 0.5).abs() < 0.05, "peak at {peak_at}");
    }

    #[test]
    fn tick_labels_share_their_decimals() {
        let step = tick_step(0.065 - 0.055, 6) / 2.0;
        let labels: Vec<String> = [0.055, 0.06, 0.065]
            .iter()
            .map(|&v| tick_label(v, step))
            .collect();
        assert_eq!(labels, ["0.055", "0.060", "0.065"]);
        assert_eq!(tick_label(10.0, tick_step(40.0, 7)), "10");
        assert_eq!(tick_label(-0.0001, 0.5), "0.0");
        assert_eq!(tick_label(-0.2, 1.0), "0");
        assert_eq!(tick_label(-0.0001, 0.05), "0.00");
    }

    #[test]
    fn text_is_drawn_with_the_embedded_font() {
        // The same chart with and without a long title: the title's glyphs change dark
        // pixels above the plot area (no text at all would leave them equal).
        let dark = |title: &str| {
            let c = LinePlot {
                title: title.into(),
                series: vec![Series {
                    name: "a".into(),
                    color: PALETTE[0],
                    points: vec![(0.0, 0.0), (1.0, 1.0)],
                }],
                ..Default::default()
            }
            .render(400, 300);
            c.rgb[..400 * 30 * 3]
                .chunks_exact(3)
                .filter(|p| p.iter().all(|&v| v < 128))
                .count()
        };
        assert_eq!(dark(""), 0);
        assert!(dark("Validation ADD(-S) AUC, lower case") > 100);
    }
}
