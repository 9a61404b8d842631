//! `pushctl demo`: starts the simulator service on a loopback mesh and pushes the box with a
//! scripted command sequence in real time, printing the box's pose; writes a result JSON.
//! (The MPPI controller replaces the script when it lands.)

use anyhow::{bail, Context, Result};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use push_models::{Pose2, UnicycleCommand};
use push_models::convert::{command_to_msg, push_state_from_msg};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_proto::node::{free_loopback_endpoint, now_ns, wait_for_service, MeshArgs, Qos, Sequencer, TypedPublisher, TypedSubscriber};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `pushctl demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Length of the scripted push, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Forward speed of the push, m/s.
    #[arg(long, default_value_t = 0.3)]
    pub speed: f64,
    /// Seed of the episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// World file (default: the embedded default world).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Output folder for result.json.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
}

/// The scripted command at time `t`: straight, a gentle left arc, straight.
pub fn scripted_command(t: f64, total: f64, speed: f64) -> UnicycleCommand {
    let omega = if t > 0.4 * total && t < 0.7 * total { 0.15 } else { 0.0 };
    UnicycleCommand::new(speed, omega)
}

#[derive(Debug, Serialize)]
struct DemoResult {
    controller: &'static str,
    world: String,
    seed: u64,
    duration_s: f64,
    object_start: Pose2,
    object_end: Pose2,
    robot_end: Pose2,
    object_path_m: f64,
    robot_path_m: f64,
    states_received: u64,
    contact_lost_events: u64,
    in_contact_at_end: bool,
}

/// `pushctl demo`
pub async fn run(mesh: &MeshArgs, args: &DemoArgs) -> Result<()> {
    let endpoint = match mesh.listen.first() {
        Some(l) => l.clone(),
        None => free_loopback_endpoint()?,
    };
    let robot = mesh.robot.clone();
    keys::check_name("robot", &robot)?;
    let exe = std::env::current_exe().context("locating pushctl")?;
    let sim_mesh = MeshArgs::loopback(&robot, "peer", &[endpoint.clone()], &[]);
    let mut cmd = tokio::process::Command::new(exe);
    cmd.args(["sim", "--clock", "realtime", "--seed", &args.seed.to_string()]).args(sim_mesh.to_flags()).kill_on_drop(true);
    if let Some(w) = &args.world {
        cmd.arg("--world").arg(w);
    }
    let mut child = cmd.spawn().context("starting the simulator service")?;
    println!("simulator service started (pid {}) on {endpoint}", child.id().unwrap_or(0));

    let client = MeshArgs::loopback(&robot, "client", &[], &[endpoint.clone()]);
    let session = client.open_with_retry(Duration::from_secs(15)).await.context("joining the demo mesh")?;
    if !wait_for_service(&session, &robot, "sim", Duration::from_secs(15)).await {
        let _ = child.kill().await;
        bail!("the simulator did not come up on {endpoint} within 15 s");
    }
    let states: TypedSubscriber<msg::PushState> = TypedSubscriber::declare(&session, keys::stream(&robot, Stream::State)).await?;
    let events: TypedSubscriber<msg::EpisodeEvent> = TypedSubscriber::declare(&session, keys::stream(&robot, Stream::Events)).await?;
    let cmd_pub: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(&session, keys::stream(&robot, Stream::CmdVel), Qos::Control).await?;
    let first = states.recv_timeout(Duration::from_secs(5)).await.context("no state from the simulator")?;
    let (_, object0) = push_state_from_msg(&first.msg).context("state without robot/object")?;

    let mut seq = Sequencer::default();
    let mut ticker = tokio::time::interval(Duration::from_millis(100));
    let steps = (args.seconds * 10.0).round() as u64;
    let (mut last_robot, mut last_object) = (None::<Pose2>, None::<Pose2>);
    let (mut robot_path, mut object_path, mut n_states, mut lost) = (0.0, 0.0, 0u64, 0u64);
    let mut in_contact = false;
    println!("{:>6} {:>8} {:>8} {:>8} {:>9}  contact", "t [s]", "box x", "box y", "box θ", "robot x");
    for k in 0..=steps {
        ticker.tick().await;
        let t = k as f64 * 0.1;
        let command = if k < steps { scripted_command(t, args.seconds, args.speed) } else { UnicycleCommand::STOP };
        cmd_pub.put(&command_to_msg(&command, seq.header(now_ns(), "robot"))).await?;
        while let Some(s) = states.try_recv() {
            n_states += 1;
            if let Some((r, o)) = push_state_from_msg(&s.msg) {
                if let Some(p) = last_robot {
                    robot_path += p.distance(&r.pose);
                }
                if let Some(p) = last_object {
                    object_path += p.distance(&o.pose);
                }
                last_robot = Some(r.pose);
                last_object = Some(o.pose);
                in_contact = s.msg.contact.as_ref().is_some_and(|c| c.in_contact);
            }
        }
        while let Some(e) = events.try_recv() {
            if e.msg.kind == msg::EventKind::ContactLost as i32 {
                lost += 1;
                println!("       event: contact lost ({})", e.msg.reason);
            }
        }
        if k % 10 == 0 {
            if let (Some(o), Some(r)) = (last_object, last_robot) {
                println!("{t:>6.1} {:>8.3} {:>8.3} {:>8.3} {:>9.3}  {}", o.x, o.y, o.theta, r.x, if in_contact { "yes" } else { "no" });
            }
        }
    }
    if let Some(pid) = child.id() {
        let _ = kill(Pid::from_raw(pid as i32), Signal::SIGTERM);
    }
    let _ = tokio::time::timeout(Duration::from_secs(3), child.wait()).await;
    let _ = session.close().await;

    let (Some(object_end), Some(robot_end)) = (last_object, last_robot) else { bail!("no state received during the push") };
    let result = DemoResult {
        controller: "scripted",
        world: args.world.as_ref().map_or("default".to_string(), |p| p.display().to_string()),
        seed: args.seed,
        duration_s: args.seconds,
        object_start: object0.pose,
        object_end,
        robot_end,
        object_path_m: object_path,
        robot_path_m: robot_path,
        states_received: n_states,
        contact_lost_events: lost,
        in_contact_at_end: in_contact,
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let path = args.out.join("result.json");
    std::fs::write(&path, serde_json::to_string_pretty(&result)?).with_context(|| format!("writing {}", path.display()))?;
    println!(
        "box moved from ({:.3}, {:.3}) to ({:.3}, {:.3}), {:.2} m of path; {} states at {:.0} Hz; result in {}",
        object0.pose.x,
        object0.pose.y,
        object_end.x,
        object_end.y,
        object_path,
        n_states,
        n_states as f64 / args.seconds.max(0.1),
        path.display()
    );
    Ok(())
}
