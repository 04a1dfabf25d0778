//! Convex-hull volume in d dimensions by Quickhull (Barber, Dobkin & Huhdanpaa 1996), for the
//! 5-D state–action hull of Fig. volume. No well-kept Rust crate computes the volume of a hull
//! in more than three dimensions, so this is ours.
//!
//! The hull is grown from an initial simplex: every facet keeps the points outside it; the
//! farthest outside point of a facet is added by replacing all facets it sees with a cone from
//! the horizon ridges to it, until no point is outside. The volume is the sum of the simplices
//! from an interior point to every facet, |det(v₁ − c, …, v_d − c)| / d!.
//!
//! Coordinates are rescaled to unit range per dimension before construction (states and actions
//! have different units) and the volume scaled back, so the tolerance is relative.
//!
//! Robustness: a new point replaces every facet it is above or within rounding of
//! ([`COPLANAR`]), so the replaced region stays a ball, and the horizon is checked to be closed.
//! Where rounding still pinches it (exploration data puts many points exactly on the planes of
//! saturated actions), the hull is rebuilt from the points joggled by a seeded 1e-10 of the unit
//! range, ×10 per retry (Qhull's `QJ`). Tests compare the volume with Qhull's on committed
//! exploration data and on random 5-D sets (`tests/data/hull/`).

use std::collections::HashMap;

/// Relative tolerance for "outside a facet" in the rescaled coordinates: a point less than this
/// above every facet is inside (it would only add slivers).
const EPS: f64 = 1e-9;

/// Rounding tolerance of a point's height over a facet's plane (unit-range coordinates, unit
/// normals: heights are computed to about 1e-15). When a point is added, every facet it is
/// above *or within this of* is replaced, so that the replaced region is what it is in exact
/// arithmetic, a topological ball whose boundary (the horizon) is a closed (d − 2)-sphere.
/// Deciding visibility by [`EPS`] instead leaves facets that the new point is above by less
/// than `EPS` in place: the hull becomes non-convex by that much, and where such a facet is
/// surrounded by replaced ones the horizon pinches, the cone over it overlaps the hull, and the
/// volume over-counts (by 0.1–0.4 % on saturated-action data, where many points share the
/// planes δ = ±limit and v_des = bound).
const COPLANAR: f64 = 1e-12;

/// A facet: its vertices (indices into the point set), outward unit normal and offset
/// (n·x = offset on the facet), and the points outside it.
struct Facet {
    vertices: Vec<usize>,
    normal: Vec<f64>,
    offset: f64,
    outside: Vec<usize>,
    alive: bool,
}

/// The convex hull of a point set: its vertices and volume.
#[derive(Clone, Debug, PartialEq)]
pub struct Hull {
    /// Indices of the points that are hull vertices.
    pub vertices: Vec<usize>,
    /// d-dimensional volume, in the input's units.
    pub volume: f64,
}

/// Determinant of a square matrix (row-major, n × n) by Gaussian elimination with pivoting.
fn det(mut a: Vec<f64>, n: usize) -> f64 {
    let mut d = 1.0;
    for c in 0..n {
        let p = (c..n)
            .max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs()))
            .expect("n > 0");
        if a[p * n + c] == 0.0 {
            return 0.0;
        }
        if p != c {
            for k in 0..n {
                a.swap(p * n + k, c * n + k);
            }
            d = -d;
        }
        let piv = a[c * n + c];
        d *= piv;
        for r in c + 1..n {
            let f = a[r * n + c] / piv;
            if f != 0.0 {
                for k in c..n {
                    a[r * n + k] -= f * a[c * n + k];
                }
            }
        }
    }
    d
}

/// Unit normal of the hyperplane through `d` points (generalized cross product of the d − 1
/// edge vectors), or None if they are degenerate.
fn plane_normal(pts: &[f64], d: usize, verts: &[usize]) -> Option<Vec<f64>> {
    let v0 = &pts[verts[0] * d..][..d];
    let rows: Vec<Vec<f64>> = verts[1..]
        .iter()
        .map(|&v| (0..d).map(|j| pts[v * d + j] - v0[j]).collect())
        .collect();
    let mut n = vec![0.0; d];
    for j in 0..d {
        let mut minor = Vec::with_capacity((d - 1) * (d - 1));
        for r in &rows {
            for (k, &x) in r.iter().enumerate() {
                if k != j {
                    minor.push(x);
                }
            }
        }
        let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
        n[j] = sign * det(minor, d - 1);
    }
    let norm = n.iter().map(|x| x * x).sum::<f64>().sqrt();
    if norm < 1e-300 {
        return None;
    }
    Some(n.into_iter().map(|x| x / norm).collect())
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The convex hull of `points` (n × d, row-major). Degenerate inputs (fewer than d + 1
/// affinely independent points) have volume 0 and no vertices.
///
/// # Panics
/// If `points.len()` is not a multiple of `d` or d < 2.
pub fn convex_hull(points: &[f64], d: usize) -> Hull {
    assert!(
        d >= 2 && points.len().is_multiple_of(d),
        "convex_hull: {} values are not points of dimension {d}",
        points.len()
    );
    let n = points.len() / d;
    let empty = Hull {
        vertices: Vec::new(),
        volume: 0.0,
    };
    if n <= d {
        return empty;
    }
    // Rescale to unit range per dimension.
    let mut lo = vec![f64::INFINITY; d];
    let mut hi = vec![f64::NEG_INFINITY; d];
    for p in points.chunks_exact(d) {
        for j in 0..d {
            lo[j] = lo[j].min(p[j]);
            hi[j] = hi[j].max(p[j]);
        }
    }
    let scale: Vec<f64> = (0..d).map(|j| hi[j] - lo[j]).collect();
    if scale.iter().any(|&s| s.is_nan() || s <= 0.0 || !s.is_finite()) {
        return empty;
    }
    let unit: Vec<f64> = points
        .chunks_exact(d)
        .flat_map(|p| (0..d).map(|j| (p[j] - lo[j]) / scale[j]).collect::<Vec<_>>())
        .collect();
    // Exactly as given first; where rounding pinches a horizon (many points exactly on common
    // planes), again with every coordinate joggled by a seeded amount of at most `j` (Qhull's
    // `QJ`), ten times larger on each retry.
    let mut joggle: f64 = 0.0;
    loop {
        let pts: Vec<f64> = if joggle == 0.0 {
            unit.clone()
        } else {
            unit.iter()
                .enumerate()
                .map(|(k, &x)| {
                    let r = penn::seed::mix(joggle.to_bits(), k as u64);
                    x + joggle * ((r >> 11) as f64 / (1u64 << 52) as f64 - 1.0)
                })
                .collect()
        };
        // At the largest joggle, a point whose horizon still pinches is left out (inside).
        let last = joggle >= MAX_JOGGLE;
        if let Ok(mut h) = quickhull(&pts, d, last) {
            h.volume *= scale.iter().product::<f64>();
            return h;
        }
        joggle = if joggle == 0.0 {
            FIRST_JOGGLE
        } else {
            10.0 * joggle
        };
    }
}

/// A horizon that is not a closed (d − 2)-sphere: rounding made the replaced region of facets
/// something other than a ball.
struct Pinched;

/// The first joggle (unit-range coordinates): far above the 1e-15 rounding of the heights,
/// far below any volume a figure shows (a relative change of about 1e-9).
const FIRST_JOGGLE: f64 = 1e-10;

/// The largest joggle tried.
const MAX_JOGGLE: f64 = 1e-5;

/// Quickhull of `pts` (n × d, unit range), volume in those units. A pinched horizon is an
/// error, or with `skip_pinched` leaves its point out.
// Long on purpose: Quickhull's steps (initial simplex, outside sets, horizon, new facets,
// reassignment) read in order as the algorithm is written; each step needs the facet store
// of the previous one.
fn quickhull(pts: &[f64], d: usize, skip_pinched: bool) -> Result<Hull, Pinched> {
    let n = pts.len() / d;
    let empty = Hull {
        vertices: Vec::new(),
        volume: 0.0,
    };
    let at = |i: usize| &pts[i * d..][..d];

    // Initial simplex: extreme points along the first axis, then greedily the point farthest
    // from the affine span of those chosen (Gram–Schmidt).
    let mut simplex = vec![0usize; 1];
    let (mut imin, mut imax) = (0, 0);
    for i in 0..n {
        if at(i)[0] < at(imin)[0] {
            imin = i;
        }
        if at(i)[0] > at(imax)[0] {
            imax = i;
        }
    }
    simplex[0] = imin;
    simplex.push(imax);
    let mut basis: Vec<Vec<f64>> = Vec::new();
    let e0: Vec<f64> = (0..d).map(|j| at(imax)[j] - at(imin)[j]).collect();
    let l = dot(&e0, &e0).sqrt();
    if l < EPS {
        return Ok(empty);
    }
    basis.push(e0.iter().map(|x| x / l).collect());
    while simplex.len() < d + 1 {
        let origin = at(simplex[0]);
        let mut best = (0usize, 0.0f64, Vec::new());
        for i in 0..n {
            let mut r: Vec<f64> = (0..d).map(|j| at(i)[j] - origin[j]).collect();
            for b in &basis {
                let c = dot(&r, b);
                for j in 0..d {
                    r[j] -= c * b[j];
                }
            }
            let len = dot(&r, &r).sqrt();
            if len > best.1 {
                best = (i, len, r);
            }
        }
        if best.1 < 1e-7 {
            return Ok(empty);
        }
        let (i, len, r) = best;
        simplex.push(i);
        basis.push(r.into_iter().map(|x| x / len).collect());
    }
    let interior: Vec<f64> = (0..d)
        .map(|j| simplex.iter().map(|&i| at(i)[j]).sum::<f64>() / (d + 1) as f64)
        .collect();

    let mut facets: Vec<Facet> = Vec::new();
    let make = |verts: Vec<usize>, facets: &mut Vec<Facet>| -> Option<usize> {
        let mut normal = plane_normal(pts, d, &verts)?;
        let mut offset = dot(&normal, &pts[verts[0] * d..][..d]);
        if dot(&normal, &interior) > offset {
            normal.iter_mut().for_each(|x| *x = -*x);
            offset = -offset;
        }
        facets.push(Facet {
            vertices: verts,
            normal,
            offset,
            outside: Vec::new(),
            alive: true,
        });
        Some(facets.len() - 1)
    };
    for skip in 0..=d {
        let verts: Vec<usize> = simplex
            .iter()
            .enumerate()
            .filter(|&(k, _)| k != skip)
            .map(|(_, &v)| v)
            .collect();
        if make(verts, &mut facets).is_none() {
            return Ok(empty);
        }
    }
    // Outside sets: each point goes to the first facet it is above.
    let in_simplex: std::collections::HashSet<usize> = simplex.iter().copied().collect();
    for i in 0..n {
        if in_simplex.contains(&i) {
            continue;
        }
        for f in facets.iter_mut() {
            if dot(&f.normal, at(i)) - f.offset > EPS {
                f.outside.push(i);
                break;
            }
        }
    }
    // Ridge → the (up to two) facets sharing it.
    let ridge_key = |verts: &[usize], skip: usize| -> Vec<usize> {
        let mut r: Vec<usize> = verts
            .iter()
            .enumerate()
            .filter(|&(k, _)| k != skip)
            .map(|(_, &v)| v)
            .collect();
        r.sort_unstable();
        r
    };
    let mut ridges: HashMap<Vec<usize>, Vec<usize>> = HashMap::new();
    for (fi, f) in facets.iter().enumerate() {
        for s in 0..d {
            ridges.entry(ridge_key(&f.vertices, s)).or_default().push(fi);
        }
    }
    let mut stack: Vec<usize> = (0..facets.len()).collect();
    while let Some(fi) = stack.pop() {
        if !facets[fi].alive || facets[fi].outside.is_empty() {
            continue;
        }
        // Farthest outside point.
        let f = &facets[fi];
        let p = *f
            .outside
            .iter()
            .max_by(|&&a, &&b| {
                (dot(&f.normal, at(a)) - f.offset).total_cmp(&(dot(&f.normal, at(b)) - f.offset))
            })
            .expect("non-empty");
        // Visible facets by flood fill over ridges.
        let mut visible = vec![fi];
        let mut seen = std::collections::HashSet::from([fi]);
        let mut k = 0;
        let mut horizon: Vec<Vec<usize>> = Vec::new();
        while k < visible.len() {
            let v = visible[k];
            k += 1;
            for s in 0..d {
                let key = ridge_key(&facets[v].vertices, s);
                let nb = ridges[&key].iter().copied().find(|&g| g != v);
                let Some(g) = nb else { continue };
                if seen.contains(&g) {
                    if !visible.contains(&g) {
                        horizon.push(key);
                    }
                    continue;
                }
                let fg = &facets[g];
                if dot(&fg.normal, at(p)) - fg.offset > -COPLANAR {
                    seen.insert(g);
                    visible.push(g);
                } else {
                    seen.insert(g);
                    horizon.push(key);
                }
            }
        }
        // The horizon must be closed: each of its (d − 3)-faces bounds exactly two ridges.
        let mut faces: HashMap<Vec<usize>, usize> = HashMap::new();
        for r in &horizon {
            for k in 0..r.len() {
                *faces.entry(ridge_key(r, k)).or_default() += 1;
            }
        }
        if faces.values().any(|&c| c != 2) {
            if !skip_pinched {
                return Err(Pinched);
            }
            facets[fi].outside.retain(|&q| q != p);
            stack.push(fi);
            continue;
        }
        // Remove the visible facets (and their ridges), collecting their outside points.
        let mut orphans = Vec::new();
        for &v in &visible {
            facets[v].alive = false;
            orphans.extend(std::mem::take(&mut facets[v].outside));
            for s in 0..d {
                let key = ridge_key(&facets[v].vertices, s);
                if let Some(list) = ridges.get_mut(&key) {
                    list.retain(|&g| g != v);
                    if list.is_empty() {
                        ridges.remove(&key);
                    }
                }
            }
        }
        // The cone from the horizon to p.
        let mut new_facets = Vec::new();
        for ridge in horizon {
            let mut verts = ridge.clone();
            verts.push(p);
            if let Some(nf) = make(verts, &mut facets) {
                for s in 0..d {
                    ridges
                        .entry(ridge_key(&facets[nf].vertices, s))
                        .or_default()
                        .push(nf);
                }
                new_facets.push(nf);
            }
        }
        for q in orphans {
            if q == p {
                continue;
            }
            for &nf in &new_facets {
                let f = &facets[nf];
                if dot(&f.normal, at(q)) - f.offset > EPS {
                    facets[nf].outside.push(q);
                    break;
                }
            }
        }
        stack.extend(new_facets);
    }
    // Volume: simplices from the interior point to every facet.
    let mut fact = 1.0;
    for k in 2..=d {
        fact *= k as f64;
    }
    let mut volume = 0.0;
    let mut vertex_set = std::collections::BTreeSet::new();
    for f in facets.iter().filter(|f| f.alive) {
        let mut m = Vec::with_capacity(d * d);
        for &v in &f.vertices {
            vertex_set.insert(v);
            for j in 0..d {
                m.push(at(v)[j] - interior[j]);
            }
        }
        volume += det(m, d).abs() / fact;
    }
    Ok(Hull {
        vertices: vertex_set.into_iter().collect(),
        volume,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::Distribution;

    fn cube_corners(d: usize) -> Vec<f64> {
        (0..1usize << d)
            .flat_map(|m| (0..d).map(move |j| ((m >> j) & 1) as f64))
            .collect()
    }

    #[test]
    fn unit_five_cube_has_volume_one() {
        let mut pts = cube_corners(5);
        // Interior points must not change it.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..500 {
            pts.extend((0..5).map(|_| rng.random_range(0.0..1.0)));
        }
        let h = convex_hull(&pts, 5);
        assert!((h.volume - 1.0).abs() < 1e-9, "{}", h.volume);
        assert_eq!(h.vertices.len(), 32);
    }

    #[test]
    fn standard_five_simplex_has_volume_one_over_120() {
        let mut pts = vec![0.0; 5];
        for j in 0..5 {
            pts.extend((0..5).map(|k| if k == j { 1.0 } else { 0.0 }));
        }
        let h = convex_hull(&pts, 5);
        assert!((h.volume - 1.0 / 120.0).abs() < 1e-12, "{}", h.volume);
        // Scaling one axis by 3 (another unit) scales the volume by 3.
        let stretched: Vec<f64> = pts
            .chunks(5)
            .flat_map(|p| [3.0 * p[0], p[1], p[2], p[3], p[4]])
            .collect();
        assert!((convex_hull(&stretched, 5).volume - 3.0 / 120.0).abs() < 1e-12);
    }

    #[test]
    fn points_on_a_five_ball_approach_its_volume() {
        // V₅(r) = π^{5/2}/Γ(7/2) r⁵, Γ(7/2) = 15√π/8.
        let exact =
            std::f64::consts::PI.powf(2.5) / (15.0 * std::f64::consts::PI.sqrt() / 8.0) * 2f64.powi(5);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut last = 0.0;
        for n in [500, 4000] {
            let pts: Vec<f64> = (0..n)
                .flat_map(|_| {
                    let v: Vec<f64> = (0..5).map(|_| rng.random_range(-1.0f64..1.0)).collect();
                    let l = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                    v.into_iter().map(move |x| 2.0 * x / l)
                })
                .collect();
            let vol = convex_hull(&pts, 5).volume;
            assert!(vol < exact && vol > last, "{n} points: {vol} (ball {exact})");
            last = vol;
        }
        assert!(last > 0.75 * exact, "{last} vs {exact}");
    }

    #[test]
    fn five_cross_polytope_has_volume_two_to_the_five_over_120() {
        // ±e_j, with points on its facets (convex combinations of one vertex per axis) that
        // must not change it.
        let mut pts = Vec::new();
        for j in 0..5 {
            for s in [-1.0, 1.0] {
                pts.extend((0..5).map(|k| if k == j { s } else { 0.0 }));
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..300 {
            let w: Vec<f64> = (0..5).map(|_| rng.random_range(0.0..1.0)).collect();
            let sum: f64 = w.iter().sum();
            pts.extend(w.iter().map(|x| {
                x / sum
                    * if rng.random_range(0.0..1.0) < 0.5 {
                        -1.0
                    } else {
                        1.0
                    }
            }));
        }
        let h = convex_hull(&pts, 5);
        assert!((h.volume - 32.0 / 120.0).abs() < 1e-12, "{}", h.volume);
    }

    /// A committed point set and Qhull's volume of it, from `tests/data/hull/<name>.txt`.
    fn qhull_case(name: &str) -> (Vec<f64>, f64) {
        let path = format!("{}/tests/data/hull/{name}.txt", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap();
        let volume = text
            .lines()
            .find_map(|l| l.split("`qconvex FS`): ").nth(1))
            .unwrap()
            .parse()
            .unwrap();
        let pts = text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .flat_map(|l| l.split_whitespace().map(|x| x.parse::<f64>().unwrap()))
            .collect();
        (pts, volume)
    }

    #[test]
    fn exploration_data_with_saturated_actions_has_qhulls_volume() {
        // US's (x, u) of a quick run: many points on the planes δ = ±limit and v_des = bound.
        // Before the hull replaced every facet within rounding of the new point, these came
        // out 0.12 %, 0.11 % and 0.03 % larger than Qhull's (a pinched horizon).
        for name in [
            "us_quick_iter3_incremental",
            "us_quick_iter10_extreme",
            "us_quick_iter30_extreme",
        ] {
            let (pts, qhull) = qhull_case(name);
            let v = convex_hull(&pts, 5).volume;
            assert!((v / qhull - 1.0).abs() < 1e-8, "{name}: {v} vs Qhull {qhull}");
        }
    }

    #[test]
    fn random_five_d_sets_on_common_planes_have_qhulls_volume() {
        // 3000 standard normal points in 5-D, the last two coordinates clamped to ±0.8 (as
        // saturated actions are); Qhull 2020.2 (`qconvex FS`) of the same points.
        for (seed, qhull) in [
            (0u64, 287.7414830858177),
            (1, 272.8262244231112),
            (2, 284.2982781731853),
        ] {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let pts: Vec<f64> = (0..3000 * 5)
                .map(|k| {
                    let x: f64 = rand_distr::StandardNormal.sample(&mut rng);
                    if k % 5 >= 3 { x.clamp(-0.8, 0.8) } else { x }
                })
                .collect();
            let v = convex_hull(&pts, 5).volume;
            assert!(
                (v / qhull - 1.0).abs() < 1e-9,
                "seed {seed}: {v} vs Qhull {qhull}"
            );
        }
    }

    #[test]
    fn degenerate_sets_have_no_volume() {
        // All points in a 4-D subspace.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pts: Vec<f64> = (0..100)
            .flat_map(|_| {
                let v: Vec<f64> = (0..4).map(|_| rng.random_range(0.0..1.0)).collect();
                [v[0], v[1], v[2], v[3], 0.5]
            })
            .collect();
        assert_eq!(convex_hull(&pts, 5).volume, 0.0);
        assert_eq!(convex_hull(&[1.0; 10], 5).volume, 0.0);
    }

    #[test]
    fn hull_of_hull_vertices_plus_new_points_is_the_hull_of_all() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let a: Vec<f64> = (0..2000 * 5).map(|_| rng.random_range(-1.0..1.0)).collect();
        let b: Vec<f64> = (0..500 * 5).map(|_| rng.random_range(-1.3..1.1)).collect();
        let ha = convex_hull(&a, 5);
        let mut reduced: Vec<f64> = ha
            .vertices
            .iter()
            .flat_map(|&i| a[i * 5..i * 5 + 5].to_vec())
            .collect();
        reduced.extend_from_slice(&b);
        let mut all = a.clone();
        all.extend_from_slice(&b);
        let (v1, v2) = (convex_hull(&reduced, 5).volume, convex_hull(&all, 5).volume);
        assert!((v1 - v2).abs() < 1e-9 * v2, "{v1} vs {v2}");
    }
}
