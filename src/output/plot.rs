//! PNG charts drawn with plotters and the embedded DejaVu Sans font (nothing to install).

use crate::element::{ElementRun, Measure};
use crate::error::{Error, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// The font family name registered for every chart.
pub const FONT: &str = "sans-serif";

/// Registers the embedded font with plotters (idempotent).
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The DejaVu bytes are a valid TrueType font shipped inside the dejavu crate.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

fn range_of(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.05 * hi.abs().max(1.0)
    };
    (lo - pad, hi + pad)
}

/// Draws the element run: the stress-to-strain-rate ratio of each segment (or the pressure for a
/// volumetric loading) and the orientation components, both against the measured strain.
pub fn element(path: &Path, run: &ElementRun, title: &str) -> Result<()> {
    register_font();
    let err = |e: String| Error::Plot {
        path: path.to_path_buf(),
        message: e,
    };
    let tmp = super::temp_path(path).with_extension("png");
    {
        let root = BitMapBackend::new(&tmp, (1400, 620)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let root = root
            .titled(title, (FONT, 24))
            .map_err(|e| err(e.to_string()))?;
        let (left, right) = root.split_horizontally(700);
        let volumetric = run.measures.iter().all(|m| *m == Measure::Volumetric);
        let xs: Vec<f64> = run
            .rows
            .iter()
            .map(|r| if volumetric { 1.0 - r.j } else { r.strain })
            .collect();
        let ys: Vec<f64> = run
            .rows
            .iter()
            .map(|r| {
                if volumetric {
                    r.pressure
                } else {
                    r.apparent_viscosity
                }
            })
            .collect();
        let (x0, x1) = range_of(xs.iter().copied().chain([0.0]));
        let (y0, y1) = range_of(ys.iter().copied().chain([0.0]));
        let mut chart = ChartBuilder::on(&left)
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(90)
            .caption(
                if volumetric {
                    "pressure against volumetric strain"
                } else {
                    "stress / strain rate"
                },
                (FONT, 20),
            )
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(if volumetric {
                "1 − J"
            } else {
                "strain of the measured component"
            })
            .y_desc(if volumetric {
                "pressure P (Pa)"
            } else {
                "apparent viscosity (Pa·s)"
            })
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let palette = [
            BLUE,
            RED,
            RGBColor(0, 140, 0),
            MAGENTA,
            RGBColor(0, 150, 150),
            BLACK,
        ];
        for (si, m) in run.measures.iter().enumerate() {
            let pts: Vec<(f64, f64)> = run
                .rows
                .iter()
                .zip(xs.iter().zip(&ys))
                .filter(|(r, (_, y))| r.segment == si && y.is_finite())
                .map(|(_, (x, y))| (*x, *y))
                .collect();
            let color: RGBColor = palette_color(&palette, si);
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?
                .label(format!("segment {si}: {}", m.label()))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 14))
            .draw()
            .map_err(|e| err(e.to_string()))?;

        let mut chart = ChartBuilder::on(&right)
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .caption("orientation tensor a", (FONT, 20))
            .build_cartesian_2d(x0..x1, -0.55..1.05)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(if volumetric {
                "1 − J"
            } else {
                "strain of the measured component"
            })
            .y_desc("component")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        if run.rows.first().and_then(|r| r.a2).is_some() {
            let comps: [(&str, Component); 4] = [
                ("a11", |a| a.xx),
                ("a22", |a| a.yy),
                ("a33", |a| a.zz),
                ("a12", |a| a.xy),
            ];
            for (ci, (name, get)) in comps.iter().enumerate() {
                let pts: Vec<(f64, f64)> = run
                    .rows
                    .iter()
                    .zip(&xs)
                    .filter_map(|(r, x)| r.a2.map(|a| (*x, get(&a))))
                    .collect();
                let color = palette_color(&palette, ci);
                chart
                    .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                    .map_err(|e| err(e.to_string()))?
                    .label(*name)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT, 14))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Picks one component of a symmetric tensor.
type Component = fn(&crate::material::Sym3) -> f64;

fn palette_color(p: &[RGBColor], i: usize) -> RGBColor {
    p[i % p.len()]
}

/// One curve of a chart: label, colour and points.
pub struct Curve {
    pub label: String,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
    /// Draw markers instead of a line.
    pub markers: bool,
}

/// A single x–y chart with a legend (PNG).
pub fn xy_chart(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    curves: &[Curve],
) -> Result<()> {
    register_font();
    let err = |e: String| Error::Plot {
        path: path.to_path_buf(),
        message: e,
    };
    let tmp = super::temp_path(path).with_extension("png");
    {
        let root = BitMapBackend::new(&tmp, (900, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let (x0, x1) = range_of(curves.iter().flat_map(|c| c.points.iter().map(|p| p.0)));
        let (y0, y1) = range_of(curves.iter().flat_map(|c| c.points.iter().map(|p| p.1)));
        let mut chart = ChartBuilder::on(&root)
            .margin(20)
            .caption(title, (FONT, 22))
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for c in curves {
            let color = c.color;
            if c.markers {
                chart
                    .draw_series(c.points.iter().map(|p| Circle::new(*p, 3, color.filled())))
                    .map_err(|e| err(e.to_string()))?
                    .label(c.label.clone())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 3, color.filled()));
            } else {
                chart
                    .draw_series(LineSeries::new(c.points.clone(), color.stroke_width(2)))
                    .map_err(|e| err(e.to_string()))?
                    .label(c.label.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                    });
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 15))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
