//! `cargo xtask fixtures`: regenerates the TorchScript scorer fixtures of toad-scorer-torch
//! (`fixtures/scorers/`) with the full PyTorch 2.15.0 in a virtual environment under `target/`.
//!
//! The export is deterministic (see `fixtures/scorers/make_fixtures.py`): regenerating leaves
//! the committed files unchanged; `--check` regenerates into `target/` and compares.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};

/// Written once the venv holds torch and numpy; a venv without it is rebuilt.
const MARKER: &str = ".toad-venv-ready";

/// Relative tolerance of a regenerated golden against the committed one. A golden is PyTorch's
/// output on the machine that ran the script, and on another CPU it moves in its last bits
/// (docs/scorer-contract.md, "The same module on another CPU"); this is the float32 bound
/// λ·u·√(Σ n) of the deepest fixture's path (the DrivoR-size head, Σ n ≈ 20 600 reductions;
/// λ = 8, u = 2⁻²⁴), applied relative to each tensor's largest magnitude.
const GOLDEN_RELATIVE: f64 = 6.9e-5;

/// Regenerates the fixtures in place, or with `check` into `target/fixtures-check` and compares
/// them with the committed ones: modules and everything else byte for byte (the script is
/// deterministic), goldens within [`GOLDEN_RELATIVE`].
pub fn fixtures(root: &Path, check: bool) -> Result<()> {
    let python = venv(root)?;
    let script = root.join("fixtures/scorers/make_fixtures.py");
    let committed = root.join("fixtures/scorers");
    let out = if check {
        let out = root.join("target/fixtures-check");
        if out.exists() {
            fs::remove_dir_all(&out).with_context(|| format!("removing {}", out.display()))?;
        }
        out
    } else {
        committed.clone()
    };
    crate::run(Command::new(&python).arg(&script).arg("--out").arg(&out))?;
    if !check {
        eprintln!(
            "fixtures: regenerated; `git status fixtures/` shows what changed (nothing, if the script did not)"
        );
        return Ok(());
    }
    let manifest = fs::read_to_string(committed.join("manifest.json"))
        .context("reading fixtures/scorers/manifest.json")?;
    let mut differ = Vec::new();
    let mut compared = 0;
    for name in manifest_files(&manifest) {
        compared += 1;
        let a = fs::read(committed.join(&name)).with_context(|| format!("reading {name}"))?;
        let b = fs::read(out.join(&name)).with_context(|| format!("reading regenerated {name}"))?;
        let same = if name.ends_with(".golden.safetensors") {
            goldens_agree(&a, &b).with_context(|| format!("comparing {name}"))?
        } else {
            a == b
        };
        if !same {
            differ.push(name);
        }
    }
    if !differ.is_empty() {
        bail!(
            "regenerated fixtures differ from the committed ones: {} (regenerated copies in {})",
            differ.join(", "),
            out.display()
        );
    }
    eprintln!(
        "fixtures: all {compared} files regenerate (modules byte for byte, goldens within {GOLDEN_RELATIVE:e} of their scale)"
    );
    Ok(())
}

/// One float32 tensor of a safetensors file: name, shape, values.
type NamedTensor = (String, Vec<u64>, Vec<f32>);

/// The float32 tensors of a safetensors file, sorted by name.
fn read_f32_tensors(bytes: &[u8]) -> Result<Vec<NamedTensor>> {
    let len = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize)
        .context("a safetensors file starts with an 8-byte header length")?;
    let header: serde_json::Value = serde_json::from_slice(
        bytes
            .get(8..8 + len)
            .context("truncated safetensors header")?,
    )?;
    let data = &bytes[8 + len..];
    let mut out = Vec::new();
    for (name, entry) in header.as_object().context("a header object")? {
        if name == "__metadata__" {
            continue;
        }
        if entry["dtype"] != "F32" {
            bail!("{name} is {} (the goldens are float32)", entry["dtype"]);
        }
        let shape: Vec<u64> = entry["shape"]
            .as_array()
            .context("a shape")?
            .iter()
            .filter_map(serde_json::Value::as_u64)
            .collect();
        let offsets = entry["data_offsets"].as_array().context("data offsets")?;
        let (start, end) = (
            offsets[0].as_u64().context("offset")? as usize,
            offsets[1].as_u64().context("offset")? as usize,
        );
        let values = data
            .get(start..end)
            .context("offsets past the end")?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect();
        out.push((name.clone(), shape, values));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// Whether two golden files hold the same tensors with values within [`GOLDEN_RELATIVE`] of
/// each tensor's largest magnitude (at least 1).
fn goldens_agree(a: &[u8], b: &[u8]) -> Result<bool> {
    let (a, b) = (read_f32_tensors(a)?, read_f32_tensors(b)?);
    if a.len() != b.len() {
        return Ok(false);
    }
    for ((na, sa, va), (nb, sb, vb)) in a.iter().zip(&b) {
        if na != nb || sa != sb || va.len() != vb.len() {
            return Ok(false);
        }
        let scale = va.iter().fold(1.0f64, |m, v| m.max(f64::from(v.abs())));
        let worst = va
            .iter()
            .zip(vb)
            .map(|(x, y)| match (x.is_nan(), y.is_nan()) {
                (true, true) => 0.0,
                (false, false) => (f64::from(*x) - f64::from(*y)).abs(),
                _ => f64::INFINITY,
            })
            .fold(0.0, f64::max);
        if worst > GOLDEN_RELATIVE * scale {
            eprintln!("fixtures: {na} differs by {worst:e} (scale {scale})");
            return Ok(false);
        }
    }
    Ok(true)
}

/// The file names listed under "files" in the manifest (a flat JSON object of name → digest).
fn manifest_files(manifest: &str) -> Vec<String> {
    let Some(start) = manifest.find("\"files\"") else {
        return Vec::new();
    };
    let body = &manifest[start..];
    let body = &body[body.find('{').map_or(0, |i| i + 1)..body.find('}').unwrap_or(body.len())];
    body.split(',')
        .filter_map(|entry| {
            let (name, _) = entry.split_once(':')?;
            Some(name.trim().trim_matches('"').to_owned())
        })
        .filter(|n| !n.is_empty())
        .collect()
}

/// `target/torch-venv` with torch 2.15.0 and numpy, made on first use; returns its python.
pub(crate) fn venv(root: &Path) -> Result<PathBuf> {
    let dir = root.join("target/torch-venv");
    let python = dir.join("bin/python");
    if dir.join(MARKER).is_file() && python.is_file() {
        return Ok(python);
    }
    if dir.exists() {
        eprintln!("fixtures: {} is unfinished; rebuilding it", dir.display());
        fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    eprintln!(
        "fixtures: creating {} with torch 2.15.0 and numpy (once; about 80 s and 5.3 GB)",
        dir.display()
    );
    let host = std::env::var_os("PYTHON").unwrap_or_else(|| "python3".into());
    crate::run(Command::new(host).args(["-m", "venv"]).arg(&dir))?;
    crate::run(Command::new(&python).args([
        "-m",
        "pip",
        "install",
        "--disable-pip-version-check",
        "torch==2.15.0",
        "numpy",
    ]))?;
    fs::write(dir.join(MARKER), "torch==2.15.0 numpy\n")?;
    Ok(python)
}
