//! The AVX registers' upper halves after faer's matrix products.
//!
//! faer 0.24 multiplies matrices on x86-64 with the hand-written assembly
//! kernels of `private-gemm-x86` 0.1.22, which return without `vzeroupper`.
//! Code compiled for baseline x86-64 (SSE instructions, as this workspace
//! builds everything outside run-time dispatched kernels) that runs next on
//! the same thread then pays a state-transition penalty on CPUs that have
//! one. On the 2-core AMD EPYC machine of docs/BENCHMARKS.md the softmax
//! that follows each attention product of the ViT's CPU path ran about 30x
//! slower (`expf` 130 ns a value instead of 4). Every faer product whose
//! result scalar code goes on to read is followed by [`clear_upper_halves`].

/// Executes `vzeroupper` where the CPU has AVX (a no-op elsewhere): marks
/// the upper halves of the vector registers clean, as compilers do at the
/// end of every function that uses them (see the module docs).
pub fn clear_upper_halves() {
    #[cfg(target_arch = "x86_64")]
    if let Some(v3) = pulp::x86::V3::try_new() {
        v3.avx._mm256_zeroupper();
    }
}

/// [`clear_upper_halves`] on the calling thread and every thread of the
/// current rayon pool, after a product that ran on the pool.
pub fn clear_upper_halves_everywhere() {
    clear_upper_halves();
    rayon::broadcast(|_| clear_upper_halves());
}
