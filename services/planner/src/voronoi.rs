//! Step 3 of Sec 4.1.3: the Euclidean distance map and the Generalized Voronoi Diagram of the free
//! space, after Lau, Sprunk and Burgard, "Improved updating of Euclidean distance maps and Voronoi
//! diagrams" (IROS 2010), the algorithm of the `dynamicvoronoi` package the thesis used.
//!
//! Every cell keeps its nearest obstacle cell and the squared distance to it. Added obstacles start
//! a *lower* wave, removed ones a *raise* wave that invalidates the cells that pointed at them and
//! hands them back to the lower wave of the surviving obstacles; both run over a bucketed priority
//! queue keyed by the squared distance (brushfire). A free cell is on the diagram when a neighbour's
//! nearest obstacle is not adjacent to its own and the cell is the one of the pair closer to the
//! bisector (Lau's `checkVoro` test). We evaluate that test once over the final distance map
//! instead of during the waves, so the diagram is a function of the map alone: an incremental
//! update and a rebuild give the same diagram. Ties between equally near obstacles are broken by
//! the lower cell index for the same reason. The diagram is then thinned to a one-cell skeleton
//! (Zhang–Suen sub-iterations restricted to diagram cells, which keeps its connectivity).
//!
//! Written by hand: no maintained Rust crate implements the dynamic Voronoi update.

use push_models::grid::{GridGeometry, NEIGHBOURS_8};

const INVALID: u32 = u32::MAX;
const INF: i32 = i32::MAX;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Queueing {
    Init,
    FwQueued,
    FwProcessed,
    BwQueued,
    BwProcessed,
}

/// Priority queue over small non-negative integer keys (squared cell distances): one bucket per
/// key, popped from the lowest non-empty bucket. Buckets keep their capacity between updates.
#[derive(Debug, Default, Clone)]
struct BucketQueue {
    buckets: Vec<Vec<u32>>,
    next: usize,
    len: usize,
}

impl BucketQueue {
    fn push(&mut self, key: i32, cell: u32) {
        let k = key.max(0) as usize;
        if k >= self.buckets.len() {
            self.buckets.resize_with(k + 1, Vec::new);
        }
        self.buckets[k].push(cell);
        self.next = self.next.min(k);
        self.len += 1;
    }

    fn pop(&mut self) -> Option<u32> {
        if self.len == 0 {
            self.next = 0;
            return None;
        }
        while self.buckets[self.next].is_empty() {
            self.next += 1;
        }
        self.len -= 1;
        self.buckets[self.next].pop()
    }
}

/// Statistics of one update.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UpdateStats {
    /// Queue pops.
    pub processed: usize,
    /// Obstacle cells added.
    pub added: usize,
    /// Obstacle cells removed.
    pub removed: usize,
}

/// Distance map and Voronoi diagram, updated incrementally.
#[derive(Debug, Clone)]
pub struct DynamicVoronoi {
    geometry: GridGeometry,
    sqdist: Vec<i32>,
    obstacle: Vec<u32>,
    occupied: Vec<bool>,
    needs_raise: Vec<bool>,
    queueing: Vec<Queueing>,
    diagram: Vec<bool>,
    skeleton: Vec<bool>,
    add_list: Vec<u32>,
    remove_list: Vec<u32>,
    open: BucketQueue,
}

impl DynamicVoronoi {
    /// A map without obstacles.
    pub fn new(geometry: GridGeometry) -> Self {
        let n = geometry.len();
        DynamicVoronoi {
            geometry,
            sqdist: vec![INF; n],
            obstacle: vec![INVALID; n],
            occupied: vec![false; n],
            needs_raise: vec![false; n],
            queueing: vec![Queueing::Init; n],
            diagram: vec![false; n],
            skeleton: vec![false; n],
            add_list: Vec::new(),
            remove_list: Vec::new(),
            open: BucketQueue::default(),
        }
    }

    /// Geometry.
    pub fn geometry(&self) -> &GridGeometry {
        &self.geometry
    }

    /// Marks a cell occupied (takes effect at the next [`update`](Self::update)).
    pub fn set_obstacle(&mut self, index: usize) {
        if self.occupied[index] {
            return;
        }
        self.occupied[index] = true;
        self.add_list.push(index as u32);
    }

    /// Marks a cell free (takes effect at the next [`update`](Self::update)).
    pub fn remove_obstacle(&mut self, index: usize) {
        if !self.occupied[index] {
            return;
        }
        self.occupied[index] = false;
        self.remove_list.push(index as u32);
    }

    /// Whether a cell is an obstacle.
    pub fn is_occupied(&self, index: usize) -> bool {
        self.occupied[index]
    }

    /// Squared distance to the nearest obstacle, in cells² (`i32::MAX` without obstacles).
    pub fn squared_distance_cells(&self, index: usize) -> i32 {
        self.sqdist[index]
    }

    /// Distance to the nearest obstacle cell, m (infinite without obstacles).
    pub fn distance(&self, index: usize) -> f64 {
        match self.sqdist[index] {
            INF => f64::INFINITY,
            s => (s as f64).sqrt() * self.geometry.resolution,
        }
    }

    /// Index of the nearest obstacle cell.
    pub fn nearest_obstacle(&self, index: usize) -> Option<usize> {
        (self.obstacle[index] != INVALID).then_some(self.obstacle[index] as usize)
    }

    /// Whether a cell is on the (thinned, one-cell) Voronoi skeleton.
    pub fn is_voronoi(&self, index: usize) -> bool {
        self.skeleton[index]
    }

    /// Whether a cell passed Lau's Voronoi test before thinning.
    pub fn is_diagram(&self, index: usize) -> bool {
        self.diagram[index]
    }

    /// The skeleton flags of every cell.
    pub fn skeleton(&self) -> &[bool] {
        &self.skeleton
    }

    /// Replaces the whole obstacle set (a full rebuild: every cell recomputed from scratch).
    pub fn rebuild(&mut self, occupied: &[bool]) -> UpdateStats {
        let n = self.geometry.len();
        self.sqdist.iter_mut().for_each(|d| *d = INF);
        self.obstacle.iter_mut().for_each(|o| *o = INVALID);
        self.needs_raise.iter_mut().for_each(|r| *r = false);
        self.queueing.iter_mut().for_each(|q| *q = Queueing::Init);
        self.occupied.iter_mut().for_each(|o| *o = false);
        self.add_list.clear();
        self.remove_list.clear();
        for (i, &o) in occupied.iter().enumerate().take(n) {
            if o {
                self.set_obstacle(i);
            }
        }
        self.update()
    }

    /// Runs the lower and raise waves for the obstacles set and removed since the last update,
    /// then recomputes the diagram and its skeleton.
    pub fn update(&mut self) -> UpdateStats {
        let mut stats = UpdateStats {
            added: self.add_list.len(),
            removed: self.remove_list.len(),
            processed: 0,
        };
        self.commit();
        let w = self.geometry.width as i32;
        let h = self.geometry.height as i32;
        while let Some(p) = self.open.pop() {
            stats.processed += 1;
            let p = p as usize;
            if self.queueing[p] == Queueing::FwProcessed {
                continue;
            }
            let (x, y) = ((p % w as usize) as i32, (p / w as usize) as i32);
            if self.needs_raise[p] {
                // Raise: neighbours that pointed at a removed obstacle are invalidated and raised;
                // the others are queued so their lower wave refills the gap.
                for (dx, dy) in NEIGHBOURS_8 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w || ny >= h {
                        continue;
                    }
                    let q = (ny * w + nx) as usize;
                    let o = self.obstacle[q];
                    if o == INVALID || self.needs_raise[q] {
                        continue;
                    }
                    if !self.occupied[o as usize] {
                        self.open.push(self.sqdist[q], q as u32);
                        self.queueing[q] = Queueing::FwQueued;
                        self.needs_raise[q] = true;
                        self.obstacle[q] = INVALID;
                        self.sqdist[q] = INF;
                    } else if self.queueing[q] != Queueing::FwQueued {
                        self.open.push(self.sqdist[q], q as u32);
                        self.queueing[q] = Queueing::FwQueued;
                    }
                }
                self.needs_raise[p] = false;
                self.queueing[p] = Queueing::BwProcessed;
            } else if self.obstacle[p] != INVALID && self.occupied[self.obstacle[p] as usize] {
                // Lower: offer this cell's obstacle to the neighbours.
                self.queueing[p] = Queueing::FwProcessed;
                let o = self.obstacle[p];
                let (ox, oy) = ((o % w as u32) as i32, (o / w as u32) as i32);
                for (dx, dy) in NEIGHBOURS_8 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w || ny >= h {
                        continue;
                    }
                    let q = (ny * w + nx) as usize;
                    if self.needs_raise[q] {
                        continue;
                    }
                    let d = (nx - ox) * (nx - ox) + (ny - oy) * (ny - oy);
                    let current = self.obstacle[q];
                    let overwrite = d < self.sqdist[q]
                        || (d == self.sqdist[q]
                            && (current == INVALID
                                || !self.occupied[current as usize]
                                || o < current));
                    if overwrite {
                        self.open.push(d, q as u32);
                        self.queueing[q] = Queueing::FwQueued;
                        self.sqdist[q] = d;
                        self.obstacle[q] = o;
                    }
                }
            }
        }
        self.compute_diagram();
        self.thin();
        stats
    }

    fn commit(&mut self) {
        for k in std::mem::take(&mut self.add_list) {
            let p = k as usize;
            if !self.occupied[p] {
                continue; // set and removed again before this update
            }
            self.sqdist[p] = 0;
            self.obstacle[p] = k;
            self.needs_raise[p] = false;
            self.queueing[p] = Queueing::FwQueued;
            self.open.push(0, k);
        }
        for k in std::mem::take(&mut self.remove_list) {
            let p = k as usize;
            if self.occupied[p] {
                continue; // removed and set again
            }
            self.obstacle[p] = INVALID;
            self.sqdist[p] = INF;
            self.needs_raise[p] = true;
            self.queueing[p] = Queueing::BwQueued;
            self.open.push(0, k);
        }
    }

    /// Lau's `checkVoro` on every 8-neighbour pair of free cells, from the final distance map.
    fn compute_diagram(&mut self) {
        let (w, h) = (self.geometry.width, self.geometry.height);
        self.diagram.iter_mut().for_each(|d| *d = false);
        // Each unordered pair once: east, south-west, south, south-east.
        const HALF: [(i32, i32); 4] = [(1, 0), (-1, 1), (0, 1), (1, 1)];
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                let p = (y as usize) * w + x as usize;
                if self.occupied[p] || self.obstacle[p] == INVALID {
                    continue;
                }
                for (dx, dy) in HALF {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w as i32 || ny >= h as i32 {
                        continue;
                    }
                    let q = (ny as usize) * w + nx as usize;
                    if self.occupied[q] || self.obstacle[q] == INVALID {
                        continue;
                    }
                    let (sp, sq) = (self.sqdist[p], self.sqdist[q]);
                    if sp <= 1 && sq <= 1 {
                        continue;
                    }
                    let (op, oq) = (self.obstacle[p] as usize, self.obstacle[q] as usize);
                    let (opx, opy) = ((op % w) as i32, (op / w) as i32);
                    let (oqx, oqy) = ((oq % w) as i32, (oq / w) as i32);
                    if (opx - oqx).abs() <= 1 && (opy - oqy).abs() <= 1 {
                        continue;
                    }
                    // Distance from p to q's obstacle and from q to p's.
                    let stab_p = (x - oqx).pow(2) + (y - oqy).pow(2) - sp;
                    let stab_q = (nx - opx).pow(2) + (ny - opy).pow(2) - sq;
                    if stab_p < 0 || stab_q < 0 {
                        continue;
                    }
                    if stab_p <= stab_q && sp > 2 {
                        self.diagram[p] = true;
                    }
                    if stab_q <= stab_p && sq > 2 {
                        self.diagram[q] = true;
                    }
                }
            }
        }
    }

    /// Zhang–Suen thinning of the diagram into the skeleton.
    fn thin(&mut self) {
        let (w, h) = (self.geometry.width, self.geometry.height);
        self.skeleton.copy_from_slice(&self.diagram);
        let mut candidates: Vec<usize> = (0..w * h).filter(|&i| self.skeleton[i]).collect();
        let mut remove = Vec::new();
        loop {
            let mut changed = false;
            for pass in 0..2 {
                remove.clear();
                for &p in &candidates {
                    if self.skeleton[p] && self.removable(p, pass, w, h) {
                        remove.push(p);
                    }
                }
                for &p in &remove {
                    self.skeleton[p] = false;
                }
                changed |= !remove.is_empty();
            }
            candidates.retain(|&p| self.skeleton[p]);
            if !changed {
                break;
            }
        }
    }

    /// The Zhang–Suen deletion test for skeleton cell `p` in sub-iteration `pass`.
    #[allow(clippy::nonminimal_bool)]
    fn removable(&self, p: usize, pass: usize, w: usize, h: usize) -> bool {
        let (x, y) = ((p % w) as i32, (p / w) as i32);
        // P2..P9 clockwise from north (y + 1 is "north" here; the test is symmetric in that choice).
        const RING: [(i32, i32); 8] = [
            (0, 1),
            (1, 1),
            (1, 0),
            (1, -1),
            (0, -1),
            (-1, -1),
            (-1, 0),
            (-1, 1),
        ];
        let mut n = [false; 8];
        for (k, (dx, dy)) in RING.iter().enumerate() {
            let (nx, ny) = (x + dx, y + dy);
            n[k] = nx >= 0
                && ny >= 0
                && nx < w as i32
                && ny < h as i32
                && self.skeleton[(ny as usize) * w + nx as usize];
        }
        let b = n.iter().filter(|v| **v).count();
        if !(2..=6).contains(&b) {
            return false;
        }
        let a = (0..8).filter(|&k| !n[k] && n[(k + 1) % 8]).count();
        if a != 1 {
            return false;
        }
        let (p2, p4, p6, p8) = (n[0], n[2], n[4], n[6]);
        // Zhang–Suen's two conditions of each sub-iteration, written as the paper states them.
        if pass == 0 {
            !(p2 && p4 && p6) && !(p4 && p6 && p8)
        } else {
            !(p2 && p4 && p8) && !(p2 && p6 && p8)
        }
    }
}
