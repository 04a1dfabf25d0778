//! A dense, row-major tensor of rank 0 to 4.

use crate::Float;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Maximum tensor rank.
pub const MAX_RANK: usize = 4;

/// The dimensions of a tensor, rank 0 (a scalar) to 4, row-major (the last index is contiguous).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Shape {
    dims: [usize; MAX_RANK],
    rank: usize,
}

impl Shape {
    /// A shape from its dimensions.
    ///
    /// # Panics
    /// If more than [`MAX_RANK`] dimensions are given.
    #[track_caller]
    pub fn new(dims: &[usize]) -> Self {
        assert!(
            dims.len() <= MAX_RANK,
            "a tensor has at most {MAX_RANK} dimensions, got {dims:?}"
        );
        let mut d = [1; MAX_RANK];
        d[..dims.len()].copy_from_slice(dims);
        Shape {
            dims: d,
            rank: dims.len(),
        }
    }

    /// The shape of a scalar (rank 0, one element).
    pub fn scalar() -> Self {
        Shape::new(&[])
    }

    /// The dimensions.
    #[inline]
    pub fn dims(&self) -> &[usize] {
        &self.dims[..self.rank]
    }

    /// Number of dimensions.
    #[inline]
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Number of elements (1 for a scalar).
    #[inline]
    pub fn numel(&self) -> usize {
        self.dims().iter().product()
    }

    /// Size of dimension `axis`.
    ///
    /// # Panics
    /// If `axis >= rank`.
    #[inline]
    #[track_caller]
    pub fn dim(&self, axis: usize) -> usize {
        assert!(axis < self.rank, "axis {axis} out of range for shape {self}");
        self.dims[axis]
    }

    /// Size of the last dimension (1 for a scalar).
    #[inline]
    pub fn last(&self) -> usize {
        if self.rank == 0 {
            1
        } else {
            self.dims[self.rank - 1]
        }
    }

    /// The dimensions left-padded with ones to rank 4 (for broadcasting loops).
    pub(crate) fn padded(&self) -> [usize; MAX_RANK] {
        let mut p = [1; MAX_RANK];
        p[MAX_RANK - self.rank..].copy_from_slice(self.dims());
        p
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.dims())
    }
}

impl fmt::Debug for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.dims())
    }
}

impl Serialize for Shape {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.dims().serialize(s)
    }
}

impl<'de> Deserialize<'de> for Shape {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let dims = Vec::<usize>::deserialize(d)?;
        if dims.len() > MAX_RANK {
            return Err(serde::de::Error::custom(format!(
                "a tensor has at most {MAX_RANK} dimensions, got {dims:?}"
            )));
        }
        Ok(Shape::new(&dims))
    }
}

/// A dense tensor stored row-major in one contiguous `Vec`.
///
/// Matrices are `[rows, cols]`; ensemble tensors put the member first, `[B, N, features]`;
/// images are NCHW.
///
/// Deserialization checks that `data` holds exactly as many elements as the shape has, so a
/// damaged file is an error where it is read, not a panic where the tensor is used.
#[derive(Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "StoredTensor<T>")]
pub struct Tensor<T> {
    shape: Shape,
    data: Vec<T>,
}

/// A tensor as read from a file, before its length is checked against its shape.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StoredTensor<T> {
    shape: Shape,
    data: Vec<T>,
}

impl<T> TryFrom<StoredTensor<T>> for Tensor<T> {
    type Error = String;
    fn try_from(t: StoredTensor<T>) -> Result<Self, String> {
        let numel = t.shape.dims().iter().try_fold(1usize, |n, &d| n.checked_mul(d));
        if numel != Some(t.data.len()) {
            return Err(format!(
                "a tensor of shape {:?} needs {} elements, the data holds {}",
                t.shape.dims(),
                numel.map_or("more than 2^64".to_string(), |n| n.to_string()),
                t.data.len()
            ));
        }
        Ok(Tensor {
            shape: t.shape,
            data: t.data,
        })
    }
}

impl<T: Float> Tensor<T> {
    /// A tensor of zeros.
    pub fn zeros(dims: &[usize]) -> Self {
        Self::full(dims, T::ZERO)
    }

    /// A tensor with every element equal to `value`.
    pub fn full(dims: &[usize], value: T) -> Self {
        let shape = Shape::new(dims);
        Tensor {
            data: vec![value; shape.numel()],
            shape,
        }
    }

    /// A rank-0 tensor holding one value.
    pub fn scalar(value: T) -> Self {
        Tensor {
            shape: Shape::scalar(),
            data: vec![value],
        }
    }

    /// A tensor over existing row-major data.
    ///
    /// # Panics
    /// If `data.len()` is not the product of `dims`.
    #[track_caller]
    pub fn from_vec(dims: &[usize], data: Vec<T>) -> Self {
        let shape = Shape::new(dims);
        assert_eq!(
            shape.numel(),
            data.len(),
            "shape {shape} needs {} elements, got {}",
            shape.numel(),
            data.len()
        );
        Tensor { shape, data }
    }

    /// A tensor whose element at flat (row-major) index `i` is `f(i)`.
    pub fn from_fn(dims: &[usize], f: impl FnMut(usize) -> T) -> Self {
        let shape = Shape::new(dims);
        Tensor {
            data: (0..shape.numel()).map(f).collect(),
            shape,
        }
    }

    /// The shape.
    #[inline]
    pub fn shape(&self) -> &Shape {
        &self.shape
    }

    /// The dimensions.
    #[inline]
    pub fn dims(&self) -> &[usize] {
        self.shape.dims()
    }

    /// Number of elements.
    #[inline]
    pub fn numel(&self) -> usize {
        self.data.len()
    }

    /// The elements, row-major.
    #[inline]
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// The elements, row-major, mutable.
    #[inline]
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// The elements, consuming the tensor.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// The value of a one-element tensor.
    ///
    /// # Panics
    /// If the tensor has more than one element.
    #[track_caller]
    pub fn item(&self) -> T {
        assert_eq!(
            self.data.len(),
            1,
            "item() needs a one-element tensor, got shape {}",
            self.shape
        );
        self.data[0]
    }

    /// The element at a multi-index.
    ///
    /// # Panics
    /// If the index has the wrong rank or is out of range.
    #[track_caller]
    pub fn at(&self, index: &[usize]) -> T {
        self.data[self.flat_index(index)]
    }

    /// Row-major flat position of a multi-index.
    ///
    /// # Panics
    /// If the index has the wrong rank or is out of range.
    #[track_caller]
    pub fn flat_index(&self, index: &[usize]) -> usize {
        assert_eq!(
            index.len(),
            self.shape.rank(),
            "index {index:?} does not fit shape {}",
            self.shape
        );
        let mut flat = 0;
        for (&i, &d) in index.iter().zip(self.shape.dims()) {
            assert!(i < d, "index {index:?} out of range for shape {}", self.shape);
            flat = flat * d + i;
        }
        flat
    }

    /// Multi-index of a row-major flat position.
    pub fn unflatten_index(&self, mut flat: usize) -> Vec<usize> {
        let mut index = vec![0; self.shape.rank()];
        for (slot, &d) in index.iter_mut().zip(self.shape.dims()).rev() {
            *slot = flat % d;
            flat /= d;
        }
        index
    }

    /// The same data under new dimensions.
    ///
    /// # Panics
    /// If the number of elements differs.
    #[track_caller]
    pub fn reshape(self, dims: &[usize]) -> Self {
        let shape = Shape::new(dims);
        assert_eq!(
            shape.numel(),
            self.data.len(),
            "cannot reshape {} into {shape}",
            self.shape
        );
        Tensor {
            shape,
            data: self.data,
        }
    }

    /// Elementwise map into a new tensor.
    pub fn map(&self, f: impl Fn(T) -> T) -> Self {
        Tensor {
            shape: self.shape,
            data: self.data.iter().map(|&x| f(x)).collect(),
        }
    }

    /// Conversion to another element type (`f32` ↔ `f64`).
    pub fn cast<U: Float>(&self) -> Tensor<U> {
        Tensor {
            shape: self.shape,
            data: self.data.iter().map(|&x| U::from_f64(x.to_f64())).collect(),
        }
    }

    /// True when every element is finite.
    ///
    /// `0·x` is ±0 for a finite x and NaN for ±∞ or NaN, so a sum of them is 0 exactly when
    /// every element is finite; sixteen lanes of such sums vectorize (the training loop checks
    /// every leaf gradient each step), where a short-circuiting test would not.
    pub fn all_finite(&self) -> bool {
        const LANES: usize = 16;
        let mut acc = [T::ZERO; LANES];
        let mut chunks = self.data.chunks_exact(LANES);
        for c in &mut chunks {
            for (a, &x) in acc.iter_mut().zip(c) {
                *a += x * T::ZERO;
            }
        }
        acc.iter().all(|a| *a == T::ZERO) && chunks.remainder().iter().all(|x| x.is_finite())
    }

    /// `self += other`, same shape.
    ///
    /// # Panics
    /// If the shapes differ.
    #[track_caller]
    pub fn add_assign(&mut self, other: &Tensor<T>) {
        assert_eq!(
            self.shape, other.shape,
            "add_assign: shapes {} and {} differ",
            self.shape, other.shape
        );
        for (a, &b) in self.data.iter_mut().zip(&other.data) {
            *a += b;
        }
    }

    /// Sum of all elements.
    pub fn sum(&self) -> T {
        self.data.iter().copied().sum()
    }

    /// Largest absolute elementwise difference to another tensor of the same shape.
    ///
    /// # Panics
    /// If the shapes differ.
    #[track_caller]
    pub fn max_abs_diff(&self, other: &Tensor<T>) -> f64 {
        assert_eq!(
            self.shape, other.shape,
            "max_abs_diff: shapes {} and {} differ",
            self.shape, other.shape
        );
        self.data
            .iter()
            .zip(&other.data)
            .map(|(&a, &b)| (a.to_f64() - b.to_f64()).abs())
            .fold(0.0, f64::max)
    }
}

impl<T: Float> fmt::Debug for Tensor<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const SHOWN: usize = 8;
        write!(f, "Tensor<{}>{} [", T::NAME, self.shape)?;
        for (i, x) in self.data.iter().take(SHOWN).enumerate() {
            if i > 0 {
                write!(f, ", ")?;
            }
            write!(f, "{x}")?;
        }
        if self.data.len() > SHOWN {
            write!(f, ", … {} more", self.data.len() - SHOWN)?;
        }
        write!(f, "]")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_finite_finds_every_non_finite_element() {
        // Lengths below, at and past one 16-lane block, with the bad value in a block and in
        // the remainder; large finite values must not overflow the check.
        for len in [1, 15, 16, 17, 40] {
            let t = Tensor::from_vec(&[len], vec![f32::MAX; len]);
            assert!(t.all_finite());
            for at in 0..len {
                for bad in [f32::INFINITY, f32::NEG_INFINITY, f32::NAN] {
                    let mut t = t.clone();
                    t.data_mut()[at] = bad;
                    assert!(!t.all_finite(), "len {len}, {bad} at {at}");
                }
            }
        }
    }

    #[test]
    fn flat_index_round_trips() {
        let t = Tensor::<f64>::zeros(&[2, 3, 4]);
        for flat in 0..t.numel() {
            assert_eq!(t.flat_index(&t.unflatten_index(flat)), flat);
        }
        assert_eq!(t.flat_index(&[1, 2, 3]), 23);
    }

    #[test]
    fn scalar_has_one_element() {
        let s = Tensor::scalar(2.5f32);
        assert_eq!(s.numel(), 1);
        assert_eq!(s.shape().rank(), 0);
        assert_eq!(s.item(), 2.5);
    }

    #[test]
    #[should_panic(expected = "cannot reshape [2, 3] into [4]")]
    fn reshape_names_both_shapes() {
        Tensor::<f32>::zeros(&[2, 3]).reshape(&[4]);
    }

    #[test]
    fn serde_round_trip_is_exact() {
        let t = Tensor::<f32>::from_fn(&[3, 2], |i| (i as f32 * 0.1).sin());
        let s = serde_json::to_string(&t).unwrap();
        let back: Tensor<f32> = serde_json::from_str(&s).unwrap();
        assert_eq!(t, back);
    }

    #[test]
    fn deserializing_checks_the_length_against_the_shape() {
        let e = serde_json::from_str::<Tensor<f32>>(r#"{"shape": [2, 3], "data": [1, 2, 3, 4, 5]}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("needs 6 elements, the data holds 5"), "{e}");
        let ok: Tensor<f32> = serde_json::from_str(r#"{"shape": [2], "data": [1, 2]}"#).unwrap();
        assert_eq!(ok.data(), &[1.0, 2.0]);
    }
}
