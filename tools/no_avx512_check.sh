#!/usr/bin/env bash
# The release binary, built with burn-flex's `x86-v4` (AVX-512 GEMM kernels, chosen at run
# time), must still run on an x86-64 CPU without AVX-512. Runs it under QEMU's user-mode
# emulator as a Haswell (AVX2 + FMA, no AVX-512): first a control that executes one AVX-512
# instruction unconditionally and must die with SIGILL there, then a training step of the
# `cpu_small` network (convolutions and matrix products through gemm).
#   apt-get install qemu-user; tools/no_avx512_check.sh [path/to/morefusion]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/release/morefusion}
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
cat > "$tmp/control.rs" <<'RS'
use std::arch::x86_64::*;
#[target_feature(enable = "avx512f")]
unsafe fn sqrt16(x: &mut [f32; 16]) {
    let a = _mm512_loadu_ps(x.as_ptr());
    _mm512_storeu_ps(x.as_mut_ptr(), _mm512_sqrt_ps(a));
}
fn main() {
    let mut x = [std::env::args().count() as f32 * 4.0; 16];
    unsafe { sqrt16(std::hint::black_box(&mut x)) };
    println!("{}", x.iter().sum::<f32>());
}
RS
rustc -O -o "$tmp/control" "$tmp/control.rs"
if qemu-x86_64 -cpu Haswell "$tmp/control" 2>/dev/null; then
  echo "FAIL: the emulated Haswell ran an AVX-512 instruction; this check proves nothing" >&2; exit 1
fi
echo "control: an AVX-512 instruction faults on the emulated Haswell (as it must)"
qemu-x86_64 -cpu Haswell "$bin" bench-network --config configs/cpu_small.toml --batch 2 --iters 1 2> >(grep -v "TCG doesn't support" >&2)
echo "PASS: $bin ran a cpu_small training step on an emulated CPU without AVX-512"
