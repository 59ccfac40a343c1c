//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::PathBuf;

use toad_kin::Pose;
use toad_scorer_torch::tch::Tensor;

/// `fixtures/scorers/<name>`.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/scorers")
        .join(name)
}

/// The golden tensors written with a fixture.
pub fn golden(name: &str) -> HashMap<String, Tensor> {
    let path = fixture(&format!("{name}.golden.safetensors"));
    Tensor::read_safetensors(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// The values of a float32 tensor.
pub fn values(t: &Tensor) -> Vec<f32> {
    let n = t.numel();
    let mut out = vec![0.0f32; n];
    t.contiguous().copy_data(&mut out, n);
    out
}

/// Poses of a `[..., 3]` float32 tensor.
pub fn poses(t: &Tensor) -> Vec<Pose> {
    values(t)
        .chunks_exact(3)
        .map(|c| Pose::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2])))
        .collect()
}

/// The observation tensors named `<prefix>0`, `<prefix>1`, … in a golden file.
pub fn observation(g: &HashMap<String, Tensor>, prefix: &str) -> Vec<Tensor> {
    (0..)
        .map_while(|i| g.get(&format!("{prefix}{i}")).map(Tensor::shallow_clone))
        .collect()
}

/// The largest |got − want| / max(1, |want|).
pub fn max_err(got: &[f64], want: &[f32]) -> f64 {
    assert_eq!(got.len(), want.len(), "lengths differ");
    got.iter()
        .zip(want)
        .map(|(g, w)| {
            let w = f64::from(*w);
            (g - w).abs() / w.abs().max(1.0)
        })
        .fold(0.0, f64::max)
}
