//! What the CPU inference paths of pretrained encoders share
//! ([`super::resnet::CpuResNet`], [`super::vit::CpuVit`]): buffers
//! reused from layer to layer and batch to batch, matrix products on faer's
//! kernels on the calling thread, and parameters read out of burn modules.

use burn::prelude::*;
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// Buffers of earlier layers and batches, reused for later layers' outputs
/// and patches: a fresh allocation of this size would be mapped anew and
/// fault in every page, and zeroing it would be another pass (together a
/// fifth of the time at 224 px before they were reused).
#[derive(Default)]
pub(crate) struct Buffers(Vec<Vec<f32>>);

impl Buffers {
    /// A buffer of `len` values, holding whatever it held before (zeros
    /// where it grew): callers overwrite every value. The smallest spare
    /// that holds them, else the largest, grown.
    pub(crate) fn take(&mut self, len: usize) -> Vec<f32> {
        let room = |i: usize| self.0[i].capacity();
        let fits = (0..self.0.len())
            .filter(|&i| room(i) >= len)
            .min_by_key(|&i| room(i));
        let pick = fits.or_else(|| (0..self.0.len()).max_by_key(|&i| room(i)));
        let mut buffer = pick.map(|i| self.0.swap_remove(i)).unwrap_or_default();
        if buffer.len() < len {
            buffer.resize(len, 0.0);
        }
        buffer.truncate(len);
        buffer
    }

    pub(crate) fn give(&mut self, buffer: Vec<f32>) {
        self.0.push(buffer);
    }
}

/// One set of [`Buffers`] per batch in flight, kept for the next batch.
#[derive(Default)]
pub(crate) struct Spares(std::sync::Mutex<Vec<Buffers>>);

impl Spares {
    /// A set left by an earlier batch, or a new one.
    pub(crate) fn lend(&self) -> Buffers {
        self.0
            .lock()
            .map(|mut s| s.pop())
            .ok()
            .flatten()
            .unwrap_or_default()
    }

    /// Keeps `buffers` for a later batch.
    pub(crate) fn keep(&self, buffers: Buffers) {
        if let Ok(mut spare) = self.0.lock() {
            spare.push(buffers);
        }
    }
}

/// `out[rows, n] = lhs[rows, depth] weight[depth, n]`, all row-major, on
/// the calling thread (callers run one batch per thread).
pub(crate) fn product(out: &mut [f32], lhs: &[f32], weight: &[f32], depth: usize, n: usize) {
    let rows = out.len() / n.max(1);
    matmul(
        MatMut::from_row_major_slice_mut(out, rows, n),
        Accum::Replace,
        MatRef::from_row_major_slice(lhs, rows, depth),
        MatRef::from_row_major_slice(weight, depth, n),
        1.0f32,
        Par::Seq,
    );
    gsr_core::avx::clear_upper_halves();
}

/// A parameter's values as f32.
pub(crate) fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, String> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| format!("{e:?}"))
}
