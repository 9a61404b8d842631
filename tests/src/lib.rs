//! Helpers for the cross-service tests: start `pushctl` services as real processes on a loopback
//! mesh (explicit endpoints, multicast scouting off) and join that mesh as a client.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod mcap_spec;

use push_node::zenoh::Session;
use push_node::{free_loopback_endpoint, MeshArgs};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The `pushctl` binary of this build (`target/<profile>/pushctl`), or `$PUSHCTL_BIN`.
pub fn pushctl() -> PathBuf {
    if let Some(p) = std::env::var_os("PUSHCTL_BIN") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap_or_else(|e| panic!("current_exe: {e}"));
    // target/<profile>/deps/<test> -> target/<profile>/pushctl
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .unwrap_or_else(|| panic!("no target dir above {}", exe.display()));
    let bin = dir.join("pushctl");
    assert!(
        bin.exists(),
        "{} not found: build it first (cargo build --release --workspace)",
        bin.display()
    );
    bin
}

/// Runs `pushctl eval --methods mppi <args> --out <a temporary folder>` in lockstep and returns
/// its results.json; `name` names the folder (one per test). Panics, naming the suite, when the
/// command fails or its results cannot be read.
pub fn eval(name: &str, args: &[&str]) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!("push-eval-{name}-{}", std::process::id()));
    let out = dir.join("out");
    let status = Command::new(pushctl())
        .args(["eval", "--methods", "mppi"])
        .args(args)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .status()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(status.success(), "pushctl eval {args:?} failed");
    let path = out.join("results.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let _ = std::fs::remove_dir_all(&dir);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A child process that is killed when dropped.
pub struct Service {
    /// The process.
    pub child: Child,
}

impl Service {
    /// Starts `pushctl <args>`.
    pub fn start(args: &[String]) -> Service {
        let child = Command::new(pushctl())
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("starting pushctl {args:?}: {e}"));
        Service { child }
    }

    /// Starts `pushctl <args>` with its stderr (its log) written to `log`.
    pub fn start_logged(args: &[String], log: &std::path::Path) -> Service {
        let file = std::fs::File::create(log)
            .unwrap_or_else(|e| panic!("creating {}: {e}", log.display()));
        let child = Command::new(pushctl())
            .args(args)
            .stdout(Stdio::null())
            .stderr(file)
            .spawn()
            .unwrap_or_else(|e| panic!("starting pushctl {args:?}: {e}"));
        Service { child }
    }

    /// Sends SIGKILL and waits.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Sends SIGTERM and waits up to `timeout` for the exit status.
    pub fn terminate(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let start = std::time::Instant::now();
        while start.elapsed() < timeout {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// A fresh loopback endpoint.
pub fn endpoint() -> String {
    free_loopback_endpoint().unwrap_or_else(|e| panic!("{e}"))
}

/// Mesh flags for a service that listens on `ep`.
pub fn listen_flags(robot: &str, ep: &str) -> Vec<String> {
    MeshArgs::loopback(robot, "peer", &[ep.to_string()], &[]).to_flags()
}

/// Joins the mesh at `ep` as a client (retrying while it comes up).
pub async fn client(robot: &str, ep: &str) -> Session {
    MeshArgs::loopback(robot, "client", &[], &[ep.to_string()])
        .open_with_retry(Duration::from_secs(20))
        .await
        .unwrap_or_else(|e| panic!("joining {ep}: {e}"))
}

/// Polls a logger's recording (flushed every second) until the controller's episode ends in it
/// (a goal-reached or timeout event), for at most `timeout` from `since`; whether it ended.
pub fn wait_for_episode_end(
    recording: &std::path::Path,
    since: std::time::Instant,
    timeout: Duration,
) -> bool {
    while since.elapsed() < timeout {
        std::thread::sleep(Duration::from_secs(2));
        let ended = push_harness::playback::info(recording).is_ok_and(|i| {
            i.events
                .iter()
                .any(|e| e.kind == "EVENT_KIND_GOAL_REACHED" || e.kind == "EVENT_KIND_TIMEOUT")
        });
        if ended {
            return true;
        }
    }
    false
}

/// The shipped box model (`models/trained/sim-box`).
pub const SIM_BOX_MODEL_DIR: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/../models/trained/sim-box");

/// A rollout query of K samples and T steps with its controls (a steady push that weaves), from
/// the robot behind the box at the origin. No physics: rolled out with the server's own world, as
/// an older client's request is.
pub fn rollout_query(k: u32, t: u32) -> push_proto::msg::RolloutRequest {
    use push_proto::msg;
    let h = Some(msg::Header::default());
    msg::RolloutRequest {
        header: h.clone(),
        model: "sim-box".into(),
        robot: Some(msg::RobotState {
            header: h.clone(),
            x: -0.655,
            y: 0.0,
            theta: 0.0,
            v: 0.2,
            omega: 0.0,
            covariance: vec![],
        }),
        object: Some(msg::ObjectState {
            header: h,
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            vx: 0.2,
            vy: 0.0,
            omega: 0.0,
            covariance: vec![],
        }),
        samples: k,
        horizon: t,
        dt: 0.1,
        controls: (0..k * t)
            .flat_map(|i| [0.3f32, if i % 2 == 0 { 0.1 } else { -0.1 }])
            .collect(),
        substeps: 0,
        limits: None,
        sampling: None,
        scoring: None,
        ..Default::default()
    }
}

/// `pushctl model serve` of the shipped box model (with `flags`) on a fresh loopback endpoint
/// of robot `husky0`, and a client session that has seen it come up.
pub async fn start_model_server(flags: &[&str]) -> (Service, Session) {
    let ep = endpoint();
    let mut args = vec![
        "model".to_string(),
        "serve".into(),
        SIM_BOX_MODEL_DIR.into(),
    ];
    args.extend(flags.iter().map(|f| f.to_string()));
    args.extend(listen_flags("husky0", &ep));
    let server = Service::start(&args);
    let session = client("husky0", &ep).await;
    assert!(
        push_node::wait_for_service(&session, "husky0", "model-server", Duration::from_secs(20))
            .await,
        "model server never came up"
    );
    (server, session)
}
