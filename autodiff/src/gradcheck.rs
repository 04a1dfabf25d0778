//! A public gradient checker: compares [`Graph::backward`] with central finite differences in
//! `f64`, entry by entry, and reports the worst entry. Use it to unit-test your own models.

use crate::{Error, Graph, Tensor, Var};

/// Step and tolerances of [`gradcheck`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GradcheckOptions {
    /// Finite-difference step h, scaled by max(1, |x|) per entry. Default 1e-6: the truncation
    /// error of central differences is O(h²) and the rounding error O(ε/h), balanced near 1e-5…1e-6.
    pub step: f64,
    /// Relative tolerance on |analytic − numeric| / |numeric|. Default 1e-5.
    pub rtol: f64,
    /// Absolute tolerance, for entries whose true gradient is near 0. Default 1e-7.
    pub atol: f64,
}

impl Default for GradcheckOptions {
    fn default() -> Self {
        GradcheckOptions {
            step: 1e-6,
            rtol: 1e-5,
            atol: 1e-7,
        }
    }
}

/// What a passing [`gradcheck`] measured.
#[derive(Clone, Debug, PartialEq)]
pub struct GradcheckReport {
    /// Number of input entries checked.
    pub entries: usize,
    /// Largest |analytic − numeric| over all entries.
    pub max_abs_error: f64,
    /// The entry closest to (or past) its tolerance: (input, multi-index).
    pub worst: (usize, Vec<usize>),
    /// |analytic − numeric| / (atol + rtol·|numeric|) at the worst entry; ≤ 1 passes.
    pub worst_ratio: f64,
}

/// Checks the gradient of the scalar `f(inputs)` with respect to every entry of every input.
///
/// `f` builds the loss on the given graph from one [`Var`] per input (in order); it is called
/// once on a tracking graph for the analytic gradient and twice per entry on untracked graphs
/// for the central difference `(f(x + h) − f(x − h)) / 2h`.
///
/// ```
/// use autodiff::{gradcheck, GradcheckOptions, Graph, Tensor};
/// // L(W, x) = Σ tanh(x W)
/// let w = Tensor::from_fn(&[3, 2], |i| 0.1 * i as f64 - 0.2);
/// let x = Tensor::from_fn(&[4, 3], |i| (i as f64).sin());
/// let report = gradcheck(
///     |g: &mut Graph<f64>, v| {
///         let y = g.matmul(v[1], v[0]);
///         let t = g.tanh(y);
///         g.sum(t)
///     },
///     &[w, x],
///     GradcheckOptions::default(),
/// )
/// .expect("backward agrees with finite differences");
/// assert_eq!(report.entries, 6 + 12);
/// assert!(report.worst_ratio <= 1.0);
/// ```
///
/// # Errors
/// [`Error::GradientMismatch`] naming the worst entry when it exceeds the tolerance, or the
/// error of [`Graph::backward`] (non-scalar or non-finite loss).
pub fn gradcheck<F>(f: F, inputs: &[Tensor<f64>], options: GradcheckOptions) -> Result<GradcheckReport, Error>
where
    F: Fn(&mut Graph<f64>, &[Var]) -> Var,
{
    let mut g = Graph::new();
    let vars: Vec<Var> = inputs.iter().map(|t| g.param(t.clone())).collect();
    let loss = f(&mut g, &vars);
    let grads = g.backward(loss)?;
    let analytic: Vec<Tensor<f64>> = vars
        .iter()
        .zip(inputs)
        .map(|(&v, t)| grads.get(v).cloned().unwrap_or_else(|| Tensor::zeros(t.dims())))
        .collect();

    let eval = |xs: &[Tensor<f64>]| -> f64 {
        let mut g = Graph::untracked();
        let vars: Vec<Var> = xs.iter().map(|t| g.constant(t.clone())).collect();
        let loss = f(&mut g, &vars);
        g.value(loss).item()
    };

    let mut xs = inputs.to_vec();
    let mut report = GradcheckReport {
        entries: 0,
        max_abs_error: 0.0,
        worst: (0, Vec::new()),
        worst_ratio: 0.0,
    };
    let mut worst_values = (0.0, 0.0, 0.0);
    for i in 0..xs.len() {
        for j in 0..xs[i].numel() {
            let x0 = xs[i].data()[j];
            let h = options.step * x0.abs().max(1.0);
            xs[i].data_mut()[j] = x0 + h;
            let plus = eval(&xs);
            xs[i].data_mut()[j] = x0 - h;
            let minus = eval(&xs);
            xs[i].data_mut()[j] = x0;
            let numeric = (plus - minus) / (2.0 * h);
            let a = analytic[i].data()[j];
            let err = (a - numeric).abs();
            let tolerance = options.atol + options.rtol * numeric.abs();
            let ratio = if err.is_nan() {
                f64::INFINITY
            } else {
                err / tolerance
            };
            report.entries += 1;
            report.max_abs_error = report.max_abs_error.max(err);
            if ratio > report.worst_ratio || report.entries == 1 {
                report.worst_ratio = ratio;
                report.worst = (i, xs[i].unflatten_index(j));
                worst_values = (a, numeric, tolerance);
            }
        }
    }
    if report.worst_ratio > 1.0 {
        let (analytic, numeric, tolerance) = worst_values;
        return Err(Error::GradientMismatch {
            input: report.worst.0,
            index: report.worst.1,
            analytic,
            numeric,
            tolerance,
        });
    }
    Ok(report)
}
