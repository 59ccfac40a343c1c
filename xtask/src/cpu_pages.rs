//! Which CPU kind this machine is (libtorch's kernels, float results and bf16 speed differ
//! between them) and the performance page of docs/ that holds its figures, one per kind, each
//! linking the others.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::Result;

/// The CPU model and core count, from /proc/cpuinfo (Linux).
pub fn machine_description() -> String {
    let info = fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find_map(|l| {
            l.strip_prefix("model name")
                .map(|r| r.trim_start_matches([' ', '\t', ':']))
        })
        .unwrap_or("unknown CPU")
        .to_string();
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    format!("{model} ({}), {cores} cores", isa_kind(&cpu_flags()))
}

/// The page of docs/ that holds this machine's figures: one per CPU kind, because libtorch picks
/// different kernels on each (docs/performance.md for AMX, the kind most figures were first
/// taken on).
pub fn performance_doc(root: &Path) -> PathBuf {
    root.join("docs").join(page_of(isa_kind(&cpu_flags())))
}

/// The file name of the performance page for a CPU kind (`isa_kind`'s answer).
fn page_of(kind: &str) -> &'static str {
    match kind {
        "AVX-512 with BF16 and AMX" => "performance.md",
        "AVX-512 with BF16, no AMX" => "performance-avx512-bf16.md",
        "AVX-512, no BF16, no AMX" => "performance-avx512.md",
        _ => "performance-avx2.md",
    }
}

/// Every performance page, with the CPU kind it is for.
const PAGES: [(&str, &str); 4] = [
    ("performance.md", "AVX-512 with BF16 and AMX (Intel Xeon)"),
    ("performance-avx512-bf16.md", "AVX-512 with BF16, no AMX"),
    ("performance-avx512.md", "AVX-512, no BF16"),
    ("performance-avx2.md", "AVX2, no AVX-512"),
];

/// A line linking the other CPU kinds' pages that exist, for the head of `this` page.
fn other_pages_line(root: &Path, this: &str) -> String {
    let links: Vec<String> = PAGES
        .iter()
        .filter(|(page, _)| *page != this && root.join("docs").join(page).is_file())
        .map(|(page, kind)| format!("[{kind}]({page})"))
        .collect();
    if links.is_empty() {
        String::new()
    } else {
        format!("{OTHER_PAGES}{}.\n\n", links.join(", "))
    }
}

/// Rewrites the line linking the other CPU kinds' pages in every page that exists (inserted
/// after the "Machine:" line where a page has none), so a page written on one kind links the
/// pages of the others without its figures being touched.
pub fn link_pages(root: &Path) -> Result<()> {
    for (page, _) in PAGES {
        let path = root.join("docs").join(page);
        let Ok(doc) = fs::read_to_string(&path) else {
            continue;
        };
        let linked = relink(&doc, &other_pages_line(root, page));
        if linked != doc {
            fs::write(&path, linked)?;
        }
    }
    Ok(())
}

/// `doc` with its other-pages line replaced by `line` (a paragraph, or empty).
fn relink(doc: &str, line: &str) -> String {
    let mut out = String::new();
    let mut placed = false;
    let mut paragraphs = doc.split_inclusive("\n\n").peekable();
    while let Some(p) = paragraphs.next() {
        if p.starts_with(OTHER_PAGES) {
            if !placed {
                out.push_str(line);
                placed = true;
            }
            continue;
        }
        out.push_str(p);
        if p.starts_with("Machine: ") && !placed {
            let next_is_link = paragraphs
                .peek()
                .is_some_and(|n| n.starts_with(OTHER_PAGES));
            if !next_is_link {
                out.push_str(line);
                placed = true;
            }
        }
    }
    out
}

/// How the other-pages line starts.
const OTHER_PAGES: &str = "The same benches on the other CPU kind: ";

/// This machine's CPU kind (see [`isa_kind`]).
pub fn cpu_kind() -> &'static str {
    isa_kind(&cpu_flags())
}

/// This machine's CPU flags (/proc/cpuinfo; empty elsewhere).
fn cpu_flags() -> Vec<String> {
    fs::read_to_string("/proc/cpuinfo")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("flags"))
        .map(|r| {
            r.trim_start_matches([' ', '\t', ':'])
                .split_whitespace()
                .map(str::to_string)
                .collect()
        })
        .unwrap_or_default()
}

/// Which of the CPU kinds these machines come in (libtorch's float results and bf16 speed
/// differ between them): AMX, AVX-512 with BF16, plain AVX-512, or AVX2 at most.
fn isa_kind<S: AsRef<str>>(flags: &[S]) -> &'static str {
    let has = |f: &str| flags.iter().any(|g| g.as_ref() == f);
    if has("amx_bf16") {
        "AVX-512 with BF16 and AMX"
    } else if has("avx512_bf16") {
        "AVX-512 with BF16, no AMX"
    } else if has("avx512f") {
        "AVX-512, no BF16, no AMX"
    } else {
        "no AVX-512"
    }
}

#[cfg(test)]
mod tests {
    use super::{OTHER_PAGES, isa_kind, page_of, relink};

    #[test]
    fn each_cpu_kind_has_its_own_page() {
        let kinds = [
            isa_kind(&["avx512f", "avx512_bf16", "amx_bf16"]),
            isa_kind(&["avx512f", "avx512_bf16"]),
            isa_kind(&["avx512f"]),
            isa_kind(&["avx2"]),
        ];
        let pages: std::collections::BTreeSet<_> = kinds.iter().map(|k| page_of(k)).collect();
        assert_eq!(pages.len(), kinds.len());
        assert_eq!(page_of(kinds[0]), "performance.md");
    }

    #[test]
    fn the_other_pages_line_follows_the_machine_line_and_is_replaced_in_place() {
        let doc = "# Performance\n\nMachine: x.\n\nNoisy.\n\n## A\n\nrows\n";
        let line = format!("{OTHER_PAGES}[b](b.md).\n\n");
        let once = relink(doc, &line);
        assert_eq!(
            once,
            format!("# Performance\n\nMachine: x.\n\n{line}Noisy.\n\n## A\n\nrows\n")
        );
        assert_eq!(relink(&once, &line), once);
        let other = format!("{OTHER_PAGES}[c](c.md).\n\n");
        assert_eq!(relink(&once, &other), once.replace(&line, &other));
        assert_eq!(relink(&once, ""), doc);
    }

    #[test]
    fn the_cpu_kind_comes_from_the_flags() {
        assert_eq!(
            isa_kind(&["avx512f", "avx512_bf16", "amx_bf16"]),
            "AVX-512 with BF16 and AMX"
        );
        assert_eq!(
            isa_kind(&["avx512f", "avx512_bf16"]),
            "AVX-512 with BF16, no AMX"
        );
        assert_eq!(isa_kind(&["avx2", "avx512f"]), "AVX-512, no BF16, no AMX");
        assert_eq!(isa_kind(&["avx2"]), "no AVX-512");
    }
}
