//! The performance page's section on what `cargo xtask ablate` costs, generated from the committed
//! run: its closing line (machine, wall time) and its per-scene records (the optimiser's time per
//! frame), with how the work divides over `--shard i/n`. `cargo xtask ablate` refreshes the
//! section after writing its page; `cargo xtask bench-latency` writes it with the rest.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use anyhow::{Context, Result, bail};

/// The section's heading, by which it is replaced in place.
pub const HEADING: &str = "## The ablation's full run (cargo xtask ablate)";

/// Shard counts the section reports.
const SHARDS: [u64; 3] = [2, 4, 8];

/// One record's fields that the section reads.
struct Frame {
    table: String,
    scene: u64,
    millis: f64,
}

/// The section, from docs/results/ablation.{md,jsonl}; a line saying what is missing when the
/// committed page has no records beside it.
fn section(root: &Path) -> Result<String> {
    let page = root.join("docs/results/ablation.md");
    let records = root.join("docs/results/ablation.jsonl");
    let mut out = format!("{HEADING}\n\n");
    if !records.is_file() || !page.is_file() {
        writeln!(
            out,
            "No per-scene records next to docs/results/ablation.md yet: the next full \
             `cargo xtask ablate` writes them, and this section with them.\n"
        )?;
        return Ok(out);
    }
    let closing = closing_line(root);
    let wall = wall_seconds(&closing);
    let frames = read_frames(&records)?;
    render(&mut out, &closing, wall, &frames)?;
    Ok(out)
}

/// The committed ablation page's closing "Machine: …" line (empty when there is none).
fn closing_line(root: &Path) -> String {
    fs::read_to_string(root.join("docs/results/ablation.md"))
        .unwrap_or_default()
        .lines()
        .rev()
        .find(|l| l.starts_with("Machine: "))
        .unwrap_or("")
        .to_string()
}

/// "… Wall time of the whole run: 1827 s." → 1827.
fn wall_seconds(closing: &str) -> Option<f64> {
    let (_, rest) = closing.split_once("Wall time of the whole run: ")?;
    rest.split_whitespace().next()?.parse().ok()
}

fn read_frames(path: &Path) -> Result<Vec<Frame>> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut frames = Vec::new();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let v: serde_json::Value = serde_json::from_str(line)
            .with_context(|| format!("{} line {}", path.display(), i + 1))?;
        let field = |name: &str| {
            v.get(name)
                .with_context(|| format!("{} line {}: no `{name}`", path.display(), i + 1))
        };
        let table = format!(
            "{} / {} / {}",
            field("split")?.as_str().unwrap_or(""),
            field("table")?.as_str().unwrap_or(""),
            field("planner")?.as_str().unwrap_or("")
        );
        let (Some(scene), Some(millis)) =
            (field("scene_index")?.as_u64(), field("millis")?.as_f64())
        else {
            bail!(
                "{} line {}: scene_index or millis is not a number",
                path.display(),
                i + 1
            );
        };
        frames.push(Frame {
            table,
            scene,
            millis,
        });
    }
    Ok(frames)
}

fn render(out: &mut String, closing: &str, wall: Option<f64>, frames: &[Frame]) -> Result<()> {
    let total: f64 = frames.iter().map(|f| f.millis).sum::<f64>() / 1e3;
    let scenes = frames.iter().map(|f| f.scene).max().map_or(0, |m| m + 1);
    match wall {
        Some(w) => writeln!(
            out,
            "The committed run ({} frames over {} tables; its page's closing line: \"{closing}\") \
             took {w:.0} s of wall time, {:.1} min. Of that, the optimiser's own time per frame \
             (the records' `millis`, the scorer's calls included) sums to {total:.0} s over the \
             run's threads; the rest is generating the scenes, planning, encoding and scoring the \
             results with the true metric.\n",
            frames.len(),
            frames
                .iter()
                .map(|f| &f.table)
                .collect::<std::collections::BTreeSet<_>>()
                .len(),
            w / 60.0
        )?,
        None => writeln!(
            out,
            "The committed run's page has no wall time in its closing line (a merged run); its \
             records' optimiser time sums to {total:.0} s.\n"
        )?,
    }
    let mut by_table: BTreeMap<&str, (usize, f64)> = BTreeMap::new();
    for f in frames {
        let e = by_table.entry(&f.table).or_default();
        e.0 += 1;
        e.1 += f.millis / 1e3;
    }
    writeln!(
        out,
        "| table (split / title / planner) | frames | optimiser time | share |"
    )?;
    writeln!(out, "|---|---|---|---|")?;
    for (table, (n, secs)) in &by_table {
        writeln!(
            out,
            "| {table} | {n} | {secs:.0} s | {:.0} % |",
            100.0 * secs / total.max(f64::MIN_POSITIVE)
        )?;
    }
    writeln!(
        out,
        "\nHow `--shard i/n` divides it: scene k goes to shard k mod n, and each shard runs every \
         table on its scenes, so a shard's share of the optimiser time is the sum over its \
         scenes. Per n, the largest shard's share (1/n would be an even split) and what that \
         share of the one-machine wall time comes to on n such machines:\n"
    )?;
    writeln!(
        out,
        "| shards | largest shard's share | its wall time, estimated |"
    )?;
    writeln!(out, "|---|---|---|")?;
    for n in SHARDS.into_iter().filter(|&n| n <= scenes) {
        let mut per_shard = vec![0.0; n as usize];
        for f in frames {
            per_shard[(f.scene % n) as usize] += f.millis / 1e3;
        }
        let largest = per_shard.iter().copied().fold(0.0, f64::max) / total.max(f64::MIN_POSITIVE);
        let estimate = wall.map_or("—".to_string(), |w| format!("{:.0} s", w * largest));
        writeln!(
            out,
            "| {n} | {:.1} % (even: {:.1} %) | {estimate} |",
            100.0 * largest,
            100.0 / n as f64
        )?;
    }
    writeln!(out)?;
    Ok(())
}

/// The section for the performance page of CPU kind `kind`: the full section when the committed
/// run was made on that kind, else a line pointing to the page that has it.
pub fn section_for_kind(root: &Path, kind: &str) -> Result<String> {
    let closing = closing_line(root);
    if closing.is_empty() || closing.contains(&format!("({kind})")) {
        return section(root);
    }
    Ok(format!(
        "{HEADING}\n\nThe committed run was made on another CPU kind (its page's closing line: \
         \"{closing}\"); its cost is on that kind's performance page.\n\n"
    ))
}

/// Replaces the section in this machine's performance page (appends it when absent).
pub fn refresh(root: &Path) -> Result<()> {
    let path = crate::cpu_pages::performance_doc(root);
    let doc = fs::read_to_string(&path).with_context(|| format!("no {}", path.display()))?;
    let doc = crate::bench_latency::replace_section(&doc, HEADING, &section(root)?);
    fs::write(&path, doc)?;
    println!("wrote {}", path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_section_sums_the_records_and_divides_them_by_shard() {
        // Two tables; scene 0 is the slow one.
        let frames: Vec<Frame> = (0..4u64)
            .flat_map(|k| {
                ["a", "b"].map(|t| Frame {
                    table: t.to_string(),
                    scene: k,
                    millis: if k == 0 { 3000.0 } else { 1000.0 },
                })
            })
            .collect();
        let mut out = String::new();
        let closing = "Machine: test. Wall time of the whole run: 100 s.";
        render(&mut out, closing, wall_seconds(closing), &frames).unwrap();
        // 12 s in all, 6 s per table.
        assert!(out.contains("sums to 12 s"), "{out}");
        assert!(out.contains("| a | 4 | 6 s | 50 % |"), "{out}");
        // Two shards: {0, 2} holds 8 of 12 s; four: scene 0 alone holds 6 of 12 s.
        assert!(
            out.contains("| 2 | 66.7 % (even: 50.0 %) | 67 s |"),
            "{out}"
        );
        assert!(
            out.contains("| 4 | 50.0 % (even: 25.0 %) | 50 s |"),
            "{out}"
        );
        // More shards than scenes: not reported.
        assert!(!out.contains("| 8 |"), "{out}");
        assert_eq!(wall_seconds("Machine: x. Merged."), None);
    }
}
