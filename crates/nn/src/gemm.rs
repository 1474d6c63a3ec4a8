//! faer's f32 matrix product, leaving the vector registers as the rest of the program expects.
//!
//! faer's AVX micro-kernels return with the upper halves of the YMM registers in use. Until
//! something clears them, every switch between VEX-encoded code (glibc's `expf`, `sinf`, …,
//! selected for this CPU) and the legacy-SSE code a portable Rust build emits pays a
//! state-transition penalty: on the 2-vCPU EPYC machine of `docs/benchmarks.md` a softmax loop
//! over 640 000 values took 3.5 ms before one 100 × 16 × 100 faer product and 76 ms after it
//! (`crates/nn/examples/attn_probe.rs`). [`matmul_f32`] clears them after each product.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// `dst ← (accum == Add ? dst : 0) + alpha · lhs · rhs` with faer, then clears the upper halves
/// of the vector registers (see the module notes). Panics, as faer's `matmul` does, when the
/// shapes do not agree.
pub fn matmul_f32(
    dst: MatMut<'_, f32>,
    accum: Accum,
    lhs: MatRef<'_, f32>,
    rhs: MatRef<'_, f32>,
    alpha: f32,
    par: Par,
) {
    matmul(dst, accum, lhs, rhs, alpha, par);
    clear_upper_registers();
}

/// Executes `vzeroupper` where the CPU has AVX (a no-op elsewhere).
#[inline]
pub fn clear_upper_registers() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        #[allow(unsafe_code)]
        // SAFETY: the CPU supports AVX (checked on the line above), which is the only
        // requirement of `_mm256_zeroupper`; it zeroes bits 128..256 of the YMM registers,
        // which hold no live values across this call (compiled code never keeps a YMM value
        // live across a call to a function it does not inline, and this one is not AVX code).
        unsafe {
            std::arch::x86_64::_mm256_zeroupper();
        }
    }
}
