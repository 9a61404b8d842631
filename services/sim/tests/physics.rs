//! Behaviour of the simulator's physics (issue: foundation, "Tests that must exist: Physics").

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_models::world::WorldConfig;
use push_models::{Pose2, UnicycleCommand};
use push_sim::clock::RealtimeDriver;
use push_sim::physics::{robot_pose_in_contact, ContactStatus, SimEvent};
use push_sim::Simulator;

fn nominal() -> WorldConfig {
    WorldConfig::default_world().nominal()
}

fn sim_with(
    world: WorldConfig,
    seed: u64,
    object: Pose2,
    y_offset: f64,
    robot_theta: f64,
) -> Simulator {
    let robot = robot_pose_in_contact(&world, object, y_offset, robot_theta);
    let mut sim = Simulator::new(world, seed);
    sim.reset(seed, Some((robot, object)));
    sim
}

#[test]
fn centred_face_push_translates_straight() {
    let mut sim = sim_with(nominal(), 1, Pose2::new(0.0, 0.0, 0.0), 0.0, 0.0);
    assert_eq!(sim.snapshot().status, ContactStatus::OnBumper);
    let mut steps = 0;
    while sim.snapshot().object.pose.x < 3.0 {
        sim.step(UnicycleCommand::new(0.3, 0.0));
        let s = sim.snapshot();
        assert!(
            s.object.omega.abs() < 1e-6,
            "ω = {} at step {steps}",
            s.object.omega
        );
        assert!(
            s.object.pose.y.abs() < 1e-3,
            "lateral drift {} at step {steps}",
            s.object.pose.y
        );
        assert_eq!(s.status, ContactStatus::OnBumper);
        steps += 1;
        assert!(steps < 200, "box did not reach 3 m");
    }
    assert!(sim.snapshot().object.pose.theta.abs() < 1e-9);
}

/// Mason's voting theorem: the two friction-cone edges and the push direction each vote with the
/// sign of their moment about the centre of friction; when the edges agree they decide, otherwise
/// the push direction does.
fn voting_theorem_sign(r: (f64, f64), mu: f64, push_dir: (f64, f64)) -> f64 {
    let moment = |f: (f64, f64)| r.0 * f.1 - r.1 * f.0;
    let (l, rr) = (moment((1.0, mu)).signum(), moment((1.0, -mu)).signum());
    if l == rr {
        l
    } else {
        moment(push_dir).signum()
    }
}

#[test]
fn off_centre_pushes_rotate_as_the_voting_theorem_says() {
    let world = nominal();
    let mu = world.variability.contact_friction[0];
    let hx = world.object.half_x();
    let mut checked = 0;
    for &y in &[-0.2, -0.12, -0.05, 0.05, 0.12, 0.2] {
        for &deg in &[-25.0_f64, -10.0, 0.0, 10.0, 25.0] {
            let phi = deg.to_radians();
            let mut sim = sim_with(world.clone(), 3, Pose2::new(0.0, 0.0, 0.0), y, phi);
            // Drive straight (ω = 0) at heading φ: the contact point moves along (cos φ, sin φ).
            for _ in 0..3 {
                sim.step(UnicycleCommand::new(0.2, 0.0));
            }
            let s = sim.snapshot();
            let expected = voting_theorem_sign((-hx, y), mu, (phi.cos(), phi.sin()));
            assert!(
                s.object.pose.theta.abs() > 1e-4,
                "y {y} φ {deg}°: no rotation"
            );
            assert_eq!(
                s.object.pose.theta.signum(),
                expected,
                "y {y} φ {deg}°: θ = {}",
                s.object.pose.theta
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 30);
}

#[test]
fn a_robot_that_stops_leaves_the_box_at_rest() {
    let mut sim = sim_with(nominal(), 4, Pose2::new(0.0, 0.0, 0.3), 0.08, 0.25);
    for _ in 0..10 {
        sim.step(UnicycleCommand::new(0.3, 0.1));
    }
    assert!(sim.snapshot().object.pose.x > 0.1, "the box was pushed");
    // Decelerate (a_max = 1 m/s²: 0.3 s), then wait.
    for _ in 0..5 {
        sim.step(UnicycleCommand::STOP);
    }
    let stopped = sim.snapshot();
    for _ in 0..20 {
        sim.step(UnicycleCommand::STOP);
    }
    let later = sim.snapshot();
    assert_eq!(later.object.pose, stopped.object.pose);
    assert_eq!(
        (later.object.vx, later.object.vy, later.object.omega),
        (0.0, 0.0, 0.0)
    );
    assert_eq!(later.robot.v, 0.0);
}

#[test]
fn leaving_the_bumper_is_reported_as_contact_loss() {
    let mut sim = sim_with(nominal(), 5, Pose2::new(0.0, 0.0, 0.0), 0.0, 0.0);
    let mut lost = None;
    for _ in 0..100 {
        // Turning hard while creeping forward: the box slides off the bumper.
        let events = sim.step(UnicycleCommand::new(0.05, 0.5));
        if let Some(SimEvent::ContactLost { reason }) = events
            .iter()
            .find(|e| matches!(e, SimEvent::ContactLost { .. }))
        {
            lost = Some(*reason);
            break;
        }
    }
    assert!(lost.is_some(), "no contact loss reported");
    assert_ne!(sim.snapshot().status, ContactStatus::OnBumper);

    // Backing away (a world whose base may reverse): the box stays, contact is lost as "separated".
    let mut world = nominal();
    world.robot.limits.v_min = -0.3;
    let mut sim = sim_with(world, 5, Pose2::new(0.0, 0.0, 0.0), 0.0, 0.0);
    let events: Vec<_> = (0..20)
        .flat_map(|_| sim.step(UnicycleCommand::new(-0.3, 0.0)))
        .collect();
    assert!(
        events.contains(&SimEvent::ContactLost {
            reason: "separated"
        }),
        "{events:?}"
    );
    assert_eq!(sim.snapshot().object.pose, Pose2::new(0.0, 0.0, 0.0));
}

fn commands() -> Vec<UnicycleCommand> {
    (0..80)
        .map(|k| {
            UnicycleCommand::new(
                0.25 + 0.1 * (k as f64 * 0.3).sin(),
                0.3 * (k as f64 * 0.1).cos(),
            )
        })
        .collect()
}

fn run(seed: u64) -> Vec<push_sim::Snapshot> {
    let mut sim = sim_with(
        WorldConfig::default_world(),
        seed,
        Pose2::new(0.0, 0.0, 0.2),
        0.1,
        0.15,
    );
    commands()
        .into_iter()
        .map(|c| {
            sim.step(c);
            sim.snapshot()
        })
        .collect()
}

#[test]
fn same_seed_same_trajectory_bit_for_bit() {
    assert_eq!(run(42), run(42));
}

#[test]
fn different_seeds_change_the_friction_and_the_motion() {
    let w = WorldConfig::default_world();
    let a = Simulator::new(w.clone(), 1);
    let b = Simulator::new(w, 2);
    assert_ne!(a.params().contact_friction, b.params().contact_friction);
    assert_ne!(a.params().centre_of_friction, b.params().centre_of_friction);
    for p in [a.params(), b.params()] {
        assert!((0.35..=0.45).contains(&p.contact_friction));
        assert!(p.centre_of_friction.x.abs() <= 0.01 && p.centre_of_friction.y.abs() <= 0.01);
        assert!((0.25..=0.35).contains(&p.floor_friction));
    }
    let (ta, tb) = (run(1), run(2));
    let last = ta.len() - 1;
    assert!(ta[last].object.pose.distance(&tb[last].object.pose) > 1e-4);
}

#[test]
fn lockstep_and_real_time_give_the_same_trajectory() {
    let world = WorldConfig::default_world();
    let object = Pose2::new(0.0, 0.0, 0.1);
    let robot = robot_pose_in_contact(&world, object, -0.05, 0.0);
    let mut lockstep = Simulator::new(world.clone(), 9);
    lockstep.reset(9, Some((robot, object)));
    let mut realtime = Simulator::new(world.clone(), 9);
    realtime.reset(9, Some((robot, object)));
    let mut driver = RealtimeDriver::new(realtime);
    let n = world.physics.substeps as usize;
    let mut rt_boundaries = Vec::new();
    for cmd in commands() {
        // The command arrives while the previous step is being released, as over the mesh.
        driver.receive(cmd);
        for _ in 0..n {
            let t = driver.tick();
            if t.step_events.is_some() {
                rt_boundaries.push(t.snapshot);
            }
        }
    }
    let ls: Vec<_> = commands()
        .into_iter()
        .map(|c| {
            lockstep.step(c);
            lockstep.snapshot()
        })
        .collect();
    assert_eq!(rt_boundaries.len(), ls.len());
    for (a, b) in rt_boundaries.iter().zip(&ls) {
        assert_eq!(a.robot, b.robot);
        assert_eq!(a.object, b.object);
        assert!((a.time - b.time).abs() < 1e-9);
    }
}

#[test]
fn in_real_time_a_command_takes_effect_from_the_tick_after_it_arrives() {
    // As on the base: a command that arrives in the middle of a control step acts from the next
    // substep, not from the next step.
    let world = nominal();
    let n = world.physics.substeps as usize;
    let mut driver = RealtimeDriver::new(Simulator::new(world, 0));
    driver.receive(UnicycleCommand::new(0.3, 0.0));
    for _ in 0..(n * 3) {
        driver.tick();
    }
    let cruising = driver.sim().snapshot().robot.v;
    assert!(cruising > 0.15, "{cruising}");
    // Five ticks into a step, the stop arrives: the very next tick decelerates, although the
    // step is not over.
    for _ in 0..5 {
        driver.tick();
    }
    let before = driver.tick().snapshot.robot.v;
    driver.receive(UnicycleCommand::STOP);
    let t = driver.tick();
    assert!(!t.starts_step && t.step_events.is_none());
    assert!(
        t.snapshot.robot.v < before,
        "{} -> {}",
        before,
        t.snapshot.robot.v
    );
    // The step still closes after its substeps, with its events.
    let mut closed = 0;
    for _ in 0..n {
        if driver.tick().step_events.is_some() {
            closed += 1;
        }
    }
    assert_eq!(closed, 1);
}

#[test]
fn a_stale_command_stops_the_robot() {
    let world = nominal();
    let timeout = world.physics.command_timeout;
    let n = world.physics.substeps as usize;
    let mut driver = RealtimeDriver::new(Simulator::new(world, 0));
    driver.receive(UnicycleCommand::new(0.4, 0.0));
    let mut stale_at = None;
    for k in 0..(n * 20) {
        let t = driver.tick();
        if t.starts_step && t.stale_command && stale_at.is_none() {
            stale_at = Some(t.snapshot.time);
        }
        if k == n * 2 {
            assert!(
                t.snapshot.robot.v > 0.1,
                "moving while the command is fresh"
            );
        }
    }
    let at = stale_at.unwrap_or(f64::NAN);
    assert!(at > timeout && at < timeout + 0.2, "stale after {at} s");
    assert_eq!(driver.sim().snapshot().robot.v, 0.0);
}

#[test]
fn lidar_sees_obstacles_at_the_right_range() {
    let world = WorldConfig::from_toml_str(
        "[lidar]\nnoise_std = 0.0\nsees_object = false\n[[obstacles]]\nx = 3.0\ny = 0.0\nsize_x = 1.0\nsize_y = 2.0\n",
        "test",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let mut sim = Simulator::new(world, 0);
    sim.reset(
        0,
        Some((Pose2::new(0.0, 0.0, 0.0), Pose2::new(-5.0, 0.0, 0.0))),
    );
    let scan = sim.scan();
    assert_eq!(scan.ranges.len(), 360);
    let ahead = ((0.0 - scan.angle_min) / scan.angle_increment).round() as usize;
    assert!(
        (scan.ranges[ahead] - 2.5).abs() < 1e-5,
        "{}",
        scan.ranges[ahead]
    );
    assert!(scan.ranges[0].is_infinite(), "nothing behind within range");
    let hits = scan.ranges.iter().filter(|r| r.is_finite()).count();
    assert!(
        hits > 10 && hits < 80,
        "{hits} beams hit a 2 m wide obstacle 2.5 m away"
    );
}

#[test]
fn collisions_with_obstacles_are_reported() {
    let world = WorldConfig::from_toml_str(
        "[[obstacles]]\nx = 1.5\ny = 0.0\nsize_x = 0.2\nsize_y = 2.0\n",
        "test",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let mut sim = sim_with(world, 0, Pose2::new(0.0, 0.0, 0.0), 0.0, 0.0);
    let events: Vec<_> = (0..60)
        .flat_map(|_| sim.step(UnicycleCommand::new(0.4, 0.0)))
        .collect();
    assert!(
        events.contains(&SimEvent::Collision {
            body: "object",
            obstacle: 0
        }),
        "{events:?}"
    );
}

#[test]
fn a_start_inside_an_obstacle_or_the_box_or_off_the_floor_is_refused() {
    let world = WorldConfig::load(std::path::Path::new("obstacles-1")).expect("obstacles-1");
    let sim = Simulator::new(world.clone(), 0);
    let (r, o) = (world.start.robot, world.start.object);
    assert_eq!(sim.check_start(r, o), Ok(()), "the world's own start");
    let inside = world.obstacles[0].rect().pose;
    let at = Pose2::new(inside.x, inside.y, 0.0);
    let e = sim.check_start(r, at);
    assert!(
        e.as_ref()
            .is_err_and(|e| e.contains("object would start inside obstacle 0")),
        "{e:?}"
    );
    let e = sim.check_start(at, o);
    assert!(
        e.as_ref()
            .is_err_and(|e| e.contains("robot would start inside obstacle 0")),
        "{e:?}"
    );
    let e = sim.check_start(Pose2::new(o.x - 0.3, o.y, o.theta), o);
    assert!(
        e.as_ref().is_err_and(|e| e.contains("inside the box")),
        "{e:?}"
    );
    assert!(sim.check_start(Pose2::new(1e300, 0.0, 0.0), o).is_err());
    assert!(sim.check_start(r, Pose2::new(0.0, f64::NAN, 0.0)).is_err());
}

/// Any value at all for a command or a pose coordinate.
fn any_value() -> impl proptest::strategy::Strategy<Value = f64> {
    use proptest::prelude::*;
    prop_oneof![
        8 => -2.0..2.0f64,
        1 => proptest::num::f64::ANY,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
    ]
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261225),
        ..proptest::prelude::ProptestConfig::with_cases(64)
    })]
    /// Whatever start the reset check lets through and whatever commands arrive (NaN, ±inf,
    /// 1e300), the simulated robot and box stay finite and the robot within its speed limits (a
    /// non-finite command is a stop).
    #[test]
    fn the_simulator_stays_physical_whatever_it_is_sent(
        start in (any_value(), any_value(), any_value(), any_value()),
        commands in proptest::collection::vec((any_value(), any_value()), 1..60),
    ) {
        let world = WorldConfig::load(std::path::Path::new("obstacles-1")).unwrap();
        let limits = world.robot.limits;
        let mut sim = Simulator::new(world.clone(), 3);
        let (r0, o0) = (world.start.robot, world.start.object);
        let robot = Pose2::new(r0.x + start.0, r0.y + start.1, start.2);
        let object = Pose2::new(o0.x + start.3, o0.y, o0.theta);
        if sim.check_start(robot, object).is_ok() {
            sim.reset(3, Some((robot, object)));
        }
        for (v, w) in commands {
            sim.step(UnicycleCommand::new(v, w));
            let s = sim.snapshot();
            let values = [
                s.robot.pose.x, s.robot.pose.y, s.robot.pose.theta, s.robot.v, s.robot.omega,
                s.object.pose.x, s.object.pose.y, s.object.pose.theta,
            ];
            proptest::prop_assert!(values.iter().all(|x| x.is_finite()), "{:?}", s);
            proptest::prop_assert!(s.robot.v <= limits.v_max + 1e-9 && s.robot.v >= limits.v_min - 1e-9, "v {}", s.robot.v);
            proptest::prop_assert!(s.robot.omega.abs() <= limits.omega_max + 1e-9, "omega {}", s.robot.omega);
        }
    }
}
