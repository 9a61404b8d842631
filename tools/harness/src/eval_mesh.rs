//! The same episodes as the in-process harness, driven through the services over a loopback Zenoh
//! mesh, with this harness resetting the simulator to the run's start poses, setting the goal and
//! recording the states it publishes.
//!
//! - `pushctl eval --mesh` ([`run_episode_mesh`]): the simulator service in lockstep and the MPPI
//!   service (in-process rollouts), each on its own session in this process. A seed gives the same
//!   result both ways (the test `tests/tests/eval_mesh.rs` checks it), which is what makes the
//!   fast in-process evaluation stand for the services.
//! - `pushctl eval --realtime` ([`run_episode_realtime`]): every service its own process, as on the
//!   robot: the simulator on its real-time clock, the model server, the MPPI controller (rollouts
//!   on the model server, in-process when it is late, K cut when a cycle would overrun) and, in a
//!   world with obstacles, the planner. Here the controller's time is not free: a slow cycle
//!   means the robot drove on the previous command, as it would on the real base.

use crate::cycles::CycleLog;
use crate::eval::{finish, initial_poses, RunRecord, Suite};
use crate::stack::{ServiceSpec, Stack};
use anyhow::{bail, Context, Result};
use push_controller::service::ServiceConfig;
use push_controller::MppiConfig;
use push_models::inference::{Precision, Predictor};
use push_models::world::WorldConfig;
use push_models::Pose2;
use push_node::convert::{command_from_msg, push_state_from_msg};
use push_node::{
    free_loopback_endpoint, query, wait_for_service, CallbackSubscriber, MeshArgs, Node, Qos,
    Received, Sequencer, TypedPublisher, TypedSubscriber,
};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_sim::clock::ClockKind;
use push_sim::physics::ContactStatus;
use push_sim::Simulator;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

const ROBOT: &str = "evalbot";

/// How long one episode may take on the wall clock before the harness gives up: the lockstep
/// loop runs at the controller's 10 Hz.
fn wall_limit(suite: &Suite) -> Duration {
    Duration::from_secs_f64(suite.time_limit * 1.5 + 20.0)
}

/// One episode through the services. Runs must be sequential (each starts its own services).
pub async fn run_episode_mesh(
    world: &WorldConfig,
    suite: &Suite,
    goal: [f64; 2],
    run: usize,
    mppi: MppiConfig,
    predictor: &Predictor,
) -> Result<RunRecord> {
    let seed = suite.seed + run as u64;
    let (robot0, object0) = initial_poses(world, &suite.initial, seed);
    let endpoint = free_loopback_endpoint()?;
    let listen = MeshArgs::loopback(ROBOT, "peer", std::slice::from_ref(&endpoint), &[]);
    let join = MeshArgs::loopback(ROBOT, "peer", &[], std::slice::from_ref(&endpoint));
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };

    let sim_node = Node::start(&listen, "sim").await?;
    let sim = Simulator::new(world.clone(), seed);
    let sim_task = tokio::spawn({
        let rx = stop_rx.clone();
        async move {
            let r = push_sim::service::run(&sim_node, sim, ClockKind::Lockstep, stopped(rx)).await;
            let _ = sim_node.close().await;
            r
        }
    });
    let mppi_node = Node::start(&join, "mppi").await?;
    let cfg = ServiceConfig {
        mppi: MppiConfig { seed, ..mppi },
        rules: suite.rules(),
        remote_model: None,
        goal: None,
        // In lockstep the simulator waits for the controller, so a state's wall-clock age says
        // nothing about the robot: a cycle slowed by a loaded machine must not turn into a stop
        // command (which the simulator would then execute, and the run would no longer be the
        // in-process one). The real-time stack keeps the 0.25 s of the base's own timeout.
        state_timeout: 2.0,
        substeps: world.physics.substeps as usize,
        limits: world.robot.limits,
        geometry: world.push_geometry(),
        // In lockstep the controller's time is free: every cycle draws the configured K, as the
        // in-process evaluation does.
        deadline: push_controller::deadline::DeadlineConfig {
            adaptive: false,
            ..Default::default()
        },
        envelope: push_models::envelope::Envelope::default(),
        precision: None,
    };
    let mppi_task = tokio::spawn({
        let rx = stop_rx.clone();
        let predictor = predictor.clone();
        async move {
            let r =
                push_controller::service::run(&mppi_node, cfg, Some(predictor), stopped(rx)).await;
            let _ = mppi_node.close().await;
            r
        }
    });
    let harness = join.open_with_retry(Duration::from_secs(5)).await?;
    let result = drive(
        &harness,
        Sides::ONE,
        world,
        suite,
        goal,
        run,
        seed,
        (robot0, object0),
        &["sim", "mppi"],
    )
    .await
    .map(|d| d.record);
    let _ = stop_tx.send(true);
    let _ = sim_task.await;
    let _ = mppi_task.await;
    let _ = harness.close().await;
    result
}

/// What the services need to run an episode in real time, one process each.
#[derive(Debug, Clone)]
pub struct RealtimeStack {
    /// The `pushctl` binary.
    pub exe: PathBuf,
    /// The model directory (the model server's and the controller's fallback).
    pub model: PathBuf,
    /// The model's name (its card's), which the controller asks the model server for.
    pub model_name: String,
    /// The MPPI settings file the controller reads (the evaluation's settings; the seed is a
    /// flag).
    pub mppi_config: PathBuf,
    /// The planner settings file, if the suite names one.
    pub planner_config: Option<PathBuf>,
    /// Precision of the network's products, on the server and in the fallback.
    pub precision: Precision,
    /// Where each run's service logs go (`<logs>/<goal>_<run>/<service>.log`).
    pub logs: PathBuf,
}

/// One episode with every service its own process and the simulator on its real-time clock.
/// `world_arg` is the world as the suite names it (a built-in name or a file), handed to the
/// services; `world` is it loaded. Runs must be sequential: each starts its own stack, and the
/// cycles of two stacks would compete for the cores.
pub async fn run_episode_realtime(
    stack: &RealtimeStack,
    world_arg: Option<&Path>,
    world: &WorldConfig,
    suite: &Suite,
    goal: [f64; 2],
    run: usize,
) -> Result<RunRecord> {
    let seed = suite.seed + run as u64;
    let (robot0, object0) = initial_poses(world, &suite.initial, seed);
    let endpoint = free_loopback_endpoint()?;
    let router = MeshArgs::loopback(ROBOT, "router", std::slice::from_ref(&endpoint), &[])
        .open()
        .await
        .context("starting the evaluation's mesh")?;
    let flags =
        MeshArgs::loopback(ROBOT, "client", &[], std::slice::from_ref(&endpoint)).to_flags();
    let services = realtime_services(stack, world_arg, world, suite, seed);
    let logs = stack.logs.join(format!("{}_{}_{}", goal[0], goal[1], run));
    let result = async {
        let mut procs = Stack::spawn(&stack.exe, &services, &flags, Some(&logs))?;
        let up = procs
            .wait_until_up(&router, ROBOT, Duration::from_secs(30))
            .await;
        // The stack has waited for every service; `drive` need not wait again.
        let driven = match up {
            Ok(()) => {
                drive(
                    &router,
                    Sides::ONE,
                    world,
                    suite,
                    goal,
                    run,
                    seed,
                    (robot0, object0),
                    &[],
                )
                .await
            }
            Err(e) => Err(e),
        };
        procs.stop().await;
        let d = driven.with_context(|| format!("service logs in {}", logs.display()))?;
        let mut rec = d.record;
        rec.cycles = Some(d.cycles);
        Ok(rec)
    }
    .await;
    let _ = router.close().await;
    result
}

/// The services of a real-time episode, in the order they start.
pub(crate) fn realtime_services(
    stack: &RealtimeStack,
    world_arg: Option<&Path>,
    world: &WorldConfig,
    suite: &Suite,
    seed: u64,
) -> Vec<ServiceSpec> {
    let model = stack.model.display().to_string();
    let precision = stack.precision.to_string();
    let seed = seed.to_string();
    let with_world = |s: ServiceSpec, flag: &str| match world_arg {
        Some(w) => s.arg(flag).arg(w.display().to_string()),
        None => s,
    };
    let mut services = vec![
        with_world(
            ServiceSpec::new(
                "model-server",
                &["model", "serve", &model, "--precision", &precision],
            ),
            "--world",
        ),
        with_world(
            ServiceSpec::new(
                "mppi",
                &[
                    "mppi",
                    "--model",
                    &model,
                    "--remote-model",
                    &stack.model_name,
                    "--precision",
                    &precision,
                    "--seed",
                    &seed,
                    "--time-limit",
                    &suite.time_limit.to_string(),
                    "--stall-radius",
                    &suite.stall_radius.to_string(),
                ],
            )
            .arg("--config")
            .arg(stack.mppi_config.display().to_string()),
            "--world-limits",
        ),
    ];
    if !world.obstacles.is_empty() {
        let size = format!("{},{}", world.object.width, world.object.length);
        let mut planner = ServiceSpec::new("planner", &["planner", "--object-size", &size]);
        if let Some(c) = &stack.planner_config {
            planner = planner.arg("--config").arg(c.display().to_string());
        }
        services.push(planner);
    }
    services.push(with_world(
        ServiceSpec::new("sim", &["sim", "--clock", "realtime", "--seed", &seed]),
        "--world",
    ));
    services
}

/// What [`drive`] saw of an episode.
pub(crate) struct Driven {
    /// The run.
    pub record: RunRecord,
    /// The controller's cycles.
    pub cycles: crate::cycles::CycleStats,
}

/// Whose keys an episode is driven and scored on: the same robot for the simulator's own
/// stack; in the twin the world (truth, reset, the simulator's events) and the lab stack (goal,
/// commands, corridors, diagnostics, the controller's events) apart.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sides<'a> {
    /// The world's robot name.
    pub world: &'a str,
    /// The lab stack's.
    pub lab: &'a str,
}

impl Sides<'_> {
    /// The simulator's own stack: one robot.
    pub(crate) const ONE: Sides<'static> = Sides {
        world: ROBOT,
        lab: ROBOT,
    };

    fn twin(&self) -> bool {
        self.world != self.lab
    }
}

/// How far the lab's estimate may be from the start it was reset to before the goal goes out, m.
const ESTIMATE_SETTLED_M: f64 = 0.02;

/// Waits until the lab's state (the mocap service's estimate) has both bodies within
/// [`ESTIMATE_SETTLED_M`] of the start: the filter has followed the reset's jump.
/// `world_states` is drained meanwhile: a subscriber's queue that fills up holds up the router
/// (this process) and with it every stream of the mesh.
async fn wait_for_estimate(
    session: &push_node::zenoh::Session,
    lab: &str,
    start: (Pose2, Pose2),
    world_states: &TypedSubscriber<msg::PushState>,
) -> Result<()> {
    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(session, keys::stream(lab, Stream::State)).await?;
    let until = tokio::time::Instant::now() + Duration::from_secs(10);
    let near = |a: Pose2, b: Pose2| (a.x - b.x).hypot(a.y - b.y) < ESTIMATE_SETTLED_M;
    let mut settled = 0;
    while tokio::time::Instant::now() < until {
        while world_states.try_recv().is_some() {}
        let Some(s) = states.recv_timeout(Duration::from_millis(500)).await else {
            continue;
        };
        if let Some((r, o)) = push_state_from_msg(&s.msg) {
            settled = if near(r.pose, start.0) && near(o.pose, start.1) {
                settled + 1
            } else {
                0
            };
            if settled >= 3 {
                return Ok(());
            }
        }
    }
    bail!("the lab's state estimate never settled at the start pose (is the mocap stream up?)")
}

#[allow(clippy::too_many_arguments)]
pub(crate) async fn drive(
    session: &push_node::zenoh::Session,
    sides: Sides<'_>,
    world: &WorldConfig,
    suite: &Suite,
    goal: [f64; 2],
    run: usize,
    seed: u64,
    start: (Pose2, Pose2),
    await_services: &[&str],
) -> Result<Driven> {
    for service in await_services {
        if !wait_for_service(session, sides.lab, service, Duration::from_secs(10)).await {
            bail!("{service} did not come up on the loopback mesh");
        }
    }
    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(session, keys::stream(sides.world, Stream::State)).await?;
    let corridors: TypedSubscriber<msg::Corridor> =
        TypedSubscriber::declare(session, keys::stream(sides.lab, Stream::Corridor)).await?;
    let cycles = Arc::new(Mutex::new(CycleLog::default()));
    let sink = cycles.clone();
    let _diagnostics = CallbackSubscriber::declare(
        session,
        keys::stream(sides.lab, Stream::MppiDiag),
        move |d: Received<msg::ControllerDiagnostics>| {
            if let Ok(mut log) = sink.lock() {
                log.observe(&d.msg);
            }
        },
    )
    .await?;
    let _chain = if sides.twin() {
        Some(crate::eval_twin::listen_to_the_chain(session, sides.lab, cycles.clone()).await?)
    } else {
        None
    };
    let events: TypedSubscriber<msg::EpisodeEvent> =
        TypedSubscriber::declare(session, keys::stream(sides.world, Stream::Events)).await?;
    // In the twin the controller's verdicts come on the lab's keys (and name no episode of the
    // world's).
    let lab_events: Option<TypedSubscriber<msg::EpisodeEvent>> = if sides.twin() {
        Some(TypedSubscriber::declare(session, keys::stream(sides.lab, Stream::Events)).await?)
    } else {
        None
    };
    let lab_event = || async {
        match &lab_events {
            Some(l) => l.recv().await,
            None => std::future::pending().await,
        }
    };
    // The controller's commands, for the traces: each state is paired with the newest command
    // heard before it (the one in effect, give or take the way over the mesh).
    let commands: TypedSubscriber<msg::VelocityCommand> =
        TypedSubscriber::declare(session, keys::stream(sides.lab, Stream::CmdVel)).await?;
    let mut command = push_models::UnicycleCommand::default();
    let goal_pub: TypedPublisher<msg::Goal> = TypedPublisher::declare(
        session,
        keys::stream(sides.lab, Stream::Goal),
        Qos::Reliable,
    )
    .await?;
    let pose = |p: Pose2| {
        Some(msg::Pose2D {
            x: p.x,
            y: p.y,
            theta: p.theta,
        })
    };
    let mut seq = Sequencer::default();
    let reset = msg::ResetRequest {
        header: Some(seq.header(0, "world")),
        seed,
        has_start: true,
        robot: pose(start.0),
        object: pose(start.1),
    };
    // The liveliness token comes up with the node, the reset queryable a moment later: retry
    // (bounded) until the simulator answers.
    let mut tries = 0;
    let reply: msg::ResetReply = loop {
        match query(
            session,
            &keys::stream(sides.world, Stream::SimReset),
            &reset,
            Duration::from_secs(5),
        )
        .await
        {
            Ok(r) => break r,
            Err(e) if tries < 50 => {
                tries += 1;
                tracing::debug!(error = %e, tries, "simulator reset not answered yet");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => return Err(e).context("resetting the simulator"),
        }
    };
    if !reply.error.is_empty() {
        bail!("reset refused: {}", reply.error);
    }
    let episode = reply.episode;
    let mut reset_ns = reply.header.as_ref().map_or(0, |h| h.stamp_ns);
    if sides.twin() {
        // The lab knows only what the mocap stream tells it: the goal goes out once its estimate
        // has followed the reset, and the episode's clock starts then.
        wait_for_estimate(session, sides.lab, start, &states).await?;
        reset_ns = states
            .recv_timeout(Duration::from_secs(2))
            .await
            .and_then(|s| s.msg.header.map(|h| h.stamp_ns))
            .context("the world's state stream stopped")?;
        while states.try_recv().is_some() {}
    }
    goal_pub
        .put(&msg::Goal {
            header: Some(seq.header(0, "world")),
            x: goal[0],
            y: goal[1],
            tolerance: 0.0,
        })
        .await?;

    let mut steps: Vec<Step> = Vec::new();
    let mut plans = Plans::default();
    let deadline = tokio::time::Instant::now() + wall_limit(suite);
    let (outcome, at) = loop {
        tokio::select! {
            c = corridors.recv() => {
                if let Some(c) = c {
                    plans.observe(&c.msg);
                }
            }
            c = commands.recv() => {
                if let Some(c) = c {
                    command = command_from_msg(&c.msg);
                }
            }
            s = states.recv() => {
                let Some(s) = s else { bail!("state stream closed") };
                if let Some(step) = Step::of(&s.msg, episode, command) {
                    steps.push(step);
                }
            }
            e = events.recv() => {
                let Some(e) = e else { bail!("event stream closed") };
                if e.msg.episode != episode {
                    continue;
                }
                if let Some(end) = episode_end(&e.msg) {
                    break end;
                }
            }
            e = lab_event() => {
                let Some(e) = e else { bail!("event stream closed") };
                if let Some((outcome, _)) = episode_end(&e.msg) {
                    // The controller ended the episode on its estimate: the run ends on the
                    // world's newest state.
                    break (outcome, steps.last().map(|s| pose_msg(s.object)));
                }
            }
            _ = tokio::time::sleep_until(deadline) => bail!("run {run}: no end of episode within {:?}", wall_limit(suite)),
        }
    };
    // The episode ended on the state whose object pose the event carries; states published after
    // it (the stop command steps the lockstep simulator once more) are not part of the run. The
    // event may overtake its state on the wire, so wait for it briefly.
    let at = at.context("end-of-episode event without the object pose")?;
    let is_end =
        |st: &Step| st.object.x == at.x && st.object.y == at.y && st.object.theta == at.theta;
    let until = tokio::time::Instant::now() + Duration::from_secs(2);
    while !steps.iter().any(is_end) && tokio::time::Instant::now() < until {
        if let Some(step) = states
            .recv_timeout(Duration::from_millis(200))
            .await
            .and_then(|s| Step::of(&s.msg, episode, command))
        {
            steps.push(step);
        }
    }
    let end = steps
        .iter()
        .position(is_end)
        .context("the episode's last state never arrived")?;
    steps.truncate(end + 1);
    let last = steps.last().context("no state recorded")?;
    let half = world.robot.bumper_half_angle_deg.to_radians();
    let status = match &last.contact {
        Some(c) if c.in_contact && c.bumper_angle.abs() <= half => ContactStatus::OnBumper,
        Some(c) if c.in_contact => ContactStatus::OffBumper,
        _ => ContactStatus::Separated,
    };
    // The simulator stamps its episode's time (whole control steps) after the reset's stamp;
    // counting the steps and multiplying by the period, as the in-process harness does
    // (`Simulator::time`), gives the same f64 to the bit (nanoseconds × 1e-9 would not: 7.5 s
    // came back as 7.500000000000001).
    let dt = world.physics.control_dt;
    let time = (last.stamp_ns.saturating_sub(reset_ns) as f64 / 1e9 / dt).round() * dt;
    let robot_path = steps.iter().map(|s| s.robot).collect();
    let object_path = steps.iter().map(|s| s.object).collect();
    let step_commands = steps.iter().map(|s| s.command).collect();
    let collision = outcome == "collision";
    let mut record = finish(
        suite,
        goal,
        "mppi",
        run,
        seed,
        outcome,
        status,
        robot_path,
        object_path,
        step_commands,
        time,
    );
    record.path_t_s = steps
        .iter()
        .map(|s| s.stamp_ns.saturating_sub(reset_ns) as f64 / 1e9)
        .collect();
    record.collision = collision;
    record.plans = plans.count;
    record.corridor = plans.first;
    let cycles = cycles
        .lock()
        .map(|c| c.stats())
        .unwrap_or_else(|_| CycleLog::default().stats());
    Ok(Driven { record, cycles })
}

/// The outcome and the object's pose of an event that ends an episode.
fn episode_end(e: &msg::EpisodeEvent) -> Option<(String, Option<msg::Pose2D>)> {
    match msg::EventKind::try_from(e.kind).unwrap_or(msg::EventKind::Unspecified) {
        msg::EventKind::GoalReached | msg::EventKind::Timeout => Some((e.reason.clone(), e.object)),
        msg::EventKind::ContactLost => Some(("contact_lost".to_string(), e.object)),
        msg::EventKind::Collision => Some(("collision".to_string(), e.object)),
        _ => None,
    }
}

fn pose_msg(p: Pose2) -> msg::Pose2D {
    msg::Pose2D {
        x: p.x,
        y: p.y,
        theta: p.theta,
    }
}

/// The corridors the planner published: how many different ones (it re-sends an unchanged
/// corridor every second) and the first one's circles (x, y, r) for the plot.
#[derive(Default)]
struct Plans {
    count: usize,
    last: Vec<msg::CorridorPoint>,
    first: Vec<[f64; 3]>,
}

impl Plans {
    fn observe(&mut self, c: &msg::Corridor) {
        if c.status != msg::CorridorStatus::Ok as i32 || c.path.is_empty() || c.path == self.last {
            return;
        }
        self.count += 1;
        self.last = c.path.clone();
        if self.first.is_empty() {
            self.first = c.path.iter().map(|p| [p.x, p.y, p.radius]).collect();
        }
    }
}

/// One recorded state of the episode.
struct Step {
    robot: Pose2,
    object: Pose2,
    stamp_ns: u64,
    contact: Option<msg::ContactInfo>,
    /// The newest command heard before this state.
    command: push_models::UnicycleCommand,
}

impl Step {
    fn of(m: &msg::PushState, episode: u64, command: push_models::UnicycleCommand) -> Option<Step> {
        if m.episode != episode {
            return None;
        }
        let (r, o) = push_state_from_msg(m)?;
        Some(Step {
            robot: r.pose,
            object: o.pose,
            stamp_ns: m.header.as_ref().map_or(0, |h| h.stamp_ns),
            contact: m.contact.clone(),
            command,
        })
    }
}
