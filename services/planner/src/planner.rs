//! The six steps of Sec 4.1.3 as one pipeline: scans into the occupancy grid, the grid's changes
//! into the dynamic distance map and Voronoi diagram, A* along the diagram from the object to the
//! goal, the corridor circles and the normalised corridor.
//!
//! One distance map serves every layer: the costmap's inflation, the diagram, the clearance of path
//! cells and the corridor radii. The Voronoi diagram of obstacles inflated by a constant radius is
//! the diagram of the raw obstacles, so the diagram is computed once on the raw occupancy and the
//! inflation enters as clearances: a path cell needs `path_clearance`. A circle's radius is its
//! distance to the nearest occupied cell, as in the thesis, so every point with M < 1 is free and
//! the controller can check the corners of the robot and the box against M.

use crate::astar::{astar_with_penalty, nearest, nearest_with_penalty, Moves};
use crate::costmap::{costmap, InflationConfig};
use crate::occupancy::{CellChange, OccupancyConfig, OccupancyGrid, ScanRays};
use crate::voronoi::{DynamicVoronoi, UpdateStats};
use push_models::corridor::{resample_path, CorridorConfig, CorridorField};
use push_models::geometry::OrientedRect;
use push_models::grid::GridGeometry;
use push_models::{wrap_angle, Pose2};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Planner settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// The map: 0.05 m cells, 20 m × 20 m around the default world's start.
    pub grid: GridGeometry,
    /// Scan evidence.
    pub occupancy: OccupancyConfig,
    /// Costmap inflation.
    pub inflation: InflationConfig,
    /// Corridor circles and M.
    pub corridor: CorridorConfig,
    /// Least distance of a path cell to the nearest obstacle, m: the half-diagonal of the box plus
    /// a margin, so the pushed box fits through every passage the path takes.
    pub path_clearance: f64,
    /// Least distance to an obstacle along the straight shortcuts that straighten the path where
    /// there is room, m. Larger than the path clearance so that a shortcut does not trade the
    /// diagram's room for a few centimetres of path.
    pub shortcut_clearance: f64,
    /// Scan returns within this margin of the pushed box are the box, not obstacles, m.
    pub object_margin: f64,
    /// Extension ([`start_heading_penalty`]): the extra cost of a path step near the object's
    /// start per radian it turns from the object's heading, as a fraction of the step's length
    /// (0: the path of a point, as in Sec 4.1.3).
    pub start_heading_weight: f64,
    /// The steps within this distance of the object's start, and not within it of the goal, pay
    /// [`start_heading_penalty`], m. Near the goal the path's shape is what the final approach
    /// steers by, and there is no other way to choose.
    pub start_heading_radius: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            grid: GridGeometry {
                resolution: 0.05,
                width: 400,
                height: 400,
                origin: [-6.0, -10.0],
            },
            occupancy: OccupancyConfig::default(),
            inflation: InflationConfig::default(),
            corridor: CorridorConfig::default(),
            path_clearance: 0.55,
            shortcut_clearance: 1.0,
            object_margin: 0.12,
            start_heading_weight: 2.0,
            start_heading_radius: 1.5,
        }
    }
}

impl PlannerConfig {
    /// Checks the settings a file can get wrong.
    pub fn validate(&self) -> Result<(), String> {
        self.grid.validate().map_err(|e| format!("grid: {e}"))?;
        let c = &self.corridor;
        if !(c.spacing > 0.0
            && c.max_radius > 0.0
            && c.cap > 1.0
            && c.spacing.is_finite()
            && c.max_radius.is_finite()
            && c.cap.is_finite())
        {
            return Err(format!(
                "corridor: spacing ({}) and max_radius ({}) must be > 0, cap ({}) > 1",
                c.spacing, c.max_radius, c.cap
            ));
        }
        let i = &self.inflation;
        if !(i.inscribed_radius >= 0.0
            && i.inflation_radius >= i.inscribed_radius
            && i.cost_scaling_factor >= 0.0)
        {
            return Err("inflation: need 0 <= inscribed_radius <= inflation_radius and cost_scaling_factor >= 0".into());
        }
        for (name, v) in [
            ("start_heading_weight", self.start_heading_weight),
            ("start_heading_radius", self.start_heading_radius),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("{name} ({v}) must be >= 0"));
            }
        }
        if !(self.path_clearance >= 0.0 && self.path_clearance.is_finite()) {
            return Err(format!(
                "path_clearance ({}) must be >= 0",
                self.path_clearance
            ));
        }
        Ok(())
    }
}

/// Why no corridor came out.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlanError {
    /// Start or goal outside the map.
    #[error("{what} ({x:.2}, {y:.2}) is outside the map")]
    OutsideMap {
        /// "start" or "goal".
        what: &'static str,
        /// Position.
        x: f64,
        /// Position.
        y: f64,
    },
    /// Start or goal on an obstacle.
    #[error("{what} ({x:.2}, {y:.2}) is on an obstacle")]
    Blocked {
        /// "start" or "goal".
        what: &'static str,
        /// Position.
        x: f64,
        /// Position.
        y: f64,
    },
    /// No route with the clearance the box needs.
    #[error("no path from ({0:.2}, {1:.2}) to ({2:.2}, {3:.2}) with {4:.2} m clearance")]
    NoPath(f64, f64, f64, f64, f64),
    /// The corridor could not be built from the path.
    #[error("corridor: {0}")]
    Corridor(#[from] push_models::corridor::CorridorError),
}

/// What the last scan did to the map.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MapUpdate {
    /// Cells whose occupied state changed.
    pub changes: Vec<CellChange>,
    /// Distance-map update work.
    pub stats: UpdateStats,
}

/// The pipeline's state: the map layers and their settings.
#[derive(Debug, Clone)]
pub struct Planner {
    config: PlannerConfig,
    occupancy: OccupancyGrid,
    voronoi: DynamicVoronoi,
}

impl Planner {
    /// An empty map.
    pub fn new(config: PlannerConfig) -> Self {
        Planner {
            config,
            occupancy: OccupancyGrid::new(config.grid, config.occupancy),
            voronoi: DynamicVoronoi::new(config.grid),
        }
    }

    /// Settings.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The occupancy layer.
    pub fn occupancy(&self) -> &OccupancyGrid {
        &self.occupancy
    }

    /// The distance map and diagram.
    pub fn voronoi(&self) -> &DynamicVoronoi {
        &self.voronoi
    }

    /// Steps 1–3 for one scan: integrate it (returns on the pushed box `object` ignored), apply the
    /// changed cells to the distance map incrementally and update the diagram.
    pub fn integrate_scan(&mut self, scan: &ScanRays, object: Option<&OrientedRect>) -> MapUpdate {
        let exclude: Vec<OrientedRect> = object
            .map(|o| {
                OrientedRect::new(
                    o.pose,
                    o.half_x + self.config.object_margin,
                    o.half_y + self.config.object_margin,
                )
            })
            .into_iter()
            .collect();
        let changes = self.occupancy.integrate_scan(scan, &exclude);
        self.apply(changes)
    }

    /// Draws rectangles into the map as obstacles (the thesis's simulation did this instead of
    /// using the LiDAR, Sec 4.4.1) and updates the layers.
    pub fn add_rectangles(&mut self, rects: &[OrientedRect]) -> MapUpdate {
        let changes: Vec<CellChange> = rects
            .iter()
            .flat_map(|r| self.occupancy.fill_rect(r))
            .collect();
        self.apply(changes)
    }

    fn apply(&mut self, changes: Vec<CellChange>) -> MapUpdate {
        for c in &changes {
            if c.occupied {
                self.voronoi.set_obstacle(c.index);
            } else {
                self.voronoi.remove_obstacle(c.index);
            }
        }
        let stats = if changes.is_empty() {
            UpdateStats::default()
        } else {
            self.voronoi.update()
        };
        MapUpdate { changes, stats }
    }

    /// Recomputes the distance map and diagram from the occupancy grid from scratch.
    pub fn rebuild(&mut self) -> UpdateStats {
        let occ = self.occupancy.occupied().to_vec();
        self.voronoi.rebuild(&occ)
    }

    /// The Nav2 costmap of the current map (row-major, x fastest).
    pub fn costmap(&self) -> Vec<u8> {
        costmap(
            self.config.grid.len(),
            |i| self.voronoi.distance(i),
            |i| self.occupancy.is_known(i),
            &self.config.inflation,
        )
    }

    /// Steps 4–6: A* along the Voronoi skeleton from the object's pose `object` to `goal`
    /// (connected to the skeleton by the shortest routes over cells with the path clearance), then
    /// the corridor. The steps near the object (and not near the goal) pay
    /// [`start_heading_penalty`] for leaving it against its heading.
    pub fn plan(&self, object: Pose2, goal: [f64; 2]) -> Result<CorridorField, PlanError> {
        let g = self.config.grid;
        let start = [object.x, object.y];
        let (weight, radius) = (
            self.config.start_heading_weight,
            self.config.start_heading_radius,
        );
        let heading_penalty = |cell: usize, dx: i32, dy: i32, length: f64| {
            let (i, j) = g.coords(cell);
            let c = g.center(i, j);
            let near = |p: [f64; 2]| (c[0] - p[0]).hypot(c[1] - p[1]) <= radius;
            if weight == 0.0 || !near(start) || near(goal) {
                return 0.0;
            }
            let direction = f64::from(dy).atan2(f64::from(dx));
            start_heading_penalty(direction, object.theta, length, weight)
        };
        let cell = |what: &'static str, p: [f64; 2]| {
            g.index_of(p[0], p[1]).ok_or(PlanError::OutsideMap {
                what,
                x: p[0],
                y: p[1],
            })
        };
        let (s, t) = (cell("start", start)?, cell("goal", goal)?);
        for (what, c, p) in [("start", s, start), ("goal", t, goal)] {
            if self.voronoi.is_occupied(c) {
                return Err(PlanError::Blocked {
                    what,
                    x: p[0],
                    y: p[1],
                });
            }
        }
        let clear = self.config.path_clearance;
        let v = &self.voronoi;
        let traversable = |c: usize| v.distance(c) >= clear;
        let on_graph = |c: usize| v.is_voronoi(c) && traversable(c);
        // The ends may sit closer to an obstacle than the path clearance (the box starts where it
        // starts): a connector keeps the clearance of its end, so it never squeezes through a gap
        // narrower than where it starts (a gap between two scan returns on a wall, say).
        let connector = |end: usize| {
            let need = v.distance(end).min(clear);
            move |c: usize| !v.is_occupied(c) && v.distance(c) >= need
        };
        let (w, h) = (g.width, g.height);
        let via_graph = || -> Option<Vec<usize>> {
            let (to_graph, _) =
                nearest_with_penalty(w, h, &connector(s), s, &on_graph, &heading_penalty)?;
            let (from_graph, _) = nearest(w, h, &connector(t), t, &on_graph)?;
            let (a, b) = (*to_graph.last()?, *from_graph.last()?);
            let (middle, _) =
                astar_with_penalty(w, h, &on_graph, a, b, Moves::Diagonal, &heading_penalty)?;
            let mut cells = to_graph;
            cells.extend_from_slice(&middle[1..]);
            cells.extend(from_graph.iter().rev().skip(1));
            Some(cells)
        };
        // Without a diagram between the ends (open space, or the ends in the same free region with
        // no obstacle between them) the shortest route with the clearance will do.
        let cells = via_graph()
            .or_else(|| {
                astar_with_penalty(
                    w,
                    h,
                    &|c| traversable(c) || c == s || c == t,
                    s,
                    t,
                    Moves::NoCornerCutting,
                    &heading_penalty,
                )
                .map(|p| p.0)
            })
            .ok_or(PlanError::NoPath(
                start[0], start[1], goal[0], goal[1], clear,
            ))?;
        let mut polyline: Vec<[f64; 2]> = cells
            .iter()
            .map(|&c| {
                let (i, j) = g.coords(c);
                g.center(i, j)
            })
            .collect();
        if let Some(first) = polyline.first_mut() {
            *first = start;
        }
        if let Some(last) = polyline.last_mut() {
            *last = goal;
        }
        let room = |p: [f64; 2]| g.index_of(p[0], p[1]).map_or(0.0, |c| v.distance(c));
        let last_leg = last_leg_clearance(
            self.config.shortcut_clearance,
            clear,
            v.distance(t),
            g.resolution,
        );
        let polyline = shortcut(
            &polyline,
            &|p: [f64; 2], to_goal: bool| {
                let need = if to_goal {
                    last_leg
                } else {
                    self.config.shortcut_clearance
                };
                room(p) >= need
            },
            g.resolution,
        );
        let mut points = resample_path(&polyline, self.config.corridor.spacing);
        for p in &mut points {
            // The distance map measures between cell centres; half a cell less keeps the circle
            // off the occupied cell's area.
            let d = g.index_of(p.x, p.y).map_or(0.0, |c| v.distance(c)) - g.resolution / 2.0;
            p.radius = d.clamp(0.0, self.config.corridor.max_radius);
        }
        // The clearance of every cell for the controller's collision check, with the same half
        // cell off as the radii and capped where it stops mattering.
        let clearance = (0..g.len())
            .map(|c| {
                (v.distance(c) - g.resolution / 2.0).clamp(0.0, self.config.corridor.max_radius)
                    as f32
            })
            .collect();
        CorridorField::new(g, points, self.config.corridor.cap)
            .with_clearance(clearance)
            .map_err(PlanError::Corridor)
    }
}

/// Extension (Sec 4.1.3 plans the path of a point): the extra cost of a path step of `length`
/// in `direction` (rad) near the object's start, `weight` · |direction − heading| · length. A pushed
/// box leaves its start along its heading and turns only as fast as the push turns it, so of two
/// routes of about the same length the one that starts the way the box points is the one it can
/// follow. In `dead-end`, whose two ways round the pocket are equally long, the shortest path sent
/// a box turned 26° up the way below; the robot turned it half way and stood still against the
/// corridor terms for the rest of the run (seeds 10 and 17, mirrored).
pub fn start_heading_penalty(direction: f64, heading: f64, length: f64, weight: f64) -> f64 {
    weight * wrap_angle(direction - heading).abs() * length
}

/// Extension: the clearance a straight last leg into the goal needs, m. The goal may stand closer
/// to a wall than the shortcut clearance (`wall-goal`: 0.7 m from the wall beside it), and then no
/// shortcut reached it: the path kept the diagram's route, which runs along the bisector of the
/// walls and joins the goal by a hook in its last 0.5 m (up to 162° off the way in), which a
/// pushed box cannot follow (it passed 0.16 m beside the goal and stood there). The last leg may
/// come as close to an obstacle as the goal itself is (less one cell for the grid's rounding),
/// never closer than the path clearance nor needing more than the shortcut clearance.
pub fn last_leg_clearance(
    shortcut_clearance: f64,
    path_clearance: f64,
    goal_clearance: f64,
    resolution: f64,
) -> f64 {
    (goal_clearance - resolution)
        .max(path_clearance)
        .min(shortcut_clearance)
}

/// Straightens the path where there is room: from each vertex, the farthest later vertex that a
/// straight segment over clear points (`clear(point, to_goal)`: at least the shortcut clearance,
/// on a segment that ends at the goal [`last_leg_clearance`]) reaches (greedy string pulling).
/// The diagram keeps to the middle between obstacles, which in open space means detours and
/// corners that a pushed box cannot follow; in passages narrower than twice the shortcut
/// clearance the diagram's route stays as it is.
fn shortcut(path: &[[f64; 2]], clear: &dyn Fn([f64; 2], bool) -> bool, step: f64) -> Vec<[f64; 2]> {
    if path.len() < 3 {
        return path.to_vec();
    }
    let n = path.len();
    let visible = |a: [f64; 2], b: [f64; 2], to_goal: bool| {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let m = (len / (step * 0.5)).ceil().max(1.0) as usize;
        (1..m).all(|k| {
            let f = k as f64 / m as f64;
            clear(
                [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])],
                to_goal,
            )
        })
    };
    let mut out = vec![path[0]];
    let mut i = 0;
    while i < n - 1 {
        let j = (i + 2..n)
            .rev()
            .find(|&k| visible(path[i], path[k], k == n - 1))
            .unwrap_or(i + 1);
        out.push(path[j]);
        i = j;
    }
    out
}

/// Why the corridor should be planned again, if it should: no corridor yet, the last map update
/// put an obstacle inside the corridor (M < 1: typically a part of the world the robot had not
/// seen before), or the robot or the object left the corridor (M > 1). Other changes leave it as
/// it is: cells that turned free only make the corridor conservative, and replanning on every
/// change would move the corridor under the controller at every scan.
pub fn replan_reason(
    field: Option<&CorridorField>,
    changes: &[CellChange],
    robot: [f64; 2],
    object: [f64; 2],
) -> Option<&'static str> {
    let Some(f) = field else {
        return Some("no corridor");
    };
    if changes
        .iter()
        .any(|c| c.occupied && f.normalized.get(c.index).is_some_and(|&m| m < 1.0))
    {
        return Some("obstacle in the corridor");
    }
    if f.sample(robot[0], robot[1]).normalized > 1.0 {
        return Some("robot left the corridor");
    }
    if f.sample(object[0], object[1]).normalized > 1.0 {
        return Some("object left the corridor");
    }
    None
}
