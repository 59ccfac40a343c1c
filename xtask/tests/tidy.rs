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

/// The manifests of every workspace member (crates/*, xtask).
fn member_manifests() -> Vec<(PathBuf, String)> {
    crates()
        .into_iter()
        .chain([root().join("xtask")])
        .map(|dir| {
            let manifest = fs::read_to_string(dir.join("Cargo.toml")).unwrap();
            (dir, manifest)
        })
        .collect()
}

#[test]
fn every_workspace_dependency_is_used() {
    let workspace = fs::read_to_string(root().join("Cargo.toml")).unwrap();
    let table = &workspace[workspace.find("[workspace.dependencies]").unwrap()..];
    let table = &table["[workspace.dependencies]".len()..];
    let table = &table[..table.find("\n[").unwrap_or(table.len())];
    let manifests = member_manifests();
    for line in table.lines() {
        let Some((name, _)) = line.split_once('=') else {
            continue;
        };
        let name = name.trim();
        if name.is_empty() || name.starts_with('#') {
            continue;
        }
        let used = manifests.iter().any(|(_, m)| {
            m.lines().any(|l| {
                let l = l.trim();
                l.starts_with(&format!("{name}.workspace"))
                    || (l.starts_with(&format!("{name} ")) && l.contains("workspace = true"))
            })
        });
        assert!(
            used,
            "the workspace declares `{name}` but no member uses it: remove it from Cargo.toml"
        );
    }
}

/// Every `.rs` file under `dir`, recursively.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries {
        let path = entry.unwrap().path();
        if path.is_dir() {
            if path.file_name().is_some_and(|n| n != "target") {
                rust_files(&path, out);
            }
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn unsafe_lives_in_its_two_modules() {
    // Library code: the run-time ISA dispatch of the population pass, and glibc's mallopt
    // behind MallocSettings::apply (an FFI call has no safe form). Tests: only the counting
    // allocators that prove the hot loops allocate nothing (GlobalAlloc is unsafe).
    let allowed_src = [
        root().join("crates/toad/src/population_pass.rs"),
        root().join("crates/toad-scorer-torch/src/malloc.rs"),
    ];
    let mut files = Vec::new();
    for dir in crates().into_iter().chain([root().join("xtask")]) {
        rust_files(&dir, &mut files);
    }
    for file in files {
        let text = fs::read_to_string(&file).unwrap();
        let code_uses_unsafe = text.lines().any(|l| {
            let code = l.split("//").next().unwrap_or_default();
            code.contains("unsafe ") || code.contains("unsafe{")
        });
        if !code_uses_unsafe || allowed_src.contains(&file) {
            continue;
        }
        let is_test = file.components().any(|c| c.as_os_str() == "tests");
        assert!(
            is_test && text.contains("#[global_allocator]"),
            "{}: `unsafe` belongs in crates/toad/src/population_pass.rs or \
             crates/toad-scorer-torch/src/malloc.rs (library) or in a test's counting allocator \
             only",
            file.display()
        );
    }
}

/// README.md and every Markdown file under docs/.
fn documents() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "md") {
                out.push(path);
            }
        }
    }
    let mut docs = vec![root().join("README.md")];
    walk(&root().join("docs"), &mut docs);
    docs
}

#[test]
fn documents_link_only_to_what_is_in_the_repository() {
    for doc in documents() {
        let text = fs::read_to_string(&doc).unwrap();
        let name = doc.strip_prefix(root()).unwrap().display().to_string();
        for outside in ["shared/notes", "../shared", "/work/"] {
            assert!(
                !text.contains(outside),
                "{name} cites `{outside}…`, which is not in the repository: quote the figure \
                 with its machine and date instead"
            );
        }
        // Markdown links and images: a relative target must exist (anchors and URLs aside).
        for (i, _) in text.match_indices("](") {
            let rest = &text[i + 2..];
            let Some(end) = rest.find(')') else { continue };
            let target = rest[..end].split('#').next().unwrap_or_default().trim();
            if target.is_empty() || target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            let path = doc.parent().unwrap().join(target);
            assert!(
                path.exists(),
                "{name} links to `{target}`, which does not exist in the repository"
            );
        }
    }
}

#[test]
fn toad_sim_data_flows_one_way() {
    // Lowest first: a module may import (`crate::…` outside comments) only modules before it.
    // The same order is written in crates/toad-sim/src/lib.rs. A file in a module's directory
    // (geometry/ring.rs, generate/road.rs, …) is a submodule named by its stem; it follows its
    // parent, reaching the parent and its siblings through `super::`.
    const ORDER: [&str; 31] = [
        "error",
        "geometry",
        "ring",
        "polygon",
        "index",
        "polyline",
        "linalg",
        "savgol",
        "comfort_checks",
        "sim",
        "scene",
        "boundary",
        "idm",
        "reactive",
        "evaluation",
        "reference",
        "observation",
        "scene_eval",
        "planners",
        "generate",
        "road",
        "urban",
        "highway",
        "world",
        "benchmark",
        "episode",
        "closed_loop",
        "hugsim",
        "render",
        "export",
        "exactness",
    ];
    let src = root().join("crates/toad-sim/src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    for file in files {
        let module = file.file_stem().unwrap().to_str().unwrap().to_string();
        if module == "lib" {
            continue;
        }
        let rank = ORDER
            .iter()
            .position(|m| *m == module)
            .unwrap_or_else(|| panic!("toad-sim module `{module}` is not in the layering order"));
        let text = fs::read_to_string(&file).unwrap();
        for line in text.lines() {
            let code = line.split("//").next().unwrap_or_default();
            for (i, _) in code.match_indices("crate::") {
                let name: String = code[i + "crate::".len()..]
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                // `crate::metrics` is lib.rs's re-export of comfort, evaluation, scene_eval, sg.
                let target = if name == "metrics" {
                    "scene_eval"
                } else {
                    &name
                };
                if let Some(target_rank) = ORDER.iter().position(|m| *m == target) {
                    assert!(
                        target_rank < rank,
                        "toad-sim: {module} imports {name}, which sits above it in the layering \
                         (data flows generate → scene → observation | evaluation → planners)"
                    );
                }
            }
        }
    }
}

#[test]
fn hand_written_files_stay_within_the_line_budget() {
    // A file past this reads as several jobs; split it by meaning. Generated tables (a
    // "Generated by" line in the module docs, naming the script in the repository) are exempt.
    const BUDGET: usize = 1000;
    let mut files = Vec::new();
    for dir in crates().into_iter().chain([root().join("xtask")]) {
        rust_files(&dir, &mut files);
    }
    for file in files {
        let text = fs::read_to_string(&file).unwrap();
        let generated = text
            .lines()
            .take_while(|l| l.starts_with("//!"))
            .any(|l| l.contains("Generated by"));
        let lines = text.lines().count();
        assert!(
            generated || lines <= BUDGET,
            "{} has {lines} lines, over the budget of {BUDGET}: split it into files that each do \
             one job",
            file.display()
        );
    }
}
