//! The probabilistic ensemble (PETS-style, Sec 3.2): prediction (Eq 3.4–3.5), training with
//! candle (Gaussian NLL Eq 3.3, soft log-variance bounds with their penalty, per-member bootstrap,
//! AdamW, early stopping keeping the best weights), and the model directory (safetensors weights
//! + JSON description).

use crate::dataset::{INPUT_DIM, OUTPUT_DIM};
use crate::network::{Dense, Member, MemberOutput, Normalizer, Scratch};
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use thiserror::Error;

/// Errors of training, saving and loading.
#[derive(Debug, Error)]
pub enum ModelError {
    /// File system.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
    /// model.json does not parse.
    #[error("{path}: {detail}")]
    Json {
        /// File.
        path: String,
        /// Parser message.
        detail: String,
    },
    /// The weights file does not parse or does not match the description.
    #[error("{path}: {detail}")]
    Mismatch {
        /// File.
        path: String,
        /// What does not match.
        detail: String,
    },
    /// The tensor library failed.
    #[error("training: {0}")]
    Candle(#[from] candle_core::Error),
    /// Not enough data.
    #[error("training data: {0}")]
    Data(String),
}

/// Hyperparameters (Table 5.1 defaults; Table 3.2 ranges are all settable).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Ensemble members M.
    pub members: usize,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Learning rate.
    pub learning_rate: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Mini-batch size.
    pub batch_size: usize,
    /// Epoch limit.
    pub max_epochs: usize,
    /// Early-stopping patience, epochs without validation improvement.
    pub patience: usize,
    /// Initial (learned) log-variance bounds.
    pub min_logvar: f32,
    /// Initial (learned) log-variance upper bound.
    pub max_logvar: f32,
    /// Weight of the bound penalty Σ max − Σ min.
    pub logvar_penalty: f64,
    /// Seed: initial weights, bootstrap and batch order.
    pub seed: u64,
    /// Train the mean head with a plain MSE loss (the deterministic-network baseline); the
    /// variance head is then untrained and its variance meaningless.
    #[serde(default)]
    pub deterministic: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            members: 3,
            hidden: vec![128; 4],
            learning_rate: 5e-4,
            weight_decay: 1e-5,
            batch_size: 64,
            max_epochs: 300,
            patience: 25,
            min_logvar: -10.0,
            max_logvar: 0.5,
            logvar_penalty: 0.01,
            seed: 0,
            deterministic: false,
        }
    }
}

/// Ensemble prediction for one input: mean (Eq 3.4) and variance (Eq 3.5) of Δx, physical units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Prediction {
    /// Ensemble mean.
    pub mean: [f32; OUTPUT_DIM],
    /// Ensemble variance (aleatoric + epistemic).
    pub variance: [f32; OUTPUT_DIM],
}

/// A trained ensemble.
#[derive(Debug, Clone, PartialEq)]
pub struct Ensemble {
    /// Members.
    pub members: Vec<Member>,
    /// Input normaliser.
    pub input_norm: Normalizer,
    /// Output (target) normaliser.
    pub output_norm: Normalizer,
}

/// Reusable buffers for [`Ensemble::predict_batch`].
#[derive(Debug, Default, Clone)]
pub struct PredictScratch {
    x: Vec<f32>,
    scratch: Scratch,
    outs: Vec<MemberOutput>,
}

impl Ensemble {
    /// Predicts for `n` raw inputs (row-major n × INPUT_DIM), writing means and variances (physical
    /// units, n × OUTPUT_DIM each). Eq 3.4: mean of the members' means; Eq 3.5: mean of
    /// (σ²_m + μ²_m) minus the squared mean.
    pub fn predict_batch(
        &self,
        inputs: &[f32],
        n: usize,
        buf: &mut PredictScratch,
        mean: &mut Vec<f32>,
        variance: &mut Vec<f32>,
    ) {
        buf.x.clear();
        buf.x.extend_from_slice(&inputs[..n * INPUT_DIM]);
        for row in buf.x.chunks_exact_mut(INPUT_DIM) {
            self.input_norm.apply(row);
        }
        buf.outs.resize(self.members.len(), MemberOutput::default());
        for (m, out) in self.members.iter().zip(buf.outs.iter_mut()) {
            m.forward(&buf.x, n, &mut buf.scratch, out);
        }
        let mm = self.members.len() as f32;
        mean.clear();
        variance.clear();
        mean.resize(n * OUTPUT_DIM, 0.0);
        variance.resize(n * OUTPUT_DIM, 0.0);
        for i in 0..n * OUTPUT_DIM {
            let j = i % OUTPUT_DIM;
            let (s, mu) = (self.output_norm.std[j], self.output_norm.mean[j]);
            let mut sum = 0.0;
            let mut sum_sq = 0.0;
            for o in &buf.outs {
                let m = o.mean[i] * s + mu;
                let v = o.logvar[i].exp() * s * s;
                sum += m;
                sum_sq += v + m * m;
            }
            let m = sum / mm;
            mean[i] = m;
            variance[i] = (sum_sq / mm - m * m).max(0.0);
        }
    }

    /// One input.
    pub fn predict(&self, input: &[f32; INPUT_DIM]) -> Prediction {
        let mut buf = PredictScratch::default();
        let (mut m, mut v) = (Vec::new(), Vec::new());
        self.predict_batch(input, 1, &mut buf, &mut m, &mut v);
        let mut p = Prediction::default();
        p.mean.copy_from_slice(&m);
        p.variance.copy_from_slice(&v);
        p
    }

    /// Hidden widths of the members.
    pub fn hidden(&self) -> Vec<usize> {
        self.members
            .first()
            .map(|m| {
                m.layers[..m.layers.len() - 1]
                    .iter()
                    .map(|l| l.outputs)
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Multiply-adds per sample and member (the benchmark's FLOP count is twice this).
    pub fn macs_per_sample_member(&self) -> usize {
        self.members
            .first()
            .map(|m| m.layers.iter().map(|l| l.inputs * l.outputs).sum())
            .unwrap_or(0)
    }
}

// ---------------------------------------------------------------------------------------------
// Training (candle)

struct TrainMember {
    layers: Vec<(Var, Var)>,
    max_logvar: Var,
    min_logvar: Var,
}

fn kaiming_uniform(rng: &mut Pcg64Mcg, inputs: usize, outputs: usize) -> Vec<f32> {
    let bound = (6.0 / inputs as f64).sqrt() / 2.0f64.sqrt();
    (0..inputs * outputs)
        .map(|_| rng.random_range(-bound..bound) as f32)
        .collect()
}

impl TrainMember {
    fn new(cfg: &TrainConfig, rng: &mut Pcg64Mcg, dev: &Device) -> Result<Self, ModelError> {
        let mut dims = vec![INPUT_DIM];
        dims.extend(&cfg.hidden);
        dims.push(2 * OUTPUT_DIM);
        let mut layers = Vec::new();
        for w in dims.windows(2) {
            let weight = Tensor::from_vec(kaiming_uniform(rng, w[0], w[1]), (w[0], w[1]), dev)?;
            let bias = Tensor::zeros(w[1], DType::F32, dev)?;
            layers.push((Var::from_tensor(&weight)?, Var::from_tensor(&bias)?));
        }
        Ok(TrainMember {
            layers,
            max_logvar: Var::from_tensor(&Tensor::full(cfg.max_logvar, OUTPUT_DIM, dev)?)?,
            min_logvar: Var::from_tensor(&Tensor::full(cfg.min_logvar, OUTPUT_DIM, dev)?)?,
        })
    }

    fn vars(&self) -> Vec<Var> {
        let mut v: Vec<Var> = self
            .layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect();
        v.push(self.max_logvar.clone());
        v.push(self.min_logvar.clone());
        v
    }

    /// Normalised mean and soft-bounded log-variance for a batch.
    fn forward(&self, x: &Tensor) -> Result<(Tensor, Tensor), ModelError> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = h.matmul(w.as_tensor())?.broadcast_add(b.as_tensor())?;
            if i != last {
                h = h.relu()?;
            }
        }
        let mean = h.narrow(1, 0, OUTPUT_DIM)?;
        let raw = h.narrow(1, OUTPUT_DIM, OUTPUT_DIM)?;
        let max = self.max_logvar.as_tensor();
        let min = self.min_logvar.as_tensor();
        let lv = max.broadcast_sub(&softplus_t(&max.broadcast_sub(&raw)?)?)?;
        let lv = min.broadcast_add(&softplus_t(&lv.broadcast_sub(min)?)?)?;
        Ok((mean, lv))
    }

    /// Gaussian NLL (Eq 3.3, up to constants), averaged, plus the bound penalty; or the MSE of
    /// the mean for a deterministic network.
    fn loss(
        &self,
        x: &Tensor,
        y: &Tensor,
        penalty: f64,
        deterministic: bool,
    ) -> Result<Tensor, ModelError> {
        let (mean, lv) = self.forward(x)?;
        if deterministic {
            return Ok((mean - y)?.sqr()?.mean_all()?);
        }
        let nll = ((mean - y)?.sqr()? * lv.neg()?.exp()?)?
            .add(&lv)?
            .mean_all()?;
        let bound =
            (self.max_logvar.as_tensor().sum_all()? - self.min_logvar.as_tensor().sum_all()?)?;
        Ok((nll + (bound * penalty)?)?)
    }

    fn export(&self) -> Result<Member, ModelError> {
        let mut layers = Vec::new();
        for (w, b) in &self.layers {
            let (inputs, outputs) = w.as_tensor().dims2()?;
            layers.push(Dense {
                inputs,
                outputs,
                weight: w.as_tensor().flatten_all()?.to_vec1()?,
                bias: b.as_tensor().to_vec1()?,
            });
        }
        Ok(Member {
            layers,
            max_logvar: self.max_logvar.as_tensor().to_vec1()?,
            min_logvar: self.min_logvar.as_tensor().to_vec1()?,
        })
    }
}

fn softplus_t(x: &Tensor) -> Result<Tensor, candle_core::Error> {
    // softplus(x) = relu(x) + ln(1 + e^{−|x|})
    x.relu()? + ((x.abs()?.neg()?.exp()? + 1.0)?.log()?)
}

/// Candle forward pass of an exported member (for the equivalence test with the hand-written
/// inference): normalised mean and log-variance, row-major.
pub fn candle_member_forward(
    member: &Member,
    x: &[f32],
    n: usize,
) -> Result<MemberOutput, ModelError> {
    let dev = Device::Cpu;
    let mut layers = Vec::new();
    for l in &member.layers {
        layers.push((
            Var::from_tensor(&Tensor::from_vec(
                l.weight.clone(),
                (l.inputs, l.outputs),
                &dev,
            )?)?,
            Var::from_tensor(&Tensor::from_vec(l.bias.clone(), l.outputs, &dev)?)?,
        ));
    }
    let tm = TrainMember {
        layers,
        max_logvar: Var::from_tensor(&Tensor::from_vec(
            member.max_logvar.clone(),
            OUTPUT_DIM,
            &dev,
        )?)?,
        min_logvar: Var::from_tensor(&Tensor::from_vec(
            member.min_logvar.clone(),
            OUTPUT_DIM,
            &dev,
        )?)?,
    };
    let xt = Tensor::from_vec(x[..n * INPUT_DIM].to_vec(), (n, INPUT_DIM), &dev)?;
    let (m, lv) = tm.forward(&xt)?;
    Ok(MemberOutput {
        mean: m.flatten_all()?.to_vec1()?,
        logvar: lv.flatten_all()?.to_vec1()?,
    })
}

/// Per-epoch record of training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingLog {
    /// Validation loss per epoch, per member (Gaussian NLL; MSE for a deterministic network).
    pub validation_nll: Vec<Vec<f64>>,
    /// Epoch whose weights were kept, per member.
    pub best_epoch: Vec<usize>,
    /// Best validation NLL per member.
    pub best_validation_nll: Vec<f64>,
}

fn flatten<const D: usize>(rows: &[[f32; D]]) -> Vec<f32> {
    rows.iter().flat_map(|r| r.iter().copied()).collect()
}

fn normalised(rows: &[[f32; INPUT_DIM]], norm: &Normalizer) -> Vec<f32> {
    let mut v = flatten(rows);
    for r in v.chunks_exact_mut(INPUT_DIM) {
        norm.apply(r);
    }
    v
}

fn normalised_y(rows: &[[f32; OUTPUT_DIM]], norm: &Normalizer) -> Vec<f32> {
    let mut v = flatten(rows);
    for r in v.chunks_exact_mut(OUTPUT_DIM) {
        norm.apply(r);
    }
    v
}

/// Trains an ensemble on (x, y) with early stopping on (x_val, y_val). `progress(member, epoch,
/// validation_nll)` is called after each epoch.
pub fn train(
    cfg: &TrainConfig,
    x: &[[f32; INPUT_DIM]],
    y: &[[f32; OUTPUT_DIM]],
    x_val: &[[f32; INPUT_DIM]],
    y_val: &[[f32; OUTPUT_DIM]],
    mut progress: impl FnMut(usize, usize, f64),
) -> Result<(Ensemble, TrainingLog), ModelError> {
    if x.len() < cfg.batch_size.max(2) || x_val.is_empty() {
        return Err(ModelError::Data(format!(
            "{} training and {} validation transitions are too few",
            x.len(),
            x_val.len()
        )));
    }
    if cfg.members == 0 || cfg.batch_size == 0 {
        return Err(ModelError::Data(
            "members and batch_size must be positive".into(),
        ));
    }
    let input_norm = Normalizer::fit_inputs(
        &x.iter().map(|r| r.as_slice()).collect::<Vec<_>>(),
        INPUT_DIM,
    );
    let output_norm = Normalizer::fit(
        &y.iter().map(|r| r.as_slice()).collect::<Vec<_>>(),
        OUTPUT_DIM,
    );
    let dev = Device::Cpu;
    let xn = normalised(x, &input_norm);
    let yn = normalised_y(y, &output_norm);
    let xv = Tensor::from_vec(
        normalised(x_val, &input_norm),
        (x_val.len(), INPUT_DIM),
        &dev,
    )?;
    let yv = Tensor::from_vec(
        normalised_y(y_val, &output_norm),
        (y_val.len(), OUTPUT_DIM),
        &dev,
    )?;
    let mut rng = Pcg64Mcg::seed_from_u64(cfg.seed ^ 0x7a1e_5eed);
    let mut members = Vec::new();
    let mut log = TrainingLog {
        validation_nll: Vec::new(),
        best_epoch: Vec::new(),
        best_validation_nll: Vec::new(),
    };
    let n = x.len();
    for m in 0..cfg.members {
        let tm = TrainMember::new(cfg, &mut rng, &dev)?;
        let mut opt = AdamW::new(
            tm.vars(),
            ParamsAdamW {
                lr: cfg.learning_rate,
                weight_decay: cfg.weight_decay,
                ..Default::default()
            },
        )?;
        // Bootstrap: this member's own resample of the training set, with replacement.
        let boot: Vec<usize> = (0..n).map(|_| rng.random_range(0..n)).collect();
        let mut best = (f64::INFINITY, 0usize, tm.export()?);
        let mut history = Vec::new();
        for epoch in 0..cfg.max_epochs {
            let mut order = boot.clone();
            for i in (1..order.len()).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
            for batch in order.chunks(cfg.batch_size) {
                let bx: Vec<f32> = batch
                    .iter()
                    .flat_map(|&i| xn[i * INPUT_DIM..(i + 1) * INPUT_DIM].iter().copied())
                    .collect();
                let by: Vec<f32> = batch
                    .iter()
                    .flat_map(|&i| yn[i * OUTPUT_DIM..(i + 1) * OUTPUT_DIM].iter().copied())
                    .collect();
                let bx = Tensor::from_vec(bx, (batch.len(), INPUT_DIM), &dev)?;
                let by = Tensor::from_vec(by, (batch.len(), OUTPUT_DIM), &dev)?;
                let loss = tm.loss(&bx, &by, cfg.logvar_penalty, cfg.deterministic)?;
                opt.backward_step(&loss)?;
            }
            let val = tm
                .loss(&xv, &yv, 0.0, cfg.deterministic)?
                .to_scalar::<f32>()? as f64;
            history.push(val);
            progress(m, epoch, val);
            if val < best.0 {
                best = (val, epoch, tm.export()?);
            } else if epoch - best.1 >= cfg.patience {
                break;
            }
        }
        log.validation_nll.push(history);
        log.best_epoch.push(best.1);
        log.best_validation_nll.push(best.0);
        members.push(best.2);
    }
    Ok((
        Ensemble {
            members,
            input_norm,
            output_norm,
        },
        log,
    ))
}

// ---------------------------------------------------------------------------------------------
// Model directory

/// Version of the model directory layout.
pub const FORMAT_VERSION: u32 = 1;

/// `model.json`: what a model is, how it was made and how good it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelCard {
    /// Model name (the `<model>` in `push/model/<model>/rollout`).
    pub name: String,
    /// Layout version.
    pub format_version: u32,
    /// Feature layout of the inputs and outputs.
    pub features: String,
    /// Inputs.
    pub input_dim: usize,
    /// Outputs.
    pub output_dim: usize,
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Activation.
    pub activation: String,
    /// Members.
    pub members: usize,
    /// Control period the model predicts over, s.
    pub dt: f64,
    /// Input normaliser.
    pub input_normalizer: Normalizer,
    /// Output normaliser.
    pub output_normalizer: Normalizer,
    /// Hyperparameters.
    pub hyperparameters: TrainConfig,
    /// Dataset: path, sha256, counts, filters.
    pub dataset: BTreeMap<String, serde_json::Value>,
    /// Evaluation metrics.
    pub metrics: BTreeMap<String, serde_json::Value>,
}

/// Feature layout name of [`crate::dataset::input_features`].
pub const FEATURES: &str = "object-frame-v1: robot(x, y, sin, cos, vx, vy, w_rel), object(vx, vy, w), command(v cos, v sin, w) -> delta(x, y, theta, vx, vy, w)";

fn tensor_name(member: usize, what: &str) -> String {
    format!("member{member}.{what}")
}

/// Writes `dir/weights.safetensors` and `dir/model.json`.
pub fn save(dir: &Path, ensemble: &Ensemble, card: &ModelCard) -> Result<(), ModelError> {
    let p = dir.display().to_string();
    std::fs::create_dir_all(dir).map_err(|source| ModelError::Io {
        path: p.clone(),
        source,
    })?;
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    for (m, member) in ensemble.members.iter().enumerate() {
        for (l, layer) in member.layers.iter().enumerate() {
            tensors.push((
                tensor_name(m, &format!("layer{l}.weight")),
                vec![layer.inputs, layer.outputs],
                bytes(&layer.weight),
            ));
            tensors.push((
                tensor_name(m, &format!("layer{l}.bias")),
                vec![layer.outputs],
                bytes(&layer.bias),
            ));
        }
        tensors.push((
            tensor_name(m, "max_logvar"),
            vec![OUTPUT_DIM],
            bytes(&member.max_logvar),
        ));
        tensors.push((
            tensor_name(m, "min_logvar"),
            vec![OUTPUT_DIM],
            bytes(&member.min_logvar),
        ));
    }
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(name, shape, data)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), data)
                .map(|v| (name.clone(), v))
                .map_err(|e| ModelError::Mismatch {
                    path: p.clone(),
                    detail: e.to_string(),
                })
        })
        .collect::<Result<_, _>>()?;
    let weights = dir.join("weights.safetensors");
    let data = safetensors::tensor::serialize(views, None).map_err(|e| ModelError::Mismatch {
        path: p.clone(),
        detail: e.to_string(),
    })?;
    std::fs::write(&weights, data).map_err(|source| ModelError::Io {
        path: weights.display().to_string(),
        source,
    })?;
    let json = serde_json::to_string_pretty(card).map_err(|e| ModelError::Json {
        path: p.clone(),
        detail: e.to_string(),
    })?;
    let card_path = dir.join("model.json");
    std::fs::write(&card_path, json).map_err(|source| ModelError::Io {
        path: card_path.display().to_string(),
        source,
    })?;
    Ok(())
}

/// Where the shipped models live: `models/trained/` of this source tree.
pub const SHIPPED_MODELS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/trained");

/// The model directory `dir` names: `dir` itself when it holds a model card; otherwise, for a
/// relative path such as the default `models/trained/sim-box` or a bare name such as `sim-box`,
/// the shipped model of that name (in the source tree this was built from, or in the checkout the
/// running binary sits in), so that commands work from any working directory. A path
/// that names neither is returned as given (and loading it reports what is missing).
pub fn resolve_model_dir(dir: &Path) -> std::path::PathBuf {
    resolve_dir_with(dir, "model.json")
}

/// [`resolve_model_dir`] for any shipped directory under `models/trained/` whose card is the file
/// `card` (`model.json` for ensembles, `policy.json` for policies).
pub fn resolve_dir_with(dir: &Path, card: &str) -> std::path::PathBuf {
    if dir.join(card).is_file() || dir.is_absolute() {
        return dir.to_path_buf();
    }
    let Some(name) = dir
        .strip_prefix("models/trained")
        .ok()
        .or((dir.components().count() == 1).then_some(dir))
    else {
        return dir.to_path_buf();
    };
    // The source tree this was built from, then the checkouts above the running binary
    // (`target/release/pushctl` of a checkout that moved since it was built).
    let exe_roots = std::env::current_exe()
        .ok()
        .map(|exe| {
            exe.ancestors()
                .skip(1)
                .map(|a| a.join("models/trained"))
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();
    std::iter::once(std::path::PathBuf::from(SHIPPED_MODELS))
        .chain(exe_roots)
        .map(|root| root.join(name))
        .find(|c| c.join(card).is_file())
        .unwrap_or_else(|| dir.to_path_buf())
}

/// The f32 tensor `name` of a safetensors file (`path` in errors), checked against the `shape`
/// its description (`card`, the file name) says.
pub(crate) fn f32_tensor(
    st: &safetensors::SafeTensors,
    name: &str,
    shape: &[usize],
    path: &str,
    card: &str,
) -> Result<Vec<f32>, ModelError> {
    let mismatch = |detail: String| ModelError::Mismatch {
        path: path.to_string(),
        detail,
    };
    let t = st
        .tensor(name)
        .map_err(|_| mismatch(format!("tensor {name} is missing")))?;
    if t.dtype() != safetensors::Dtype::F32 {
        return Err(mismatch(format!(
            "tensor {name} is {:?}, expected F32",
            t.dtype()
        )));
    }
    if t.shape() != shape {
        return Err(mismatch(format!(
            "tensor {name} has shape {:?}, {card} says {shape:?}",
            t.shape()
        )));
    }
    Ok(t.data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// Loads a model directory, checking every tensor's presence, type and shape against model.json.
pub fn load(dir: &Path) -> Result<(Ensemble, ModelCard), ModelError> {
    let dir = &resolve_model_dir(dir);
    let card_path = dir.join("model.json");
    let cp = card_path.display().to_string();
    let text = std::fs::read_to_string(&card_path).map_err(|source| ModelError::Io {
        path: cp.clone(),
        source,
    })?;
    let card: ModelCard = serde_json::from_str(&text).map_err(|e| ModelError::Json {
        path: cp.clone(),
        detail: e.to_string(),
    })?;
    let mismatch = |path: &str, detail: String| ModelError::Mismatch {
        path: path.to_string(),
        detail,
    };
    if card.format_version != FORMAT_VERSION {
        return Err(mismatch(
            &cp,
            format!(
                "format_version {} (this build reads {FORMAT_VERSION})",
                card.format_version
            ),
        ));
    }
    if card.input_dim != INPUT_DIM || card.output_dim != OUTPUT_DIM {
        return Err(mismatch(
            &cp,
            format!(
                "input/output dims {}/{} but this build's features are {INPUT_DIM}/{OUTPUT_DIM}",
                card.input_dim, card.output_dim
            ),
        ));
    }
    if card.input_normalizer.mean.len() != INPUT_DIM
        || card.input_normalizer.std.len() != INPUT_DIM
        || card.output_normalizer.mean.len() != OUTPUT_DIM
        || card.output_normalizer.std.len() != OUTPUT_DIM
    {
        return Err(mismatch(
            &cp,
            "normaliser lengths do not match the dims".into(),
        ));
    }
    if card.members == 0 {
        return Err(mismatch(&cp, "members is 0".into()));
    }
    let wp = dir.join("weights.safetensors");
    let wps = wp.display().to_string();
    let bytes = std::fs::read(&wp).map_err(|source| ModelError::Io {
        path: wps.clone(),
        source,
    })?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| mismatch(&wps, format!("not a safetensors file: {e}")))?;
    let get = |name: String, shape: &[usize]| f32_tensor(&st, &name, shape, &wps, "model.json");
    let mut dims = vec![INPUT_DIM];
    dims.extend(&card.hidden);
    dims.push(2 * OUTPUT_DIM);
    let mut members = Vec::new();
    for m in 0..card.members {
        let mut layers = Vec::new();
        for (l, w) in dims.windows(2).enumerate() {
            layers.push(Dense {
                inputs: w[0],
                outputs: w[1],
                weight: get(tensor_name(m, &format!("layer{l}.weight")), &[w[0], w[1]])?,
                bias: get(tensor_name(m, &format!("layer{l}.bias")), &[w[1]])?,
            });
        }
        members.push(Member {
            layers,
            max_logvar: get(tensor_name(m, "max_logvar"), &[OUTPUT_DIM])?,
            min_logvar: get(tensor_name(m, "min_logvar"), &[OUTPUT_DIM])?,
        });
    }
    let expected = card.members * (dims.len() - 1) * 2 + card.members * 2;
    if st.len() != expected {
        return Err(mismatch(
            &wps,
            format!("{} tensors, model.json describes {expected}", st.len()),
        ));
    }
    let ensemble = Ensemble {
        members,
        input_norm: card.input_normalizer.clone(),
        output_norm: card.output_normalizer.clone(),
    };
    Ok((ensemble, card))
}

#[cfg(test)]
mod resolve_tests {
    use super::*;

    #[test]
    fn shipped_models_are_found_from_any_working_directory() {
        // Tests run in `models/`, where `models/trained/sim-box` does not exist as a relative path.
        for name in ["models/trained/sim-box", "sim-box"] {
            let dir = resolve_model_dir(Path::new(name));
            assert!(
                dir.join("model.json").is_file(),
                "{name} -> {}",
                dir.display()
            );
        }
        // Anything else stays as given, so its error names the path the user typed.
        for name in ["elsewhere/sim-box", "models/trained/no-such-model"] {
            assert_eq!(resolve_model_dir(Path::new(name)), Path::new(name));
        }
    }
}
