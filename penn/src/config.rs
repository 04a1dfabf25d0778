//! The PENN's architecture and the physical scales it falls back to before any data exist.

use crate::PennError;
use serde::{Deserialize, Serialize};

/// Architecture of a probabilistic ensemble network (Methods A and D of the paper).
///
/// The input of every member is the history of the last `history` (x, u) pairs, oldest first,
/// `history · (state_dim + action_dim)` values (20 for the paper), optionally followed by the
/// features of the elevation-map encoder; the output is the mean and (bounded) log-variance of
/// ẋ, `state_dim` each.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PennConfig {
    /// Number of ensemble members B. Paper: 5 ("for real-time implementation", as PETS).
    pub members: usize,
    /// Hidden layer widths. Paper: {40, 80, 120, 40}, ReLU after each.
    pub hidden: Vec<usize>,
    /// State dimension n. Paper: 3, x = (vx, vy, r).
    pub state_dim: usize,
    /// Action dimension m. Paper: 2, u = (δ, v_des).
    pub action_dim: usize,
    /// History length H of (x, u) pairs fed to the network. Paper: 4 (ablation in the appendix).
    pub history: usize,
    /// Control period Δt [s] between consecutive (x, u) pairs; targets are (x_{t+1} − x_t)/Δt.
    pub dt: f64,
    /// Optional elevation-map encoder (the terrain-aware model of Q3).
    pub map_encoder: Option<MapEncoderConfig>,
    /// The first layer: dense (the paper's MLP) or a recurrent cell of the same width run over
    /// the H history steps (the appendix's model ablation). Left out of files when dense.
    #[serde(default, skip_serializing_if = "FirstLayer::is_dense")]
    pub first_layer: FirstLayer,
    /// Initial upper bound of the log-variance (PETS: 0.5), in standardized output units.
    pub init_max_logvar: f32,
    /// Initial lower bound of the log-variance (PETS: −10).
    pub init_min_logvar: f32,
    /// Scales used to standardize inputs and targets before any data exist (the first
    /// exploration iteration drives an untrained model).
    pub fallback_scales: PhysicalScales,
    /// The fixed state scale s of the paper's space, one value per state component [its units]:
    /// the uncertainty measures and the appendix's RMSEs are taken over Δx̃ = ẋ·Δt/s
    /// ([`crate::ResidualSpace`]). Paper: (10 m/s, 5 m/s, 1 rad/s). Model files written before
    /// it existed read back with the paper's.
    #[serde(default = "paper_state_scale")]
    pub state_scale: Vec<f64>,
}

fn paper_state_scale() -> Vec<f64> {
    crate::space::PAPER_STATE_SCALE.to_vec()
}

/// What the first hidden layer is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum FirstLayer {
    /// Dense + ReLU over the whole window (the paper's MLP).
    #[default]
    Dense,
    /// A GRU cell of width `hidden[0]` run over the H (x, u) pairs, oldest first, from h₀ = 0;
    /// its last hidden state feeds the second layer ([`autodiff::Graph::gru_cell`]).
    Gru,
    /// The same with an LSTM cell, h₀ = c₀ = 0 ([`autodiff::Graph::lstm_cell`]).
    Lstm,
}

impl FirstLayer {
    /// Whether this is the dense layer.
    pub fn is_dense(&self) -> bool {
        *self == FirstLayer::Dense
    }

    /// Gates of the recurrent cell (0 for the dense layer).
    pub fn gates(&self) -> usize {
        match self {
            FirstLayer::Dense => 0,
            FirstLayer::Gru => 3,
            FirstLayer::Lstm => 4,
        }
    }

    /// Its name in tables: MLP, GRU, LSTM.
    pub fn name(&self) -> &'static str {
        match self {
            FirstLayer::Dense => "MLP",
            FirstLayer::Gru => "GRU",
            FirstLayer::Lstm => "LSTM",
        }
    }
}

/// The elevation-patch encoder of Q3: conv 1→c₁, kernel 3, stride 2, ReLU; conv c₁→c₂,
/// kernel 3, stride 2, ReLU; flatten; concatenated with the history features.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapEncoderConfig {
    /// Patch side in cells (square, robot-centred, heading-aligned). Default 32 at 0.1 m:
    /// 3.2 m × 3.2 m covers the Defender's four contact patches around its centre of gravity
    /// (wheelbase 2.79 m, track 1.49 m) with margin, which is what the next 0.1 s of dynamics
    /// depends on; a 64-cell patch would quadruple the encoder's cost for terrain the vehicle
    /// only reaches after the prediction step.
    pub patch_cells: usize,
    /// Cell size [m] of the patch (paper: 0.1 m).
    pub cell_size: f64,
    /// Channels of the first convolution (paper: 8).
    pub conv1_channels: usize,
    /// Channels of the second convolution (paper: 4).
    pub conv2_channels: usize,
}

impl Default for MapEncoderConfig {
    fn default() -> Self {
        MapEncoderConfig {
            patch_cells: 32,
            cell_size: 0.1,
            conv1_channels: 8,
            conv2_channels: 4,
        }
    }
}

impl MapEncoderConfig {
    /// Kernel size of both convolutions (paper: 3).
    pub const KERNEL: usize = 3;
    /// Stride of both convolutions (paper: 2).
    pub const STRIDE: usize = 2;

    /// Side of the first convolution's output, ⌊(P − 3)/2⌋ + 1 (no padding).
    pub fn conv1_side(&self) -> usize {
        (self.patch_cells - Self::KERNEL) / Self::STRIDE + 1
    }

    /// Side of the second convolution's output.
    pub fn conv2_side(&self) -> usize {
        (self.conv1_side() - Self::KERNEL) / Self::STRIDE + 1
    }

    /// Number of features the encoder adds to the MLP input: c₂ · side².
    pub fn features(&self) -> usize {
        self.conv2_channels * self.conv2_side() * self.conv2_side()
    }

    /// Cells per patch, P².
    pub fn patch_len(&self) -> usize {
        self.patch_cells * self.patch_cells
    }
}

/// Typical magnitudes of the physical quantities, used as standardization scales (with zero
/// means) until statistics from data replace them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicalScales {
    /// One scale per state component [its units], e.g. (10 m/s, 1 m/s, 0.5 rad/s).
    pub state: Vec<f64>,
    /// One scale per action component, e.g. (4 rad of steering-wheel angle, 10 m/s).
    pub action: Vec<f64>,
    /// One scale per component of ẋ, e.g. (3 m/s², 3 m/s², 1 rad/s²).
    pub state_rate: Vec<f64>,
}

impl PennConfig {
    /// The paper's network: B = 5, hidden {40, 80, 120, 40}, n = 3, m = 2, H = 4, Δt = 0.1 s,
    /// no map encoder.
    pub fn paper() -> Self {
        PennConfig {
            members: 5,
            hidden: vec![40, 80, 120, 40],
            state_dim: 3,
            action_dim: 2,
            history: 4,
            dt: 0.1,
            map_encoder: None,
            first_layer: FirstLayer::Dense,
            init_max_logvar: 0.5,
            init_min_logvar: -10.0,
            fallback_scales: PhysicalScales {
                state: vec![10.0, 1.0, 0.5],
                action: vec![4.0, 10.0],
                state_rate: vec![3.0, 3.0, 1.0],
            },
            state_scale: paper_state_scale(),
        }
    }

    /// The paper's terrain-aware network of Q3: [`PennConfig::paper`] plus the default encoder.
    pub fn paper_with_map() -> Self {
        PennConfig {
            map_encoder: Some(MapEncoderConfig::default()),
            ..Self::paper()
        }
    }

    /// Width of one (x, u) pair.
    pub fn pair_dim(&self) -> usize {
        self.layout().pair()
    }

    /// Number of history features, H · (n + m).
    pub fn history_dim(&self) -> usize {
        self.layout().window()
    }

    /// The layout of an input window (the one owner of the blocks' offsets).
    pub fn layout(&self) -> crate::InputLayout {
        crate::InputLayout {
            state_dim: self.state_dim,
            action_dim: self.action_dim,
            history: self.history,
        }
    }

    /// Width of the first MLP layer's input: history features plus the map encoder's features
    /// (appended inside the network, not in the window).
    pub fn mlp_input_dim(&self) -> usize {
        self.history_dim() + self.map_encoder.as_ref().map_or(0, |m| m.features())
    }

    /// Width of each member's output: mean and log-variance of ẋ.
    pub fn output_dim(&self) -> usize {
        2 * self.state_dim
    }

    /// Layer widths from input to output, e.g. [20, 40, 80, 120, 40, 6].
    pub fn layer_sizes(&self) -> Vec<usize> {
        let mut s = vec![self.mlp_input_dim()];
        s.extend(&self.hidden);
        s.push(self.output_dim());
        s
    }

    /// Multiply-adds of one member's network on one input (excluding the encoder): Σ in·out
    /// over the layers, and for a recurrent first layer its H steps of both gate products.
    pub fn mlp_macs(&self) -> usize {
        let s = self.layer_sizes();
        let rest: usize = s[1..].windows(2).map(|w| w[0] * w[1]).sum();
        let first = match self.first_layer {
            FirstLayer::Dense => s[0] * s[1],
            cell => self.history * (self.pair_dim() + s[1]) * cell.gates() * s[1],
        };
        first + rest
    }

    /// Checks every value.
    ///
    /// # Errors
    /// [`PennError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<(), PennError> {
        let bad = PennError::invalid;
        if self.members == 0 {
            return bad("members", "must be at least 1");
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden", "needs at least one layer and no zero width");
        }
        if self.state_dim == 0 {
            return bad("state_dim", "must be at least 1");
        }
        if self.history == 0 {
            return bad("history", "must be at least 1");
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return bad("dt", "must be a positive number of seconds");
        }
        if self.init_min_logvar.partial_cmp(&self.init_max_logvar) != Some(std::cmp::Ordering::Less) {
            return bad("init_min_logvar", "must be below init_max_logvar");
        }
        let s = &self.fallback_scales;
        if s.state.len() != self.state_dim
            || s.action.len() != self.action_dim
            || s.state_rate.len() != self.state_dim
        {
            return bad(
                "fallback_scales",
                "needs one scale per state, action and state-rate component",
            );
        }
        if s.state
            .iter()
            .chain(&s.action)
            .chain(&s.state_rate)
            .any(|&v| !(v.is_finite() && v > 0.0))
        {
            return bad("fallback_scales", "must all be positive");
        }
        if self.state_scale.len() != self.state_dim
            || !self.state_scale.iter().all(|&v| v.is_finite() && v > 0.0)
        {
            return bad("state_scale", "needs one positive scale per state component");
        }
        if !self.first_layer.is_dense() && self.map_encoder.is_some() {
            return bad("first_layer", "a recurrent first layer takes no map encoder");
        }
        if let Some(m) = &self.map_encoder {
            if m.patch_cells < 7 {
                return bad(
                    "map_encoder.patch_cells",
                    "must be at least 7 for two 3×3 stride-2 convolutions",
                );
            }
            if m.conv1_channels == 0 || m.conv2_channels == 0 {
                return bad("map_encoder", "channel counts must be positive");
            }
            if !(m.cell_size.is_finite() && m.cell_size > 0.0) {
                return bad("map_encoder.cell_size", "must be positive");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_sizes() {
        let c = PennConfig::paper();
        assert_eq!(c.layer_sizes(), vec![20, 40, 80, 120, 40, 6]);
        assert_eq!(c.mlp_macs(), 18_640);
        c.validate().unwrap();
        let m = PennConfig::paper_with_map();
        // 32 → 15 → 7 cells, 4 channels.
        assert_eq!(m.map_encoder.as_ref().unwrap().features(), 196);
        assert_eq!(m.mlp_input_dim(), 216);
    }

    #[test]
    fn bad_values_name_the_field() {
        let mut c = PennConfig::paper();
        c.members = 0;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("`members`"), "{e}");
        let mut c = PennConfig::paper();
        c.fallback_scales.action.pop();
        assert!(c.validate().unwrap_err().to_string().contains("fallback_scales"));
    }
}
