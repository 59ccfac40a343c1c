//! Repository rules, checked on every test run.
use std::fs;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn crates() -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = fs::read_dir(root().join("crates"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("Cargo.toml").exists())
        .collect();
    dirs.sort();
    dirs
}

fn dependencies(manifest: &str) -> Vec<String> {
    let mut deps = Vec::new();
    let mut in_deps = false;
    for line in manifest.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_deps = line == "[dependencies]";
            continue;
        }
        if in_deps && let Some((name, _)) = line.split_once(['=', '.']) {
            let name = name.trim();
            if !name.is_empty() && !name.starts_with('#') {
                deps.push(name.to_string());
            }
        }
    }
    deps
}

#[test]
fn each_crate_says_its_job_in_the_first_line_of_its_docs() {
    for dir in crates() {
        let lib = fs::read_to_string(dir.join("src/lib.rs")).unwrap();
        let first = lib.lines().next().unwrap_or_default();
        assert!(
            first.starts_with("//! ") && first.len() > 20,
            "{}: lib.rs must open with a //! line saying what the crate does",
            dir.display()
        );
    }
}

#[test]
fn every_crate_uses_the_workspace_lints() {
    for dir in crates().into_iter().chain([root().join("xtask")]) {
        let manifest = fs::read_to_string(dir.join("Cargo.toml")).unwrap();
        assert!(
            manifest.contains("[lints]\nworkspace = true"),
            "{}: add `[lints] workspace = true`",
            dir.display()
        );
    }
}

#[test]
fn the_layering_holds() {
    let deps_of = |name: &str| {
        dependencies(
            &fs::read_to_string(root().join("crates").join(name).join("Cargo.toml")).unwrap(),
        )
    };
    // Only toad-scorer-torch links torch.
    for dir in crates() {
        let name = dir.file_name().unwrap().to_str().unwrap().to_string();
        let deps = deps_of(&name);
        if name != "toad-scorer-torch" {
            assert!(
                !deps.iter().any(|d| d == "tch" || d == "torch-sys"),
                "{name} must not depend on torch"
            );
        }
    }
    // Whatever links torch stays out of the default members, so that `cargo test` builds
    // without libtorch; `cargo xtask test` tests those crates explicitly.
    let workspace = fs::read_to_string(root().join("Cargo.toml")).unwrap();
    let defaults = &workspace[workspace.find("default-members").unwrap()..];
    let defaults = &defaults[..defaults.find(']').unwrap()];
    let xtask = fs::read_to_string(root().join("xtask/src/main.rs")).unwrap();
    for dir in crates() {
        let name = dir.file_name().unwrap().to_str().unwrap().to_string();
        let links_torch =
            name == "toad-scorer-torch" || deps_of(&name).iter().any(|d| d == "toad-scorer-torch");
        if links_torch {
            assert!(
                !defaults.contains(&format!("crates/{name}\"")),
                "{name} links libtorch and must not be a default member"
            );
            assert!(
                xtask.contains(&format!("\"{name}\"")),
                "cargo xtask test must test {name} explicitly"
            );
        }
    }
    // toad-kin knows nothing of scorers or CEM; toad-cem nothing of driving.
    assert!(deps_of("toad-kin").iter().all(|d| !d.starts_with("toad")));
    assert!(deps_of("toad-cem").iter().all(|d| !d.starts_with("toad")));
    assert!(
        deps_of("toad-reward")
            .iter()
            .all(|d| d != "toad-cem" && d != "toad")
    );
}

#[test]
fn ci_runs_the_test_command_the_readme_gives() {
    let readme = fs::read_to_string(root().join("README.md")).unwrap();
    let ci = fs::read_to_string(root().join(".ci/run")).unwrap();
    let command = "cargo xtask test";
    assert!(readme.contains(command), "README.md must give `{command}`");
    assert!(
        ci.lines().any(|l| l.trim() == command),
        ".ci/run must run `{command}`"
    );
    assert!(readme.contains("cargo xtask ablate"));
}

#[test]
fn the_toolchain_is_pinned() {
    let toolchain = fs::read_to_string(root().join("rust-toolchain.toml")).unwrap();
    assert!(toolchain.contains("channel = \"1.95.0\""));
}
