//! Step 1–2 of Sec 4.1.3: the occupancy grid built from LiDAR scans and the robot pose, with ray
//! clearing. Each cell keeps bounded hit/miss evidence with hysteresis (a hit adds
//! [`OccupancyConfig::hit`], a beam passing through subtracts [`OccupancyConfig::miss`]; a cell
//! turns occupied at `occupied_at` and free again only at `free_at`), so grazing beams and range
//! noise do not make walls flicker. Within one scan a cell takes at most one miss, and none when
//! a beam of the same scan ends in it: a beam grazing a wall crosses the wall's surface cells
//! before it ends, and without that rule the far parts of walls seen at a shallow angle are
//! erased by the very beams that see them. Hits inside the pushed box (and any other excluded footprint)
//! are not obstacles: the box is what we push, not what we avoid.

use push_models::geometry::OrientedRect;
use push_models::grid::GridGeometry;
use serde::{Deserialize, Serialize};

/// Evidence settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OccupancyConfig {
    /// Evidence a hit adds.
    pub hit: i16,
    /// Evidence a beam passing through removes.
    pub miss: i16,
    /// Evidence at or above which a cell is occupied.
    pub occupied_at: i16,
    /// Evidence at or below which an occupied cell is free again.
    pub free_at: i16,
    /// Evidence bound (both signs).
    pub clamp: i16,
    /// Beams without a return clear this far, m (0: not at all).
    pub clear_no_return: f64,
}

impl Default for OccupancyConfig {
    fn default() -> Self {
        OccupancyConfig {
            hit: 3,
            miss: 1,
            occupied_at: 3,
            free_at: 0,
            clamp: 12,
            clear_no_return: 5.0,
        }
    }
}

/// One scan as the grid needs it: sensor position and heading in the world, beam angles relative to
/// the heading, ranges (non-finite: no return).
#[derive(Debug, Clone, Copy)]
pub struct ScanRays<'a> {
    /// Sensor position, m.
    pub origin: [f64; 2],
    /// Sensor heading, rad.
    pub heading: f64,
    /// Angle of the first beam relative to the heading, rad.
    pub angle_min: f64,
    /// Angle between beams, rad.
    pub angle_increment: f64,
    /// Shortest valid range, m.
    pub range_min: f64,
    /// Longest valid range, m.
    pub range_max: f64,
    /// Ranges, m.
    pub ranges: &'a [f32],
}

/// A cell whose occupied state changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellChange {
    /// Cell index.
    pub index: usize,
    /// Occupied now.
    pub occupied: bool,
}

/// The occupancy grid.
#[derive(Debug, Clone)]
pub struct OccupancyGrid {
    geometry: GridGeometry,
    config: OccupancyConfig,
    evidence: Vec<i16>,
    occupied: Vec<bool>,
    known: Vec<bool>,
    /// Per cell: the scan that last hit it and the scan that last missed it.
    hit_stamp: Vec<u32>,
    miss_stamp: Vec<u32>,
    scans: u32,
}

impl OccupancyGrid {
    /// An empty (all unknown) grid.
    pub fn new(geometry: GridGeometry, config: OccupancyConfig) -> Self {
        let n = geometry.len();
        OccupancyGrid {
            geometry,
            config,
            evidence: vec![0; n],
            occupied: vec![false; n],
            known: vec![false; n],
            hit_stamp: vec![0; n],
            miss_stamp: vec![0; n],
            scans: 0,
        }
    }

    /// Geometry.
    pub fn geometry(&self) -> &GridGeometry {
        &self.geometry
    }

    /// Whether cell `index` is occupied.
    pub fn is_occupied(&self, index: usize) -> bool {
        self.occupied[index]
    }

    /// Whether a beam has seen cell `index`.
    pub fn is_known(&self, index: usize) -> bool {
        self.known[index]
    }

    /// Occupied flags of every cell.
    pub fn occupied(&self) -> &[bool] {
        &self.occupied
    }

    /// Marks every cell that a rectangle covers occupied (maps drawn from a world file, Sec 4.4.1;
    /// also tests). Returns the cells that changed.
    pub fn fill_rect(&mut self, rect: &OrientedRect) -> Vec<CellChange> {
        let mut changes = Vec::new();
        let g = self.geometry;
        let corners = rect.corners();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for c in &corners {
            lo = [lo[0].min(c.x), lo[1].min(c.y)];
            hi = [hi[0].max(c.x), hi[1].max(c.y)];
        }
        let to_cell = |v: f64, o: f64, n: usize| {
            (((v - o) / g.resolution).floor().max(0.0) as usize).min(n.saturating_sub(1))
        };
        let (i0, i1) = (
            to_cell(lo[0], g.origin[0], g.width),
            to_cell(hi[0], g.origin[0], g.width),
        );
        let (j0, j1) = (
            to_cell(lo[1], g.origin[1], g.height),
            to_cell(hi[1], g.origin[1], g.height),
        );
        // A cell is covered when the rectangle grown by half a cell contains its centre.
        let grown = OrientedRect::new(
            rect.pose,
            rect.half_x + g.resolution / 2.0,
            rect.half_y + g.resolution / 2.0,
        );
        for j in j0..=j1 {
            for i in i0..=i1 {
                let c = g.center(i, j);
                if grown.contains(nalgebra::Vector2::new(c[0], c[1])) {
                    let k = g.index(i, j);
                    self.known[k] = true;
                    self.evidence[k] = self.config.clamp;
                    if !self.occupied[k] {
                        self.occupied[k] = true;
                        changes.push(CellChange {
                            index: k,
                            occupied: true,
                        });
                    }
                }
            }
        }
        changes
    }

    /// Integrates one scan (ray clearing up to each return, a hit at the return); returns the cells
    /// whose occupied state changed. Returns inside any of `exclude` are not hits.
    pub fn integrate_scan(&mut self, scan: &ScanRays, exclude: &[OrientedRect]) -> Vec<CellChange> {
        let mut changes = Vec::new();
        let Some(start) = self.geometry.cell_of(scan.origin[0], scan.origin[1]) else {
            return changes;
        };
        if !(scan.angle_increment.is_finite()
            && scan.angle_min.is_finite()
            && scan.heading.is_finite())
        {
            return changes;
        }
        self.scans = self.scans.wrapping_add(1).max(1);
        let stamp = self.scans;
        // First the ends of the beams (which cells this scan hits), then the rays.
        let mut rays = Vec::with_capacity(scan.ranges.len());
        for (b, &r) in scan.ranges.iter().enumerate() {
            let angle = scan.heading + scan.angle_min + b as f64 * scan.angle_increment;
            let (s, c) = angle.sin_cos();
            let r = r as f64;
            let hit = r.is_finite() && r >= scan.range_min && r <= scan.range_max;
            let reach = if hit {
                r
            } else if r.is_nan() || self.config.clear_no_return <= 0.0 {
                continue;
            } else {
                self.config.clear_no_return.min(scan.range_max)
            };
            let end = [scan.origin[0] + reach * c, scan.origin[1] + reach * s];
            let end_cell = self.cell_clamped(end);
            let counts = hit
                && !exclude
                    .iter()
                    .any(|e| e.contains(nalgebra::Vector2::new(end[0], end[1])));
            if let Some(k) = self.inside(end_cell).filter(|_| counts) {
                self.hit_stamp[k] = stamp;
            }
            rays.push((end_cell, counts));
        }
        for (end_cell, counts) in rays {
            self.trace(start, end_cell, counts, &mut changes);
        }
        changes
    }

    fn inside(&self, c: (i64, i64)) -> Option<usize> {
        let (w, h) = (self.geometry.width as i64, self.geometry.height as i64);
        (c.0 >= 0 && c.1 >= 0 && c.0 < w && c.1 < h).then(|| (c.1 * w + c.0) as usize)
    }

    fn cell_clamped(&self, p: [f64; 2]) -> (i64, i64) {
        let g = &self.geometry;
        (
            ((p[0] - g.origin[0]) / g.resolution).floor() as i64,
            ((p[1] - g.origin[1]) / g.resolution).floor() as i64,
        )
    }

    fn add_evidence(&mut self, k: usize, delta: i16, changes: &mut Vec<CellChange>) {
        let cfg = self.config;
        self.known[k] = true;
        self.evidence[k] = (self.evidence[k] + delta).clamp(-cfg.clamp, cfg.clamp);
        let was = self.occupied[k];
        let now = if was {
            self.evidence[k] > cfg.free_at
        } else {
            self.evidence[k] >= cfg.occupied_at
        };
        if now != was {
            self.occupied[k] = now;
            changes.push(CellChange {
                index: k,
                occupied: now,
            });
        }
    }

    /// Bresenham from `from` to `to`: misses on the cells before the end, a hit on the end when
    /// `mark_end`. Cells outside the grid are skipped (the ray may leave and the end be outside).
    fn trace(
        &mut self,
        from: (usize, usize),
        to: (i64, i64),
        mark_end: bool,
        changes: &mut Vec<CellChange>,
    ) {
        let (w, h) = (self.geometry.width as i64, self.geometry.height as i64);
        let (mut x, mut y) = (from.0 as i64, from.1 as i64);
        let (dx, dy) = ((to.0 - x).abs(), -(to.1 - y).abs());
        let (sx, sy) = (if x < to.0 { 1 } else { -1 }, if y < to.1 { 1 } else { -1 });
        let mut err = dx + dy;
        let miss = -self.config.miss;
        loop {
            if x == to.0 && y == to.1 {
                break;
            }
            if x < 0 || y < 0 || x >= w || y >= h {
                return; // left the grid: nothing further is inside
            }
            let k = (y * w + x) as usize;
            if self.hit_stamp[k] != self.scans && self.miss_stamp[k] != self.scans {
                self.miss_stamp[k] = self.scans;
                self.add_evidence(k, miss, changes);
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
        if mark_end && x >= 0 && y >= 0 && x < w && y < h {
            let k = (y * w + x) as usize;
            self.add_evidence(k, self.config.hit, changes);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use push_models::Pose2;

    fn geometry() -> GridGeometry {
        GridGeometry {
            resolution: 0.1,
            width: 100,
            height: 100,
            origin: [-5.0, -5.0],
        }
    }

    #[test]
    fn a_return_marks_its_cell_and_clears_the_ray() {
        let mut g = OccupancyGrid::new(geometry(), OccupancyConfig::default());
        let ranges = [2.05f32];
        let scan = ScanRays {
            origin: [0.05, 0.05],
            heading: 0.0,
            angle_min: 0.0,
            angle_increment: 0.0,
            range_min: 0.1,
            range_max: 10.0,
            ranges: &ranges,
        };
        let ch = g.integrate_scan(&scan, &[]);
        let hit = geometry().index_of(2.1, 0.05).unwrap_or(0);
        assert_eq!(
            ch,
            vec![CellChange {
                index: hit,
                occupied: true
            }]
        );
        assert!(g.is_occupied(hit));
        for x in 0..20 {
            let k = geometry()
                .index_of(0.05 + x as f64 * 0.1, 0.05)
                .unwrap_or(0);
            assert!(
                g.is_known(k) && !g.is_occupied(k),
                "cell {x} on the ray is free"
            );
        }
        // The obstacle goes away: beams now pass through, and after enough misses the cell clears.
        let far = [4.05f32];
        let scan2 = ScanRays {
            ranges: &far,
            ..scan
        };
        let mut cleared = false;
        for _ in 0..5 {
            cleared |= g.integrate_scan(&scan2, &[]).contains(&CellChange {
                index: hit,
                occupied: false,
            });
        }
        assert!(cleared && !g.is_occupied(hit));
    }

    #[test]
    fn returns_on_the_pushed_box_are_not_obstacles() {
        let mut g = OccupancyGrid::new(geometry(), OccupancyConfig::default());
        let ranges = [1.0f32];
        let scan = ScanRays {
            origin: [0.0, 0.0],
            heading: 0.0,
            angle_min: 0.0,
            angle_increment: 0.0,
            range_min: 0.1,
            range_max: 10.0,
            ranges: &ranges,
        };
        let boxed = OrientedRect::new(Pose2::new(1.1, 0.0, 0.0), 0.16, 0.24);
        assert!(g.integrate_scan(&scan, &[boxed]).is_empty());
        assert!(g.occupied().iter().all(|o| !o));
    }

    #[test]
    fn fill_rect_covers_the_footprint() {
        let mut g = OccupancyGrid::new(geometry(), OccupancyConfig::default());
        let ch = g.fill_rect(&OrientedRect::new(Pose2::new(0.0, 0.0, 0.0), 0.5, 0.25));
        // 1.0 × 0.5 m at 0.1 m: 10 × 5 cells whose centres lie inside, grown by half a cell: 11 × 6 at most.
        assert!(ch.len() >= 50 && ch.len() <= 66, "{}", ch.len());
        assert!(g.is_occupied(geometry().index_of(0.45, 0.2).unwrap_or(0)));
        assert!(!g.is_occupied(geometry().index_of(0.75, 0.0).unwrap_or(0)));
    }
}
