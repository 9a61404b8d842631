//! The pushing simulator: Husky unicycle (Eq 3.1, RK4, limits), round bumper, the thesis box on an
//! ellipsoidal limit surface, point contact with Coulomb friction (sticking, sliding, separation),
//! substeps inside each control step, per-episode variability from a seed, rectangular obstacles
//! and a 2D LiDAR. No I/O: the service, the CLI, tests and benchmarks all step this struct.

use nalgebra::Vector2;
use push_models::envelope::Envelope;
use push_models::geometry::{integrate_body_twist, OrientedRect, RayTarget};
use push_models::kinematics::step_robot;
use push_models::quasistatic::{
    limit_surface_c, mean_distance_over_line, pushed_object_twist, pushed_twist_on, ContactMode,
    LimitSurface, ObjectTwist,
};
use push_models::world::{CylinderAxis, ObjectShape, WorldConfig};
use push_models::{wrap_angle, ObjectState, Pose2, RobotState, UnicycleCommand};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.80665;

/// The hidden per-episode parameters (DESIGN.md: the stochasticity the ensemble must learn).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeParams {
    /// Bumper–box friction coefficient μ_c.
    pub contact_friction: f64,
    /// Centre of friction in the object frame, m.
    pub centre_of_friction: Vector2<f64>,
    /// Limit-surface constant c = m_max / f_max, m (after the per-episode scale).
    pub c: f64,
    /// Floor friction μ.
    pub floor_friction: f64,
    /// f_max = μ m g, N.
    pub f_max: f64,
    /// m_max = c f_max, N·m.
    pub m_max: f64,
    /// A cylinder's rolling-resistance coefficient (0 for a box).
    pub rolling_resistance: f64,
}

/// A uniform draw from [min, max]; `min` itself when the range is empty (variability off).
pub fn uniform(rng: &mut Pcg64Mcg, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

impl EpisodeParams {
    /// Draws the parameters of one episode from the world's variability ranges.
    pub fn draw(world: &WorldConfig, seed: u64) -> Self {
        let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x005e_ed0f_f1c7);
        let v = &world.variability;
        let contact_friction = uniform(&mut rng, v.contact_friction);
        let cof = Vector2::new(
            uniform(&mut rng, [-v.cof_offset, v.cof_offset]),
            uniform(&mut rng, [-v.cof_offset, v.cof_offset]),
        );
        let c_scale = uniform(&mut rng, v.c_scale);
        let floor_friction = uniform(&mut rng, v.floor_friction);
        // A box rests on its footprint; a cylinder on its side on the line under its axis.
        let (c, rolling_resistance) = match world.object.shape {
            ObjectShape::Box => (
                c_scale * limit_surface_c(world.object.half_x(), world.object.half_y(), cof),
                0.0,
            ),
            // Drawn after the box's parameters, so a box's episodes are what they always were.
            // The line runs along the axis: the centre of friction in the line's own frame.
            ObjectShape::Cylinder => (
                c_scale
                    * mean_distance_over_line(
                        world.object.half_axis(),
                        world.object.axis.to_line_frame(cof),
                    ),
                uniform(&mut rng, v.rolling_resistance),
            ),
        };
        let f_max = floor_friction * world.object.mass * GRAVITY;
        EpisodeParams {
            contact_friction,
            centre_of_friction: cof,
            c,
            floor_friction,
            f_max,
            m_max: c * f_max,
            rolling_resistance,
        }
    }

    /// The cylinder's limit surface this episode (rolling across its axis, sliding along it).
    fn rolling_surface(&self, axis: CylinderAxis) -> LimitSurface {
        let ls = LimitSurface::rolling(self.rolling_resistance, self.floor_friction, self.c);
        match axis {
            CylinderAxis::Y => ls,
            CylinderAxis::X => ls.with_axes_swapped(),
        }
    }
}

/// How fast a freely rolling cylinder slows down: rolling resistance μ_roll m g against the
/// effective mass m (1 + k) of a body that spins as it rolls (I = k m r²), m/s².
pub fn rolling_deceleration(rolling_resistance: f64, inertia_ratio: f64) -> f64 {
    rolling_resistance * GRAVITY / (1.0 + inertia_ratio)
}

/// A rolling speed after `dt` of free rolling: rolling resistance takes it towards zero and
/// never past it.
pub fn coast(speed: f64, deceleration: f64, dt: f64) -> f64 {
    speed.signum() * (speed.abs() - deceleration * dt).max(0.0)
}

/// The rolling speed a cylinder keeps after a substep whose twist rolled it at `roll`: at most
/// `bound`, the faster of its free roll and the bumper's contact point along the rolling
/// direction. Within a substep the quasi-static push may yaw it so that its centre rolls faster
/// than the contact point (the lever of an off-centre push); the yaw stops at once against the
/// floor, and with it that lever, so carrying the centre's speed over would let a bumper spinning
/// in place pump the roll up substep by substep beyond anything it pushes at.
pub fn carried_roll(roll: f64, bound: f64) -> f64 {
    roll.clamp(-bound, bound)
}

/// Where the bumper touches the box, and how.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Gap between bumper circle and box (negative: penetration), m.
    pub gap: f64,
    /// Closest point on the box boundary, world frame.
    pub point: Vector2<f64>,
    /// Angle of that point seen from the robot, robot frame (0 = straight ahead).
    pub bumper_angle: f64,
    /// Mode of the last substep.
    pub mode: ContactMode,
}

/// Contact as reported: on the bumper, touching outside the bumper arc, or apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContactStatus {
    /// Touching within the bumper's arc.
    OnBumper,
    /// Touching, but outside the ±35° arc (Eq 4.14).
    OffBumper,
    /// Not touching.
    Separated,
}

/// Something that happened during a step.
#[derive(Debug, Clone, PartialEq)]
pub enum SimEvent {
    /// The box came onto the bumper.
    ContactMade,
    /// The box left the bumper: `"separated"` or `"off_bumper"`.
    ContactLost {
        /// Why.
        reason: &'static str,
    },
    /// Robot or box started touching an obstacle.
    Collision {
        /// `"robot"` or `"object"`.
        body: &'static str,
        /// Index into the world's obstacles.
        obstacle: usize,
    },
}

/// The full state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// Simulated time since the episode started, s.
    pub time: f64,
    /// Robot.
    pub robot: RobotState,
    /// Box.
    pub object: ObjectState,
    /// Contact geometry.
    pub contact: Contact,
    /// Reported contact status.
    pub status: ContactStatus,
}

/// One LiDAR scan.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Simulated time, s.
    pub time: f64,
    /// Sensor pose, world frame.
    pub pose: Pose2,
    /// Angle of the first beam relative to the heading, rad.
    pub angle_min: f64,
    /// Angle between beams, rad.
    pub angle_increment: f64,
    /// Ranges, m (+inf: no return).
    pub ranges: Vec<f32>,
}

/// The simulator.
#[derive(Debug, Clone)]
pub struct Simulator {
    world: WorldConfig,
    params: EpisodeParams,
    seed: u64,
    episode: u64,
    step_index: u64,
    robot: RobotState,
    object: ObjectState,
    /// A cylinder's rolling speed along its own x axis, m/s (its momentum between substeps;
    /// always 0 for a box, which stops when the pusher does).
    rolling_speed: f64,
    contact: Contact,
    status: ContactStatus,
    collisions: Vec<[bool; 2]>,
    lidar_rng: Pcg64Mcg,
    noise_rng: Pcg64Mcg,
}

/// A non-finite command would turn every pose into NaN for good: it is a stop. (The service
/// refuses such commands before they get here; the core holds on its own.)
fn finite_or_stop(cmd: UnicycleCommand) -> UnicycleCommand {
    if cmd.v.is_finite() && cmd.omega.is_finite() {
        cmd
    } else {
        UnicycleCommand::STOP
    }
}

impl Simulator {
    /// A simulator for `world`, episode parameters drawn from `seed`, at the world's start poses.
    pub fn new(world: WorldConfig, seed: u64) -> Self {
        let start = (world.start.robot, world.start.object);
        let mut sim = Simulator {
            params: EpisodeParams::draw(&world, seed),
            collisions: vec![[false; 2]; world.obstacles.len()],
            world,
            seed,
            episode: 0,
            step_index: 0,
            robot: RobotState::default(),
            object: ObjectState::default(),
            rolling_speed: 0.0,
            contact: Contact {
                gap: f64::INFINITY,
                point: Vector2::zeros(),
                bumper_angle: 0.0,
                mode: ContactMode::Separating,
            },
            status: ContactStatus::Separated,
            lidar_rng: Pcg64Mcg::seed_from_u64(seed ^ 0x0001_1da5),
            noise_rng: Pcg64Mcg::seed_from_u64(seed ^ 0x0153),
        };
        sim.place(start.0, start.1);
        sim
    }

    /// Starts a new episode: parameters from `seed`, robot and box at the given poses (or the
    /// world's start poses), both at rest.
    pub fn reset(&mut self, seed: u64, start: Option<(Pose2, Pose2)>) {
        let (r, o) = start.unwrap_or((self.world.start.robot, self.world.start.object));
        self.seed = seed;
        self.params = EpisodeParams::draw(&self.world, seed);
        self.lidar_rng = Pcg64Mcg::seed_from_u64(seed ^ 0x0001_1da5);
        self.noise_rng = Pcg64Mcg::seed_from_u64(seed ^ 0x0153);
        self.episode += 1;
        self.step_index = 0;
        self.place(r, o);
    }

    /// Whether robot and box may start at these poses: finite and on the floor
    /// ([`Envelope`]), neither touching an obstacle, and the box not overlapping the robot by
    /// more than 1 cm (a start in contact is the usual one). The reason when not.
    pub fn check_start(&self, robot: Pose2, object: Pose2) -> Result<(), String> {
        let e = Envelope::default();
        e.check_pose(
            ["robot.x", "robot.y", "robot.theta"],
            robot.x,
            robot.y,
            robot.theta,
        )
        .and_then(|()| {
            e.check_pose(
                ["object.x", "object.y", "object.theta"],
                object.x,
                object.y,
                object.theta,
            )
        })
        .map_err(|err| err.to_string())?;
        let mut placed = self.clone();
        placed.place(robot, object);
        for (i, o) in self.world.obstacles.iter().enumerate() {
            let r = o.rect();
            for (body, rect) in [
                ("robot", placed.robot_rect()),
                ("object", placed.object_rect()),
            ] {
                if rect.overlaps(&r) {
                    return Err(format!("the {body} would start inside obstacle {i}"));
                }
            }
        }
        if placed.contact.gap < -0.01 {
            return Err(format!(
                "the robot's bumper would start {:.3} m inside the box",
                -placed.contact.gap
            ));
        }
        Ok(())
    }

    /// Starts a new episode from a full robot state (pose and velocities) and an object pose at
    /// rest: for replaying recorded start states.
    pub fn reset_to_state(&mut self, seed: u64, robot: RobotState, object: Pose2) {
        self.reset(seed, Some((robot.pose, object)));
        self.robot.v = robot.v;
        self.robot.omega = robot.omega;
    }

    fn place(&mut self, robot: Pose2, object: Pose2) {
        self.robot = RobotState::at_rest(Pose2::new(robot.x, robot.y, wrap_angle(robot.theta)));
        self.object =
            ObjectState::at_rest(Pose2::new(object.x, object.y, wrap_angle(object.theta)));
        self.rolling_speed = 0.0;
        self.contact = self.measure_contact(ContactMode::Separating);
        self.status = self.classify(&self.contact);
        self.collisions = self.current_collisions();
    }

    /// The world.
    pub fn world(&self) -> &WorldConfig {
        &self.world
    }

    /// This episode's hidden parameters.
    pub fn params(&self) -> &EpisodeParams {
        &self.params
    }

    /// Episode counter (0 for the first, +1 on every reset).
    pub fn episode(&self) -> u64 {
        self.episode
    }

    /// Seed of the current episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Control steps taken in this episode.
    pub fn step_index(&self) -> u64 {
        self.step_index
    }

    /// Simulated time since the episode started, s.
    pub fn time(&self) -> f64 {
        self.step_index as f64 * self.world.physics.control_dt
    }

    /// The current state.
    pub fn snapshot(&self) -> Snapshot {
        self.snapshot_at(self.time())
    }

    fn snapshot_at(&self, time: f64) -> Snapshot {
        Snapshot {
            time,
            robot: self.robot,
            object: self.object,
            contact: self.contact,
            status: self.status,
        }
    }

    /// The box as a rectangle.
    pub fn object_rect(&self) -> OrientedRect {
        OrientedRect::new(
            self.object.pose,
            self.world.object.half_x(),
            self.world.object.half_y(),
        )
    }

    /// The robot's footprint.
    pub fn robot_rect(&self) -> OrientedRect {
        OrientedRect::new(
            self.robot.pose,
            self.world.robot.length / 2.0,
            self.world.robot.width / 2.0,
        )
    }

    /// Gap and closest point between the bumper circle and the box.
    fn measure_contact(&self, mode: ContactMode) -> Contact {
        let rect = self.object_rect();
        let local = rect
            .pose
            .inverse_transform_point(self.robot.pose.position());
        let b = rect.closest_boundary_point_local(local);
        let point = rect.pose.transform_point(b.point);
        let dist = (point - self.robot.pose.position()).norm();
        let radius = self.world.robot.bumper_radius();
        let gap = if b.inside {
            -(radius + dist)
        } else {
            dist - radius
        };
        let rel = self.robot.pose.inverse_transform_point(point);
        Contact {
            gap,
            point,
            bumper_angle: rel.y.atan2(rel.x),
            mode,
        }
    }

    fn classify(&self, c: &Contact) -> ContactStatus {
        if c.gap > self.world.physics.contact_report_tolerance {
            ContactStatus::Separated
        } else if c.bumper_angle.abs() > self.world.robot.bumper_half_angle_deg.to_radians() {
            ContactStatus::OffBumper
        } else {
            ContactStatus::OnBumper
        }
    }

    fn current_collisions(&self) -> Vec<[bool; 2]> {
        let robot = self.robot_rect();
        let object = self.object_rect();
        self.world
            .obstacles
            .iter()
            .map(|o| {
                let r = o.rect();
                [robot.overlaps(&r), object.overlaps(&r)]
            })
            .collect()
    }

    /// One substep of `dt`: the robot tracks the command (Eq 3.1, RK4), the bumper pushes the box
    /// through the contact (motion cone on the ellipsoidal limit surface), residual penetration is
    /// removed along the contact normal.
    fn substep(&mut self, cmd: UnicycleCommand, dt: f64) {
        let before = self.robot;
        let after = step_robot(&before, cmd, &self.world.robot.limits, dt);
        let object_before = self.object;
        let mode = match self.world.object.shape {
            ObjectShape::Box => self.push_box(&before, &after, dt),
            ObjectShape::Cylinder => self.push_cylinder(&before, &after, dt),
        };
        self.robot = after;
        let mut contact = self.measure_contact(mode);
        if contact.gap < 0.0 {
            let normal = (contact.point - self.robot.pose.position()).normalize();
            self.object.pose.x -= contact.gap * normal.x;
            self.object.pose.y -= contact.gap * normal.y;
            contact = self.measure_contact(mode);
        }
        self.object.vx = (self.object.pose.x - object_before.pose.x) / dt;
        self.object.vy = (self.object.pose.y - object_before.pose.y) / dt;
        self.object.omega = wrap_angle(self.object.pose.theta - object_before.pose.theta) / dt;
        self.contact = contact;
    }

    /// The contact geometry of the robot moving from `before` to `after`: the robot's material
    /// point at the contact, its velocity over the substep, and the inward normal, in the
    /// object frame relative to the centre of friction. `None` when the bumper does not touch.
    fn contact_motion(
        &self,
        before: &RobotState,
        after: &RobotState,
        dt: f64,
    ) -> Option<(Vector2<f64>, Vector2<f64>, Vector2<f64>)> {
        let c = self.measure_contact(ContactMode::Separating);
        if c.gap > 1e-6 {
            return None;
        }
        let q_after = after
            .pose
            .transform_point(before.pose.inverse_transform_point(c.point));
        let v_p_world = (q_after - c.point) / dt;
        let normal_world = (c.point - before.pose.position()).normalize();
        let o = self.object.pose;
        let r = o.inverse_transform_point(c.point) - self.params.centre_of_friction;
        Some((
            r,
            o.inverse_rotate(normal_world),
            o.inverse_rotate(v_p_world),
        ))
    }

    /// Moves the box by a body twist about its centre of friction for `dt`.
    fn move_object(&mut self, tw: ObjectTwist, dt: f64) {
        let cof = self.params.centre_of_friction;
        // Twist about the centre of friction -> velocity of the object's centre (body frame).
        let vx = tw.vx + tw.omega * cof.y;
        let vy = tw.vy - tw.omega * cof.x;
        self.object.pose = integrate_body_twist(&self.object.pose, vx, vy, tw.omega, dt);
    }

    /// One substep of the quasi-static box: it moves only while pushed.
    fn push_box(&mut self, before: &RobotState, after: &RobotState, dt: f64) -> ContactMode {
        let Some((r, n, v_p)) = self.contact_motion(before, after, dt) else {
            return ContactMode::Separating;
        };
        let (tw, mode) =
            pushed_object_twist(r, n, self.params.contact_friction, v_p, self.params.c);
        if mode != ContactMode::Separating {
            self.move_object(tw, dt);
        }
        mode
    }

    /// One substep of the cylinder on its side. Free, it rolls on across its axis, slowed by
    /// rolling resistance ([`coast`]); sliding along its axis and yawing stop at once, as the
    /// box's motion does (floor friction is 8-23 times the rolling resistance). When the bumper
    /// catches up with it, the push relative to that free roll moves it quasi-statically on its
    /// rolling limit surface ([`LimitSurface::rolling`]): the contact sticks or slides on the
    /// bumper, and the cylinder's new rolling speed is what the push left it with.
    ///
    /// Left out, and said so: inertia while pushed (a push accelerates it at once), and spin
    /// about the vertical axis carried over between substeps.
    fn push_cylinder(&mut self, before: &RobotState, after: &RobotState, dt: f64) -> ContactMode {
        let decel = rolling_deceleration(
            self.params.rolling_resistance,
            self.world.object.inertia_ratio,
        );
        let axis = self.world.object.axis;
        let across = axis.rolling_direction();
        let free = coast(self.rolling_speed, decel, dt);
        let free_twist = ObjectTwist {
            vx: free * across.x,
            vy: free * across.y,
            omega: 0.0,
        };
        let mut mode = ContactMode::Separating;
        let mut twist = free_twist;
        let mut roll_bound = free.abs();
        if let Some((r, n, v_p)) = self.contact_motion(before, after, dt) {
            let v_rel = v_p - free_twist.point_velocity(r);
            let (tw, m) = pushed_twist_on(
                &self.params.rolling_surface(axis),
                r,
                n,
                self.params.contact_friction,
                v_rel,
            );
            if m != ContactMode::Separating {
                mode = m;
                twist.vx += tw.vx;
                twist.vy += tw.vy;
                twist.omega += tw.omega;
                roll_bound = roll_bound.max(v_p.dot(&across).abs());
            }
        }
        self.rolling_speed =
            carried_roll(Vector2::new(twist.vx, twist.vy).dot(&across), roll_bound);
        self.move_object(twist, dt);
        mode
    }

    /// A cylinder's rolling speed across its axis (along its own x axis when the axis is y, y
    /// when it is x), m/s (0 for a box).
    pub fn rolling_speed(&self) -> f64 {
        self.rolling_speed
    }

    /// Advances one control step with `cmd` held; returns the events of the step.
    pub fn step(&mut self, cmd: UnicycleCommand) -> Vec<SimEvent> {
        self.step_inner(cmd, None)
    }

    /// Like [`step`](Self::step), also appending the state after every substep to `substeps`
    /// (the 120 Hz stream of the real-time clock).
    pub fn step_recording(
        &mut self,
        cmd: UnicycleCommand,
        substeps: &mut Vec<Snapshot>,
    ) -> Vec<SimEvent> {
        self.step_inner(cmd, Some(substeps))
    }

    fn step_inner(
        &mut self,
        cmd: UnicycleCommand,
        mut record: Option<&mut Vec<Snapshot>>,
    ) -> Vec<SimEvent> {
        let cmd = finite_or_stop(cmd);
        let n = self.world.physics.substeps;
        let dt = self.world.physics.substep_dt();
        let t0 = self.time();
        for i in 0..n {
            self.substep(cmd, dt);
            if let Some(rec) = record.as_deref_mut() {
                let status = self.classify(&self.contact);
                rec.push(Snapshot {
                    status,
                    ..self.snapshot_at(t0 + (i + 1) as f64 * dt)
                });
            }
        }
        self.end_step()
    }

    /// Advances substep `i` (0-based) of the current control step under `cmd` and returns the
    /// state after it. This is the real-time clock's way: a command takes effect from the
    /// substep after it arrives, as on the base, not only at the next control step. After the
    /// world's `substeps` calls, [`end_step`](Self::end_step) closes the control step. Calling
    /// it with one command for every substep is [`step`](Self::step), to the bit.
    pub fn advance_substep(&mut self, cmd: UnicycleCommand, i: u32) -> Snapshot {
        let dt = self.world.physics.substep_dt();
        let t0 = self.time();
        self.substep(finite_or_stop(cmd), dt);
        let status = self.classify(&self.contact);
        Snapshot {
            status,
            ..self.snapshot_at(t0 + (i + 1) as f64 * dt)
        }
    }

    /// Closes a control step after its substeps: the step count, contact made or lost, and
    /// collisions begun during it.
    pub fn end_step(&mut self) -> Vec<SimEvent> {
        self.step_index += 1;
        let mut events = Vec::new();
        let status = self.classify(&self.contact);
        match (self.status, status) {
            (ContactStatus::OnBumper, ContactStatus::Separated) => {
                events.push(SimEvent::ContactLost {
                    reason: "separated",
                })
            }
            (ContactStatus::OnBumper, ContactStatus::OffBumper) => {
                events.push(SimEvent::ContactLost {
                    reason: "off_bumper",
                })
            }
            (ContactStatus::Separated | ContactStatus::OffBumper, ContactStatus::OnBumper) => {
                events.push(SimEvent::ContactMade)
            }
            _ => {}
        }
        self.status = status;
        let now = self.current_collisions();
        for (i, (was, is)) in self.collisions.iter().zip(&now).enumerate() {
            for (k, body) in ["robot", "object"].into_iter().enumerate() {
                if is[k] && !was[k] {
                    events.push(SimEvent::Collision { body, obstacle: i });
                }
            }
        }
        self.collisions = now;
        events
    }

    /// Whether a scan is due after the current step (LiDAR rate relative to the control rate).
    pub fn scan_due(&self) -> bool {
        let every = (1.0 / (self.world.lidar.rate_hz * self.world.physics.control_dt))
            .round()
            .max(1.0) as u64;
        self.step_index.is_multiple_of(every)
    }

    /// Ray-casts the LiDAR from the robot's pose against the obstacles (and the box, when the
    /// world says it is seen). Noise comes from its own seeded stream and never touches the physics.
    pub fn scan(&mut self) -> Scan {
        let l = &self.world.lidar;
        let fov = l.fov_deg.to_radians();
        let beams = l.beams as usize;
        let full_circle = (fov - std::f64::consts::TAU).abs() < 1e-9;
        let increment = if beams > 1 {
            if full_circle {
                fov / beams as f64
            } else {
                fov / (beams - 1) as f64
            }
        } else {
            0.0
        };
        let angle_min = if full_circle {
            -std::f64::consts::PI
        } else {
            -fov / 2.0
        };
        let pose = self.robot.pose;
        let origin = pose.position();
        let mut targets: Vec<RayTarget> = self
            .world
            .obstacles
            .iter()
            .map(|o| RayTarget::new(&o.rect(), origin))
            .collect();
        if l.sees_object {
            targets.push(RayTarget::new(&self.object_rect(), origin));
        }
        let noise = Normal::new(0.0, l.noise_std.max(0.0)).ok();
        let mut ranges = Vec::with_capacity(beams);
        // Beam directions by repeated rotation (one sin/cos per scan, not per beam).
        let (step_sin, step_cos) = increment.sin_cos();
        let a0 = pose.theta + angle_min;
        let mut dir = Vector2::new(a0.cos(), a0.sin());
        for _ in 0..beams {
            let hit = targets
                .iter()
                .filter_map(|t| t.distance(dir))
                .fold(f64::INFINITY, f64::min);
            let r = if hit.is_finite() && hit <= l.range_max {
                let noisy = match (&noise, l.noise_std > 0.0) {
                    (Some(n), true) => hit + n.sample(&mut self.lidar_rng),
                    _ => hit,
                };
                noisy.clamp(l.range_min, l.range_max) as f32
            } else {
                f32::INFINITY
            };
            ranges.push(r);
            dir = Vector2::new(
                step_cos * dir.x - step_sin * dir.y,
                step_sin * dir.x + step_cos * dir.y,
            );
        }
        Scan {
            time: self.time(),
            pose,
            angle_min,
            angle_increment: increment,
            ranges,
        }
    }

    /// A snapshot with the world's mocap-like noise applied (identity when the noise is off).
    /// Noise comes from its own seeded stream and never touches the physics.
    pub fn observe(&mut self, s: &Snapshot) -> Snapshot {
        let n = &self.world.state_noise;
        if n.position_std <= 0.0 && n.angle_std <= 0.0 {
            return *s;
        }
        let mut out = *s;
        let g = |std: f64, rng: &mut Pcg64Mcg| {
            Normal::new(0.0, std).map(|d| d.sample(rng)).unwrap_or(0.0)
        };
        out.robot.pose.x += g(n.position_std, &mut self.noise_rng);
        out.robot.pose.y += g(n.position_std, &mut self.noise_rng);
        out.robot.pose.theta =
            wrap_angle(out.robot.pose.theta + g(n.angle_std, &mut self.noise_rng));
        out.object.pose.x += g(n.position_std, &mut self.noise_rng);
        out.object.pose.y += g(n.position_std, &mut self.noise_rng);
        out.object.pose.theta =
            wrap_angle(out.object.pose.theta + g(n.angle_std, &mut self.noise_rng));
        out
    }
}

/// Robot pose that puts the robot's bumper in contact behind the box's pushed face, with the
/// robot at lateral offset `y_in_object` in the object frame and heading `robot_theta`.
pub fn robot_pose_in_contact(
    world: &WorldConfig,
    object: Pose2,
    y_in_object: f64,
    robot_theta: f64,
) -> Pose2 {
    let back = -(world.object.half_x() + world.robot.bumper_radius());
    let p = object.transform_point(Vector2::new(back, y_in_object));
    Pose2::new(p.x, p.y, robot_theta)
}
