//! One MPPI cycle's rollouts scored: the cost of every sample (the running terms of Eq 4.8 summed
//! over the horizon plus the terminal cost of Eq 4.15), the statistics of each term over the
//! samples, the lowest-cost sample, and the trajectories of the few samples the diagnostics show.
//! A controller scores its own rollouts with it, and a model server scores the rollouts it computed
//! for a controller with the same code, so that only K costs cross the network instead of K × T
//! poses and variances.

use crate::corridor::CorridorField;
use crate::costs::{
    running_terms, terminal_cost, CostContext, CostWeights, Goal, PushGeometry, StepState, RUNNING,
    TERMS,
};
use crate::rollout::RolloutOutput;
use crate::types::{ObjectState, Pose2};
use rayon::prelude::*;
use std::sync::Arc;

/// What the costs of a cycle are measured against besides its rollouts.
#[derive(Debug, Clone)]
pub struct ScoringContext {
    /// Weights and settings of the terms.
    pub weights: CostWeights,
    /// The robot's and the box's footprints and the bumper.
    pub geometry: PushGeometry,
    /// The object's goal.
    pub goal: [f64; 2],
    /// The pushing corridor (clutter, Eq 4.16–4.18); `None`: open space.
    pub corridor: Option<Arc<CorridorField>>,
}

/// Per-term statistics of one cycle (mean / min / max over samples, and on the chosen sequence).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TermStats {
    /// Term name ([`TERMS`]).
    pub name: &'static str,
    /// Mean over samples.
    pub mean: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Value on the lowest-cost sample.
    pub best: f64,
}

/// One sample's predicted trajectory (the poses after each step).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SampleTrajectory {
    /// The sample's index in the cycle.
    pub index: usize,
    /// Its cost.
    pub cost: f64,
    /// Robot poses.
    pub robot: Vec<Pose2>,
    /// Object mean poses.
    pub object: Vec<Pose2>,
}

/// A cycle's rollouts scored.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scores {
    /// Cost of each sample (K).
    pub costs: Vec<f64>,
    /// Per-term statistics: the running terms, then the terminal term ([`TERMS`] order).
    pub terms: Vec<TermStats>,
    /// Index of the lowest-cost sample.
    pub best: usize,
    /// Samples 0, stride, 2 stride, … and the lowest-cost sample last (what the diagnostics
    /// show).
    pub trajectories: Vec<SampleTrajectory>,
}

impl Scores {
    /// The lowest sample cost.
    pub fn min_cost(&self) -> f64 {
        self.costs.get(self.best).copied().unwrap_or(f64::INFINITY)
    }
}

/// The samples whose trajectories a cycle reports: every `stride`-th of `k`, then `best`.
pub fn shown_samples(k: usize, stride: usize, best: usize) -> Vec<usize> {
    (0..k)
        .step_by(stride.max(1))
        .chain(std::iter::once(best))
        .collect()
}

/// Sample `i`'s trajectory out of K × T × 3 rollout arrays, with its cost.
pub fn sample_trajectory(
    rollout: &RolloutOutput,
    t: usize,
    i: usize,
    cost: f64,
) -> SampleTrajectory {
    let poses = |v: &[f32]| -> Vec<Pose2> {
        v[i * t * 3..(i + 1) * t * 3]
            .chunks_exact(3)
            .map(|p| Pose2::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect()
    };
    SampleTrajectory {
        index: i,
        cost,
        robot: poses(&rollout.robot),
        object: poses(&rollout.object_mean),
    }
}

/// Scores the first `k` samples of a cycle that started with the object at `start`: `controls`
/// (K × T × 2) rolled out into `rollout` (K × T × 3 arrays). Each sample's cost is its running
/// terms summed over the T steps (Eq 4.8; the variance term reads the (x, y) variance of each
/// step's change, Eq 3.5) plus the terminal cost of its last object pose (Eq 4.15).
pub fn score_rollouts(
    context: &ScoringContext,
    start: &ObjectState,
    controls: &[f32],
    rollout: &RolloutOutput,
    k: usize,
    t: usize,
    stride: usize,
) -> Scores {
    let w = context.weights;
    let goal = match context.corridor.as_deref() {
        Some(f) => Goal::Corridor(context.goal, f),
        None => Goal::Open(context.goal),
    };
    let aim = goal.aim(
        [start.pose.x, start.pose.y],
        w.corridor_lookahead,
        w.corridor_lookahead_radii,
    );
    let start_bearing = (aim[1] - start.pose.y).atan2(aim[0] - start.pose.x);
    let cost_context = CostContext {
        weights: &w,
        geometry: &context.geometry,
        goal: &goal,
    };
    // Samples are scored in parallel; each sample's sum runs in step order, so the result does
    // not depend on the thread split.
    let terms: Vec<[f64; RUNNING + 1]> = (0..k)
        .into_par_iter()
        .with_min_len(16)
        .map(|i| {
            let mut sum = [0.0; RUNNING + 1];
            let mut prev = [start.pose.x, start.pose.y, start.pose.theta];
            for j in 0..t {
                let o = (i * t + j) * 3;
                let at = |v: &[f32]| [v[o] as f64, v[o + 1] as f64, v[o + 2] as f64];
                let object = at(&rollout.object_mean);
                let s = StepState {
                    robot: at(&rollout.robot),
                    command: [
                        controls[(i * t + j) * 2] as f64,
                        controls[(i * t + j) * 2 + 1] as f64,
                    ],
                    object,
                    object_prev: prev,
                    variance: (rollout.object_var[o] + rollout.object_var[o + 1]) as f64,
                    start_bearing,
                };
                for (acc, v) in sum.iter_mut().zip(running_terms(&cost_context, &s)) {
                    *acc += v;
                }
                prev = object;
            }
            sum[RUNNING] = terminal_cost(&w, prev, &goal);
            sum
        })
        .collect();
    let costs: Vec<f64> = terms.iter().map(|t| t.iter().sum()).collect();
    let best = costs
        .iter()
        .copied()
        .enumerate()
        .fold(
            (0, f64::INFINITY),
            |a, (i, c)| if c < a.1 { (i, c) } else { a },
        )
        .0;
    let stats = (0..=RUNNING)
        .map(|n| {
            let (mut mn, mut mx, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
            for v in terms.iter().map(|t| t[n]) {
                mn = mn.min(v);
                mx = mx.max(v);
                sum += v;
            }
            TermStats {
                name: TERMS[n],
                mean: sum / k.max(1) as f64,
                min: mn,
                max: mx,
                best: terms.get(best).map_or(0.0, |t| t[n]),
            }
        })
        .collect();
    let trajectories = if k == 0 {
        Vec::new()
    } else {
        shown_samples(k, stride, best)
            .into_iter()
            .map(|i| sample_trajectory(rollout, t, i, costs[i]))
            .collect()
    };
    Scores {
        costs,
        terms: stats,
        best,
        trajectories,
    }
}
