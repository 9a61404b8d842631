//! What the secure mesh refused, in lines a lab can act on: a put, a declaration or a query the
//! router's policy denied (with the identity and the key), and a TLS link refused at the
//! handshake (a certificate from another CA, an expired one, none at all).
//!
//! Zenoh (1.10) decides these inside its router and offers no hook to be told: it logs each
//! access-control decision at trace level, one line per message ("`<zid>` on `<subject>` is
//! unauthorized to `<action>` on `<key>`", later "Using cached result: `<zid>` is unauthorized
//! ..." for a message sent on a declared key: the final decision), and a refused TLS handshake
//! as a warning of its link layer. [`RefusalLayer`] is a
//! tracing layer that reads exactly those lines (a per-layer filter enables them for this layer
//! only, so no other output changes), learns which identity each Zenoh id authenticated as, and
//! hands a [`Refusal`] to a thread that logs it as our own warning: the first of each kind at
//! once, then at most one line per [`REPEAT_EVERY`] with the count since. A line from inside a
//! layer cannot be logged there (tracing drops events raised while one is being handled), hence
//! the thread.

use std::collections::HashMap;
use std::sync::mpsc::{Receiver, Sender};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use tracing::field::{Field, Visit};
use tracing_subscriber::layer::Context;

/// The module whose trace lines are Zenoh's access-control decisions.
pub const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";
/// The module whose warnings are Zenoh's refused TLS handshakes.
pub const TLS_TARGET: &str = "zenoh_link_tls";
/// How often a repeated refusal of the same kind is logged again (with its count).
pub const REPEAT_EVERY: Duration = Duration::from_secs(10);

/// One thing the mesh refused.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Refusal {
    /// The router's policy denied an identity an action on a key.
    Denied {
        /// The identity (certificate common name or user name) the sender authenticated as, or
        /// "(no identity)" for a node that matched no subject of the policy.
        identity: String,
        /// The sender's Zenoh id.
        zid: String,
        /// What it tried: "Put", "Declare Subscriber", "Query", "Declare Queryable",
        /// "Liveliness Token", … as Zenoh names them.
        action: String,
        /// The key expression.
        key: String,
    },
    /// A TLS link was refused at the handshake.
    LinkRefused {
        /// Zenoh's reason (rustls's error).
        reason: String,
        /// What it usually means for a lab.
        meaning: &'static str,
    },
}

/// Reads a `message` field (and ignores the rest).
#[derive(Default)]
struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0 = value.to_string();
        }
    }
}

/// What one of Zenoh's lines says, parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AclLine {
    /// `<zid> on <subject> is (un)authorized to <action> on <key>`.
    Decision {
        /// Zenoh id.
        zid: String,
        /// Subject (identity).
        subject: String,
        /// Allowed or not.
        allowed: bool,
        /// Action.
        action: String,
        /// Key.
        key: String,
    },
    /// `Using cached result: <zid> is unauthorized to <action> on <key>`.
    CachedDenial {
        /// Zenoh id.
        zid: String,
        /// Action.
        action: String,
        /// Key.
        key: String,
    },
    /// `<zid> did not match any configured ACL subject.`
    NoSubject {
        /// Zenoh id.
        zid: String,
    },
}

/// Parses one of Zenoh's access-control lines; `None` for any other line.
pub fn parse_acl_line(line: &str) -> Option<AclLine> {
    if let Some(rest) = line.strip_prefix("Using cached result: ") {
        let (zid, rest) = rest.split_once(" is unauthorized to ")?;
        let (action, key) = rest.rsplit_once(" on ")?;
        return Some(AclLine::CachedDenial {
            zid: zid.into(),
            action: action.into(),
            key: key.into(),
        });
    }
    if let Some((zid, _)) = line.split_once(" did not match any configured ACL subject") {
        return Some(AclLine::NoSubject { zid: zid.into() });
    }
    let (zid, rest) = line.split_once(" on ")?;
    let (subject, rest, allowed) = match rest.split_once(" is unauthorized to ") {
        Some((s, r)) => (s, r, false),
        None => {
            let (s, r) = rest.split_once(" is authorized to ")?;
            (s, r, true)
        }
    };
    let (action, key) = rest.rsplit_once(" on ")?;
    Some(AclLine::Decision {
        zid: zid.into(),
        subject: subject.into(),
        allowed,
        action: action.into(),
        key: key.into(),
    })
}

/// The identity in one of Zenoh's subject names
/// (`Interface(lo)+CertCommonName(logger)+Transport(Tls)+<zid>`): the certificate's common name or
/// the user name; the whole name when it holds neither.
pub fn identity_of(subject: &str) -> String {
    ["CertCommonName(", "Username("]
        .iter()
        .find_map(|p| {
            let rest = &subject[subject.find(p)? + p.len()..];
            rest.split_once(')').map(|(id, _)| id.to_string())
        })
        .unwrap_or_else(|| subject.to_string())
}

/// What a refused TLS handshake usually means, from rustls's reason.
pub fn tls_meaning(reason: &str) -> &'static str {
    let r = reason.to_ascii_lowercase();
    if r.contains("expired") || r.contains("notvalidyet") || r.contains("not valid yet") {
        "an expired (or not yet valid) certificate: make new ones with `pushctl mesh certs`"
    } else if [
        "unknownissuer",
        "unknown issuer",
        "unknownca",
        "badsignature",
    ]
    .iter()
    .any(|w| r.contains(w))
    {
        "a certificate not signed by this lab's CA (another lab's, or self-signed)"
    } else if r.contains("no certificate")
        || r.contains("peer sent no certificates")
        || r.contains("certificaterequired")
    {
        "a node that showed no certificate: every node of the secure mesh needs its own"
    } else if r.contains("decrypterror") {
        "a node whose certificate and key do not belong together, or that lacks this lab's certificate"
    } else if r.contains("timeout") {
        "a handshake that did not finish in time (a plain TCP client on a TLS endpoint?)"
    } else {
        "a link that failed the TLS handshake"
    }
}

/// The tracing layer that turns Zenoh's lines into [`Refusal`]s.
pub struct RefusalLayer {
    identities: Mutex<HashMap<String, String>>,
    out: Mutex<Sender<Refusal>>,
}

impl RefusalLayer {
    /// A layer sending what it reads to `out`.
    pub fn new(out: Sender<Refusal>) -> Self {
        RefusalLayer {
            identities: Mutex::new(HashMap::new()),
            out: Mutex::new(out),
        }
    }

    /// The refusal a line says, learning identities on the way.
    pub fn read(&self, target: &str, level: tracing::Level, message: &str) -> Option<Refusal> {
        if target.starts_with(TLS_TARGET) {
            // Zenoh's listener: "<rustls error>. Hint: increase the system open file limit."
            let reason = message.split(". Hint:").next()?.trim();
            let tls = reason.to_ascii_lowercase();
            let handshake = ["certificate", "handshake", "tls", "alert", "peer"]
                .iter()
                .any(|w| tls.contains(w));
            return (level <= tracing::Level::WARN && handshake).then(|| Refusal::LinkRefused {
                reason: reason.to_string(),
                meaning: tls_meaning(reason),
            });
        }
        if !target.starts_with(ACL_TARGET) {
            return None;
        }
        // Parsed before the lock: most lines are allowed messages, which parse to nothing.
        let line = parse_acl_line(message)?;
        let mut ids = self.identities.lock().ok()?;
        match line {
            // Zenoh weighs every subject of the policy and every kind of message when a key is
            // declared (to cache the result), so a per-subject "unauthorized" is no refusal of
            // anything sent; it only says who the Zenoh id is.
            AclLine::Decision { zid, subject, .. } => {
                ids.insert(zid, identity_of(&subject));
                None
            }
            AclLine::CachedDenial { zid, action, key } => Some(Refusal::Denied {
                identity: ids
                    .get(&zid)
                    .cloned()
                    .unwrap_or_else(|| "(no identity)".into()),
                zid,
                action,
                key,
            }),
            AclLine::NoSubject { zid } => {
                ids.insert(zid, "(no identity)".into());
                None
            }
        }
    }
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for RefusalLayer {
    fn on_event(&self, event: &tracing::Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        let mut m = Message::default();
        event.record(&mut m);
        if let Some(r) = self.read(meta.target(), *meta.level(), &m.0) {
            if let Ok(out) = self.out.lock() {
                let _ = out.send(r);
            }
        }
    }
}

/// The per-layer filter: Zenoh's access-control lines at trace, its TLS link warnings.
pub fn refusal_filter() -> tracing_subscriber::filter::Targets {
    tracing_subscriber::filter::Targets::new()
        .with_target(ACL_TARGET, tracing::Level::TRACE)
        .with_target(TLS_TARGET, tracing::Level::WARN)
}

/// Logs refusals as they come: each kind's first at once, then one line per [`REPEAT_EVERY`]
/// with the count since. Runs until every sender is gone.
pub fn log_refusals(rx: Receiver<Refusal>) {
    let mut seen: HashMap<Refusal, (Instant, u64)> = HashMap::new();
    for r in rx {
        let now = Instant::now();
        let entry = seen.entry(r.clone()).or_insert((now - REPEAT_EVERY, 0));
        entry.1 += 1;
        if now.duration_since(entry.0) < REPEAT_EVERY {
            continue;
        }
        let times = std::mem::take(&mut entry.1);
        entry.0 = now;
        match r {
            Refusal::Denied {
                identity,
                zid,
                action,
                key,
            } => tracing::warn!(
                target: "push_node::secure",
                %identity, %action, %key, %zid, times,
                "the mesh's policy denied this"
            ),
            Refusal::LinkRefused { reason, meaning } => tracing::warn!(
                target: "push_node::secure",
                %reason, times,
                "refused a TLS link: {meaning}"
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenohs_access_control_lines_parse() {
        assert_eq!(
            parse_acl_line("a1b2 on logger is unauthorized to Put on push/husky0/cmd_vel"),
            Some(AclLine::Decision {
                zid: "a1b2".into(),
                subject: "logger".into(),
                allowed: false,
                action: "Put".into(),
                key: "push/husky0/cmd_vel".into(),
            })
        );
        assert_eq!(
            parse_acl_line("c3 on mppi is authorized to Declare Subscriber on push/*/state"),
            Some(AclLine::Decision {
                zid: "c3".into(),
                subject: "mppi".into(),
                allowed: true,
                action: "Declare Subscriber".into(),
                key: "push/*/state".into(),
            })
        );
        assert_eq!(
            parse_acl_line("Using cached result: a1b2 is unauthorized to Put on push/r/goal"),
            Some(AclLine::CachedDenial {
                zid: "a1b2".into(),
                action: "Put".into(),
                key: "push/r/goal".into(),
            })
        );
        assert_eq!(
            parse_acl_line(
                "ff did not match any configured ACL subject. Default permission `Deny` will be applied on all messages"
            ),
            Some(AclLine::NoSubject { zid: "ff".into() })
        );
        assert_eq!(parse_acl_line("Access control is enabled"), None);
        assert_eq!(
            parse_acl_line("ACL (ingress): caching permissions for `x` ..."),
            None
        );
    }

    #[test]
    fn a_cached_denial_names_the_identity_learnt_earlier() {
        let (tx, _rx) = std::sync::mpsc::channel();
        let layer = RefusalLayer::new(tx);
        let t = tracing::Level::TRACE;
        assert_eq!(
            layer.read(
                ACL_TARGET,
                t,
                "z1 on Interface(lo)+CertCommonName(logger)+Transport(Tls)+z1 is unauthorized to Put (ingress) on push/r/cmd_vel"
            ),
            None,
            "a per-subject decision is no refusal"
        );
        let denied = layer.read(
            ACL_TARGET,
            t,
            "Using cached result: z1 is unauthorized to Put (ingress) on push/r/cmd_vel",
        );
        assert_eq!(
            denied,
            Some(Refusal::Denied {
                identity: "logger".into(),
                zid: "z1".into(),
                action: "Put (ingress)".into(),
                key: "push/r/cmd_vel".into(),
            })
        );
        // Another module's trace line is not ours.
        assert_eq!(
            layer.read(
                "zenoh::net::routing",
                t,
                "z1 on logger is unauthorized to Put on k"
            ),
            None
        );
    }

    #[test]
    fn the_identity_is_the_common_name_or_the_user_name() {
        assert_eq!(
            identity_of("Interface(lo)+CertCommonName(mppi)+Transport(Tls)+ab12"),
            "mppi"
        );
        assert_eq!(identity_of("Username(operator)+Transport(Tcp)"), "operator");
        assert_eq!(identity_of("ab12"), "ab12");
    }

    #[test]
    fn a_refused_handshake_says_what_it_means() {
        let (tx, _rx) = std::sync::mpsc::channel();
        let layer = RefusalLayer::new(tx);
        let w = tracing::Level::WARN;
        let r = layer.read(
            "zenoh_link_tls::unicast",
            w,
            "invalid peer certificate: UnknownIssuer. Hint: increase the system open file limit.",
        );
        let Some(Refusal::LinkRefused { reason, meaning }) = r else {
            panic!("{r:?}");
        };
        assert_eq!(reason, "invalid peer certificate: UnknownIssuer");
        assert!(meaning.contains("CA"), "{meaning}");
        assert!(tls_meaning("invalid peer certificate: Expired").contains("expired"));
        assert!(tls_meaning("received fatal alert: UnknownCA").contains("CA"));
        assert!(tls_meaning("peer sent no certificates").contains("no certificate"));
        // The same module's unrelated warning is not a refusal.
        assert_eq!(
            layer.read(
                "zenoh_link_tls::unicast",
                w,
                "Too many open files. Hint: increase the system open file limit."
            ),
            None
        );
    }
}
