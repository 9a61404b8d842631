//! The cost terms of the pushing MPPI (Eq 4.8–4.15, and Eq 4.16–4.18 in clutter), as Nav2's MPPI
//! lists its critics: each term is one row of [`RUNNING_TERMS`] with its name, its weight in
//! [`CostWeights`] and its function, and the per-term statistics, the diagnostics and the eval
//! traces are derived from that table ([`TERMS`]). The robot's and the box's geometry is not a
//! weight: it comes from the world ([`PushGeometry`]).
//!
//! In clutter ([`Goal::Corridor`]) the goal-directed terms measure progress along the pushing
//! corridor instead of in a straight line: the distances of C5, C8 and the running distance are
//! the distance still to go along the path, and C4 points at the intermediate pushing goal. A
//! straight-line distance would reward pushing into the obstacle that stands between box and goal.

use crate::corridor::CorridorField;
pub use crate::world::PushGeometry;
use crate::wrap_angle;
use serde::{Deserialize, Serialize};

/// One predicted step of one sample, as the costs see it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepState {
    /// Robot pose after the step (x, y, θ).
    pub robot: [f64; 3],
    /// Commanded velocities of the step (v, ω).
    pub command: [f64; 2],
    /// Object pose after the step.
    pub object: [f64; 3],
    /// Object pose before the step.
    pub object_prev: [f64; 3],
    /// Predicted variance of the step's (x, y) change, summed.
    pub variance: f64,
    /// Bearing from the object's position at the start of the horizon to the goal (the
    /// intermediate goal in clutter; the same for every step and sample of a cycle, so computed
    /// once per cycle).
    pub start_bearing: f64,
}

/// What the goal-directed terms measure against.
#[derive(Debug, Clone, Copy)]
pub enum Goal<'a> {
    /// Open space: the straight line to the goal.
    Open([f64; 2]),
    /// Clutter: along the pushing corridor to its end (the goal).
    Corridor([f64; 2], &'a CorridorField),
}

impl Goal<'_> {
    /// The final goal.
    pub fn point(&self) -> [f64; 2] {
        match self {
            Goal::Open(g) | Goal::Corridor(g, _) => *g,
        }
    }

    /// Distance of an object position to the goal: straight, or still to go along the corridor.
    pub fn distance(&self, p: [f64; 3]) -> f64 {
        match self {
            Goal::Open(g) => (p[0] - g[0]).hypot(p[1] - g[1]),
            Goal::Corridor(_, f) => f.distance_to_go(p[0], p[1]),
        }
    }

    /// The point C4 steers the object at from `p`: the goal, or the intermediate pushing goal
    /// along the corridor, at most `lookahead` metres and `radii` corridor radii ahead.
    pub fn aim(&self, p: [f64; 2], lookahead: f64, radii: f64) -> [f64; 2] {
        match self {
            Goal::Open(g) => *g,
            Goal::Corridor(_, f) => {
                let local = f
                    .sample(p[0], p[1])
                    .point
                    .and_then(|k| f.points.get(k))
                    .map_or(f64::INFINITY, |q| radii * q.radius);
                f.intermediate_goal(p[0], p[1], lookahead.min(local))
            }
        }
    }
}

/// Weights C1..C11 (Eq 4.9–4.18), the extensions' weights and the settings the terms use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostWeights {
    /// C1: v².
    pub velocity_linear: f64,
    /// C2: ω².
    pub velocity_angular: f64,
    /// C3: ensemble variance.
    pub variance: f64,
    /// C4: object angle to the goal direction.
    pub angle_to_goal: f64,
    /// C4 in clutter, towards the intermediate pushing goal: it has to start the turns the
    /// corridor takes, before the box runs into the obstacle the corridor turns round.
    pub angle_to_goal_corridor: f64,
    /// Extension: within this distance of the goal C4 fades linearly to zero, m (0: never). Close to
    /// the goal the bearing swings with every centimetre of lateral offset, and a full-weight C4
    /// makes the final approach crawl.
    pub angle_fade_radius: f64,
    /// Extension: measure C4 against the bearing from the object's position at the start of the
    /// horizon instead of at each step. Per-step bearings swing as a laterally offset box nears
    /// the goal, and then standing still is cheaper than pushing on.
    pub angle_from_start: bool,
    /// C5: overshoot penalty.
    pub overshoot: f64,
    /// C6: contact point off the bumper.
    pub contact: f64,
    /// C7: robot–object angle beyond the bumper.
    pub bumper_angle: f64,
    /// C7 in clutter. There C4's pull towards the corridor (`angle_to_goal_corridor`) outweighs
    /// C7 in the sharp turns a corridor can start with, and the robot turned in place past the
    /// bumper's edge and lost the box (`dead-end`, seeds 3, 12 and 16 at C7 = 20; reached or
    /// stalled at the goal at 100).
    pub bumper_angle_corridor: f64,
    /// Extension: C7 fires this many degrees inside the bumper's edge (0: at the edge, as in the
    /// thesis; 4 by default). A push that turns the box runs the robot–box angle close to the
    /// edge (obstacles-2's turns round its block came within 2–4° of 35° in lockstep), and in
    /// real time a command takes effect a cycle's time late, so the box left the bumper at
    /// 35.2–35.7° in 4 of 12 real-time runs of Table 5.3; a margin keeps the plans off the edge.
    pub bumper_angle_margin_deg: f64,
    /// C8: terminal distance.
    pub terminal: f64,
    /// Extension (not in the thesis): ‖p_o,t − p_g‖ per step. With only the terminal distance
    /// (Eq 4.15) every sequence that ends at the goal costs the same once the goal is within the
    /// horizon, so the slowest one wins and the final approach crawls; this term prefers arriving
    /// early.
    pub distance: f64,
    /// Extension (not in the thesis): |θ_r − θ_o| per step, a soft version of C7 that keeps the
    /// push direction near the face normal, from where the robot can still steer the box.
    pub alignment: f64,
    /// C9 (Eq 4.17): M(x_r, y_r), the robot's normalised distance from the corridor's path.
    pub corridor_robot: f64,
    /// C10 (Eq 4.17): M(x_o, y_o), the object's.
    pub corridor_object: f64,
    /// C11 (Eq 4.18): |θ_o − θ_path|, the object's heading against the path's.
    pub path_heading: f64,
    /// Extension: the collision check of the robot's and the box's footprints against the
    /// corridor ([`corridor_exit_cost`]). The circles are free space, so a point inside them is
    /// clear; M at the centres alone lets the corners of a turning robot sweep into an obstacle.
    pub corridor_exit: f64,
    /// Arc length from the object's nearest path point to the intermediate pushing goal, m, at
    /// most; see `corridor_lookahead_radii`.
    pub corridor_lookahead: f64,
    /// The lookahead is also at most this many times the corridor's radius at the nearest point:
    /// far ahead in the open, close in a passage, where aiming far cuts the corner.
    pub corridor_lookahead_radii: f64,
    /// The collision check's footprints are grown by this margin, m: the model's error on the
    /// box's rotation over the horizon is a few centimetres at its corners.
    pub corridor_margin: f64,
    /// Radius within which moving away from the goal is overshoot (Eq 4.12: 1 m).
    pub overshoot_radius: f64,
    /// Increase of the distance (per step) below which it is not counted as moving away, m: keeps
    /// the model's small predicted drift of a resting box from firing the penalty.
    pub overshoot_deadband: f64,
    /// Extension for objects that roll ([`separation_cost`]): C_sep when the object runs ahead
    /// of the bumper. 0 for a box, which stops when the robot does.
    pub separation: f64,
    /// How far ahead of Eq 3.16's contact distance the object may be before C_sep applies, m.
    pub separation_margin: f64,
}

impl Default for CostWeights {
    fn default() -> Self {
        CostWeights {
            velocity_linear: 0.1,
            velocity_angular: 0.1,
            variance: 1000.0,
            angle_to_goal: 5.0,
            angle_to_goal_corridor: 8.0,
            angle_fade_radius: 0.6,
            angle_from_start: true,
            overshoot: 5.0,
            contact: 20.0,
            bumper_angle: 20.0,
            bumper_angle_corridor: 100.0,
            bumper_angle_margin_deg: 4.0,
            terminal: 20.0,
            distance: 1.0,
            alignment: 0.0,
            corridor_robot: 5.0,
            corridor_object: 5.0,
            path_heading: 2.0,
            corridor_exit: 100.0,
            corridor_lookahead: 2.0,
            corridor_lookahead_radii: 2.0,
            corridor_margin: 0.1,
            overshoot_radius: 1.0,
            overshoot_deadband: 0.002,
            separation: 0.0,
            separation_margin: 0.03,
        }
    }
}

/// Everything a running term looks at besides the step: the weights, the bodies, the goal.
#[derive(Debug, Clone, Copy)]
pub struct CostContext<'a> {
    /// Weights and settings.
    pub weights: &'a CostWeights,
    /// The robot's and the box's footprints and the bumper.
    pub geometry: &'a PushGeometry,
    /// What the goal-directed terms measure against.
    pub goal: &'a Goal<'a>,
}

/// One running cost term ("critic"): its name in the diagnostics, its weight in the settings,
/// and its cost for one predicted step (the weight applied).
#[derive(Clone, Copy)]
pub struct CostTerm {
    /// Name in the diagnostics and the eval traces.
    pub name: &'static str,
    /// Its weight in [`CostWeights`] (what the diagnostics report beside it).
    pub weight: fn(&CostWeights) -> f64,
    /// Its cost for one step.
    pub cost: fn(&CostContext, &StepState) -> f64,
}

impl std::fmt::Debug for CostTerm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CostTerm")
            .field("name", &self.name)
            .finish()
    }
}

/// The running terms of Eq 4.8 (Eq 4.16 in clutter), in the order they are summed and reported.
/// A new term is one row here and one function below.
pub const RUNNING_TERMS: [CostTerm; 13] = [
    CostTerm {
        name: "velocity",
        weight: |w| w.velocity_linear,
        cost: velocity_cost,
    },
    CostTerm {
        name: "variance",
        weight: |w| w.variance,
        cost: variance_cost,
    },
    CostTerm {
        name: "angle_to_goal",
        weight: |w| w.angle_to_goal,
        cost: angle_to_goal_cost,
    },
    CostTerm {
        name: "overshoot",
        weight: |w| w.overshoot,
        cost: overshoot_cost,
    },
    CostTerm {
        name: "contact",
        weight: |w| w.contact,
        cost: contact_cost,
    },
    CostTerm {
        name: "bumper_angle",
        weight: |w| w.bumper_angle,
        cost: bumper_angle_cost,
    },
    CostTerm {
        name: "distance",
        weight: |w| w.distance,
        cost: distance_cost,
    },
    CostTerm {
        name: "alignment",
        weight: |w| w.alignment,
        cost: alignment_cost,
    },
    CostTerm {
        name: "corridor_robot",
        weight: |w| w.corridor_robot,
        cost: corridor_robot_cost,
    },
    CostTerm {
        name: "corridor_object",
        weight: |w| w.corridor_object,
        cost: corridor_object_cost,
    },
    CostTerm {
        name: "path_heading",
        weight: |w| w.path_heading,
        cost: path_heading_cost,
    },
    CostTerm {
        name: "corridor_exit",
        weight: |w| w.corridor_exit,
        cost: corridor_exit_cost,
    },
    CostTerm {
        name: "separation",
        weight: |w| w.separation,
        cost: separation_cost,
    },
];

/// Number of running terms.
pub const RUNNING: usize = RUNNING_TERMS.len();

/// Name of the terminal term (Eq 4.15), reported after the running terms.
pub const TERMINAL: &str = "terminal";

/// Names of the reported terms: the running terms in [`RUNNING_TERMS`] order, the terminal cost,
/// then the total.
pub const TERMS: [&str; RUNNING + 2] = {
    let mut names = [""; RUNNING + 2];
    let mut i = 0;
    while i < RUNNING {
        names[i] = RUNNING_TERMS[i].name;
        i += 1;
    }
    names[RUNNING] = TERMINAL;
    names[RUNNING + 1] = "total";
    names
};

impl CostWeights {
    /// The weight of a reported term by name ([`TERMS`]; the velocity term reports C1, the
    /// terminal term C8, the total 1).
    pub fn weight_of(&self, term: &str) -> f64 {
        if term == TERMINAL {
            return self.terminal;
        }
        RUNNING_TERMS
            .iter()
            .find(|t| t.name == term)
            .map_or(1.0, |t| (t.weight)(self))
    }
}

/// Eq 4.9: C1 v² + C2 ω².
#[inline]
pub fn velocity_cost(c: &CostContext, s: &StepState) -> f64 {
    let w = c.weights;
    w.velocity_linear * s.command[0].powi(2) + w.velocity_angular * s.command[1].powi(2)
}

/// Eq 4.10: C3 σ̂².
#[inline]
pub fn variance_cost(c: &CostContext, s: &StepState) -> f64 {
    let w = c.weights;
    w.variance * s.variance
}

/// Eq 4.11: C4 |θ_o − atan2(y_g − y_o, x_g − x_o)|, faded near the goal (`angle_fade_radius`);
/// in clutter towards the intermediate pushing goal.
#[inline]
pub fn angle_to_goal_cost(c: &CostContext, s: &StepState) -> f64 {
    let (w, goal) = (c.weights, c.goal);
    let g = goal.point();
    let fade = if w.angle_fade_radius > 0.0 {
        ((g[0] - s.object[0]).hypot(g[1] - s.object[1]) / w.angle_fade_radius).min(1.0)
    } else {
        1.0
    };
    if fade == 0.0 {
        return 0.0;
    }
    let bearing = if w.angle_from_start {
        s.start_bearing
    } else {
        let a = goal.aim(
            [s.object[0], s.object[1]],
            w.corridor_lookahead,
            w.corridor_lookahead_radii,
        );
        (a[1] - s.object[1]).atan2(a[0] - s.object[0])
    };
    let weight = if matches!(goal, Goal::Corridor(..)) {
        w.angle_to_goal_corridor
    } else {
        w.angle_to_goal
    };
    weight * fade * wrap_angle(s.object[2] - bearing).abs()
}

/// Eq 4.12: C5 when the object is within `overshoot_radius` of the goal and moves away from it
/// (by more than the deadband).
#[inline]
pub fn overshoot_cost(c: &CostContext, s: &StepState) -> f64 {
    let (w, goal) = (c.weights, c.goal);
    let d = goal.distance(s.object);
    let d_prev = goal.distance(s.object_prev);
    if d - d_prev > w.overshoot_deadband && d < w.overshoot_radius {
        w.overshoot
    } else {
        0.0
    }
}

/// Eq 4.13: C6 when the object's lateral offset in the robot frame exceeds W_husky / 2.
#[inline]
pub fn contact_cost(c: &CostContext, s: &StepState) -> f64 {
    let (w, g) = (c.weights, c.geometry);
    let (sin, cos) = s.robot[2].sin_cos();
    let lateral = -(s.object[0] - s.robot[0]) * sin + (s.object[1] - s.robot[1]) * cos;
    if lateral.abs() > g.robot_width / 2.0 {
        w.contact
    } else {
        0.0
    }
}

/// Eq 4.14: C7 when |θ_r − θ_o| exceeds the bumper's half angle (in clutter its own weight).
#[inline]
pub fn bumper_angle_cost(c: &CostContext, s: &StepState) -> f64 {
    let (w, g) = (c.weights, c.geometry);
    let limit = (g.bumper_half_angle_deg - w.bumper_angle_margin_deg).to_radians();
    if wrap_angle(s.robot[2] - s.object[2]).abs() <= limit {
        return 0.0;
    }
    if matches!(c.goal, Goal::Corridor(..)) {
        w.bumper_angle_corridor
    } else {
        w.bumper_angle
    }
}

/// Extension for a rolling object: C_sep when the object's centre lies farther ahead of the
/// robot's, along the robot's heading, than Eq 3.16's contact distance L_husky / 2 + W_box / 2
/// plus the margin. A box stops with the robot; a cylinder rolls on when the robot slows, and a
/// controller that does not see that in its rollouts lets it roll off.
#[inline]
pub fn separation_cost(c: &CostContext, s: &StepState) -> f64 {
    let (w, g) = (c.weights, c.geometry);
    if w.separation == 0.0 {
        return 0.0;
    }
    let (sin, cos) = s.robot[2].sin_cos();
    let ahead = (s.object[0] - s.robot[0]) * cos + (s.object[1] - s.robot[1]) * sin;
    if ahead > g.robot_length / 2.0 + g.object_size[0] / 2.0 + w.separation_margin {
        w.separation
    } else {
        0.0
    }
}

/// Extension: C_dist ‖p_o,t − p_g‖ on every step (the running form of Eq 4.15).
#[inline]
pub fn distance_cost(c: &CostContext, s: &StepState) -> f64 {
    let (w, goal) = (c.weights, c.goal);
    w.distance * goal.distance(s.object)
}

/// Extension: C_align |θ_r − θ_o|, the continuous counterpart of Eq 4.14.
#[inline]
pub fn alignment_cost(c: &CostContext, s: &StepState) -> f64 {
    let w = c.weights;
    w.alignment * wrap_angle(s.robot[2] - s.object[2]).abs()
}

/// Eq 4.17, the robot's part of C_grid: C9 M(x_r, y_r) (0 in open space).
#[inline]
pub fn corridor_robot_cost(c: &CostContext, s: &StepState) -> f64 {
    match c.goal {
        Goal::Open(_) => 0.0,
        Goal::Corridor(_, f) => {
            c.weights.corridor_robot * f.sample(s.robot[0], s.robot[1]).normalized
        }
    }
}

/// Eq 4.17, the object's part of C_grid: C10 M(x_o, y_o) (0 in open space).
#[inline]
pub fn corridor_object_cost(c: &CostContext, s: &StepState) -> f64 {
    match c.goal {
        Goal::Open(_) => 0.0,
        Goal::Corridor(_, f) => {
            c.weights.corridor_object * f.sample(s.object[0], s.object[1]).normalized
        }
    }
}

/// Eq 4.18: C_a,grid = C11 |θ_o − θ_path| (0 in open space).
#[inline]
pub fn path_heading_cost(c: &CostContext, s: &StepState) -> f64 {
    let (w, goal) = (c.weights, c.goal);
    match goal {
        Goal::Open(_) => 0.0,
        Goal::Corridor(_, f) => {
            w.path_heading * f.heading_error(s.object[0], s.object[1], s.object[2])
        }
    }
}

/// The points of a rectangle of half extents (hx, hy) the collision check looks at: the corners,
/// the middles of the sides and, on the long sides of the robot, the quarter points.
fn footprint_points(hx: f64, hy: f64) -> [[f64; 2]; 12] {
    let (q, h) = (hx / 2.0, -hx / 2.0);
    [
        [hx, hy],
        [hx, -hy],
        [-hx, hy],
        [-hx, -hy],
        [q, hy],
        [q, -hy],
        [h, hy],
        [h, -hy],
        [-hx, 0.0],
        [hx, 0.0],
        [0.0, hy],
        [0.0, -hy],
    ]
}

/// Whether any of the collision check's points of a body at `pose` with half extents (hx, hy)
/// is `blocked`.
fn footprint_hits(pose: [f64; 3], hx: f64, hy: f64, blocked: impl Fn([f64; 2]) -> bool) -> bool {
    // The points in the world frame, one sine and cosine for all twelve.
    let (sin, cos) = pose[2].sin_cos();
    footprint_points(hx, hy).iter().any(|p| {
        blocked([
            pose[0] + cos * p[0] - sin * p[1],
            pose[1] + sin * p[0] + cos * p[1],
        ])
    })
}

/// Extension: the collision check, C_exit when a point of the robot's or the box's footprint
/// ([`footprint_points`]) comes within `corridor_margin` of an obstacle of the planner's map (its
/// clearance grid). The margin covers the model's error on the box's rotation over the horizon,
/// a few centimetres at its corners. A corridor without clearance falls back to the circles:
/// C_exit when a point of the footprints grown by the margin is outside them (M ≥ 1); the circles
/// are free space, but near a corner they leave out much of it, and a box pushed off the path
/// towards the outside of a turn then finds every move forward "in collision" and stands still.
/// (A graded form of the circle check, by how far points reach past M = 0.85, did worse in
/// environment 1: 4 of 8 runs against 8 of 8.)
#[inline]
pub fn corridor_exit_cost(c: &CostContext, s: &StepState) -> f64 {
    let (w, g, goal) = (c.weights, c.geometry, c.goal);
    let Goal::Corridor(_, f) = goal else {
        return 0.0;
    };
    let m = w.corridor_margin;
    let (rx, ry) = (g.robot_length / 2.0, g.robot_width / 2.0);
    let (ox, oy) = (g.object_size[0] / 2.0, g.object_size[1] / 2.0);
    let collides = if f.clearance.is_empty() {
        let outside = |q: [f64; 2]| f.sample(q[0], q[1]).normalized >= 1.0;
        footprint_hits(s.robot, rx + m, ry + m, outside)
            || footprint_hits(s.object, ox + m, oy + m, outside)
    } else {
        let near_obstacle = |q: [f64; 2]| f.clearance_at(q[0], q[1]).is_some_and(|c| c < m);
        footprint_hits(s.robot, rx, ry, near_obstacle)
            || footprint_hits(s.object, ox, oy, near_obstacle)
    };
    if collides {
        w.corridor_exit
    } else {
        0.0
    }
}

/// Eq 4.15: C8 ‖p_o,T − p_o,g‖ (in clutter the distance still to go along the corridor).
pub fn terminal_cost(w: &CostWeights, object: [f64; 3], goal: &Goal) -> f64 {
    w.terminal * goal.distance(object)
}

/// The running terms of Eq 4.8 (Eq 4.16 in clutter) for one step, in [`RUNNING_TERMS`] order.
pub fn running_terms(c: &CostContext, s: &StepState) -> [f64; RUNNING] {
    RUNNING_TERMS.map(|t| (t.cost)(c, s))
}

#[cfg(test)]
mod tests {
    use super::*;

    // The terms through the table's signature, with the default world's geometry: the tests
    // below call them by weights, step and goal.
    fn ctx<'a>(w: &'a CostWeights, goal: &'a Goal<'a>) -> CostContext<'a> {
        static GEOMETRY: std::sync::LazyLock<PushGeometry> =
            std::sync::LazyLock::new(PushGeometry::default);
        CostContext {
            weights: w,
            geometry: &GEOMETRY,
            goal,
        }
    }
    const NO_GOAL: &Goal = &Goal::Open([0.0, 0.0]);
    fn velocity_cost(w: &CostWeights, s: &StepState) -> f64 {
        super::velocity_cost(&ctx(w, NO_GOAL), s)
    }
    fn variance_cost(w: &CostWeights, s: &StepState) -> f64 {
        super::variance_cost(&ctx(w, NO_GOAL), s)
    }
    fn contact_cost(w: &CostWeights, s: &StepState) -> f64 {
        super::contact_cost(&ctx(w, NO_GOAL), s)
    }
    fn bumper_angle_cost(w: &CostWeights, s: &StepState) -> f64 {
        super::bumper_angle_cost(&ctx(w, NO_GOAL), s)
    }
    fn alignment_cost(w: &CostWeights, s: &StepState) -> f64 {
        super::alignment_cost(&ctx(w, NO_GOAL), s)
    }
    fn angle_to_goal_cost(w: &CostWeights, s: &StepState, goal: &Goal) -> f64 {
        super::angle_to_goal_cost(&ctx(w, goal), s)
    }
    fn overshoot_cost(w: &CostWeights, s: &StepState, goal: &Goal) -> f64 {
        super::overshoot_cost(&ctx(w, goal), s)
    }
    fn distance_cost(w: &CostWeights, s: &StepState, goal: &Goal) -> f64 {
        super::distance_cost(&ctx(w, goal), s)
    }
    fn path_heading_cost(w: &CostWeights, s: &StepState, goal: &Goal) -> f64 {
        super::path_heading_cost(&ctx(w, goal), s)
    }
    fn corridor_exit_cost(w: &CostWeights, s: &StepState, goal: &Goal) -> f64 {
        super::corridor_exit_cost(&ctx(w, goal), s)
    }
    fn corridor_costs(w: &CostWeights, s: &StepState, goal: &Goal) -> [f64; 2] {
        let c = ctx(w, goal);
        [corridor_robot_cost(&c, s), corridor_object_cost(&c, s)]
    }

    #[test]
    fn the_table_names_every_term_once_and_weights_come_from_the_settings() {
        let w = CostWeights::default();
        let mut names: Vec<&str> = TERMS.to_vec();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), TERMS.len(), "duplicate term names: {TERMS:?}");
        assert_eq!(TERMS[RUNNING], TERMINAL);
        assert_eq!(TERMS[RUNNING + 1], "total");
        assert_eq!(w.weight_of("velocity"), w.velocity_linear);
        assert_eq!(w.weight_of("corridor_exit"), w.corridor_exit);
        assert_eq!(w.weight_of("terminal"), w.terminal);
        assert_eq!(w.weight_of("total"), 1.0);
        // A zero weight silences its term: each row's function reads its own weight.
        let step = StepState {
            robot: [0.345, 0.3, 0.6],
            command: [0.3, 0.2],
            object: [1.0, 0.0, 0.0],
            object_prev: [1.01, 0.0, 0.0],
            variance: 1e-3,
            start_bearing: 0.4,
        };
        let goal = Goal::Open([1.5, 0.5]);
        for (n, term) in RUNNING_TERMS.iter().enumerate() {
            let before = (term.cost)(&ctx(&w, &goal), &step);
            if (term.weight)(&w) == 0.0 || before == 0.0 {
                continue;
            }
            let mut zeroed = w;
            match term.name {
                "velocity" => {
                    zeroed.velocity_linear = 0.0;
                    zeroed.velocity_angular = 0.0;
                }
                "variance" => zeroed.variance = 0.0,
                "angle_to_goal" => zeroed.angle_to_goal = 0.0,
                "overshoot" => zeroed.overshoot = 0.0,
                "contact" => zeroed.contact = 0.0,
                "bumper_angle" => zeroed.bumper_angle = 0.0,
                "distance" => zeroed.distance = 0.0,
                other => panic!("term {other} fires in open space"),
            }
            assert_eq!(
                running_terms(&ctx(&zeroed, &goal), &step)[n],
                0.0,
                "{}",
                term.name
            );
        }
    }

    fn state(object: [f64; 3], prev: [f64; 3]) -> StepState {
        StepState {
            robot: [object[0] - 0.655, object[1], object[2]],
            command: [0.3, 0.1],
            object,
            object_prev: prev,
            variance: 1e-4,
            start_bearing: 0.0,
        }
    }

    #[test]
    fn overshoot_only_fires_inside_the_radius_and_moving_away() {
        let w = CostWeights::default();
        let goal = &Goal::Open([3.0, 0.0]);
        assert_eq!(
            overshoot_cost(&w, &state([3.1, 0.0, 0.0], [3.05, 0.0, 0.0]), goal),
            w.overshoot,
            "past the goal, moving away"
        );
        assert_eq!(
            overshoot_cost(&w, &state([2.95, 0.0, 0.0], [2.9, 0.0, 0.0]), goal),
            0.0,
            "approaching"
        );
        assert_eq!(
            overshoot_cost(&w, &state([1.5, 0.0, 0.0], [1.6, 0.0, 0.0]), goal),
            0.0,
            "moving away but outside 1 m"
        );
    }

    #[test]
    fn separation_applies_only_when_the_object_runs_ahead_and_is_weighted() {
        let g = PushGeometry::default();
        let mut w = CostWeights::default();
        let goal = Goal::Open([5.0, 0.0]);
        let at = |ahead: f64| StepState {
            robot: [0.0, 0.0, 0.0],
            object: [ahead, 0.1, 0.0],
            ..StepState::default()
        };
        let c = CostContext {
            weights: &w,
            geometry: &g,
            goal: &goal,
        };
        assert_eq!(separation_cost(&c, &at(1.0)), 0.0, "off by default");
        w.separation = 20.0;
        let c = CostContext {
            weights: &w,
            geometry: &g,
            goal: &goal,
        };
        let touching = g.robot_length / 2.0 + g.object_size[0] / 2.0;
        assert_eq!(separation_cost(&c, &at(touching)), 0.0);
        assert_eq!(
            separation_cost(&c, &at(touching + 0.02)),
            0.0,
            "within the margin"
        );
        assert_eq!(separation_cost(&c, &at(touching + 0.05)), 20.0);
    }

    #[test]
    fn contact_and_bumper_penalties() {
        let w = CostWeights::default();
        let mut s = state([1.0, 0.0, 0.0], [0.99, 0.0, 0.0]);
        assert_eq!(contact_cost(&w, &s), 0.0);
        assert_eq!(bumper_angle_cost(&w, &s), 0.0);
        s.object[1] = 0.4; // 0.4 m to the left of the robot: off the bumper
        assert_eq!(contact_cost(&w, &s), w.contact);
        s.object[2] = 0.7; // 40° between robot and box
        assert_eq!(bumper_angle_cost(&w, &s), w.bumper_angle);
    }

    #[test]
    fn angle_velocity_and_terminal_costs() {
        let w = CostWeights::default();
        let goal = &Goal::Open([3.0, 0.0]);
        let aligned = state([1.0, 0.0, 0.0], [0.99, 0.0, 0.0]);
        assert!(angle_to_goal_cost(&w, &aligned, goal).abs() < 1e-12);
        let turned = state([1.0, 0.0, 0.5], [0.99, 0.0, 0.5]);
        assert!((angle_to_goal_cost(&w, &turned, goal) - 0.5 * w.angle_to_goal).abs() < 1e-12);
        assert!((velocity_cost(&w, &aligned) - (0.1 * 0.09 + 0.1 * 0.01)).abs() < 1e-12);
        assert!((terminal_cost(&w, [2.0, 0.0, 0.0], goal) - w.terminal).abs() < 1e-12);
        assert!((variance_cost(&w, &aligned) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn extension_terms() {
        let goal = &Goal::Open([3.0, 0.0]);
        let w = CostWeights {
            alignment: 2.0,
            ..CostWeights::default()
        };
        let mut s = state([1.0, 0.0, 0.0], [0.99, 0.0, 0.0]);
        assert!(
            (distance_cost(&w, &s, goal) - 2.0 * w.distance).abs() < 1e-12,
            "2 m from the goal"
        );
        assert_eq!(alignment_cost(&w, &s), 0.0, "robot behind the box, aligned");
        s.robot[2] = 0.25;
        assert!((alignment_cost(&w, &s) - 0.5).abs() < 1e-12);
        // C4 from the horizon start: a box that drifted sideways but still points where the goal
        // was from the start costs nothing; per-step bearings would charge it.
        let mut drifted = state([2.0, 0.5, 0.0], [1.99, 0.5, 0.0]);
        drifted.start_bearing = (0.0f64).atan2(3.0 - 1.0); // from (1, 0) to the goal (3, 0)
        let per_step = CostWeights {
            angle_from_start: false,
            angle_fade_radius: 0.0,
            ..CostWeights::default()
        };
        let from_start = CostWeights {
            angle_from_start: true,
            angle_fade_radius: 0.0,
            ..CostWeights::default()
        };
        assert!(angle_to_goal_cost(&per_step, &drifted, goal) > 0.1);
        assert!(angle_to_goal_cost(&from_start, &drifted, goal).abs() < 1e-12);
        // The fade: half the weight at half the fade radius, nothing at the goal.
        let faded = CostWeights {
            angle_from_start: false,
            angle_fade_radius: 0.6,
            ..CostWeights::default()
        };
        let near = state([2.7, 0.0, 0.5], [2.69, 0.0, 0.5]);
        assert!(
            (angle_to_goal_cost(&faded, &near, goal) - 0.5 * faded.angle_to_goal * 0.5).abs()
                < 1e-9
        );
        assert_eq!(
            angle_to_goal_cost(&faded, &state([3.0, 0.0, 0.5], [3.0, 0.0, 0.5]), goal),
            0.0
        );
        assert_eq!(w.weight_of("distance"), w.distance);
    }

    /// A straight corridor along y = 0 from x = 0 to x = 6, radius 1 m.
    fn straight_corridor() -> CorridorField {
        let g = crate::grid::GridGeometry {
            resolution: 0.05,
            width: 200,
            height: 100,
            origin: [-1.0, -2.5],
        };
        let mut points = crate::corridor::resample_path(&[[0.0, 0.0], [6.0, 0.0]], 0.1);
        points.iter_mut().for_each(|p| p.radius = 1.0);
        CorridorField::new(g, points, 2.0)
    }

    #[test]
    fn corridor_terms_of_eq_4_17_and_4_18_and_the_collision_check() {
        let f = straight_corridor();
        let w = CostWeights::default();
        let goal = Goal::Corridor([6.0, 0.0], &f);
        // Robot behind the box, both on the path, aligned with it: no corridor cost.
        let on = state([2.0, 0.0, 0.0], [1.99, 0.0, 0.0]);
        let [r, o] = corridor_costs(&w, &on, &goal);
        assert!(
            r < 0.1 * w.corridor_robot && o < 0.1 * w.corridor_object,
            "{r} {o}"
        );
        assert!(path_heading_cost(&w, &on, &goal) < 1e-9);
        assert_eq!(corridor_exit_cost(&w, &on, &goal), 0.0);
        // Half a radius to the side: M = 0.5 for the object.
        let side = state([2.0, 0.5, 0.0], [1.99, 0.5, 0.0]);
        assert!(
            (corridor_costs(&w, &side, &goal)[1] - 0.5 * w.corridor_object).abs()
                < 0.05 * w.corridor_object
        );
        // Turned 0.3 rad against the path: C11 · 0.3.
        let turned = state([2.0, 0.0, 0.3], [1.99, 0.0, 0.3]);
        assert!((path_heading_cost(&w, &turned, &goal) - 0.3 * w.path_heading).abs() < 1e-9);
        // The box centre inside, its corner outside the 1 m circles: the check fires.
        let edge = state([2.0, 0.8, 0.0], [1.99, 0.8, 0.0]);
        assert_eq!(corridor_exit_cost(&w, &edge, &goal), w.corridor_exit);
        // C7 in a corridor has its own weight: 40° between robot and box.
        let mut askew = on;
        askew.robot[2] = 0.7;
        assert_eq!(
            super::bumper_angle_cost(&ctx(&w, &goal), &askew),
            w.bumper_angle_corridor
        );
        assert_eq!(bumper_angle_cost(&w, &askew), w.bumper_angle, "open space");
        assert!(w.bumper_angle_corridor > w.bumper_angle);
        // 33° is inside the 35° edge: the thesis's C7 (no margin) is 0 there; with the default
        // 4° margin C7 fires there, and not at 30°.
        let mut near = on;
        near.robot[2] = 33f64.to_radians();
        let thesis = CostWeights {
            bumper_angle_margin_deg: 0.0,
            ..w
        };
        assert_eq!(bumper_angle_cost(&thesis, &near), 0.0);
        assert_eq!(w.bumper_angle_margin_deg, 4.0);
        assert_eq!(bumper_angle_cost(&w, &near), w.bumper_angle);
        near.robot[2] = -(30f64.to_radians());
        assert_eq!(bumper_angle_cost(&w, &near), 0.0);
        // Distances run along the corridor: 4 m still to go from x = 2.
        assert!((goal.distance([2.0, 0.0, 0.0]) - 4.0).abs() < 0.06);
        assert!(
            (terminal_cost(&w, [2.0, 0.0, 0.0], &goal) - 4.0 * w.terminal).abs()
                < 0.06 * w.terminal
        );
        // With the planner's clearance the check looks at the obstacles instead of the circles: a
        // wall at y = 1.3 (clearance 1.3 − y), so the box 0.8 m to the side is clear of it, and
        // the box at 1.05 m is not (its side comes within 0.01 m of the wall).
        let g = f.geometry;
        let clearance: Vec<f32> = (0..g.len())
            .map(|c| (1.3 - g.center(g.coords(c).0, g.coords(c).1)[1]).max(0.0) as f32)
            .collect();
        let walled = straight_corridor()
            .with_clearance(clearance)
            .expect("the grid's size");
        let goal_walled = Goal::Corridor([6.0, 0.0], &walled);
        assert_eq!(
            corridor_exit_cost(&w, &edge, &goal_walled),
            0.0,
            "the box's corner outside the circles, but 0.26 m from the wall"
        );
        let near_wall = state([2.0, 1.05, 0.0], [1.99, 1.05, 0.0]);
        assert_eq!(
            corridor_exit_cost(&w, &near_wall, &goal_walled),
            w.corridor_exit
        );
        // In open space the clutter terms are zero.
        let open = Goal::Open([6.0, 0.0]);
        assert_eq!(corridor_costs(&w, &edge, &open), [0.0, 0.0]);
        assert_eq!(corridor_exit_cost(&w, &edge, &open), 0.0);
        assert_eq!(path_heading_cost(&w, &turned, &open), 0.0);
    }
}
