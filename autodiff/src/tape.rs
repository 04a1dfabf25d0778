//! The tape: leaves, recorded ops, and the reverse walk that turns a scalar loss into gradients.
//!
//! A [`Graph`] is an append-only list of nodes (a Wengert list). Each node holds its value and,
//! when some input needs a gradient, the op's [`Backward`] implementation plus its parents. Node
//! ids grow in evaluation order, so walking the list backwards visits every node after all of its
//! consumers: that is the whole reverse-mode algorithm. The driver knows no op; each op's
//! backward lives beside its forward in `ops/`.

use crate::pool::Pool;
use crate::{Error, Float, Shape, Tensor};
use std::cell::RefCell;

/// A handle to a value recorded in a [`Graph`]. Cheap to copy; only meaningful for its graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Var(pub(crate) usize);

impl Var {
    /// The node's position in its graph (evaluation order).
    pub fn index(self) -> usize {
        self.0
    }
}

/// The backward half of an op: turns the gradient of the op's output into gradients of its
/// inputs. Implementations store only what they need beyond the input and output values, which
/// the [`BackwardCtx`] provides.
pub trait Backward<T: Float>: Send + Sync {
    /// Name used in error messages (e.g. `"matmul"`).
    fn name(&self) -> &'static str;
    /// Accumulate ∂L/∂input for every input that wants a gradient.
    fn backward(&self, ctx: &mut BackwardCtx<'_, T>);
}

struct Node<T: Float> {
    value: Tensor<T>,
    requires_grad: bool,
    /// Present only for recorded ops.
    op: Option<(Box<dyn Backward<T>>, Vec<usize>)>,
}

/// What an op's backward sees: its output's value and gradient, its inputs' values, and
/// accumulators for its inputs' gradients.
pub struct BackwardCtx<'a, T: Float> {
    nodes: &'a [Node<T>],
    parents: &'a [usize],
    output: &'a Tensor<T>,
    grad_output: &'a Tensor<T>,
    grads: &'a mut [Option<Tensor<T>>],
    pool: &'a RefCell<Pool<T>>,
}

impl<'a, T: Float> BackwardCtx<'a, T> {
    /// Value of input `i`.
    #[inline]
    pub fn input(&self, i: usize) -> &'a Tensor<T> {
        &self.nodes[self.parents[i]].value
    }

    /// Value of the op's output.
    #[inline]
    pub fn output(&self) -> &'a Tensor<T> {
        self.output
    }

    /// ∂L/∂output.
    #[inline]
    pub fn grad_output(&self) -> &'a Tensor<T> {
        self.grad_output
    }

    /// Number of inputs.
    #[inline]
    pub fn num_inputs(&self) -> usize {
        self.parents.len()
    }

    /// Whether input `i` needs a gradient (skip its computation otherwise).
    #[inline]
    pub fn wants_grad(&self, i: usize) -> bool {
        self.nodes[self.parents[i]].requires_grad
    }

    /// The gradient accumulator of input `i`, zero-initialized on first use; ops add into it.
    pub fn grad_mut(&mut self, i: usize) -> &mut Tensor<T> {
        let id = self.parents[i];
        let dims = self.nodes[id].value.dims();
        let pool = self.pool;
        self.grads[id]
            .get_or_insert_with(|| Tensor::from_vec(dims, pool.borrow_mut().zeroed(dims.iter().product())))
    }

    /// A zeroed scratch buffer from the graph's pool; hand it back with [`BackwardCtx::recycle`].
    pub fn scratch(&self, len: usize) -> Vec<T> {
        self.pool.borrow_mut().zeroed(len)
    }

    /// A scratch buffer with unspecified contents, for temporaries the op overwrites entirely.
    pub fn scratch_any(&self, len: usize) -> Vec<T> {
        self.pool.borrow_mut().any(len)
    }

    /// The gradient accumulator of input `i` and whether it was just created: a fresh
    /// accumulator has unspecified contents and must be overwritten, not added to (saves the
    /// zero fill before a product with `Accum::Replace`).
    pub fn grad_for_write(&mut self, i: usize) -> (&mut Tensor<T>, bool) {
        let id = self.parents[i];
        let fresh = self.grads[id].is_none();
        if fresh {
            let dims = self.nodes[id].value.dims();
            let buf = self.pool.borrow_mut().any(dims.iter().product());
            self.grads[id] = Some(Tensor::from_vec(dims, buf));
        }
        (self.grads[id].as_mut().expect("just set"), fresh)
    }

    /// Returns a scratch buffer (or any buffer no longer needed) to the graph's pool.
    pub fn recycle(&self, buf: Vec<T>) {
        self.pool.borrow_mut().give(buf);
    }

    /// Add a finished gradient tensor into input `i`'s accumulator (moved in on first use).
    ///
    /// # Panics
    /// If `g` does not have the input's shape.
    #[track_caller]
    pub fn accumulate(&mut self, i: usize, g: Tensor<T>) {
        let id = self.parents[i];
        let shape = *self.nodes[id].value.shape();
        assert_eq!(
            *g.shape(),
            shape,
            "gradient of shape {} for an input of shape {}",
            g.shape(),
            shape
        );
        match &mut self.grads[id] {
            Some(acc) => {
                acc.add_assign(&g);
                self.pool.borrow_mut().give(g.into_vec());
            }
            slot @ None => *slot = Some(g),
        }
    }
}

/// The gradients of a loss with respect to every leaf that requires a gradient.
pub struct Gradients<T: Float> {
    grads: Vec<Option<Tensor<T>>>,
}

impl<T: Float> Gradients<T> {
    /// ∂L/∂leaf, or `None` if the loss does not depend on it (or it is a constant).
    pub fn get(&self, leaf: Var) -> Option<&Tensor<T>> {
        self.grads.get(leaf.0).and_then(|g| g.as_ref())
    }

    /// ∂L/∂leaf, moved out.
    pub fn take(&mut self, leaf: Var) -> Option<Tensor<T>> {
        self.grads.get_mut(leaf.0).and_then(|g| g.take())
    }
}

/// A computation graph over tensors of element type `T`.
///
/// ```
/// use autodiff::{Graph, Tensor};
/// let mut g = Graph::<f64>::new();
/// let x = g.param(Tensor::from_vec(&[2], vec![1.0, 2.0]));
/// let y = g.square(x);
/// let loss = g.sum(y);                 // L = Σ xᵢ²
/// let grads = g.backward(loss).unwrap();
/// assert_eq!(grads.get(x).unwrap().data(), &[2.0, 4.0]); // ∂L/∂x = 2x
/// ```
pub struct Graph<T: Float> {
    nodes: Vec<Node<T>>,
    tracking: bool,
    recorded: usize,
    pool: RefCell<Pool<T>>,
}

impl<T: Float> Default for Graph<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Float> Graph<T> {
    /// A graph that records ops whose inputs need gradients.
    pub fn new() -> Self {
        Graph {
            nodes: Vec::new(),
            tracking: true,
            recorded: 0,
            pool: RefCell::new(Pool::new()),
        }
    }

    /// A graph that records nothing: every op only computes its value, parameters are treated as
    /// constants, and [`Graph::backward`] returns no gradients. For evaluation and inference.
    pub fn untracked() -> Self {
        Graph {
            tracking: false,
            ..Self::new()
        }
    }

    /// Forgets every node but keeps their tensor buffers for reuse: a training loop builds its
    /// graph, steps, and resets it, and in steady state every value and gradient buffer comes
    /// from the pool; each recorded op still allocates its small backward record (a boxed
    /// closure and its parent list). Vars of earlier passes become invalid.
    pub fn reset(&mut self) {
        let pool = self.pool.get_mut();
        for node in self.nodes.drain(..) {
            pool.give(node.value.into_vec());
        }
        self.recorded = 0;
    }

    /// Hands the buffers of finished gradients back to the graph for reuse.
    pub fn recycle(&self, grads: Gradients<T>) {
        let mut pool = self.pool.borrow_mut();
        for g in grads.grads.into_iter().flatten() {
            pool.give(g.into_vec());
        }
    }

    /// Hands one tensor's buffer back to the graph for reuse.
    pub fn recycle_tensor(&self, t: Tensor<T>) {
        self.pool.borrow_mut().give(t.into_vec());
    }

    /// A zeroed tensor whose memory comes from the graph's pool (for op outputs).
    pub fn alloc(&self, dims: &[usize]) -> Tensor<T> {
        Tensor::from_vec(dims, self.pool.borrow_mut().zeroed(dims.iter().product()))
    }

    /// A tensor from the graph's pool with unspecified contents, for outputs written entirely.
    pub fn alloc_any(&self, dims: &[usize]) -> Tensor<T> {
        Tensor::from_vec(dims, self.pool.borrow_mut().any(dims.iter().product()))
    }

    /// A parameter leaf holding a copy of `value`, in pooled memory (no allocation in steady
    /// state, unlike `param(value.clone())`).
    pub fn param_copy(&mut self, value: &Tensor<T>) -> Var {
        let mut t = self.alloc_any(value.dims());
        t.data_mut().copy_from_slice(value.data());
        self.param(t)
    }

    /// A constant leaf holding a copy of `value`, in pooled memory.
    pub fn constant_copy(&mut self, value: &Tensor<T>) -> Var {
        let mut t = self.alloc_any(value.dims());
        t.data_mut().copy_from_slice(value.data());
        self.constant(t)
    }

    /// Whether this graph records ops.
    pub fn is_tracking(&self) -> bool {
        self.tracking
    }

    /// Number of ops recorded for the backward pass so far.
    pub fn recorded_ops(&self) -> usize {
        self.recorded
    }

    /// Number of nodes (leaves and op outputs) held.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// True when nothing has been added yet.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// A leaf that receives a gradient (a trainable parameter or an input to differentiate).
    pub fn param(&mut self, value: Tensor<T>) -> Var {
        let requires_grad = self.tracking;
        self.push_leaf(value, requires_grad)
    }

    /// A leaf that never receives a gradient (data, targets).
    pub fn constant(&mut self, value: Tensor<T>) -> Var {
        self.push_leaf(value, false)
    }

    /// The value of a node.
    #[inline]
    pub fn value(&self, v: Var) -> &Tensor<T> {
        &self.nodes[v.0].value
    }

    /// The shape of a node's value.
    #[inline]
    pub fn shape(&self, v: Var) -> Shape {
        *self.nodes[v.0].value.shape()
    }

    /// Whether a node's gradient is wanted (it is a param or depends on one).
    #[inline]
    pub fn requires_grad(&self, v: Var) -> bool {
        self.nodes[v.0].requires_grad
    }

    /// True when the op about to be built on `inputs` will be recorded, so its forward should
    /// save what its backward needs.
    #[inline]
    pub fn needs_grad(&self, inputs: &[Var]) -> bool {
        self.tracking && inputs.iter().any(|&v| self.nodes[v.0].requires_grad)
    }

    fn push_leaf(&mut self, value: Tensor<T>, requires_grad: bool) -> Var {
        self.nodes.push(Node {
            value,
            requires_grad,
            op: None,
        });
        Var(self.nodes.len() - 1)
    }

    /// Add an op's output. The backward is recorded only when some input needs a gradient;
    /// otherwise it is dropped and the node is a constant.
    pub fn push_op(&mut self, value: Tensor<T>, inputs: &[Var], op: impl Backward<T> + 'static) -> Var {
        if self.needs_grad(inputs) {
            self.recorded += 1;
            self.nodes.push(Node {
                value,
                requires_grad: true,
                op: Some((Box::new(op), inputs.iter().map(|v| v.0).collect())),
            });
            Var(self.nodes.len() - 1)
        } else {
            self.push_leaf(value, false)
        }
    }

    /// Reverse-mode sweep from a scalar `loss`: ∂loss/∂leaf for every leaf that requires a
    /// gradient.
    ///
    /// # Errors
    /// [`Error::NotScalar`] if `loss` has more than one element, [`Error::NonFiniteLoss`] if it
    /// is NaN or infinite, [`Error::NonFiniteGradient`] naming the first op (in the reverse walk)
    /// whose backward produced a NaN or infinite gradient.
    pub fn backward(&self, loss: Var) -> Result<Gradients<T>, Error> {
        let loss_value = &self.nodes[loss.0].value;
        if loss_value.numel() != 1 {
            return Err(Error::NotScalar {
                shape: loss_value.dims().to_vec(),
            });
        }
        let l = loss_value.item();
        if !l.is_finite() {
            return Err(Error::NonFiniteLoss { value: l.to_f64() });
        }
        if !self.nodes[loss.0].requires_grad {
            let grads = (0..=loss.0).map(|_| None).collect();
            return Ok(Gradients { grads });
        }
        // Checking every intermediate gradient would cost a pass over each; check the leaves'
        // gradients instead, and only if one is not finite sweep again, checking after every op,
        // to name the op that produced it (the sweep is deterministic, so it finds the same one).
        let grads = self.sweep(loss, false)?;
        if grads.iter().flatten().all(Tensor::all_finite) {
            return Ok(Gradients { grads });
        }
        self.sweep(loss, true)?;
        unreachable!("a non-finite leaf gradient must come from some op's backward")
    }

    /// One reverse sweep; with `check_each`, stops at the first op whose backward leaves a
    /// non-finite gradient in one of its inputs.
    fn sweep(&self, loss: Var, check_each: bool) -> Result<Vec<Option<Tensor<T>>>, Error> {
        let mut grads: Vec<Option<Tensor<T>>> = (0..=loss.0).map(|_| None).collect();
        let mut seed = self.alloc(self.nodes[loss.0].value.dims());
        seed.data_mut().fill(T::ONE);
        grads[loss.0] = Some(seed);
        for id in (0..=loss.0).rev() {
            let node = &self.nodes[id];
            let Some((op, parents)) = &node.op else {
                continue;
            };
            // Intermediate gradients go back to the pool as soon as they have been propagated.
            let Some(grad_output) = grads[id].take() else {
                continue;
            };
            let (below, _) = grads.split_at_mut(id);
            let mut ctx = BackwardCtx {
                nodes: &self.nodes,
                parents,
                output: &node.value,
                grad_output: &grad_output,
                grads: below,
                pool: &self.pool,
            };
            op.backward(&mut ctx);
            self.pool.borrow_mut().give(grad_output.into_vec());
            if check_each
                && parents
                    .iter()
                    .any(|&p| below[p].as_ref().is_some_and(|g| !g.all_finite()))
            {
                return Err(Error::NonFiniteGradient {
                    op: op.name(),
                    node: id,
                });
            }
        }
        Ok(grads)
    }
}
