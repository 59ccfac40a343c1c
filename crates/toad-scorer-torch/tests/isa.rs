//! Which kernels libtorch runs here: `cargo xtask test` runs this test once as the machine is and
//! once with every instruction-set cap libtorch 2.15 honours set to AVX2 (`ATEN_CPU_CAPABILITY`
//! for ATen's vectorised kernels, `MKL_ENABLE_INSTRUCTIONS` for MKL's float32 GEMM,
//! `ONEDNN_MAX_CPU_ISA` for oneDNN's bf16 GEMM and GELU), and checks from the printed signatures
//! and from MKL's and oneDNN's own verbose lines that the caps took effect.

use toad_scorer_torch::tch::{Kind, Tensor};

/// Deterministic inputs (no RNG of libtorch's, so both runs see the same bits).
fn input(rows: usize, cols: usize, seed: u32) -> Tensor {
    let mut state = seed;
    let values: Vec<f32> = (0..rows * cols)
        .map(|_| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / (1u32 << 24) as f32 * 6.0 - 3.0
        })
        .collect();
    Tensor::from_slice(&values).reshape([rows as i64, cols as i64])
}

/// FNV-1a over the float32 bits of a tensor.
fn signature(t: &Tensor) -> u64 {
    let n = t.numel();
    let mut out = vec![0.0f32; n];
    t.contiguous().copy_data(&mut out, n);
    out.iter().fold(0xcbf2_9ce4_8422_2325, |h, v| {
        (h ^ u64::from(v.to_bits())).wrapping_mul(0x0100_0000_01b3)
    })
}

#[test]
fn prints_the_kernel_signatures() {
    let x = input(64, 1024, 1);
    let w = input(1024, 256, 2);
    // ATen's vectorised softmax (its AVX2 and AVX-512 kernels round differently), MKL's SGEMM,
    // oneDNN's GELU.
    let aten = signature(&x.softmax(-1, Kind::Float));
    let mkl = signature(&x.matmul(&w));
    let onednn = signature(&x.gelu("none"));
    assert!(aten != 0 && mkl != 0 && onednn != 0);
    println!("kernel-signature aten={aten:016x} mkl={mkl:016x} onednn={onednn:016x}");
}
