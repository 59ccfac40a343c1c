//! Provisioning of libtorch 2.15.0 for tch 0.27 (owned by the toad-scorer-torch work).
//!
//! tch 0.27 builds only against libtorch 2.15.0, and the one source of it that works on these
//! machines is PyPI's `torch` wheel, whose `torch/` folder has the `include/` + `lib/` layout
//! `LIBTORCH` expects. [`ensure`] installs it once, without its Python dependencies (a lean,
//! CPU-only install: the two small NVIDIA wheels only provide the CUDA runtime symbols
//! `libtorch_cpu.so` links against), under `target/libtorch/`.

use std::ffi::OsString;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};

/// The libtorch version tch 0.27 expects.
pub const TORCH_VERSION: &str = "2.15.0";

/// What `pip install --no-deps` installs: the wheel and the CUDA runtime libraries it links to.
const PIP_PACKAGES: [&str; 3] = [
    "torch==2.15.0",
    "nvidia-cuda-runtime==13.2.86",
    "nvidia-cuda-cupti==13.2.86",
];

/// Written after a successful install; a folder without it is a partial install and is redone.
const MARKER: &str = ".toad-libtorch-installed";

/// A libtorch install usable by tch.
pub struct Libtorch {
    /// The folder holding `include/` and `lib/` (what `LIBTORCH` points at).
    pub root: PathBuf,
    /// The folder holding the shared libraries (what the runtime search path needs).
    pub lib_dir: PathBuf,
}

impl Libtorch {
    /// Sets the variables a cargo build and test run need to link and load libtorch.
    ///
    /// The library folder is put in front of any `LD_LIBRARY_PATH` already set.
    pub fn apply<'a>(&self, cmd: &'a mut Command) -> &'a mut Command {
        let mut path = OsString::from(self.lib_dir.as_os_str());
        if let Some(old) = std::env::var_os("LD_LIBRARY_PATH").filter(|p| !p.is_empty()) {
            path.push(":");
            path.push(old);
        }
        cmd.env("LIBTORCH", &self.root).env("LD_LIBRARY_PATH", path)
    }

    /// Checks that `root` looks like a libtorch folder tch can build against.
    fn at(root: PathBuf) -> Result<Self, String> {
        let lib_dir = root.join("lib");
        let include = root.join("include");
        if !include.is_dir() {
            return Err(format!("{} is missing", include.display()));
        }
        let cpu = lib_dir.join("libtorch_cpu.so");
        if !cpu.is_file() {
            return Err(format!("{} is missing", cpu.display()));
        }
        Ok(Self { root, lib_dir })
    }
}

/// Finds or installs libtorch.
///
/// - If `LIBTORCH` is set, it is used as it is, after checking it holds `include/` and
///   `lib/libtorch_cpu.so` (torch-sys itself checks the version when it builds).
/// - Otherwise libtorch is installed once under `<root>/target/libtorch/` with
///   `python3 -m pip install --no-deps --target …` (about 25 s and 1.3 GB); later calls find it.
pub fn ensure(root: &Path) -> Result<Libtorch> {
    if let Some(user) = std::env::var_os("LIBTORCH").filter(|v| !v.is_empty()) {
        let user = PathBuf::from(user);
        return match Libtorch::at(user.clone()) {
            Ok(lt) => {
                eprintln!("libtorch: using LIBTORCH={}", lt.root.display());
                if let Some(v) = installed_version(&lt.root)
                    && v != TORCH_VERSION
                {
                    eprintln!(
                        "libtorch: warning: {} holds libtorch {v}, but tch 0.27 needs {TORCH_VERSION}; \
                         torch-sys will refuse to build against it",
                        lt.root.display()
                    );
                }
                Ok(lt)
            }
            Err(why) => bail!(
                "LIBTORCH={} is not a usable libtorch folder: {why}. Point LIBTORCH at a folder \
                 holding include/ and lib/ of libtorch {TORCH_VERSION} (for a pip install of torch, \
                 its site-packages/torch folder), or unset LIBTORCH to let `cargo xtask` install it \
                 under target/libtorch/",
                user.display()
            ),
        };
    }

    let base = root.join("target").join("libtorch");
    let torch = base.join("torch");
    if base.join(MARKER).is_file() {
        match Libtorch::at(torch.clone()) {
            Ok(lt) => return Ok(lt),
            Err(why) => eprintln!(
                "libtorch: the install under {} is damaged ({why}); reinstalling",
                base.display()
            ),
        }
    } else if base.exists() {
        eprintln!(
            "libtorch: {} holds an unfinished install; removing it and starting again",
            base.display()
        );
    }
    install(&base)?;
    let lt = Libtorch::at(torch).map_err(|why| {
        anyhow::anyhow!("libtorch: pip finished but the install is unusable: {why}")
    })?;
    fs::write(base.join(MARKER), format!("{}\n", PIP_PACKAGES.join(" ")))
        .with_context(|| format!("could not write {}", base.join(MARKER).display()))?;
    eprintln!("libtorch: ready at {}", lt.root.display());
    Ok(lt)
}

/// Installs the wheels into a fresh `base`.
fn install(base: &Path) -> Result<()> {
    if base.exists() {
        fs::remove_dir_all(base).with_context(|| format!("could not remove {}", base.display()))?;
    }
    fs::create_dir_all(base).with_context(|| format!("could not create {}", base.display()))?;
    let python = std::env::var_os("PYTHON").unwrap_or_else(|| "python3".into());
    eprintln!(
        "libtorch: installing libtorch {TORCH_VERSION} from PyPI into {} \
         (once; a 539 MB download, about 1.3 GB on disk)",
        base.display()
    );
    let mut cmd = Command::new(&python);
    cmd.args([
        "-m",
        "pip",
        "install",
        "--no-deps",
        "--disable-pip-version-check",
    ])
    .arg("--target")
    .arg(base)
    .args(PIP_PACKAGES);
    crate::run(&mut cmd).with_context(|| {
        format!(
            "installing libtorch with pip failed; it needs {} with pip and access to PyPI \
             (set PYTHON to use another interpreter, or set LIBTORCH to an existing libtorch \
             {TORCH_VERSION})",
            python.to_string_lossy()
        )
    })
}

/// The version a libtorch folder states (`build-version` in a libtorch archive, `version.py` in
/// a pip install), without its `+cpu`-style suffix.
fn installed_version(root: &Path) -> Option<String> {
    let raw = if let Ok(text) = fs::read_to_string(root.join("build-version")) {
        text.trim().to_owned()
    } else {
        let text = fs::read_to_string(root.join("version.py")).ok()?;
        let line = text.lines().find(|l| l.starts_with("__version__"))?;
        let value = line.split_once('=')?.1.trim();
        value.trim_matches(|c| c == '\'' || c == '"').to_owned()
    };
    Some(raw.split('+').next().unwrap_or(&raw).to_owned())
}
