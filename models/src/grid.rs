//! Grid geometry shared by every layer: a row-major grid of square cells, x fastest, with the
//! world position of the corner of cell (0, 0).

use serde::{Deserialize, Serialize};

/// Where a grid lies in the world and how fine it is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridGeometry {
    /// Cell edge, m.
    pub resolution: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// World position of the corner of cell (0, 0), m.
    pub origin: [f64; 2],
}

impl GridGeometry {
    /// Number of cells.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// Whether the grid has no cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Index of cell (i, j).
    pub fn index(&self, i: usize, j: usize) -> usize {
        j * self.width + i
    }

    /// (i, j) of an index.
    pub fn coords(&self, index: usize) -> (usize, usize) {
        (index % self.width, index / self.width)
    }

    /// The cell containing a world point, `None` outside the grid (or for a non-finite point).
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let (fi, fj) = (
            (x - self.origin[0]) / self.resolution,
            (y - self.origin[1]) / self.resolution,
        );
        if !(fi.is_finite() && fj.is_finite()) || fi < 0.0 || fj < 0.0 {
            return None;
        }
        let (i, j) = (fi as usize, fj as usize);
        (i < self.width && j < self.height).then_some((i, j))
    }

    /// Index of the cell containing a world point.
    pub fn index_of(&self, x: f64, y: f64) -> Option<usize> {
        self.cell_of(x, y).map(|(i, j)| self.index(i, j))
    }

    /// World position of the centre of cell (i, j).
    pub fn center(&self, i: usize, j: usize) -> [f64; 2] {
        [
            self.origin[0] + (i as f64 + 0.5) * self.resolution,
            self.origin[1] + (j as f64 + 0.5) * self.resolution,
        ]
    }

    /// Checks the geometry a file or a message can get wrong.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(format!("resolution {} must be > 0", self.resolution));
        }
        if self.width == 0 || self.height == 0 || self.width > 20_000 || self.height > 20_000 {
            return Err(format!(
                "size {}×{} must be within 1..=20000 cells a side",
                self.width, self.height
            ));
        }
        if !self.origin.iter().all(|v| v.is_finite()) {
            return Err("origin must be finite".into());
        }
        Ok(())
    }
}

/// The 8-neighbourhood offsets.
pub const NEIGHBOURS_8: [(i32, i32); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_and_centres_round_trip() {
        let g = GridGeometry {
            resolution: 0.05,
            width: 400,
            height: 200,
            origin: [-5.0, -5.0],
        };
        assert_eq!(g.cell_of(-5.0, -5.0), Some((0, 0)));
        assert_eq!(g.cell_of(-4.96, -4.99), Some((0, 0)));
        assert_eq!(g.cell_of(-5.01, 0.0), None);
        assert_eq!(g.cell_of(15.0, 0.0), None, "x = 15 is the far edge");
        assert_eq!(g.cell_of(f64::NAN, 0.0), None);
        let c = g.center(10, 20);
        assert_eq!(g.cell_of(c[0], c[1]), Some((10, 20)));
        assert_eq!(g.coords(g.index(10, 20)), (10, 20));
    }
}
