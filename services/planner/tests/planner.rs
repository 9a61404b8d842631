//! The planner's layers against what they must compute (issue 6's required tests).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_models::corridor::{resample_path, CorridorField};
use push_models::geometry::OrientedRect;
use push_models::grid::GridGeometry;
use push_models::Pose2;
use push_planner::astar::{astar, octile, Moves};
use push_planner::costmap::{inflation_cost, InflationConfig, INSCRIBED, LETHAL};
use push_planner::voronoi::DynamicVoronoi;
use push_planner::{Planner, PlannerConfig};
use rand::{Rng, SeedableRng};

fn geometry(w: usize, h: usize) -> GridGeometry {
    GridGeometry {
        resolution: 0.05,
        width: w,
        height: h,
        origin: [0.0, 0.0],
    }
}

#[test]
fn inflation_costs_equal_the_nav2_formula_on_a_sweep() {
    let cfg = InflationConfig {
        inscribed_radius: 0.3,
        inflation_radius: 0.8,
        cost_scaling_factor: 7.0,
    };
    for k in 0..=200 {
        let d = k as f64 * 0.005;
        let expected = if d == 0.0 {
            254
        } else if d <= 0.3 {
            253
        } else if d <= 0.8 {
            (252.0 * (-7.0 * (d - 0.3)).exp()).floor() as u8
        } else {
            0
        };
        assert_eq!(inflation_cost(d, &cfg), expected, "d = {d}");
    }
    assert_eq!(inflation_cost(0.0, &cfg), LETHAL);
    assert_eq!(inflation_cost(0.2, &cfg), INSCRIBED);
    assert_eq!(
        inflation_cost(0.30001, &cfg),
        251,
        "just past the inscribed radius: ⌊252 e^(-7·1e-5)⌋"
    );
    assert_eq!(inflation_cost(0.81, &cfg), 0);
}

/// Two vertical walls at columns 10 and 40 of a 60 × 50 grid.
fn walls() -> (GridGeometry, Vec<bool>) {
    let g = geometry(60, 50);
    let mut occ = vec![false; g.len()];
    for j in 0..50 {
        occ[g.index(10, j)] = true;
        occ[g.index(40, j)] = true;
    }
    (g, occ)
}

#[test]
fn voronoi_cells_are_equidistant_from_their_two_nearest_obstacles() {
    // Two blocks and a wall: every skeleton cell is (within a cell) as far from the nearest
    // obstacle cell of one object as from the nearest of another.
    let g = geometry(80, 80);
    let mut occ = vec![false; g.len()];
    let mut objects: Vec<Vec<(usize, usize)>> = vec![Vec::new(); 3];
    for j in 20..35 {
        for i in 15..30 {
            occ[g.index(i, j)] = true;
            objects[0].push((i, j));
        }
    }
    for j in 45..60 {
        for i in 45..65 {
            occ[g.index(i, j)] = true;
            objects[1].push((i, j));
        }
    }
    for i in 0..80 {
        occ[g.index(i, 5)] = true;
        objects[2].push((i, 5));
    }
    let mut v = DynamicVoronoi::new(g);
    v.rebuild(&occ);
    let mut checked = 0;
    for c in 0..g.len() {
        if !v.is_voronoi(c) {
            continue;
        }
        let (x, y) = g.coords(c);
        let mut d: Vec<f64> = objects
            .iter()
            .map(|o| {
                o.iter()
                    .map(|&(i, j)| {
                        ((i as f64 - x as f64).powi(2) + (j as f64 - y as f64).powi(2)).sqrt()
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        d.sort_by(f64::total_cmp);
        assert!(
            d[1] - d[0] <= 1.5,
            "cell ({x}, {y}): nearest objects at {:.2} and {:.2} cells",
            d[0],
            d[1]
        );
        // The distance map is the exact distance to the nearest obstacle cell.
        assert!(
            ((v.squared_distance_cells(c) as f64).sqrt() - d[0]).abs() < 1e-9,
            "distance map at ({x}, {y})"
        );
        checked += 1;
    }
    assert!(checked > 60, "only {checked} skeleton cells");
}

#[test]
fn the_skeleton_of_a_corridor_between_two_walls_is_its_centre_line() {
    let (g, occ) = walls();
    let mut v = DynamicVoronoi::new(g);
    v.rebuild(&occ);
    // Away from the open ends: one skeleton cell per row, on the centre column 25 (the walls are
    // 30 cells apart, so the bisector runs through column 25).
    for j in 5..45 {
        let cols: Vec<usize> = (0..60).filter(|&i| v.is_voronoi(g.index(i, j))).collect();
        assert_eq!(cols, vec![25], "row {j}");
    }
    for c in 0..g.len() {
        let (i, _) = g.coords(c);
        let expect = if i <= 10 {
            (10 - i) as i32
        } else if i >= 40 {
            (i - 40) as i32
        } else {
            (i as i32 - 10).min(40 - i as i32)
        };
        assert_eq!(
            v.squared_distance_cells(c),
            expect * expect,
            "cell {:?}",
            g.coords(c)
        );
    }
}

#[test]
fn an_incremental_update_gives_the_diagram_of_a_rebuild() {
    let g = geometry(120, 100);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
    let mut occ = vec![false; g.len()];
    let mut v = DynamicVoronoi::new(g);
    for round in 0..12 {
        // Add a few random blocks and remove some earlier obstacle cells.
        for _ in 0..3 {
            let (x0, y0) = (rng.random_range(0..110), rng.random_range(0..90));
            let (w, h) = (rng.random_range(1..10), rng.random_range(1..10));
            for j in y0..y0 + h {
                for i in x0..x0 + w {
                    occ[g.index(i, j)] = true;
                    v.set_obstacle(g.index(i, j));
                }
            }
        }
        if round > 2 {
            for (c, cell) in occ.iter_mut().enumerate() {
                if *cell && rng.random_bool(0.3) {
                    *cell = false;
                    v.remove_obstacle(c);
                }
            }
        }
        v.update();
        let mut fresh = DynamicVoronoi::new(g);
        fresh.rebuild(&occ);
        for c in 0..g.len() {
            assert_eq!(
                v.squared_distance_cells(c),
                fresh.squared_distance_cells(c),
                "round {round}: distance at {:?}",
                g.coords(c)
            );
        }
        assert_eq!(v.skeleton(), fresh.skeleton(), "round {round}: skeleton");
        assert!(
            v.skeleton().iter().any(|s| *s),
            "round {round}: a diagram exists"
        );
    }
}

#[test]
fn astar_finds_the_known_shortest_path_and_reports_none() {
    // 10 × 10, a wall at x = 5 from y = 0 to 7: the way round goes over its end (8, 9 open).
    let (w, h) = (10, 10);
    let wall = |c: usize| c % w == 5 && c / w <= 7;
    let passable = |c: usize| !wall(c);
    let (start, goal) = (2 * w + 2, 2 * w + 8);
    let (path, len) =
        astar(w, h, &passable, start, goal, Moves::NoCornerCutting).expect("a path round the wall");
    // The optimum goes over the wall's end; an exhaustive relaxation with the same moves gives
    // its length independently.
    let brute = brute_force(w, h, &passable, start, goal).expect("reachable");
    assert!((len - brute).abs() < 1e-9, "A* {len} vs Dijkstra {brute}");
    assert_eq!(path.first(), Some(&start));
    assert_eq!(path.last(), Some(&goal));
    assert!(path.iter().all(|&c| passable(c)));
    // Open grid: the octile distance exactly.
    let (_, open) = astar(w, h, &|_| true, 0, 9 * w + 4, Moves::NoCornerCutting).expect("open");
    assert!((open - octile((0, 0), (4, 9))).abs() < 1e-9);
    // Closed wall: no path.
    let closed = |c: usize| c % w != 5;
    assert!(astar(w, h, &closed, start, goal, Moves::NoCornerCutting).is_none());
    assert!(
        astar(w, h, &passable, start, 5, Moves::NoCornerCutting).is_none(),
        "goal on the wall"
    );
}

fn brute_force(
    w: usize,
    h: usize,
    passable: &dyn Fn(usize) -> bool,
    s: usize,
    t: usize,
) -> Option<f64> {
    // Bellman-Ford-style relaxation to a fixed point with the same moves (no corner cutting).
    let mut d = vec![f64::INFINITY; w * h];
    d[s] = 0.0;
    loop {
        let mut changed = false;
        for c in 0..w * h {
            if !passable(c) || !d[c].is_finite() {
                continue;
            }
            let (x, y) = ((c % w) as i64, (c / w) as i64);
            for (dx, dy) in [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let q = ny as usize * w + nx as usize;
                if !passable(q)
                    || (dx != 0
                        && dy != 0
                        && !(passable(y as usize * w + nx as usize)
                            && passable(ny as usize * w + x as usize)))
                {
                    continue;
                }
                let nd = d[c]
                    + if dx != 0 && dy != 0 {
                        std::f64::consts::SQRT_2
                    } else {
                        1.0
                    };
                if nd < d[q] - 1e-12 {
                    d[q] = nd;
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    d[t].is_finite().then_some(d[t])
}

#[test]
fn the_normalised_corridor_is_zero_on_the_path_and_one_at_its_edge() {
    let g = GridGeometry {
        resolution: 0.02,
        width: 300,
        height: 200,
        origin: [0.0, 0.0],
    };
    let mut points = resample_path(&[[1.0, 2.0], [5.0, 2.0]], 0.1);
    for p in &mut points {
        p.radius = 0.8;
    }
    let f = CorridorField::new(g, points, 2.0);
    for x in [1.5, 2.5, 3.5, 4.5] {
        let on = f.sample(x, 2.0 + 0.01);
        assert!(
            on.normalized < 0.03,
            "on the path at x = {x}: {}",
            on.normalized
        );
        let edge = f.sample(x, 2.0 + 0.8 - 0.01);
        assert!(
            (edge.normalized - 1.0).abs() < 0.03,
            "edge at x = {x}: {}",
            edge.normalized
        );
        let half = f.sample(x, 2.0 - 0.4 + 0.01);
        assert!(
            (half.normalized - 0.5).abs() < 0.03,
            "half way at x = {x}: {}",
            half.normalized
        );
        assert!(
            f.sample(x, 2.0 + 1.9).normalized >= 2.0 - 1e-6,
            "capped outside"
        );
    }
    // θ_path and the distance still to go along a straight path.
    assert!(f.heading_error(3.0, 2.1, 0.0) < 1e-9);
    assert!((f.distance_to_go(3.0, 2.0) - 2.0).abs() < 0.06);
    let ig = f.intermediate_goal(2.0, 2.0, 1.0);
    assert!(
        (ig[0] - 3.0).abs() < 0.06 && (ig[1] - 2.0).abs() < 1e-9,
        "{ig:?}"
    );
    // Wire round trip.
    let m = push_node::convert::corridor_to_msg(&f, push_proto::msg::Header::default(), [5.0, 2.0]);
    let back = push_node::convert::corridor_from_msg(&m, 2.0).expect("valid");
    assert_eq!(back.normalized, f.normalized);
    assert_eq!(back.nearest, f.nearest);
}

#[test]
fn the_planner_routes_round_an_obstacle_and_reports_no_path_through_a_closed_wall() {
    let mut p = Planner::new(PlannerConfig::default());
    // A block straight between start and goal.
    p.add_rectangles(&[OrientedRect::new(Pose2::new(3.0, 0.0, 0.0), 0.5, 1.0)]);
    let f = p
        .plan(Pose2::new(0.0, 0.0, 0.0), [6.0, 0.0])
        .expect("a path round the block");
    let pts = &f.points;
    assert!(pts.iter().all(|q| q.radius > 0.0), "every circle is free");
    assert!(
        pts.iter().any(|q| q.y.abs() > 1.2),
        "the path leaves the straight line"
    );
    assert!(
        pts.iter()
            .all(|q| !(q.x > 2.4 && q.x < 3.6 && q.y.abs() < 1.5)),
        "no point inside the inflated block"
    );
    // The clearance the controller's collision check uses: the distance to the block's nearest
    // face (less half a cell), on the wire and back; a grid of another size is refused.
    let clearance = |x: f64, y: f64| f.clearance_at(x, y).expect("the planner sends clearance");
    assert!(clearance(3.0, 0.0) == 0.0, "inside the block");
    assert!(
        (clearance(2.0, 0.0) - 0.5).abs() < 0.06,
        "0.5 m before its face: {}",
        clearance(2.0, 0.0)
    );
    assert!(
        (clearance(3.0, 1.5) - 0.5).abs() < 0.06,
        "0.5 m beside it: {}",
        clearance(3.0, 1.5)
    );
    let m = push_node::convert::corridor_to_msg(&f, push_proto::msg::Header::default(), [6.0, 0.0]);
    let back = push_node::convert::corridor_from_msg(&m, 2.0).expect("valid");
    assert_eq!(back.clearance, f.clearance);
    let mut short = m.clone();
    if let Some(c) = short.clearance.as_mut() {
        c.values.pop();
        c.width -= 1;
    }
    assert_eq!(
        push_node::convert::corridor_from_msg(&short, 2.0).err(),
        Some(push_models::corridor::CorridorError::ClearanceGrid)
    );
    let mut negative = m.clone();
    if let Some(c) = negative.clearance.as_mut() {
        c.values[7] = -1.0;
    }
    assert_eq!(
        push_node::convert::corridor_from_msg(&negative, 2.0).err(),
        Some(push_models::corridor::CorridorError::BadClearance)
    );
    // A wall from y = -10 to 10: nothing gets past.
    p.add_rectangles(&[OrientedRect::new(Pose2::new(4.5, 0.0, 0.0), 0.1, 10.5)]);
    assert!(matches!(
        p.plan(Pose2::new(0.0, 0.0, 0.0), [6.0, 0.0]),
        Err(push_planner::PlanError::NoPath(..))
    ));
}

/// The `dead-end` world's pocket (walls at y = ±0.9 from x = 2 to 4, closed at x = 4) between
/// the room's walls at y = ±2.8: the two ways round it are equally long.
fn pocket_planner(config: PlannerConfig) -> Planner {
    let mut p = Planner::new(config);
    p.add_rectangles(&[
        OrientedRect::new(Pose2::new(3.0, 0.9, 0.0), 1.0, 0.1),
        OrientedRect::new(Pose2::new(3.0, -0.9, 0.0), 1.0, 0.1),
        OrientedRect::new(Pose2::new(4.1, 0.0, 0.0), 0.1, 1.0),
        OrientedRect::new(Pose2::new(3.0, 2.8, 0.0), 5.0, 0.1),
        OrientedRect::new(Pose2::new(3.0, -2.8, 0.0), 5.0, 0.1),
    ]);
    p
}

/// The side of the block the path passes: the mean y of its points between x = 2 and 4.
fn side_of_path(f: &CorridorField) -> f64 {
    let beside: Vec<f64> = f
        .points
        .iter()
        .filter(|q| (2.0..=4.0).contains(&q.x))
        .map(|q| q.y)
        .collect();
    assert!(!beside.is_empty(), "the path passes the block");
    beside.iter().sum::<f64>() / beside.len() as f64
}

#[test]
fn of_two_equal_ways_the_path_takes_the_one_the_box_points_to() {
    let p = pocket_planner(PlannerConfig::default());
    for heading in [-0.45_f64, 0.45, 0.2, -0.2] {
        let f = p
            .plan(Pose2::new(0.0, 0.0, heading), [6.0, 0.0])
            .expect("a way round the pocket");
        let side = side_of_path(&f);
        assert!(
            side.signum() == heading.signum() && side.abs() > 1.0,
            "a box heading {heading} rad passes the pocket at y = {side:.2}"
        );
    }
    assert_eq!(
        push_planner::start_heading_penalty(0.5, -0.5, 2.0, 1.5),
        3.0,
        "weight · |turn| · length"
    );
    assert_eq!(
        push_planner::start_heading_penalty(3.0, -3.0, 1.0, 1.0),
        std::f64::consts::TAU - 6.0,
        "the turn is the wrapped angle"
    );
}

#[test]
fn the_box_heading_does_not_buy_a_detour() {
    // A block from y = -0.3 to 2.7 in the open: the way above is 3 m longer.
    let mut p = Planner::new(PlannerConfig::default());
    p.add_rectangles(&[OrientedRect::new(Pose2::new(3.0, 1.2, 0.0), 0.5, 1.5)]);
    let f = p
        .plan(Pose2::new(0.0, 0.0, 0.45), [6.0, 0.0])
        .expect("a way round the block");
    assert!(side_of_path(&f) < -0.5, "below: {}", side_of_path(&f));
    // Without the extension the tie of the pocket's two ways goes one way whatever the heading.
    let point = pocket_planner(PlannerConfig {
        start_heading_weight: 0.0,
        ..PlannerConfig::default()
    });
    let sides: Vec<f64> = [0.45, -0.45]
        .iter()
        .map(|&h| {
            side_of_path(
                &point
                    .plan(Pose2::new(0.0, 0.0, h), [6.0, 0.0])
                    .expect("path"),
            )
        })
        .collect();
    assert_eq!(sides[0].signum(), sides[1].signum(), "{sides:?}");
}

/// The `wall-goal` world's corner: a wall along y = 1.6 and one across at x = 5.4, the goal
/// (4.5, 0.8) 0.7 m from the wall beside it and 0.8 m from the wall ahead.
fn corner_planner(config: PlannerConfig) -> Planner {
    let mut p = Planner::new(config);
    p.add_rectangles(&[
        OrientedRect::new(Pose2::new(2.0, 1.6, 0.0), 3.4, 0.1),
        OrientedRect::new(Pose2::new(5.4, -0.5, 0.0), 0.1, 2.2),
    ]);
    p
}

/// The largest turn between successive path points within `within` of the goal, rad.
fn sharpest_turn_near_goal(f: &CorridorField, goal: [f64; 2], within: f64) -> f64 {
    f.points
        .windows(2)
        .filter(|w| (w[1].x - goal[0]).hypot(w[1].y - goal[1]) <= within)
        .map(|w| push_models::wrap_angle(w[1].heading - w[0].heading).abs())
        .fold(0.0, f64::max)
}

#[test]
fn a_goal_near_a_wall_is_reached_by_a_straight_last_leg() {
    let goal = [4.5, 0.8];
    let p = corner_planner(PlannerConfig::default());
    let f = p
        .plan(Pose2::new(0.0, 0.0, 0.0), goal)
        .expect("a way into the corner");
    // The box has 1.5 m of straight path to line up on the goal: no turn within it.
    let turn = sharpest_turn_near_goal(&f, goal, 1.5);
    assert!(turn < 0.02, "the last 1.5 m turn by {turn:.2} rad");
    let last = f.points.last().expect("points");
    let bearing = (goal[1] - 0.0_f64).atan2(goal[0] - 0.0);
    assert!(
        (last.heading - bearing).abs() < 0.02,
        "the last leg comes from the start: heading {:.3} against {bearing:.3}",
        last.heading
    );
    // (Held to the shortcut clearance, 1.0 m, more than the goal has, the last leg kept the
    // diagram's route along the walls' bisector and hooked into the goal in its last 0.5 m.)
    assert!(
        (push_planner::last_leg_clearance(1.0, 0.55, 0.725, 0.05) - 0.675).abs() < 1e-12,
        "as close as the goal, less a cell"
    );
    assert_eq!(push_planner::last_leg_clearance(1.0, 0.55, 0.3, 0.05), 0.55);
    assert_eq!(push_planner::last_leg_clearance(1.0, 0.55, 1.8, 0.05), 1.0);
}

#[test]
fn the_narrowest_radius_is_taken_over_the_stretch_of_path_round_a_position() {
    let g = GridGeometry {
        resolution: 0.05,
        width: 160,
        height: 80,
        origin: [-1.0, -2.0],
    };
    let mut points = resample_path(&[[0.0, 0.0], [6.0, 0.0]], 0.1);
    for p in &mut points {
        p.radius = if (3.0..4.0).contains(&p.x) { 0.5 } else { 1.5 };
    }
    let f = CorridorField::new(g, points, 2.0);
    assert_eq!(
        f.narrowest_radius(1.0, 0.0, 1.0, 1.0),
        1.5,
        "the passage is 2 m ahead"
    );
    assert_eq!(
        f.narrowest_radius(1.0, 0.0, 1.0, 2.5),
        0.5,
        "within 2.5 m ahead"
    );
    assert_eq!(
        f.narrowest_radius(5.0, 0.0, 0.5, 1.0),
        1.5,
        "1 m past the passage, looking 0.5 m back"
    );
    assert_eq!(
        f.narrowest_radius(5.0, 0.0, 1.5, 1.0),
        0.5,
        "looking 1.5 m back"
    );
    let empty = CorridorField::new(g, Vec::new(), 2.0);
    assert_eq!(empty.narrowest_radius(1.0, 0.0, 1.0, 1.0), f64::INFINITY);
}

#[test]
fn the_turning_ahead_sums_the_heading_changes_of_the_path_ahead() {
    let g = GridGeometry {
        resolution: 0.05,
        width: 160,
        height: 160,
        origin: [-1.0, -1.0],
    };
    // East 3 m, then a left corner of 90° and north 3 m.
    let f = CorridorField::new(
        g,
        resample_path(&[[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]], 0.1),
        2.0,
    );
    assert!(f.turning_ahead(0.5, 0.0, 1.0) < 1e-9, "straight ahead");
    let corner = f.turning_ahead(2.5, 0.0, 1.0);
    assert!(
        (corner - std::f64::consts::FRAC_PI_2).abs() < 1e-6,
        "the corner 0.5 m ahead: {corner}"
    );
    assert!(f.turning_ahead(3.0, 1.5, 1.0) < 1e-9, "past the corner");
    let empty = CorridorField::new(g, Vec::new(), 2.0);
    assert_eq!(empty.turning_ahead(1.0, 0.0, 1.0), 0.0);
}

fn any_value() -> impl proptest::strategy::Strategy<Value = f64> {
    use proptest::prelude::*;
    prop_oneof![
        12 => -4.0..4.0f64,
        1 => proptest::num::f64::ANY,
        1 => Just(f64::NAN),
        1 => Just(1e30),
    ]
}

fn any_range() -> impl proptest::strategy::Strategy<Value = f32> {
    use proptest::prelude::*;
    prop_oneof![
        12 => 0.0..12.0f32,
        1 => proptest::num::f32::ANY,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(-1.0f32),
    ]
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261225),
        ..proptest::prelude::ProptestConfig::with_cases(32)
    })]
    /// Whatever scans arrive (ranges NaN, infinite, negative or huge; a sensor anywhere) and
    /// wherever robot, box and goal are said to be, the planner never panics, and a corridor it
    /// plans has finite points with positive radii.
    #[test]
    fn the_planner_takes_any_scan_and_plans_only_finite_corridors(
        scans in proptest::collection::vec(
            (any_value(), any_value(), any_value(), proptest::collection::vec(any_range(), 0..90)),
            1..4,
        ),
        where_ in (any_value(), any_value(), any_value(), any_value()),
    ) {
        let mut r = push_planner::Replanner::new(PlannerConfig::default(), push_planner::OnNoPath::Drop);
        let (ox, oy, gx, gy) = where_;
        for (sx, sy, heading, ranges) in &scans {
            let rays = push_planner::occupancy::ScanRays {
                origin: [*sx, *sy],
                heading: *heading,
                angle_min: -std::f64::consts::PI,
                angle_increment: std::f64::consts::TAU / ranges.len().max(1) as f64,
                range_min: 0.1,
                range_max: 10.0,
                ranges,
            };
            let footprint = OrientedRect { pose: Pose2::new(ox, oy, 0.0), half_x: 0.25, half_y: 0.25 };
            let out = r.on_scan(&rays, &footprint, [ox - 0.6, oy], Some([gx, gy]));
            if let push_planner::Replan::Planned { field, .. } = out {
                proptest::prop_assert!(!field.points.is_empty());
                for p in &field.points {
                    proptest::prop_assert!(p.x.is_finite() && p.y.is_finite() && p.heading.is_finite());
                    proptest::prop_assert!(p.radius.is_finite() && p.radius > 0.0, "radius {}", p.radius);
                }
                proptest::prop_assert!(field.normalized.iter().all(|v| v.is_finite()));
            }
        }
    }
}
