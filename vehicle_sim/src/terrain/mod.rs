//! Terrain: heights, normals and friction, as a sum of layers — an analytic base (plane,
//! smooth bumps, fractal noise) plus optional rasters (`f32` height grids).
//!
//! Normals come from *continuous* gradients: the grid interpolates node gradients (central
//! differences) bilinearly, so the contact normal has no jumps at cell edges (the raw bilinear
//! gradient does), and the analytic layers differentiate exactly.
//!
//! Everything is a closed enum of layer kinds — no dynamic dispatch in the physics loop.

mod grid;

pub use grid::{GridGeometry, HeightGrid};
use serde::{Deserialize, Serialize};

/// A smooth bump: height `h·cos²(π r / 2R)` for r < R (C¹ at its rim), centred at (x, y).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bump {
    /// Centre x [m].
    pub x: f64,
    /// Centre y [m].
    pub y: f64,
    /// Radius R [m].
    pub radius: f64,
    /// Peak height h [m] (negative for a dip).
    pub height: f64,
    /// Stretch along x: the bump is an ellipse with semi-axes R·stretch (x) and R (y), so a
    /// long, transverse ridge is a large stretch of a narrow bump.
    pub stretch: f64,
}

impl Bump {
    #[inline]
    fn eval(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let dx = (x - self.x) / self.stretch;
        let dy = y - self.y;
        let r2 = dx * dx + dy * dy;
        let rr = self.radius * self.radius;
        if r2 >= rr {
            return (0.0, 0.0, 0.0);
        }
        let r = r2.sqrt();
        let arg = std::f64::consts::FRAC_PI_2 * r / self.radius;
        let (s, c) = arg.sin_cos();
        let h = self.height * c * c;
        if r < 1e-12 {
            return (h, 0.0, 0.0);
        }
        // dh/dr = −h₀·2 c s · π/(2R)
        let dhdr = -self.height * 2.0 * c * s * std::f64::consts::FRAC_PI_2 / self.radius;
        (h, dhdr * dx / r / self.stretch, dhdr * dy / r)
    }
}

/// A plane wave `a·sin(k_x x + k_y y + φ)`: sums of them make smooth random undulation with
/// exact gradients.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Wave {
    /// Amplitude a [m].
    pub amplitude: f64,
    /// Wave vector x component [rad/m].
    pub kx: f64,
    /// Wave vector y component [rad/m].
    pub ky: f64,
    /// Phase φ [rad].
    pub phase: f64,
}

/// One summand of a [`Terrain`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Layer {
    /// A plane z = z₀ + s_x·x + s_y·y.
    Plane {
        /// Height at the origin [m].
        z0: f64,
        /// Slope along x (rise per metre).
        slope_x: f64,
        /// Slope along y.
        slope_y: f64,
    },
    /// Smooth bumps (analytic, exact gradients).
    Bumps(Vec<Bump>),
    /// Smooth undulation: a sum of plane waves.
    Waves(Vec<Wave>),
    /// A height raster.
    Grid(HeightGrid),
}

/// A terrain: the sum of its layers, a friction coefficient, and the region it is defined on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Terrain {
    /// The summed layers.
    pub layers: Vec<Layer>,
    /// Road friction coefficient μ (the paper: 0.7 everywhere).
    pub mu: f64,
}

impl Terrain {
    /// Flat ground at height 0 with friction μ.
    pub fn flat(mu: f64) -> Self {
        Terrain {
            layers: vec![Layer::Plane {
                z0: 0.0,
                slope_x: 0.0,
                slope_y: 0.0,
            }],
            mu,
        }
    }

    /// Whether the terrain is a single plane (the one-point contact is then exact).
    pub fn is_planar(&self) -> bool {
        self.layers.iter().all(|l| matches!(l, Layer::Plane { .. }))
    }

    /// Height [m] at (x, y).
    #[inline]
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let mut h = 0.0;
        for l in &self.layers {
            h += match l {
                Layer::Plane { z0, slope_x, slope_y } => z0 + slope_x * x + slope_y * y,
                Layer::Bumps(b) => b.iter().map(|b| b.eval(x, y).0).sum(),
                Layer::Waves(w) => w
                    .iter()
                    .map(|w| w.amplitude * (w.kx * x + w.ky * y + w.phase).sin())
                    .sum(),
                Layer::Grid(g) => g.height(x, y),
            };
        }
        h
    }

    /// Height and its continuous gradient (h, ∂h/∂x, ∂h/∂y) at (x, y).
    #[inline]
    pub fn height_grad(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (mut h, mut gx, mut gy) = (0.0, 0.0, 0.0);
        for l in &self.layers {
            let (a, b, c) = match l {
                Layer::Plane { z0, slope_x, slope_y } => (z0 + slope_x * x + slope_y * y, *slope_x, *slope_y),
                Layer::Bumps(bs) => bs.iter().fold((0.0, 0.0, 0.0), |acc, b| {
                    let v = b.eval(x, y);
                    (acc.0 + v.0, acc.1 + v.1, acc.2 + v.2)
                }),
                Layer::Waves(ws) => ws.iter().fold((0.0, 0.0, 0.0), |acc, w| {
                    let (s, c) = (w.kx * x + w.ky * y + w.phase).sin_cos();
                    (
                        acc.0 + w.amplitude * s,
                        acc.1 + w.amplitude * c * w.kx,
                        acc.2 + w.amplitude * c * w.ky,
                    )
                }),
                Layer::Grid(g) => g.height_grad(x, y),
            };
            h += a;
            gx += b;
            gy += c;
        }
        (h, gx, gy)
    }

    /// Friction coefficient at (x, y).
    #[inline]
    pub fn mu(&self, _x: f64, _y: f64) -> f64 {
        self.mu
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bump_gradient_matches_finite_differences() {
        let t = Terrain {
            layers: vec![
                Layer::Plane {
                    z0: 0.1,
                    slope_x: 0.05,
                    slope_y: -0.02,
                },
                Layer::Bumps(vec![Bump {
                    x: 1.0,
                    y: 2.0,
                    radius: 1.5,
                    height: 0.3,
                    stretch: 2.0,
                }]),
                Layer::Waves(vec![Wave {
                    amplitude: 0.02,
                    kx: 1.3,
                    ky: -0.4,
                    phase: 0.3,
                }]),
            ],
            mu: 0.7,
        };
        let h = 1e-6;
        for &(x, y) in &[(1.3, 2.2), (0.0, 1.5), (2.9, 2.4), (1.0, 2.0)] {
            let (_, gx, gy) = t.height_grad(x, y);
            let nx = (t.height(x + h, y) - t.height(x - h, y)) / (2.0 * h);
            let ny = (t.height(x, y + h) - t.height(x, y - h)) / (2.0 * h);
            assert!((gx - nx).abs() < 1e-6 && (gy - ny).abs() < 1e-6, "({x}, {y})");
        }
        assert!(
            (t.height(1.0, 2.0) - (0.1 + 0.05 - 0.04 + 0.3 + 0.02 * (1.3f64 - 0.8 + 0.3).sin())).abs()
                < 1e-12
        );
    }
}
