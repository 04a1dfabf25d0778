//! Non-traversable obstacles: vertical cylinders (trees, bushes, wooden pillars) in a uniform
//! spatial hash, and the collision test against the vehicle's footprint.

use serde::{Deserialize, Serialize};

/// What an obstacle is (for reports; all are terminal collisions).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ObstacleKind {
    /// A tree trunk.
    Tree,
    /// A bush.
    Bush,
    /// A wooden pillar.
    Pillar,
}

/// A vertical cylinder standing on the terrain.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cylinder {
    /// Centre x [m].
    pub x: f64,
    /// Centre y [m].
    pub y: f64,
    /// Radius [m].
    pub radius: f64,
    /// Height above the terrain [m].
    pub height: f64,
    /// Kind.
    pub kind: ObstacleKind,
}

/// All obstacles of a world with a uniform grid index (5 m cells). Serialized as the list of
/// cylinders; the index is rebuilt on load.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "Vec<Cylinder>", into = "Vec<Cylinder>")]
pub struct Obstacles {
    /// The cylinders.
    pub cylinders: Vec<Cylinder>,
    index: Vec<Vec<u32>>,
    origin: (f64, f64),
    dims: (usize, usize),
}

impl From<Vec<Cylinder>> for Obstacles {
    fn from(c: Vec<Cylinder>) -> Self {
        Obstacles::new(c)
    }
}

impl From<Obstacles> for Vec<Cylinder> {
    fn from(o: Obstacles) -> Self {
        o.cylinders
    }
}

const CELL: f64 = 5.0;

impl Obstacles {
    /// Indexes the cylinders.
    pub fn new(cylinders: Vec<Cylinder>) -> Self {
        let mut o = Obstacles {
            cylinders,
            ..Default::default()
        };
        if o.cylinders.is_empty() {
            return o;
        }
        let reach = o.cylinders.iter().map(|c| c.radius).fold(0.0, f64::max);
        let (mut x0, mut y0, mut x1, mut y1) =
            (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for c in &o.cylinders {
            x0 = x0.min(c.x - reach);
            y0 = y0.min(c.y - reach);
            x1 = x1.max(c.x + reach);
            y1 = y1.max(c.y + reach);
        }
        let nx = ((x1 - x0) / CELL).ceil() as usize + 1;
        let ny = ((y1 - y0) / CELL).ceil() as usize + 1;
        o.origin = (x0, y0);
        o.dims = (nx, ny);
        o.index = vec![Vec::new(); nx * ny];
        for (i, c) in o.cylinders.iter().enumerate() {
            let (ia, ja) = o.cell_of(c.x - c.radius, c.y - c.radius);
            let (ib, jb) = o.cell_of(c.x + c.radius, c.y + c.radius);
            for j in ja..=jb {
                for ii in ia..=ib {
                    o.index[j * nx + ii].push(i as u32);
                }
            }
        }
        o
    }

    fn cell_of(&self, x: f64, y: f64) -> (usize, usize) {
        let i = ((x - self.origin.0) / CELL)
            .floor()
            .clamp(0.0, (self.dims.0 - 1) as f64) as usize;
        let j = ((y - self.origin.1) / CELL)
            .floor()
            .clamp(0.0, (self.dims.1 - 1) as f64) as usize;
        (i, j)
    }

    /// Calls `f` for every cylinder whose cell overlaps the disc of radius `r` at (x, y).
    pub fn near(&self, x: f64, y: f64, r: f64, mut f: impl FnMut(&Cylinder)) {
        if self.cylinders.is_empty() {
            return;
        }
        let (ia, ja) = self.cell_of(x - r, y - r);
        let (ib, jb) = self.cell_of(x + r, y + r);
        let mut seen = [u32::MAX; 16];
        let mut n_seen = 0;
        for j in ja..=jb {
            for i in ia..=ib {
                for &k in &self.index[j * self.dims.0 + i] {
                    // Cylinders spanning several cells are reported once (small local set).
                    if seen[..n_seen.min(16)].contains(&k) {
                        continue;
                    }
                    if n_seen < 16 {
                        seen[n_seen] = k;
                    }
                    n_seen += 1;
                    f(&self.cylinders[k as usize]);
                }
            }
        }
    }
}

/// Whether a cylinder of radius `r` at `c` (ground plane) overlaps the rectangle centred at
/// `centre` with heading `yaw`, half length `hl` and half width `hw` (closest-point test).
pub fn circle_hits_rectangle(c: (f64, f64), r: f64, centre: (f64, f64), yaw: f64, hl: f64, hw: f64) -> bool {
    let (s, co) = yaw.sin_cos();
    let (dx, dy) = (c.0 - centre.0, c.1 - centre.1);
    // In the rectangle's frame.
    let (lx, ly) = (co * dx + s * dy, -s * dx + co * dy);
    let (qx, qy) = (lx.clamp(-hl, hl), ly.clamp(-hw, hw));
    (lx - qx).powi(2) + (ly - qy).powi(2) < r * r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_rectangle_overlap() {
        assert!(circle_hits_rectangle((2.4, 0.0), 0.5, (0.0, 0.0), 0.0, 2.0, 1.0));
        assert!(!circle_hits_rectangle((2.6, 0.0), 0.5, (0.0, 0.0), 0.0, 2.0, 1.0));
        // Rotated by 90°: the long side is now along y.
        assert!(circle_hits_rectangle(
            (0.0, 2.4),
            0.5,
            (0.0, 0.0),
            std::f64::consts::FRAC_PI_2,
            2.0,
            1.0
        ));
        // Corner region uses the Euclidean distance.
        assert!(!circle_hits_rectangle((2.4, 1.4), 0.5, (0.0, 0.0), 0.0, 2.0, 1.0));
    }

    #[test]
    fn spatial_index_finds_nearby_cylinders_once() {
        let o = Obstacles::new(vec![
            Cylinder {
                x: 0.0,
                y: 0.0,
                radius: 6.0,
                height: 1.0,
                kind: ObstacleKind::Bush,
            },
            Cylinder {
                x: 40.0,
                y: 0.0,
                radius: 0.3,
                height: 5.0,
                kind: ObstacleKind::Tree,
            },
        ]);
        let mut found = Vec::new();
        o.near(1.0, 1.0, 3.0, |c| found.push(c.kind));
        assert_eq!(found, vec![ObstacleKind::Bush]);
        let mut n = 0;
        o.near(20.0, 0.0, 30.0, |_| n += 1);
        assert_eq!(n, 2);
    }
}
