//! Open-loop replays of recorded start states and commands in the simulator: the analytical
//! baseline (the quasi-static model with nominal parameters) and the prediction floor (the spread
//! of outcomes under freshly drawn hidden parameters: the error of a perfect mean predictor).

use crate::Simulator;
use push_models::dataset::Sample;
use push_models::world::WorldConfig;
use push_models::{Pose2, UnicycleCommand};

/// Object poses after each command, replayed from `start` in a simulator with episode seed `seed`.
pub fn replay(
    world: &WorldConfig,
    seed: u64,
    start: &Sample,
    commands: &[UnicycleCommand],
) -> Vec<Pose2> {
    let mut sim = Simulator::new(world.clone(), seed);
    sim.reset_to_state(seed, start.robot, start.object.pose);
    commands
        .iter()
        .map(|c| {
            sim.step(*c);
            sim.snapshot().object.pose
        })
        .collect()
}

/// The analytical model as a predictor: the simulator with the world's nominal parameters.
pub fn analytical_predictor(
    world: &WorldConfig,
) -> impl FnMut(&Sample, &[UnicycleCommand]) -> Vec<Pose2> {
    let nominal = world.clone().nominal();
    move |start, commands| replay(&nominal, 0, start, commands)
}

/// Mean distance (m) and mean absolute angle difference (rad) of `draws` replays under fresh
/// parameters from their mean, per step.
pub fn floor_spread(
    world: &WorldConfig,
    draws: usize,
    seed: u64,
    start: &Sample,
    commands: &[UnicycleCommand],
) -> Vec<(f64, f64)> {
    let outcomes: Vec<Vec<Pose2>> = (0..draws)
        .map(|d| replay(world, seed.wrapping_add(d as u64 * 7919), start, commands))
        .collect();
    (0..commands.len())
        .map(|j| {
            let n = draws as f64;
            let (mx, my) = outcomes
                .iter()
                .fold((0.0, 0.0), |a, o| (a.0 + o[j].x / n, a.1 + o[j].y / n));
            let (ms, mc) = outcomes.iter().fold((0.0, 0.0), |a, o| {
                (a.0 + o[j].theta.sin() / n, a.1 + o[j].theta.cos() / n)
            });
            let mt = ms.atan2(mc);
            let pos = outcomes
                .iter()
                .map(|o| (o[j].x - mx).hypot(o[j].y - my))
                .sum::<f64>()
                / n;
            let ang = outcomes
                .iter()
                .map(|o| push_models::wrap_angle(o[j].theta - mt).abs())
                .sum::<f64>()
                / n;
            (pos, ang)
        })
        .collect()
}
