//! 2-D convolution (cross-correlation, as in every deep-learning library) over NCHW tensors,
//! by im2col and a faer product per image.
//!
//! With input `x` `[N,C,H,W]`, weights `w` `[F,C,KH,KW]`, bias `[F]`, stride s and zero padding p:
//! `y[n,f,i,j] = b[f] + Σ_{c,u,v} w[f,c,u,v] · x[n,c, s·i+u−p, s·j+v−p]`, with output size
//! `Ho = (H + 2p − KH)/s + 1` (and likewise `Wo`).

use crate::tape::{Backward, BackwardCtx};
use crate::{Float, Graph, Var};
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

/// Images per task; fixed so results do not depend on the thread count.
const IMAGES_PER_TASK: usize = 8;

/// Geometry of one convolution.
#[derive(Clone, Copy, Debug)]
struct Geometry {
    c: usize,
    h: usize,
    w: usize,
    f: usize,
    kh: usize,
    kw: usize,
    stride: usize,
    pad: usize,
    ho: usize,
    wo: usize,
}

impl Geometry {
    /// Columns of the im2col matrix: C·KH·KW.
    fn patch(&self) -> usize {
        self.c * self.kh * self.kw
    }
    /// Output pixels per image: Ho·Wo.
    fn pixels(&self) -> usize {
        self.ho * self.wo
    }
    /// The input pixel read by output pixel (i, j) at kernel offset (u, v), if inside the image.
    #[inline]
    fn source(&self, i: usize, j: usize, u: usize, v: usize) -> Option<(usize, usize)> {
        let y = (i * self.stride + u).checked_sub(self.pad)?;
        let x = (j * self.stride + v).checked_sub(self.pad)?;
        (y < self.h && x < self.w).then_some((y, x))
    }
}

/// cols[(i·Wo + j), (c·KH + u)·KW + v] = x[c, s·i+u−p, s·j+v−p] (0 in the padding).
fn im2col<T: Float>(g: &Geometry, img: &[T], cols: &mut [T]) {
    let patch = g.patch();
    if g.pad == 0 && g.kw > 0 {
        unpadded_runs(g, |col, at| {
            copy_run(&mut cols[col..][..g.kw], &img[at..][..g.kw])
        });
        return;
    }
    for i in 0..g.ho {
        for j in 0..g.wo {
            let row = &mut cols[(i * g.wo + j) * patch..][..patch];
            for c in 0..g.c {
                for u in 0..g.kh {
                    for v in 0..g.kw {
                        row[(c * g.kh + u) * g.kw + v] = match g.source(i, j, u, v) {
                            Some((y, x)) => img[(c * g.h + y) * g.w + x],
                            None => T::ZERO,
                        };
                    }
                }
            }
        }
    }
}

/// Without padding every tap is inside the image, so each (output pixel, c, u) is a run of KW
/// consecutive input pixels: calls `f(column offset, image offset)` of every run, pixels in
/// order, then c, u (the im2col row's order).
#[inline(always)]
fn unpadded_runs(g: &Geometry, mut f: impl FnMut(usize, usize)) {
    let mut col = 0;
    for i in 0..g.ho {
        for j in 0..g.wo {
            for c in 0..g.c {
                for u in 0..g.kh {
                    f(col, (c * g.h + i * g.stride + u) * g.w + j * g.stride);
                    col += g.kw;
                }
            }
        }
    }
}

/// `dst = src` for a kernel row: 3 taps (the map encoder's) as one fixed-size move, which a
/// `copy_from_slice` of a run this short would turn into a `memcpy` call.
#[inline(always)]
fn copy_run<T: Float>(dst: &mut [T], src: &[T]) {
    match (<&mut [T; 3]>::try_from(&mut *dst), <&[T; 3]>::try_from(src)) {
        (Ok(d), Ok(s)) => *d = *s,
        _ => dst.copy_from_slice(src),
    }
}

/// The adjoint of [`im2col`]: scatter-add columns back into an image gradient.
fn col2im<T: Float>(g: &Geometry, cols: &[T], img: &mut [T]) {
    let patch = g.patch();
    if g.pad == 0 && g.kw > 0 {
        // The same runs, added in the same order as the loops below (pixels, then c, u, v).
        unpadded_runs(g, |col, at| {
            for (d, &v) in img[at..][..g.kw].iter_mut().zip(&cols[col..][..g.kw]) {
                *d += v;
            }
        });
        return;
    }
    for i in 0..g.ho {
        for j in 0..g.wo {
            let row = &cols[(i * g.wo + j) * patch..][..patch];
            for c in 0..g.c {
                for u in 0..g.kh {
                    for v in 0..g.kw {
                        if let Some((y, x)) = g.source(i, j, u, v) {
                            img[(c * g.h + y) * g.w + x] += row[(c * g.kh + u) * g.kw + v];
                        }
                    }
                }
            }
        }
    }
}

struct Conv2dBackward {
    geom: Geometry,
    has_bias: bool,
}

impl<T: Float> Backward<T> for Conv2dBackward {
    fn name(&self) -> &'static str {
        "conv2d"
    }

    fn backward(&self, ctx: &mut BackwardCtx<'_, T>) {
        let g = self.geom;
        let (x, w, gy) = (ctx.input(0), ctx.input(1), ctx.grad_output());
        let n = x.dims()[0];
        let (chw, fpix, patch, pix) = (g.c * g.h * g.w, g.f * g.pixels(), g.patch(), g.pixels());
        let wm = MatRef::from_row_major_slice(w.data(), g.f, patch);
        if ctx.wants_grad(0) {
            // ∂L/∂x = col2im(G_nᵀ W): each output pixel sends its gradient back through the kernel.
            let gx = ctx.grad_mut(0).data_mut();
            gx.par_chunks_mut(IMAGES_PER_TASK * chw)
                .enumerate()
                .for_each(|(t, dst)| {
                    let mut cols = vec![T::ZERO; pix * patch];
                    for (k, img) in dst.chunks_mut(chw).enumerate() {
                        let s = t * IMAGES_PER_TASK + k;
                        let gyn = MatRef::from_row_major_slice(&gy.data()[s * fpix..][..fpix], g.f, pix);
                        let cm = MatMut::from_row_major_slice_mut(&mut cols, pix, patch);
                        faer::linalg::matmul::matmul(
                            cm,
                            Accum::Replace,
                            gyn.transpose(),
                            wm,
                            T::ONE,
                            Par::Seq,
                        );
                        col2im(&g, &cols, img);
                    }
                });
        }
        if ctx.wants_grad(1) || (self.has_bias && ctx.wants_grad(2)) {
            // ∂L/∂w = Σ_n G_n · cols_n, ∂L/∂b[f] = Σ_{n,i,j} G[n,f,i,j]; partial sums per fixed
            // image block, then added in block order (deterministic).
            let blocks = n.div_ceil(IMAGES_PER_TASK);
            let partials: Vec<(Vec<T>, Vec<T>)> = (0..blocks)
                .into_par_iter()
                .map(|t| {
                    let mut gw = vec![T::ZERO; g.f * patch];
                    let mut gb = vec![T::ZERO; g.f];
                    let mut cols = vec![T::ZERO; pix * patch];
                    for s in t * IMAGES_PER_TASK..((t + 1) * IMAGES_PER_TASK).min(n) {
                        im2col(&g, &x.data()[s * chw..][..chw], &mut cols);
                        let gyn_data = &gy.data()[s * fpix..][..fpix];
                        let gyn = MatRef::from_row_major_slice(gyn_data, g.f, pix);
                        let cm = MatRef::from_row_major_slice(&cols, pix, patch);
                        let gwm = MatMut::from_row_major_slice_mut(&mut gw, g.f, patch);
                        faer::linalg::matmul::matmul(gwm, Accum::Add, gyn, cm, T::ONE, Par::Seq);
                        for (f, b) in gb.iter_mut().enumerate() {
                            *b += gyn_data[f * pix..][..pix].iter().copied().sum::<T>();
                        }
                    }
                    (gw, gb)
                })
                .collect();
            if ctx.wants_grad(1) {
                let acc = ctx.grad_mut(1).data_mut();
                for (gw, _) in &partials {
                    for (a, &v) in acc.iter_mut().zip(gw) {
                        *a += v;
                    }
                }
            }
            if self.has_bias && ctx.wants_grad(2) {
                let acc = ctx.grad_mut(2).data_mut();
                for (_, gb) in &partials {
                    for (a, &v) in acc.iter_mut().zip(gb) {
                        *a += v;
                    }
                }
            }
        }
    }
}

impl<T: Float> Graph<T> {
    /// 2-D convolution of `x` `[N,C,H,W]` with `w` `[F,C,KH,KW]` and optional bias `[F]`,
    /// stride `stride`, zero padding `padding` on every side; the result is `[N,F,Ho,Wo]`.
    /// ∂/∂w = Σₙ Gₙ·im2col(xₙ), ∂/∂x = col2im(Gₙᵀ·W), ∂/∂b = Σ G over images and pixels.
    ///
    /// # Panics
    /// If the shapes do not match, the stride is 0, or the kernel exceeds the padded input.
    #[track_caller]
    pub fn conv2d(&mut self, x: Var, w: Var, bias: Option<Var>, stride: usize, padding: usize) -> Var {
        let (sx, sw) = (self.shape(x), self.shape(w));
        assert!(
            sx.rank() == 4 && sw.rank() == 4 && sx.dim(1) == sw.dim(1),
            "conv2d: input {sx} (NCHW) and weights {sw} (FCHW) do not match"
        );
        assert!(stride >= 1, "conv2d: stride must be ≥ 1");
        let (n, c, h, wd) = (sx.dim(0), sx.dim(1), sx.dim(2), sx.dim(3));
        let (f, kh, kw) = (sw.dim(0), sw.dim(2), sw.dim(3));
        assert!(
            h + 2 * padding >= kh && wd + 2 * padding >= kw,
            "conv2d: kernel {kh}×{kw} larger than padded input {sx} (padding {padding})"
        );
        if let Some(b) = bias {
            let sb = self.shape(b);
            assert!(sb.dims() == [f], "conv2d: bias {sb} does not match {f} filters");
        }
        let geom = Geometry {
            c,
            h,
            w: wd,
            f,
            kh,
            kw,
            stride,
            pad: padding,
            ho: (h + 2 * padding - kh) / stride + 1,
            wo: (wd + 2 * padding - kw) / stride + 1,
        };
        let (chw, fpix, patch, pix) = (c * h * wd, f * geom.pixels(), geom.patch(), geom.pixels());
        // Every output element is written by its image's product (Accum::Replace).
        let mut out = self.alloc_any(&[n, f, geom.ho, geom.wo]);
        {
            let xd = self.value(x).data();
            let wm = MatRef::from_row_major_slice(self.value(w).data(), f, patch);
            let bd = bias.map(|b| self.value(b).data());
            out.data_mut()
                .par_chunks_mut(IMAGES_PER_TASK * fpix)
                .enumerate()
                .for_each(|(t, dst)| {
                    let mut cols = vec![T::ZERO; pix * patch];
                    for (k, yn) in dst.chunks_mut(fpix).enumerate() {
                        let s = t * IMAGES_PER_TASK + k;
                        im2col(&geom, &xd[s * chw..][..chw], &mut cols);
                        let cm = MatRef::from_row_major_slice(&cols, pix, patch);
                        let ym = MatMut::from_row_major_slice_mut(yn, f, pix);
                        faer::linalg::matmul::matmul(
                            ym,
                            Accum::Replace,
                            wm,
                            cm.transpose(),
                            T::ONE,
                            Par::Seq,
                        );
                        if let Some(bd) = bd {
                            for (row, &b) in yn.chunks_mut(pix).zip(bd) {
                                for y in row {
                                    *y += b;
                                }
                            }
                        }
                    }
                });
        }
        let op = Conv2dBackward {
            geom,
            has_bias: bias.is_some(),
        };
        match bias {
            Some(b) => self.push_op(out, &[x, w, b], op),
            None => self.push_op(out, &[x, w], op),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Geometry, col2im, im2col};
    use crate::testing::{check, uniform};
    use crate::{Graph, Tensor};

    #[test]
    fn conv2d_matches_finite_differences() {
        // (input NCHW, weights FCHW, stride, padding)
        let cases: [(&[usize], &[usize], usize, usize); 5] = [
            (&[2, 3, 7, 6], &[4, 3, 3, 3], 1, 0),
            (&[2, 2, 8, 8], &[3, 2, 3, 3], 2, 1),
            (&[1, 1, 9, 7], &[2, 1, 3, 2], 2, 0),
            (&[3, 2, 5, 5], &[1, 2, 1, 1], 1, 2),
            (&[10, 1, 6, 6], &[2, 1, 3, 3], 2, 1),
        ];
        for (k, (sx, sw, stride, pad)) in cases.into_iter().enumerate() {
            let x = uniform(sx, -1.0, 1.0, 20 + k as u64);
            let w = uniform(sw, -1.0, 1.0, 30 + k as u64);
            let b = uniform(&[sw[0]], -1.0, 1.0, 40 + k as u64);
            check(
                |g, v| g.conv2d(v[0], v[1], Some(v[2]), stride, pad),
                &[&x, &w, &b],
            );
            check(|g, v| g.conv2d(v[0], v[1], None, stride, pad), &[&x, &w]);
        }
    }

    #[test]
    fn unpadded_im2col_and_col2im_equal_the_general_loops() {
        // The unpadded fast paths against the per-tap loops (through `source`), exactly.
        for (c, h, w, kh, kw, stride) in [(3, 7, 6, 3, 3, 1), (1, 9, 7, 3, 2, 2), (8, 15, 15, 3, 3, 2)] {
            let g = Geometry {
                c,
                h,
                w,
                f: 1,
                kh,
                kw,
                stride,
                pad: 0,
                ho: (h - kh) / stride + 1,
                wo: (w - kw) / stride + 1,
            };
            let img = uniform(&[c * h * w], -1.0, 1.0, 7);
            let (patch, pix) = (g.patch(), g.pixels());
            let mut fast = vec![0.0; pix * patch];
            im2col(&g, img.data(), &mut fast);
            let mut slow = vec![0.0; pix * patch];
            let mut grad = vec![0.5; c * h * w];
            let cols = uniform(&[pix * patch], -1.0, 1.0, 8);
            for i in 0..g.ho {
                for j in 0..g.wo {
                    for cc in 0..c {
                        for u in 0..kh {
                            for v in 0..kw {
                                let (y, x) = g.source(i, j, u, v).unwrap();
                                let k = (i * g.wo + j) * patch + (cc * kh + u) * kw + v;
                                slow[k] = img.data()[(cc * h + y) * w + x];
                                grad[(cc * h + y) * w + x] += cols.data()[k];
                            }
                        }
                    }
                }
            }
            assert_eq!(fast, slow);
            let mut fast_grad = vec![0.5; c * h * w];
            col2im(&g, cols.data(), &mut fast_grad);
            assert_eq!(fast_grad, grad);
        }
    }

    #[test]
    fn conv2d_output_size_and_value() {
        // A 3×3 all-ones kernel over a 4×4 ramp with stride 2 and padding 1 → 2×2 output.
        let mut g = Graph::<f64>::untracked();
        let x = g.constant(Tensor::from_fn(&[1, 1, 4, 4], |i| i as f64));
        let w = g.constant(Tensor::full(&[1, 1, 3, 3], 1.0));
        let y = g.conv2d(x, w, None, 2, 1);
        assert_eq!(g.shape(y).dims(), &[1, 1, 2, 2]);
        // Top-left window covers rows −1..=1, cols −1..=1: 0+1+4+5 = 10.
        // Top-right covers rows −1..=1, cols 1..=3: 1+2+3+5+6+7 = 24.
        assert_eq!(g.value(y).data()[..2], [10.0, 24.0]);
    }
}
