//! The mesh's secure profile: every link authenticated (mutual TLS with certificates from a lab
//! CA, or a user name and password), and the router's access-control policy, default-deny,
//! granting each identity what its role needs and nothing else.
//!
//! A node's identity is the common name of its certificate (or its user name): one per service
//! (`sim`, `mppi`, `planner`, `model-server`, `logger`, `mocap`, `bridge`, `view`), `operator`
//! for a person's commands (goals, resets, `topics`, the demo), `router` for a bare router. The
//! policy ([`access_policy`]) is built from the key expressions `push_proto::keys` owns, so it
//! cannot drift from the keys; `pushctl mesh policy` prints it and `pushctl mesh certs` writes it
//! beside the certificates. The router enforces it on every link: a denied message is dropped
//! there, silently to its sender, and never reaches a subscriber.
//!
//! Zenoh's access control does not apply to multicast transports, so the secure profile turns
//! multicast (and gossip) scouting off and refuses endpoints that are not authenticated. Only a
//! router enforces the policy, so a node of the secure mesh is the router or its client: a peer
//! is refused (peers would connect to each other past the router, eclipse-zenoh/zenoh#2137).

use crate::error::NodeError;
use push_proto::keys::{self, Stream};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Every identity the policy knows, in the order of [`roles`].
pub const IDENTITIES: [&str; 10] = [
    "router",
    "sim",
    "mppi",
    "planner",
    "model-server",
    "logger",
    "mocap",
    "bridge",
    "view",
    "operator",
];

/// How the links of the secure profile authenticate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SecureMode {
    /// Mutual TLS (`tls/` endpoints): each node shows its certificate, signed by the lab CA.
    #[default]
    Tls,
    /// A user name and password per node over TCP (`tcp/` endpoints), checked by the router
    /// against its dictionary: the lighter option where certificates are not wanted. The link is
    /// not encrypted.
    Password,
}

/// What one identity may do on the mesh (key expressions with `*` for the robot).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Role {
    /// The identity (certificate common name or user name).
    pub identity: &'static str,
    /// Keys it may put.
    pub publish: Vec<String>,
    /// Keys it may subscribe to.
    pub subscribe: Vec<String>,
    /// Keys it may serve as a queryable.
    pub serve: Vec<String>,
    /// Keys it may query.
    pub query: Vec<String>,
    /// The service name of its liveliness token (`push/*/alive/<service>/*`), if it declares one.
    pub token: Option<&'static str>,
}

fn s(robot_streams: &[Stream]) -> Vec<String> {
    robot_streams
        .iter()
        .map(|st| keys::stream("*", *st))
        .collect()
}

/// The roles of the stack: who may put, subscribe, serve and query what.
pub fn roles() -> Vec<Role> {
    use Stream::*;
    let everything = vec![keys::everything()];
    let model = keys::model_keys("*").to_vec();
    vec![
        Role {
            identity: "router",
            publish: vec![],
            subscribe: everything.clone(),
            serve: vec![],
            query: vec![],
            token: None,
        },
        Role {
            identity: "sim",
            publish: s(&[State, Scan, Events]),
            subscribe: s(&[CmdVel]),
            serve: s(&[SimReset]),
            query: vec![],
            token: Some("sim"),
        },
        Role {
            identity: "mppi",
            publish: s(&[CmdVel, MppiDiag, Events]),
            subscribe: s(&[State, Goal, Corridor]),
            serve: vec![],
            query: model.clone(),
            token: Some("mppi"),
        },
        Role {
            identity: "planner",
            publish: s(&[Corridor]),
            subscribe: s(&[Scan, State, Goal]),
            serve: vec![],
            query: vec![],
            token: Some("planner"),
        },
        Role {
            identity: "model-server",
            publish: vec![],
            subscribe: vec![],
            serve: model.clone(),
            query: vec![],
            token: Some("model-server"),
        },
        Role {
            identity: "logger",
            publish: vec![],
            subscribe: everything.clone(),
            serve: vec![],
            query: vec![],
            token: Some("logger"),
        },
        Role {
            identity: "mocap",
            publish: s(&[State, MocapState, MocapBodies]),
            subscribe: s(&[MocapPose]),
            serve: vec![],
            query: vec![],
            token: Some("mocap"),
        },
        Role {
            identity: "bridge",
            publish: s(&[Odom, Scan, MocapPose]),
            subscribe: s(&[CmdVel]),
            serve: vec![],
            query: vec![],
            token: Some("bridge"),
        },
        Role {
            identity: "view",
            publish: vec![],
            subscribe: everything.clone(),
            serve: vec![],
            query: vec![],
            token: Some("view"),
        },
        Role {
            identity: "operator",
            publish: s(&[Goal]),
            subscribe: everything,
            serve: vec![],
            query: [s(&[SimReset]), model].concat(),
            token: None,
        },
    ]
}

fn rule(id: String, messages: &[&str], flows: &[&str], key_exprs: &[String]) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": flows,
        "permission": "allow",
        "key_exprs": key_exprs,
    })
}

/// The router's `access_control` block: default deny; per identity, rules for what it may put,
/// subscribe to, serve and query, and its own liveliness token; for every identity, watching
/// the liveliness tokens and learning who subscribes and serves. Subjects match certificate common names
/// and, for the password mode, user names.
pub fn access_policy() -> Value {
    let alive_all = vec![keys::alive_all()];
    let mut rules = vec![rule(
        "watch-liveliness".into(),
        &["declare_liveliness_subscriber", "liveliness_query"],
        &["ingress"],
        &alive_all,
    )];
    rules.push(rule(
        "see-liveliness".into(),
        &["liveliness_token", "reply"],
        &["egress"],
        &alive_all,
    ));
    // Who subscribes and who serves, on any key: a publisher must learn of a wildcard
    // subscriber (`push/**`, the logger's) to send to it, and a querier of the queryables. That
    // someone listens is not a secret this policy keeps; what they may put and serve is.
    rules.push(rule(
        "see-declarations".into(),
        &["declare_subscriber", "declare_queryable"],
        &["egress"],
        &[keys::everything()],
    ));
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for r in roles() {
        let id = r.identity;
        let mut own = vec![
            "watch-liveliness".to_string(),
            "see-liveliness".to_string(),
            "see-declarations".to_string(),
        ];
        let mut add = |suffix: &str, messages: &[&str], flows: &[&str], keys: &[String]| {
            if keys.is_empty() {
                return;
            }
            let rule_id = format!("{id}-{suffix}");
            rules.push(rule(rule_id.clone(), messages, flows, keys));
            own.push(rule_id);
        };
        add("put", &["put", "delete"], &["ingress"], &r.publish);
        add(
            "subscribe",
            &["declare_subscriber"],
            &["ingress"],
            &r.subscribe,
        );
        add("receive", &["put", "delete"], &["egress"], &r.subscribe);
        add(
            "serve",
            &["declare_queryable", "reply"],
            &["ingress"],
            &r.serve,
        );
        add("be-queried", &["query"], &["egress"], &r.serve);
        add("query", &["query"], &["ingress"], &r.query);
        add("replies", &["reply"], &["egress"], &r.query);
        if let Some(service) = r.token {
            add(
                "token",
                &["liveliness_token"],
                &["ingress"],
                &[format!("{}/alive/{service}/*", keys::robot_prefix("*"))],
            );
        }
        subjects.push(json!({ "id": id, "cert_common_names": [id] }));
        subjects.push(json!({ "id": format!("{id}-user"), "usernames": [id] }));
        policies.push(json!({
            "id": id,
            "rules": own,
            "subjects": [id, format!("{id}-user")],
        }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// The policy as the file `pushctl mesh policy` prints and `pushctl mesh certs` writes
/// (`acl.json5`; JSON is valid json5).
pub fn policy_file_text() -> String {
    let body = serde_json::to_string_pretty(&access_policy()).unwrap_or_default();
    format!(
        "// The access-control policy of the push stack's secure mesh (the router's\n// `access_control`), generated by `pushctl mesh policy` from the keys of\n// proto/src/keys.rs. Default deny; one policy per identity. Do not edit: regenerate.\n{body}\n"
    )
}

/// File names inside a secure directory.
pub mod files {
    /// The lab CA's certificate.
    pub const CA: &str = "ca.pem";
    /// The router's access-control policy.
    pub const POLICY: &str = "acl.json5";
    /// The router's user/password dictionary (`<user>:<password>` per line).
    pub const USERS: &str = "users.txt";

    /// An identity's certificate.
    pub fn cert(identity: &str) -> String {
        format!("{identity}.pem")
    }
    /// An identity's private key.
    pub fn key(identity: &str) -> String {
        format!("{identity}.key")
    }
    /// An identity's password.
    pub fn password(identity: &str) -> String {
        format!("{identity}.password")
    }
}

/// A node's secure settings: the directory of `pushctl mesh certs`, the identity it shows and
/// how its links authenticate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SecureProfile {
    /// The directory with `ca.pem`, `<identity>.pem/.key/.password`, `acl.json5`, `users.txt`.
    pub dir: PathBuf,
    /// The identity.
    pub identity: String,
    /// Mutual TLS or user and password.
    pub mode: SecureMode,
}

fn need(path: PathBuf, what: &str) -> Result<String, NodeError> {
    if !path.is_file() {
        return Err(NodeError::Config(format!(
            "secure mesh: {what} {} is missing (make it with `pushctl mesh certs --out {}`)",
            path.display(),
            path.parent()
                .map_or(".".into(), |p| p.display().to_string())
        )));
    }
    Ok(path.display().to_string())
}

impl SecureProfile {
    fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The endpoint scheme this profile requires (`tls` or `tcp`).
    pub fn scheme(&self) -> &'static str {
        match self.mode {
            SecureMode::Tls => "tls",
            SecureMode::Password => "tcp",
        }
    }

    /// Checks that every endpoint is of the profile's scheme: a plain or other endpoint on a
    /// secure mesh is an error, never a silent hole.
    pub fn check_endpoints(&self, endpoints: &[String]) -> Result<(), NodeError> {
        let want = format!("{}/", self.scheme());
        match endpoints.iter().find(|e| !e.starts_with(&want)) {
            Some(e) => Err(NodeError::Config(format!(
                "secure mesh ({:?}): endpoint {e} is not a {want} endpoint",
                self.mode
            ))),
            None => Ok(()),
        }
    }

    /// Applies the profile to a Zenoh configuration for a node in `mode` (`router` loads the
    /// access-control policy and, in password mode, the user dictionary). Every file it names
    /// must exist.
    pub fn apply(&self, config: &mut zenoh::Config, zenoh_mode: &str) -> Result<(), NodeError> {
        push_proto::keys::check_name("identity", &self.identity)?;
        let mut set = |key: &str, value: String| {
            config.insert_json5(key, &value).map_err(|e| {
                NodeError::Config(format!(
                    "secure mesh: {key} = {value}: {}",
                    crate::error::without_source_paths(&e.to_string())
                ))
            })
        };
        // Access control does not apply to multicast: no multicast at all on a secure mesh.
        set("scouting/multicast/enabled", "false".into())?;
        match self.mode {
            SecureMode::Tls => {
                let ca = need(self.file(files::CA), "the lab CA certificate")?;
                let cert = need(self.file(&files::cert(&self.identity)), "the certificate")?;
                let key = need(self.file(&files::key(&self.identity)), "the private key")?;
                let q = |p: &str| json!(p).to_string();
                set("transport/link/tls/root_ca_certificate", q(&ca))?;
                set("transport/link/tls/listen_certificate", q(&cert))?;
                set("transport/link/tls/listen_private_key", q(&key))?;
                set("transport/link/tls/connect_certificate", q(&cert))?;
                set("transport/link/tls/connect_private_key", q(&key))?;
                set("transport/link/tls/enable_mtls", "true".into())?;
                set("transport/link/tls/close_link_on_expiration", "true".into())?;
            }
            SecureMode::Password => {
                let path = need(self.file(&files::password(&self.identity)), "the password")?;
                let password = std::fs::read_to_string(&path)
                    .map_err(|e| NodeError::Config(format!("secure mesh: reading {path}: {e}")))?;
                let user = json!(self.identity).to_string();
                set("transport/auth/usrpwd/user", user)?;
                set(
                    "transport/auth/usrpwd/password",
                    json!(password.trim()).to_string(),
                )?;
                if zenoh_mode == "router" {
                    let users = need(self.file(files::USERS), "the user dictionary")?;
                    set(
                        "transport/auth/usrpwd/dictionary_file",
                        json!(users).to_string(),
                    )?;
                }
            }
        }
        if zenoh_mode == "router" {
            let policy = need(self.file(files::POLICY), "the access-control policy")?;
            let text = std::fs::read_to_string(&policy)
                .map_err(|e| NodeError::Config(format!("secure mesh: reading {policy}: {e}")))?;
            // The file's comment lines are json5; the block itself is JSON.
            let body: String = text
                .lines()
                .filter(|l| !l.trim_start().starts_with("//"))
                .collect::<Vec<_>>()
                .join("\n");
            set("access_control", body)?;
        }
        Ok(())
    }
}

/// Checks that a directory holds what a node of `identity` needs in `mode` (for messages before
/// a node starts).
pub fn check_dir(dir: &Path, identity: &str, mode: SecureMode) -> Result<(), NodeError> {
    let p = SecureProfile {
        dir: dir.to_path_buf(),
        identity: identity.to_string(),
        mode,
    };
    let mut c = zenoh::Config::default();
    p.apply(&mut c, "client")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The model server's own queryables (the context queryable was once left out: the secure
    /// demo's router denied it and half the cycles ran in-process).
    #[test]
    fn the_model_server_may_serve_and_the_controller_query_every_model_key() {
        let roles = roles();
        let role = |id: &str| roles.iter().find(|r| r.identity == id).unwrap();
        for key in keys::model_keys("*") {
            assert!(role("model-server").serve.contains(&key), "{key}");
            assert!(role("mppi").query.contains(&key), "{key}");
        }
        let rules = access_policy()["rules"].to_string();
        assert!(rules.contains(&keys::model_context("*")), "{rules}");
    }

    #[test]
    fn the_policy_is_default_deny_and_only_the_controller_may_put_commands() {
        let p = access_policy();
        assert_eq!(p["default_permission"], "deny");
        let cmd = keys::stream("*", Stream::CmdVel);
        let putters: Vec<&str> = roles()
            .iter()
            .filter(|r| r.publish.contains(&cmd))
            .map(|r| r.identity)
            .collect();
        assert_eq!(putters, ["mppi"]);
        let state = keys::stream("*", Stream::State);
        let state_putters: Vec<&str> = roles()
            .iter()
            .filter(|r| r.publish.contains(&state))
            .map(|r| r.identity)
            .collect();
        assert_eq!(state_putters, ["sim", "mocap"]);
        let reset = keys::stream("*", Stream::SimReset);
        let resetters: Vec<&str> = roles()
            .iter()
            .filter(|r| r.query.contains(&reset))
            .map(|r| r.identity)
            .collect();
        assert_eq!(resetters, ["operator"]);
        let logger = roles()
            .into_iter()
            .find(|r| r.identity == "logger")
            .unwrap();
        assert!(logger.publish.is_empty() && logger.serve.is_empty() && logger.query.is_empty());
        // Every identity has its policy, and every rule a policy names exists.
        let rule_ids: Vec<&str> = p["rules"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["id"].as_str().unwrap())
            .collect();
        for pol in p["policies"].as_array().unwrap() {
            for r in pol["rules"].as_array().unwrap() {
                assert!(rule_ids.contains(&r.as_str().unwrap()), "{r}");
            }
        }
        assert_eq!(p["policies"].as_array().unwrap().len(), IDENTITIES.len());
    }

    #[test]
    fn the_policy_zenoh_reads_is_the_generated_one() {
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &access_policy().to_string())
            .unwrap();
    }

    #[test]
    fn a_plain_endpoint_on_a_secure_mesh_is_an_error() {
        let p = SecureProfile {
            dir: PathBuf::from("/nonexistent"),
            identity: "sim".into(),
            mode: SecureMode::Tls,
        };
        assert!(p.check_endpoints(&["tls/127.0.0.1:7447".into()]).is_ok());
        let e = p
            .check_endpoints(&["tcp/127.0.0.1:7447".into()])
            .unwrap_err();
        assert!(e.to_string().contains("not a tls/ endpoint"), "{e}");
        let e = check_dir(Path::new("/nonexistent"), "sim", SecureMode::Tls).unwrap_err();
        assert!(e.to_string().contains("pushctl mesh certs"), "{e}");
        // A peer would talk to other peers past the router's access control.
        let peer = crate::MeshArgs::loopback("r", "peer", &["tls/127.0.0.1:1".into()], &[])
            .secured(Some(Path::new("/nonexistent")), SecureMode::Tls);
        let e = peer.zenoh_config().unwrap_err();
        assert!(e.to_string().contains("--mode client"), "{e}");
    }
}
