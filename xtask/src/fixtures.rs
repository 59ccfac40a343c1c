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

/// Regenerates the fixtures in place, or with `check` into `target/fixtures-check` and compares
/// them byte for byte with the committed ones.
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
        if a != b {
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
    eprintln!("fixtures: all {compared} files regenerate byte for byte");
    Ok(())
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
