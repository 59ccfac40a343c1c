//! Replays fuzzer findings on stable: `TOAD_FUZZ_REPLAY=<file or dir> TOAD_FUZZ_TARGET=<scene |
//! optimize> cargo test -p toad-fuzz --test replay -- --nocapture` runs each file through its
//! harness with the normal test build (a debugger and backtraces work). Without the variables
//! there is nothing to replay and the test passes.

use std::path::PathBuf;

#[test]
fn replay_findings() {
    let Some(path) = std::env::var_os("TOAD_FUZZ_REPLAY").map(PathBuf::from) else {
        return;
    };
    // Relative paths are taken from the workspace root (tests run in the crate's directory).
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path);
    let target = std::env::var("TOAD_FUZZ_TARGET").expect("TOAD_FUZZ_TARGET: scene or optimize");
    let harness: fn(&[u8]) = match target.as_str() {
        "scene" => toad_fuzz::scene,
        "optimize" => toad_fuzz::optimize,
        other => panic!("no harness {other:?}: scene or optimize"),
    };
    let files: Vec<PathBuf> = if path.is_dir() {
        std::fs::read_dir(&path)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect()
    } else {
        vec![path]
    };
    for file in files {
        eprintln!("replaying {}", file.display());
        let started = std::time::Instant::now();
        harness(&std::fs::read(&file).unwrap());
        eprintln!("  returned after {:.3} s", started.elapsed().as_secs_f64());
    }
}
