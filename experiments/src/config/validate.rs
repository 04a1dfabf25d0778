//! Validation of a configuration, each section by its own method, every refusal naming the
//! field; and the memory a run would need, refused beyond the machine's.

use super::{ConfigError, ControllerConfig, DeployConfig, ExperimentConfig, ExploreConfig};

impl ExperimentConfig {
    /// Checks every value, naming the first bad one: counts ≥ 1, lengths, rates and weights
    /// finite and of the right sign (`inf` is not a valid number of anything), the control
    /// period a whole multiple of the 10 ms speed loop (compared in integer milliseconds, so
    /// 0.3 s passes), the race track closable, and the memory the run needs within the
    /// machine's (see [`ExperimentConfig::memory_estimate`]). Called before anything is written.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`].
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = ConfigError::invalid;
        // Non-finite first: JSON has no such numbers (an f32 field given 1e39 holds ∞), and
        // they would read as `null` in the range check.
        if let Some((path, x)) = crate::store::first_non_finite(self) {
            return bad(
                &path,
                &format!("= {x}: must be finite (beyond ±3.4e38 an f32 field is infinite)"),
            );
        }
        let json = serde_json::to_value(self).map_err(|e| ConfigError::Invalid {
            field: "config".into(),
            problem: e.to_string(),
        })?;
        super::ranges::check(&json)?;
        if self.methods.is_empty() {
            return bad("methods", "needs at least one method");
        }
        if !["paper", "quick", "study"].contains(&self.preset.as_str()) {
            return bad(
                "preset",
                &format!(
                    "`{}` is not a preset (the preset a run started from: `quick`, `study` or `paper`)",
                    super::clip_echo(&self.preset)
                ),
            );
        }
        if self.seeds.is_empty() {
            return bad("seeds", "needs at least one seed");
        }
        if (1..self.seeds.len()).any(|k| self.seeds[..k].contains(&self.seeds[k])) {
            return bad("seeds", "a seed is listed twice");
        }
        self.penn.validate().map_err(|e| ConfigError::Invalid {
            field: "penn".into(),
            problem: e.to_string(),
        })?;
        self.train.validate().map_err(|e| ConfigError::Invalid {
            field: "train".into(),
            problem: e.to_string(),
        })?;
        if self.penn.state_dim != 3 || self.penn.action_dim != 2 || self.penn.map_encoder.is_some() {
            return bad(
                "penn",
                "exploration and deployment need the paper's (vx, vy, r) / (δ, v_des) model without a map encoder",
            );
        }
        if !self.penn.first_layer.is_dense() || !self.train.loss.is_gaussian() {
            return bad(
                "penn.first_layer",
                "the experiments' PENN is the paper's MLP trained by Gaussian NLL (recurrent cells and L2 are `ablate`'s own models)",
            );
        }
        self.controller.validate(self.penn.dt, &self.vehicle)?;
        self.explore.validate()?;
        self.deploy.validate()?;
        let d = &self.deploy;
        let sp = &self.speed;
        if sp.train_epochs == 0 || sp.trials == 0 {
            return bad("speed", "train_epochs and trials must be positive");
        }
        sp.scripted.validate().map_err(|problem| ConfigError::Invalid {
            field: "speed.scripted".into(),
            problem,
        })?;
        self.ablate
            .validate()
            .map_err(|(field, problem)| ConfigError::Invalid { field, problem })?;
        self.safe
            .validate()
            .map_err(|(field, problem)| ConfigError::Invalid { field, problem })?;
        self.wheeled
            .validate()
            .map_err(|(field, problem)| ConfigError::Invalid { field, problem })?;
        if self.safe.encoder.patch_cells < 7
            || self.safe.encoder.conv1_channels == 0
            || self.safe.encoder.conv2_channels == 0
            || !positive(self.safe.encoder.cell_size)
        {
            return bad(
                "safe.encoder",
                "needs patches of at least 7 cells, positive channel counts and cell size",
            );
        }
        // The track must close (the jitter's draws), before its map size can be estimated.
        let line = d.track.centreline().map_err(|e| prefixed("deploy.track", e))?;
        let (need, field) = self.memory_estimate(&line);
        let have = machine_memory();
        if need > 0.8 * have {
            return bad(
                field,
                &format!(
                    "the run would need about {:.1} GiB, more than 80 % of this machine's {:.1} GiB",
                    need / GIB,
                    have / GIB
                ),
            );
        }
        Ok(())
    }

    /// Bytes the largest allocations of a run need, estimated, and the field that drives the
    /// largest one: the controllers' sample buffers (K × T × rollout state, action, noise and
    /// cost), the PENN's batched inference (K × B × widest layer, twice), its weights, the maps
    /// (field and race track, one f32 per cell), the episodes (one sample per control step)
    /// and the scripted driving set.
    pub fn memory_estimate(&self, track: &vehicle_sim::world::Centreline) -> (f64, &'static str) {
        let t = &self.controller.table;
        // The controller with the most samples drives the sample buffers.
        let (k, k_field) = [
            (self.explore.samples, "explore.samples"),
            (self.deploy.samples, "deploy.samples"),
            (self.safe.samples, "safe.samples"),
        ]
        .into_iter()
        .max_by_key(|(k, _)| *k)
        .map_or((0.0, "explore.samples"), |(k, f)| (k as f64, f));
        let horizon = t.mppi_horizon.max(t.smppi_horizon) as f64;
        let widest = self.penn.hidden.iter().copied().max().unwrap_or(0) as f64;
        let inputs = self.penn.history as f64 * self.penn.pair_dim() as f64;
        let members = self.penn.members as f64;
        let mut layer_in = inputs;
        let mut weights = 0.0;
        for &h in &self.penn.hidden {
            weights += members * (layer_in + 1.0) * h as f64;
            layer_in = h as f64;
        }
        weights += members * (layer_in + 1.0) * 2.0 * self.penn.state_dim as f64;
        let f32b = 4.0;
        let steps_per_s = 1.0 / t.dt as f64;
        let sample_bytes = 200.0;
        let field_cells = (self.explore.field.size / self.explore.field.map_cell).powi(2);
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for &(x, y) in &track.points {
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        let pad = 2.0 * self.deploy.track.width;
        let cell = self.deploy.track.map_cell;
        let track_cells = ((x1 - x0 + pad) / cell) * ((y1 - y0 + pad) / cell);
        let patch = (self.safe.encoder.patch_cells as f64).powi(2);
        let course = &self.safe.course;
        let (cx0, cy0, cx1, cy1) = course.extent();
        let course_cells = ((cx1 - cx0) / course.grid_cell + 1.0) * ((cy1 - cy0) / course.grid_cell + 1.0);
        // The batched inference and the patches grow with K × B: each named by the factor further
        // beyond the paper's.
        let paper = ExperimentConfig::paper();
        let beyond = |n: f64, paper_n: usize| n / paper_n as f64 >= members / paper.penn.members as f64;
        let inference_field = if beyond(k, paper.explore.samples) {
            k_field
        } else {
            "penn.members"
        };
        let patches_field = if beyond(self.safe.samples as f64, paper.safe.samples) {
            "safe.samples"
        } else {
            "penn.members"
        };
        let parts = [
            (k * horizon * 16.0 * f32b, k_field),
            (
                self.safe.samples as f64 * patch * (1.0 + members) * f32b * 2.0,
                patches_field,
            ),
            (course_cells * 8.0 * 2.0, "safe.course.grid_cell"),
            (
                k * members * widest * 2.0 * f32b + k * inputs * f32b,
                inference_field,
            ),
            (weights * f32b * 4.0, "penn.hidden"),
            (field_cells * f32b, "explore.field.map_cell"),
            (track_cells * f32b, "deploy.track.map_cell"),
            (
                self.explore.episode_seconds * steps_per_s * sample_bytes,
                "explore.episode_seconds",
            ),
            (
                self.speed.scripted.minutes * 60.0 * steps_per_s * sample_bytes,
                "speed.scripted.minutes",
            ),
        ];
        let total = parts.iter().map(|p| p.0).sum::<f64>();
        let field = parts
            .iter()
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map_or("controller", |p| p.1);
        (if total.is_finite() { total } else { f64::MAX }, field)
    }
}

impl ControllerConfig {
    /// Checks the controllers' settings and Table I (`penn_dt`: the model's step, which must
    /// be the control period; `vehicle`: the preset, which must exist).
    fn validate(&self, penn_dt: f64, vehicle: &str) -> Result<(), ConfigError> {
        let bad = ConfigError::invalid;
        let params = vehicle_sim::VehicleParams::preset(vehicle).map_err(|e| ConfigError::Invalid {
            field: "vehicle".into(),
            problem: super::clip_quoted(&e.to_string()),
        })?;
        let t = &self.table;
        // The control period holds whole periods of the vehicle's speed loop (10 ms in every
        // preset); compared in whole milliseconds.
        let loop_ms = whole_ms(params.speed_control.period).filter(|ms| *ms > 0);
        let Some(period_ms) = whole_ms(t.dt as f64)
            .zip(loop_ms)
            .filter(|(ms, l)| ms >= l && ms % l == 0)
            .map(|(ms, _)| ms)
        else {
            return bad(
                "controller.table.dt",
                &format!(
                    "must be a positive whole multiple of the vehicle's {} s speed-loop period (0.01, 0.1, 0.3, … for 10 ms)",
                    params.speed_control.period
                ),
            );
        };
        if whole_ms(penn_dt) != Some(period_ms) {
            return bad("penn.dt", "must equal controller.table.dt (the control period)");
        }
        if t.mppi_horizon == 0 || t.smppi_horizon == 0 {
            return bad("controller.table", "horizons must be positive");
        }
        if !positive(t.temperature as f64) {
            return bad("controller.table.temperature", "must be positive");
        }
        if !t
            .mppi_variance
            .iter()
            .chain(&t.smppi_variance)
            .all(|&v| positive(v as f64))
        {
            return bad("controller.table", "sampling variances must be positive");
        }
        if !t.smoothing.iter().all(|&w| non_negative(w as f64)) {
            return bad("controller.table.smoothing", "weights must be ≥ 0");
        }
        let c = self;
        let s = &params.steering;
        if !(positive(s.max_angle * s.ratio) && positive(s.max_rate * s.ratio)) {
            return bad("vehicle", "the preset's steering lock and rate must be positive");
        }
        if !(non_negative(c.speed_range[0] as f64)
            && positive(c.speed_range[1] as f64)
            && c.speed_range[1] > c.speed_range[0])
        {
            return bad("controller.speed_range", "needs 0 ≤ min < max, both finite");
        }
        if !positive(c.speed_rate_limit as f64) {
            return bad("controller.speed_rate_limit", "must be positive");
        }
        if !positive(c.steer_rate_limit as f64) {
            return bad("controller.steer_rate_limit", "must be positive");
        }
        if !positive(c.smppi_integration_step as f64) {
            return bad("controller.smppi_integration_step", "must be positive");
        }
        if !positive(c.smppi_temperature as f64) {
            return bad("controller.smppi_temperature", "must be positive");
        }
        if !non_negative(c.mppi_cross_term as f64) {
            return bad("controller.mppi_cross_term", "must be ≥ 0");
        }
        if !non_negative(c.smppi_cross_term as f64) {
            return bad("controller.smppi_cross_term", "must be ≥ 0");
        }
        Ok(())
    }
}

impl ExploreConfig {
    /// Checks the exploration's settings.
    fn validate(&self) -> Result<(), ConfigError> {
        let bad = ConfigError::invalid;
        if self.iterations == 0 {
            return bad("explore.iterations", "must be at least 1");
        }
        if !(self.episode_seconds.is_finite() && self.episode_seconds >= 1.0) {
            return bad("explore.episode_seconds", "must be at least 1 s");
        }
        if self.samples == 0 {
            return bad("explore.samples", "must be at least 1");
        }
        if !positive(self.target_speed as f64) {
            return bad("explore.target_speed", "must be positive");
        }
        let f = &self.field;
        if !(f.size.is_finite() && f.size > 10.0) {
            return bad("explore.field.size", "must be more than 10 m");
        }
        if !positive(f.map_cell) {
            return bad("explore.field.map_cell", "must be positive");
        }
        if !(positive(f.mu) && f.mu <= 3.0) {
            return bad("explore.field.mu", "must be positive and at most 3");
        }
        if !(non_negative(f.margin) && non_negative(f.ramp) && 2.0 * (f.margin + f.ramp) < f.size) {
            return bad(
                "explore.field.margin",
                "margin and ramp must be ≥ 0 and leave free ground inside the field",
            );
        }
        // 100 in each component's units: far beyond any sensor, short of numbers that overflow.
        if let Some(p) = self.noise.problem(100.0) {
            return bad("explore.noise", &p);
        }
        if self.coverage_iterations.contains(&0) {
            return bad("explore.coverage_iterations", "iterations are counted from 1");
        }
        // One panel of the coverage figure each.
        if self.coverage_iterations.len() > 16 {
            return bad(
                "explore.coverage_iterations",
                &format!(
                    "at most 16 iterations (one figure panel each), got {}",
                    self.coverage_iterations.len()
                ),
            );
        }
        Ok(())
    }
}

impl DeployConfig {
    /// Checks the deployment's settings.
    fn validate(&self) -> Result<(), ConfigError> {
        let bad = ConfigError::invalid;
        if self.every == 0 || self.samples == 0 || self.bin_iterations == 0 {
            return bad("deploy", "every, samples and bin_iterations must be positive");
        }
        if !positive(self.target_speed as f64) {
            return bad("deploy.target_speed", "must be positive");
        }
        if !non_negative(self.speed_weight as f64) {
            return bad("deploy.speed_weight", "must be ≥ 0");
        }
        if !(self.time_limit_factor.is_finite() && self.time_limit_factor >= 1.0) {
            return bad("deploy.time_limit_factor", "must be at least 1");
        }
        self.track.validate().map_err(|e| prefixed("deploy.track", e))?;
        Ok(())
    }
}

/// `x` finite and > 0 (false for NaN and ∞).
pub(crate) fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

/// `x` finite and ≥ 0.
pub(crate) fn non_negative(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

/// A duration in whole milliseconds, if it is one (to 1 µs: f32 periods such as 0.3 are not
/// exact multiples of 0.01 in binary, but are 300 ms to well within that).
fn whole_ms(seconds: f64) -> Option<u64> {
    let ms = seconds * 1000.0;
    (ms.is_finite() && ms >= 0.5 && (ms - ms.round()).abs() < 1e-3 && ms < 1e9).then(|| ms.round() as u64)
}

pub(crate) const GIB: f64 = 1024.0 * 1024.0 * 1024.0;

/// This machine's memory in bytes (`MemTotal` of `/proc/meminfo`; 16 GiB where that cannot be
/// read).
fn machine_memory() -> f64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|m| {
            m.lines()
                .find_map(|l| l.strip_prefix("MemTotal:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        })
        .map_or(16.0 * GIB, |kib| kib * 1024.0)
}

/// A simulator settings error as a config error under `prefix`.
pub(super) fn prefixed(prefix: &str, e: vehicle_sim::SimError) -> ConfigError {
    match e {
        vehicle_sim::SimError::InvalidWorld { field, problem } => ConfigError::Invalid {
            field: format!("{prefix}.{field}"),
            problem,
        },
        other => ConfigError::Invalid {
            field: prefix.into(),
            problem: other.to_string(),
        },
    }
}
