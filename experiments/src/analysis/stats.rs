//! The statistics behind REPORT.md's verdicts: Wilson score intervals for rates, Fisher's exact
//! test for two rates, Student-t intervals for means over seeds or trials, and the three-valued
//! verdict they decide.
//!
//! No statistics crate: the few functions needed are short, and each is tested here against
//! published values (Newcombe 1998 for Wilson, Fisher's tea-tasting table, Student-t quantiles
//! of the standard tables).

use serde::{Deserialize, Serialize};

/// What the data say about a claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The test rejects the claim's null at p < 0.05 (or the interval lies on the claim's side).
    Supported,
    /// The reverse test does (or the interval lies on the other side).
    Contradicted,
    /// Neither: the data cannot decide.
    Inconclusive,
    /// Cells are missing.
    NotEvaluated,
    /// A gate run showed the set-up cannot show the effect the claim is about.
    NotTestable,
}

impl Verdict {
    /// As REPORT.md prints it.
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Supported => "supported",
            Verdict::Contradicted => "contradicted",
            Verdict::Inconclusive => "inconclusive",
            Verdict::NotEvaluated => "not evaluated",
            Verdict::NotTestable => "not testable",
        }
    }
}

/// Significance level of every test.
pub const ALPHA: f64 = 0.05;

/// The 97.5 % standard normal quantile (two-sided 95 %).
const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score 95 % interval of a rate `k`/`n` (Wilson 1927); (0, 1) for n = 0.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// ln k! for k = 0 … n, by summing logarithms (exact to rounding for the counts here).
fn ln_factorials(n: usize) -> Vec<f64> {
    let mut f = vec![0.0; n + 1];
    for k in 1..=n {
        f[k] = f[k - 1] + (k as f64).ln();
    }
    f
}

/// One-sided Fisher exact test that rate A (`a` of `na`) exceeds rate B (`b` of `nb`): the
/// probability, with both margins fixed (hypergeometric), of A having `a` or more of the
/// `a + b` successes. 1 when either group is empty.
pub fn fisher_greater(a: usize, na: usize, b: usize, nb: usize) -> f64 {
    assert!(a <= na && b <= nb, "fisher_greater: more successes than trials");
    if na == 0 || nb == 0 {
        return 1.0;
    }
    let (n, k) = (na + nb, a + b);
    let lf = ln_factorials(n);
    let ln_choose = |n: usize, r: usize| lf[n] - lf[r] - lf[n - r];
    let denom = ln_choose(n, k);
    let hi = k.min(na);
    let p: f64 = (a..=hi)
        .filter(|&x| k - x <= nb)
        .map(|x| (ln_choose(na, x) + ln_choose(nb, k - x) - denom).exp())
        .sum();
    p.min(1.0)
}

/// "A's rate exceeds B's": supported when the one-sided exact test gives p < [`ALPHA`],
/// contradicted when the reverse test does, inconclusive otherwise. Returns the verdict and
/// both p-values (A > B, B > A).
pub fn compare_rates(a: usize, na: usize, b: usize, nb: usize) -> (Verdict, f64, f64) {
    if na == 0 || nb == 0 {
        return (Verdict::NotEvaluated, 1.0, 1.0);
    }
    let p = fisher_greater(a, na, b, nb);
    let q = fisher_greater(b, nb, a, na);
    let v = if p < ALPHA {
        Verdict::Supported
    } else if q < ALPHA {
        Verdict::Contradicted
    } else {
        Verdict::Inconclusive
    };
    (v, p, q)
}

/// Power of the one-sided Fisher exact test of "A's rate exceeds B's" at [`ALPHA`]: the
/// probability, over A ~ Bin(`na`, `pa`) and B ~ Bin(`nb`, `pb`), that the test on the drawn
/// counts gives p < [`ALPHA`]. Exact (every pair of counts), O(na·nb·(na + nb)).
pub fn fisher_power(pa: f64, na: usize, pb: f64, nb: usize) -> f64 {
    let lf = ln_factorials(na.max(nb));
    let pmf = |n: usize, p: f64| -> Vec<f64> {
        (0..=n)
            .map(|k| {
                let ln_c = lf[n] - lf[k] - lf[n - k];
                match (k, p) {
                    (0, p) if p <= 0.0 => 1.0,
                    (_, p) if p <= 0.0 => 0.0,
                    (k, p) if p >= 1.0 => f64::from(u8::from(k == n)),
                    _ => (ln_c + k as f64 * p.ln() + (n - k) as f64 * (1.0 - p).ln()).exp(),
                }
            })
            .collect()
    };
    let (fa, fb) = (pmf(na, pa), pmf(nb, pb));
    let mut power = 0.0;
    for (b, wb) in fb.iter().enumerate() {
        // The test is monotone in a: the rejecting a form an upper tail; find where it starts.
        if let Some(a0) = (0..=na).find(|&a| fisher_greater(a, na, b, nb) < ALPHA) {
            power += wb * fa[a0..].iter().sum::<f64>();
        }
    }
    power.min(1.0)
}

/// The smallest difference A − B of rates (on a grid of 0.01) that `na` against `nb` trials
/// detect with the one-sided Fisher exact test at p < [`ALPHA`] with probability ≥ `power`,
/// when B's rate is `pb`; `None` if even A = 1 is not detected that often.
pub fn detectable_difference(pb: f64, na: usize, nb: usize, power: f64) -> Option<f64> {
    (1..=100)
        .map(|k| k as f64 / 100.0)
        .map(|d| (pb + d).min(1.0))
        .find(|&pa| fisher_power(pa, na, pb, nb) >= power)
        .map(|pa| pa - pb)
}

/// Regularized incomplete beta I_x(a, b), by the continued fraction of Lentz's method
/// (DLMF 8.17.22), with the symmetry I_x(a, b) = 1 − I_{1−x}(b, a) where it converges slowly.
fn incomplete_beta(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    if x > (a + 1.0) / (a + b + 2.0) {
        return 1.0 - incomplete_beta(1.0 - x, b, a);
    }
    let ln_front = a * x.ln() + b * (1.0 - x).ln() - ln_beta(a, b);
    // Continued fraction 1 / (1 + d1 / (1 + d2 / (1 + …))).
    let tiny = 1e-300;
    let (mut c, mut d) = (1.0, 1.0 - (a + b) * x / (a + 1.0));
    if d.abs() < tiny {
        d = tiny;
    }
    d = 1.0 / d;
    let mut f = d;
    for m in 1..500 {
        let m = m as f64;
        // Even step.
        let num = m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m));
        d = 1.0 + num * d;
        d = if d.abs() < tiny { 1.0 / tiny } else { 1.0 / d };
        c = 1.0 + num / c;
        if c.abs() < tiny {
            c = tiny;
        }
        f *= d * c;
        // Odd step.
        let num = -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0));
        d = 1.0 + num * d;
        d = if d.abs() < tiny { 1.0 / tiny } else { 1.0 / d };
        c = 1.0 + num / c;
        if c.abs() < tiny {
            c = tiny;
        }
        let delta = d * c;
        f *= delta;
        if (delta - 1.0).abs() < 1e-15 {
            break;
        }
    }
    ln_front.exp() * f / a
}

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms; relative error below 1e-14).
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut s = C[0];
    for (k, &c) in C.iter().enumerate().skip(1) {
        s += c / (x + k as f64);
    }
    let t = x + 7.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + s.ln()
}

fn ln_beta(a: f64, b: f64) -> f64 {
    ln_gamma(a) + ln_gamma(b) - ln_gamma(a + b)
}

/// P(T ≤ t) for Student's t with `df` degrees of freedom.
pub fn student_t_cdf(t: f64, df: f64) -> f64 {
    let x = df / (df + t * t);
    let tail = 0.5 * incomplete_beta(x, 0.5 * df, 0.5);
    if t >= 0.0 { 1.0 - tail } else { tail }
}

/// The 97.5 % quantile of Student's t with `df` degrees of freedom (bisection on the CDF).
pub fn student_t_975(df: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1e3);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if student_t_cdf(mid, df) < 0.975 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Mean and Student-t 95 % interval of `xs` (n ≥ 2; for n = 1 the interval is unbounded).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeanInterval {
    /// Sample size.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

/// [`MeanInterval`] of `xs`.
pub fn mean_interval(xs: &[f64]) -> MeanInterval {
    let n = xs.len();
    let mean = xs.iter().sum::<f64>() / n.max(1) as f64;
    if n < 2 {
        return MeanInterval {
            n,
            mean,
            lo: f64::NEG_INFINITY,
            hi: f64::INFINITY,
        };
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let half = student_t_975((n - 1) as f64) * (var / n as f64).sqrt();
    MeanInterval {
        n,
        mean,
        lo: mean - half,
        hi: mean + half,
    }
}

/// "The mean is positive": supported when the 95 % interval lies above 0, contradicted when
/// below, inconclusive when it contains 0.
pub fn sign_of_mean(m: &MeanInterval) -> Verdict {
    if m.n == 0 {
        Verdict::NotEvaluated
    } else if m.lo > 0.0 {
        Verdict::Supported
    } else if m.hi < 0.0 {
        Verdict::Contradicted
    } else {
        Verdict::Inconclusive
    }
}

/// "The effect is positive, of the size the claim is about": supported when the 95 % interval
/// lies above 0, contradicted when it lies below `size` (the data rule out an effect that
/// large: the smallest effect of interest of an equivalence test, stated per claim),
/// inconclusive otherwise.
pub fn effect_of_size(m: &MeanInterval, size: f64) -> Verdict {
    if m.n == 0 {
        Verdict::NotEvaluated
    } else if m.lo > 0.0 {
        Verdict::Supported
    } else if m.hi < size {
        Verdict::Contradicted
    } else {
        Verdict::Inconclusive
    }
}

/// Welch's 95 % interval of mean(a) − mean(b) (unequal variances, Welch–Satterthwaite degrees
/// of freedom); needs two values per group.
pub fn welch_difference(a: &[f64], b: &[f64]) -> MeanInterval {
    let m = |x: &[f64]| x.iter().sum::<f64>() / x.len().max(1) as f64;
    let v = |x: &[f64], mu: f64| x.iter().map(|y| (y - mu).powi(2)).sum::<f64>() / (x.len() as f64 - 1.0);
    let (ma, mb) = (m(a), m(b));
    let n = a.len().min(b.len());
    if n < 2 {
        return MeanInterval {
            n,
            mean: ma - mb,
            lo: f64::NEG_INFINITY,
            hi: f64::INFINITY,
        };
    }
    let (sa, sb) = (v(a, ma) / a.len() as f64, v(b, mb) / b.len() as f64);
    let se = (sa + sb).sqrt();
    let df = if se == 0.0 {
        (a.len() + b.len() - 2) as f64
    } else {
        (sa + sb).powi(2) / (sa * sa / (a.len() as f64 - 1.0) + sb * sb / (b.len() as f64 - 1.0))
    };
    let half = student_t_975(df) * se;
    MeanInterval {
        n,
        mean: ma - mb,
        lo: ma - mb - half,
        hi: ma - mb + half,
    }
}

/// The median of the finite values (the mean of the middle two for an even count); None if
/// there are none.
pub fn median(xs: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let h = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[h]
    } else {
        0.5 * (v[h - 1] + v[h])
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn median_of_odd_even_and_non_finite_values() {
        assert_eq!(super::median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(super::median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(super::median(&[f64::NAN, 5.0, f64::INFINITY]), Some(5.0));
        assert_eq!(super::median(&[]), None);
    }

    use super::*;

    /// The exact power against a seeded simulation of the test (20 000 experiments) and a
    /// brute-force sum over every pair of counts.
    #[test]
    fn fisher_power_matches_simulation_and_the_brute_force_sum() {
        use rand::SeedableRng;
        use rand_distr::{Binomial, Distribution};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for (pa, na, pb, nb) in [(0.6, 45, 0.3, 45), (0.5, 20, 0.1, 30), (0.3, 12, 0.3, 12)] {
            let exact = fisher_power(pa, na, pb, nb);
            let (da, db) = (
                Binomial::new(na as u64, pa).unwrap(),
                Binomial::new(nb as u64, pb).unwrap(),
            );
            let runs = 20_000;
            let hits = (0..runs)
                .filter(|_| {
                    fisher_greater(da.sample(&mut rng) as usize, na, db.sample(&mut rng) as usize, nb) < ALPHA
                })
                .count();
            let simulated = hits as f64 / runs as f64;
            assert!(
                (exact - simulated).abs() < 0.012,
                "{pa} {na} {pb} {nb}: {exact} vs {simulated}"
            );
            let binom = |n: usize, p: f64, k: usize| {
                let c: f64 = (0..k).map(|i| (n - i) as f64 / (i + 1) as f64).product();
                c * p.powi(k as i32) * (1.0 - p).powi((n - k) as i32)
            };
            let brute: f64 = (0..=na)
                .flat_map(|a| (0..=nb).map(move |b| (a, b)))
                .filter(|&(a, b)| fisher_greater(a, na, b, nb) < ALPHA)
                .map(|(a, b)| binom(na, pa, a) * binom(nb, pb, b))
                .sum();
            assert!((exact - brute).abs() < 1e-9, "{exact} vs {brute}");
        }
        // Equal rates: the test's size, at most α.
        assert!(fisher_power(0.3, 40, 0.3, 40) <= ALPHA);
        // More trials detect smaller differences.
        let d = |n| detectable_difference(0.3, n, n, 0.8).unwrap();
        assert!(d(90) < d(45) && d(45) < d(15), "{} {} {}", d(90), d(45), d(15));
        assert!(fisher_power(0.3 + d(45), 45, 0.3, 45) >= 0.8);
        assert!(fisher_power(0.3 + d(45) - 0.01, 45, 0.3, 45) < 0.8);
        assert_eq!(detectable_difference(0.9, 3, 3, 0.8), None);
    }

    #[test]
    fn wilson_matches_newcombes_published_intervals() {
        // Newcombe (1998), Statistics in Medicine 17:857, Table I, method 3 (score, no
        // continuity correction).
        for (k, n, lo, hi) in [
            (81, 263, 0.2553, 0.3662),
            (15, 148, 0.0624, 0.1605),
            (0, 20, 0.0, 0.1611),
            (1, 29, 0.0061, 0.1718),
        ] {
            let (a, b) = wilson(k, n);
            assert!(
                (a - lo).abs() < 5e-5 && (b - hi).abs() < 5e-5,
                "{k}/{n}: ({a}, {b})"
            );
        }
        assert_eq!(wilson(3, 0), (0.0, 1.0));
    }

    #[test]
    fn fisher_matches_the_tea_tasting_table_and_exact_sums() {
        // Fisher (1935): 3 of 4 cups right vs 1 of 4: one-sided p = 17/70.
        assert!((fisher_greater(3, 4, 1, 4) - 17.0 / 70.0).abs() < 1e-12);
        // All 4 right: 1/70.
        assert!((fisher_greater(4, 4, 0, 4) - 1.0 / 70.0).abs() < 1e-12);
        // 8/10 vs 2/10: Σ_{x≥8} C(10,x)C(10,10−x)/C(20,10) = 3×(… ) computed exactly:
        // (C(10,8)C(10,2) + C(10,9)C(10,1) + C(10,10)C(10,0)) / C(20,10)
        // = (45·45 + 10·10 + 1) / 184756 = 2126 / 184756.
        assert!((fisher_greater(8, 10, 2, 10) - 2126.0 / 184_756.0).abs() < 1e-13);
        // The two one-sided p-values of a table sum to 1 + P(the observed table).
        let (p, q) = (fisher_greater(5, 9, 3, 11), fisher_greater(3, 11, 5, 9));
        let lf = ln_factorials(20);
        let c = |n: usize, r: usize| (lf[n] - lf[r] - lf[n - r]).exp();
        let observed = c(9, 5) * c(11, 3) / c(20, 8);
        assert!((p + q - 1.0 - observed).abs() < 1e-12);
        assert_eq!(fisher_greater(0, 0, 1, 3), 1.0);
    }

    #[test]
    fn rate_comparisons_are_three_valued() {
        assert_eq!(compare_rates(25, 27, 8, 27).0, Verdict::Supported);
        assert_eq!(compare_rates(8, 27, 25, 27).0, Verdict::Contradicted);
        assert_eq!(compare_rates(1, 6, 3, 6).0, Verdict::Inconclusive);
        assert_eq!(compare_rates(1, 0, 3, 6).0, Verdict::NotEvaluated);
    }

    #[test]
    fn student_t_quantiles_match_the_tables() {
        for (df, t) in [
            (1.0, 12.706_204),
            (2.0, 4.302_653),
            (4.0, 2.776_445),
            (10.0, 2.228_139),
            (30.0, 2.042_272),
        ] {
            let q = student_t_975(df);
            assert!((q - t).abs() < 2e-6, "df {df}: {q}");
        }
        // The CDF is symmetric and at large df approaches the normal one.
        assert!((student_t_cdf(-1.3, 7.0) + student_t_cdf(1.3, 7.0) - 1.0).abs() < 1e-14);
        assert!((student_t_cdf(Z95, 1e7) - 0.975).abs() < 1e-6);
    }

    #[test]
    fn mean_intervals_and_their_verdicts() {
        // 1, 2, 3: mean 2, s = 1, half-width t(2)·1/√3.
        let m = mean_interval(&[1.0, 2.0, 3.0]);
        let half = 4.302_653 / 3f64.sqrt();
        assert!((m.mean - 2.0).abs() < 1e-15 && (m.hi - 2.0 - half).abs() < 1e-5);
        assert_eq!(sign_of_mean(&m), Verdict::Inconclusive, "{m:?} holds 0");
        assert_eq!(sign_of_mean(&mean_interval(&[2.0, 3.0, 4.0])), Verdict::Supported);
        assert_eq!(
            sign_of_mean(&mean_interval(&[-2.0, -3.0, -4.0])),
            Verdict::Contradicted
        );
        assert_eq!(sign_of_mean(&mean_interval(&[4.0])), Verdict::Inconclusive);
        // Welch with equal sizes and variances reduces to the pooled t with 2n − 2 df.
        let w = welch_difference(&[1.0, 2.0, 3.0], &[0.0, 1.0, 2.0]);
        let pooled = student_t_975(4.0) * (2.0f64 / 3.0).sqrt();
        assert!(
            (w.mean - 1.0).abs() < 1e-15 && (w.hi - 1.0 - pooled).abs() < 1e-9,
            "{w:?}"
        );
    }

    #[test]
    fn an_effect_of_a_stated_size_is_supported_ruled_out_or_left_open() {
        let at = |mean: f64, lo: f64, hi: f64| MeanInterval { n: 10, mean, lo, hi };
        // Above 0: supported, however small.
        assert_eq!(effect_of_size(&at(0.2, 0.05, 0.35), 1.0), Verdict::Supported);
        // Holding 0 but below the size: the claimed effect is ruled out.
        assert_eq!(effect_of_size(&at(0.1, -0.3, 0.5), 1.0), Verdict::Contradicted);
        // Identical groups (a zero-width interval at 0) rule out any positive size.
        let same = welch_difference(&[2.0, 2.0, 2.0], &[2.0, 2.0, 2.0]);
        assert_eq!(effect_of_size(&same, 1.0), Verdict::Contradicted);
        // Holding both 0 and the size: open.
        assert_eq!(effect_of_size(&at(0.5, -0.3, 1.3), 1.0), Verdict::Inconclusive);
        // Below 0 is below every positive size.
        assert_eq!(effect_of_size(&at(-1.0, -1.5, -0.5), 1.0), Verdict::Contradicted);
        let none = MeanInterval {
            n: 0,
            ..at(0.0, 0.0, 0.0)
        };
        assert_eq!(effect_of_size(&none, 1.0), Verdict::NotEvaluated);
    }
}
