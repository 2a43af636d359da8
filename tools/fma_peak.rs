//! The CPU's f32 multiply-add peak, measured: each thread runs 12 independent chains of
//! 512-bit (AVX-512F) or 256-bit (AVX2 FMA) fused multiply-adds, enough to hide their latency.
//! The divisor of the training step's FLOP share (docs/network.md).
//!     rustc -O -o /tmp/fma_peak tools/fma_peak.rs && /tmp/fma_peak [threads]
use std::arch::x86_64::*;
use std::time::Instant;

const CHAINS: usize = 12;
const ROUNDS: usize = 20_000_000;

#[target_feature(enable = "avx512f")]
unsafe fn chains_512(seed: f32) -> f32 {
    let (a, b) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    let mut acc = [_mm512_set1_ps(seed); CHAINS];
    for _ in 0..ROUNDS {
        for x in acc.iter_mut() {
            *x = _mm512_fmadd_ps(*x, a, b);
        }
    }
    acc.iter().map(|&x| _mm512_reduce_add_ps(x)).sum()
}

#[target_feature(enable = "avx2,fma")]
unsafe fn chains_256(seed: f32) -> f32 {
    let (a, b) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
    let mut acc = [_mm256_set1_ps(seed); CHAINS];
    for _ in 0..ROUNDS {
        for x in acc.iter_mut() {
            *x = _mm256_fmadd_ps(*x, a, b);
        }
    }
    let mut out = [0f32; 8];
    acc.iter().fold(0.0, |s, &x| {
        _mm256_storeu_ps(out.as_mut_ptr(), x);
        s + out.iter().sum::<f32>()
    })
}

fn rate(threads: usize, lanes: usize, f: fn(f32) -> f32) -> f64 {
    let t = Instant::now();
    let sum: f32 = std::thread::scope(|s| {
        let hs: Vec<_> = (0..threads)
            .map(|k| s.spawn(move || f(std::hint::black_box(k as f32))))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).sum()
    });
    std::hint::black_box(sum);
    (threads * ROUNDS * CHAINS * lanes * 2) as f64 / t.elapsed().as_secs_f64() / 1e9
}

fn main() {
    let threads = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(2);
    if is_x86_feature_detected!("avx512f") {
        let r = rate(threads, 16, |s| unsafe { chains_512(s) });
        println!("AVX-512 FMA, {threads} threads: {r:.0} GFLOP/s");
    }
    if is_x86_feature_detected!("fma") {
        let r = rate(threads, 8, |s| unsafe { chains_256(s) });
        println!("AVX2 FMA, {threads} threads: {r:.0} GFLOP/s");
    }
}
