//! A small free list of buffers owned by a [`Graph`](crate::Graph), so a training loop that
//! resets its graph every step reuses the same memory instead of returning large blocks to the
//! system allocator and faulting them in again (which, with several threads, also costs TLB
//! shootdowns on every step).

use crate::Float;

/// Buffers kept at most; beyond this the smallest is dropped.
const MAX_BUFFERS: usize = 256;

pub(crate) struct Pool<T> {
    free: Vec<Vec<T>>,
}

impl<T: Float> Pool<T> {
    pub(crate) fn new() -> Self {
        Pool { free: Vec::new() }
    }

    /// A zeroed buffer of `len` elements, reusing the smallest free buffer that is large enough.
    pub(crate) fn zeroed(&mut self, len: usize) -> Vec<T> {
        let mut buf = self.any(len);
        buf.fill(T::ZERO);
        buf
    }

    /// A buffer of `len` elements with unspecified (but initialized) contents, for outputs that
    /// are overwritten entirely.
    pub(crate) fn any(&mut self, len: usize) -> Vec<T> {
        let best = self
            .free
            .iter()
            .enumerate()
            .filter(|(_, b)| b.capacity() >= len)
            .min_by_key(|(_, b)| b.capacity())
            .map(|(i, _)| i);
        let mut buf = match best {
            Some(i) => self.free.swap_remove(i),
            None => Vec::with_capacity(len),
        };
        // Keep old contents where they exist: only growth is filled.
        buf.truncate(len);
        buf.resize(len, T::ZERO);
        buf
    }

    /// Returns a buffer for reuse.
    pub(crate) fn give(&mut self, buf: Vec<T>) {
        if buf.capacity() == 0 {
            return;
        }
        self.free.push(buf);
        if self.free.len() > MAX_BUFFERS {
            let smallest = (0..self.free.len())
                .min_by_key(|&i| self.free[i].capacity())
                .expect("non-empty");
            self.free.swap_remove(smallest);
        }
    }
}
