//! Steps 5–6 of Sec 4.1.3: the pushing corridor (free circles along the path) and the normalised
//! corridor M(x, y) the controller samples (Eq 4.17), with the path headings θ_path (Eq 4.18) and
//! the arc length that remains to the goal from every point.
//!
//! M is the distance to a path point divided by that point's radius, minimised over the points:
//! 0 on the path, 1 on the edge of the union of the circles, growing outside (capped at
//! [`CorridorConfig::cap`]). Each cell also remembers which point gave its minimum, so the
//! controller looks up θ_path and the distance still to go in O(1) per rollout step.

use crate::grid::GridGeometry;
use crate::wrap_angle;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Corridor settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CorridorConfig {
    /// Spacing of the circles along the path, m.
    pub spacing: f64,
    /// Largest circle radius, m (open space would otherwise give circles the size of the room).
    pub max_radius: f64,
    /// Cap of M outside the corridor.
    pub cap: f64,
}

impl Default for CorridorConfig {
    fn default() -> Self {
        CorridorConfig {
            spacing: 0.1,
            max_radius: 2.0,
            cap: 2.0,
        }
    }
}

/// One circle of the corridor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PathPoint {
    /// Position, m.
    pub x: f64,
    /// Position, m.
    pub y: f64,
    /// θ_path: heading of the path here, rad.
    pub heading: f64,
    /// Radius of the free circle, m.
    pub radius: f64,
    /// Arc length from here to the goal, m.
    pub remaining: f64,
}

/// Resamples a polyline every `spacing` metres (both ends kept) and fills headings and the
/// remaining arc length; radii are left at 0 for the caller.
pub fn resample_path(polyline: &[[f64; 2]], spacing: f64) -> Vec<PathPoint> {
    let mut pts: Vec<[f64; 2]> = Vec::new();
    let Some(&first) = polyline.first() else {
        return Vec::new();
    };
    pts.push(first);
    let mut carry = 0.0;
    for seg in polyline.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let mut s = spacing - carry;
        while s <= len + 1e-12 && len > 0.0 {
            let f = s / len;
            let q = [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
            // The carry's rounding can put a point a hair after the one that ended the last
            // segment; the pair's heading would be noise, so it is left out.
            if pts
                .last()
                .is_none_or(|l| (q[0] - l[0]).hypot(q[1] - l[1]) > 1e-9)
            {
                pts.push(q);
            }
            s += spacing;
        }
        carry = (carry + len) % spacing;
    }
    if let (Some(last), Some(end)) = (pts.last().copied(), polyline.last().copied()) {
        if (last[0] - end[0]).hypot(last[1] - end[1]) > 1e-6 {
            pts.push(end);
        }
    }
    let n = pts.len();
    let mut out: Vec<PathPoint> = pts
        .iter()
        .map(|p| PathPoint {
            x: p[0],
            y: p[1],
            heading: 0.0,
            radius: 0.0,
            remaining: 0.0,
        })
        .collect();
    for i in 0..n {
        let (a, b) = if i + 1 < n {
            (pts[i], pts[i + 1])
        } else if n >= 2 {
            (pts[n - 2], pts[n - 1])
        } else {
            (pts[i], pts[i])
        };
        out[i].heading = (b[1] - a[1]).atan2(b[0] - a[0]);
    }
    for i in (0..n.saturating_sub(1)).rev() {
        out[i].remaining =
            out[i + 1].remaining + (pts[i + 1][0] - pts[i][0]).hypot(pts[i + 1][1] - pts[i][1]);
    }
    out
}

/// No nearest point (outside every circle's reach).
pub const NO_POINT: u32 = u32::MAX;

/// The distance still to go from `p` through its projection `q` on the path segment from `a` to
/// `b` (clamped to the segment): |p − q| plus the arc length from `q` to the path's end, which
/// runs linearly from `a.remaining` to `b.remaining` along the segment.
pub fn distance_to_go_via_segment(p: [f64; 2], a: &PathPoint, b: &PathPoint) -> f64 {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a.x) * dx + (p[1] - a.y) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [a.x + t * dx, a.y + t * dy];
    a.remaining + t * (b.remaining - a.remaining) + (p[0] - q[0]).hypot(p[1] - q[1])
}

/// The normalised corridor over a grid: M per cell and the index of the point that gave it.
pub fn normalized_corridor(
    geometry: &GridGeometry,
    points: &[PathPoint],
    cap: f64,
) -> (Vec<f32>, Vec<u32>) {
    let n = geometry.len();
    let mut m = vec![cap as f32; n];
    let mut nearest = vec![NO_POINT; n];
    let res = geometry.resolution;
    for (k, p) in points.iter().enumerate() {
        if p.radius <= 0.0 {
            continue;
        }
        let reach = cap * p.radius;
        let lo_i = (((p.x - reach - geometry.origin[0]) / res).floor().max(0.0)) as usize;
        let lo_j = (((p.y - reach - geometry.origin[1]) / res).floor().max(0.0)) as usize;
        let hi_i = ((((p.x + reach - geometry.origin[0]) / res).ceil()).max(0.0) as usize)
            .min(geometry.width);
        let hi_j = ((((p.y + reach - geometry.origin[1]) / res).ceil()).max(0.0) as usize)
            .min(geometry.height);
        let inv = 1.0 / p.radius;
        let inv_sq = inv * inv;
        for j in lo_j..hi_j {
            let cy = geometry.origin[1] + (j as f64 + 0.5) * res - p.y;
            let cy_sq = cy * cy;
            for i in lo_i..hi_i {
                let cx = geometry.origin[0] + (i as f64 + 0.5) * res - p.x;
                let d_sq = cx * cx + cy_sq;
                let c = j * geometry.width + i;
                // Rounding to f32 is monotonic, so the cell changes only if the ratio in f64 is
                // below m[c]: a cell whose squared ratio is clearly above m[c]² keeps its value
                // without the square root (the margin covers the rounding of d² / r² against
                // √d² / r, 1e-16 relative). The cells that pass get exactly the value as before.
                let best = m[c] as f64;
                if d_sq * inv_sq > best * best * (1.0 + 1e-12) {
                    continue;
                }
                let v = (d_sq.sqrt() * inv) as f32;
                if v < m[c] {
                    m[c] = v;
                    nearest[c] = k as u32;
                }
            }
        }
    }
    (m, nearest)
}

/// Why a corridor message cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CorridorError {
    /// No normalised grid.
    #[error("corridor without a normalised grid")]
    NoGrid,
    /// Grid geometry is invalid.
    #[error("corridor grid: {0}")]
    Geometry(String),
    /// The nearest points do not fill the grid.
    #[error("corridor has {got} nearest points for {cells} cells")]
    NearestSize {
        /// Values received.
        got: usize,
        /// Cells of the grid.
        cells: usize,
    },
    /// A cell's nearest point is not a point of the path.
    #[error("corridor cell {0} names a nearest point the path does not have")]
    NearestPoint(usize),
    /// Values do not fill the grid.
    #[error("corridor grid has {got} values for {width}×{height} cells")]
    Size {
        /// Values received.
        got: usize,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// No path points.
    #[error("corridor without path points")]
    NoPath,
    /// A path point is not finite or has a negative radius.
    #[error("corridor path point {0} is not finite or has a negative radius")]
    BadPoint(usize),
    /// A clearance value is not finite or negative.
    #[error("corridor clearance has a value that is not finite or is negative")]
    BadClearance,
    /// The clearance grid's geometry differs from the normalised grid's.
    #[error("corridor clearance grid does not have the geometry of the normalised grid")]
    ClearanceGrid,
}

/// What the controller needs of a corridor: M(x, y), the nearest path point per cell, the points.
#[derive(Debug, Clone)]
pub struct CorridorField {
    /// Grid geometry.
    pub geometry: GridGeometry,
    /// M per cell.
    pub normalized: Vec<f32>,
    /// Nearest path point per cell ([`NO_POINT`] outside the corridor's reach).
    pub nearest: Vec<u32>,
    /// The circles along the path.
    pub points: Vec<PathPoint>,
    /// M outside the grid and beyond the reach of every circle.
    pub cap: f64,
    /// Distance from each cell to the nearest occupied cell, m (empty: not known, as from a
    /// planner that does not send it).
    pub clearance: Vec<f32>,
}

/// What the corridor says about one position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorridorSample {
    /// M(x, y).
    pub normalized: f64,
    /// Index of the nearest path point, if within reach.
    pub point: Option<usize>,
}

impl CorridorField {
    /// A fingerprint of everything the costs read of the field (grid, M, clearance, the path's
    /// circles, the cap): equal for a corridor sent again unchanged, different (but for a 64-bit
    /// collision) when anything changed.
    pub fn fingerprint(&self) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        let g = &self.geometry;
        (g.width, g.height).hash(&mut h);
        for v in [g.resolution, g.origin[0], g.origin[1], self.cap] {
            v.to_bits().hash(&mut h);
        }
        for p in &self.points {
            for v in [p.x, p.y, p.heading, p.radius] {
                v.to_bits().hash(&mut h);
            }
        }
        for grid in [&self.normalized, &self.clearance] {
            grid.len().hash(&mut h);
            grid.iter().for_each(|v| v.to_bits().hash(&mut h));
        }
        h.finish()
    }

    /// Builds the field from the points (computing M and the nearest points).
    pub fn new(geometry: GridGeometry, points: Vec<PathPoint>, cap: f64) -> Self {
        let (normalized, nearest) = normalized_corridor(&geometry, &points, cap);
        CorridorField {
            geometry,
            normalized,
            nearest,
            points,
            cap,
            clearance: Vec::new(),
        }
    }

    /// The field with the clearance of every cell (m, the grid's layout); a grid of another size
    /// is an error.
    pub fn with_clearance(mut self, clearance: Vec<f32>) -> Result<Self, CorridorError> {
        if clearance.len() != self.geometry.len() {
            return Err(CorridorError::Size {
                got: clearance.len(),
                width: self.geometry.width as u32,
                height: self.geometry.height as u32,
            });
        }
        if clearance.iter().any(|c| !(c.is_finite() && *c >= 0.0)) {
            return Err(CorridorError::BadClearance);
        }
        self.clearance = clearance;
        Ok(self)
    }

    /// Distance from (x, y) to the nearest obstacle, m: `None` when the field has no clearance,
    /// 0 outside the grid (nothing is known there).
    pub fn clearance_at(&self, x: f64, y: f64) -> Option<f64> {
        if self.clearance.is_empty() {
            return None;
        }
        Some(
            self.geometry
                .index_of(x, y)
                .and_then(|c| self.clearance.get(c))
                .map_or(0.0, |v| *v as f64),
        )
    }

    /// [`clearance_at`](Self::clearance_at) interpolated bilinearly between the centres of the
    /// four cells around (x, y), so that it changes with every millimetre a body moves, not
    /// cell by cell (a distance grid is 1-Lipschitz, and so is its interpolation). `None` when the
    /// field has no clearance, 0 outside the grid.
    pub fn clearance_interpolated(&self, x: f64, y: f64) -> Option<f64> {
        if self.clearance.is_empty() {
            return None;
        }
        let g = &self.geometry;
        let fi = (x - g.origin[0]) / g.resolution - 0.5;
        let fj = (y - g.origin[1]) / g.resolution - 0.5;
        if !(fi.is_finite() && fj.is_finite()) || g.cell_of(x, y).is_none() {
            return Some(0.0);
        }
        let (i0, j0) = (fi.floor(), fj.floor());
        let (ti, tj) = (fi - i0, fj - j0);
        let at = |i: f64, j: f64| -> f64 {
            let i = (i.max(0.0) as usize).min(g.width - 1);
            let j = (j.max(0.0) as usize).min(g.height - 1);
            self.clearance.get(g.index(i, j)).map_or(0.0, |v| *v as f64)
        };
        let bottom = at(i0, j0) * (1.0 - ti) + at(i0 + 1.0, j0) * ti;
        let top = at(i0, j0 + 1.0) * (1.0 - ti) + at(i0 + 1.0, j0 + 1.0) * ti;
        Some(bottom * (1.0 - tj) + top * tj)
    }

    /// M and the nearest path point at a world position (outside the grid: the cap, no point).
    pub fn sample(&self, x: f64, y: f64) -> CorridorSample {
        match self.geometry.index_of(x, y) {
            Some(c) => CorridorSample {
                normalized: self.normalized[c] as f64,
                point: (self.nearest[c] != NO_POINT).then_some(self.nearest[c] as usize),
            },
            None => CorridorSample {
                normalized: self.cap,
                point: None,
            },
        }
    }

    /// Distance still to go along the corridor from (x, y): to its projection on the path (on
    /// the segments either side of the nearest path point), then along the path to its end; the
    /// straight distance to the path's end outside the corridor's reach.
    ///
    /// Measured to the nearest path point itself, the distance rose with every step along the
    /// path for the first half of each 0.1 m between points and dropped at the midpoint: a box
    /// pushed straight at the goal "moved away" half the time, and within 1 m of the goal C5
    /// (Eq 4.12) charged every push forward more than standing still (`corridor-turn`, seed 3:
    /// 110–125 on a 40-step push, and the box stood 0.9 m short for 70 s).
    pub fn distance_to_go(&self, x: f64, y: f64) -> f64 {
        let s = self.sample(x, y);
        match s.point.filter(|&k| k < self.points.len()) {
            Some(k) => {
                let on = |a: usize, b: usize| {
                    let (pa, pb) = (&self.points[a], &self.points[b]);
                    distance_to_go_via_segment([x, y], pa, pb)
                };
                let back = k.checked_sub(1).map(|j| on(j, k));
                let ahead = (k + 1 < self.points.len()).then(|| on(k, k + 1));
                let here =
                    self.points[k].remaining + (x - self.points[k].x).hypot(y - self.points[k].y);
                [back, ahead].into_iter().flatten().fold(here, f64::min)
            }
            None => self.points.last().map_or(0.0, |e| (x - e.x).hypot(y - e.y)),
        }
    }

    /// The intermediate pushing goal for a position (Krivic et al.): the path point `lookahead`
    /// metres of arc beyond the nearest point (the path's end when less remains).
    pub fn intermediate_goal(&self, x: f64, y: f64, lookahead: f64) -> [f64; 2] {
        let Some(last) = self.points.last() else {
            return [x, y];
        };
        let k = self.nearest_index(x, y);
        let target = self.points[k].remaining - lookahead;
        let j = self.points[k..]
            .iter()
            .position(|p| p.remaining <= target)
            .map_or(self.points.len() - 1, |o| k + o);
        let p = self.points.get(j).unwrap_or(last);
        [p.x, p.y]
    }

    /// The narrowest circle of the stretch of path from `behind` metres of arc before to `ahead`
    /// metres after the point nearest to (x, y) (infinite for an empty path).
    pub fn narrowest_radius(&self, x: f64, y: f64, behind: f64, ahead: f64) -> f64 {
        if self.points.is_empty() {
            return f64::INFINITY;
        }
        let k = self.nearest_index(x, y);
        let here = self.points[k].remaining;
        self.points
            .iter()
            .filter(|p| p.remaining <= here + behind && p.remaining >= here - ahead)
            .map(|p| p.radius)
            .fold(f64::INFINITY, f64::min)
    }

    /// How much the path turns over the `ahead` metres of arc after the point nearest to (x, y):
    /// the sum of the heading changes between its points, rad (an S-bend counts both turns).
    pub fn turning_ahead(&self, x: f64, y: f64, ahead: f64) -> f64 {
        if self.points.is_empty() {
            return 0.0;
        }
        let k = self.nearest_index(x, y);
        let end = self.points[k].remaining - ahead;
        self.points[k..]
            .windows(2)
            .take_while(|w| w[0].remaining > end)
            .map(|w| wrap_angle(w[1].heading - w[0].heading).abs())
            .sum()
    }

    /// Index of the path point nearest to (x, y): the field's, the closest by straight distance
    /// outside its reach (0 for an empty path).
    fn nearest_index(&self, x: f64, y: f64) -> usize {
        self.sample(x, y)
            .point
            .unwrap_or_else(|| self.closest_point(x, y))
    }

    /// Index of the closest path point by straight distance (used outside the grid's reach).
    pub fn closest_point(&self, x: f64, y: f64) -> usize {
        self.points
            .iter()
            .enumerate()
            .min_by(|a, b| ((a.1.x - x).hypot(a.1.y - y)).total_cmp(&(b.1.x - x).hypot(b.1.y - y)))
            .map_or(0, |(k, _)| k)
    }

    /// Angle from the object's heading to the path heading at its nearest point (Eq 4.18's
    /// |θ_o − θ_path|), 0 outside the corridor's reach.
    pub fn heading_error(&self, x: f64, y: f64, theta: f64) -> f64 {
        match self.sample(x, y).point.and_then(|k| self.points.get(k)) {
            Some(p) => wrap_angle(theta - p.heading).abs(),
            None => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A corridor along an L: 3 m along x, then 2 m up, points every 0.1 m, radius 0.8 m.
    fn l_corridor() -> CorridorField {
        let g = GridGeometry {
            resolution: 0.05,
            width: 120,
            height: 100,
            origin: [-1.0, -1.0],
        };
        let mut points = resample_path(&[[0.0, 0.0], [3.0, 0.0], [3.0, 2.0]], 0.1);
        points.iter_mut().for_each(|p| p.radius = 0.8);
        CorridorField::new(g, points, 2.0)
    }

    #[test]
    fn the_distance_to_go_falls_with_every_step_along_the_path() {
        let f = l_corridor();
        // In 7 mm steps (off the points' 0.1 m spacing), on the path and 0.2 m beside it.
        for offset in [0.0, 0.2] {
            let first: Vec<[f64; 2]> = (0..=400)
                .map(|i| [i as f64 * 0.007, offset])
                .filter(|p| p[0] <= 2.7)
                .collect();
            let second: Vec<[f64; 2]> = (0..=250)
                .map(|i| [3.0 - offset, 0.3 + i as f64 * 0.007])
                .filter(|p| p[1] <= 1.95)
                .collect();
            for leg in [first, second] {
                let d: Vec<f64> = leg.iter().map(|p| f.distance_to_go(p[0], p[1])).collect();
                for (i, w) in d.windows(2).enumerate() {
                    assert!(
                        w[1] < w[0],
                        "offset {offset}: at {:?} the distance to go rose from {:.4} to {:.4}",
                        leg[i + 1],
                        w[0],
                        w[1]
                    );
                }
            }
        }
        // On the path it is the arc length to the end; beside it, plus the offset.
        assert!((f.distance_to_go(1.234, 0.0) - (1.766 + 2.0)).abs() < 1e-9);
        assert!((f.distance_to_go(1.234, 0.2) - (1.766 + 2.0 + 0.2)).abs() < 1e-9);
        assert!((f.distance_to_go(3.0, 1.55) - 0.45).abs() < 1e-9);
        // Outside the corridor's reach: straight to the end.
        assert!((f.distance_to_go(4.9, -0.9) - 1.9_f64.hypot(2.9)).abs() < 1e-9);
    }

    #[test]
    fn the_distance_via_a_segment_is_clamped_to_its_ends() {
        let p = |x: f64, remaining: f64| PathPoint {
            x,
            y: 0.0,
            heading: 0.0,
            radius: 1.0,
            remaining,
        };
        let (a, b) = (p(0.0, 1.0), p(0.1, 0.9));
        assert!((distance_to_go_via_segment([0.03, 0.04], &a, &b) - 1.01).abs() < 1e-12);
        assert!((distance_to_go_via_segment([-0.3, 0.4], &a, &b) - 1.5).abs() < 1e-12);
        assert!((distance_to_go_via_segment([0.4, 0.0], &a, &b) - 1.2).abs() < 1e-12);
        // A segment of no length is its point.
        assert!((distance_to_go_via_segment([0.3, 0.4], &a, &a) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn the_interpolated_clearance_follows_a_distance_field_between_cell_centres() {
        let f = l_corridor();
        let g = f.geometry;
        // Clearance = distance to the line x = 2 (cell centres), 0 beyond it.
        let clearance: Vec<f32> = (0..g.len())
            .map(|k| {
                let (i, j) = g.coords(k);
                (2.0 - g.center(i, j)[0]).max(0.0) as f32
            })
            .collect();
        let f = f.with_clearance(clearance).unwrap();
        for x in [0.0, 0.512, 1.0013, 1.9] {
            let c = f.clearance_interpolated(x, 0.3).unwrap();
            assert!((c - (2.0 - x)).abs() < 1e-5, "{x}: {c}");
            // The cell lookup is off by up to half a cell.
            let cell = f.clearance_at(x, 0.3).unwrap();
            assert!((cell - (2.0 - x)).abs() <= 0.025 + 1e-6, "{x}: {cell}");
        }
        assert_eq!(f.clearance_interpolated(-5.0, 0.0), Some(0.0));
        assert_eq!(f.clearance_interpolated(f64::NAN, 0.0), Some(0.0));
        assert_eq!(l_corridor().clearance_interpolated(0.0, 0.0), None);
    }
}
