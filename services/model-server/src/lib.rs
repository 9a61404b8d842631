//! The model server: loads a model directory and serves `push/model/<name>/rollout` (one query per
//! control cycle: start state + K×T controls → robot poses, object means and variances for every
//! sample and step) and `push/model/<name>/info`. A controller may send its cycle's noise instead
//! of the controls (the server draws the same samples, [`push_models::sampling`]) and ask for the
//! rollouts scored (the server runs the controller's cost terms, [`push_models::scoring`], on a
//! scoring context it keeps by id): then a query of a few hundred bytes gets K costs back instead
//! of K × T × 9 values; a context can also be sent ahead of its first query
//! (`push/model/<name>/context`), so that a changed corridor is built between the client's
//! cycles, not inside one. Queries that arrive together are served as one
//! parallel batch. A malformed query gets an error reply that says what is wrong; the server keeps
//! serving. The rollout itself is [`push_models::rollout`], the same code controllers call
//! in-process.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod admission;

use admission::{Admission, AdmissionConfig, Pending};

use push_models::corridor::CorridorConfig;
use push_models::ensemble::{Ensemble, ModelCard};
use push_models::envelope::Envelope;
use push_models::inference::{Precision, Predictor};
use push_models::kinematics::RobotLimits;
use push_models::rollout::{rollout, RolloutSpec};
use push_models::sampling::{draw_noise, perturbed_controls_with, DrawnNoise, NoiseSpec};
use push_models::scoring::{score_rollouts, ScoringContext};
use push_node::convert::{
    object_from_msg, robot_from_msg, rollout_spec_from_msg, sampling_from_msg, scores_to_reply,
    scoring_context_from_msg,
};
use push_node::{now_ns, Node, NodeError, TypedQuery, TypedQueryable};
use push_proto::keys;
use push_proto::msg;
use std::collections::VecDeque;
use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Largest K × T a query may ask for (bounded memory: 2048 × 50).
pub const MAX_SAMPLE_STEPS: u64 = 2048 * 50;

/// The warm-up rollout's size: the default controller's K and T.
const WARM_UP_SAMPLES: usize = 512;
const WARM_UP_HORIZON: usize = 40;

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

/// Cycles' noise a server keeps drawn ahead (the next cycle of the last few clients that sent
/// their noise).
pub const MAX_NOISE_AHEAD: usize = 8;

/// The noise of clients' next cycles: what to draw once the current replies are out, and what
/// is drawn. A client that sends its cycle's noise ([`push_models::sampling`]) leaves its
/// generator where the draw of that cycle ends, which is where its next cycle's draw begins; so
/// the server draws that next cycle's noise between the client's queries, and the next query
/// only adds and clamps. The draw is a pure function of the noise and K × T, so a draw ahead
/// serves any query that asks for exactly it, and none other.
#[derive(Debug, Default)]
pub struct NoiseAhead {
    /// To draw once the current replies are out: the noise, K and T (bounded:
    /// [`MAX_NOISE_AHEAD`]).
    planned: Vec<(NoiseSpec, usize, usize)>,
    /// Drawn, the most recent first (bounded: [`MAX_NOISE_AHEAD`]).
    drawn: VecDeque<DrawnNoise>,
}

impl NoiseAhead {
    /// The draw ahead of `k` samples of `t` steps from `spec`, taken out, if there is one.
    fn take(&mut self, spec: &NoiseSpec, k: usize, t: usize) -> Option<DrawnNoise> {
        let i = self.drawn.iter().position(|d| d.is_for(spec, k, t))?;
        self.drawn.remove(i)
    }

    /// Draws held.
    pub fn len(&self) -> usize {
        self.drawn.len()
    }

    /// No draw held.
    pub fn is_empty(&self) -> bool {
        self.drawn.is_empty()
    }
}

/// A loaded model ready to serve.
pub struct ModelService {
    /// The ensemble packed for inference in f32.
    pub f32: Predictor,
    /// The ensemble packed for inference in bf16 (f32 kernels where the CPU has no bf16).
    pub bf16: Predictor,
    /// The precision of requests that name none.
    pub default_precision: Precision,
    /// Its description.
    pub card: ModelCard,
    /// Kinematic substeps per step for requests that carry no physics (from `--world`).
    pub substeps: usize,
    /// Robot limits for requests that carry no physics (from `--world`).
    pub limits: RobotLimits,
    /// Scoring contexts sent by clients.
    pub contexts: Mutex<ContextCache>,
    /// The noise of clients' next cycles, drawn between their queries.
    pub noise_ahead: Mutex<NoiseAhead>,
}

impl ModelService {
    /// A service of this model in both precisions, `precision` for requests that name none;
    /// `substeps` and `limits` serve requests that carry no physics.
    pub fn new(
        ensemble: &Ensemble,
        precision: Precision,
        card: ModelCard,
        substeps: usize,
        limits: RobotLimits,
    ) -> Self {
        ModelService {
            f32: Predictor::new(ensemble, Precision::F32),
            bf16: Predictor::new(ensemble, Precision::Bf16),
            default_precision: precision,
            card,
            substeps,
            limits,
            contexts: Mutex::new(ContextCache::default()),
            noise_ahead: Mutex::new(NoiseAhead::default()),
        }
    }

    /// The predictor of a request's precision (the server's default when it names none).
    pub fn predictor(&self, precision: i32) -> &Predictor {
        let precision = match msg::Precision::try_from(precision) {
            Ok(msg::Precision::F32) => Precision::F32,
            Ok(msg::Precision::Bf16) => Precision::Bf16,
            _ => self.default_precision,
        };
        match precision {
            Precision::F32 => &self.f32,
            Precision::Bf16 => &self.bf16,
        }
    }

    /// The scoring context a request refers to (inserting the one it carries); `Ok(None)` when it
    /// refers to one this server does not hold.
    fn scoring_context(
        &self,
        s: &msg::ScoringRequest,
    ) -> Result<Option<Arc<ScoringContext>>, String> {
        self.context_of(s.context_id, s.context.as_ref())
    }

    /// The context of `id`: the one held, else the one `carried` (built and kept), else `None`.
    fn context_of(
        &self,
        id: u64,
        carried: Option<&msg::ScoringContext>,
    ) -> Result<Option<Arc<ScoringContext>>, String> {
        // A poisoned lock only means another query panicked mid-insert; the cache is still a
        // list of whole entries.
        let cache = || self.contexts.lock().unwrap_or_else(|p| p.into_inner());
        // An id names one context: one sent again (its first reply was late, or it was sent
        // ahead and carried by a query too) is not rebuilt.
        if let Some(c) = cache().get(id) {
            return Ok(Some(c));
        }
        let Some(m) = carried else {
            return Ok(None);
        };
        // Built outside the lock: a corridor's field takes a core a few ms, and a query of a
        // context already held does not wait for it.
        let built = Arc::new(
            scoring_context_from_msg(m, CorridorConfig::default().cap)
                .map_err(|e| e.to_string())?,
        );
        let mut held = cache();
        // The same id built meanwhile from its other copy (sent ahead and carried): keep one.
        if let Some(c) = held.get(id) {
            return Ok(Some(c));
        }
        held.insert(id, built.clone());
        Ok(Some(built))
    }

    /// Keeps a context sent ahead of the queries that use it (its corridor's field built now,
    /// between the client's cycles): the acknowledgement, or why it was refused.
    pub fn hold_context(&self, up: &msg::ContextUpload) -> msg::ContextAck {
        let error = match self.context_of(up.context_id, up.context.as_ref()) {
            Ok(Some(_)) => String::new(),
            Ok(None) => "no context in the upload".into(),
            Err(e) => e,
        };
        msg::ContextAck {
            header: Some(msg::Header {
                stamp_ns: now_ns(),
                seq: up.header.as_ref().map_or(0, |h| h.seq),
                frame_id: String::new(),
            }),
            context_id: up.context_id,
            error,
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
                    let mut reply = self.reply(req);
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
                let (k, t) = (spec.samples, nominal.len());
                let mut c = Vec::new();
                let ahead = lock(&self.noise_ahead).take(&noise, k, t);
                let after =
                    perturbed_controls_with(ahead, &nominal, &noise, &limits, k, &mut c, None);
                // The client's next cycle draws from where this one ends.
                let next = NoiseSpec {
                    generator: after,
                    ..noise
                };
                let mut held = lock(&self.noise_ahead);
                held.planned.push((next, k, t));
                // Bounded for a caller that never draws ahead: only the newest are worth it.
                if held.planned.len() > MAX_NOISE_AHEAD {
                    held.planned.remove(0);
                }
                drop(held);
                drawn = c;
                &drawn[..]
            }
            None => &req.controls[..],
        };
        let out = rollout(
            self.predictor(req.precision),
            &robot,
            &object,
            controls,
            &spec,
        );
        // Nothing non-finite leaves the server: such a rollout is an error reply.
        let arrays = [&out.object_mean, &out.object_var, &out.robot];
        if arrays.iter().any(|a| a.iter().any(|v| !v.is_finite())) {
            return Err("the rollout is not finite (start state or controls out of range)".into());
        }
        let Some((context, stride)) = context else {
            let mut reply = self.reply(req);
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
        let mut reply = self.reply(req);
        scores_to_reply(&mut reply, &scores, &context.weights);
        reply.compute_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(reply)
    }

    /// Draws the noise of the next cycles of the clients served since the last call (for the
    /// time between queries: [`NoiseAhead`]).
    pub fn draw_noise_ahead(&self) {
        let planned = std::mem::take(&mut lock(&self.noise_ahead).planned);
        for (spec, k, t) in planned {
            if lock(&self.noise_ahead)
                .drawn
                .iter()
                .any(|d| d.is_for(&spec, k, t))
            {
                continue;
            }
            let drawn = draw_noise(&spec, k, t);
            let mut held = lock(&self.noise_ahead);
            held.drawn.push_front(drawn);
            held.drawn.truncate(MAX_NOISE_AHEAD);
        }
    }

    /// An empty reply to `req`.
    fn reply(&self, req: &msg::RolloutRequest) -> msg::RolloutReply {
        msg::RolloutReply {
            header: Some(msg::Header {
                stamp_ns: now_ns(),
                seq: req.header.as_ref().map_or(0, |h| h.seq),
                frame_id: "world".into(),
            }),
            model: self.card.name.clone(),
            samples: req.samples,
            horizon: req.horizon,
            ..Default::default()
        }
    }

    /// One rollout of the default controller's size (K = 512, T = 40) in the default precision,
    /// dropped: see [`push_models::rollout::warm_up`].
    pub fn warm_up(&self) {
        let spec = RolloutSpec {
            samples: WARM_UP_SAMPLES,
            horizon: WARM_UP_HORIZON,
            dt: self.card.dt,
            substeps: self.substeps,
            limits: self.limits,
        };
        push_models::rollout::warm_up(self.predictor(0), &spec);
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

/// Serves until `shutdown` resolves: queries are admitted as they arrive (or refused at once,
/// [`admission`]) while a worker serves the batches.
pub async fn serve(
    node: &Node,
    service: ModelService,
    shutdown: impl Future<Output = ()>,
) -> Result<(), NodeError> {
    serve_with(node, service, AdmissionConfig::default(), shutdown).await
}

/// [`serve`] with these queue limits.
pub async fn serve_with(
    node: &Node,
    service: ModelService,
    limits: AdmissionConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<(), NodeError> {
    keys::check_name("model", &service.card.name)?;
    let rollouts: TypedQueryable<msg::RolloutRequest> =
        TypedQueryable::declare(node.session(), keys::model_rollout(&service.card.name)).await?;
    let infos: TypedQueryable<msg::Header> =
        TypedQueryable::declare(node.session(), keys::model_info(&service.card.name)).await?;
    let uploads: TypedQueryable<msg::ContextUpload> =
        TypedQueryable::declare(node.session(), keys::model_context(&service.card.name)).await?;
    tracing::info!(model = %service.card.name, "model server ready");
    let service = Arc::new(service);
    let queue = Arc::new(Mutex::new(Admission::new(limits)));
    let wake = Arc::new(tokio::sync::Notify::new());
    let clock = WorkClock::default();
    let worker = tokio::spawn(serve_batches(
        service.clone(),
        queue.clone(),
        wake.clone(),
        clock.clone(),
    ));
    let warn = push_node::RateLimited::default();
    tokio::pin!(shutdown);
    let result = loop {
        tokio::select! {
            _ = &mut shutdown => break Ok(()),
            q = rollouts.recv() => {
                let Some(q) = q else { break Ok(()) };
                let r = &q.request;
                let pending = Pending {
                    client: r.client.clone(),
                    sample_steps: r.samples as u64 * r.horizon as u64,
                    arrived: Instant::now(),
                    budget: (r.budget_ms > 0.0).then(|| Duration::from_secs_f64(r.budget_ms / 1e3)),
                    work_at_arrival_us: clock.now_us(),
                    item: q,
                };
                let admitted = lock(&queue).admit(pending);
                match admitted {
                    Ok(()) => wake.notify_one(),
                    Err(refused) => {
                        let (p, why) = *refused;
                        if let Some(n) = warn.due("refused") {
                            tracing::warn!(client = %p.client, reason = %why, refused = n, "rollout queries refused");
                        }
                        if let Err(e) = p.item.reply_error(&why.to_string()).await {
                            tracing::debug!(error = %e, "could not send a refusal");
                        }
                    }
                }
            }
            q = infos.recv() => {
                let Some(q) = q else { break Ok(()) };
                if let Err(e) = q.reply(&service.info()).await {
                    tracing::warn!(error = %e, "could not send model info");
                }
            }
            q = uploads.recv() => {
                let Some(q) = q else { break Ok(()) };
                // Building a corridor's field takes a core a few ms: off this loop, which
                // admits the rollout queries.
                let svc = service.clone();
                tokio::spawn(async move {
                    let held = tokio::task::spawn_blocking(move || (svc.hold_context(&q.request), q)).await;
                    match held {
                        Ok((ack, q)) => {
                            if !ack.error.is_empty() {
                                push_node::warn_every_second!(error = %ack.error, "scoring context refused");
                            }
                            if let Err(e) = q.reply(&ack).await {
                                tracing::debug!(error = %e, "could not acknowledge a context");
                            }
                        }
                        Err(_) => tracing::error!("holding a scoring context panicked"),
                    }
                });
            }
        }
    };
    worker.abort();
    let stats = lock(&queue).stats();
    tracing::info!(
        admitted = stats.admitted,
        refused = stats.refused,
        expired = stats.expired,
        batches = stats.batches,
        "model server stops"
    );
    result
}

/// The queue's lock (a poisoned one only means a panic elsewhere mid-call; the queue's own
/// methods leave it whole).
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The server's compute clock: the time its worker has spent serving queries, µs. A query's
/// wait behind other queries is how far the clock moved between its arrival and its turn; the
/// rest of its queue time is the server picking it up (a busy machine, not another client).
#[derive(Clone, Default)]
struct WorkClock(Arc<AtomicU64>);

impl WorkClock {
    /// The time spent serving so far, µs.
    fn now_us(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }

    /// One more query served in `spent`.
    fn advance(&self, spent: Duration) {
        let us = u64::try_from(spent.as_micros()).unwrap_or(u64::MAX);
        self.0.fetch_add(us, Ordering::Relaxed);
    }

    /// Of a wait of `waited_ms` that began at clock reading `since_us`, the part spent behind
    /// other queries, ms (at most the wait: the query served when it arrived counts whole).
    fn behind_ms(&self, since_us: u64, waited_ms: f64) -> f64 {
        let behind = self.now_us().saturating_sub(since_us) as f64 / 1e3;
        behind.min(waited_ms.max(0.0))
    }
}

/// The worker: takes the next batch whenever there is one and serves its queries one after
/// another in the batch's order, each on all cores (the rollout is parallel inside; a batch's
/// queries computed side by side would all finish as late as the largest), replying to each as
/// soon as it is done. A query whose client has given up by the time its turn comes is answered
/// without being computed.
async fn serve_batches(
    service: Arc<ModelService>,
    queue: Arc<Mutex<Admission<TypedQuery<msg::RolloutRequest>>>>,
    wake: Arc<tokio::sync::Notify>,
    clock: WorkClock,
) {
    let warn = push_node::RateLimited::default();
    // Served anything since memory was last handed back.
    let mut dirty = false;
    loop {
        // After a second with nothing to do (a burst is over), hand the freed request and reply
        // buffers back to the system instead of keeping the burst's high-water mark.
        if tokio::time::timeout(Duration::from_secs(1), wake.notified())
            .await
            .is_err()
        {
            if std::mem::take(&mut dirty) {
                release_free_memory();
            }
            continue;
        }
        dirty = true;
        loop {
            let drawn = Instant::now();
            let batch = lock(&queue).next_batch(drawn);
            let size = batch.serve.len() as u32;
            let mut expired = batch.expired;
            for p in batch.serve {
                if p.expired(Instant::now()) {
                    lock(&queue).count_expired(1);
                    expired.push(p);
                    continue;
                }
                let svc = service.clone();
                let turn = Instant::now();
                let queue_ms = p.waited(turn).as_secs_f64() * 1e3;
                let behind_ms = clock.behind_ms(p.work_at_arrival_us, queue_ms);
                // Computed and answered on one blocking thread: the reply leaves from where it
                // was computed, without a hop back to the runtime first. The compute clock
                // moves before the reply leaves: a client's next query, sent on receipt, has
                // not waited behind this one.
                let on_clock = clock.clone();
                let served = tokio::task::spawn_blocking(move || {
                    let computed = svc.handle(&p.item.request);
                    on_clock.advance(turn.elapsed());
                    match computed {
                        Ok(mut reply) => {
                            reply.queue_ms = queue_ms;
                            reply.queued_behind_ms = behind_ms;
                            reply.batch_size = size;
                            match p.item.reply_blocking(&reply) {
                                Ok(()) => Served::Answered,
                                Err(e) => Served::Unsent(e.to_string()),
                            }
                        }
                        Err(why) => match p.item.reply_error_blocking(&why) {
                            Ok(()) => Served::Refused(why),
                            Err(e) => Served::Unsent(e.to_string()),
                        },
                    }
                })
                .await;
                match served {
                    Ok(Served::Answered) => {}
                    Ok(Served::Refused(e)) => {
                        if let Some(n) = warn.due("bad query") {
                            tracing::warn!(error = %e, refused = n, "rollout queries refused");
                        }
                    }
                    Ok(Served::Unsent(e)) => {
                        if let Some(n) = warn.due("reply") {
                            tracing::warn!(error = %e, failed = n, "could not send replies");
                        }
                    }
                    // The computation panicked: the query's channel went with it (its client
                    // times out); the server goes on, its time on the clock.
                    Err(_) => {
                        clock.advance(turn.elapsed());
                        tracing::error!("a rollout's computation panicked");
                    }
                }
            }
            for p in &expired {
                if let Some(n) = warn.due("expired") {
                    tracing::warn!(client = %p.client, expired = n, "queries dropped: their clients gave up");
                }
                let text = format!(
                    "expired: waited {:.1} ms in the queue, past its client's budget",
                    p.waited(Instant::now()).as_secs_f64() * 1e3
                );
                let _ = p.item.reply_error(&text).await;
            }
            if size == 0 && expired.is_empty() {
                // Nothing waits: the idle time draws the next noise of the clients just served
                // (a query still queued is not held up by another client's draw).
                let svc = service.clone();
                if tokio::task::spawn_blocking(move || svc.draw_noise_ahead())
                    .await
                    .is_err()
                {
                    tracing::error!("drawing noise ahead panicked");
                }
                break;
            }
        }
    }
}

/// How one query was served.
enum Served {
    /// Its reply is sent.
    Answered,
    /// It was refused (an error reply saying why is sent).
    Refused(String),
    /// Its reply or refusal could not be sent.
    Unsent(String),
}

/// Returns the allocator's free memory to the system (glibc's `malloc_trim`; nothing elsewhere).
/// No safe wrapper exists in a well-kept crate; this is the model server's one unsafe call.
#[allow(unsafe_code)]
fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks the allocator's own free lists; it takes no pointers and
    // is thread-safe in glibc.
    unsafe {
        libc::malloc_trim(0);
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
    let service = ModelService::new(
        &ensemble,
        args.precision,
        card,
        world.physics.substeps as usize,
        world.robot.limits,
    );
    tracing::info!(
        kernel = service.predictor(0).kernel_name(),
        precision = %args.precision,
        "inference kernels (requests may ask for f32 or bf16)"
    );
    // Before the node's liveliness token goes up: a controller that sees the server sends its
    // first queries at once, and they would wait behind the warm-up (or, without it, pay for
    // the workers' buffers and the kernels' pages themselves). Nothing else runs yet.
    let warm = std::time::Instant::now();
    service.warm_up();
    tracing::info!(
        ms = warm.elapsed().as_secs_f64() * 1e3,
        "warmed up (one K = 512, T = 40 rollout)"
    );
    let node = Node::start(mesh, "model-server").await?;
    let result = serve(&node, service, push_node::shutdown_signal()).await;
    node.close().await?;
    Ok(result?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use push_models::kinematics::RobotLimits;
    use push_models::sampling::perturbed_controls;
    use push_models::{ObjectState, Pose2, RobotState};
    use push_node::convert::{rollout_request_to_msg, sampling_to_msg};
    use rand::SeedableRng;

    fn service() -> ModelService {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/trained/sim-box");
        let (ensemble, card) = push_models::ensemble::load(&dir).unwrap();
        ModelService::new(&ensemble, Precision::F32, card, 12, RobotLimits::default())
    }

    #[test]
    fn a_querys_wait_behind_others_is_the_serving_done_since_it_arrived_and_at_most_its_wait() {
        let clock = WorkClock::default();
        clock.advance(Duration::from_millis(40));
        // Arrived now: whatever was served before does not count.
        let arrival = clock.now_us();
        assert_eq!(clock.behind_ms(arrival, 5.0), 0.0, "only picked up late");
        // Two other queries served while it waited 30 ms.
        clock.advance(Duration::from_millis(12));
        clock.advance(Duration::from_micros(12_500));
        assert_eq!(clock.behind_ms(arrival, 30.0), 24.5);
        // The query in progress when it arrived counts whole, so the wait caps it.
        assert_eq!(clock.behind_ms(arrival, 20.0), 20.0);
        assert_eq!(clock.behind_ms(arrival, -1.0), 0.0);
    }

    /// A query of `k` samples of `t` steps whose controls the server draws from `noise`.
    fn sampled_request(noise: &NoiseSpec, k: usize, t: usize) -> msg::RolloutRequest {
        let limits = RobotLimits::default();
        let spec = RolloutSpec {
            samples: k,
            horizon: t,
            dt: 0.1,
            substeps: 12,
            limits,
        };
        let robot = RobotState {
            pose: Pose2::new(-0.655, 0.0, 0.0),
            v: 0.2,
            omega: 0.0,
        };
        let object = ObjectState::at_rest(Pose2::new(0.0, 0.0, 0.0));
        let nominal: Vec<[f64; 2]> = (0..t).map(|j| [0.3, 0.02 * j as f64]).collect();
        let mut req = rollout_request_to_msg(
            msg::Header::default(),
            "",
            &robot,
            &object,
            &spec,
            Vec::new(),
        );
        req.sampling = sampling_to_msg(&nominal, noise, &limits);
        req
    }

    #[test]
    fn a_clients_next_noise_is_drawn_between_its_queries_and_changes_no_reply() {
        let (ahead, plain) = (service(), service());
        let mut noise = NoiseSpec {
            std: [0.3, 1.4],
            correlation: 0.5,
            generator: rand_pcg::Pcg64Mcg::seed_from_u64(3),
        };
        let (k, t) = (48, 10);
        for cycle in 0..3 {
            let req = sampled_request(&noise, k, t);
            let (a, b) = (ahead.handle(&req).unwrap(), plain.handle(&req).unwrap());
            assert_eq!(a.object_mean, b.object_mean, "cycle {cycle}");
            assert_eq!(a.object_var, b.object_var, "cycle {cycle}");
            assert_eq!(a.robot, b.robot, "cycle {cycle}");
            // Served from the draw ahead from cycle 1 on: it is taken out.
            assert!(lock(&ahead.noise_ahead).is_empty(), "cycle {cycle}");
            // Between the queries: `ahead` draws the next cycle's noise, `plain` never does.
            ahead.draw_noise_ahead();
            assert_eq!(lock(&ahead.noise_ahead).len(), 1);
            lock(&plain.noise_ahead).planned.clear();
            // The client's generator after its draw of this cycle.
            let mut c = Vec::new();
            let limits = RobotLimits::default();
            noise.generator =
                perturbed_controls(&[[0.0, 0.0]; 10], &noise, &limits, k, &mut c, None);
        }
        // A query that asks for another K (the client's deadline cut it) is drawn as it asks,
        // and the draw ahead for the old K is kept for no one but ages out.
        let req = sampled_request(&noise, 20, t);
        let (a, b) = (ahead.handle(&req).unwrap(), plain.handle(&req).unwrap());
        assert_eq!(a.object_mean, b.object_mean);
        assert_eq!(lock(&ahead.noise_ahead).len(), 1);
        for _ in 0..MAX_NOISE_AHEAD + 2 {
            ahead.draw_noise_ahead();
            let next = sampled_request(&noise, 20, t);
            ahead.handle(&next).unwrap();
        }
        assert!(lock(&ahead.noise_ahead).len() <= MAX_NOISE_AHEAD);
        // A caller that only ever handles queries and never draws ahead keeps a bounded list.
        for _ in 0..MAX_NOISE_AHEAD + 3 {
            plain.handle(&sampled_request(&noise, 20, t)).unwrap();
        }
        assert_eq!(lock(&plain.noise_ahead).planned.len(), MAX_NOISE_AHEAD);
    }
}
