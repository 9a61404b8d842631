//! `pushctl plan`: the planner's layers for one world and goal, drawn for inspection (Figure 4.2
//! (b)–(e)): costmap, Voronoi skeleton, path and corridor circles, normalised corridor. A PNG
//! with each panel named and the scale (the colour legend is in plan.md beside it) and plan.json
//! with the path.

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use push_harness::clutter::{object_rect, obstacle_rects, scan_rays};
use push_models::corridor::CorridorField;
use push_models::world::WorldConfig;
use push_planner::costmap::{INSCRIBED, LETHAL, UNKNOWN};
use push_planner::{Planner, PlannerConfig};
use push_sim::Simulator;
use std::path::{Path, PathBuf};

/// Where the map comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MapSource {
    /// One LiDAR scan from the robot's start pose (what the robot sees).
    Scan,
    /// The world's obstacles drawn into the map (Sec 4.4.1).
    World,
}

/// Arguments of `pushctl plan`.
#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// World: a built-in name (obstacles-1, obstacles-2) or a world file.
    #[arg(long, default_value = "obstacles-1")]
    pub world: PathBuf,
    /// Goal of the object, "X,Y".
    #[arg(long, value_parser = push_controller::parse_goal, default_value = "7.5,3.5")]
    pub goal: [f64; 2],
    /// Where the map comes from.
    #[arg(long, value_enum, default_value = "scan")]
    pub source: MapSource,
    /// Planner settings as a TOML file (fields of PlannerConfig).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder (plan.png, plan.json, plan.md).
    #[arg(long, default_value = "out/plan")]
    pub out: PathBuf,
}

/// The map of a world from its start poses, by `source`.
pub fn world_planner(world: &WorldConfig, cfg: PlannerConfig, source: MapSource) -> Planner {
    let mut planner = Planner::new(cfg);
    match source {
        MapSource::World => {
            planner.add_rectangles(&obstacle_rects(world));
        }
        MapSource::Scan => {
            let mut sim = Simulator::new(world.clone(), 0);
            sim.reset(0, Some((world.start.robot, world.start.object)));
            // A few scans, so the evidence of every return passes the occupied threshold.
            for _ in 0..3 {
                let scan = sim.scan();
                planner.integrate_scan(
                    &scan_rays(&scan, world),
                    Some(&object_rect(world, world.start.object)),
                );
            }
        }
    }
    planner
}

/// `pushctl plan`
pub fn run(args: &PlanArgs) -> Result<()> {
    let world = WorldConfig::load(&args.world)
        .with_context(|| format!("world {}", args.world.display()))?;
    let cfg = push_planner::read_config(args.config.as_deref())?;
    let t0 = std::time::Instant::now();
    let planner = world_planner(&world, cfg, args.source);
    let map_ms = t0.elapsed().as_secs_f64() * 1e3;
    let start = [world.start.object.x, world.start.object.y];
    let t1 = std::time::Instant::now();
    let plan = planner.plan(world.start.object, args.goal);
    let plan_ms = t1.elapsed().as_secs_f64() * 1e3;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let png = args.out.join("plan.png");
    draw_layers(&png, &planner, plan.as_ref().ok())?;
    let summary = match &plan {
        Ok(f) => serde_json::json!({
            "status": "ok",
            "world": args.world.display().to_string(),
            "source": format!("{:?}", args.source).to_lowercase(),
            "start": start,
            "goal": args.goal,
            "path_length_m": f.points.first().map_or(0.0, |p| p.remaining),
            "min_radius_m": f.points.iter().map(|p| p.radius).fold(f64::INFINITY, f64::min),
            "map_ms": map_ms,
            "plan_ms": plan_ms,
            "path": f.points,
        }),
        Err(e) => {
            serde_json::json!({ "status": "no_path", "message": e.to_string(), "world": args.world.display().to_string(), "goal": args.goal })
        }
    };
    std::fs::write(
        args.out.join("plan.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    let md = "# pushctl plan\n\nplan.png, 2 × 2 panels (Figure 4.2 (b)–(e)), +y up:\n\n\
        - top left, costmap: black lethal, dark grey inscribed, grey shades the inflation decay, light blue unknown, white free;\n\
        - top right, Voronoi: black obstacles, red the one-cell skeleton. Built from a scan, a wall is a row of returns a few cells apart, and the skeleton also runs between neighbouring returns of one wall: the short parallel red lines (hatching) along the walls and around the scanned area's edge. A* prefers the skeleton's long ridges between different obstacles, and the corridor circles (bottom left) are what the controller uses; `--source world` draws the map from the rectangles, without the gaps;\n\
        - bottom left, corridor: black obstacles, green circles of the corridor, blue the path, orange start, green goal;\n\
        - bottom right, normalised corridor M: black at 0 (the path) to white at the cap, red the edge M = 1.\n";
    std::fs::write(args.out.join("plan.md"), md)?;
    match plan {
        Ok(f) => println!(
            "path {:.2} m through {} circles (narrowest {:.2} m); map {map_ms:.1} ms, plan {plan_ms:.1} ms; {}",
            f.points.first().map_or(0.0, |p| p.remaining),
            f.points.len(),
            f.points.iter().map(|p| p.radius).fold(f64::INFINITY, f64::min),
            png.display()
        ),
        // The map and plan.json are written for a look at why; the exit status says it failed.
        Err(e) => anyhow::bail!(
            "no corridor: {e} (the map is drawn to {}, plan.json has the status)",
            png.display()
        ),
    }
    Ok(())
}

/// Draws the four layers side by side, one pixel per cell.
pub fn draw_layers(path: &Path, planner: &Planner, corridor: Option<&CorridorField>) -> Result<()> {
    let g = planner.config().grid;
    let (w, h) = (g.width as u32, g.height as u32);
    let gap = 8u32;
    let root = BitMapBackend::new(path, (2 * w + gap, 2 * h + gap)).into_drawing_area();
    let e = |e| anyhow!("plot {}: {e:?}", path.display());
    root.fill(&RGBColor(90, 90, 90)).map_err(e)?;
    let cost = planner.costmap();
    let v = planner.voronoi();
    let on_path = corridor.map(|f| {
        let mut m = vec![false; g.len()];
        for p in &f.points {
            if let Some(c) = g.index_of(p.x, p.y) {
                m[c] = true;
            }
        }
        m
    });
    for j in 0..g.height {
        for i in 0..g.width {
            let c = g.index(i, j);
            let (px, py) = (i as i32, (g.height - 1 - j) as i32);
            let cost_colour = match cost[c] {
                LETHAL => RGBColor(0, 0, 0),
                INSCRIBED => RGBColor(70, 70, 70),
                UNKNOWN => RGBColor(205, 225, 245),
                0 => RGBColor(255, 255, 255),
                k => {
                    let s = 250 - (k as u32 * 140 / 252) as u8;
                    RGBColor(s, s, s)
                }
            };
            let occupied = v.is_occupied(c);
            let voronoi_colour = if occupied {
                RGBColor(0, 0, 0)
            } else if v.is_voronoi(c) {
                RGBColor(220, 30, 30)
            } else {
                RGBColor(255, 255, 255)
            };
            let (corr, norm) = match corridor {
                Some(f) => {
                    let m = f.normalized[c] as f64;
                    let inside = m <= 1.0;
                    let corr = if occupied {
                        RGBColor(0, 0, 0)
                    } else if on_path.as_ref().is_some_and(|p| p[c]) {
                        RGBColor(30, 90, 200)
                    } else if inside {
                        RGBColor(200, 235, 200)
                    } else {
                        RGBColor(255, 255, 255)
                    };
                    let s = ((m / f.cap).clamp(0.0, 1.0) * 255.0) as u8;
                    let norm = if occupied {
                        RGBColor(0, 0, 120)
                    } else if (m - 1.0).abs() < 0.04 {
                        RGBColor(220, 30, 30)
                    } else {
                        RGBColor(s, s, s)
                    };
                    (corr, norm)
                }
                None => (
                    if occupied {
                        RGBColor(0, 0, 0)
                    } else {
                        RGBColor(255, 255, 255)
                    },
                    RGBColor(255, 255, 255),
                ),
            };
            root.draw_pixel((px, py), &cost_colour).map_err(e)?;
            root.draw_pixel((px + (w + gap) as i32, py), &voronoi_colour)
                .map_err(e)?;
            root.draw_pixel((px, py + (h + gap) as i32), &corr)
                .map_err(e)?;
            root.draw_pixel((px + (w + gap) as i32, py + (h + gap) as i32), &norm)
                .map_err(e)?;
        }
    }
    if let Some(f) = corridor {
        // Corridor circle outlines (every fifth) in the bottom-left panel.
        let to_px = |x: f64, y: f64| {
            (
                ((x - g.origin[0]) / g.resolution) as i32,
                (h as f64 - (y - g.origin[1]) / g.resolution) as i32 + (h + gap) as i32,
            )
        };
        for p in f.points.iter().step_by(5) {
            let ring: Vec<(i32, i32)> = (0..=32)
                .map(|k| {
                    let a = k as f64 / 32.0 * std::f64::consts::TAU;
                    to_px(p.x + p.radius * a.cos(), p.y + p.radius * a.sin())
                })
                .filter(|&(x, y)| {
                    x >= 0 && x < w as i32 && y >= (h + gap) as i32 && y < (2 * h + gap) as i32
                })
                .collect();
            for q in ring {
                root.draw_pixel(q, &RGBColor(40, 160, 60)).map_err(e)?;
            }
        }
        if let (Some(s), Some(t)) = (f.points.first(), f.points.last()) {
            root.draw(&Circle::new(
                to_px(s.x, s.y),
                4,
                RGBColor(230, 150, 20).filled(),
            ))
            .map_err(e)?;
            root.draw(&Circle::new(
                to_px(t.x, t.y),
                4,
                RGBColor(40, 160, 60).filled(),
            ))
            .map_err(e)?;
        }
    }
    // Each panel's name (Figure 4.2's letters) and the scale, in the embedded font.
    push_harness::plot::register_fonts()?;
    let font = (push_harness::plot::FONT_FAMILY, 14)
        .into_font()
        .color(&BLACK);
    let scale = format!("1 px = {:.0} cm", g.resolution * 100.0);
    let panels = [
        ("(b) costmap (inflation)", 0, 0),
        ("(c) Voronoi skeleton", w + gap, 0),
        ("(d) path and corridor circles", 0, h + gap),
        ("(e) normalised corridor", w + gap, h + gap),
    ];
    for (name, ox, oy) in panels {
        let text = format!("{name}, {scale}");
        let (tw, th) = root.estimate_text_size(&text, &font).map_err(e)?;
        let (x, y) = (ox as i32 + 4, oy as i32 + 4);
        root.draw(&Rectangle::new(
            [(x - 2, y - 2), (x + tw as i32 + 2, y + th as i32 + 2)],
            WHITE.mix(0.85).filled(),
        ))
        .map_err(e)?;
        root.draw(&Text::new(text, (x, y), font.clone()))
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}
