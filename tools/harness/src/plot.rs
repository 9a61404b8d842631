//! PNG plots with a title, labelled axes (with units) and a legend. The text is set in DejaVu
//! Sans, embedded in the binary (`tools/harness/assets/fonts/`, its licence beside it), so a
//! plot renders the same on a machine without any system font.

use anyhow::{anyhow, Result};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

/// The embedded font (DejaVu Sans 2.37, Bitstream Vera licence: `assets/fonts/LICENSE`).
static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// The font family every plot's text uses.
pub const FONT_FAMILY: &str = "sans-serif";

/// Registers the embedded font with plotters (once per process; later calls are free).
pub fn register_fonts() -> Result<()> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(anyhow!("the embedded plot font could not be read"))
    }
}

/// What a plot says in words: its title and its axes with their units.
#[derive(Debug, Clone, Copy)]
pub struct Labels<'a> {
    /// Title: what the plot shows (goal, world, result).
    pub title: &'a str,
    /// The x axis, with its unit, e.g. "steps ahead (0.1 s each)".
    pub x: &'a str,
    /// The y axis, with its unit, e.g. "position error [mm]".
    pub y: &'a str,
}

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

/// The legend of a chart's labelled series, top left on a light box, in `size` px text.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    size: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .label_font((FONT_FAMILY, size))
        .draw()
}

/// A tick's label: whole numbers without a decimal point ("200000", not "200000.0"), others
/// with up to three decimals and no trailing zeros.
pub fn tick_label(v: f64) -> String {
    if (v - v.round()).abs() < 1e-9 * v.abs().max(1.0) {
        return format!("{:.0}", v.round() + 0.0);
    }
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Line plot of the series over [x0, x1] × [y0, y1]: a title, both axes labelled with their
/// ticks, a light grid, and a legend naming each line. Written as a PNG at `path` and, for
/// zooming in, as an SVG beside it (`path` with the extension `svg`).
pub fn line_plot(
    path: &Path,
    series: &[Series],
    x_range: (f64, f64),
    y_range: (f64, f64),
    labels: &Labels,
) -> Result<()> {
    register_fonts()?;
    let size = (900, 560);
    let png = BitMapBackend::new(path, size).into_drawing_area();
    draw_lines(png, series, x_range, y_range, labels)
        .map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    let svg_path = path.with_extension("svg");
    let svg = SVGBackend::new(&svg_path, size).into_drawing_area();
    draw_lines(svg, series, x_range, y_range, labels)
        .map_err(|e| anyhow!("plot {}: {e}", svg_path.display()))
}

/// The line figure on any plotters backend.
fn draw_lines<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    series: &[Series],
    x_range: (f64, f64),
    y_range: (f64, f64),
    labels: &Labels,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("{e:?}");
    root.fill(&WHITE).map_err(e)?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        // Room for half of the last x tick's label (e.g. "1000000"), centred on the right edge.
        .margin_right(45)
        .caption(labels.title, (FONT_FAMILY, 22))
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(labels.x)
        .y_desc(labels.y)
        .x_label_formatter(&|v| tick_label(*v))
        .y_label_formatter(&|v| tick_label(*v))
        .label_style((FONT_FAMILY, 15))
        .axis_desc_style((FONT_FAMILY, 17))
        .light_line_style(RGBColor(240, 240, 240))
        .draw()
        .map_err(e)?;
    for s in series {
        let color = s.color;
        chart
            .draw_series(LineSeries::new(s.points.clone(), color.stroke_width(3)))
            .map_err(e)?
            .label(s.name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
    }
    draw_legend(&mut chart, 15).map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

/// What a trajectory plot shows (Figure 5.3): robot path (blue), box path (red), the goal (green),
/// box outlines (grey) every `outline_every` poses, obstacles (black). Axes equally scaled.
pub struct TrajectoryPlot<'a> {
    /// Title: what was pushed where, and how it ended.
    pub title: &'a str,
    /// Robot poses.
    pub robot: &'a [push_models::Pose2],
    /// Box poses.
    pub object: &'a [push_models::Pose2],
    /// What the legend calls the pushed object ("box", "cylinder").
    pub object_name: &'a str,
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

/// The largest font size up to `max` (px) at which `title` fits in `width` pixels of `root`, as
/// the embedded font sets it; no smaller than 10 px (a long title then runs off the edges).
fn caption_size<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    max: f64,
    width: u32,
) -> f64 {
    let mut size = max;
    while size > 10.0 {
        match root.estimate_text_size(title, &(FONT_FAMILY, size).into_text_style(root)) {
            Ok((w, _)) if w > width => size -= 1.0,
            _ => break,
        }
    }
    size
}

/// Draws a [`TrajectoryPlot`] to a PNG at `path` and, for zooming in, the same figure as an SVG
/// beside it (`path` with the extension `svg`).
pub fn trajectory_plot(path: &Path, p: &TrajectoryPlot) -> Result<()> {
    register_fonts()?;
    let (w, h) = (960u32, 600u32);
    let png = BitMapBackend::new(path, (w, h)).into_drawing_area();
    draw_trajectory(png, p, (w, h)).map_err(|e| anyhow!("plot {}: {e}", path.display()))?;
    let svg_path = path.with_extension("svg");
    let svg = SVGBackend::new(&svg_path, (w, h)).into_drawing_area();
    draw_trajectory(svg, p, (w, h)).map_err(|e| anyhow!("plot {}: {e}", svg_path.display()))
}

/// Coordinates beyond this many metres from the origin are left out of a map's window: no lab is
/// 10 km across, and a window of 1e308 m is one plotters cannot lay its axes out on.
const MAP_EXTENT_M: f64 = 1e4;

/// The square window (centre x, centre y, half width; m) that holds every finite point within
/// [`MAP_EXTENT_M`] of the origin with 0.6 m to spare, at least 1 m either side of the centre; a
/// 10 m window on the origin when no point qualifies.
pub fn map_window(points: impl Iterator<Item = (f64, f64)>) -> (f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in points.filter(|(x, y)| x.abs() <= MAP_EXTENT_M && y.abs() <= MAP_EXTENT_M) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        return (0.0, 0.0, 5.0);
    }
    let pad = 0.6;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let half = ((x1 - x0).max((y1 - y0) * 1.6) / 2.0 + pad).max(1.0);
    (cx, cy, half)
}

/// The trajectory figure on any plotters backend.
fn draw_trajectory<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    p: &TrajectoryPlot,
    (w, h): (u32, u32),
) -> Result<(), String> {
    let pts = p
        .robot
        .iter()
        .chain(p.object)
        .chain(p.extra_objects.iter().flatten())
        .chain(p.extra_robots.iter().flatten())
        .map(|q| (q.x, q.y))
        .chain(std::iter::once((p.goal[0], p.goal[1])));
    let (cx, cy, half) = map_window(pts);
    let half_y = half * h as f64 / w as f64;
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("{e:?}");
    root.fill(&WHITE).map_err(e)?;
    let title_size = caption_size(&root, p.title, 20.0, w.saturating_sub(24));
    let mut chart = ChartBuilder::on(&root)
        .margin(12)
        .caption(p.title, (FONT_FAMILY, title_size))
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(cx - half..cx + half, cy - half_y..cy + half_y)
        .map_err(e)?;
    // A grid line every metre (the axes are equally scaled).
    let ticks = |lo: f64, hi: f64| ((hi.floor() - lo.ceil()) as usize + 1).clamp(2, 30);
    chart
        .configure_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .x_labels(ticks(cx - half, cx + half))
        .y_labels(ticks(cy - half_y, cy + half_y))
        .disable_x_mesh()
        .disable_y_mesh()
        .label_style((FONT_FAMILY, 14))
        .axis_desc_style((FONT_FAMILY, 16))
        .draw()
        .map_err(e)?;
    let grid = RGBColor(230, 230, 230);
    let mut g = (cx - half).ceil();
    while g <= cx + half {
        chart
            .draw_series(LineSeries::new(
                vec![(g, cy - half_y), (g, cy + half_y)],
                grid,
            ))
            .map_err(e)?;
        g += 1.0;
    }
    let mut g = (cy - half_y).ceil();
    while g <= cy + half_y {
        chart
            .draw_series(LineSeries::new(vec![(cx - half, g), (cx + half, g)], grid))
            .map_err(e)?;
        g += 1.0;
    }
    // Each kind of line gets one legend entry (on its first series).
    let line = |c: RGBColor, w: u32| {
        move |(x, y): (i32, i32)| PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(w))
    };
    for (i, o) in p.obstacles.iter().enumerate() {
        let c: Vec<(f64, f64)> = o.corners().iter().map(|v| (v.x, v.y)).collect();
        let a = chart
            .draw_series(std::iter::once(Polygon::new(c, BLACK.filled())))
            .map_err(e)?;
        if i == 0 {
            a.label("obstacle")
                .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 22, y + 6)], BLACK.filled()));
        }
    }
    let corridor = RGBColor(150, 210, 150);
    for (i, c) in p.corridor.iter().step_by(3).enumerate() {
        let ring: Vec<(f64, f64)> = (0..=32)
            .map(|k| {
                let a = k as f64 / 32.0 * std::f64::consts::TAU;
                (c[0] + c[2] * a.cos(), c[1] + c[2] * a.sin())
            })
            .collect();
        let a = chart
            .draw_series(LineSeries::new(ring, corridor.stroke_width(1)))
            .map_err(e)?;
        if i == 0 {
            a.label("first corridor (circles)")
                .legend(line(corridor, 1));
        }
    }
    for (i, q) in p.object.iter().step_by(p.outline_every.max(1)).enumerate() {
        let r = push_models::geometry::OrientedRect::new(*q, p.box_half[0], p.box_half[1]);
        let mut c: Vec<(f64, f64)> = r.corners().iter().map(|v| (v.x, v.y)).collect();
        c.push(c[0]);
        let a = chart
            .draw_series(LineSeries::new(c, GREY.stroke_width(1)))
            .map_err(e)?;
        if i == 0 {
            a.label(format!("{} outline", p.object_name))
                .legend(line(GREY, 1));
        }
    }
    let (other_robot, other_box) = (RGBColor(150, 180, 235), RGBColor(235, 140, 140));
    for (i, r) in p.extra_robots.iter().enumerate() {
        let a = chart
            .draw_series(LineSeries::new(
                r.iter().map(|q| (q.x, q.y)),
                other_robot.stroke_width(1),
            ))
            .map_err(e)?;
        if i == 0 {
            a.label("robot, other runs").legend(line(other_robot, 1));
        }
    }
    for (i, o) in p.extra_objects.iter().enumerate() {
        let a = chart
            .draw_series(LineSeries::new(
                o.iter().map(|q| (q.x, q.y)),
                other_box.stroke_width(1),
            ))
            .map_err(e)?;
        if i == 0 {
            a.label(format!("{}, other runs", p.object_name))
                .legend(line(other_box, 1));
        }
    }
    chart
        .draw_series(LineSeries::new(
            p.robot.iter().map(|q| (q.x, q.y)),
            BLUE.stroke_width(2),
        ))
        .map_err(e)?
        .label("robot path")
        .legend(line(BLUE, 2));
    chart
        .draw_series(LineSeries::new(
            p.object.iter().map(|q| (q.x, q.y)),
            RED.stroke_width(3),
        ))
        .map_err(e)?
        .label(format!("{} path", p.object_name))
        .legend(line(RED, 3));
    chart
        .draw_series(std::iter::once(Circle::new(
            (p.goal[0], p.goal[1]),
            8,
            GREEN.filled(),
        )))
        .map_err(e)?
        .label("goal")
        .legend(|(x, y)| Circle::new((x + 11, y), 6, GREEN.filled()));
    draw_legend(&mut chart, 14).map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Dark pixels in rows `rows` of a PNG.
    fn ink(path: &Path, rows: std::ops::Range<u32>) -> usize {
        let img = image::open(path).unwrap().to_rgb8();
        rows.flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|c| *c < 100))
            .count()
    }

    #[test]
    fn tick_labels_drop_a_needless_decimal_point() {
        assert_eq!(tick_label(200000.0), "200000");
        assert_eq!(tick_label(-0.0), "0");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(1.5), "1.5");
        assert_eq!(tick_label(-2.125), "-2.125");
    }

    #[test]
    fn plots_carry_their_title_axes_and_legend_in_the_embedded_font() {
        let dir = std::env::temp_dir().join(format!("push-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let series = [Series {
            points: (0..20).map(|i| (i as f64, (i * i) as f64 / 10.0)).collect(),
            color: RED,
            name: "model",
        }];
        let draw = |name: &str, title: &str| {
            let path = dir.join(name);
            let labels = Labels {
                title,
                x: "steps ahead",
                y: "error [mm]",
            };
            line_plot(&path, &series, (0.0, 20.0), (0.0, 40.0), &labels).unwrap();
            path
        };
        let titled = draw("titled.png", "Open-loop position error");
        let untitled = draw("untitled.png", "");
        // The title is set in the top rows: ink there only when there is a title.
        assert!(ink(&titled, 0..40) > 200, "{}", ink(&titled, 0..40));
        assert_eq!(ink(&untitled, 0..20), 0);
        // Tick labels and the axis description below the plot area.
        assert!(ink(&untitled, 510..560) > 200);
        // The line plot's SVG twin says the same.
        let svg = std::fs::read_to_string(titled.with_extension("svg")).unwrap();
        assert!(svg.contains("Open-loop position error"));
        // A trajectory plot with its legend.
        let path = dir.join("trajectory.png");
        let poses: Vec<push_models::Pose2> = (0..30)
            .map(|i| push_models::Pose2::new(i as f64 * 0.1, 0.0, 0.0))
            .collect();
        let boxed = TrajectoryPlot {
            title: "box to (3, 0)",
            robot: &poses,
            object: &poses,
            object_name: "box",
            goal: [3.0, 0.0],
            box_half: [0.16, 0.24],
            outline_every: 10,
            obstacles: &[],
            corridor: &[],
            extra_objects: &[],
            extra_robots: &[],
        };
        trajectory_plot(&path, &boxed).unwrap();
        assert!(ink(&path, 0..35) > 100);
        // Its SVG twin, for zooming in, has the same text.
        let svg = std::fs::read_to_string(path.with_extension("svg")).unwrap();
        for text in ["box to (3, 0)", "x [m]", "y [m]", "box path", "goal"] {
            assert!(svg.contains(text), "{text}");
        }
        // The legend names the object the world pushes.
        let rolled = dir.join("cylinder.png");
        trajectory_plot(
            &rolled,
            &TrajectoryPlot {
                title: "cylinder to (3, 0)",
                object_name: "cylinder",
                box_half: [0.15, 0.225],
                ..boxed
            },
        )
        .unwrap();
        let svg = std::fs::read_to_string(rolled.with_extension("svg")).unwrap();
        assert!(svg.contains("cylinder path") && !svg.contains("box path"));
        // A long title (the demo's) is set smaller to fit the width: no ink at the edges, in full.
        let title = "demo: cylinder to (5.5, 2) in the cylinder-end world, success (stalled, \
                     within 0.2 m): 0.132 m from the goal after 20.0 s";
        let long = dir.join("long.png");
        trajectory_plot(
            &long,
            &TrajectoryPlot {
                title,
                object_name: "cylinder",
                box_half: [0.15, 0.225],
                ..boxed
            },
        )
        .unwrap();
        let img = image::open(&long).unwrap().to_rgb8();
        let edge_ink = (0..35)
            .flat_map(|y| {
                [0, 1, 2, img.width() - 3, img.width() - 2, img.width() - 1].map(|x| (x, y))
            })
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|c| *c < 100))
            .count();
        assert_eq!(edge_ink, 0, "the title runs off the edges");
        assert!(ink(&long, 0..35) > 100);
        if std::env::var_os("PUSH_KEEP_PLOTS").is_none() {
            let _ = std::fs::remove_dir_all(&dir);
        }
    }

    #[test]
    fn the_map_window_leaves_out_what_no_lab_holds() {
        let pts = [(0.0, 0.0), (3.0, 1.0)];
        let (cx, cy, half) = map_window(pts.into_iter());
        assert_eq!((cx, cy), (1.5, 0.5));
        assert!((half - 2.1).abs() < 1e-12, "{half}");
        // A goal at 1e308 m, or NaN and infinite points, do not move the window.
        let odd = [(1e308, 0.0), (f64::NAN, 1.0), (0.0, f64::INFINITY)];
        assert_eq!(
            map_window(pts.into_iter().chain(odd)),
            (cx, cy, half),
            "the window of the finite points"
        );
        assert_eq!(map_window(odd.into_iter()), (0.0, 0.0, 5.0));
    }

    /// A push to a goal at 1e308 m (once the demo's hang, in plotters' key points) draws.
    #[test]
    fn a_plot_with_a_goal_far_beyond_the_map_is_drawn() {
        let dir = std::env::temp_dir().join(format!("push-plot-far-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("far.png");
        use push_models::Pose2;
        let poses = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(1.0, 0.1, 0.1)];
        let plot = TrajectoryPlot {
            title: "box to (1e308, 0)",
            robot: &poses,
            object: &poses,
            object_name: "box",
            goal: [1e308, 0.0],
            box_half: [0.25, 0.3],
            outline_every: 1,
            obstacles: &[],
            corridor: &[],
            extra_objects: &[],
            extra_robots: &[],
        };
        trajectory_plot(&path, &plot).unwrap();
        assert!(path.exists() && path.with_extension("svg").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
