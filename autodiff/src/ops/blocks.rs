//! What the product ops share: row-major views of our storage for faer, the sequential product
//! each task runs, and the split of a buffer into fixed chunks (a member, a block of rows) run
//! in parallel when the work is large enough. The chunks never depend on the thread count, so
//! results are bit-identical with 1 or many threads.

use crate::{Float, Shape};
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// Below this many multiply-adds a product op runs on the calling thread.
pub(crate) const PAR_MIN_MACS: usize = 1 << 16;

/// A row-major `rows × cols` view.
#[inline]
pub(crate) fn rm<T: Float>(data: &[T], rows: usize, cols: usize) -> MatRef<'_, T> {
    MatRef::from_row_major_slice(data, rows, cols)
}

/// A mutable row-major `rows × cols` view.
#[inline]
pub(crate) fn rm_mut<T: Float>(data: &mut [T], rows: usize, cols: usize) -> MatMut<'_, T> {
    MatMut::from_row_major_slice_mut(data, rows, cols)
}

/// dst (+)= lhs · rhs, sequential (the parallelism is across tasks).
#[inline]
pub(crate) fn gemm<T: Float>(dst: MatMut<'_, T>, accum: Accum, lhs: MatRef<'_, T>, rhs: MatRef<'_, T>) {
    faer::linalg::matmul::matmul(dst, accum, lhs, rhs, T::ONE, Par::Seq);
}

/// Runs `f(task, chunk)` over the fixed chunks of `chunk` elements of `data` (the last may be
/// shorter), in parallel when `parallel`.
pub(crate) fn for_each_chunk<T: Send>(
    data: &mut [T],
    chunk: usize,
    parallel: bool,
    f: impl Fn(usize, &mut [T]) + Sync + Send,
) {
    if parallel {
        data.par_chunks_mut(chunk).enumerate().for_each(|(i, c)| f(i, c));
    } else {
        data.chunks_mut(chunk).enumerate().for_each(|(i, c)| f(i, c));
    }
}

/// The dimensions of an ensemble product `x · w`: `w` is `[B,I,O]`, `x` is `[B,N,I]` or (shared
/// by the members) `[N,I]`. Returns (B, N, I, O, shared).
///
/// # Panics
/// If the shapes do not line up, naming the op.
#[track_caller]
pub(crate) fn ensemble_dims(op: &str, sx: &Shape, sw: &Shape) -> (usize, usize, usize, usize, bool) {
    assert!(sw.rank() == 3, "{op}: weights must be [B,I,O], got {sw}");
    let (nb, ni, no) = (sw.dim(0), sw.dim(1), sw.dim(2));
    let shared = sx.rank() == 2;
    let ok = if shared {
        sx.dim(1) == ni
    } else {
        sx.rank() == 3 && sx.dim(0) == nb && sx.dim(2) == ni
    };
    assert!(ok, "{op}: input {sx} does not match weights {sw}");
    (nb, sx.dims()[sx.rank() - 2], ni, no, shared)
}
