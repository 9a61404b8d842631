//! MPPI with the shipped ensemble pushes the box in the simulator, in lockstep, in-process.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_controller::controller::plan_in_process;
use push_controller::episode::{EpisodeEnd, EpisodeRules, EpisodeTracker};
use push_controller::{Mppi, MppiConfig};
use push_models::ensemble::load;
use push_models::inference::{Precision, Predictor};
use push_models::world::WorldConfig;
use push_sim::Simulator;

fn push(goal: [f64; 2], seed: u64, steps: usize) -> (Option<EpisodeEnd>, f64, bool) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/trained/sim-box");
    let (ensemble, _) = load(std::path::Path::new(dir)).unwrap_or_else(|e| panic!("{e}"));
    let predictor = Predictor::new(&ensemble, Precision::F32);
    let world = WorldConfig::default_world();
    let substeps = world.physics.substeps as usize;
    let mut sim = Simulator::new(world.clone(), seed);
    let mut mppi = Mppi::new(
        MppiConfig {
            seed,
            ..MppiConfig::default()
        },
        world.robot.limits,
        push_models::world::PushGeometry::default(),
    );
    let mut tracker = EpisodeTracker::new(EpisodeRules::default());
    let mut lost = false;
    for _ in 0..steps {
        let s = sim.snapshot();
        let d = (s.object.pose.x - goal[0]).hypot(s.object.pose.y - goal[1]);
        if let Some(end) = tracker.observe(d, s.time) {
            return (Some(end), d, lost);
        }
        let (report, _) =
            plan_in_process(&mut mppi, &predictor, &s.robot, &s.object, goal, substeps);
        let events = sim.step(report.command);
        lost |= events
            .iter()
            .any(|e| matches!(e, push_sim::physics::SimEvent::ContactLost { .. }));
    }
    let s = sim.snapshot();
    (
        None,
        (s.object.pose.x - goal[0]).hypot(s.object.pose.y - goal[1]),
        lost,
    )
}

#[test]
fn closed_loop_push_reaches_a_short_goal() {
    let (end, d, lost) = push([1.5, 0.3], 7, 200);
    assert!(
        matches!(end, Some(EpisodeEnd::Reached) | Some(EpisodeEnd::Stalled)),
        "end {end:?}, distance {d}"
    );
    assert!(d < 0.1, "final distance {d}");
    assert!(!lost, "contact was lost");
}
