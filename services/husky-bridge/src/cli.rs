//! `pushctl bridge`: run the bridge (or print what it would send), and the debugging tools
//! `encode` / `decode` (one message between the ROS field names in JSON and CDR hex) and `drive`
//! (a constant command at 10 Hz as the controller, to try the bridge and the robot slowly).

use crate::config::BridgeConfig;
use crate::ros;
use crate::ros_zenoh::Convention;
use crate::typehash::Distro;
use anyhow::{Context, Result};
use push_node::{now_ns, MeshArgs, Node, Qos, Sequencer, TypedPublisher};
use push_proto::keys::Stream;
use push_proto::msg;
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `pushctl bridge`.
#[derive(Debug, Clone, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BridgeArgs {
    /// Encode, decode or drive instead of running the bridge.
    #[command(subcommand)]
    pub command: Option<BridgeCommand>,
    /// Settings file (TOML of BridgeConfig).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// rmw_zenoh or ros2dds (overrides the file).
    #[arg(long, value_parser = ["rmw_zenoh", "ros2dds"])]
    pub convention: Option<String>,
    /// humble, jazzy, kilted or rolling (overrides the file).
    #[arg(long)]
    pub distro: Option<Distro>,
    /// ROS_DOMAIN_ID (overrides the file).
    #[arg(long)]
    pub domain: Option<u32>,
    /// Robot namespace, e.g. /a200_0000 (overrides the file).
    #[arg(long)]
    pub namespace: Option<String>,
    /// The controller service to obey (overrides the file).
    #[arg(long)]
    pub controller: Option<String>,
    /// Endpoint of the robot's Zenoh router for the ROS side (repeatable; overrides the file).
    #[arg(long = "ros-connect")]
    pub ros_connect: Vec<String>,
    /// Print the CDR frames it would send instead of publishing them.
    #[arg(long)]
    pub dry_run: bool,
}

/// The tools.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum BridgeCommand {
    /// Print the CDR (hex, with the encapsulation header) of one message given as JSON.
    Encode {
        /// ROS type, e.g. geometry_msgs/msg/Twist.
        #[arg(value_name = "TYPE")]
        type_name: String,
        /// The message as JSON with the ROS field names (missing fields are zero).
        json: String,
    },
    /// Print one CDR message (hex) as JSON.
    Decode {
        /// ROS type.
        #[arg(value_name = "TYPE")]
        type_name: String,
        /// CDR bytes as hex.
        hex: String,
    },
    /// Publish a constant command at 10 Hz as the controller (declares its liveliness token).
    Drive {
        /// Forward speed, m/s.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        v: f64,
        /// Yaw rate, rad/s.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        omega: f64,
        /// Seconds (0: until Ctrl-C).
        #[arg(long, default_value_t = 0.0)]
        seconds: f64,
        /// Service name to declare (the bridge's `controller`).
        #[arg(long = "as", default_value = "mppi")]
        name: String,
    },
}

impl BridgeArgs {
    /// The settings: the file (or defaults) with the flags applied.
    pub fn settings(&self) -> Result<BridgeConfig> {
        let mut c = match &self.config {
            Some(p) => BridgeConfig::load(p)?,
            None => BridgeConfig::default(),
        };
        if let Some(conv) = &self.convention {
            c.convention = if conv == "ros2dds" {
                Convention::Ros2Dds
            } else {
                Convention::RmwZenoh
            };
        }
        if let Some(d) = self.distro {
            c.distro = d;
        }
        if let Some(d) = self.domain {
            c.domain = d;
        }
        if let Some(n) = &self.namespace {
            c.namespace = n.clone();
        }
        if let Some(n) = &self.controller {
            c.controller = n.clone();
        }
        if !self.ros_connect.is_empty() {
            c.ros_connect = self.ros_connect.clone();
        }
        c.validate()?;
        Ok(c)
    }
}

async fn drive(mesh: &MeshArgs, v: f64, omega: f64, seconds: f64, name: &str) -> Result<()> {
    let node = Node::start(mesh, name).await?;
    let cmds: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(node.session(), node.key(Stream::CmdVel), Qos::Control).await?;
    let mut seq = Sequencer::default();
    let mut ticker = tokio::time::interval(Duration::from_millis(100));
    let start = std::time::Instant::now();
    let shutdown = push_node::shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = ticker.tick() => {
                if seconds > 0.0 && start.elapsed().as_secs_f64() >= seconds {
                    break;
                }
                cmds.put(&msg::VelocityCommand { header: Some(seq.header(now_ns(), "robot")), v, omega }).await?;
            }
        }
    }
    node.close().await?;
    Ok(())
}

/// Runs what the arguments say.
pub async fn run(mesh: &MeshArgs, args: &BridgeArgs) -> Result<()> {
    match &args.command {
        Some(BridgeCommand::Encode { type_name, json }) => {
            println!("{}", ros::to_hex(&ros::json_to_cdr(type_name, json)?));
            Ok(())
        }
        Some(BridgeCommand::Decode { type_name, hex }) => {
            println!("{}", ros::cdr_to_json(type_name, &ros::from_hex(hex)?)?);
            Ok(())
        }
        Some(BridgeCommand::Drive {
            v,
            omega,
            seconds,
            name,
        }) => drive(mesh, *v, *omega, *seconds, name).await,
        None => {
            let cfg = args.settings()?;
            let node = Node::start(mesh, "bridge").await?;
            let stats = crate::service::run(&node, cfg, args.dry_run, push_node::shutdown_signal())
                .await
                .context("bridge");
            node.close().await?;
            tracing::info!(?stats, "bridge stopped");
            stats.map(|_| ())
        }
    }
}
