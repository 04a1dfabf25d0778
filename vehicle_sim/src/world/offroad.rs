//! The off-road course of Q3: a corridor with smooth undulation, large bumps, randomly patterned
//! rough patches, and trees, bushes and wooden pillars (in M). The paper's course (after SCATE)
//! is not published; this generator follows its description, seeded, every size a config value.
//! The whole surface is rasterized into one height grid (O(1) bilinear lookups in the contact
//! loop, however many bumps there are).

use super::{OccupancyMap, Pose2, Region, World};
use crate::obstacles::{Cylinder, ObstacleKind, Obstacles};
use crate::terrain::{Bump, HeightGrid, Layer, Terrain, Wave};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Off-road course settings (lengths in metres at full scale; `scale` multiplies all of them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OffroadConfig {
    /// Corridor length along x. Default 150.
    pub length: f64,
    /// Corridor width along y. Default 30.
    pub width: f64,
    /// Height-grid spacing (≈ R/8 of the Defender's tyre). Default 0.05.
    pub grid_cell: f64,
    /// Undulation amplitude range.
    pub undulation: (f64, f64),
    /// Number of large bumps.
    pub bumps: usize,
    /// Bump height range.
    pub bump_height: (f64, f64),
    /// Bump radius range.
    pub bump_radius: (f64, f64),
    /// Number of rough patches.
    pub rough_patches: usize,
    /// Rough-patch amplitude range.
    pub rough_amplitude: (f64, f64),
    /// Trees, bushes, pillars.
    pub obstacles: (usize, usize, usize),
    /// Road friction.
    pub mu: f64,
    /// Length scale (0.2 for the 1:5 robot).
    pub scale: f64,
    /// Cell of the map M.
    pub map_cell: f64,
    /// Margin at the corridor edge in M (≈ half the vehicle width).
    pub margin: f64,
    /// Inflation of the obstacles in M (M is read at the centre of gravity): half the
    /// Defender's width (0.9 m) plus room for its corners to swing past while it steers round
    /// — 1.6 m; with 0.9 m the body's front corners clip trunks the centre of gravity clears.
    pub obstacle_margin: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for OffroadConfig {
    fn default() -> Self {
        OffroadConfig {
            length: 150.0,
            width: 30.0,
            grid_cell: 0.05,
            undulation: (0.05, 0.15),
            bumps: 24,
            bump_height: (0.3, 0.8),
            bump_radius: (1.5, 4.0),
            rough_patches: 8,
            rough_amplitude: (0.02, 0.1),
            obstacles: (25, 15, 12),
            mu: 0.7,
            scale: 1.0,
            map_cell: 0.25,
            margin: 0.9,
            obstacle_margin: 1.6,
            seed: 0,
        }
    }
}

impl OffroadConfig {
    /// The course for a 1:5 robot (the grid refined to ≤ 0.025 m, R/4 of its tyre).
    pub fn scaled(&self, factor: f64) -> Self {
        OffroadConfig {
            scale: self.scale * factor,
            grid_cell: (self.grid_cell * factor).min(0.025),
            map_cell: self.map_cell * factor,
            margin: self.margin * factor,
            obstacle_margin: self.obstacle_margin * factor,
            ..self.clone()
        }
    }

    /// The large bumps of the course (positions, radii, heights in metres at its scale), as
    /// [`OffroadConfig::build`] places them.
    pub fn bumps(&self) -> Vec<Bump> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        self.draw_relief(&mut rng).1
    }

    /// The course's first random draws: the undulation's waves, then the large bumps.
    fn draw_relief(&self, rng: &mut ChaCha8Rng) -> (Vec<Wave>, Vec<Bump>) {
        let s = self.scale;
        let (len, wid) = (self.length * s, self.width * s);
        let r = |rng: &mut ChaCha8Rng, (a, b): (f64, f64)| rng.random_range(a..=b);
        // Smooth undulation: waves of 2–10 m wavelength.
        let waves: Vec<Wave> = (0..6)
            .map(|_| {
                let lambda = r(rng, (2.0, 10.0)) * s;
                let dir = rng.random_range(0.0..std::f64::consts::TAU);
                Wave {
                    amplitude: r(rng, self.undulation) * s / 3.0,
                    kx: std::f64::consts::TAU / lambda * dir.cos(),
                    ky: std::f64::consts::TAU / lambda * dir.sin(),
                    phase: rng.random_range(0.0..std::f64::consts::TAU),
                }
            })
            .collect();
        // Large bumps away from the start.
        let bumps: Vec<Bump> = (0..self.bumps)
            .map(|_| Bump {
                x: rng.random_range(0.12 * len..0.97 * len),
                y: rng.random_range(-0.45 * wid..0.45 * wid),
                radius: r(rng, self.bump_radius) * s,
                height: r(rng, self.bump_height) * s,
                stretch: rng.random_range(0.7..1.6),
            })
            .collect();
        (waves, bumps)
    }

    /// Generates the course; the vehicle starts at the left end heading +x.
    pub fn build(&self) -> World {
        let s = self.scale;
        let (len, wid) = (self.length * s, self.width * s);
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let r = |rng: &mut ChaCha8Rng, (a, b): (f64, f64)| rng.random_range(a..=b);
        let (waves, bumps) = self.draw_relief(&mut rng);
        // Rough patches: small waves (0.1–0.3 m) inside rectangles, tapered to 0 at their edges.
        let patches: Vec<(f64, f64, f64, f64, f64, Vec<Wave>)> = (0..self.rough_patches)
            .map(|_| {
                let (pw, ph) = (rng.random_range(6.0..15.0) * s, rng.random_range(4.0..10.0) * s);
                let (cx, cy) = (
                    rng.random_range(0.1 * len..0.95 * len),
                    rng.random_range(-0.4 * wid..0.4 * wid),
                );
                let amp = r(&mut rng, self.rough_amplitude) * s;
                let w: Vec<Wave> = (0..8)
                    .map(|_| {
                        // Never shorter than three grid cells, so the raster resolves it.
                        let lambda = (rng.random_range(0.1..0.3) * s).max(3.0 * self.grid_cell);
                        let dir = rng.random_range(0.0..std::f64::consts::TAU);
                        Wave {
                            amplitude: amp / 4.0,
                            kx: std::f64::consts::TAU / lambda * dir.cos(),
                            ky: std::f64::consts::TAU / lambda * dir.sin(),
                            phase: rng.random_range(0.0..std::f64::consts::TAU),
                        }
                    })
                    .collect();
                (cx, cy, pw, ph, amp, w)
            })
            .collect();
        let analytic = Terrain {
            layers: vec![Layer::Waves(waves), Layer::Bumps(bumps)],
            mu: self.mu,
        };
        let margin = 5.0 * s;
        let (gx0, gy0) = (-margin, -0.5 * wid - margin);
        let cell = self.grid_cell;
        let nx = ((len + 2.0 * margin) / cell).ceil() as usize + 1;
        let ny = ((wid + 2.0 * margin) / cell).ceil() as usize + 1;
        let grid = HeightGrid::from_fn(gx0, gy0, cell, nx, ny, |x, y| {
            let mut h = analytic.height(x, y);
            for (cx, cy, pw, ph, _, w) in &patches {
                let (u, v) = ((x - cx) / (0.5 * pw), (y - cy) / (0.5 * ph));
                if u.abs() < 1.0 && v.abs() < 1.0 {
                    // cos² taper to 0 at the patch edges.
                    let taper = (std::f64::consts::FRAC_PI_2 * u).cos().powi(2)
                        * (std::f64::consts::FRAC_PI_2 * v).cos().powi(2);
                    h += taper
                        * w.iter()
                            .map(|w| w.amplitude * (w.kx * x + w.ky * y + w.phase).sin())
                            .sum::<f64>();
                }
            }
            h
        });
        let terrain = Terrain {
            layers: vec![Layer::Grid(grid)],
            mu: self.mu,
        };
        // Obstacles, kept off the start area.
        let (trees, bushes, pillars) = self.obstacles;
        let mut cylinders = Vec::new();
        for (count, kind, radius, height) in [
            (trees, ObstacleKind::Tree, (0.15, 0.4), (4.0, 8.0)),
            (bushes, ObstacleKind::Bush, (0.5, 1.5), (0.8, 1.5)),
            (pillars, ObstacleKind::Pillar, (0.1, 0.15), (1.0, 1.5)),
        ] {
            for _ in 0..count {
                cylinders.push(Cylinder {
                    x: rng.random_range(0.1 * len..0.98 * len),
                    y: rng.random_range(-0.48 * wid..0.48 * wid),
                    radius: r(&mut rng, radius) * s,
                    height: r(&mut rng, height) * s,
                    kind,
                });
            }
        }
        let obstacles = Obstacles::new(cylinders);
        let half = 0.5 * wid;
        let mut map = OccupancyMap::filled(
            -margin,
            -half - margin,
            len + margin,
            half + margin,
            self.map_cell,
            1.0,
        );
        for j in 0..map.grid.ny {
            for i in 0..map.grid.nx {
                let (x, y) = map.cell_centre(i, j);
                if x >= self.margin && x <= len - self.margin && y.abs() <= half - self.margin {
                    map.data[j * map.grid.nx + i] = 0.0;
                }
            }
        }
        for c in &obstacles.cylinders {
            map.stamp_disc(c.x, c.y, c.radius + self.obstacle_margin, 1.0);
        }
        let mut world = World {
            name: "offroad_course".into(),
            terrain,
            obstacles,
            region: Region::Rectangle {
                min: (0.0, -half),
                max: (len, half),
            },
            map,
            centreline: None,
            elevation: None,
            spawn: Pose2 {
                x: 3.0 * s,
                y: 0.0,
                yaw: 0.0,
            },
        };
        // The perception map of the paper: 0.1 m cells.
        world.build_elevation(-margin, -half - margin, len + margin, half + margin, 0.1);
        world
    }
}
