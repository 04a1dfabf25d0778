//! Q3's section (`safe`): the off-road course, the terrain-aware PENN's data, the methods and
//! their thresholds.

use mppi::strategy::Deployment;
use mppi::{UncertaintyKind, UncertaintyTerm};
use penn::MapEncoderConfig;
use serde::{Deserialize, Serialize};
use vehicle_sim::world::OffroadConfig;

/// One method of Q3: its name and its uncertainty term (the numbers of eq. 14–15).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafeMethod {
    /// UN, NP, Hybrid or Conservative.
    pub method: Deployment,
    /// The cost's uncertainty term.
    pub term: UncertaintyTerm,
}

/// The gate runs of Q3 and what they must show.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GateConfig {
    /// (a) The scripted pass along the centreline at the trials' target speed must reach at
    /// least this peak roll or pitch rate [rad/s] at every scenario with a bump or ridge.
    /// 0.8 rad/s: the paper's Table safe has maxima of 1.1–2.5 rad/s for the methods that hit
    /// the bumps (UN, NP), and half of its smallest maximum is a jolt a rider feels.
    pub peak_rate: f64,
    /// (a) … and at least this multiple of the same pass's peak over the same stretch with the
    /// relief removed (the undulation alone): 2, so a bump at least doubles what the ground
    /// around it does.
    pub over_flat: f64,
    /// Trials of (b) and (c) each.
    pub trials: usize,
    /// (b), (c): the share of trials that must reach the goal.
    pub completion: f64,
    /// (b), (c): the mean speed the trials must reach from the first scenario's stretch on
    /// [m/s].
    pub mean_speed: f64,
}

impl GateConfig {
    /// 0.8 rad/s and twice the flat ground's peak; 5 trials, 80 % reaching the goal at ≥ 7 m/s.
    pub fn paper() -> Self {
        GateConfig {
            peak_rate: 0.8,
            over_flat: 2.0,
            trials: 5,
            completion: 0.8,
            mean_speed: 7.0,
        }
    }
}

/// Settings of Q3.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafeConfig {
    /// The off-road course.
    pub course: OffroadConfig,
    /// v_target [m/s]. Paper: 30 km/h.
    pub target_speed: f32,
    /// Sampled sequences K. Paper: 5000.
    pub samples: usize,
    /// Trials per method (each with its own seeds).
    pub trials: usize,
    /// The map encoder of the terrain-aware PENN.
    pub encoder: MapEncoderConfig,
    /// σ [m] of the N(0, σ²) noise that replaces every patch in training: the paper's
    /// N(0, 0.2) read in the usual N(μ, σ²) notation, a variance of 0.2 m², σ = 0.447 m (see
    /// the module docs of `phases::safe` for the measurement behind keeping it).
    pub map_noise_std: f32,
    /// The other reading of N(0, 0.2), σ = 0.2 m: a second model is trained with it for the
    /// 𝔘-per-terrain table only (None: not trained).
    pub map_noise_alternative: Option<f32>,
    /// Training epochs of the terrain-aware PENN (the best test-NLL epoch is kept).
    pub train_epochs: usize,
    /// A trial ends after this multiple of course length / target speed.
    pub time_limit_factor: f64,
    /// The goal lies this far before the route's end [m, full scale, along the route]: reaching
    /// it completes the trial. Default 30: 6 m into the 36 m lead-out (see its docs).
    pub goal_margin: f64,
    /// The gate runs that show the set-up can show the effects (REPORT "Q3 set-up checks").
    pub gates: GateConfig,
    /// Penalty while heading backwards along the course (see `TaskCostConfig`).
    pub wrong_way_penalty: f32,
    /// The methods and their terms.
    pub methods: Vec<SafeMethod>,
    /// What 𝔘 is in the rollouts of the methods with an uncertainty term: `Sampling` (the
    /// paper's eq. 5), or `Jrd` / `MixtureVariance` to try other measures.
    pub uncertainty: UncertaintyKind,
}

impl SafeConfig {
    /// The paper's numbers: 30 km/h, K = 5000, 10 trials per method, the four methods of eq.
    /// (14)–(15) with the paper's weights.
    pub fn paper() -> Self {
        SafeConfig {
            course: OffroadConfig::default(),
            target_speed: 30.0 / 3.6,
            samples: 5000,
            trials: 10,
            encoder: MapEncoderConfig::default(),
            map_noise_std: 0.2f32.sqrt(),
            map_noise_alternative: Some(0.2),
            train_epochs: 50,
            time_limit_factor: 2.5,
            goal_margin: 30.0,
            gates: GateConfig::paper(),
            wrong_way_penalty: 10_000.0,
            methods: Deployment::ALL
                .iter()
                .map(|&method| SafeMethod {
                    method,
                    term: method.preset().0,
                })
                .collect(),
            uncertainty: UncertaintyKind::Sampling,
        }
    }

    /// Checks every value, naming the first bad one.
    ///
    /// # Errors
    /// The field and what is wrong.
    pub fn validate(&self) -> std::result::Result<(), (String, String)> {
        let bad = |f: &str, p: &str| Err((format!("safe.{f}"), p.to_string()));
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if self.samples == 0 || self.trials == 0 || self.train_epochs == 0 {
            return bad("samples", "samples, trials and train_epochs must be positive");
        }
        if !pos(self.target_speed as f64) {
            return bad("target_speed", "must be positive");
        }
        if !(pos(self.map_noise_std as f64)) {
            return bad("map_noise_std", "must be positive");
        }
        if self.map_noise_alternative.is_some_and(|s| !pos(s as f64)) {
            return bad("map_noise_alternative", "must be positive (or null)");
        }
        let g = &self.gates;
        if !(pos(g.peak_rate)
            && pos(g.over_flat)
            && g.trials > 0
            && (0.0..=1.0).contains(&g.completion)
            && pos(g.mean_speed))
        {
            return bad(
                "gates",
                "peak_rate, over_flat and mean_speed must be positive, trials at least 1, completion in [0, 1]",
            );
        }
        if !(self.time_limit_factor.is_finite() && self.time_limit_factor >= 1.0) {
            return bad("time_limit_factor", "must be at least 1");
        }
        if !(self.goal_margin.is_finite()
            && self.goal_margin >= 0.0
            && self.goal_margin < self.course.lead_out)
        {
            return bad(
                "goal_margin",
                "must be ≥ 0 and shorter than the course's lead_out",
            );
        }
        if !(self.wrong_way_penalty.is_finite() && self.wrong_way_penalty >= 0.0) {
            return bad("wrong_way_penalty", "must be ≥ 0");
        }
        if self.methods.is_empty() {
            return bad("methods", "needs at least one method");
        }
        for (i, m) in self.methods.iter().enumerate() {
            if self.methods[..i].iter().any(|o| o.method == m.method) {
                return bad("methods", &format!("{} is listed twice", m.method.name()));
            }
            let ok = match m.term {
                UncertaintyTerm::None => true,
                UncertaintyTerm::Naive { weight } => weight.is_finite() && weight >= 0.0,
                UncertaintyTerm::Hybrid {
                    weight,
                    hard_weight,
                    threshold,
                } => [weight, hard_weight, threshold]
                    .iter()
                    .all(|v| v.is_finite() && *v >= 0.0),
                UncertaintyTerm::InfoGain { .. } => false,
            };
            if !ok {
                return bad(
                    "methods",
                    &format!(
                        "{}: the term must be None, Naive or Hybrid with finite weights ≥ 0",
                        m.method.name()
                    ),
                );
            }
        }
        let c = &self.course;
        let sizes = [
            c.width,
            c.stretch,
            c.bend_length,
            c.lead_in,
            c.lead_out,
            c.grid_cell,
            c.scale,
            c.map_cell,
            c.mu,
            c.large_bump,
        ];
        let margins = [c.margin, c.obstacle_margin, c.bend_shift.abs()];
        let (a0, a1) = c.undulation;
        if !(a0.is_finite() && a1.is_finite() && 0.0 <= a0 && a0 <= a1) {
            return bad("course", "undulation must be (low, high) with 0 ≤ low ≤ high");
        }
        let (w0, w1) = c.undulation_wavelength;
        if !(pos(w0) && pos(w1) && w0 <= w1) {
            return bad(
                "course",
                "undulation_wavelength must be (low, high) with 0 < low ≤ high",
            );
        }
        if !sizes.iter().all(|&v| pos(v)) || !margins.iter().all(|m| m.is_finite() && *m >= 0.0) {
            return bad(
                "course",
                "lengths, cells, scale, friction and large_bump must be positive, margins ≥ 0",
            );
        }
        if !(pos(c.trail_width)
            && c.trail_width <= c.width
            && c.trail_width * c.scale >= 2.0 * c.margin + 1.0)
        {
            return bad(
                "course",
                "trail_width must be at most width and leave room inside the margins (trail_width·scale > 2·margin + 1 m)",
            );
        }
        if !(c.approach.is_finite() && c.approach >= 0.0 && c.approach < c.bend_length) {
            return bad("course", "approach must be ≥ 0 and shorter than the bend_length");
        }
        if !(c.taper.is_finite() && c.taper >= 0.0 && c.taper <= c.stretch) {
            return bad("course", "taper must be ≥ 0 and at most the stretch");
        }
        if c.scenarios.is_empty() || c.width * c.scale < 2.0 * c.margin + 1.0 {
            return bad(
                "course",
                "needs at least one scenario and room inside the margins (width·scale > 2·margin + 1 m)",
            );
        }
        if c.lead_in < 5.0 {
            return bad(
                "course",
                "lead_in must be at least 5 m (the vehicle starts 3 m in)",
            );
        }
        for (i, sc) in c.scenarios.iter().enumerate() {
            if let Some(problem) = sc.problem(c.stretch) {
                return Err((
                    format!("safe.course.scenarios[{i}]"),
                    format!("`{}`: {problem}", sc.name),
                ));
            }
        }
        Ok(())
    }
}
