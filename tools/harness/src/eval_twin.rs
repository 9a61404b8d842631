//! `pushctl eval --twin`: the episodes through the lab's loop, with the simulator as the world
//! ([`crate::twin`]). Every service is its own process on one loopback mesh: on the world's side
//! (`<robot>_world`) the simulator on its real-time clock, the Motive stand-in and the A200
//! stand-in; on the lab's side the model server, MPPI, the planner among obstacles, the mocap
//! service (NatNet client + UKF) and the Husky bridge, exactly as `pushctl launch` starts them on
//! the lab machine. The harness resets the world, waits until the lab's estimate has followed,
//! sets the goal, and scores the run on the world's truth; the lab's side never sees it.

use crate::eval::{initial_poses, RunRecord, Suite};
use crate::eval_mesh::{drive, realtime_services, RealtimeStack, Sides};
use crate::stack::{ServiceSpec, Stack};
use crate::twin::world_robot;
use anyhow::{Context, Result};
use push_models::world::WorldConfig;
use push_node::{free_loopback_endpoint, MeshArgs};
use push_node::{CallbackSubscriber, Received};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The lab's robot name in a twin run.
const LAB: &str = "evalbot";

/// What a twin episode needs beyond the real-time stack's.
#[derive(Debug, Clone)]
pub struct TwinStack {
    /// The lab's services, as a real-time run starts them.
    pub realtime: RealtimeStack,
    /// The twin file the stand-ins read (their defaults when absent).
    pub twin_config: Option<PathBuf>,
}

/// The UDP ports the NatNet link of a twin uses on loopback: the stand-in's command port and
/// the mocap service's data port.
#[derive(Debug, Clone, Copy)]
pub struct NatNetPorts {
    /// The Motive stand-in's command port.
    pub command: u16,
    /// The port frames go to on the mocap service's side.
    pub data: u16,
}

impl NatNetPorts {
    /// Two free ports.
    pub fn free() -> Result<NatNetPorts> {
        Ok(NatNetPorts {
            command: free_udp_port()?,
            data: free_udp_port()?,
        })
    }
}

/// A UDP port on loopback that was free a moment ago.
pub fn free_udp_port() -> Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .context("finding a free UDP port")?
        .port())
}

/// Listeners that time the latency chain's last link into `log`: the controller's commands on
/// the lab's mesh (`push/<lab>/cmd_vel`, their stamps) and their arrival on the robot's ROS side
/// (the A200's `cmd_vel`, as `ros2 topic echo` would hear it). Dropping them stops listening.
pub struct ChainListeners {
    _mesh: CallbackSubscriber,
    _ros: push_node::zenoh::pubsub::Subscriber<()>,
}

/// Starts the [`ChainListeners`] on `session`.
pub async fn listen_to_the_chain(
    session: &push_node::zenoh::Session,
    lab: &str,
    log: Arc<Mutex<crate::cycles::CycleLog>>,
) -> Result<ChainListeners> {
    let sink = log.clone();
    let mesh = CallbackSubscriber::declare(
        session,
        keys::stream(lab, Stream::CmdVel),
        move |c: Received<msg::VelocityCommand>| {
            if let (Ok(mut l), Some(h)) = (sink.lock(), c.msg.header.as_ref()) {
                l.observe_mesh_command(h.stamp_ns);
            }
        },
    )
    .await?;
    let key = push_husky_bridge::BridgeConfig::default()
        .naming()
        .subscribe_key("cmd_vel", "geometry_msgs/msg/TwistStamped")?;
    let ros = session
        .declare_subscriber(key)
        .callback(move |_| {
            if let Ok(mut l) = log.lock() {
                l.observe_ros_command(push_node::now_ns());
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("listening on the ROS side: {e}"))?;
    Ok(ChainListeners {
        _mesh: mesh,
        _ros: ros,
    })
}

/// The world's services of a twin: the simulator on its real-time clock and the two stand-ins,
/// reading the twin file `twin_config` (their defaults when absent).
pub fn world_services(
    twin_config: Option<&Path>,
    world_arg: Option<&Path>,
    seed: u64,
    ports: NatNetPorts,
) -> Vec<ServiceSpec> {
    let (command_port, data_port) = (ports.command, ports.data);
    let seed = seed.to_string();
    let with = |s: ServiceSpec, flag: &str, v: Option<String>| match v {
        Some(v) => s.arg(flag).arg(v),
        None => s,
    };
    let world = world_arg.map(|w| w.display().to_string());
    let twin = twin_config.map(|p| p.display().to_string());
    vec![
        with(
            ServiceSpec::new("sim", &["sim", "--clock", "realtime", "--seed", &seed]),
            "--world",
            world.clone(),
        ),
        with(
            with(
                ServiceSpec::new(
                    "motive",
                    &[
                        "twin",
                        "motive",
                        "--command-port",
                        &command_port.to_string(),
                        "--data-port",
                        &data_port.to_string(),
                    ],
                ),
                "--world",
                world,
            ),
            "--config",
            twin.clone(),
        ),
        with(
            ServiceSpec::new("a200", &["twin", "base"]),
            "--config",
            twin,
        ),
    ]
}

/// The lab's services of a twin run: the real-time stack's controller side without the
/// simulator, and the mocap service and the bridge in its place.
fn lab_services(
    stack: &TwinStack,
    world_arg: Option<&Path>,
    world: &WorldConfig,
    suite: &Suite,
    seed: u64,
    ports: NatNetPorts,
) -> Vec<ServiceSpec> {
    realtime_services(&stack.realtime, world_arg, world, suite, seed)
        .into_iter()
        .filter(|s| s.name != "sim")
        .chain(lab_io_services(world_arg, ports))
        .collect()
}

/// The lab's links to the hardware: the mocap service (NatNet client on loopback, every frame
/// published) and the Husky bridge (the A200 on Jazzy at `/a200_0000`).
pub fn lab_io_services(world_arg: Option<&Path>, ports: NatNetPorts) -> Vec<ServiceSpec> {
    let (command_port, data_port) = (ports.command, ports.data);
    let mut mocap = ServiceSpec::new(
        "mocap",
        &[
            "mocap",
            "--unicast",
            "--server",
            "127.0.0.1",
            "--command-port",
            &command_port.to_string(),
            "--data-port",
            &data_port.to_string(),
            // Every frame: a cycle starts on a state at most a frame old.
            "--state-rate",
            "0",
        ],
    );
    if let Some(w) = world_arg {
        mocap = mocap.arg("--world").arg(w.display().to_string());
    }
    vec![
        mocap,
        ServiceSpec::new(
            "bridge",
            &["bridge", "--namespace", "/a200_0000", "--distro", "jazzy"],
        ),
    ]
}

/// One episode through the twin. Runs must be sequential (each starts its own services).
pub async fn run_episode_twin(
    stack: &TwinStack,
    world_arg: Option<&Path>,
    world: &WorldConfig,
    suite: &Suite,
    goal: [f64; 2],
    run: usize,
) -> Result<RunRecord> {
    let seed = suite.seed + run as u64;
    let start = initial_poses(world, &suite.initial, seed);
    let world_name = world_robot(LAB);
    let endpoint = free_loopback_endpoint()?;
    let router = MeshArgs::loopback(LAB, "router", std::slice::from_ref(&endpoint), &[])
        .open()
        .await
        .context("starting the twin's mesh")?;
    let client = |robot: &str| {
        MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&endpoint)).to_flags()
    };
    let ports = NatNetPorts::free()?;
    let logs = stack
        .realtime
        .logs
        .join(format!("{}_{}_{}", goal[0], goal[1], run));
    let result = async {
        // The world first: the mocap service's first CONNECT finds the stand-in listening.
        let mut world_side = Stack::spawn(
            &stack.realtime.exe,
            &world_services(stack.twin_config.as_deref(), world_arg, seed, ports),
            &client(&world_name),
            Some(&logs),
        )?;
        let world_up = world_side
            .wait_until_up(&router, &world_name, Duration::from_secs(30))
            .await;
        let spawned = match world_up {
            Ok(()) => Stack::spawn(
                &stack.realtime.exe,
                &lab_services(stack, world_arg, world, suite, seed, ports),
                &client(LAB),
                Some(&logs),
            ),
            Err(e) => Err(e),
        };
        let mut lab_side = match spawned {
            Ok(s) => s,
            Err(e) => {
                world_side.stop().await;
                return Err(e);
            }
        };
        let up = lab_side
            .wait_until_up(&router, LAB, Duration::from_secs(30))
            .await;
        let sides = Sides {
            world: &world_name,
            lab: LAB,
        };
        let driven = match up {
            Ok(()) => drive(&router, sides, world, suite, goal, run, seed, start, &[]).await,
            Err(e) => Err(e),
        };
        lab_side.stop().await;
        world_side.stop().await;
        let d = driven.with_context(|| format!("service logs in {}", logs.display()))?;
        let mut rec = d.record;
        rec.cycles = Some(d.cycles);
        Ok(rec)
    }
    .await;
    let _ = router.close().await;
    result
}
