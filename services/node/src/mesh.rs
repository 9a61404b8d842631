//! Joining the mesh: the flags every service takes, the Zenoh config they build, the node.

use crate::error::zerr;
use crate::error::NodeError;
use push_proto::keys;
use std::path::PathBuf;
use std::time::Duration;
use zenoh::Session;

/// How the mesh is joined. Flattened into every service's and `pushctl`'s arguments; the help
/// shows them under their own heading, apart from a command's own options.
#[derive(Debug, Clone, Default, clap::Args)]
#[command(next_help_heading = "Mesh options (Zenoh; commands that join the mesh)")]
pub struct MeshArgs {
    /// Robot name: the `<robot>` in `push/<robot>/...`.
    #[arg(long, env = "PUSH_ROBOT", default_value = keys::DEFAULT_ROBOT, global = true)]
    pub robot: String,
    /// Zenoh json5 configuration file (CLI flags below override it).
    #[arg(long, env = "PUSH_ZENOH_CONFIG", global = true)]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode: peer, client or router.
    #[arg(long, env = "PUSH_ZENOH_MODE", global = true)]
    pub mode: Option<String>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable).
    #[arg(
        long = "connect",
        env = "PUSH_ZENOH_CONNECT",
        value_delimiter = ',',
        global = true
    )]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(
        long = "listen",
        env = "PUSH_ZENOH_LISTEN",
        value_delimiter = ',',
        global = true
    )]
    pub listen: Vec<String>,
    /// Multicast scouting. Default: off when endpoints are given on the command line, otherwise
    /// whatever the config file (or Zenoh's default, on) says.
    #[arg(long, env = "PUSH_ZENOH_MULTICAST", global = true)]
    pub multicast: Option<bool>,
    /// Compress what each link carries (Zenoh's LZ4 transport compression, per batch, where it
    /// makes the batch smaller). A link is compressed only where both its ends have it on.
    /// Default: on, unless a `--zenoh-config` file is given (then the file's setting). The
    /// planner's corridor (1.44 MB for a 400 × 400 grid, mostly runs of its cap: 11.5 ms a hop
    /// on a 1 Gbit/s link) goes in a sixth of that.
    #[arg(long, env = "PUSH_ZENOH_COMPRESSION", global = true)]
    pub compression: Option<bool>,
    /// Join the secure mesh: the directory `pushctl mesh certs` wrote (lab CA, this node's
    /// certificate and key or password, the router's policy). Endpoints must then be `tls/`
    /// (or `tcp/` with `--secure-mode password`), and multicast is off.
    #[arg(long, env = "PUSH_SECURE", global = true)]
    pub secure: Option<PathBuf>,
    /// The identity this node shows on the secure mesh (its certificate's common name). Default:
    /// the service's name (`sim`, `mppi`, ...), `operator` for other commands.
    #[arg(long, env = "PUSH_IDENTITY", global = true)]
    pub identity: Option<String>,
    /// How links authenticate on the secure mesh: mutual TLS, or a user name and password.
    #[arg(
        long,
        env = "PUSH_SECURE_MODE",
        value_enum,
        default_value = "tls",
        global = true
    )]
    pub secure_mode: crate::secure::SecureMode,
}

impl MeshArgs {
    /// Loopback-only arguments for tests and `pushctl launch`: explicit endpoints, no scouting.
    pub fn loopback(robot: &str, mode: &str, listen: &[String], connect: &[String]) -> Self {
        MeshArgs {
            robot: robot.to_string(),
            zenoh_config: None,
            mode: Some(mode.to_string()),
            connect: connect.to_vec(),
            listen: listen.to_vec(),
            multicast: Some(false),
            compression: None,
            secure: None,
            identity: None,
            secure_mode: crate::secure::SecureMode::Tls,
        }
    }

    /// The same arguments on the secure mesh of `dir` (see [`crate::secure`]).
    pub fn secured(
        mut self,
        dir: Option<&std::path::Path>,
        mode: crate::secure::SecureMode,
    ) -> Self {
        self.secure = dir.map(std::path::Path::to_path_buf);
        self.secure_mode = mode;
        self
    }

    /// These arguments for a node of `service`: on a secure mesh, the identity defaults to the
    /// service's name.
    pub fn for_service(&self, service: &str) -> MeshArgs {
        let mut m = self.clone();
        if m.secure.is_some() && m.identity.is_none() {
            m.identity = Some(service.to_string());
        }
        m
    }

    /// The secure profile of these arguments, if they ask for one.
    pub fn secure_profile(&self) -> Option<crate::secure::SecureProfile> {
        self.secure
            .as_ref()
            .map(|dir| crate::secure::SecureProfile {
                dir: dir.clone(),
                identity: self.identity.clone().unwrap_or_else(|| "operator".into()),
                mode: self.secure_mode,
            })
    }

    /// The same arguments as command-line flags, to hand to a child process.
    pub fn to_flags(&self) -> Vec<String> {
        let mut flags = vec!["--robot".to_string(), self.robot.clone()];
        if let Some(p) = &self.zenoh_config {
            flags.extend(["--zenoh-config".to_string(), p.display().to_string()]);
        }
        if let Some(m) = &self.mode {
            flags.extend(["--mode".to_string(), m.clone()]);
        }
        for c in &self.connect {
            flags.extend(["--connect".to_string(), c.clone()]);
        }
        for l in &self.listen {
            flags.extend(["--listen".to_string(), l.clone()]);
        }
        if let Some(m) = self.multicast {
            flags.extend(["--multicast".to_string(), m.to_string()]);
        }
        if let Some(c) = self.compression {
            flags.extend(["--compression".to_string(), c.to_string()]);
        }
        if let Some(dir) = &self.secure {
            flags.extend(["--secure".to_string(), dir.display().to_string()]);
            // The flag's own spelling of the mode, from its clap value.
            if let Some(mode) = clap::ValueEnum::to_possible_value(&self.secure_mode) {
                flags.extend(["--secure-mode".to_string(), mode.get_name().to_string()]);
            }
        }
        if let Some(id) = &self.identity {
            flags.extend(["--identity".to_string(), id.clone()]);
        }
        flags
    }

    /// Builds the Zenoh configuration: the file (if any), then the overrides.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, NodeError> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                NodeError::Config(format!(
                    "{}: {}",
                    path.display(),
                    crate::error::without_source_paths(&e.to_string())
                ))
            })?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config.insert_json5(key, &value).map_err(|e| {
                NodeError::Config(format!(
                    "{key} = {value}: {}",
                    crate::error::without_source_paths(&e.to_string())
                ))
            })
        };
        if let Some(mode) = &self.mode {
            if !matches!(mode.as_str(), "peer" | "client" | "router") {
                return Err(NodeError::Config(format!(
                    "mode {mode:?}: expected peer, client or router"
                )));
            }
            set(&mut config, "mode", format!("{mode:?}"))?;
        }
        let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        if !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", list(&self.listen))?;
        }
        let explicit = !self.connect.is_empty() || !self.listen.is_empty();
        let multicast = self.multicast.or(if explicit { Some(false) } else { None });
        if let Some(on) = multicast {
            set(&mut config, "scouting/multicast/enabled", on.to_string())?;
        }
        let compression = self
            .compression
            .or(self.zenoh_config.is_none().then_some(true));
        if let Some(on) = compression {
            set(
                &mut config,
                "transport/unicast/compression/enabled",
                on.to_string(),
            )?;
        }
        if let Some(profile) = self.secure_profile() {
            profile.check_endpoints(&self.connect)?;
            profile.check_endpoints(&self.listen)?;
            // Only a router enforces the policy, and peers would connect to each other past it
            // (eclipse-zenoh/zenoh#2137): on the secure mesh a node is the router or its client.
            let mode =
                match self.mode.as_deref() {
                    None => {
                        set(&mut config, "mode", "\"client\"".into())?;
                        "client"
                    }
                    Some("peer") => return Err(NodeError::Config(
                        "secure mesh: a peer would talk to other peers past the router's access \
                         control; use --mode client (or router)"
                            .into(),
                    )),
                    Some(m) => m,
                };
            set(&mut config, "scouting/gossip/enabled", "false".into())?;
            profile.apply(&mut config, mode)?;
        }
        Ok(config)
    }

    /// Whether the session will listen on every interface without having been told to: a peer
    /// or router (Zenoh's default mode is peer) with no `--listen` and no configuration file.
    pub fn listens_everywhere(&self) -> bool {
        self.listen.is_empty()
            && self.zenoh_config.is_none()
            && self.mode.as_deref() != Some("client")
    }

    /// Opens a Zenoh session with this configuration.
    pub async fn open(&self) -> Result<Session, NodeError> {
        keys::check_name("robot", &self.robot)?;
        let config = self.zenoh_config()?;
        zenoh::open(config).await.map_err(zerr("open"))
    }
}

impl MeshArgs {
    /// Opens a session, retrying while the endpoints it connects to are not up yet (a client
    /// started together with the service it talks to), for at most `timeout`.
    pub async fn open_with_retry(&self, timeout: Duration) -> Result<Session, NodeError> {
        let start = std::time::Instant::now();
        // Wait for TCP endpoints to accept first, so Zenoh does not log a failed connect per try.
        for ep in &self.connect {
            let Some(addr) = ep.strip_prefix("tcp/").or_else(|| ep.strip_prefix("tls/")) else {
                continue;
            };
            while start.elapsed() < timeout && tokio::net::TcpStream::connect(addr).await.is_err() {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
        loop {
            match self.open().await {
                Ok(s) => return Ok(s),
                Err(e @ (NodeError::Config(_) | NodeError::Name(_))) => return Err(e),
                Err(e) if start.elapsed() >= timeout => return Err(e),
                Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
            }
        }
    }
}

/// A running service on the mesh: its session, its name and its liveliness token.
pub struct Node {
    session: Session,
    robot: String,
    service: String,
    /// The identity it shows on the secure mesh (`None`: a plain mesh).
    secure_identity: Option<String>,
    /// Its liveliness token, once declared ([`Node::announce`]).
    token: std::sync::Mutex<Option<zenoh::liveliness::LivelinessToken>>,
}

/// How long a service waits at start for the endpoints it connects to.
pub const SERVICE_START_WAIT: Duration = Duration::from_secs(30);

impl Node {
    /// Opens the session and declares `push/<robot>/alive/<service>/<zid>`.
    pub async fn start(mesh: &MeshArgs, service: &str) -> Result<Node, NodeError> {
        let node = Node::start_unannounced(mesh, service).await?;
        node.announce().await?;
        Ok(node)
    }

    /// Opens the session without its liveliness token: for a service that counts as up only once
    /// it is ready ([`Node::announce`] declares the token then), such as a logger whose
    /// subscriptions must be live before an episode starts.
    pub async fn start_unannounced(mesh: &MeshArgs, service: &str) -> Result<Node, NodeError> {
        keys::check_name("service", service)?;
        let mesh = &mesh.for_service(service);
        // A service started before the router it connects to (or while that router restarts)
        // waits for it instead of exiting.
        let session = mesh.open_with_retry(SERVICE_START_WAIT).await?;
        match mesh.secure_profile() {
            Some(p) => {
                tracing::info!(robot = %mesh.robot, service, zid = %session.zid(), identity = %p.identity, mode = ?p.mode, "node started on the secure mesh")
            }
            None => {
                tracing::info!(robot = %mesh.robot, service, zid = %session.zid(), "node started")
            }
        }
        if mesh.listens_everywhere() {
            tracing::info!(
                "listening on every interface, on a port Zenoh picks (its default for a peer): \
                 --listen tcp/<address>:<port> chooses where, --mode client listens nowhere"
            );
        }
        Ok(Node {
            session,
            robot: mesh.robot.clone(),
            service: service.to_string(),
            secure_identity: mesh.secure_profile().map(|p| p.identity),
            token: std::sync::Mutex::new(None),
        })
    }

    /// Declares `push/<robot>/alive/<service>/<zid>` (once; later calls do nothing).
    pub async fn announce(&self) -> Result<(), NodeError> {
        if self.token.lock().map(|t| t.is_some()).unwrap_or(true) {
            return Ok(());
        }
        let token = self
            .session
            .liveliness()
            .declare_token(keys::alive_token(
                &self.robot,
                &self.service,
                &self.session.zid().to_string(),
            ))
            .await
            .map_err(zerr("declare liveliness token"))?;
        if let Ok(mut slot) = self.token.lock() {
            *slot = Some(token);
        }
        Ok(())
    }

    /// The Zenoh session.
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// The robot this node serves.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// The identity this node shows on the secure mesh; `None` on a plain mesh.
    pub fn secure_identity(&self) -> Option<&str> {
        self.secure_identity.as_deref()
    }

    /// The service name of this node.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Key of one of this robot's streams.
    pub fn key(&self, stream: keys::Stream) -> String {
        keys::stream(&self.robot, stream)
    }

    /// Closes the session (the liveliness token goes with it).
    pub async fn close(self) -> Result<(), NodeError> {
        self.session.close().await.map_err(zerr("close"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn compression(m: &MeshArgs) -> String {
        let config = m.zenoh_config().unwrap_or_else(|e| panic!("{e}"));
        config
            .get_json("transport/unicast/compression/enabled")
            .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn links_are_compressed_unless_turned_off_or_left_to_a_config_file() {
        let mut m = MeshArgs::loopback("r", "client", &[], &["tcp/127.0.0.1:1".into()]);
        assert_eq!(compression(&m), "true");
        m.compression = Some(false);
        assert_eq!(compression(&m), "false");
        // A child process gets the same setting.
        assert!(m
            .to_flags()
            .windows(2)
            .any(|w| w[0] == "--compression" && w[1] == "false"));
        // With a configuration file, the file decides.
        let path = std::env::temp_dir().join(format!("push-mesh-{}.json5", std::process::id()));
        let write = |text: &str| std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
        m.compression = None;
        m.zenoh_config = Some(path.clone());
        write("{ transport: { unicast: { compression: { enabled: true } } } }");
        assert_eq!(compression(&m), "true");
        write("{}");
        assert_eq!(compression(&m), "false");
        m.compression = Some(true);
        assert_eq!(compression(&m), "true");
        let _ = std::fs::remove_file(&path);
    }
}
