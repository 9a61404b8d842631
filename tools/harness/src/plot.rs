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
pub fn line_plot(
    path: &Path,
    series: &[Series],
    x_range: (f64, f64),
    y_max: f64,
    grid_y: f64,
) -> Result<()> {
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .build_cartesian_2d(x_range.0..x_range.1, 0.0..y_max)
        .map_err(|e| anyhow!("plot: {e}"))?;
    let mut g = 0.0;
    while g <= y_max + 1e-9 {
        chart
            .draw_series(LineSeries::new(
                vec![(x_range.0, g), (x_range.1, g)],
                RGBColor(225, 225, 225).stroke_width(1),
            ))
            .map_err(|e| anyhow!("plot: {e}"))?;
        g += grid_y.max(y_max / 50.0);
    }
    chart
        .draw_series(LineSeries::new(
            vec![(x_range.0, 0.0), (x_range.0, y_max)],
            BLACK.stroke_width(2),
        ))
        .map_err(|e| anyhow!("plot: {e}"))?;
    chart
        .draw_series(LineSeries::new(
            vec![(x_range.0, 0.0), (x_range.1, 0.0)],
            BLACK.stroke_width(2),
        ))
        .map_err(|e| anyhow!("plot: {e}"))?;
    for s in series {
        chart
            .draw_series(LineSeries::new(s.points.clone(), s.color.stroke_width(3)))
            .map_err(|e| anyhow!("plot: {e}"))?;
    }
    root.present()
        .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    Ok(())
}

/// What a trajectory plot shows (Figure 5.3): robot path (blue), box path (red), the goal (green),
/// box outlines (grey) every `outline_every` poses, obstacles (black). Axes equally scaled.
pub struct TrajectoryPlot<'a> {
    /// Robot poses.
    pub robot: &'a [push_models::Pose2],
    /// Box poses.
    pub object: &'a [push_models::Pose2],
    /// Goal.
    pub goal: [f64; 2],
    /// Box half extents (x, y).
    pub box_half: [f64; 2],
    /// Outline period in poses.
    pub outline_every: usize,
    /// Obstacles as rectangles.
    pub obstacles: &'a [push_models::geometry::OrientedRect],
    /// Corridor circles (x, y, radius), drawn as green outlines.
    pub corridor: &'a [[f64; 3]],
    /// More box paths (other runs), drawn thinner.
    pub extra_objects: &'a [Vec<push_models::Pose2>],
    /// More robot paths (other runs), drawn thinner.
    pub extra_robots: &'a [Vec<push_models::Pose2>],
}

/// Draws a [`TrajectoryPlot`] to a PNG.
pub fn trajectory_plot(path: &Path, p: &TrajectoryPlot) -> Result<()> {
    let pts = p
        .robot
        .iter()
        .chain(p.object)
        .chain(p.extra_objects.iter().flatten())
        .chain(p.extra_robots.iter().flatten())
        .map(|q| (q.x, q.y))
        .chain(std::iter::once((p.goal[0], p.goal[1])));
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let pad = 0.6;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let half = ((x1 - x0).max((y1 - y0) * 1.6) / 2.0 + pad).max(1.0);
    let (w, h) = (960u32, 600u32);
    let half_y = half * h as f64 / w as f64;
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(10)
        .build_cartesian_2d(cx - half..cx + half, cy - half_y..cy + half_y)
        .map_err(|e| anyhow!("plot: {e}"))?;
    let e = |e| anyhow!("plot: {e:?}");
    // 1 m grid.
    let mut g = (cx - half).floor();
    while g <= cx + half {
        chart
            .draw_series(LineSeries::new(
                vec![(g, cy - half_y), (g, cy + half_y)],
                RGBColor(230, 230, 230),
            ))
            .map_err(e)?;
        g += 1.0;
    }
    let mut g = (cy - half_y).floor();
    while g <= cy + half_y {
        chart
            .draw_series(LineSeries::new(
                vec![(cx - half, g), (cx + half, g)],
                RGBColor(230, 230, 230),
            ))
            .map_err(e)?;
        g += 1.0;
    }
    for o in p.obstacles {
        let c: Vec<(f64, f64)> = o.corners().iter().map(|v| (v.x, v.y)).collect();
        chart
            .draw_series(std::iter::once(Polygon::new(c, BLACK.filled())))
            .map_err(e)?;
    }
    for c in p.corridor.iter().step_by(3) {
        let ring: Vec<(f64, f64)> = (0..=32)
            .map(|k| {
                let a = k as f64 / 32.0 * std::f64::consts::TAU;
                (c[0] + c[2] * a.cos(), c[1] + c[2] * a.sin())
            })
            .collect();
        chart
            .draw_series(LineSeries::new(
                ring,
                RGBColor(150, 210, 150).stroke_width(1),
            ))
            .map_err(e)?;
    }
    for q in p.object.iter().step_by(p.outline_every.max(1)) {
        let r = push_models::geometry::OrientedRect::new(*q, p.box_half[0], p.box_half[1]);
        let mut c: Vec<(f64, f64)> = r.corners().iter().map(|v| (v.x, v.y)).collect();
        c.push(c[0]);
        chart
            .draw_series(LineSeries::new(c, GREY.stroke_width(1)))
            .map_err(e)?;
    }
    for r in p.extra_robots {
        chart
            .draw_series(LineSeries::new(
                r.iter().map(|q| (q.x, q.y)),
                RGBColor(150, 180, 235).stroke_width(1),
            ))
            .map_err(e)?;
    }
    for o in p.extra_objects {
        chart
            .draw_series(LineSeries::new(
                o.iter().map(|q| (q.x, q.y)),
                RGBColor(235, 140, 140).stroke_width(1),
            ))
            .map_err(e)?;
    }
    chart
        .draw_series(LineSeries::new(
            p.robot.iter().map(|q| (q.x, q.y)),
            BLUE.stroke_width(2),
        ))
        .map_err(e)?;
    chart
        .draw_series(LineSeries::new(
            p.object.iter().map(|q| (q.x, q.y)),
            RED.stroke_width(3),
        ))
        .map_err(e)?;
    chart
        .draw_series(std::iter::once(Circle::new(
            (p.goal[0], p.goal[1]),
            8,
            GREEN.filled(),
        )))
        .map_err(e)?;
    root.present()
        .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    Ok(())
}
