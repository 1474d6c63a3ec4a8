//! faer's f32 GEMM rate on this machine: `n × n × n` products through
//! [`nestdex_nn::matmul_f32`] at 1 and 2 threads (best of `reps` after one warm-up), printed as
//! one JSON line per thread count. The denominator of the arithmetic limits in
//! `docs/benchmarks.md` (with PyTorch's rate from `benches/peers/gemm_rate.py`, same run).
//!
//! ```text
//! cargo run --release -p nestdex-nn --example gemm_rate -- 2048 5
//! ```

use faer::{Accum, Mat, Par};

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(2048);
    let reps: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(5);
    let a = Mat::<f32>::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 17) as f32 * 0.01);
    let b = Mat::<f32>::from_fn(n, n, |i, j| ((i * 5 + j * 11) % 13) as f32 * 0.01);
    let mut c = Mat::<f32>::zeros(n, n);
    for threads in [1usize, 2] {
        let par = match std::num::NonZeroUsize::new(threads) {
            Some(t) if threads > 1 => Par::Rayon(t),
            _ => Par::Seq,
        };
        let mut best = f64::INFINITY;
        for _ in 0..=reps {
            let t0 = std::time::Instant::now();
            nestdex_nn::matmul_f32(c.as_mut(), Accum::Replace, a.as_ref(), b.as_ref(), 1.0, par);
            best = best.min(t0.elapsed().as_secs_f64());
        }
        let gflops = 2.0 * (n as f64).powi(3) / best / 1e9;
        println!(
            "{{\"peer\": \"faer\", \"n\": {n}, \"threads\": {threads}, \"seconds\": {best:.4}, \"gflops\": {gflops:.1}}}"
        );
    }
}
