//! Open-loop multi-step error of a predictor on held-out trajectories (Figure 5.1): from every
//! start sample, predict the object's pose for up to `horizon` steps under the recorded commands
//! and compare with the recorded poses.

use crate::dataset::{angle_error, Sample, Trajectory};
use crate::inference::Predictor;
use crate::kinematics::RobotLimits;
use crate::rollout::{rollout, RolloutSpec};
use crate::types::{Pose2, UnicycleCommand};
use serde::{Deserialize, Serialize};

/// Mean error after `step` steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepError {
    /// Steps ahead.
    pub step: usize,
    /// Mean position error, mm.
    pub position_error_mm: f64,
    /// Mean angle error, degrees.
    pub angle_error_deg: f64,
    /// Windows averaged.
    pub count: usize,
}

/// Calls `f(start, commands, after)` for every window of the segments: each start sample, the
/// recorded commands of up to `horizon` steps from it, and the samples those commands led to.
fn for_each_window(
    segments: &[Trajectory],
    horizon: usize,
    mut f: impl FnMut(&Sample, &[UnicycleCommand], &[Sample]),
) {
    for seg in segments {
        let n = seg.samples.len();
        for start in 0..n.saturating_sub(1) {
            let steps = horizon.min(n - 1 - start);
            let commands: Vec<UnicycleCommand> = seg.samples[start..start + steps]
                .iter()
                .map(|s| s.command)
                .collect();
            f(
                &seg.samples[start],
                &commands,
                &seg.samples[start + 1..start + 1 + steps],
            );
        }
    }
}

/// Errors per step of `predict(start, commands) -> poses after each command`.
pub fn open_loop_errors(
    segments: &[Trajectory],
    horizon: usize,
    mut predict: impl FnMut(&Sample, &[UnicycleCommand]) -> Vec<Pose2>,
) -> Vec<StepError> {
    let mut sum_pos = vec![0.0; horizon];
    let mut sum_ang = vec![0.0; horizon];
    let mut count = vec![0usize; horizon];
    for_each_window(segments, horizon, |start, commands, after| {
        let poses = predict(start, commands);
        for (j, (p, truth)) in poses.iter().zip(after).enumerate() {
            let truth = truth.object.pose;
            sum_pos[j] += p.distance(&truth) * 1e3;
            sum_ang[j] += angle_error(p.theta, truth.theta).to_degrees();
            count[j] += 1;
        }
    });
    (0..horizon)
        .map(|j| StepError {
            step: j + 1,
            position_error_mm: sum_pos[j] / count[j].max(1) as f64,
            angle_error_deg: sum_ang[j] / count[j].max(1) as f64,
            count: count[j],
        })
        .collect()
}

/// How far apart two predictors' object positions are, per step ahead.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepGap {
    /// Steps ahead.
    pub step: usize,
    /// Mean distance, mm.
    pub mean_mm: f64,
    /// Largest distance, mm.
    pub max_mm: f64,
    /// Windows compared.
    pub count: usize,
}

/// The gap between predictors `a` and `b` on the windows of [`open_loop_errors`] (every start
/// sample, the recorded commands): e.g. a reduced-precision network against f32.
pub fn open_loop_gap(
    segments: &[Trajectory],
    horizon: usize,
    mut a: impl FnMut(&Sample, &[UnicycleCommand]) -> Vec<Pose2>,
    mut b: impl FnMut(&Sample, &[UnicycleCommand]) -> Vec<Pose2>,
) -> Vec<StepGap> {
    let mut sum = vec![0.0; horizon];
    let mut max = vec![0.0f64; horizon];
    let mut count = vec![0usize; horizon];
    for_each_window(segments, horizon, |start, commands, _| {
        let (pa, pb) = (a(start, commands), b(start, commands));
        for (j, (x, y)) in pa.iter().zip(&pb).take(commands.len()).enumerate() {
            let d = x.distance(y) * 1e3;
            sum[j] += d;
            max[j] = max[j].max(d);
            count[j] += 1;
        }
    });
    (0..horizon)
        .map(|j| StepGap {
            step: j + 1,
            mean_mm: sum[j] / count[j].max(1) as f64,
            max_mm: max[j],
            count: count[j],
        })
        .collect()
}

/// The ensemble as an open-loop predictor: robot by kinematics, object by the ensemble mean.
pub fn ensemble_predictor<'a>(
    predictor: &'a Predictor,
    dt: f64,
    substeps: usize,
    limits: RobotLimits,
) -> impl FnMut(&Sample, &[UnicycleCommand]) -> Vec<Pose2> + 'a {
    move |start, commands| {
        let spec = RolloutSpec {
            samples: 1,
            horizon: commands.len(),
            dt,
            substeps,
            limits,
        };
        let controls: Vec<f32> = commands
            .iter()
            .flat_map(|c| [c.v as f32, c.omega as f32])
            .collect();
        let out = rollout(predictor, &start.robot, &start.object, &controls, &spec);
        out.object_mean
            .chunks_exact(3)
            .map(|p| Pose2::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect()
    }
}
