//! Bakes the libtorch library folder torch-sys linked against into this package's test, bench
//! and example binaries as a run-time search path, so they start without `LD_LIBRARY_PATH`.
//!
//! Cargo applies `rustc-link-arg` only to this package's own binaries: a binary in another crate
//! that links toad-scorer-torch needs `LD_LIBRARY_PATH` (or its own rpath) to find libtorch.

fn main() {
    // torch-sys (`links = "tch"`) exports the folder as `cargo:libtorch_lib=…`.
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
    }
}
