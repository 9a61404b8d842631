//! The learned dynamics on data from this simulator: training lowers the validation NLL and beats
//! predicting no change; save/load round trips; the hand-written inference equals candle's; bad
//! model files are refused with a message that names the problem.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_models::dataset::{
    preprocess, split_by_trajectory, transitions, ContactFilter, VelocityFilter, INPUT_DIM,
    OUTPUT_DIM,
};
use push_models::ensemble::{
    candle_member_forward, load, save, train, Ensemble, ModelCard, TrainConfig, FEATURES,
    FORMAT_VERSION,
};
use push_models::network::{MemberOutput, Scratch};
use push_models::world::WorldConfig;
use push_node::recording::{read_trajectories, write_dataset};
use push_sim::datagen::{collect, DatagenConfig};
use std::collections::BTreeMap;

struct Trained {
    ensemble: Ensemble,
    cfg: TrainConfig,
    nll: Vec<Vec<f64>>,
    test: (Vec<[f32; INPUT_DIM]>, Vec<[f32; OUTPUT_DIM]>),
}

fn small_model() -> Trained {
    let world = WorldConfig::default_world();
    let cfg = DatagenConfig {
        trajectories: 80,
        seed: 11,
        ..DatagenConfig::default()
    };
    let (trajs, summary) = collect(&world, &cfg, |_| {});
    assert_eq!(summary.trajectories, 80);
    // Through the MCAP dataset format, as `pushctl datagen` / `pushctl train` do.
    // One folder per call: the tests of this file run in parallel and each builds its own model.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("push-learning-{}-{call}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let path = dir.join("small.mcap");
    write_dataset(&path, "husky0", &trajs, BTreeMap::new()).unwrap_or_else(|e| panic!("{e}"));
    let back = read_trajectories(&path, 0.1, 0.25).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(back.len(), trajs.len());
    assert_eq!(
        back[3].samples, trajs[3].samples,
        "MCAP round trip keeps every sample"
    );
    let (segments, _) = preprocess(&back, &ContactFilter::default(), &VelocityFilter::default());
    let split = split_by_trajectory(segments, 0.7, 0.1, 0);
    let (x, y) = transitions(&split.train);
    let (xv, yv) = transitions(&split.validation);
    let tcfg = TrainConfig {
        members: 2,
        hidden: vec![32, 32],
        max_epochs: 12,
        patience: 50,
        seed: 5,
        ..TrainConfig::default()
    };
    let (ensemble, log) =
        train(&tcfg, &x, &y, &xv, &yv, |_, _, _| {}).unwrap_or_else(|e| panic!("{e}"));
    let _ = std::fs::remove_dir_all(&dir);
    Trained {
        ensemble,
        cfg: tcfg,
        nll: log.validation_nll,
        test: transitions(&split.test),
    }
}

#[test]
fn training_lowers_validation_nll_and_beats_no_change() {
    let t = small_model();
    for h in &t.nll {
        let best = h.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(best < h[0] - 0.5, "validation NLL {h:?} did not drop");
    }
    let (x, y) = &t.test;
    let (mut mse_model, mut mse_zero) = (0.0, 0.0);
    for (xi, yi) in x.iter().zip(y) {
        let p = t.ensemble.predict(xi);
        for (m, truth) in p.mean.iter().zip(yi).take(3) {
            mse_model += ((m - truth) as f64).powi(2);
            mse_zero += (*truth as f64).powi(2);
        }
    }
    assert!(
        mse_model < 0.2 * mse_zero,
        "model {mse_model} vs no-change {mse_zero}"
    );
}

fn card(e: &Ensemble, cfg: &TrainConfig) -> ModelCard {
    ModelCard {
        name: "test".into(),
        format_version: FORMAT_VERSION,
        features: FEATURES.into(),
        input_dim: INPUT_DIM,
        output_dim: OUTPUT_DIM,
        hidden: cfg.hidden.clone(),
        activation: "relu".into(),
        members: cfg.members,
        dt: 0.1,
        input_normalizer: e.input_norm.clone(),
        output_normalizer: e.output_norm.clone(),
        hyperparameters: cfg.clone(),
        dataset: BTreeMap::new(),
        metrics: BTreeMap::new(),
    }
}

#[test]
fn save_load_predict_and_refuse_bad_files() {
    let t = small_model();
    let dir = std::env::temp_dir().join(format!("push-model-{}", std::process::id()));
    let c = card(&t.ensemble, &t.cfg);
    save(&dir, &t.ensemble, &c).unwrap_or_else(|e| panic!("{e}"));
    let (loaded, card_back) = load(&dir).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(card_back, c);
    for x in t.test.0.iter().take(50) {
        assert_eq!(
            loaded.predict(x),
            t.ensemble.predict(x),
            "identical outputs after the round trip"
        );
    }
    // Hand-written inference equals candle's forward pass.
    let n = 64.min(t.test.0.len());
    let mut xs: Vec<f32> = t.test.0[..n]
        .iter()
        .flat_map(|r| r.iter().copied())
        .collect();
    for r in xs.chunks_exact_mut(INPUT_DIM) {
        t.ensemble.input_norm.apply(r);
    }
    for m in &t.ensemble.members {
        let reference = candle_member_forward(m, &xs, n).unwrap_or_else(|e| panic!("{e}"));
        let mut ours = MemberOutput::default();
        m.forward(&xs, n, &mut Scratch::default(), &mut ours);
        let diff = reference
            .mean
            .iter()
            .chain(&reference.logvar)
            .zip(ours.mean.iter().chain(&ours.logvar))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(diff < 1e-5, "max abs difference {diff}");
    }
    // A mismatched description: hidden widths that the weights do not have.
    let mut wrong = c.clone();
    wrong.hidden = vec![32, 16];
    std::fs::write(
        dir.join("model.json"),
        serde_json::to_string(&wrong).unwrap_or_default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let msg = load(&dir).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(
        msg.contains("shape") && msg.contains("member0.layer1.weight"),
        "{msg}"
    );
    // A corrupted weights file.
    std::fs::write(
        dir.join("model.json"),
        serde_json::to_string(&c).unwrap_or_default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(dir.join("weights.safetensors"), b"not safetensors")
        .unwrap_or_else(|e| panic!("{e}"));
    let msg = load(&dir).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(
        msg.contains("weights.safetensors") && msg.contains("not a safetensors file"),
        "{msg}"
    );
    // A broken description.
    std::fs::write(dir.join("model.json"), b"{\"name\": 3}").unwrap_or_else(|e| panic!("{e}"));
    let msg = load(&dir).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(msg.contains("model.json"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}
