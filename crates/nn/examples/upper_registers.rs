//! Why [`nestdex_nn::matmul_f32`] clears the upper halves of the vector registers after faer's
//! product: times one softmax loop over 640 000 values (glibc's `expf` per value) before any
//! product, after a plain `faer::linalg::matmul::matmul`, and after `matmul_f32`, then the fused
//! attention operation against candle's composite on the tiny outer policy's decoder shape.
//!
//! ```sh
//! cargo run --release -p nestdex-nn --example upper_registers
//! ```

use std::time::Instant;

use candle_core::{Device, Tensor};
use faer::{Accum, MatMut, MatRef, Par};

/// Milliseconds for a row-wise softmax over `rows` rows of 100 values.
fn softmax_ms(rows: usize) -> f64 {
    let mut x: Vec<f32> = (0..rows * 100)
        .map(|i| ((i % 100) as f32 * 0.37).sin() * 3.0)
        .collect();
    let t = Instant::now();
    for r in x.chunks_exact_mut(100) {
        let m = r.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut s = 0f32;
        for v in r.iter_mut() {
            *v = (*v - m).exp();
            s += *v;
        }
        let inv = 1.0 / s;
        r.iter_mut().for_each(|v| *v *= inv);
    }
    std::hint::black_box(&x);
    t.elapsed().as_secs_f64() * 1e3
}

fn main() -> candle_core::Result<()> {
    let a = vec![0.5f32; 100 * 16];
    let mut c = vec![0f32; 100 * 100];
    let lhs = MatRef::from_row_major_slice(&a, 100, 16);
    println!(
        "softmax, before any product:      {:.2} ms",
        softmax_ms(6400)
    );
    faer::linalg::matmul::matmul(
        MatMut::from_row_major_slice_mut(&mut c, 100, 100),
        Accum::Replace,
        lhs,
        lhs.transpose(),
        1.0,
        Par::Seq,
    );
    println!(
        "softmax, after faer's matmul:     {:.2} ms",
        softmax_ms(6400)
    );
    nestdex_nn::matmul_f32(
        MatMut::from_row_major_slice_mut(&mut c, 100, 100),
        Accum::Replace,
        lhs,
        lhs.transpose(),
        1.0,
        Par::Seq,
    );
    println!(
        "softmax, after matmul_f32:        {:.2} ms",
        softmax_ms(6400)
    );

    let dev = Device::Cpu;
    for (tq, tk) in [(100usize, 100usize), (100, 17)] {
        let q = Tensor::randn(0f32, 1.0, (16, tq, 64), &dev)?;
        let k = Tensor::randn(0f32, 1.0, (16, tk, 64), &dev)?;
        let v = Tensor::randn(0f32, 1.0, (16, tk, 64), &dev)?;
        let split = |x: &Tensor, t: usize| -> candle_core::Result<Tensor> {
            x.reshape((16, t, 4, 16))?.transpose(1, 2)?.contiguous()
        };
        let time = |f: &dyn Fn() -> candle_core::Result<Tensor>| -> candle_core::Result<f64> {
            f()?;
            let t = Instant::now();
            for _ in 0..20 {
                std::hint::black_box(f()?);
            }
            Ok(t.elapsed().as_secs_f64() * 1e3 / 20.0)
        };
        let fused = time(&|| nestdex_nn::fused::attention(&q, &k, &v, 4))?;
        let composite = time(&|| {
            let s = split(&q, tq)?.matmul(&split(&k, tk)?.t()?)?;
            nestdex_nn::fused::scaled_softmax(&s, 0.25)?
                .matmul(&split(&v, tk)?)?
                .transpose(1, 2)?
                .reshape((16, tq, 64))
        })?;
        println!(
            "attention [16, {tq}, 64] over [16, {tk}, 64], 4 heads: fused {fused:.2} ms, \
             candle composite {composite:.2} ms"
        );
    }
    Ok(())
}
