//! Step 4 of Sec 4.1.3: A* on an 8-connected grid (steps of 1 and √2 cells, the octile distance as
//! the heuristic, which is admissible and consistent there), and the Dijkstra search that connects
//! the start and the goal to the Voronoi graph.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// An open-list entry; ordered so the heap pops the lowest f, then the lowest cell (determinism).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    f: f64,
    g: f64,
    cell: usize,
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| other.cell.cmp(&self.cell))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

const STEPS: [(i32, i32, f64); 8] = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, std::f64::consts::SQRT_2),
    (1, -1, std::f64::consts::SQRT_2),
    (-1, 1, std::f64::consts::SQRT_2),
    (-1, -1, std::f64::consts::SQRT_2),
];

/// Which diagonal steps a search takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Moves {
    /// A diagonal step needs both orthogonal neighbours passable (paths over free space).
    NoCornerCutting,
    /// Any diagonal step between passable cells (paths along a one-cell skeleton, which is
    /// 8-connected through its diagonals).
    Diagonal,
}

/// Octile distance between two cells, in cells.
pub fn octile(a: (usize, usize), b: (usize, usize)) -> f64 {
    let dx = (a.0 as f64 - b.0 as f64).abs();
    let dy = (a.1 as f64 - b.1 as f64).abs();
    dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy)
}

/// The extra cost of a step, in cells, added to its length: the cell it leaves, the step (dx, dy)
/// in cells and its length. It must be ≥ 0, so the octile heuristic stays admissible.
pub type StepPenalty<'a> = &'a dyn Fn(usize, i32, i32, f64) -> f64;

/// No extra cost for any step.
pub fn no_penalty(_cell: usize, _dx: i32, _dy: i32, _length: f64) -> f64 {
    0.0
}

/// A path of cell indices from `start` to the first cell `is_target` accepts, and its cost in
/// cells (its length plus the steps' `penalty`). With `heuristic_to` the search is A* towards that
/// cell (the heuristic must not overestimate the distance to any target); without, Dijkstra to
/// the nearest target.
#[allow(clippy::too_many_arguments)] // one private search behind the public entry points
fn search(
    width: usize,
    height: usize,
    passable: &dyn Fn(usize) -> bool,
    start: usize,
    is_target: &dyn Fn(usize) -> bool,
    heuristic_to: Option<usize>,
    moves: Moves,
    penalty: StepPenalty,
) -> Option<(Vec<usize>, f64)> {
    let n = width * height;
    if start >= n || !passable(start) {
        return None;
    }
    let xy = |i: usize| (i % width, i / width);
    let h = |i: usize| heuristic_to.map_or(0.0, |t| octile(xy(i), xy(t)));
    let mut g = vec![f64::INFINITY; n];
    let mut parent = vec![usize::MAX; n];
    let mut closed = vec![false; n];
    let mut open = BinaryHeap::new();
    g[start] = 0.0;
    open.push(Open {
        f: h(start),
        g: 0.0,
        cell: start,
    });
    while let Some(Open { g: gc, cell, .. }) = open.pop() {
        if closed[cell] {
            continue;
        }
        closed[cell] = true;
        if is_target(cell) {
            let mut path = vec![cell];
            let mut c = cell;
            while parent[c] != usize::MAX {
                c = parent[c];
                path.push(c);
            }
            path.reverse();
            return Some((path, gc));
        }
        let (x, y) = xy(cell);
        for (dx, dy, cost) in STEPS {
            let (nx, ny) = (x as i64 + dx as i64, y as i64 + dy as i64);
            if nx < 0 || ny < 0 || nx >= width as i64 || ny >= height as i64 {
                continue;
            }
            let q = ny as usize * width + nx as usize;
            if closed[q] || !passable(q) {
                continue;
            }
            // No corner cutting: a diagonal step needs both orthogonal neighbours passable.
            if moves == Moves::NoCornerCutting
                && dx != 0
                && dy != 0
                && !(passable(y * width + nx as usize) && passable(ny as usize * width + x))
            {
                continue;
            }
            let ng = gc + cost + penalty(cell, dx, dy, cost).max(0.0);
            if ng < g[q] {
                g[q] = ng;
                parent[q] = cell;
                open.push(Open {
                    f: ng + h(q),
                    g: ng,
                    cell: q,
                });
            }
        }
    }
    None
}

/// A* from `start` to `goal` over the cells `passable` accepts: the cell path (both ends
/// included) and its length in cells, or `None` when the goal cannot be reached.
pub fn astar(
    width: usize,
    height: usize,
    passable: &dyn Fn(usize) -> bool,
    start: usize,
    goal: usize,
    moves: Moves,
) -> Option<(Vec<usize>, f64)> {
    astar_with_penalty(width, height, passable, start, goal, moves, &no_penalty)
}

/// [`astar`] with an extra cost on some steps: the path of least cost, and its cost in cells.
pub fn astar_with_penalty(
    width: usize,
    height: usize,
    passable: &dyn Fn(usize) -> bool,
    start: usize,
    goal: usize,
    moves: Moves,
    penalty: StepPenalty,
) -> Option<(Vec<usize>, f64)> {
    if goal >= width * height || !passable(goal) {
        return None;
    }
    search(
        width,
        height,
        passable,
        start,
        &|c| c == goal,
        Some(goal),
        moves,
        penalty,
    )
}

/// Dijkstra from `start` to the nearest cell `is_target` accepts, over `passable` cells.
pub fn nearest(
    width: usize,
    height: usize,
    passable: &dyn Fn(usize) -> bool,
    start: usize,
    is_target: &dyn Fn(usize) -> bool,
) -> Option<(Vec<usize>, f64)> {
    nearest_with_penalty(width, height, passable, start, is_target, &no_penalty)
}

/// [`nearest`] by least cost with an extra cost on some steps.
pub fn nearest_with_penalty(
    width: usize,
    height: usize,
    passable: &dyn Fn(usize) -> bool,
    start: usize,
    is_target: &dyn Fn(usize) -> bool,
    penalty: StepPenalty,
) -> Option<(Vec<usize>, f64)> {
    search(
        width,
        height,
        passable,
        start,
        is_target,
        None,
        Moves::NoCornerCutting,
        penalty,
    )
}
