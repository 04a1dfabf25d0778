//! NumPy-style broadcasting for the binary elementwise ops: shapes are right-aligned and a
//! dimension of 1 stretches to the other operand's size. This covers row vectors `[C]` against
//! `[N, C]` and per-member biases `[B, 1, C]` against `[B, N, C]`.

use crate::tensor::MAX_RANK;
use crate::{Float, Shape, Tensor};

/// The broadcast result shape of `a` and `b`.
///
/// # Panics
/// If a pair of dimensions differs and neither is 1; the message names `op` and both shapes.
#[track_caller]
pub(crate) fn broadcast_shape(a: &Shape, b: &Shape, op: &str) -> Shape {
    if a == b {
        return *a;
    }
    let rank = a.rank().max(b.rank());
    let (pa, pb) = (a.padded(), b.padded());
    let mut dims = [1; MAX_RANK];
    for k in 0..MAX_RANK {
        dims[k] = match (pa[k], pb[k]) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => panic!("{op}: shapes {a} and {b} cannot be broadcast together"),
        };
    }
    Shape::new(&dims[MAX_RANK - rank..])
}

/// Row-major strides of `s` as seen from a broadcast `out` shape (0 along stretched dims).
fn strides_in(s: &Shape, out: &Shape) -> [usize; MAX_RANK] {
    let p = s.padded();
    let po = out.padded();
    let mut strides = [0; MAX_RANK];
    let mut acc = 1;
    for k in (0..MAX_RANK).rev() {
        strides[k] = if p[k] == 1 && po[k] != 1 { 0 } else { acc };
        acc *= p[k];
    }
    strides
}

/// `out[i] = f(a[i], b[i])` over the broadcast shape `out`.
pub(crate) fn zip_map<T: Float>(
    a: &Tensor<T>,
    b: &Tensor<T>,
    out: Shape,
    f: impl Fn(T, T) -> T,
) -> Tensor<T> {
    let (da, db) = (a.data(), b.data());
    if a.shape() == b.shape() {
        let data = da.iter().zip(db).map(|(&x, &y)| f(x, y)).collect();
        return Tensor::from_vec(out.dims(), data);
    }
    let po = out.padded();
    let (sa, sb) = (strides_in(a.shape(), &out), strides_in(b.shape(), &out));
    let mut data = Vec::with_capacity(out.numel());
    for i0 in 0..po[0] {
        for i1 in 0..po[1] {
            for i2 in 0..po[2] {
                let ba = i0 * sa[0] + i1 * sa[1] + i2 * sa[2];
                let bb = i0 * sb[0] + i1 * sb[1] + i2 * sb[2];
                for i3 in 0..po[3] {
                    data.push(f(da[ba + i3 * sa[3]], db[bb + i3 * sb[3]]));
                }
            }
        }
    }
    Tensor::from_vec(out.dims(), data)
}

/// Sum `g` (of a broadcast shape) down to `target`, the shape of the operand that was stretched:
/// the adjoint of broadcasting.
pub(crate) fn sum_to<T: Float>(g: Tensor<T>, target: &Shape) -> Tensor<T> {
    if g.shape() == target {
        return g;
    }
    let out = *g.shape();
    let po = out.padded();
    let st = strides_in(target, &out);
    let mut acc = vec![T::ZERO; target.numel()];
    let dg = g.data();
    let mut idx = 0;
    for i0 in 0..po[0] {
        for i1 in 0..po[1] {
            for i2 in 0..po[2] {
                let bt = i0 * st[0] + i1 * st[1] + i2 * st[2];
                for i3 in 0..po[3] {
                    acc[bt + i3 * st[3]] += dg[idx];
                    idx += 1;
                }
            }
        }
    }
    Tensor::from_vec(target.dims(), acc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_broadcast_like_numpy() {
        let s = |d: &[usize]| Shape::new(d);
        assert_eq!(broadcast_shape(&s(&[4, 3]), &s(&[3]), "t"), s(&[4, 3]));
        assert_eq!(
            broadcast_shape(&s(&[5, 4, 3]), &s(&[5, 1, 3]), "t"),
            s(&[5, 4, 3])
        );
        assert_eq!(broadcast_shape(&s(&[1]), &s(&[2, 2]), "t"), s(&[2, 2]));
        assert_eq!(broadcast_shape(&s(&[]), &s(&[2]), "t"), s(&[2]));
    }

    #[test]
    #[should_panic(expected = "add: shapes [4, 3] and [4] cannot be broadcast together")]
    fn incompatible_shapes_name_both() {
        broadcast_shape(&Shape::new(&[4, 3]), &Shape::new(&[4]), "add");
    }

    #[test]
    fn sum_to_is_the_adjoint_of_broadcast() {
        // <broadcast(x), y> = <x, sum_to(y)> for all x, y.
        let x = Tensor::<f64>::from_fn(&[2, 1, 3], |i| i as f64 + 1.0);
        let y = Tensor::<f64>::from_fn(&[2, 4, 3], |i| (i as f64 * 0.37).sin());
        let zero = Tensor::<f64>::zeros(&[2, 4, 3]);
        let bx = zip_map(&x, &zero, *zero.shape(), |a, _| a);
        let lhs: f64 = bx.data().iter().zip(y.data()).map(|(a, b)| a * b).sum();
        let sy = sum_to(y, x.shape());
        let rhs: f64 = x.data().iter().zip(sy.data()).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-12);
    }
}
