//! The model server: loads a model directory and serves `push/model/<name>/rollout` (one query per
//! control cycle: start state + K×T controls → robot poses, object means and variances for every
//! sample and step) and `push/model/<name>/info`. A controller may send its cycle's noise instead
//! of the controls (the server draws the same samples, [`push_models::sampling`]) and ask for the
//! rollouts scored (the server runs the controller's cost terms, [`push_models::scoring`], on a
//! scoring context it keeps by id): then a query of a few hundred bytes gets K costs back instead
//! of K × T × 9 values. Queries that arrive together are served as one
//! parallel batch. A malformed query gets an error reply that says what is wrong; the server keeps
//! serving. The rollout itself is [`push_models::rollout`], the same code controllers call
//! in-process.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

use push_models::corridor::CorridorConfig;
use push_models::ensemble::ModelCard;
use push_models::envelope::Envelope;
use push_models::inference::{Precision, Predictor};
use push_models::kinematics::RobotLimits;
use push_models::rollout::{rollout, RolloutSpec};
use push_models::sampling::perturbed_controls;
use push_models::scoring::{score_rollouts, ScoringContext};
use push_node::convert::{
    object_from_msg, robot_from_msg, rollout_spec_from_msg, sampling_from_msg, scores_to_reply,
    scoring_context_from_msg,
};
use push_node::{now_ns, Node, NodeError, TypedQuery, TypedQueryable};
use push_proto::keys;
use push_proto::msg;
use rayon::prelude::*;
use std::collections::VecDeque;
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Largest K × T a query may ask for (bounded memory: 2048 × 50).
pub const MAX_SAMPLE_STEPS: u64 = 2048 * 50;

/// Scoring contexts a server keeps (the most recently sent; one or two per controller).
pub const MAX_CONTEXTS: usize = 32;

/// The scoring contexts clients sent, by id, the most recent first (bounded: [`MAX_CONTEXTS`]).
#[derive(Debug, Default)]
pub struct ContextCache {
    entries: VecDeque<(u64, Arc<ScoringContext>)>,
}

impl ContextCache {
    /// The context of this id, if held.
    pub fn get(&self, id: u64) -> Option<Arc<ScoringContext>> {
        self.entries
            .iter()
            .find(|(i, _)| *i == id)
            .map(|(_, c)| c.clone())
    }

    /// Keeps a context under its id (replacing one of the same id; the oldest goes when full).
    pub fn insert(&mut self, id: u64, context: Arc<ScoringContext>) {
        self.entries.retain(|(i, _)| *i != id);
        self.entries.push_front((id, context));
        self.entries.truncate(MAX_CONTEXTS);
    }

    /// Contexts held.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// No context held.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// A loaded model ready to serve.
pub struct ModelService {
    /// The ensemble, packed for inference.
    pub predictor: Predictor,
    /// Its description.
    pub card: ModelCard,
    /// Kinematic substeps per step for requests that carry no physics (from `--world`).
    pub substeps: usize,
    /// Robot limits for requests that carry no physics (from `--world`).
    pub limits: RobotLimits,
    /// Scoring contexts sent by clients.
    pub contexts: Mutex<ContextCache>,
}

impl ModelService {
    /// A service of this model; `substeps` and `limits` serve requests that carry no physics.
    pub fn new(
        predictor: Predictor,
        card: ModelCard,
        substeps: usize,
        limits: RobotLimits,
    ) -> Self {
        ModelService {
            predictor,
            card,
            substeps,
            limits,
            contexts: Mutex::new(ContextCache::default()),
        }
    }

    /// The scoring context a request refers to (inserting the one it carries); `Ok(None)` when it
    /// refers to one this server does not hold.
    fn scoring_context(
        &self,
        s: &msg::ScoringRequest,
    ) -> Result<Option<Arc<ScoringContext>>, String> {
        // A poisoned lock only means another query panicked mid-insert; the cache is still a
        // list of whole entries.
        let mut cache = self.contexts.lock().unwrap_or_else(|p| p.into_inner());
        // An id names one context: one sent again (its first reply was late) is not rebuilt.
        if let Some(c) = cache.get(s.context_id) {
            return Ok(Some(c));
        }
        match &s.context {
            Some(m) => {
                let c = Arc::new(
                    scoring_context_from_msg(m, CorridorConfig::default().cap)
                        .map_err(|e| e.to_string())?,
                );
                cache.insert(s.context_id, c.clone());
                Ok(Some(c))
            }
            None => Ok(cache.get(s.context_id)),
        }
    }

    /// Serves one request: the reply, or an error text naming what is wrong.
    pub fn handle(&self, req: &msg::RolloutRequest) -> Result<msg::RolloutReply, String> {
        if !req.model.is_empty() && req.model != self.card.name {
            return Err(format!(
                "unknown model {:?}: this server serves {:?}",
                req.model, self.card.name
            ));
        }
        if (req.dt - self.card.dt).abs() > 1e-9 {
            return Err(format!(
                "dt {} does not match the model's control period {}",
                req.dt, self.card.dt
            ));
        }
        if req.samples as u64 * req.horizon as u64 > MAX_SAMPLE_STEPS {
            return Err(format!(
                "K x T = {} x {} exceeds the limit of {MAX_SAMPLE_STEPS}",
                req.samples, req.horizon
            ));
        }
        let (robot, object) = match (&req.robot, &req.object) {
            (Some(r), Some(o)) => (robot_from_msg(r), object_from_msg(o)),
            _ => return Err("missing start state".into()),
        };
        // A finite but absurd start (x = 1e300) would roll out into infinities.
        Envelope::default()
            .check_state(&robot, &object)
            .map_err(|e| format!("start state: {e}"))?;
        // The request's physics (the controller's world), so that the remote rollout is the
        // in-process one; an older client that sends none gets this server's world.
        let spec = rollout_spec_from_msg(req).unwrap_or(RolloutSpec {
            samples: req.samples as usize,
            horizon: req.horizon as usize,
            dt: req.dt,
            substeps: self.substeps,
            limits: self.limits,
        });
        let context = match &req.scoring {
            Some(sr) => match self.scoring_context(sr)? {
                Some(c) => Some((c, sr.trajectory_stride as usize)),
                None => {
                    let mut reply = self.reply(req, 0.0);
                    reply.context_unknown = true;
                    return Ok(reply);
                }
            },
            None => None,
        };
        let start = Instant::now();
        let drawn;
        let controls = match &req.sampling {
            Some(sm) => {
                let (nominal, noise, limits) =
                    sampling_from_msg(sm).ok_or("sampling without limits")?;
                let (mut c, mut e) = (Vec::new(), Vec::new());
                perturbed_controls(&nominal, &noise, &limits, spec.samples, &mut c, &mut e);
                drawn = c;
                &drawn[..]
            }
            None => &req.controls[..],
        };
        let out = rollout(&self.predictor, &robot, &object, controls, &spec);
        // Nothing non-finite leaves the server: such a rollout is an error reply.
        let arrays = [&out.object_mean, &out.object_var, &out.robot];
        if arrays.iter().any(|a| a.iter().any(|v| !v.is_finite())) {
            return Err("the rollout is not finite (start state or controls out of range)".into());
        }
        let Some((context, stride)) = context else {
            let mut reply = self.reply(req, 0.0);
            reply.object_mean = out.object_mean;
            reply.object_var = out.object_var;
            reply.robot = out.robot;
            reply.compute_ms = start.elapsed().as_secs_f64() * 1e3;
            return Ok(reply);
        };
        let scores = score_rollouts(
            &context,
            &object,
            controls,
            &out,
            spec.samples,
            spec.horizon,
            stride,
        );
        if let Some(i) = scores.costs.iter().position(|c| !c.is_finite()) {
            return Err(format!("the cost of sample {i} is not finite"));
        }
        let mut reply = self.reply(req, 0.0);
        scores_to_reply(&mut reply, &scores, &context.weights);
        reply.compute_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(reply)
    }

    /// An empty reply to `req`.
    fn reply(&self, req: &msg::RolloutRequest, compute_ms: f64) -> msg::RolloutReply {
        msg::RolloutReply {
            header: Some(msg::Header {
                stamp_ns: now_ns(),
                seq: req.header.as_ref().map_or(0, |h| h.seq),
                frame_id: "world".into(),
            }),
            model: self.card.name.clone(),
            samples: req.samples,
            horizon: req.horizon,
            compute_ms,
            ..Default::default()
        }
    }

    /// The model's description on the wire.
    pub fn info(&self) -> msg::ModelInfo {
        msg::ModelInfo {
            header: Some(msg::Header {
                stamp_ns: now_ns(),
                seq: 0,
                frame_id: String::new(),
            }),
            name: self.card.name.clone(),
            members: self.card.members as u32,
            input_dim: self.card.input_dim as u32,
            output_dim: self.card.output_dim as u32,
            hidden: self.card.hidden.iter().map(|h| *h as u32).collect(),
            activation: self.card.activation.clone(),
            dataset_hash: self
                .card
                .dataset
                .get("sha256")
                .and_then(|v| v.as_str())
                .unwrap_or_default()
                .to_string(),
            metrics_json: serde_json::to_string(&self.card.metrics).unwrap_or_default(),
        }
    }
}

/// Serves until `shutdown` resolves.
pub async fn serve(
    node: &Node,
    service: ModelService,
    shutdown: impl Future<Output = ()>,
) -> Result<(), NodeError> {
    keys::check_name("model", &service.card.name)?;
    let rollouts: TypedQueryable<msg::RolloutRequest> =
        TypedQueryable::declare(node.session(), keys::model_rollout(&service.card.name)).await?;
    let infos: TypedQueryable<msg::Header> =
        TypedQueryable::declare(node.session(), keys::model_info(&service.card.name)).await?;
    tracing::info!(model = %service.card.name, "model server ready");
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => return Ok(()),
            q = rollouts.recv() => {
                let Some(first) = q else { return Ok(()) };
                // Batch: everything already waiting is served together, in parallel.
                let mut batch: Vec<TypedQuery<msg::RolloutRequest>> = vec![first];
                while let Some(q) = rollouts.try_recv() {
                    batch.push(q);
                }
                let results: Vec<Result<msg::RolloutReply, String>> =
                    tokio::task::block_in_place(|| batch.par_iter().map(|q| service.handle(&q.request)).collect());
                for (q, r) in batch.iter().zip(results) {
                    let sent = match r {
                        Ok(reply) => q.reply(&reply).await,
                        Err(e) => {
                            tracing::warn!(error = %e, "rollout query refused");
                            q.reply_error(&e).await
                        }
                    };
                    if let Err(e) = sent {
                        tracing::warn!(error = %e, "could not send a reply");
                    }
                }
            }
            q = infos.recv() => {
                let Some(q) = q else { return Ok(()) };
                if let Err(e) = q.reply(&service.info()).await {
                    tracing::warn!(error = %e, "could not send model info");
                }
            }
        }
    }
}

/// Arguments of the model server (`push-model-server`, `pushctl model serve`).
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Model directory (model.json + weights.safetensors).
    #[arg(default_value = "models/trained/sim-box")]
    pub dir: std::path::PathBuf,
    /// World whose robot limits and substeps the kinematics use for requests that carry no
    /// physics of their own (default world when omitted; requests from this stack carry theirs).
    #[arg(long)]
    pub world: Option<std::path::PathBuf>,
    /// Precision of the network's products: bf16 (the hidden layers on AMX tiles, or with
    /// AVX512-BF16 dot products, where the CPU has them; f32 on other CPUs) or f32.
    #[arg(long, default_value = "bf16")]
    pub precision: Precision,
}

/// Loads the model and serves it until Ctrl-C or SIGTERM.
pub async fn run(mesh: &push_node::MeshArgs, args: &ServeArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    let (ensemble, card) = push_models::ensemble::load(&args.dir)
        .with_context(|| format!("loading model {}", args.dir.display()))?;
    let world = push_models::world::WorldConfig::load_or_default(args.world.as_deref())
        .context("loading the world")?;
    let predictor = Predictor::new(&ensemble, args.precision);
    tracing::info!(kernel = predictor.kernel_name(), "inference kernels");
    let service = ModelService::new(
        predictor,
        card,
        world.physics.substeps as usize,
        world.robot.limits,
    );
    let node = Node::start(mesh, "model-server").await?;
    let result = serve(&node, service, push_node::shutdown_signal()).await;
    node.close().await?;
    Ok(result?)
}
