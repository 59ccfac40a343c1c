//! The instruction-set pass of `cargo xtask test`: the libtorch goldens once more with every cap
//! libtorch 2.15 honours set to AVX2, so a tolerance that only holds for this CPU's kernels fails
//! here rather than on another machine.
//!
//! Three libraries inside libtorch pick kernels by instruction set, each with its own variable:
//! ATen's vectorised kernels (`ATEN_CPU_CAPABILITY`), MKL's float32 GEMM
//! (`MKL_ENABLE_INSTRUCTIONS`) and oneDNN's bf16 GEMM and GELU (`ONEDNN_MAX_CPU_ISA`). The pass
//! first checks that each cap takes effect: MKL and oneDNN say which instruction set they run in
//! their verbose output, and ATen's AVX2 softmax rounds differently from its AVX-512 one.

use std::path::Path;
use std::process::Command;

use anyhow::{Context, Result, bail};

use crate::libtorch::Libtorch;

/// The caps of an AVX2-only CPU.
const CAPS: [(&str, &str); 3] = [
    ("ATEN_CPU_CAPABILITY", "avx2"),
    ("MKL_ENABLE_INSTRUCTIONS", "AVX2"),
    ("ONEDNN_MAX_CPU_ISA", "AVX2"),
];

/// The test files that compare libtorch's output with goldens made at export.
pub const GOLDEN_TESTS: [&str; 8] = [
    "golden", "learned", "bf16", "int8", "folded", "packed", "ensemble", "layout",
];

/// Sets the AVX2 caps on `cmd`.
pub fn capped(cmd: &mut Command) -> &mut Command {
    for (k, v) in CAPS {
        cmd.env(k, v);
    }
    cmd
}

/// What `tests/isa.rs` prints, and the libraries' verbose lines.
struct Signature {
    line: String,
    output: String,
}

fn signature(root: &Path, lt: &Libtorch, caps: bool) -> Result<Signature> {
    let mut cmd = crate::cargo(root);
    lt.apply(&mut cmd)
        .args(["test", "-q", "-p", "toad-scorer-torch", "--test", "isa"])
        .args(["--", "--nocapture"])
        .env("MKL_VERBOSE", "1")
        .env("ONEDNN_VERBOSE", "1");
    if caps {
        capped(&mut cmd);
    }
    let out = cmd
        .output()
        .context("running toad-scorer-torch's isa test")?;
    let output = String::from_utf8_lossy(&out.stdout).into_owned();
    if !out.status.success() {
        bail!(
            "the isa test failed:\n{output}{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let line = output
        .lines()
        .find(|l| l.starts_with("kernel-signature"))
        .context("the isa test printed no kernel signature")?
        .to_string();
    Ok(Signature { line, output })
}

/// Whether MKL's verbose banner names the instruction set it runs in ("… (Intel(R) AVX2)
/// enabled processors"), which it does only on the code paths it picks by instruction set.
fn names_mkl_isa(output: &str) -> bool {
    output
        .lines()
        .any(|l| l.starts_with("MKL_VERBOSE oneMKL") && l.contains("enabled processors"))
}

/// The value of `key=` in a signature line.
fn field<'a>(line: &'a str, key: &str) -> &'a str {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(key).and_then(|r| r.strip_prefix('=')))
        .unwrap_or("")
}

/// Checks that the three caps change which kernels run.
pub fn check_caps_take_effect(root: &Path, lt: &Libtorch) -> Result<()> {
    let native = signature(root, lt, false)?;
    let capped = signature(root, lt, true)?;
    let mkl = "Intel(R) Advanced Vector Extensions 2 (Intel(R) AVX2) enabled processors";
    if names_mkl_isa(&native.output) {
        if !capped.output.contains(mkl) {
            bail!("MKL_ENABLE_INSTRUCTIONS=AVX2 did not take effect (MKL_VERBOSE has no {mkl:?})");
        }
    } else {
        // MKL names its instruction set only on the code paths it picks by one (Intel CPUs);
        // elsewhere (an AMD EPYC showing AVX2 only, say) it prints a generic banner and the cap
        // cannot be verified, nor has it anything above AVX2 to take away.
        eprintln!("isa: MKL names no instruction set on this CPU; its cap is not verified");
    }
    if !capped.output.contains("isa:Intel AVX2") {
        bail!("ONEDNN_MAX_CPU_ISA=AVX2 did not take effect (ONEDNN_VERBOSE has no isa:Intel AVX2)");
    }
    #[cfg(target_arch = "x86_64")]
    let avx512 = std::arch::is_x86_feature_detected!("avx512f");
    #[cfg(not(target_arch = "x86_64"))]
    let avx512 = false;
    let aten_differs = field(&native.line, "aten") != field(&capped.line, "aten");
    if avx512 && !aten_differs {
        bail!("ATEN_CPU_CAPABILITY=avx2 did not take effect: the AVX-512 and AVX2 softmax agree");
    }
    eprintln!("isa: native   {}", native.line);
    eprintln!("isa: AVX2 cap {}", capped.line);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::names_mkl_isa;

    #[test]
    fn only_an_instruction_set_in_mkls_banner_makes_its_cap_checkable() {
        let intel = "MKL_VERBOSE oneMKL 2024.0 Update 2 Product build 20240605 for Intel(R) 64 \
                     architecture Intel(R) Advanced Vector Extensions 512 (Intel(R) AVX-512) \
                     enabled processors, Lnx 2.00GHz lp64 gnu_thread";
        let amd = "MKL_VERBOSE oneMKL 2024.0 Update 2 Product build 20240605 for Intel(R) 64 \
                   architecture Intel(R) Architecture processors, Lnx 2.45GHz lp64 gnu_thread";
        assert!(names_mkl_isa(&format!("x\n{intel}\ny")));
        assert!(!names_mkl_isa(amd));
        assert!(!names_mkl_isa("enabled processors, but not MKL's banner"));
    }
}
