//! `pushctl train` and `pushctl model eval`: learn the object dynamics from a dataset (or a logger
//! recording) and measure the model against the prediction floor and the baselines.

use crate::dataset::{load_split, DataOptions};
use crate::plot::{color_name, line_plot, Labels, Series, BLUE, GREEN, GREY, RED};
use crate::progress::bar;
use anyhow::{bail, Context, Result};
use push_models::dataset::{transitions, Trajectory};
use push_models::ensemble::{load, save, train, ModelCard, TrainConfig, FEATURES, FORMAT_VERSION};
use push_models::evaluation::{
    ensemble_predictor, open_loop_errors, open_loop_gap, StepError, StepGap,
};
use push_models::inference::{Precision, Predictor};
use push_sim::open_loop::{analytical_predictor, floor_spread};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Arguments of `pushctl train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub data: DataOptions,
    /// Output model directory.
    #[arg(long, default_value = "out/models/sim-box")]
    pub out: PathBuf,
    /// Model name.
    #[arg(long, default_value = "sim-box")]
    pub name: String,
    /// Members M.
    #[arg(long, default_value_t = 3)]
    pub members: usize,
    /// Hidden widths, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "128,128,128,128")]
    pub hidden: Vec<usize>,
    /// Learning rate.
    #[arg(long, default_value_t = 5e-4)]
    pub lr: f64,
    /// Batch size.
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    /// Epoch limit.
    #[arg(long, default_value_t = 300)]
    pub max_epochs: usize,
    /// Early-stopping patience, epochs.
    #[arg(long, default_value_t = 25)]
    pub patience: usize,
    /// Training seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Train a deterministic network (MSE of the mean): the baseline of `model eval`.
    #[arg(long)]
    pub deterministic: bool,
}

/// Arguments of `pushctl model eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Model directory.
    pub dir: PathBuf,
    #[command(flatten)]
    pub data: DataOptions,
    /// Output folder (eval.json, eval.md, eval.png).
    #[arg(long, default_value = "out/eval")]
    pub out: PathBuf,
    /// Steps ahead.
    #[arg(long, default_value_t = 20)]
    pub horizon: usize,
    /// Parameter draws per window for the floor.
    #[arg(long, default_value_t = 16)]
    pub floor_draws: usize,
    /// Deterministic-network baseline (a model trained with `--deterministic`), if present.
    #[arg(long, default_value = "models/trained/sim-box-deterministic")]
    pub deterministic: PathBuf,
    /// Precision of the network's products (bf16 also reports its gap to f32).
    #[arg(long, default_value = "f32")]
    pub precision: Precision,
}

/// `pushctl model ...`
#[derive(Debug, clap::Subcommand)]
pub enum ModelCommand {
    /// Open-loop multi-step error on the test split, with the floor and baselines.
    Eval(EvalArgs),
    /// Serve a model's rollouts on the mesh (the model server).
    Serve(push_model_server::ServeArgs),
}

fn count_transitions(t: &[Trajectory]) -> usize {
    t.iter().map(|s| s.samples.len().saturating_sub(1)).sum()
}

/// `pushctl train`
pub fn run_train(args: &TrainArgs) -> Result<()> {
    crate::allocator::keep_freed_memory();
    let (split, mut dataset, world) = load_split(&args.data)?;
    let (x, y) = transitions(&split.train);
    let (xv, yv) = transitions(&split.validation);
    eprintln!(
        "train {} / validation {} / test {} transitions",
        x.len(),
        xv.len(),
        count_transitions(&split.test)
    );
    let cfg = TrainConfig {
        members: args.members,
        hidden: args.hidden.clone(),
        learning_rate: args.lr,
        batch_size: args.batch_size,
        max_epochs: args.max_epochs,
        patience: args.patience,
        seed: args.seed,
        deterministic: args.deterministic,
        ..TrainConfig::default()
    };
    let progress = bar((cfg.members * cfg.max_epochs) as u64, "training");
    // Each member's validation loss per epoch: the learning curves.
    let mut curves: Vec<Vec<(f64, f64)>> = vec![Vec::new(); cfg.members];
    let (ensemble, log) = train(&cfg, &x, &y, &xv, &yv, |m, epoch, nll| {
        progress.set_position((m * cfg.max_epochs + epoch) as u64);
        progress.set_message(format!("member {m} val NLL {nll:.3}"));
        if let Some(c) = curves.get_mut(m) {
            if nll.is_finite() {
                c.push((epoch as f64, nll));
            }
        }
    })?;
    progress.finish_and_clear();
    let errors = open_loop_errors(
        &split.test,
        20,
        ensemble_predictor(
            &Predictor::new(&ensemble, Precision::F32),
            0.1,
            world.physics.substeps as usize,
            world.robot.limits,
        ),
    );
    dataset.insert("train_transitions".into(), serde_json::json!(x.len()));
    dataset.insert("validation_transitions".into(), serde_json::json!(xv.len()));
    dataset.insert(
        "test_transitions".into(),
        serde_json::json!(count_transitions(&split.test)),
    );
    let mut metrics = BTreeMap::new();
    metrics.insert(
        "best_validation_nll".into(),
        serde_json::json!(log.best_validation_nll),
    );
    metrics.insert("best_epoch".into(), serde_json::json!(log.best_epoch));
    metrics.insert("test_open_loop".into(), serde_json::to_value(&errors)?);
    let card = ModelCard {
        name: args.name.clone(),
        format_version: FORMAT_VERSION,
        features: FEATURES.into(),
        input_dim: push_models::dataset::INPUT_DIM,
        output_dim: push_models::dataset::OUTPUT_DIM,
        hidden: cfg.hidden.clone(),
        activation: "relu".into(),
        members: cfg.members,
        dt: 0.1,
        input_normalizer: ensemble.input_norm.clone(),
        output_normalizer: ensemble.output_norm.clone(),
        hyperparameters: cfg,
        dataset,
        metrics,
    };
    save(&args.out, &ensemble, &card)?;
    if let Some(e) = errors.last() {
        println!(
            "test split, {} steps: {:.1} mm, {:.2} deg ({} windows)",
            e.step, e.position_error_mm, e.angle_error_deg, e.count
        );
    }
    println!(
        "best validation {} per member {:?} at epochs {:?}",
        if args.deterministic { "MSE" } else { "NLL" },
        log.best_validation_nll,
        log.best_epoch
    );
    let loss = if args.deterministic { "MSE" } else { "NLL" };
    learning_curves(&args.out, &curves, &log.best_epoch, loss)?;
    println!(
        "model written to {} (learning curves: learning_curve.png)",
        args.out.display()
    );
    Ok(())
}

/// The members' validation loss per epoch: `learning_curve.csv` and `learning_curve.png` (and
/// `.svg`) in `dir`, with each member's best epoch (where early stopping kept its weights) named
/// in the legend.
fn learning_curves(
    dir: &Path,
    curves: &[Vec<(f64, f64)>],
    best_epoch: &[usize],
    loss: &str,
) -> Result<()> {
    let mut csv = format!("member,epoch,validation_{}\n", loss.to_lowercase());
    for (m, c) in curves.iter().enumerate() {
        for (e, v) in c {
            csv += &format!("{m},{e},{v}\n");
        }
    }
    std::fs::write(dir.join("learning_curve.csv"), csv)
        .with_context(|| format!("writing {}", dir.join("learning_curve.csv").display()))?;
    let points = curves.iter().flatten();
    let (mut lo, mut hi, mut last) = (f64::INFINITY, f64::NEG_INFINITY, 1.0f64);
    for &(e, v) in points {
        lo = lo.min(v);
        hi = hi.max(v);
        last = last.max(e);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return Ok(());
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    let palette = [BLUE, RED, GREEN, GREY];
    let names: Vec<String> = (0..curves.len())
        .map(|m| match best_epoch.get(m) {
            Some(b) => format!("member {m} (best at epoch {b})"),
            None => format!("member {m}"),
        })
        .collect();
    let series: Vec<Series> = curves
        .iter()
        .enumerate()
        .map(|(m, c)| Series {
            points: c.clone(),
            color: palette[m % palette.len()],
            name: &names[m],
        })
        .collect();
    let title = format!("Learning curves: validation {loss} of each ensemble member");
    let y = format!("validation {loss} (normalised outputs)");
    line_plot(
        &dir.join("learning_curve.png"),
        &series,
        (0.0, last),
        (lo - pad, hi + pad),
        &Labels {
            title: &title,
            x: "epoch",
            y: &y,
        },
    )
}

#[derive(Debug, Serialize)]
struct Steps {
    steps: Vec<StepError>,
}

#[derive(Debug, Serialize)]
struct EvalReport {
    model: String,
    horizon: usize,
    world: String,
    steps: Vec<StepError>,
    floor: Steps,
    baselines: BTreeMap<String, Steps>,
    /// Precision of the network's products, and the kernels that ran.
    precision: Precision,
    kernel: &'static str,
    /// Below f32: how far this precision's predictions are from the f32 ones, per step.
    gap_to_f32: Option<Vec<StepGap>>,
}

/// The shape of the object a model was trained on, from its card (`box` for cards written
/// before objects were data).
pub fn trained_on(card: &ModelCard) -> &str {
    card.dataset
        .get("object")
        .and_then(|o| o.get("shape"))
        .and_then(|s| s.as_str())
        .unwrap_or("box")
}

/// `pushctl model eval`
pub fn run_eval(args: &EvalArgs) -> Result<()> {
    let (ensemble, card) =
        load(&args.dir).with_context(|| format!("loading model {}", args.dir.display()))?;
    let (split, _, world) = load_split(&args.data)?;
    if split.test.is_empty() {
        bail!("the test split is empty");
    }
    let substeps = world.physics.substeps as usize;
    let predictor = Predictor::new(&ensemble, args.precision);
    let gap_to_f32 = (predictor.precision() != Precision::F32).then(|| {
        let reference = Predictor::new(&ensemble, Precision::F32);
        open_loop_gap(
            &split.test,
            args.horizon,
            ensemble_predictor(&predictor, card.dt, substeps, world.robot.limits),
            ensemble_predictor(&reference, card.dt, substeps, world.robot.limits),
        )
    });
    let steps = open_loop_errors(
        &split.test,
        args.horizon,
        ensemble_predictor(&predictor, card.dt, substeps, world.robot.limits),
    );
    let analytical = open_loop_errors(&split.test, args.horizon, analytical_predictor(&world));
    // Floor: spread of replays under fresh hidden parameters around their mean, per step.
    let mut sum = vec![(0.0, 0.0); args.horizon];
    let mut count = vec![0usize; args.horizon];
    let windows: usize = split
        .test
        .iter()
        .map(|s| s.samples.len().saturating_sub(1))
        .sum();
    let progress = bar(windows as u64, "floor");
    let mut w = 0u64;
    for seg in &split.test {
        for start in 0..seg.samples.len().saturating_sub(1) {
            let n = args.horizon.min(seg.samples.len() - 1 - start);
            let commands: Vec<_> = seg.samples[start..start + n]
                .iter()
                .map(|s| s.command)
                .collect();
            for (j, (p, a)) in floor_spread(
                &world,
                args.floor_draws,
                1_000_003 + w,
                &seg.samples[start],
                &commands,
            )
            .into_iter()
            .enumerate()
            {
                sum[j].0 += p * 1e3;
                sum[j].1 += a.to_degrees();
                count[j] += 1;
            }
            w += 1;
            progress.set_position(w);
        }
    }
    progress.finish_and_clear();
    let floor: Vec<StepError> = (0..args.horizon)
        .map(|j| StepError {
            step: j + 1,
            position_error_mm: sum[j].0 / count[j].max(1) as f64,
            angle_error_deg: sum[j].1 / count[j].max(1) as f64,
            count: count[j],
        })
        .collect();
    let mut baselines = BTreeMap::new();
    baselines.insert(
        "analytical".to_string(),
        Steps {
            steps: analytical.clone(),
        },
    );
    // The shipped baseline is found from any working directory, as the model itself is.
    let deterministic_dir = push_models::ensemble::resolve_model_dir(&args.deterministic);
    let shape = world.object.shape.as_str();
    let det = if deterministic_dir.join("model.json").exists() {
        let (det, det_card) = load(&deterministic_dir)
            .with_context(|| format!("loading {}", deterministic_dir.display()))?;
        // A baseline learned on another object says nothing about this one.
        if trained_on(&det_card) == shape {
            Some((det, det_card))
        } else {
            eprintln!(
                "the deterministic baseline {} was trained on a {}, this data is of a {shape}: left out",
                args.deterministic.display(),
                trained_on(&det_card)
            );
            None
        }
    } else {
        eprintln!(
            "no deterministic baseline at {} (train one with --deterministic --members 1)",
            args.deterministic.display()
        );
        None
    };
    if trained_on(&card) != shape {
        eprintln!(
            "note: {} was trained on a {}, and this data is of a {shape}",
            card.name,
            trained_on(&card)
        );
    }
    let deterministic = if let Some((det, det_card)) = det {
        let e = open_loop_errors(
            &split.test,
            args.horizon,
            ensemble_predictor(
                &Predictor::new(&det, Precision::F32),
                det_card.dt,
                substeps,
                world.robot.limits,
            ),
        );
        baselines.insert("deterministic".to_string(), Steps { steps: e.clone() });
        Some(e)
    } else {
        None
    };
    let report = EvalReport {
        model: card.name.clone(),
        horizon: args.horizon,
        world: args
            .data
            .world
            .as_ref()
            .map_or("default".into(), |p| p.display().to_string()),
        steps: steps.clone(),
        floor: Steps {
            steps: floor.clone(),
        },
        baselines,
        precision: predictor.precision(),
        kernel: predictor.kernel_name(),
        gap_to_f32,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(
        args.out.join("eval.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    let series = |e: &[StepError], color, name| Series {
        points: e
            .iter()
            .map(|s| (s.step as f64, s.position_error_mm))
            .collect(),
        color,
        name,
    };
    let mut plotted = vec![
        series(&steps, RED, "model"),
        series(&floor, GREY, "floor"),
        series(&analytical, BLUE, "analytical"),
    ];
    if let Some(d) = &deterministic {
        plotted.push(series(d, GREEN, "deterministic"));
    }
    let y_max = plotted
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold(1.0, f64::max)
        * 1.1;
    let title = format!(
        "Open-loop position error of {} on its test split ({} world)",
        card.name, report.world
    );
    line_plot(
        &args.out.join("eval.png"),
        &plotted,
        (0.0, args.horizon as f64),
        (0.0, y_max),
        &Labels {
            title: &title,
            x: "steps ahead (0.1 s each)",
            y: "position error [mm]",
        },
    )?;
    let mut md = format!(
        "# Model evaluation: {}\n\nOpen-loop error on the test split ({} world).\n\n",
        card.name, report.world
    );
    md += &format!(
        "eval.png: position error (mm, y from 0 to {y_max:.1}) against steps ahead (x from 0 to {}). Lines: {}.\n\n",
        args.horizon,
        plotted.iter().map(|s| format!("{} = {}", color_name(&s.color), s.name)).collect::<Vec<_>>().join(", ")
    );
    md += "| step | model mm | model deg | floor mm | floor deg | analytical mm | analytical deg | deterministic mm | deterministic deg | windows |\n|---|---|---|---|---|---|---|---|---|---|\n";
    for j in 0..args.horizon {
        md += &format!(
            "| {} | {:.2} | {:.3} | {:.2} | {:.3} | {:.2} | {:.3} | {} | {} | {} |\n",
            j + 1,
            steps[j].position_error_mm,
            steps[j].angle_error_deg,
            floor[j].position_error_mm,
            floor[j].angle_error_deg,
            analytical[j].position_error_mm,
            analytical[j].angle_error_deg,
            deterministic
                .as_ref()
                .map_or("-".into(), |d| format!("{:.2}", d[j].position_error_mm)),
            deterministic
                .as_ref()
                .map_or("-".into(), |d| format!("{:.3}", d[j].angle_error_deg)),
            steps[j].count
        );
    }
    if let Some(gap) = &report.gap_to_f32 {
        md += &format!(
            "\n## {} against f32 ({})\n\nDistance between the two paths' predicted box positions on the same windows.\n\n| step | mean mm | max mm | windows |\n|---|---|---|---|\n",
            report.precision, report.kernel
        );
        for g in gap {
            md += &format!(
                "| {} | {:.4} | {:.4} | {} |\n",
                g.step, g.mean_mm, g.max_mm, g.count
            );
        }
    }
    std::fs::write(args.out.join("eval.md"), &md)?;
    if let (Some(m), Some(f)) = (steps.last(), floor.last()) {
        println!(
            "{} steps: model {:.1} mm / {:.2} deg, floor {:.1} mm / {:.2} deg (ratio {:.2}); written to {}",
            m.step,
            m.position_error_mm,
            m.angle_error_deg,
            f.position_error_mm,
            f.angle_error_deg,
            m.position_error_mm / f.position_error_mm.max(1e-9),
            args.out.display()
        );
    }
    Ok(())
}
