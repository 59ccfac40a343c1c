//! Provisioning of libtorch 2.15.0 for tch 0.27 (owned by the toad-scorer-torch work).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Result;

/// A libtorch install usable by tch.
pub struct Libtorch {
    /// The folder holding `include/` and `lib/` (what `LIBTORCH` points at).
    pub root: PathBuf,
    /// The folder holding the shared libraries (what the runtime search path needs).
    pub lib_dir: PathBuf,
}

impl Libtorch {
    /// Sets the variables a cargo build and test run need to link and load libtorch.
    pub fn apply<'a>(&self, cmd: &'a mut Command) -> &'a mut Command {
        cmd.env("LIBTORCH", &self.root)
            .env("LD_LIBRARY_PATH", &self.lib_dir)
    }
}

/// Finds or installs libtorch (not yet implemented: filled in by the toad-scorer-torch work).
pub fn ensure(_root: &Path) -> Result<Libtorch> {
    anyhow::bail!("libtorch provisioning is not implemented yet")
}
