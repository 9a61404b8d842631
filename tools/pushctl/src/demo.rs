//! `pushctl demo`: the simulator, the model server and the MPPI controller as services (separate
//! processes) on one loopback mesh; the box is pushed to the goal in real time; progress is
//! printed; a result JSON and a trajectory plot (like Figure 5.3) are written at the end. In a
//! world with obstacles the planner service joins them and builds the corridor from the LiDAR.

use anyhow::{bail, Context, Result};
use push_harness::cycles::{CycleLog, CycleStats};
use push_harness::plot::{trajectory_plot, TrajectoryPlot};
use push_harness::stack::{ServiceSpec, Stack};
use push_models::Pose2;
use push_node::convert::push_state_from_msg;
use push_node::{free_loopback_endpoint, CallbackSubscriber, MeshArgs, Received, TypedSubscriber};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use serde::Serialize;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Arguments of `pushctl demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Goal of the box, "X,Y".
    #[arg(long, value_parser = push_controller::parse_goal, default_value = "3,0")]
    pub goal: [f64; 2],
    /// Seed of the episode (hidden friction parameters) and of the controller's sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Model directory. Default: the shipped model of the world's object (`sim-box` for a box,
    /// `sim-cylinder` for a cylinder, `sim-cylinder-end` for one pushed at its end).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// World: a built-in name (default, obstacles-1, obstacles-2, cylinder, cylinder-end,
    /// plastic-box, corridor-turn, strewn, dead-end, wall-goal, slalom-a/b, door-a/b, gaps-a/b)
    /// or a world file (TOML).
    /// Default: the default world.
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// The episode's time limit, s: the controller ends the push with a timeout after this long
    /// (the demo waits 2 s more for its event).
    #[arg(long, default_value_t = 40.0)]
    pub time_limit: f64,
    /// Output folder: result.json, trajectory.png and .svg, recording.mcap (the logger's
    /// recording of the run) and logs/ (each service's log).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Precision of the network's products: bf16 (the hidden layers on AMX tiles, or with
    /// AVX512-BF16 dot products, where the CPU has them; f32 on other CPUs) or f32.
    #[arg(long, default_value = "bf16")]
    pub precision: push_models::inference::Precision,
    /// Also start the live view: open Foxglove and connect to the address printed
    /// (`--view-listen`, default ws://127.0.0.1:8765) to watch the push.
    #[arg(long)]
    pub view: bool,
    /// Where the live view listens, HOST:PORT (0.0.0.0:8765 opens it to the lab network).
    #[arg(long, default_value = "127.0.0.1:8765", requires = "view")]
    pub view_listen: String,
    /// Rehearse the lab: the simulator plays the world behind an OptiTrack Motive stand-in and
    /// a Husky A200 stand-in (run as `<robot>_world`), and the lab stack runs against them, each
    /// service its own process: the mocap service (NatNet + UKF) in place of the simulator's
    /// state, the Husky bridge in place of its commands. The push is judged on the world's truth.
    #[arg(long)]
    pub twin: bool,
    /// The twin file (the stand-ins' imperfections; their defaults when absent).
    #[arg(long, requires = "twin")]
    pub twin_config: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct DemoResult {
    goal: [f64; 2],
    success: bool,
    /// Why it counts as a success or a failure, with the threshold that decided.
    verdict: String,
    end: String,
    accuracy_m: f64,
    time_s: f64,
    seed: u64,
    world: String,
    object_start: Pose2,
    object_end: Pose2,
    path_object_m: f64,
    path_robot_m: f64,
    contact_lost_events: u64,
    states_received: u64,
    /// The logger's recording of the whole demo (MCAP).
    recording: String,
    /// The controller's control cycles (from its diagnostics).
    controller: CycleStats,
    /// The events that stopped or refused something during the push (command stale, no path,
    /// input refused, contact lost, collision), at most [`MAX_EVENTS`] of them, in order.
    events: Vec<DemoEvent>,
}

/// One event of the push, as `result.json` keeps it.
#[derive(Debug, Clone, Serialize)]
struct DemoEvent {
    /// Seconds since the services came up.
    t_s: f64,
    kind: String,
    reason: String,
    detail: String,
}

/// Events kept in `result.json`.
const MAX_EVENTS: usize = 200;

/// The same kind and reason of event is printed at most once in this many seconds.
const EVENT_PRINT_PERIOD_S: f64 = 5.0;

/// Whether an event of this kind stops the robot, refuses an input or loses the box: what the
/// terminal shows and `result.json` keeps.
fn event_matters(kind: msg::EventKind) -> bool {
    matches!(
        kind,
        msg::EventKind::CommandStale
            | msg::EventKind::Refused
            | msg::EventKind::ContactLost
            | msg::EventKind::Collision
    )
}

/// `pushctl demo`
pub async fn run(mesh: &MeshArgs, args: &DemoArgs) -> Result<()> {
    let robot = mesh.robot.clone();
    keys::check_name("robot", &robot)?;
    if !(args.time_limit.is_finite() && args.time_limit > 0.0) {
        anyhow::bail!(
            "--time-limit {} must be a positive number of seconds",
            args.time_limit
        );
    }
    // The goal is checked before anything starts: one line, exit 1.
    let world = push_models::world::WorldConfig::load_or_default(args.world.as_deref())
        .context("loading the world")?;
    if let Some(why) = push_harness::clutter::goal_problem(&world, args.goal) {
        bail!("{why}");
    }
    // On the secure mesh (`--secure DIR`) every link is mutual TLS (or passwords) and the demo's
    // router enforces the policy; a directory that does not exist yet is made first.
    let secure = mesh.secure.as_deref();
    if args.twin && secure.is_some() {
        bail!("--twin runs on the plain loopback mesh: the stand-ins have no identities of the secure mesh");
    }
    if let Some(c) = &args.twin_config {
        push_harness::twin::TwinConfig::load(Some(c))?;
    }
    // In the twin the world's services run under their own name; the lab's never see it.
    let truth = if args.twin {
        push_harness::twin::world_robot(&robot)
    } else {
        robot.clone()
    };
    if let Some(dir) = secure {
        if !dir.exists() {
            push_harness::secure::make_certs(&push_harness::secure::CertsArgs {
                out: dir.to_path_buf(),
                hosts: vec![],
                days: 30,
                identities: vec![],
                ca_name: "push demo CA".into(),
            })?;
            println!(
                "secure mesh: made a demo CA and certificates in {}",
                dir.display()
            );
        }
    }
    let endpoint = match mesh.listen.first() {
        Some(l) => l.clone(),
        None => {
            let e = free_loopback_endpoint()?;
            match (secure, mesh.secure_mode) {
                (Some(_), push_node::secure::SecureMode::Tls) => e.replacen("tcp/", "tls/", 1),
                _ => e,
            }
        }
    };
    // The demo process is the mesh's router; every service connects to it.
    let router = MeshArgs::loopback(&robot, "router", std::slice::from_ref(&endpoint), &[])
        .secured(secure, mesh.secure_mode)
        .open()
        .await
        .context("starting the demo mesh")?;
    if secure.is_some() {
        println!(
            "secure mesh on {endpoint}: every service shows its certificate, the router enforces the policy"
        );
    }
    let child_flags = MeshArgs::loopback(&robot, "client", &[], std::slice::from_ref(&endpoint))
        .secured(secure, mesh.secure_mode)
        .to_flags();
    let exe = std::env::current_exe().context("locating pushctl")?;
    let goal = format!("{},{}", args.goal[0], args.goal[1]);
    let seed = args.seed.to_string();
    let mut sim = ServiceSpec::new("sim", &["sim", "--clock", "realtime", "--seed", &seed]);
    if let Some(w) = &args.world {
        sim = sim.arg("--world").arg(w.display().to_string());
    }
    let model_dir = args
        .model
        .clone()
        .unwrap_or_else(|| PathBuf::from(shipped_model_of(&world.object)));
    let model = model_dir.display().to_string();
    // The controller asks the model server by the model's name (its card's).
    let model_name = push_models::ensemble::load(&model_dir)
        .with_context(|| format!("loading {}", model_dir.display()))?
        .1
        .name;
    // The output folder only once the inputs are known to be good: a demo that cannot start
    // leaves nothing behind.
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let recording = args.out.join("recording.mcap");
    let logs = args.out.join("logs");
    let precision = args.precision.to_string();
    let mut mppi = ServiceSpec::new(
        "mppi",
        &[
            "mppi",
            "--goal",
            &goal,
            "--remote-model",
            &model_name,
            "--model",
            &model,
            "--seed",
            &seed,
            "--time-limit",
            &args.time_limit.to_string(),
            "--precision",
            &precision,
        ],
    );
    if let Some(w) = &args.world {
        // The controller's geometry (the object's footprint, the contact terms) and limits
        // come from the same world as the simulator's.
        mppi = mppi.arg("--world-limits").arg(w.display().to_string());
    }
    let logger = ServiceSpec::new("logger", &["log", "record", "--out"])
        .arg(recording.display().to_string());
    let mut services = vec![
        ServiceSpec::new(
            "model-server",
            &["model", "serve", &model, "--precision", &precision],
        ),
        mppi,
    ];
    let world_services = if args.twin {
        let ports = push_harness::eval_twin::NatNetPorts::free()?;
        services.extend(push_harness::eval_twin::lab_io_services(
            args.world.as_deref(),
            ports,
        ));
        push_harness::eval_twin::world_services(
            args.twin_config.as_deref(),
            args.world.as_deref(),
            args.seed,
            ports,
        )
    } else {
        services.push(sim);
        Vec::new()
    };
    let world_flags =
        MeshArgs::loopback(&truth, "client", &[], std::slice::from_ref(&endpoint)).to_flags();
    if !world.obstacles.is_empty() {
        let size = format!("{},{}", world.object.width, world.object.length);
        services.insert(
            1,
            ServiceSpec::new(
                "planner",
                &["planner", "--goal", &goal, "--object-size", &size],
            ),
        );
    }
    if args.view {
        let mut view = ServiceSpec::new("view", &["view", "--ws-listen", &args.view_listen]);
        if let Some(w) = &args.world {
            view = view.arg("--world").arg(w.display().to_string());
        }
        services.insert(0, view);
    }
    // SIGTERM and SIGINT (Ctrl-C) stop every service and wait for it (the logger closes its
    // recording); from here on they are this process's to handle.
    let mut shutdown = Box::pin(push_node::shutdown_signal());
    // Each service's log goes to logs/<service>.log: the terminal shows the demo's own progress.
    // The logger first, the rest once it is up (its token goes up once it subscribes): the
    // recording holds the episode from its first state and its start event.
    let mut recorder = Stack::spawn(&exe, &[logger], &child_flags, Some(&logs))?;
    let logger_up = tokio::select! {
        up = recorder.wait_until_up(&router, &robot, Duration::from_secs(20)) => up,
        _ = &mut shutdown => Err(anyhow::anyhow!("interrupted before the push began")),
    };
    if let Err(e) = logger_up {
        recorder.stop().await;
        let _ = router.close().await;
        return Err(e.context("the logger was stopped"));
    }
    let mut world_side = match Stack::spawn(&exe, &world_services, &world_flags, Some(&logs)) {
        Ok(stack) => stack,
        Err(e) => {
            recorder.stop().await;
            return Err(e);
        }
    };
    // In the twin the world first: the lab's mocap service finds the Motive stand-in listening.
    let world_up = tokio::select! {
        up = world_side.wait_until_up(&router, &truth, Duration::from_secs(20)) => up,
        _ = &mut shutdown => Err(anyhow::anyhow!("interrupted before the push began")),
    };
    if let Err(e) = world_up {
        world_side.stop().await;
        recorder.stop().await;
        let _ = router.close().await;
        return Err(e.context("every service was stopped"));
    }
    let mut stack = match Stack::spawn(&exe, &services, &child_flags, Some(&logs)) {
        Ok(stack) => stack,
        Err(e) => {
            world_side.stop().await;
            recorder.stop().await;
            return Err(e);
        }
    };
    let started: Vec<String> = recorder
        .pids()
        .into_iter()
        .chain(world_side.pids())
        .chain(stack.pids())
        .map(|(name, pid)| format!("{name} ({pid})"))
        .collect();
    println!(
        "started {} (logs in {})",
        started.join(", "),
        logs.display()
    );
    if args.view {
        println!(
            "live view: in Foxglove, Open connection > Foxglove WebSocket > ws://{}",
            args.view_listen
        );
    }
    let up = tokio::select! {
        up = stack.wait_until_up(&router, &robot, Duration::from_secs(20)) => up,
        _ = &mut shutdown => Err(anyhow::anyhow!("interrupted before the push began")),
    };
    if let Err(e) = up {
        stack.stop().await;
        world_side.stop().await;
        recorder.stop().await;
        let _ = router.close().await;
        return Err(e.context("every service was stopped"));
    }
    // The push as the world had it (in the twin: the truth, not the lab's estimate).
    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(&router, keys::stream(&truth, Stream::State)).await?;
    let events: TypedSubscriber<msg::EpisodeEvent> =
        TypedSubscriber::declare(&router, keys::stream(&truth, Stream::Events)).await?;
    // In the twin the controller's verdicts come on the lab's keys.
    let lab_events: Option<TypedSubscriber<msg::EpisodeEvent>> = if args.twin {
        Some(TypedSubscriber::declare(&router, keys::stream(&robot, Stream::Events)).await?)
    } else {
        None
    };
    let cycles = std::sync::Arc::new(std::sync::Mutex::new(CycleLog::default()));
    let sink = cycles.clone();
    let _diagnostics = CallbackSubscriber::declare(
        &router,
        keys::stream(&robot, Stream::MppiDiag),
        move |d: Received<msg::ControllerDiagnostics>| {
            if let Ok(mut log) = sink.lock() {
                log.observe(&d.msg);
            }
        },
    )
    .await?;
    let _chain = if args.twin {
        Some(push_harness::eval_twin::listen_to_the_chain(&router, &robot, cycles.clone()).await?)
    } else {
        None
    };
    let start = Instant::now();
    let (mut robot_path, mut object_path) = (Vec::<Pose2>::new(), Vec::<Pose2>::new());
    let (mut lost, mut n_states) = (0u64, 0u64);
    let mut end = "timeout".to_string();
    let mut end_pose: Option<Pose2> = None;
    let mut last_print = -1.0;
    let mut kept_events: Vec<DemoEvent> = Vec::new();
    let mut printed: std::collections::HashMap<(i32, String), f64> = Default::default();
    println!(
        "{:>6} {:>8} {:>8} {:>8} {:>9}",
        "t [s]", "box x", "box y", "box θ", "to goal"
    );
    'outer: while start.elapsed().as_secs_f64() < args.time_limit + 2.0 {
        while let Some(s) = states.try_recv() {
            if let Some((r, o)) = push_state_from_msg(&s.msg) {
                n_states += 1;
                if n_states % 12 == 1 {
                    robot_path.push(r.pose);
                    object_path.push(o.pose);
                }
            }
        }
        while let Some(e) = events
            .try_recv()
            .or_else(|| lab_events.as_ref().and_then(|l| l.try_recv()))
        {
            let kind = msg::EventKind::try_from(e.msg.kind).unwrap_or(msg::EventKind::Unspecified);
            if event_matters(kind) {
                let t = start.elapsed().as_secs_f64();
                if kept_events.len() < MAX_EVENTS {
                    kept_events.push(DemoEvent {
                        t_s: t,
                        kind: push_view::scene::event_name(kind).to_string(),
                        reason: e.msg.reason.clone(),
                        detail: e.msg.detail.clone(),
                    });
                }
                let last = printed
                    .entry((e.msg.kind, e.msg.reason.clone()))
                    .or_insert(-1e9);
                if t - *last >= EVENT_PRINT_PERIOD_S {
                    *last = t;
                    let text = push_view::scene::event_text(
                        e.msg.episode,
                        kind,
                        &e.msg.reason,
                        &e.msg.detail,
                    );
                    println!("{t:>6.1} event: {text}");
                }
            }
            match kind {
                msg::EventKind::ContactLost => lost += 1,
                msg::EventKind::Collision => {
                    end = "collision".into();
                    break 'outer;
                }
                msg::EventKind::GoalReached | msg::EventKind::Timeout => {
                    println!("       event: {} ({})", e.msg.reason, e.msg.detail);
                    end = e.msg.reason.clone();
                    // The end is where the controller judged it: the event's box pose (in the
                    // twin that is the lab's estimate: the world's last state judges).
                    if !args.twin {
                        end_pose = e.msg.object.as_ref().map(|p| Pose2::new(p.x, p.y, p.theta));
                    }
                    break 'outer;
                }
                _ => {}
            }
        }
        let t = start.elapsed().as_secs_f64();
        if t - last_print >= 1.0 {
            if let Some(o) = object_path.last() {
                println!(
                    "{t:>6.1} {:>8.3} {:>8.3} {:>8.3} {:>9.3}",
                    o.x,
                    o.y,
                    o.theta,
                    (o.x - args.goal[0]).hypot(o.y - args.goal[1])
                );
                last_print = t;
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(20)) => {}
            _ = &mut shutdown => {
                println!("       interrupted: stopping every service");
                end = "interrupted".into();
                break 'outer;
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    // The logger last: it records the others' last messages, then closes the file.
    stack.stop().await;
    world_side.stop().await;
    recorder.stop().await;
    let _ = router.close().await;
    let (Some(first), Some(last)) = (
        object_path.first().copied(),
        end_pose.or(object_path.last().copied()),
    ) else {
        if end == "interrupted" {
            bail!("interrupted by a signal before any state arrived: every service was stopped");
        }
        bail!("no state received")
    };
    let accuracy = (last.x - args.goal[0]).hypot(last.y - args.goal[1]);
    let (success, why) = verdict(&end, lost, accuracy, args.time_limit);
    let result = DemoResult {
        goal: args.goal,
        success,
        verdict: why,
        end,
        accuracy_m: accuracy,
        time_s: elapsed,
        seed: args.seed,
        world: args
            .world
            .as_ref()
            .map_or("default".into(), |p| p.display().to_string()),
        object_start: first,
        object_end: last,
        path_object_m: push_models::path_length(&object_path),
        path_robot_m: push_models::path_length(&robot_path),
        contact_lost_events: lost,
        states_received: n_states,
        recording: recording.display().to_string(),
        controller: cycles
            .lock()
            .map(|c| c.stats())
            .unwrap_or_else(|_| CycleLog::default().stats()),
        events: kept_events,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(
        args.out.join("result.json"),
        serde_json::to_string_pretty(&result)?,
    )?;
    let obstacles = push_harness::clutter::obstacle_rects(&world);
    let title = format!(
        "Demo: {} to ({}, {}) in the {} world, {}: {:.3} m from the goal after {:.1} s",
        world.object.shape.as_str(),
        args.goal[0],
        args.goal[1],
        result.world,
        result.verdict,
        accuracy,
        elapsed
    );
    trajectory_plot(
        &args.out.join("trajectory.png"),
        &TrajectoryPlot {
            title: &title,
            robot: &robot_path,
            object: &object_path,
            object_name: world.object.shape.as_str(),
            goal: args.goal,
            box_half: [world.object.half_x(), world.object.half_y()],
            outline_every: 10,
            obstacles: &obstacles,
            corridor: &[],
            extra_objects: &[],
            extra_robots: &[],
        },
    )?;
    println!(
        "recording: {} (pushctl log info / pushctl replay)",
        recording.display()
    );
    println!(
        "{}: {} at ({:.3}, {:.3}), {:.3} m from the goal after {:.1} s; result in {}",
        result.verdict,
        world.object.shape.as_str(),
        last.x,
        last.y,
        accuracy,
        elapsed,
        args.out.display()
    );
    println!("controller: {}", result.controller.line());
    // A failed push is a failed job: the exit status says so (result.json and the plot are
    // written all the same).
    if !result.success {
        bail!("the push failed: {}", result.verdict);
    }
    Ok(())
}

/// Success or failure, and why: the rule of `pushctl eval` (a push that ended reached or stalled,
/// kept the box on the bumper and ended within 0.2 m of the goal, the thesis's Table 5.2
/// threshold), said with the part that decided.
fn verdict(end: &str, contact_lost: u64, accuracy: f64, time_limit: f64) -> (bool, String) {
    const THRESHOLD: f64 = 0.2;
    if end == "timeout" {
        return (
            false,
            format!("failure (timeout: the episode's {time_limit} s limit ran out)"),
        );
    }
    if end == "collision" {
        return (false, "failure (collision)".into());
    }
    if end == "interrupted" {
        return (false, "failure (interrupted by a signal)".into());
    }
    if contact_lost > 0 {
        return (
            false,
            format!("failure (contact lost {contact_lost} times)"),
        );
    }
    if accuracy >= THRESHOLD {
        return (
            false,
            format!(
                "failure ({end}, but {accuracy:.3} m from the goal: success needs < {THRESHOLD} m)"
            ),
        );
    }
    (true, format!("success ({end}, within {THRESHOLD} m)"))
}

/// The shipped model trained on `object` (found from any working directory by the model loader).
fn shipped_model_of(object: &push_models::world::ObjectParams) -> &'static str {
    use push_models::world::{CylinderAxis, ObjectShape};
    match (object.shape, object.axis) {
        (ObjectShape::Box, _) => "models/trained/sim-box",
        (ObjectShape::Cylinder, CylinderAxis::Y) => "models/trained/sim-cylinder",
        (ObjectShape::Cylinder, CylinderAxis::X) => "models/trained/sim-cylinder-end",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_world_without_a_model_given_gets_the_model_of_its_object() {
        use push_models::world::{ObjectShape, WorldConfig};
        for (world, shape) in [
            ("default", ObjectShape::Box),
            ("plastic-box", ObjectShape::Box),
            ("cylinder", ObjectShape::Cylinder),
            ("cylinder-end", ObjectShape::Cylinder),
        ] {
            let w = WorldConfig::load_or_default(Some(std::path::Path::new(world))).unwrap();
            assert_eq!(w.object.shape, shape, "{world}");
            let dir = PathBuf::from(shipped_model_of(&w.object));
            let (_, card) = push_models::ensemble::load(&dir).unwrap();
            // The card names the object it learned (the box's card predates the field).
            let learned_object = |field: &str| {
                card.dataset
                    .get("object")
                    .and_then(|o| o.get(field))
                    .and_then(|s| s.as_str())
                    .map(str::to_owned)
            };
            let learned = learned_object("shape").unwrap_or_else(|| "box".into());
            assert_eq!(learned, shape.as_str(), "{world}: {}", card.name);
            // And which way a cylinder lay (cards before the field: across the push).
            if shape == ObjectShape::Cylinder {
                let axis = learned_object("axis").unwrap_or_else(|| "y".into());
                let want = serde_json::to_value(w.object.axis).unwrap();
                assert_eq!(Some(axis.as_str()), want.as_str(), "{world}: {}", card.name);
            }
        }
    }

    #[test]
    fn the_verdict_names_what_decided_it() {
        assert_eq!(
            verdict("reached", 0, 0.03, 40.0),
            (true, "success (reached, within 0.2 m)".into())
        );
        let (ok, why) = verdict("timeout", 0, 0.033, 40.0);
        assert!(!ok && why.contains("40 s limit"), "{why}");
        let (ok, why) = verdict("stalled", 0, 0.25, 40.0);
        assert!(!ok && why.contains("< 0.2 m"), "{why}");
        assert!(!verdict("reached", 2, 0.01, 40.0).0);
    }
}
