//! Training (Methods A, eq. 2): every member on all training transitions with its own shuffle,
//! Gaussian NLL with bounded log-variance, Adam; test NLL and RMSE after every epoch; the
//! best-test-loss weights are kept, as the paper does. A step's gradients come from the fused
//! step (`fused.rs`) where the model allows it, else from the tape; the loop around them —
//! shuffles, minibatches, normalization, Adam, the best epoch — is this one.

use crate::fused::{FusedStep, Minibatch, StepLoss};
use crate::model::ForwardInput;
use crate::{Normalizer, Penn, PennError, TransitionDataset};
use autodiff::{Adam, AdamConfig, GaussianNllOptions, Graph, Tensor, Var, bounded_log_variance};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Training hyper-parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Passes over the training split. Paper: 10 per exploration iteration.
    pub epochs: usize,
    /// Minibatch size per member. Default 256.
    pub batch_size: usize,
    /// Adam step size. Paper: 1e-3.
    pub learning_rate: f64,
    /// L2 weight decay added to the gradients (Adam's `weight_decay`). Default 0.
    pub weight_decay: f64,
    /// Fraction of transitions used for training; the rest is the test split. Paper: 0.7.
    pub train_fraction: f64,
    /// Weight of the log-variance bound penalty (PETS: 0.01).
    pub bound_penalty: f64,
    /// Replace every elevation patch by N(0, σ²) noise during training and evaluation (Q3:
    /// σ = 0.2 m, the paper's N(0, 0.2) read as a standard deviation). `None` uses the patches.
    pub map_noise_std: Option<f32>,
    /// Seed of the split, the shuffles and the map noise.
    pub seed: u64,
    /// The training loss: the Gaussian NLL of eq. (2) (default), or L2 on the mean for the
    /// deterministic models of the appendix's ablation. Left out of files when Gaussian.
    #[serde(default, skip_serializing_if = "Loss::is_gaussian")]
    pub loss: Loss,
}

/// What training minimizes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Loss {
    /// Gaussian NLL with bounded log-variance, eq. (2); the best epoch has the lowest test NLL.
    #[default]
    GaussianNll,
    /// Mean squared error of the predicted mean (the variance head is left untrained); the best
    /// epoch has the lowest test MSE.
    L2,
}

impl Loss {
    /// Whether this is the Gaussian NLL.
    pub fn is_gaussian(&self) -> bool {
        *self == Loss::GaussianNll
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            epochs: 10,
            batch_size: 256,
            learning_rate: 1e-3,
            weight_decay: 0.0,
            train_fraction: 0.7,
            bound_penalty: 0.01,
            map_noise_std: None,
            seed: 0,
            loss: Loss::GaussianNll,
        }
    }
}

impl TrainConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`PennError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<(), PennError> {
        let bad = PennError::invalid;
        if self.epochs == 0 {
            return bad("epochs", "must be at least 1");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate", "must be positive");
        }
        if !(self.train_fraction > 0.0 && self.train_fraction < 1.0) {
            return bad("train_fraction", "must be strictly between 0 and 1");
        }
        if !(self.bound_penalty.is_finite() && self.bound_penalty >= 0.0) {
            return bad("bound_penalty", "must be ≥ 0");
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad("weight_decay", "must be ≥ 0");
        }
        if self.map_noise_std.is_some_and(|s| !(s.is_finite() && s > 0.0)) {
            return bad("map_noise_std", "must be positive");
        }
        Ok(())
    }
}

/// Scores of one epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochReport {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss over the epoch's minibatches (per member, standardized units,
    /// including the bound penalty).
    pub train_loss: f64,
    /// Test NLL per member and element, standardized units, constants dropped as in training;
    /// for [`Loss::L2`] the test mean squared error per member and element, standardized. The
    /// best epoch is the one with the lowest value.
    pub test_nll: f64,
    /// Test RMSE of the ensemble-mean ẋ per state component, physical units (m/s², rad/s²).
    /// Multiply by Δt for the RMSE of the predicted next state.
    pub test_rmse: Vec<f64>,
    /// Wall time of the epoch's training pass [s] (evaluation excluded).
    pub train_seconds: f64,
}

/// Outcome of a training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Every epoch's scores.
    pub epochs: Vec<EpochReport>,
    /// The epoch whose weights were kept (lowest test NLL).
    pub best_epoch: usize,
}

impl TrainReport {
    /// The kept epoch's scores.
    pub fn best(&self) -> &EpochReport {
        &self.epochs[self.best_epoch - 1]
    }
}

/// Standardized copies of the split, ready for minibatching.
struct Split {
    inputs: Vec<f32>,
    targets: Vec<f32>,
    maps: Vec<f32>,
    len: usize,
}

impl Split {
    fn new(data: &TransitionDataset, idx: &[usize], norm: &Normalizer, hist: usize) -> Self {
        let mut s = Split {
            inputs: Vec::with_capacity(idx.len() * hist),
            targets: Vec::with_capacity(idx.len() * data.target(0).len()),
            maps: Vec::with_capacity(idx.len() * data.patch_len()),
            len: idx.len(),
        };
        for &i in idx {
            let start = s.inputs.len();
            s.inputs.extend_from_slice(data.input(i));
            norm.standardize_input(&mut s.inputs[start..], hist);
            let start = s.targets.len();
            s.targets.extend_from_slice(data.target(i));
            norm.standardize_target(&mut s.targets[start..]);
            s.maps.extend_from_slice(data.map(i));
        }
        s
    }
}

/// Trains `model` on `data`: refits the normalization on a fresh seeded split, then runs
/// `config.epochs` epochs from the model's current weights (warm start across exploration
/// iterations), keeping the weights of the epoch with the lowest test NLL. `progress` is called
/// after every epoch.
///
/// The loop runs on a rayon worker thread, so the parallel products inside each step do not pay a
/// hand-off from an outside thread.
///
/// # Errors
/// [`PennError::InvalidConfig`], [`PennError::NotEnoughData`], or [`PennError::Diverged`] naming
/// the epoch, in which case the model keeps the best weights so far (or its weights before
/// training).
pub fn train(
    model: &mut Penn,
    data: &TransitionDataset,
    config: &TrainConfig,
    progress: impl FnMut(&EpochReport) + Send,
) -> Result<TrainReport, PennError> {
    config.validate()?;
    let (train_idx, test_idx) = data.split(config.train_fraction, config.seed)?;
    train_on_split(model, data, &train_idx, &test_idx, config, progress)
}

/// [`train`] on a given split of `data` (row indices), for callers that keep one split across
/// models whose datasets line up row for row (the appendix's history sweep);
/// `config.train_fraction` is not used.
///
/// # Errors
/// As [`train`], and [`PennError::NotEnoughData`] for an empty side or an index out of range.
pub fn train_on_split<F>(
    model: &mut Penn,
    data: &TransitionDataset,
    train_idx: &[usize],
    test_idx: &[usize],
    config: &TrainConfig,
    progress: F,
) -> Result<TrainReport, PennError>
where
    F: FnMut(&EpochReport) + Send,
{
    config.validate()?;
    if train_idx.is_empty() || test_idx.is_empty() {
        return Err(PennError::NotEnoughData(format!(
            "a split of {} training and {} test transitions: both must be non-empty",
            train_idx.len(),
            test_idx.len()
        )));
    }
    if data.input_dim() != model.config.history_dim()
        || data.patch_len() != model.config.map_encoder.as_ref().map_or(0, |m| m.patch_len())
    {
        return Err(PennError::DimensionMismatch {
            what: "training data for this model".to_string(),
            expected: format!("{} inputs", model.config.history_dim()),
            found: format!("{} inputs", data.input_dim()),
        });
    }
    if let Some(&i) = train_idx.iter().chain(test_idx).find(|&&i| i >= data.len()) {
        return Err(PennError::NotEnoughData(format!(
            "split index {i} beyond the {} transitions",
            data.len()
        )));
    }
    let mut result = None;
    rayon::scope(|s| {
        s.spawn(|_| {
            result = Some(run(
                model,
                data,
                (train_idx, test_idx),
                config,
                Step::Fused,
                progress,
            ))
        });
    });
    result.expect("the training job ran")
}

/// How a training step computes its gradients.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Step {
    /// The fused step where the model allows it ([`FusedStep::new`]), else the tape.
    Fused,
    /// Always the tape (the reference the fused step is tested against).
    #[cfg_attr(not(test), allow(dead_code))]
    Tape,
}

fn run<F: FnMut(&EpochReport)>(
    model: &mut Penn,
    data: &TransitionDataset,
    (train_idx, test_idx): (&[usize], &[usize]),
    config: &TrainConfig,
    path: Step,
    mut progress: F,
) -> Result<TrainReport, PennError> {
    let hist = model.config.history_dim();
    let norm = Normalizer::fit(
        &model.config,
        train_idx.iter().map(|&i| data.input(i)),
        train_idx.iter().map(|&i| data.target(i)),
    );
    model.normalizer = norm.clone();
    let train = Split::new(data, train_idx, &norm, hist);
    let test = Split::new(data, test_idx, &norm, hist);
    let (b, n) = (model.config.members, model.config.state_dim);
    let patch = model
        .config
        .map_encoder
        .as_ref()
        .map(|m| (m.patch_cells, m.patch_len()));
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x7261_696e);
    let noise = config
        .map_noise_std
        .map(|s| Normal::new(0.0f32, s).expect("validated"));
    let mut adam = Adam::new(AdamConfig {
        learning_rate: config.learning_rate,
        weight_decay: config.weight_decay,
        ..AdamConfig::default()
    });
    let nll = GaussianNllOptions {
        bound_penalty: config.bound_penalty,
    };
    let (max_i, min_i) = model.bound_indices();
    let initial: Vec<Tensor<f32>> = model.tensors().into_iter().cloned().collect();
    let mut best: Option<(f64, usize, Vec<Tensor<f32>>)> = None;
    let mut reports = Vec::new();
    let mut orders: Vec<Vec<usize>> = (0..b).map(|_| (0..train.len).collect()).collect();
    let mut g = Graph::<f32>::new();
    let steps = train.len.div_ceil(config.batch_size);
    let mut fused = match path {
        Step::Fused => FusedStep::new(model, config.batch_size),
        Step::Tape => None,
    };
    let step_loss = match config.loss {
        Loss::GaussianNll => StepLoss::Nll(nll),
        Loss::L2 => StepLoss::L2,
    };

    for epoch in 1..=config.epochs {
        let start = Instant::now();
        for order in &mut orders {
            order.shuffle(&mut rng);
        }
        let mut loss_sum = 0.0;
        for step in 0..steps {
            let lo = step * config.batch_size;
            let rows = config.batch_size.min(train.len - lo);
            if let Some(fast) = fused.as_mut() {
                let batch = Minibatch {
                    inputs: &train.inputs,
                    targets: &train.targets,
                    orders: &orders,
                    lo,
                    rows,
                };
                // A step whose loss or gradients are not finite goes through the tape below,
                // which names the op (and gives the same numbers).
                if let Some(loss) = fast.run(model, &batch, step_loss) {
                    let mut params = model.parameters_mut();
                    adam.step(&mut params, &fast.grads().iter().collect::<Vec<_>>());
                    loss_sum += loss as f64 / b as f64;
                    continue;
                }
            }
            g.reset();
            let vars: Vec<Var> = model.tensors().into_iter().map(|t| g.param_copy(t)).collect();
            // Member m's minibatch is rows lo..lo+rows of its own shuffle, copied into pooled
            // graph memory (members in parallel: the rows are scattered over the split).
            let mut x = g.alloc_any(&[b, rows, hist]);
            let mut y = g.alloc_any(&[b, rows, n]);
            x.data_mut()
                .par_chunks_mut(rows * hist)
                .zip(y.data_mut().par_chunks_mut(rows * n))
                .zip(&orders)
                .for_each(|((x, y), order)| {
                    for (r, &i) in order[lo..lo + rows].iter().enumerate() {
                        x[r * hist..][..hist].copy_from_slice(&train.inputs[i * hist..][..hist]);
                        y[r * n..][..n].copy_from_slice(&train.targets[i * n..][..n]);
                    }
                });
            let maps = match patch {
                None => Vec::new(),
                Some((side, len)) => orders
                    .iter()
                    .map(|order| {
                        let mut t = g.alloc_any(&[rows, 1, side, side]);
                        for (r, &i) in order[lo..lo + rows].iter().enumerate() {
                            let dst = &mut t.data_mut()[r * len..][..len];
                            match &noise {
                                Some(d) => dst.iter_mut().for_each(|v| *v = d.sample(&mut rng)),
                                None => dst.copy_from_slice(&train.maps[i * len..][..len]),
                            }
                        }
                        g.constant(t)
                    })
                    .collect(),
            };
            let inputs = g.constant(x);
            let targets = g.constant(y);
            let pv = crate::model::ParamVars(vars);
            let (mean, raw) = model.forward(&mut g, &pv, &ForwardInput::PerMember { inputs, maps });
            let loss = match config.loss {
                Loss::GaussianNll => g.gaussian_nll(mean, raw, targets, pv.0[max_i], pv.0[min_i], nll),
                // The mean over members and elements, times B: each member's own mean loss, as
                // the NLL is per member.
                Loss::L2 => {
                    let mse = g.mse(mean, targets);
                    g.mul_scalar(mse, b as f32)
                }
            };
            let loss_value = g.value(loss).item() as f64;
            let mut grads = match g.backward(loss) {
                Ok(grads) => grads,
                Err(source) => {
                    let kept_epoch = restore(model, &best, &initial);
                    return Err(PennError::Diverged {
                        epoch,
                        step,
                        kept_epoch,
                        source,
                    });
                }
            };
            // Under L2 the log-variance bounds are not in the graph: their gradient is 0.
            let grads: Vec<Tensor<f32>> =
                pv.0.iter()
                    .map(|&v| grads.take(v).unwrap_or_else(|| Tensor::zeros(g.value(v).dims())))
                    .collect();
            let mut params = model.parameters_mut();
            adam.step(&mut params, &grads.iter().collect::<Vec<_>>());
            for t in grads {
                g.recycle_tensor(t);
            }
            loss_sum += loss_value / b as f64;
        }
        let train_seconds = start.elapsed().as_secs_f64();
        let (nll, mse, test_rmse) = evaluate(model, &test, &norm, noise.as_ref(), &mut rng);
        let test_nll = match config.loss {
            Loss::GaussianNll => nll,
            Loss::L2 => mse,
        };
        let report = EpochReport {
            epoch,
            train_loss: loss_sum / steps as f64,
            test_nll,
            test_rmse,
            train_seconds,
        };
        if !test_nll.is_finite() {
            let kept_epoch = restore(model, &best, &initial);
            return Err(PennError::Diverged {
                epoch,
                step: steps,
                kept_epoch,
                source: autodiff::Error::NonFiniteLoss { value: test_nll },
            });
        }
        if best.as_ref().is_none_or(|(score, _, _)| test_nll < *score) {
            best = Some((test_nll, epoch, model.tensors().into_iter().cloned().collect()));
        }
        progress(&report);
        reports.push(report);
    }
    let (_, best_epoch, weights) = best.expect("at least one epoch");
    for (p, w) in model.parameters_mut().into_iter().zip(weights) {
        *p = w;
    }
    let kept = &reports[best_epoch - 1];
    model.meta.runs += 1;
    model.meta.epochs_total += config.epochs;
    model.meta.train_transitions = train.len;
    model.meta.test_transitions = test.len;
    model.meta.best_test_nll = Some(kept.test_nll);
    model.meta.best_epoch = Some(best_epoch);
    model.meta.best_test_rmse = Some(kept.test_rmse.clone());
    Ok(TrainReport {
        epochs: reports,
        best_epoch,
    })
}

/// Puts the best weights so far (or the weights before training) back; returns their epoch
/// (0 for the weights before training).
fn restore(
    model: &mut Penn,
    best: &Option<(f64, usize, Vec<Tensor<f32>>)>,
    initial: &[Tensor<f32>],
) -> usize {
    let (epoch, weights) = match best {
        Some((_, e, w)) => (*e, &w[..]),
        None => (0, initial),
    };
    for (p, w) in model.parameters_mut().into_iter().zip(weights) {
        p.data_mut().copy_from_slice(w.data());
    }
    epoch
}

/// Rows per evaluation chunk.
const EVAL_CHUNK: usize = 4096;

/// Test NLL and MSE (per member and element, standardized) and ensemble-mean RMSE of ẋ
/// (physical).
fn evaluate<R: Rng>(
    model: &Penn,
    test: &Split,
    norm: &Normalizer,
    noise: Option<&Normal<f32>>,
    rng: &mut R,
) -> (f64, f64, Vec<f64>) {
    let (b, n, hist) = (
        model.config.members,
        model.config.state_dim,
        model.config.history_dim(),
    );
    let patch = model
        .config
        .map_encoder
        .as_ref()
        .map(|m| (m.patch_cells, m.patch_len()));
    let (hi, lo) = (model.max_logvar.data(), model.min_logvar.data());
    let (mut nll_sum, mut mse_sum) = (0.0, 0.0);
    let mut sq = vec![0.0f64; n];
    let mut g = Graph::<f32>::untracked();
    for start in (0..test.len).step_by(EVAL_CHUNK) {
        let rows = EVAL_CHUNK.min(test.len - start);
        g.reset();
        let pv = model.param_vars(&mut g, false);
        let inputs = g.constant(Tensor::from_vec(
            &[rows, hist],
            test.inputs[start * hist..][..rows * hist].to_vec(),
        ));
        let maps = patch.map(|(side, len)| {
            let data: Vec<f32> = match noise {
                Some(d) => (0..rows * len).map(|_| d.sample(rng)).collect(),
                None => test.maps[start * len..][..rows * len].to_vec(),
            };
            g.constant(Tensor::from_vec(&[rows, 1, side, side], data))
        });
        let (mean, raw) = model.forward(&mut g, &pv, &ForwardInput::Shared { inputs, maps });
        let (mean, raw) = (g.value(mean).data(), g.value(raw).data());
        for r in 0..rows {
            let y = &test.targets[(start + r) * n..][..n];
            for d in 0..n {
                let mut ens = 0.0f64;
                for m in 0..b {
                    let i = (m * rows + r) * n + d;
                    let lv = bounded_log_variance(raw[i], hi[d], lo[d]) as f64;
                    let err = (mean[i] - y[d]) as f64;
                    nll_sum += err * err * (-lv).exp() + lv;
                    mse_sum += err * err;
                    ens += mean[i] as f64;
                }
                // Ensemble mean and target back in physical units: v = z·std + mean.
                let err = (ens / b as f64 - y[d] as f64) * norm.target_std[d];
                sq[d] += err * err;
            }
        }
    }
    let per = (test.len * n * b) as f64;
    (
        nll_sum / per,
        mse_sum / per,
        sq.into_iter().map(|s| (s / test.len as f64).sqrt()).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Episode;
    use crate::model::tests::test_model;
    use crate::{FirstLayer, PennConfig};
    use rand::RngExt;

    /// A random walk of `steps` states and actions (any smooth data trains).
    fn walk(steps: usize, seed: u64) -> TransitionDataset {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut e = Episode::default();
        let mut x = [1.0f32, 0.0, 0.0];
        for _ in 0..steps {
            let u = [rng.random_range(-1.0..1.0f32), rng.random_range(0.0..2.0f32)];
            e.states.extend_from_slice(&x);
            e.actions.extend_from_slice(&u);
            x = [
                x[0] + 0.1 * (u[1] - x[0]),
                x[1] + 0.1 * (u[0] * x[0] - x[1]),
                0.9 * x[2] + 0.05 * u[0],
            ];
        }
        TransitionDataset::from_episodes(&PennConfig::paper(), &[e]).unwrap()
    }

    #[test]
    fn the_fused_step_trains_exactly_as_the_tape() {
        // Minibatches of 256 (two row blocks per member) with a short last one, and of 100 (one
        // block); the dense, GRU and LSTM first layers; the NLL and L2; five members and one:
        // the same losses every epoch and the same weights, bit for bit.
        let data = walk(1200, 1);
        let (train_idx, test_idx) = data.split(0.7, 2).unwrap();
        for first_layer in [FirstLayer::Dense, FirstLayer::Gru, FirstLayer::Lstm] {
            for (loss, members) in [(Loss::GaussianNll, 5), (Loss::L2, 1), (Loss::L2, 2)] {
                for batch_size in [256, 100] {
                    let config = TrainConfig {
                        epochs: 2,
                        batch_size,
                        seed: 3,
                        loss,
                        ..TrainConfig::default()
                    };
                    let pc = PennConfig {
                        members,
                        first_layer,
                        ..PennConfig::paper()
                    };
                    let fit = |path: Step| {
                        let mut model = Penn::new(pc.clone(), 4).unwrap();
                        let mut report =
                            run(&mut model, &data, (&train_idx, &test_idx), &config, path, |_| {}).unwrap();
                        report.epochs.iter_mut().for_each(|e| e.train_seconds = 0.0);
                        let weights: Vec<u32> = model
                            .tensors()
                            .iter()
                            .flat_map(|t| t.data().iter().map(|v| v.to_bits()))
                            .collect();
                        (report, weights)
                    };
                    let (tape, fused) = (fit(Step::Tape), fit(Step::Fused));
                    let case = format!("{first_layer:?}, {loss:?}, B = {members}, batch {batch_size}");
                    assert_eq!(tape.0, fused.0, "{case}: reports differ");
                    assert!(tape.1 == fused.1, "{case}: weights differ");
                }
            }
        }
    }

    #[test]
    fn the_fused_gradients_match_the_f64_tape() {
        // One step of a random ensemble (non-trivial bounds, so both soft clamps act) against the
        // tape in f64: the loss within 1e-5 and every gradient tensor within 1e-4 of its scale.
        let mut model = test_model(PennConfig::paper(), 5);
        model.max_logvar.data_mut().copy_from_slice(&[0.2, -0.3, 0.1]);
        model.min_logvar.data_mut().copy_from_slice(&[-1.0, -2.0, -1.5]);
        let (b, hist, n) = (5, model.config.history_dim(), model.config.state_dim);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let len = 400;
        let inputs: Vec<f32> = (0..len * hist).map(|_| rng.random_range(-2.0..2.0)).collect();
        let targets: Vec<f32> = (0..len * n).map(|_| rng.random_range(-2.0..2.0)).collect();
        let options = GaussianNllOptions { bound_penalty: 0.01 };
        for rows in [300, 7] {
            let mut orders: Vec<Vec<usize>> = (0..b).map(|_| (0..len).collect()).collect();
            for o in &mut orders {
                o.shuffle(&mut rng);
            }
            let batch = Minibatch {
                inputs: &inputs,
                targets: &targets,
                orders: &orders,
                lo: 50,
                rows,
            };
            let mut step = FusedStep::new(&model, 300).unwrap();
            let loss = step.run(&model, &batch, StepLoss::Nll(options)).unwrap();

            let mut g = Graph::<f64>::new();
            let pv = model.param_vars(&mut g, true);
            let gather = |src: &[f32], w: usize| {
                let mut t = Tensor::<f64>::zeros(&[b, rows, w]);
                for (m, order) in orders.iter().enumerate() {
                    for (r, &i) in order[50..50 + rows].iter().enumerate() {
                        for c in 0..w {
                            t.data_mut()[(m * rows + r) * w + c] = src[i * w + c] as f64;
                        }
                    }
                }
                t
            };
            let x = g.constant(gather(&inputs, hist));
            let y = g.constant(gather(&targets, n));
            let (mean, raw) = model.forward(
                &mut g,
                &pv,
                &ForwardInput::PerMember {
                    inputs: x,
                    maps: Vec::new(),
                },
            );
            let (max_i, min_i) = model.bound_indices();
            let l = g.gaussian_nll(mean, raw, y, pv.0[max_i], pv.0[min_i], options);
            let reference = g.value(l).item();
            assert!(
                (loss as f64 - reference).abs() < 1e-5 * reference.abs().max(1.0),
                "rows {rows}: loss {loss} vs f64 {reference}"
            );
            let grads = g.backward(l).unwrap();
            for (k, (&v, fast)) in pv.0.iter().zip(step.grads()).enumerate() {
                let exact = grads.get(v).unwrap();
                let scale = exact.data().iter().fold(0.0f64, |a, x| a.max(x.abs()));
                assert!(scale > 0.0, "rows {rows}: tensor {k} has no gradient");
                let diff = exact.max_abs_diff(&fast.cast::<f64>());
                assert!(
                    diff <= 1e-4 * scale,
                    "rows {rows}: tensor {k} differs by {diff} (scale {scale})"
                );
            }
        }
    }
}
