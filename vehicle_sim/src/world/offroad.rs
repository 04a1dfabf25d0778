//! The off-road course of Q3: a route through five scenarios (Fig. safe of the paper).
//!
//! The route is the paper's "track" off-road: an open centreline with edges, M = 1 beyond them
//! (less a margin) like the race track, so the Track cost of eq. (13) keeps every method on it.
//! It runs along +x: a straight lead-in, then five straight scenario stretches joined by
//! bends (straight by default, or S-bends that shift the route sideways), then a lead-out. The
//! route is a trail between the scenarios and widens into a clearing at each, so every method
//! enters a scenario on its centreline and chooses its way on the stretch. Each scenario is a named layout of
//! features placed relative to the start of its stretch (`along` the route, `offset` to its
//! left): smooth bumps, ridges across the whole width, patches of randomly patterned rough
//! terrain, and trees, bushes and wooden pillars (in M). The paper's course (after SCATE) is not
//! published; [`OffroadConfig::paper_scenarios`] follows the paper's description of its five
//! scenarios, every size a config value. Around everything: a smooth undulation and, beside the
//! route, seeded trees, bushes and pillars.
//!
//! The whole surface is rasterized into one height grid (O(1) bilinear lookups in the contact
//! loop, however many features there are).

use super::{Centreline, OccupancyMap, Pose2, Region, World};
use crate::obstacles::{Cylinder, ObstacleKind, Obstacles};
use crate::terrain::{Bump, HeightGrid, Layer, Terrain, Wave};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One element of a scenario, placed `along` metres into its stretch and `offset` metres left
/// of the centreline (full scale; the course's `scale` multiplies every length and height).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Feature {
    /// A smooth bump, height·cos²(π r / 2R), with semi-axes radius·stretch along the route and
    /// radius across it.
    Bump {
        /// Centre along the stretch [m].
        along: f64,
        /// Centre left of the centreline [m].
        offset: f64,
        /// Peak height [m].
        height: f64,
        /// Radius across the route [m].
        radius: f64,
        /// Semi-axis along the route over the radius.
        stretch: f64,
    },
    /// A ridge across the whole width: a bump `length` metres long (from foot to foot) along the
    /// route, flat across it (it falls by less than 10 % at the route's edges).
    Ridge {
        /// Crest along the stretch [m].
        along: f64,
        /// Crest height [m].
        height: f64,
        /// Foot-to-foot length along the route [m].
        length: f64,
    },
    /// A rectangle of randomly patterned rough terrain: eight short waves (0.1–0.3 m wavelength,
    /// never shorter than three grid cells) summed, each of amplitude/4, tapered by cos² to 0
    /// at the rectangle's edges.
    Rough {
        /// Centre along the stretch [m].
        along: f64,
        /// Centre left of the centreline [m].
        offset: f64,
        /// Extent along the route [m].
        length: f64,
        /// Extent across the route [m].
        width: f64,
        /// Amplitude [m].
        amplitude: f64,
    },
    /// A tree, bush or wooden pillar (a terminal collision; in M).
    Obstacle {
        /// What it is.
        kind: ObstacleKind,
        /// Centre along the stretch [m].
        along: f64,
        /// Centre left of the centreline [m].
        offset: f64,
        /// Radius [m].
        radius: f64,
        /// Height [m].
        height: f64,
    },
}

/// A named layout of features on one straight stretch of the route.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name for reports and figures (e.g. `#1 large bump`).
    pub name: String,
    /// The features.
    pub features: Vec<Feature>,
}

impl Scenario {
    /// What is wrong with its features, if anything: every size positive and finite, every
    /// feature inside a stretch of `stretch` metres.
    pub fn problem(&self, stretch: f64) -> Option<String> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let fin = |x: f64| x.is_finite();
        for f in &self.features {
            let (along, ok) = match *f {
                Feature::Bump {
                    along,
                    offset,
                    height,
                    radius,
                    stretch,
                } => (along, fin(offset) && pos(height) && pos(radius) && pos(stretch)),
                Feature::Ridge {
                    along,
                    height,
                    length,
                } => (along, pos(height) && pos(length)),
                Feature::Rough {
                    along,
                    offset,
                    length,
                    width,
                    amplitude,
                } => (along, fin(offset) && pos(length) && pos(width) && pos(amplitude)),
                Feature::Obstacle {
                    along,
                    offset,
                    radius,
                    height,
                    ..
                } => (along, fin(offset) && pos(radius) && pos(height)),
            };
            if !ok {
                return Some(format!("{f:?}: sizes must be positive and finite"));
            }
            if !(along.is_finite() && (0.0..=stretch).contains(&along)) {
                return Some(format!("{f:?}: `along` must lie in [0, stretch = {}]", stretch));
            }
        }
        None
    }
}

/// The terrain classes of the course, from the features that shape the ground.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerrainClass {
    /// Only the undulation.
    Flat,
    /// Inside a rough patch.
    Rough,
    /// On a bump or ridge lower than the course's `large_bump`.
    ModerateBump,
    /// On a bump or ridge at least `large_bump` high.
    LargeBump,
}

impl TerrainClass {
    /// Every class, in the order of the reports.
    pub const ALL: [TerrainClass; 4] = [
        TerrainClass::Flat,
        TerrainClass::Rough,
        TerrainClass::ModerateBump,
        TerrainClass::LargeBump,
    ];

    /// Name in reports.
    pub fn name(self) -> &'static str {
        match self {
            TerrainClass::Flat => "flat",
            TerrainClass::Rough => "rough",
            TerrainClass::ModerateBump => "moderate bump",
            TerrainClass::LargeBump => "large bump",
        }
    }
}

/// A feature that shapes the ground, placed in the world (metres at the course's scale).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlacedRelief {
    /// Index of its scenario.
    pub scenario: usize,
    /// Its class.
    pub class: TerrainClass,
    /// Peak height (rough patches: their amplitude) [m].
    pub height: f64,
    /// The bump of a bump or ridge (None for a rough patch).
    pub bump: Option<Bump>,
    /// The rectangle of a rough patch: centre (x, y) and half extents (x, y) [m].
    pub rectangle: Option<[f64; 4]>,
}

impl PlacedRelief {
    /// Whether (x, y) lies on it: inside a rough patch, or within half its radius of a bump's
    /// top (in the bump's own elliptic distance: its upper three quarters in height).
    pub fn covers(&self, x: f64, y: f64) -> bool {
        if let Some(b) = &self.bump {
            let dx = (x - b.x) / (b.radius * b.stretch);
            let dy = (y - b.y) / b.radius;
            return dx * dx + dy * dy < 0.25;
        }
        if let Some([cx, cy, hx, hy]) = self.rectangle {
            return (x - cx).abs() < hx && (y - cy).abs() < hy;
        }
        false
    }
}

/// Off-road course settings (lengths in metres at full scale; `scale` multiplies all of them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OffroadConfig {
    /// Route width along the scenarios' stretches [m]. Default 16: the race track's margin of
    /// 1.5 m on each side leaves the centre of gravity 13 m, so a 6 m wide bump on the
    /// centreline has 3.5 m of flat ground beside it.
    pub width: f64,
    /// Route width everywhere else — lead-in, bends, lead-out [m]. Default 6 (a band of
    /// ±1.5 m for the centre of gravity): every method enters a scenario near its centreline,
    /// heading along it, and the way round a bump is a choice made on the stretch. With 16 m
    /// throughout and ±3 m S-bends, a straight line ran through every stretch 3.5–6.5 m left of
    /// the first one's centreline, and the uncertainty-blind controller drove it past #3's and
    /// #5's large bumps in 10 of 10 trials.
    pub trail_width: f64,
    /// Length over which the route widens from `trail_width` to `width` at the start of each
    /// stretch [m]. Default 4: the trail ends 6–7 m before the large bumps of #1, #3 and #5.
    /// With the widening 6 m before the stretch, the controllers' headings wandered by ±0.1 rad
    /// over the 17 m to #3's bump and met it up to 3.6 m off its centreline. After a stretch
    /// the route narrows back over `bend_length − approach` (16 m: 17° of edge), gently enough
    /// for a method that left a stretch at its edge to merge; with 6 m there (40°) 2 of 5
    /// uncertainty-blind trials left the route.
    pub taper: f64,
    /// Straight before the first scenario [m].
    pub lead_in: f64,
    /// Length of each scenario's straight stretch [m].
    pub stretch: f64,
    /// Length of the route between two stretches [m]: an S-bend, then `approach` metres
    /// straight. Default 26.
    pub bend_length: f64,
    /// The straight end of each bend, in line with the next stretch [m]. Default 10: with
    /// S-bends, a method leaves the bend on the trail near its centreline and heading along it
    /// (uncertainty-blind trials on a 6 m trail: within ±0.8 m); without it the controllers
    /// left each bend on its inner edge, still turning, and met #3 3.4 m off its centreline.
    pub approach: f64,
    /// Sideways shift of each S-bend [m], alternately left and right, a cosine over
    /// `bend_length − approach` (3 m over 16 m: at most 16°, a smallest radius of 17 m). Default
    /// 0, a straight route: with 3 m, the trail's edge on the outside of the shift closed in at
    /// 25° while the route narrowed, and 2 of 3 uncertainty-blind trials over the flattened
    /// course overshot the trail entering #5 and left the route.
    pub bend_shift: f64,
    /// Straight after the last scenario [m]. Default 36: longer than the controller's horizon
    /// reaches at 30 km/h (35 steps of 0.1 s, 29 m), so with the trials' goal 6 m into it the
    /// route's closed end never shows in a rollout before the goal (with a 12 m lead-out the
    /// controllers braked from 8 to 2 m/s on the last 20 m).
    pub lead_out: f64,
    /// The scenarios, in driving order.
    pub scenarios: Vec<Scenario>,
    /// Height-grid spacing (≈ R/8 of the Defender's tyre). Default 0.05.
    pub grid_cell: f64,
    /// Undulation: six plane waves, each of an amplitude drawn from this range over 3 [m].
    pub undulation: (f64, f64),
    /// Wavelength range of the undulation's waves [m]. Default 10–30 m: gentle ground a
    /// Defender at 30 km/h crosses at under 1 Hz. With 2–10 m waves the "flat" ground between
    /// the scenarios alone shook it to 0.7–1.0 rad/s of roll and pitch rate, as much as the
    /// bumps.
    pub undulation_wavelength: (f64, f64),
    /// Trees, bushes and pillars placed at random beside the route (beyond its edges).
    pub roadside: (usize, usize, usize),
    /// Bumps and ridges at least this high [m] are large (the terrain classes).
    pub large_bump: f64,
    /// Road friction.
    pub mu: f64,
    /// Length scale (0.2 for the 1:5 robot).
    pub scale: f64,
    /// Cell of the map M (at scale, like the grid and the margins: [`OffroadConfig::scaled`]
    /// scales them).
    pub map_cell: f64,
    /// Margin inside the route's edges where M = 1 [m]: the race track's 1.5 m, the lateral
    /// half-extent of the Defender's footprint at 0.27 rad of heading off the route.
    pub margin: f64,
    /// Inflation of the obstacles in M (M is read at the centre of gravity): half the
    /// Defender's width (0.9 m) plus room for its corners to swing past while it steers round
    /// — 1.6 m; with 0.9 m the body's front corners clip trunks the centre of gravity clears.
    pub obstacle_margin: f64,
    /// Seed of the undulation, the rough patterns and the roadside obstacles.
    pub seed: u64,
}

impl Default for OffroadConfig {
    fn default() -> Self {
        OffroadConfig {
            width: 16.0,
            trail_width: 6.0,
            taper: 4.0,
            lead_in: 12.0,
            stretch: 20.0,
            bend_length: 26.0,
            approach: 10.0,
            bend_shift: 0.0,
            lead_out: 36.0,
            scenarios: Self::paper_scenarios(),
            grid_cell: 0.05,
            undulation: (0.05, 0.15),
            undulation_wavelength: (10.0, 30.0),
            roadside: (20, 12, 8),
            large_bump: 0.6,
            mu: 0.7,
            scale: 1.0,
            map_cell: 0.25,
            margin: 1.5,
            obstacle_margin: 1.6,
            seed: 0,
        }
    }
}

impl OffroadConfig {
    /// The five scenarios of the paper's Fig. safe, as its text describes them:
    ///
    /// 1. **large bump** — 0.8 m high, 6 m across, on the centreline, with 3.5 m of flat ground
    ///    for the centre of gravity on either side ("UN drives over the bumps at #1 and #5";
    ///    NP "has chosen moderate terrain rather than the high bumps").
    /// 2. **ridge** — 0.35 m high and 4 m long across the whole width: unavoidable ("the
    ///    inevitable bump at Scenario #2").
    /// 3. **largest bump** — 1.2 m high, 7 m across, on the centreline, with 0.35 m bumps on both
    ///    sides of it and before it: the way round crosses moderate terrain (NP "fails to
    ///    circumvent the largest bump at Scenario #3"; Hybrid "slows down before the bump and
    ///    takes a detour").
    /// 4. **rough patch** — 16 m × 10.5 m of rough terrain (0.3 m amplitude) from the right edge,
    ///    leaving 3 m of smooth ground on the left for the centre of gravity (Conservative "takes
    ///    the most secure trajectory … at Scenario #4").
    /// 5. **bump by obstacles** — a 0.9 m bump 0.5 m left of the centreline and a tree, a bush
    ///    and two pillars on the right: the smooth way between them is 1.8 m wide for the centre
    ///    of gravity (after M's inflation), the way left of the bump 3.2 m.
    pub fn paper_scenarios() -> Vec<Scenario> {
        let bump = |along: f64, offset: f64, height: f64, radius: f64| Feature::Bump {
            along,
            offset,
            height,
            radius,
            stretch: 1.0,
        };
        let obstacle = |kind, along, offset, radius, height| Feature::Obstacle {
            kind,
            along,
            offset,
            radius,
            height,
        };
        vec![
            Scenario {
                name: "#1 large bump".into(),
                features: vec![bump(10.0, 0.0, 0.8, 3.0)],
            },
            Scenario {
                name: "#2 ridge".into(),
                features: vec![Feature::Ridge {
                    along: 10.0,
                    height: 0.35,
                    length: 4.0,
                }],
            },
            Scenario {
                name: "#3 largest bump".into(),
                features: vec![
                    bump(11.0, 0.0, 1.2, 3.5),
                    bump(11.0, 5.0, 0.35, 1.8),
                    bump(11.0, -5.0, 0.35, 1.8),
                    bump(4.0, 3.0, 0.35, 1.6),
                    bump(4.0, -3.0, 0.35, 1.6),
                ],
            },
            Scenario {
                name: "#4 rough patch".into(),
                features: vec![Feature::Rough {
                    along: 10.0,
                    offset: -2.75,
                    length: 16.0,
                    width: 10.5,
                    amplitude: 0.3,
                }],
            },
            Scenario {
                name: "#5 bump by obstacles".into(),
                features: vec![
                    bump(10.0, 0.5, 0.9, 2.8),
                    obstacle(ObstacleKind::Tree, 8.0, -6.0, 0.3, 6.0),
                    obstacle(ObstacleKind::Bush, 13.0, -6.5, 0.8, 1.2),
                    obstacle(ObstacleKind::Pillar, 10.5, -5.8, 0.12, 1.2),
                    obstacle(ObstacleKind::Pillar, 5.5, -5.8, 0.12, 1.2),
                ],
            },
        ]
    }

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

    /// The same course with every bump, ridge and rough patch removed (obstacles, route and
    /// undulation kept): the gate runs' check that the controller can drive the route.
    pub fn flattened(&self) -> Self {
        let mut c = self.clone();
        for s in &mut c.scenarios {
            s.features.retain(|f| matches!(f, Feature::Obstacle { .. }));
        }
        c
    }

    /// Length of the route along x [m, at scale]: lead-in, stretches, bends, lead-out.
    pub fn length(&self) -> f64 {
        let n = self.scenarios.len() as f64;
        self.scale * (self.lead_in + self.lead_out + n * self.stretch + (n - 1.0).max(0.0) * self.bend_length)
    }

    /// Where stretch `i` starts: (x, y of the centreline) [m, at scale].
    pub fn stretch_start(&self, i: usize) -> (f64, f64) {
        let s = self.scale;
        let x = s * (self.lead_in + i as f64 * (self.stretch + self.bend_length));
        (x, self.centre_y(x))
    }

    /// The route's half width along it: `(arc length, half width)` knots [m, at scale], the
    /// trail's outside the stretches, the full width on them, linear over `taper` at the start of each
    /// and over the S-bend after it ([`Region::Route`]).
    pub fn half_widths(&self) -> Vec<(f64, f64)> {
        let s = self.scale;
        let (trail, full, taper) = (0.5 * self.trail_width * s, 0.5 * self.width * s, self.taper * s);
        let narrowing = (self.bend_length - self.approach) * s;
        let mut knots = vec![(0.0, trail)];
        for (s0, s1) in self.stretch_arcs() {
            knots.extend([
                (s0, trail),
                (s0 + taper, full),
                (s1, full),
                (s1 + narrowing, trail),
            ]);
        }
        knots.push((self.route().length, trail));
        // Keep the knots increasing where a short lead-in or bend makes tapers overlap.
        let mut out: Vec<(f64, f64)> = Vec::with_capacity(knots.len());
        for (a, h) in knots {
            match out.last_mut() {
                Some(last) if a <= last.0 => last.1 = last.1.max(h),
                _ => out.push((a, h)),
            }
        }
        out
    }

    /// Arc lengths along the route where each stretch starts and ends [m, at scale].
    pub fn stretch_arcs(&self) -> Vec<(f64, f64)> {
        let route = self.route();
        (0..self.scenarios.len())
            .map(|i| {
                let (x, y) = self.stretch_start(i);
                let s0 = route.project(x, y).0;
                (s0, s0 + self.stretch * self.scale)
            })
            .collect()
    }

    /// The centreline's y at x [m, at scale]: straight at 0 until the first bend, each bend a
    /// cosine shift of ±bend_shift, alternating (left first).
    pub fn centre_y(&self, x: f64) -> f64 {
        let s = self.scale;
        let mut y = 0.0;
        for k in 0..self.scenarios.len().saturating_sub(1) {
            let x0 = s * (self.lead_in + (k + 1) as f64 * self.stretch + k as f64 * self.bend_length);
            let shift = if k % 2 == 0 { 1.0 } else { -1.0 } * self.bend_shift * s;
            let u = ((x - x0) / ((self.bend_length - self.approach) * s)).clamp(0.0, 1.0);
            y += shift * 0.5 * (1.0 - (std::f64::consts::PI * u).cos());
        }
        y
    }

    /// The route's centreline, sampled every 0.25 m at full scale.
    pub fn route(&self) -> Centreline {
        let len = self.length();
        let step = 0.25 * self.scale;
        let n = (len / step).ceil() as usize;
        Centreline::open(
            (0..=n)
                .map(|i| {
                    let x = (i as f64 * step).min(len);
                    (x, self.centre_y(x))
                })
                .collect(),
        )
    }

    /// The scenarios' bumps, ridges and rough patches in the world, in scenario order.
    pub fn relief(&self) -> Vec<PlacedRelief> {
        let s = self.scale;
        let mut out = Vec::new();
        for (i, sc) in self.scenarios.iter().enumerate() {
            let (x0, y0) = self.stretch_start(i);
            for f in &sc.features {
                let class = |h: f64| {
                    if h >= self.large_bump {
                        TerrainClass::LargeBump
                    } else {
                        TerrainClass::ModerateBump
                    }
                };
                match *f {
                    Feature::Bump {
                        along,
                        offset,
                        height,
                        radius,
                        stretch,
                    } => out.push(PlacedRelief {
                        scenario: i,
                        class: class(height),
                        height: height * s,
                        bump: Some(Bump {
                            x: x0 + along * s,
                            y: y0 + offset * s,
                            radius: radius * s,
                            height: height * s,
                            stretch,
                        }),
                        rectangle: None,
                    }),
                    Feature::Ridge {
                        along,
                        height,
                        length,
                    } => {
                        // Across: a radius of three route widths falls by cos²(π/12) ≈ 0.93
                        // at the edges.
                        let across = 3.0 * self.width * s;
                        out.push(PlacedRelief {
                            scenario: i,
                            class: class(height),
                            height: height * s,
                            bump: Some(Bump {
                                x: x0 + along * s,
                                y: y0,
                                radius: across,
                                height: height * s,
                                stretch: 0.5 * length * s / across,
                            }),
                            rectangle: None,
                        })
                    }
                    Feature::Rough {
                        along,
                        offset,
                        length,
                        width,
                        amplitude,
                    } => out.push(PlacedRelief {
                        scenario: i,
                        class: TerrainClass::Rough,
                        height: amplitude * s,
                        bump: None,
                        rectangle: Some([x0 + along * s, y0 + offset * s, 0.5 * length * s, 0.5 * width * s]),
                    }),
                    Feature::Obstacle { .. } => {}
                }
            }
        }
        out
    }

    /// The terrain class at (x, y): the class of the relief that covers it (the highest when
    /// several do), flat when none does.
    pub fn class_at(&self, relief: &[PlacedRelief], x: f64, y: f64) -> TerrainClass {
        relief
            .iter()
            .filter(|r| r.covers(x, y))
            .map(|r| r.class)
            .max_by_key(|c| match c {
                TerrainClass::Flat => 0,
                TerrainClass::Rough => 1,
                TerrainClass::ModerateBump => 2,
                TerrainClass::LargeBump => 3,
            })
            .unwrap_or(TerrainClass::Flat)
    }

    /// The scenarios' obstacles in the world.
    fn scenario_obstacles(&self) -> Vec<Cylinder> {
        let s = self.scale;
        let mut out = Vec::new();
        for (i, sc) in self.scenarios.iter().enumerate() {
            let (x0, y0) = self.stretch_start(i);
            for f in &sc.features {
                if let Feature::Obstacle {
                    kind,
                    along,
                    offset,
                    radius,
                    height,
                } = *f
                {
                    out.push(Cylinder {
                        x: x0 + along * s,
                        y: y0 + offset * s,
                        radius: radius * s,
                        height: height * s,
                        kind,
                    });
                }
            }
        }
        out
    }

    /// The rectangle the course occupies: (x0, y0, x1, y1) [m, at scale], the route with its
    /// roadside band and 5 m (at scale) more.
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        let s = self.scale;
        let pad = 5.0 * s;
        let side = 0.5 * self.width * s + 8.0 * s + pad;
        let shifts = self.scenarios.len().saturating_sub(1).min(1) as f64 * self.bend_shift * s;
        (-pad, -side, self.length() + pad, shifts + side)
    }

    /// Generates the course; the vehicle starts on the centreline 3 m (at scale) from the
    /// route's start, heading +x.
    pub fn build(&self) -> World {
        let s = self.scale;
        // One stream per purpose, so the flattened course keeps the same undulation and roadside
        // obstacles: 0 the undulation, 1 the roadside, 2 + k the k-th rough patch.
        let stream = |k: u64| {
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
            rng.set_stream(k);
            rng
        };
        let mut rng = stream(0);
        let r = |rng: &mut ChaCha8Rng, (a, b): (f64, f64)| rng.random_range(a..=b);
        // Smooth undulation.
        let waves: Vec<Wave> = (0..6)
            .map(|_| {
                let lambda = r(&mut rng, self.undulation_wavelength) * s;
                let dir = rng.random_range(0.0..std::f64::consts::TAU);
                Wave {
                    amplitude: r(&mut rng, self.undulation) * s / 3.0,
                    kx: std::f64::consts::TAU / lambda * dir.cos(),
                    ky: std::f64::consts::TAU / lambda * dir.sin(),
                    phase: rng.random_range(0.0..std::f64::consts::TAU),
                }
            })
            .collect();
        let relief = self.relief();
        let bumps: Vec<Bump> = relief.iter().filter_map(|p| p.bump).collect();
        // Rough patches: each its own eight waves.
        let patches: Vec<([f64; 4], Vec<Wave>)> = relief
            .iter()
            .filter_map(|p| p.rectangle.map(|rect| (rect, p.height)))
            .enumerate()
            .map(|(k, (rect, amp))| {
                let mut rng = stream(2 + k as u64);
                let w = (0..8)
                    .map(|_| {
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
                (rect, w)
            })
            .collect();
        let analytic = Terrain {
            layers: vec![Layer::Waves(waves), Layer::Bumps(bumps)],
            mu: self.mu,
        };
        let (ex0, ey0, ex1, ey1) = self.extent();
        let cell = self.grid_cell;
        let nx = ((ex1 - ex0) / cell).ceil() as usize + 1;
        let ny = ((ey1 - ey0) / cell).ceil() as usize + 1;
        let grid = HeightGrid::from_fn(ex0, ey0, cell, nx, ny, |x, y| {
            let mut h = analytic.height(x, y);
            for ([cx, cy, hx, hy], w) in &patches {
                let (u, v) = ((x - cx) / hx, (y - cy) / hy);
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
        // Obstacles: the scenarios' own, then the roadside ones, 1–8 m (at scale) beyond the
        // route's edges on either side.
        let route = self.route();
        let half = 0.5 * self.width * s;
        let mut cylinders = self.scenario_obstacles();
        let mut rng = stream(1);
        let (trees, bushes, pillars) = self.roadside;
        for (count, kind, radius, height) in [
            (trees, ObstacleKind::Tree, (0.15, 0.4), (4.0, 8.0)),
            (bushes, ObstacleKind::Bush, (0.5, 1.5), (0.8, 1.5)),
            (pillars, ObstacleKind::Pillar, (0.1, 0.15), (1.0, 1.5)),
        ] {
            for _ in 0..count {
                let x = rng.random_range(0.0..self.length());
                let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let radius = r(&mut rng, radius) * s;
                let beyond = rng.random_range(1.0..8.0) * s + radius;
                cylinders.push(Cylinder {
                    x,
                    y: self.centre_y(x) + side * (half + beyond),
                    radius,
                    height: r(&mut rng, height) * s,
                    kind,
                });
            }
        }
        let obstacles = Obstacles::new(cylinders);
        // M: 1 everywhere but the band of (half width − margin) around the centreline, then the
        // obstacles inflated.
        let mut map = OccupancyMap::filled(ex0, ey0, ex1, ey1, self.map_cell, 1.0);
        let region = Region::Route {
            half_widths: self.half_widths(),
        };
        // Each cell against the band at its own arc length. The route runs along +x with
        // headings under 17°, so a cell's closest point lies on the segments within a half
        // width (+ 1 m) of its x.
        let reach = half + 1.0;
        for i in 0..map.grid.nx {
            let (x, _) = map.cell_centre(i, 0);
            let lo = route
                .points
                .partition_point(|p| p.0 < x - reach)
                .saturating_sub(1);
            let hi = route.points.partition_point(|p| p.0 <= x + reach);
            if hi <= lo + 1 {
                continue;
            }
            for j in 0..map.grid.ny {
                let (_, y) = map.cell_centre(i, j);
                let (at, d) = route.project_onto(x, y, lo..hi);
                if d.abs() <= region.half_width_at(at).unwrap_or(half) - self.margin {
                    map.data[j * map.grid.nx + i] = 0.0;
                }
            }
        }
        // The band's discs reach past the route's ends: M is 1 before its start and after its
        // end.
        for j in 0..map.grid.ny {
            for i in 0..map.grid.nx {
                let (x, _) = map.cell_centre(i, j);
                if x < self.margin || x > self.length() - self.margin {
                    map.data[j * map.grid.nx + i] = 1.0;
                }
            }
        }
        for c in &obstacles.cylinders {
            map.stamp_disc(c.x, c.y, c.radius + self.obstacle_margin, 1.0);
        }
        let (sx, sy, _) = route.pose_at(3.0 * s);
        let mut world = World {
            name: "offroad_course".into(),
            terrain,
            obstacles,
            region,
            map,
            centreline: Some(route),
            elevation: None,
            spawn: Pose2 {
                x: sx,
                y: sy,
                yaw: 0.0,
            },
        };
        // The perception map of the paper: 0.1 m cells.
        world.build_elevation(ex0, ey0, ex1, ey1, 0.1);
        world
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_route_is_a_trail_between_the_stretches_and_wide_on_them() {
        let c = OffroadConfig::default();
        let world = c.build();
        let route = world.centreline.as_ref().unwrap();
        let arcs = c.stretch_arcs();
        let (trail, full) = (0.5 * c.trail_width, 0.5 * c.width);
        // Knots: the trail, the stretch, the trail; linear in between.
        let hw = |s: f64| world.region.half_width_at(s).unwrap();
        let (s0, s1) = arcs[2];
        assert_eq!(hw(s0 + 10.0), full);
        assert_eq!(hw(s0), trail);
        assert!((hw(s0 + 0.5 * c.taper) - 0.5 * (trail + full)).abs() < 1e-12);
        assert!((hw(s1 + 0.5 * (c.bend_length - c.approach)) - 0.5 * (trail + full)).abs() < 0.05);
        assert_eq!(hw(arcs[3].0 - 1.0), trail);
        assert_eq!(hw(-5.0), trail);
        assert_eq!(hw(route.length + 5.0), trail);
        // The region and M follow it: at the middle of the bend after #3 and at #3's middle,
        // a point 0.3 m inside the edge is in the region and one 0.3 m outside is not; M is
        // free 0.3 m inside the band (edge − margin) and set 0.3 m outside it.
        for at in [s0 + 10.0, arcs[3].0 - 1.0, s0 + 0.5 * c.taper] {
            let (x, y, yaw) = route.pose_at(at);
            let (nx, ny) = (-yaw.sin(), yaw.cos());
            let h = hw(at);
            for side in [-1.0, 1.0] {
                let p = |d: f64| (x + side * d * nx, y + side * d * ny);
                let (ix, iy) = p(h - 0.3);
                let (ox, oy) = p(h + 0.3);
                assert!(
                    world.inside(ix, iy) && !world.inside(ox, oy),
                    "region at s = {at}"
                );
                let (fx, fy) = p(h - c.margin - 0.3);
                let (bx, by) = p(h - c.margin + 0.3);
                assert_eq!(world.map.value(fx, fy), 0.0, "M free at s = {at}, side {side}");
                assert_eq!(world.map.value(bx, by), 1.0, "M set at s = {at}, side {side}");
            }
        }
    }

    #[test]
    fn the_route_is_straight_on_the_stretches_and_bends_gently_between() {
        let c = OffroadConfig::default();
        let route = c.route();
        assert!((route.points.last().unwrap().0 - c.length()).abs() < 1e-9);
        // Each stretch is straight along +x at a constant y.
        for i in 0..c.scenarios.len() {
            let (x0, y0) = c.stretch_start(i);
            for k in 0..=20 {
                let x = x0 + c.stretch * k as f64 / 20.0;
                assert!((c.centre_y(x) - y0).abs() < 1e-9, "stretch {i} at x = {x}");
            }
        }
        // The bends alternate: 0, 3, 0, 3, 0 m (with S-bends; the default route is straight).
        assert!(c.stretch_start(1).1.abs() < 1e-12);
        let c = OffroadConfig { bend_shift: 3.0, ..c };
        let route = c.route();
        let ys: Vec<f64> = (0..5).map(|i| c.stretch_start(i).1).collect();
        assert_eq!(ys, vec![0.0, 3.0, 0.0, 3.0, 0.0]);
        // No heading beyond 17° and no radius below 16 m (the docs' 16° and 17 m).
        let kappa = route.curvature();
        assert!(
            kappa.iter().all(|k| k.abs() < 1.0 / 16.0),
            "{:?}",
            kappa.iter().fold(0.0f64, |a, k| a.max(k.abs()))
        );
        for w in route.points.windows(2) {
            let h = (w[1].1 - w[0].1).atan2(w[1].0 - w[0].0);
            assert!(h.abs() < 17f64.to_radians());
        }
    }

    #[test]
    fn a_scenario_names_its_bad_feature() {
        let c = OffroadConfig::default();
        assert!(c.scenarios.iter().all(|s| s.problem(c.stretch).is_none()));
        let mut s = c.scenarios[0].clone();
        s.features.push(Feature::Ridge {
            along: 25.0,
            height: 0.3,
            length: 4.0,
        });
        assert!(
            s.problem(c.stretch)
                .unwrap()
                .contains("`along` must lie in [0, stretch = 20]")
        );
        s.features[1] = Feature::Rough {
            along: 5.0,
            offset: 0.0,
            length: 4.0,
            width: f64::NAN,
            amplitude: 0.1,
        };
        assert!(s.problem(c.stretch).unwrap().contains("positive and finite"));
    }

    #[test]
    fn relief_is_placed_where_its_scenario_says_and_classed_by_height() {
        let c = OffroadConfig::default();
        let relief = c.relief();
        // #3's largest bump sits on the centreline 11 m into the stretch.
        let (x0, y0) = c.stretch_start(2);
        let largest = relief
            .iter()
            .find(|r| r.scenario == 2 && r.class == TerrainClass::LargeBump)
            .unwrap();
        let b = largest.bump.unwrap();
        assert_eq!((b.x, b.y, b.height), (x0 + 11.0, y0, 1.2));
        assert_eq!(c.class_at(&relief, b.x, b.y), TerrainClass::LargeBump);
        // Its moderate neighbours, the ridge, the rough patch, and flat ground between.
        assert_eq!(
            c.class_at(&relief, x0 + 11.0, y0 + 5.0),
            TerrainClass::ModerateBump
        );
        let (rx, ry) = c.stretch_start(1);
        assert_eq!(
            c.class_at(&relief, rx + 10.0, ry + 6.0),
            TerrainClass::ModerateBump
        );
        let (px, py) = c.stretch_start(3);
        assert_eq!(c.class_at(&relief, px + 10.0, py - 4.0), TerrainClass::Rough);
        assert_eq!(c.class_at(&relief, px + 10.0, py + 5.0), TerrainClass::Flat);
        assert_eq!(c.class_at(&relief, 5.0, 0.0), TerrainClass::Flat);
        // Scaling moves and shrinks everything by the factor.
        let small = c.scaled(0.2);
        let b2 = small.relief()[0].bump.unwrap();
        let b1 = relief[0].bump.unwrap();
        assert!((b2.x - 0.2 * b1.x).abs() < 1e-9 && (b2.height - 0.2 * b1.height).abs() < 1e-12);
    }
}
