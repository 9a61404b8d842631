//! `pushctl twin motive` and `pushctl twin base`: the stand-ins as services. Both run under the
//! world's robot name (`--robot <robot>_world`), beside the simulator.

use super::config::TwinConfig;
use super::service::{run_base, run_motive};
use anyhow::{Context, Result};
use push_node::{MeshArgs, Node};
use std::net::{Ipv4Addr, SocketAddr};
use std::path::PathBuf;

/// The stand-ins.
#[derive(Debug, clap::Subcommand)]
pub enum TwinCommand {
    /// The OptiTrack Motive stand-in: the world's poses as NatNet frames of `husky` and `box`.
    Motive(MotiveArgs),
    /// The Husky A200 stand-in on the ROS side (rmw_zenoh): cmd_vel in, the simulated robot
    /// driven through the platform's velocity loop, odometry, scan and e-stop out.
    Base(BaseArgs),
}

/// Flags of `pushctl twin motive`.
#[derive(Debug, Clone, clap::Args)]
pub struct MotiveArgs {
    /// The twin file ([motive], [base]; defaults for what it leaves out).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Address of the NatNet command socket (Motive's: port 1510).
    #[arg(long, default_value = "127.0.0.1")]
    pub address: Ipv4Addr,
    /// Command port.
    #[arg(long, default_value_t = push_mocap::natnet::COMMAND_PORT)]
    pub command_port: u16,
    /// The port frames go to on each client that connected (unicast).
    #[arg(long, default_value_t = push_mocap::natnet::DATA_PORT)]
    pub data_port: u16,
    /// The world (its object's shape names the rigid body, its height the markers').
    #[arg(long)]
    pub world: Option<PathBuf>,
}

/// Flags of `pushctl twin base`.
#[derive(Debug, Clone, clap::Args)]
pub struct BaseArgs {
    /// The twin file.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The bridge's settings, for the ROS side's names (namespace, distribution, topics); the
    /// A200 on Jazzy at `/a200_0000` when absent.
    #[arg(long)]
    pub ros: Option<PathBuf>,
}

/// Runs a stand-in until Ctrl-C / SIGTERM.
pub async fn run(mesh: &MeshArgs, cmd: &TwinCommand) -> Result<()> {
    match cmd {
        TwinCommand::Motive(a) => {
            let twin = TwinConfig::load(a.config.as_deref())?;
            let world = push_models::world::WorldConfig::load_or_default(a.world.as_deref())
                .context("the twin's world")?;
            // On the mesh once its socket is bound (run_motive announces it).
            let node = Node::start_unannounced(mesh, "motive").await?;
            let result = run_motive(
                &node,
                twin.motive,
                SocketAddr::from((a.address, a.command_port)),
                a.data_port,
                world.object.shape.as_str(),
                world.object.height,
                push_node::shutdown_signal(),
            )
            .await;
            node.close().await?;
            result.map(|_| ())
        }
        TwinCommand::Base(a) => {
            let twin = TwinConfig::load(a.config.as_deref())?;
            let ros = match &a.ros {
                Some(p) => push_husky_bridge::BridgeConfig::load(p)?,
                None => push_husky_bridge::BridgeConfig::default(),
            };
            let node = Node::start_unannounced(mesh, "a200").await?;
            let result = run_base(&node, twin.base, &ros, push_node::shutdown_signal()).await;
            node.close().await?;
            result.map(|_| ())
        }
    }
}
