//! The work a configuration asks for, estimated before anything runs: each phase's controller
//! rollouts (control steps × K × T), training (samples × epochs) and simulated driving, in
//! seconds of compute on a 2-core machine, each term named by the key the user set that drives
//! it. A run estimated beyond [`WORK_LIMIT_S`] is refused unless `--force` is given, so a
//! mistyped count (`explore.iterations: 1e12`) is named at once instead of running for ever.
//!
//! The unit costs are the ones measured in `docs/reference-run/quick/` on a 2-core Zen 3 (AVX2),
//! rounded up: the estimate is meant to be right within a few times, not to the minute.

use super::{ConfigError, ExperimentConfig};

/// One rollout step of one sampled sequence, the PENN and the task cost [s]: the quick run's
/// exploration (1.92·10⁸ steps in 294 s with its training) and deployment (3.2·10⁸ in 208 s).
pub const ROLLOUT_STEP_S: f64 = 1.5e-6;
/// One rollout step of Q3's terrain-aware PENN (elevation patch and encoder per sample) [s]:
/// the bench's Q3 step, 1.8 s for K = 5000, T = 35.
pub const SAFE_ROLLOUT_STEP_S: f64 = 1.0e-5;
/// One training sample through one epoch [s] (the bench's 0.63 s per epoch of 100 000
/// transitions for a 5 × 256 network, rounded up for the recurrent models of the appendix).
pub const TRAIN_SAMPLE_EPOCH_S: f64 = 1.0e-5;
/// One second of scripted driving in the simulator [s].
pub const SIM_SECOND_S: f64 = 0.02;
/// The speed study's controller variants (its ablation's rows), for the estimate.
pub const SPEED_VARIANTS: f64 = 16.0;
/// The largest estimated work accepted without `--force` [s]: 60 days of compute. The `paper`
/// preset is estimated at 11 days (275 h; `quick` 1.2 h against its measured 0.48 h).
pub const WORK_LIMIT_S: f64 = 60.0 * 86_400.0;

/// One term of the estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct WorkTerm {
    /// What it counts.
    pub what: &'static str,
    /// Estimated seconds of compute.
    pub seconds: f64,
    /// The key among its factors furthest beyond the `paper` preset's value.
    pub key: &'static str,
}

/// A factor of a term: its key, the value and the paper preset's value (the key furthest above
/// its paper value drives the term).
type Factor = (&'static str, f64, f64);

fn term(what: &'static str, unit: f64, factors: &[Factor]) -> WorkTerm {
    let seconds = factors.iter().map(|f| f.1).product::<f64>() * unit;
    let key = factors
        .iter()
        .max_by(|a, b| (a.1 / a.2.max(f64::MIN_POSITIVE)).total_cmp(&(b.1 / b.2.max(f64::MIN_POSITIVE))))
        .map_or("explore.iterations", |f| f.0);
    WorkTerm {
        what,
        seconds: if seconds.is_finite() { seconds } else { f64::MAX },
        key,
    }
}

impl ExperimentConfig {
    /// The estimated work of every phase of `all` (`lap_length` of the race track [m], `route`
    /// the length of Q3's course [m]).
    pub fn work_estimate(&self, lap_length: f64, route: f64) -> Vec<WorkTerm> {
        let p = ExperimentConfig::paper();
        let pl = |c: &ExperimentConfig| {
            let t = &c.controller.table;
            (
                t.dt as f64,
                t.mppi_horizon as f64,
                t.smppi_horizon as f64,
                (c.seeds.len() * c.methods.len()) as f64,
            )
        };
        let (dt, mppi_t, smppi_t, cells) = pl(self);
        let (_, p_mppi_t, p_smppi_t, p_cells) = pl(&p);
        let (e, pe) = (&self.explore, &p.explore);
        let (d, pd) = (&self.deploy, &p.deploy);
        let it = e.iterations as f64;
        let ep_steps = e.episode_seconds / dt;
        let p_ep_steps = pe.episode_seconds / dt;
        let lap = |c: &ExperimentConfig| {
            c.deploy.time_limit_factor * lap_length / c.deploy.target_speed as f64 / dt
        };
        let (lap_steps, p_lap_steps) = (lap(self), lap(&p));
        let models = (e.iterations as f64 / d.every as f64).ceil();
        let p_models = (pe.iterations as f64 / pd.every as f64).ceil();
        let w = &self.wheeled;
        let (sp, psp) = (&self.speed, &p.speed);
        let (sa, psa) = (&self.safe, &p.safe);
        let (ab, pab) = (&self.ablate, &p.ablate);
        let safe_steps = sa.time_limit_factor * route / sa.target_speed as f64 / dt;
        let p_safe_steps = psa.time_limit_factor * route / psa.target_speed as f64 / dt;
        let speed_laps = 6.0 * sp.trials as f64
            + sp.ablation_models.len() as f64 * SPEED_VARIANTS * sp.ablation_trials as f64;
        let p_speed_laps = 6.0 * psp.trials as f64
            + psp.ablation_models.len() as f64 * SPEED_VARIANTS * psp.ablation_trials as f64;
        // The factors every lap and every exploration episode share.
        let lap: [Factor; 3] = [
            ("deploy.time_limit_factor", lap_steps, p_lap_steps),
            ("deploy.samples", d.samples as f64, pd.samples as f64),
            ("controller.table.smppi_horizon", smppi_t, p_smppi_t),
        ];
        let episode: [Factor; 3] = [
            ("explore.episode_seconds", ep_steps, p_ep_steps),
            ("explore.samples", e.samples as f64, pe.samples as f64),
            ("controller.table.mppi_horizon", mppi_t, p_mppi_t),
        ];
        vec![
            term(
                "exploration rollouts",
                ROLLOUT_STEP_S,
                &[
                    &[
                        ("seeds", cells, p_cells),
                        ("explore.iterations", it, pe.iterations as f64),
                    ][..],
                    &episode[..],
                ]
                .concat(),
            ),
            // Iteration i trains on i episodes.
            term(
                "exploration training",
                TRAIN_SAMPLE_EPOCH_S,
                &[
                    ("seeds", cells, p_cells),
                    ("train.epochs", self.train.epochs as f64, p.train.epochs as f64),
                    ("explore.episode_seconds", ep_steps, p_ep_steps),
                    (
                        "explore.iterations",
                        it * (it + 1.0) / 2.0,
                        pe.iterations as f64 * (pe.iterations as f64 + 1.0) / 2.0,
                    ),
                ],
            ),
            term(
                "deployment trials",
                ROLLOUT_STEP_S,
                &[
                    &[
                        ("seeds", cells, p_cells),
                        ("explore.iterations", models, p_models),
                    ][..],
                    &lap[..],
                ]
                .concat(),
            ),
            term(
                "the last models' laps",
                ROLLOUT_STEP_S,
                &[
                    &[
                        ("seeds", cells, p_cells),
                        (
                            "deploy.last_model_laps",
                            d.last_model_laps as f64,
                            pd.last_model_laps as f64,
                        ),
                    ][..],
                    &lap[..],
                ]
                .concat(),
            ),
            term(
                "speed study: scripted driving",
                SIM_SECOND_S,
                &[(
                    "speed.scripted.minutes",
                    sp.scripted.minutes * 60.0,
                    psp.scripted.minutes * 60.0,
                )],
            ),
            term(
                "speed study: training",
                TRAIN_SAMPLE_EPOCH_S,
                &[
                    (
                        "speed.train_epochs",
                        sp.train_epochs as f64,
                        psp.train_epochs as f64,
                    ),
                    (
                        "speed.scripted.minutes",
                        sp.scripted.minutes * 60.0 / dt + cells * it * ep_steps,
                        psp.scripted.minutes * 60.0 / dt + p_cells * pe.iterations as f64 * p_ep_steps,
                    ),
                ],
            ),
            term(
                "speed study: laps",
                ROLLOUT_STEP_S,
                &[
                    &[("speed.ablation_trials", speed_laps, p_speed_laps)][..],
                    &lap[..],
                ]
                .concat(),
            ),
            term(
                "Q3 trials",
                SAFE_ROLLOUT_STEP_S,
                &[
                    (
                        "safe.trials",
                        (sa.methods.len() * sa.trials + 2 * sa.gates.trials) as f64,
                        (psa.methods.len() * psa.trials + 2 * psa.gates.trials) as f64,
                    ),
                    ("safe.time_limit_factor", safe_steps, p_safe_steps),
                    ("safe.samples", sa.samples as f64, psa.samples as f64),
                    ("controller.table.smppi_horizon", smppi_t, p_smppi_t),
                ],
            ),
            term(
                "Q3 training",
                TRAIN_SAMPLE_EPOCH_S * 10.0,
                &[
                    (
                        "safe.train_epochs",
                        sa.train_epochs as f64,
                        psa.train_epochs as f64,
                    ),
                    (
                        "explore.iterations",
                        it * ep_steps,
                        pe.iterations as f64 * p_ep_steps,
                    ),
                ],
            ),
            term(
                "Q4 exploration",
                ROLLOUT_STEP_S,
                &[
                    &[
                        (
                            "wheeled.domains",
                            w.domains.len() as f64,
                            p.wheeled.domains.len() as f64,
                        ),
                        (
                            "wheeled.iterations",
                            w.iterations as f64,
                            p.wheeled.iterations as f64,
                        ),
                    ][..],
                    &episode[..],
                ]
                .concat(),
            ),
            term(
                "Q4 training",
                TRAIN_SAMPLE_EPOCH_S,
                &[
                    (
                        "wheeled.domains",
                        w.domains.len() as f64,
                        p.wheeled.domains.len() as f64,
                    ),
                    ("train.epochs", self.train.epochs as f64, p.train.epochs as f64),
                    ("explore.episode_seconds", ep_steps, p_ep_steps),
                    (
                        "wheeled.iterations",
                        (w.iterations * (w.iterations + 1)) as f64 / 2.0,
                        (p.wheeled.iterations * (p.wheeled.iterations + 1)) as f64 / 2.0,
                    ),
                ],
            ),
            // Every deployed model one lap, the last model's and the oracle's laps (the scaled
            // track's laps take about as many control steps as the full one's).
            term(
                "Q4 laps",
                ROLLOUT_STEP_S,
                &[
                    &[
                        (
                            "wheeled.domains",
                            w.domains.len() as f64,
                            p.wheeled.domains.len() as f64,
                        ),
                        (
                            "wheeled.iterations",
                            (w.iterations as f64 / d.every as f64).ceil() + 2.0 * w.showcase_laps as f64,
                            (p.wheeled.iterations as f64 / pd.every as f64).ceil()
                                + 2.0 * p.wheeled.showcase_laps as f64,
                        ),
                    ][..],
                    &lap[..],
                ]
                .concat(),
            ),
            term(
                "appendix: scripted driving",
                SIM_SECOND_S,
                &[("ablate.minutes", ab.minutes * 60.0, pab.minutes * 60.0)],
            ),
            term(
                "appendix: training",
                TRAIN_SAMPLE_EPOCH_S,
                &[
                    ("ablate.minutes", ab.minutes * 60.0 / dt, pab.minutes * 60.0 / dt),
                    ("ablate.epochs", ab.epochs as f64, pab.epochs as f64),
                    (
                        "ablate.history",
                        ab.history.len() as f64 + 3.0,
                        pab.history.len() as f64 + 3.0,
                    ),
                ],
            ),
        ]
    }

    /// Refuses a run whose estimated work exceeds [`WORK_LIMIT_S`] (unless `force`), naming the
    /// key that drives its largest term.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming that key, with the estimate.
    pub fn check_work(&self, force: bool) -> Result<(), ConfigError> {
        let line = self
            .deploy
            .track
            .centreline()
            .map_err(|e| super::validate::prefixed("deploy.track", e))?;
        let (x0, _, x1, _) = self.safe.course.extent();
        let terms = self.work_estimate(line.length, (x1 - x0).abs());
        let total: f64 = terms.iter().map(|t| t.seconds).sum();
        if force || total <= WORK_LIMIT_S {
            return Ok(());
        }
        let largest = terms
            .iter()
            .max_by(|a, b| a.seconds.total_cmp(&b.seconds))
            .expect("terms");
        Err(ConfigError::Invalid {
            field: largest.key.into(),
            problem: format!(
                "the run would take about {} of compute on a 2-core machine ({} the largest part, {}), more than the {:.0} days accepted without --force",
                days(total),
                largest.what,
                days(largest.seconds),
                WORK_LIMIT_S / 86_400.0
            ),
        })
    }
}

/// Seconds as days (or hours below a day), in words.
fn days(s: f64) -> String {
    if s >= f64::MAX / 2.0 {
        "more than 10³⁰⁰ s".into()
    } else if s >= 86_400.0 {
        format!("{:.3e} days", s / 86_400.0)
    } else {
        format!("{:.1} hours", s / 3600.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(patch: serde_json::Value) -> String {
        let c = ExperimentConfig::quick().with_overrides(&patch).unwrap();
        match c.check_work(false) {
            Err(ConfigError::Invalid { field, problem }) => {
                assert!(c.check_work(true).is_ok(), "--force lets it run");
                format!("{field}: {problem}")
            }
            other => panic!("{patch} accepted: {other:?}"),
        }
    }

    #[test]
    fn the_presets_pass_and_huge_counts_are_refused_by_their_key() {
        for name in ["quick", "study", "paper"] {
            let c = ExperimentConfig::preset(name).unwrap();
            c.check_work(false).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
        let line = ExperimentConfig::paper().deploy.track.centreline().unwrap();
        let paper: f64 = ExperimentConfig::paper()
            .work_estimate(line.length, 252.0)
            .iter()
            .map(|t| t.seconds)
            .sum();
        assert!(
            paper > 86_400.0 && paper < 20.0 * 86_400.0,
            "the paper preset: {} days",
            paper / 86_400.0
        );
        // Values each within its range whose run is not.
        for (patch, key) in [
            (
                serde_json::json!({"explore": {"iterations": 10_000, "samples": 100_000}}),
                "explore.iterations",
            ),
            (
                serde_json::json!({"ablate": {"minutes": 6000.0, "epochs": 10_000, "history": (1..=20).collect::<Vec<usize>>()}}),
                "ablate.minutes",
            ),
            (
                serde_json::json!({"deploy": {"samples": 100_000, "every": 1}, "explore": {"iterations": 1000}}),
                "deploy.samples",
            ),
            (
                serde_json::json!({"train": {"epochs": 10_000}, "explore": {"iterations": 1000}}),
                "train.epochs",
            ),
            (
                serde_json::json!({"wheeled": {"iterations": 10_000}, "train": {"epochs": 1000}}),
                "wheeled.iterations",
            ),
        ] {
            let e = refused(patch);
            assert!(e.starts_with(key), "{e}");
            assert!(e.contains("--force"), "{e}");
        }
    }
}
