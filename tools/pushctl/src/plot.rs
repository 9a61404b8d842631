//! Text-free PNG plots (no fonts needed on a fresh machine): the legend and axis ranges are written
//! in the Markdown beside each plot.

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use std::path::Path;

/// A named series of (x, y) points with its colour.
pub struct Series<'a> {
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Line colour.
    pub color: RGBColor,
    /// Name (for the Markdown legend).
    pub name: &'a str,
}

/// Colour names for the Markdown legend.
pub fn color_name(c: &RGBColor) -> &'static str {
    match (c.0, c.1, c.2) {
        (200, 30, 30) => "red",
        (30, 90, 200) => "blue",
        (40, 160, 60) => "green",
        (120, 120, 120) => "grey",
        (230, 150, 20) => "orange",
        _ => "black",
    }
}

/// The palette.
pub const RED: RGBColor = RGBColor(200, 30, 30);
/// Blue.
pub const BLUE: RGBColor = RGBColor(30, 90, 200);
/// Green.
pub const GREEN: RGBColor = RGBColor(40, 160, 60);
/// Grey.
pub const GREY: RGBColor = RGBColor(120, 120, 120);

/// Line plot of the series over [x0, x1] × [0, y_max] with horizontal grid lines every `grid_y`.
pub fn line_plot(path: &Path, series: &[Series], x_range: (f64, f64), y_max: f64, grid_y: f64) -> Result<()> {
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .build_cartesian_2d(x_range.0..x_range.1, 0.0..y_max)
        .map_err(|e| anyhow!("plot: {e}"))?;
    let mut g = 0.0;
    while g <= y_max + 1e-9 {
        chart
            .draw_series(LineSeries::new(vec![(x_range.0, g), (x_range.1, g)], RGBColor(225, 225, 225).stroke_width(1)))
            .map_err(|e| anyhow!("plot: {e}"))?;
        g += grid_y.max(y_max / 50.0);
    }
    chart
        .draw_series(LineSeries::new(vec![(x_range.0, 0.0), (x_range.0, y_max)], BLACK.stroke_width(2)))
        .map_err(|e| anyhow!("plot: {e}"))?;
    chart
        .draw_series(LineSeries::new(vec![(x_range.0, 0.0), (x_range.1, 0.0)], BLACK.stroke_width(2)))
        .map_err(|e| anyhow!("plot: {e}"))?;
    for s in series {
        chart.draw_series(LineSeries::new(s.points.clone(), s.color.stroke_width(3))).map_err(|e| anyhow!("plot: {e}"))?;
    }
    root.present().map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    Ok(())
}
