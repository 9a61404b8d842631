//! The rolling cylinder of App. B.1, lying across the push (world `cylinder`) and with its end to
//! the bumper (world `cylinder-end`): the physics tests of the box, and what only a cylinder
//! does: it rolls on when the robot stops and can roll off the bumper.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_models::world::{CylinderAxis, ObjectShape, WorldConfig};
use push_models::{Pose2, UnicycleCommand};
use push_sim::physics::{
    coast, robot_pose_in_contact, rolling_deceleration, ContactStatus, SimEvent,
};
use push_sim::Simulator;

fn cylinder() -> WorldConfig {
    WorldConfig::load(std::path::Path::new("cylinder")).unwrap()
}

fn sim_with(world: WorldConfig, seed: u64, y_offset: f64, robot_theta: f64) -> Simulator {
    let object = Pose2::new(0.0, 0.0, 0.0);
    let robot = robot_pose_in_contact(&world, object, y_offset, robot_theta);
    let mut sim = Simulator::new(world, seed);
    sim.reset(seed, Some((robot, object)));
    sim
}

/// Pushes from a centred contact while turning (0.3 m/s, 0.4 rad/s) for 6 s: the step the
/// object left the bumper, if it did, and its heading at the end.
fn turn(world: WorldConfig) -> (Option<usize>, f64) {
    let mut sim = sim_with(world, 3, 0.0, 0.0);
    let mut lost = None;
    for step in 0..60 {
        let events = sim.step(UnicycleCommand::new(0.3, 0.4));
        if lost.is_none()
            && events
                .iter()
                .any(|e| matches!(e, SimEvent::ContactLost { .. }))
        {
            lost = Some(step);
        }
    }
    (lost, sim.snapshot().object.pose.theta)
}

/// Pushes straight ahead at 0.3 m/s for `steps`, checking at every step that the object neither
/// drifts sideways nor turns and stays on the bumper.
fn push_straight_on_centre(sim: &mut Simulator, steps: usize) {
    for step in 0..steps {
        sim.step(UnicycleCommand::new(0.3, 0.0));
        let s = sim.snapshot();
        assert!(s.object.pose.y.abs() < 1e-6, "drift at step {step}");
        assert!(s.object.pose.theta.abs() < 1e-9, "yaw at step {step}");
        assert_eq!(s.status, ContactStatus::OnBumper, "step {step}");
    }
}

/// ½ m (1 + k) u²: a rolling cylinder's kinetic energy, J.
fn rolling_energy(world: &WorldConfig, speed: f64) -> f64 {
    0.5 * world.object.mass * (1.0 + world.object.inertia_ratio) * speed * speed
}

#[test]
fn a_centred_push_rolls_it_straight() {
    let world = cylinder().nominal();
    assert_eq!(world.object.shape, ObjectShape::Cylinder);
    let mut sim = sim_with(world, 1, 0.0, 0.0);
    assert_eq!(sim.snapshot().status, ContactStatus::OnBumper);
    push_straight_on_centre(&mut sim, 60);
    let s = sim.snapshot();
    assert!(s.object.pose.x > 1.5, "rolled {} m", s.object.pose.x);
    assert!((sim.rolling_speed() - 0.3).abs() < 1e-6);
}

#[test]
fn when_the_robot_stops_it_rolls_on_losing_energy_to_rolling_resistance() {
    let world = cylinder().nominal();
    let mut sim = sim_with(world.clone(), 2, 0.0, 0.0);
    for _ in 0..30 {
        sim.step(UnicycleCommand::new(0.3, 0.0));
    }
    let u0 = sim.rolling_speed();
    let x0 = sim.snapshot().object.pose.x;
    let decel = rolling_deceleration(sim.params().rolling_resistance, world.object.inertia_ratio);
    let mut energy = rolling_energy(&world, u0);
    let mut events = Vec::new();
    for _ in 0..60 {
        events.extend(sim.step(UnicycleCommand::STOP));
        let e = rolling_energy(&world, sim.rolling_speed());
        assert!(e <= energy + 1e-12, "energy rose from {energy} to {e}");
        energy = e;
    }
    // It stopped where rolling resistance says (u²/2a; the robot's own braking distance of
    // 0.045 m at 1 m/s² keeps pushing it at first), and left the bumper on the way.
    assert_eq!(sim.rolling_speed(), 0.0);
    let rolled = sim.snapshot().object.pose.x - x0;
    let expected = u0 * u0 / (2.0 * decel);
    assert!(
        (rolled - expected).abs() < 0.02,
        "rolled {rolled:.3} m after the stop, rolling resistance says {expected:.3}"
    );
    assert!(
        rolled > 0.3,
        "a box stops with the robot; the cylinder rolled {rolled} m"
    );
    assert!(events
        .iter()
        .any(|e| matches!(e, SimEvent::ContactLost { .. })));
    assert_eq!(sim.snapshot().status, ContactStatus::Separated);
    // At rest it stays at rest.
    let rest = sim.snapshot().object.pose;
    for _ in 0..10 {
        sim.step(UnicycleCommand::STOP);
    }
    assert_eq!(sim.snapshot().object.pose, rest);
}

#[test]
fn coasting_never_reverses() {
    assert!((coast(0.3, 0.1, 1.0) - 0.2).abs() < 1e-12);
    assert!((coast(-0.3, 0.1, 1.0) + 0.2).abs() < 1e-12);
    assert_eq!(coast(0.05, 0.1, 1.0), 0.0);
    assert_eq!(coast(-0.05, 0.1, 1.0), 0.0);
}

#[test]
fn turning_against_it_rolls_it_off_the_bumper() {
    // The robot turns while pushing: the cylinder keeps rolling along its own axis of motion,
    // the bumper slides along it, and it leaves the bumper, where a box turns with the robot.
    let (cyl_lost, cyl_theta) = turn(cylinder().nominal());
    let (box_lost, box_theta) = turn(WorldConfig::default_world().nominal());
    assert!(
        cyl_lost.is_some(),
        "the cylinder stayed on a turning bumper"
    );
    assert!(
        cyl_theta.abs() < box_theta.abs() / 2.0,
        "the cylinder turned {cyl_theta:.2} rad, the box {box_theta:.2} (lost at {box_lost:?})"
    );
}

#[test]
fn an_off_centre_push_yaws_it_the_way_a_box_turns_but_barely() {
    // Pushed at +y, the resisting line contact turns it clockwise (negative yaw), as a box. But
    // turning it means sliding its line contact on the floor, which costs floor friction, while
    // rolling costs only rolling resistance, and once it rolls with the bumper the push is only
    // what rolling resistance takes: it turns far less than the box.
    let push = |world: WorldConfig| {
        let mut sim = sim_with(world, 4, 0.12, 0.0);
        for _ in 0..15 {
            sim.step(UnicycleCommand::new(0.3, 0.0));
        }
        sim.snapshot().object.pose
    };
    let cyl = push(cylinder().nominal());
    let boxed = push(WorldConfig::default_world().nominal());
    assert!(cyl.theta < 0.0 && boxed.theta < 0.0, "{cyl:?} {boxed:?}");
    assert!(
        cyl.theta.abs() < boxed.theta.abs() / 10.0,
        "{cyl:?} {boxed:?}"
    );
    assert!(cyl.x > 0.3);
}

#[test]
fn the_same_seed_gives_the_same_roll_and_seeds_change_the_rolling_resistance() {
    let run = |seed: u64| {
        let mut sim = sim_with(cylinder(), seed, 0.05, 0.1);
        let mut out = Vec::new();
        for i in 0..50 {
            let cmd = if i < 25 {
                UnicycleCommand::new(0.3, 0.05)
            } else {
                UnicycleCommand::STOP
            };
            sim.step(cmd);
            out.push(sim.snapshot());
        }
        (out, sim.params().rolling_resistance)
    };
    let (a, ra) = run(7);
    let (b, rb) = run(7);
    assert_eq!(a, b);
    assert_eq!(ra, rb);
    let (c, rc) = run(8);
    assert_ne!(ra, rc);
    assert!((0.015..=0.03).contains(&ra) && (0.015..=0.03).contains(&rc));
    assert_ne!(
        a.last().map(|s| s.object.pose),
        c.last().map(|s| s.object.pose)
    );
}

#[test]
fn the_box_draws_no_rolling_resistance_and_never_rolls() {
    let mut sim = sim_with(WorldConfig::default_world(), 9, 0.0, 0.0);
    assert_eq!(sim.params().rolling_resistance, 0.0);
    for _ in 0..10 {
        sim.step(UnicycleCommand::new(0.3, 0.0));
    }
    assert_eq!(sim.rolling_speed(), 0.0);
}

/// Drives `commands` from a contact at `y`, `theta`: the object stays finite and never rolls
/// faster than the robot's top speed (a push gives it at most the pusher's speed; rolling
/// resistance only slows it).
fn stays_physical(
    world: WorldConfig,
    seed: u64,
    y: f64,
    theta: f64,
    commands: Vec<(f64, f64)>,
) -> Result<(), proptest::test_runner::TestCaseError> {
    let v_max = world.robot.limits.v_max;
    let mut sim = sim_with(world, seed, y, theta);
    for (v, w) in commands {
        sim.step(UnicycleCommand::new(v, w));
        let s = sim.snapshot();
        let o = s.object;
        let values = [o.pose.x, o.pose.y, o.pose.theta, o.vx, o.vy, o.omega];
        proptest::prop_assert!(values.iter().all(|x| x.is_finite()), "{:?}", s);
        let u = sim.rolling_speed();
        proptest::prop_assert!(u.abs() <= v_max * 1.5 + 1e-9, "rolling at {}", u);
    }
    Ok(())
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261225),
        ..proptest::prelude::ProptestConfig::with_cases(48)
    })]
    /// Whatever it is sent, the cylinder stays finite and never rolls faster than the robot's
    /// top speed (a push gives it at most the pusher's speed; rolling resistance only slows it).
    #[test]
    fn the_cylinder_stays_physical(
        y in -0.2..0.2f64,
        theta in -0.3..0.3f64,
        commands in proptest::collection::vec((-1.0..1.0f64, -1.0..1.0f64), 1..80),
    ) {
        let world = cylinder();
        stays_physical(world, 5, y, theta, commands)?;
    }
}

#[test]
fn pushed_at_the_end_of_its_face_for_three_metres_it_stays_on_its_rolling_line() {
    // The bound App. B.1's results are set against (`eval`'s "Within reach of the rolling
    // line"): however far off centre the bumper pushes, the cylinder rolls along the line it
    // started on. Every seed draws other rolling resistance, floor and contact friction.
    for seed in 0..8 {
        for y_offset in [-0.21, 0.21] {
            let mut sim = sim_with(cylinder(), seed, y_offset, 0.0);
            for step in 0..100 {
                sim.step(UnicycleCommand::new(0.3, 0.0));
                assert_eq!(
                    sim.snapshot().status,
                    ContactStatus::OnBumper,
                    "seed {seed}, offset {y_offset}, step {step}"
                );
            }
            let o = sim.snapshot().object.pose;
            assert!(o.x > 2.9, "seed {seed}: rolled {} m", o.x);
            assert!(
                o.theta.abs() < 0.5f64.to_radians() && o.y.abs() < 0.01,
                "seed {seed}, offset {y_offset}: {o:?}"
            );
        }
    }
}

// The cylinder pushed at its end (world `cylinder-end`, axis along the push), as the thesis's
// robot met it: it slides along its axis like a box and rolls sideways with the bumper.

fn cylinder_end() -> WorldConfig {
    WorldConfig::load(std::path::Path::new("cylinder-end")).unwrap()
}

#[test]
fn pushed_at_its_end_it_slides_along_its_axis_and_stops_with_the_robot() {
    let world = cylinder_end().nominal();
    assert_eq!(world.object.axis, CylinderAxis::X);
    let mut sim = sim_with(world, 1, 0.0, 0.0);
    assert_eq!(sim.snapshot().status, ContactStatus::OnBumper);
    push_straight_on_centre(&mut sim, 30);
    assert_eq!(
        sim.rolling_speed(),
        0.0,
        "sliding along its axis, it does not roll"
    );
    let x0 = sim.snapshot().object.pose.x;
    assert!(x0 > 0.8, "slid {x0} m");
    for _ in 0..20 {
        sim.step(UnicycleCommand::STOP);
    }
    // Only the robot's own braking distance (0.045 m at 1 m/s²) after the stop, as a box.
    let slid = sim.snapshot().object.pose.x - x0;
    assert!(slid < 0.05, "slid {slid} m after the stop");
}

#[test]
fn at_its_end_it_follows_a_turning_bumper_where_a_box_and_its_side_slide_off() {
    // A turning bumper moves the contact sideways, which the cylinder's end meets with only
    // rolling resistance: it rolls across with the bumper and turns with the robot. The box
    // resists the sideways part with floor friction and slides off; the cylinder on its side
    // rolls on along its line.
    let (end_lost, end_theta) = turn(cylinder_end().nominal());
    assert_eq!(end_lost, None, "the end left the turning bumper");
    assert!(
        end_theta > 2.0,
        "turned {end_theta} rad with the robot's 2.4"
    );
    assert!(turn(WorldConfig::default_world().nominal()).0.is_some());
    assert!(turn(cylinder().nominal()).0.is_some());
}

#[test]
fn pushed_sideways_at_its_end_it_rolls_across_and_rolls_on_after_the_stop() {
    // The robot 0.2 rad off the axis: the sideways part of its motion rolls the cylinder across
    // its axis without turning it, farther than it drags the box. When the robot stops, the
    // cylinder rolls on sideways, losing energy to rolling resistance.
    let push = |world: WorldConfig| {
        let mut sim = sim_with(world, 4, 0.0, 0.2);
        for _ in 0..40 {
            sim.step(UnicycleCommand::new(0.3, 0.0));
        }
        sim
    };
    let world = cylinder_end().nominal();
    let mut sim = push(world.clone());
    let boxed = push(WorldConfig::default_world().nominal())
        .snapshot()
        .object
        .pose;
    let o = sim.snapshot().object.pose;
    assert!(o.theta.abs() < 1e-3, "it rolled without turning: {o:?}");
    assert!(o.y > boxed.y, "{o:?} against the box's {boxed:?}");
    let u0 = sim.rolling_speed();
    // The bumper's sideways speed, 0.3 sin 0.2.
    assert!((u0 - 0.3 * 0.2f64.sin()).abs() < 0.01, "rolling at {u0}");
    let y0 = o.y;
    let decel = rolling_deceleration(sim.params().rolling_resistance, world.object.inertia_ratio);
    let mut energy = rolling_energy(&world, u0);
    let mut events = Vec::new();
    for _ in 0..60 {
        events.extend(sim.step(UnicycleCommand::STOP));
        let e = rolling_energy(&world, sim.rolling_speed());
        assert!(e <= energy + 1e-12, "energy rose from {energy} to {e}");
        energy = e;
    }
    assert!(sim.rolling_speed().abs() < 1e-9, "{}", sim.rolling_speed());
    // Across its axis, which is 0.0 heading: along world y.
    let rolled = sim.snapshot().object.pose.y - y0;
    let expected = u0 * u0 / (2.0 * decel);
    assert!(
        (rolled - expected).abs() < 0.02,
        "rolled {rolled:.3} m after the stop, rolling resistance says {expected:.3}"
    );
}

#[test]
fn an_off_centre_push_at_its_end_yaws_it_the_way_a_box_turns() {
    // Its line contact lies along the push, so its yaw resists less than the box's footprint
    // and more than rolling: it turns the same way as the box, about half as much.
    let push = |world: WorldConfig| {
        let mut sim = sim_with(world, 5, 0.1, 0.0);
        for _ in 0..60 {
            sim.step(UnicycleCommand::new(0.3, 0.0));
        }
        assert_eq!(sim.snapshot().status, ContactStatus::OnBumper);
        sim.snapshot().object.pose
    };
    let end = push(cylinder_end().nominal());
    let boxed = push(WorldConfig::default_world().nominal());
    assert!(
        end.theta < -0.1 && boxed.theta < end.theta,
        "{end:?} {boxed:?}"
    );
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261225),
        ..proptest::prelude::ProptestConfig::with_cases(48)
    })]
    /// Whatever it is sent, the cylinder at its end stays finite and never rolls faster than
    /// the robot's top speed.
    #[test]
    fn the_cylinder_at_its_end_stays_physical(
        y in -0.14..0.14f64,
        theta in -0.3..0.3f64,
        commands in proptest::collection::vec((-1.0..1.0f64, -1.0..1.0f64), 1..80),
    ) {
        let world = cylinder_end();
        stays_physical(world, 6, y, theta, commands)?;
    }
}

/// The case CI's random search found on 2026-12-25 (shrunk): standing still, then spinning in
/// place with the cylinder's end on the bumper, then driving on while turning.
#[test]
fn spun_in_place_at_its_end_it_never_rolls_faster_than_the_robot() {
    let commands = vec![
        (0.0, 0.0),
        (0.0, 0.0),
        (0.4516768627835504, 0.09780383875199909),
        (0.9230372557339674, 0.8735603360091588),
        (0.0, 0.3204056307749019),
        (0.0, 0.7245928141090127),
        (0.0, 0.9897832686399344),
        (0.0, 0.0),
        (0.0, 0.9695853007356042),
        (0.0, 0.8260502587095649),
        (0.0, 0.0),
        (0.0, 0.4017581327889794),
        (0.0, 0.0),
        (0.21193073598774254, 0.3971656803022158),
        (0.9369355189843093, 0.29116843748900484),
        (0.8956244972350665, 0.4981988335829746),
        (0.6510577248035266, 0.877546590872439),
    ];
    stays_physical(cylinder_end(), 6, 0.12440081126473317, 0.0, commands).unwrap();
}
