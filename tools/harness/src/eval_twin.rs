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
use std::path::{Path, PathBuf};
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

fn free_udp_port() -> Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .context("finding a free UDP port")?
        .port())
}

/// The world's services of a twin run: the simulator and the two stand-ins.
fn world_services(
    stack: &TwinStack,
    world_arg: Option<&Path>,
    seed: u64,
    command_port: u16,
    data_port: u16,
) -> Vec<ServiceSpec> {
    let seed = seed.to_string();
    let with = |s: ServiceSpec, flag: &str, v: Option<String>| match v {
        Some(v) => s.arg(flag).arg(v),
        None => s,
    };
    let world = world_arg.map(|w| w.display().to_string());
    let twin = stack.twin_config.as_ref().map(|p| p.display().to_string());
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
    command_port: u16,
    data_port: u16,
) -> Vec<ServiceSpec> {
    let mut services: Vec<ServiceSpec> =
        realtime_services(&stack.realtime, world_arg, world, suite, seed)
            .into_iter()
            .filter(|s| s.name != "sim")
            .collect();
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
        ],
    );
    if let Some(w) = world_arg {
        mocap = mocap.arg("--world").arg(w.display().to_string());
    }
    services.push(mocap);
    services.push(ServiceSpec::new(
        "bridge",
        &["bridge", "--namespace", "/a200_0000", "--distro", "jazzy"],
    ));
    services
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
    let (command_port, data_port) = (free_udp_port()?, free_udp_port()?);
    let logs = stack
        .realtime
        .logs
        .join(format!("{}_{}_{}", goal[0], goal[1], run));
    let result = async {
        let mut world_side = Stack::spawn(
            &stack.realtime.exe,
            &world_services(stack, world_arg, seed, command_port, data_port),
            &client(&world_name),
            Some(&logs),
        )?;
        let mut lab_side = Stack::spawn(
            &stack.realtime.exe,
            &lab_services(
                stack,
                world_arg,
                world,
                suite,
                seed,
                command_port,
                data_port,
            ),
            &client(LAB),
            Some(&logs),
        )?;
        let up = async {
            world_side
                .wait_until_up(&router, &world_name, Duration::from_secs(30))
                .await?;
            lab_side
                .wait_until_up(&router, LAB, Duration::from_secs(30))
                .await
        }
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
