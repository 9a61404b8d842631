//! Batched rollouts through the ensemble (Sec 4.1.1): K control sequences of T steps from one
//! start state; the robot is propagated with the kinematics (Eq 3.1, RK4, the simulator's substeps
//! and limits), the object with the ensemble mean (Eq 3.13–3.15), the variance of each step's
//! prediction is reported beside it. The model server and in-process controllers call the same code.

use crate::dataset::{delta_from_output, input_features_with, INPUT_DIM, OUTPUT_DIM};
use crate::frames::{apply_world_delta, object_delta_to_world_with, Heading};
use crate::inference::{Predictor, PredictorScratch};
use crate::kinematics::{step_robots_period, RobotLimits};
use crate::types::{ObjectState, RobotState, UnicycleCommand};
use rayon::prelude::*;
use std::cell::Cell;

/// Shape and physics of a rollout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutSpec {
    /// Samples K.
    pub samples: usize,
    /// Horizon T.
    pub horizon: usize,
    /// Control period, s.
    pub dt: f64,
    /// Kinematic substeps per control period (the simulator's 12).
    pub substeps: usize,
    /// Robot limits.
    pub limits: RobotLimits,
}

/// Smallest number of rows per parallel chunk.
const MIN_CHUNK: usize = 32;

/// Samples per parallel chunk of a rollout of `samples` (an even split over the worker threads,
/// at least [`MIN_CHUNK`]).
pub fn chunk_rows(samples: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    samples.div_ceil(threads).max(MIN_CHUNK)
}

/// Rollout result, each K × T × 3 row-major [k][t][x, y, θ] (state after step t).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RolloutOutput {
    /// Object mean poses.
    pub object_mean: Vec<f32>,
    /// Variance of each step's predicted (x, y, θ) change, world axes.
    pub object_var: Vec<f32>,
    /// Robot poses.
    pub robot: Vec<f32>,
}

/// Variances the rollout reports: those of the (x, y, θ) change.
const VAR_DIMS: usize = 3;

/// One chunk's working buffers, kept per worker thread from one rollout to the next: a cycle
/// allocated them afresh (and the allocator mapped the larger ones afresh, page by page).
#[derive(Default)]
struct ChunkScratch {
    robots: Vec<RobotState>,
    objects: Vec<ObjectState>,
    inputs: Vec<f32>,
    mean: Vec<f32>,
    var: Vec<f32>,
    predictor: PredictorScratch,
    commands: Vec<UnicycleCommand>,
    headings: Vec<Heading>,
}

thread_local! {
    static SCRATCH: Cell<ChunkScratch> = Cell::new(ChunkScratch::default());
}

/// One chunk's part of the K × T × 3 output arrays.
struct ChunkOut<'a> {
    object_mean: &'a mut [f32],
    object_var: &'a mut [f32],
    robot: &'a mut [f32],
}

#[allow(clippy::too_many_arguments)]
fn rollout_chunk(
    predictor: &Predictor,
    robot0: &RobotState,
    object0: &ObjectState,
    controls: &[f32],
    spec: &RolloutSpec,
    k: usize,
    s: &mut ChunkScratch,
    out: ChunkOut<'_>,
) {
    let t_len = spec.horizon;
    s.robots.clear();
    s.robots.resize(k, *robot0);
    s.objects.clear();
    s.objects.resize(k, *object0);
    s.inputs.resize(k * INPUT_DIM, 0.0);
    s.commands.resize(k, UnicycleCommand::STOP);
    // The object's heading at the step's start: the features rotate by it, and so do the world
    // update and the variance after the prediction (one sine and cosine a sample-step, not seven).
    s.headings.resize(k, Heading::of(0.0));
    let ChunkScratch {
        robots,
        objects,
        inputs,
        mean,
        var,
        predictor: buf,
        commands,
        headings,
    } = s;
    for t in 0..t_len {
        for i in 0..k {
            let c = &controls[(i * t_len + t) * 2..(i * t_len + t) * 2 + 2];
            commands[i] = spec
                .limits
                .clamp_command(UnicycleCommand::new(c[0] as f64, c[1] as f64));
            headings[i] = Heading::of(objects[i].pose.theta);
            inputs[i * INPUT_DIM..(i + 1) * INPUT_DIM].copy_from_slice(&input_features_with(
                &robots[i],
                &objects[i],
                &commands[i],
                Heading::of(robots[i].pose.theta),
                headings[i],
            ));
        }
        predictor.predict_batch(inputs, k, VAR_DIMS, buf, mean, var);
        step_robots_period(robots, commands, &spec.limits, spec.dt, spec.substeps);
        for i in 0..k {
            let h = headings[i];
            let d = object_delta_to_world_with(
                &delta_from_output(&mean[i * OUTPUT_DIM..(i + 1) * OUTPUT_DIM]),
                h,
            );
            objects[i] = apply_world_delta(&objects[i], &d);
            let o = (i * t_len + t) * 3;
            let v = &var[i * VAR_DIMS..];
            let (s, c2) = (h.sin, h.cos);
            out.object_mean[o] = objects[i].pose.x as f32;
            out.object_mean[o + 1] = objects[i].pose.y as f32;
            out.object_mean[o + 2] = objects[i].pose.theta as f32;
            out.object_var[o] = (c2 * c2) as f32 * v[0] + (s * s) as f32 * v[1];
            out.object_var[o + 1] = (s * s) as f32 * v[0] + (c2 * c2) as f32 * v[1];
            out.object_var[o + 2] = v[2];
            out.robot[o] = robots[i].pose.x as f32;
            out.robot[o + 1] = robots[i].pose.y as f32;
            out.robot[o + 2] = robots[i].pose.theta as f32;
        }
    }
}

/// Rolls out `spec.samples` control sequences (`controls`: K × T × 2 [v, ω]) from the start state,
/// split evenly over the worker threads, each chunk writing its rows of the output in place.
/// Each sample's result depends only on its own controls (every row of a batched product is
/// computed the same way), so the split does not change it.
pub fn rollout(
    predictor: &Predictor,
    robot0: &RobotState,
    object0: &ObjectState,
    controls: &[f32],
    spec: &RolloutSpec,
) -> RolloutOutput {
    let len = spec.samples * spec.horizon * 3;
    let mut out = RolloutOutput {
        object_mean: vec![0.0; len],
        object_var: vec![0.0; len],
        robot: vec![0.0; len],
    };
    if len == 0 {
        return out;
    }
    let per_sample = spec.horizon * 2;
    let chunk = chunk_rows(spec.samples);
    let per_out = chunk * spec.horizon * 3;
    controls[..spec.samples * per_sample]
        .par_chunks(chunk * per_sample)
        .zip(out.object_mean.par_chunks_mut(per_out))
        .zip(out.object_var.par_chunks_mut(per_out))
        .zip(out.robot.par_chunks_mut(per_out))
        .for_each(|(((c, object_mean), object_var), robot)| {
            let part = ChunkOut {
                object_mean,
                object_var,
                robot,
            };
            let k = c.len() / per_sample;
            SCRATCH.with(|cell| {
                // Taken out while in use (a nested call on this thread would find fresh ones).
                let mut s = cell.take();
                rollout_chunk(predictor, robot0, object0, c, spec, k, &mut s, part);
                cell.replace(s);
            });
        });
    out
}

/// Runs one rollout of `spec`'s size (zero controls, from rest) and drops it, so that the
/// workers' buffers and the kernels' pages are in place before the first control cycle: a
/// service's first cycle otherwise pays for their first touch inside its deadline.
pub fn warm_up(predictor: &Predictor, spec: &RolloutSpec) {
    let controls = vec![0.0f32; spec.samples * spec.horizon * 2];
    let out = rollout(
        predictor,
        &RobotState::default(),
        &ObjectState::default(),
        &controls,
        spec,
    );
    drop(out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::{Dense, Member, Normalizer};
    use crate::types::Pose2;

    fn tiny_predictor() -> Predictor {
        let layer = |i: usize, o: usize, s: f32| Dense {
            inputs: i,
            outputs: o,
            weight: (0..i * o)
                .map(|k| ((k * 37 % 11) as f32 - 5.0) * s)
                .collect(),
            bias: vec![0.01; o],
        };
        let member = Member {
            layers: vec![layer(INPUT_DIM, 16, 0.05), layer(16, 2 * OUTPUT_DIM, 0.02)],
            max_logvar: vec![0.5; OUTPUT_DIM],
            min_logvar: vec![-10.0; OUTPUT_DIM],
        };
        let norm = |d: usize| Normalizer {
            mean: vec![0.0; d],
            std: vec![1.0; d],
        };
        let e = crate::ensemble::Ensemble {
            members: vec![member.clone(), member],
            input_norm: norm(INPUT_DIM),
            output_norm: Normalizer {
                mean: vec![0.0; OUTPUT_DIM],
                std: vec![0.01; OUTPUT_DIM],
            },
        };
        Predictor::new(&e, crate::inference::Precision::F32)
    }

    /// The robot at the box's face, moving, and the box at rest at the origin.
    fn pushing_start() -> (RobotState, ObjectState) {
        let robot = RobotState {
            pose: Pose2::new(-0.655, 0.0, 0.0),
            v: 0.1,
            omega: 0.0,
        };
        (robot, ObjectState::at_rest(Pose2::new(0.0, 0.0, 0.0)))
    }

    /// K samples of T steps at the simulator's 0.1 s and 12 substeps.
    fn spec_of(samples: usize, horizon: usize) -> RolloutSpec {
        RolloutSpec {
            samples,
            horizon,
            dt: 0.1,
            substeps: 12,
            limits: RobotLimits::default(),
        }
    }

    #[test]
    fn a_warm_up_changes_no_later_rollout() {
        let e = tiny_predictor();
        let (robot, object) = pushing_start();
        let spec = spec_of(96, 6);
        let controls: Vec<f32> = (0..96 * 6)
            .flat_map(|i| [0.3f32, ((i % 7) as f32 - 3.0) * 0.1])
            .collect();
        let before = rollout(&e, &robot, &object, &controls, &spec);
        // Larger than the rollouts after it: the buffers it leaves are bigger than they need.
        warm_up(
            &e,
            &RolloutSpec {
                samples: 512,
                horizon: 40,
                ..spec
            },
        );
        let after = rollout(&e, &robot, &object, &controls, &spec);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&before.object_mean), bits(&after.object_mean));
        assert_eq!(bits(&before.object_var), bits(&after.object_var));
        assert_eq!(bits(&before.robot), bits(&after.robot));
    }

    #[test]
    fn a_sample_does_not_depend_on_the_batch_it_is_in() {
        let e = tiny_predictor();
        let (robot, object) = pushing_start();
        let (k, t) = (200, 5);
        let controls: Vec<f32> = (0..k * t)
            .flat_map(|i| [0.05 + (i % 13) as f32 * 0.03, ((i % 5) as f32 - 2.0) * 0.1])
            .collect();
        let spec = spec_of(k, t);
        let all = rollout(&e, &robot, &object, &controls, &spec);
        for i in [0, 57, 199] {
            let one = rollout(
                &e,
                &robot,
                &object,
                &controls[i * t * 2..(i + 1) * t * 2],
                &RolloutSpec { samples: 1, ..spec },
            );
            assert_eq!(
                &all.object_mean[i * t * 3..(i + 1) * t * 3],
                &one.object_mean[..],
                "sample {i}"
            );
            assert_eq!(&all.robot[i * t * 3..(i + 1) * t * 3], &one.robot[..]);
        }
    }
}
