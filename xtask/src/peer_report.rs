//! The side-by-side section of the performance pages, rendered from the peer bench's summary
//! (toad-scorer-torch's benches/peer.rs): the Rust/PyTorch table, where the time goes, each
//! head call against the roofline, the K = 5, B = 1 floors, and the export `select_fastest`
//! picks.

use std::fmt::Write as _;

use anyhow::{Context, Result};

use crate::bench_latency::{PEER_HEADING, human};

/// The heads of the peer bench, by the name it reports, and the precision of their network.
const PEER_HEADS: &[(&str, &str, &str)] = &[
    ("none", "no scorer (returns 0): the search work alone", "—"),
    ("small", "small head, float32", "float32"),
    ("drivor", "DrivoR-size head, float32", "float32"),
    (
        "drivor_folded",
        "DrivoR-size head, folded, float32",
        "float32",
    ),
    (
        "drivor_packed",
        "DrivoR-size head, packed weights, float32",
        "float32",
    ),
    (
        "drivor_bf16",
        "DrivoR-size head, bfloat16 network",
        "bfloat16",
    ),
    (
        "drivor_bf16_packed",
        "DrivoR-size head, bfloat16 network, packed weights",
        "bfloat16",
    ),
    ("drivor_int8", "DrivoR-size head, int8 products", "int8"),
];

/// The batched target: a DrivoR-size head's search over B = 16 frames at this share of the
/// machine's roofline in the head's precision (a share means the same on both CPU kinds, where a
/// speed-up over B = 1 does not).
const BATCHED_TARGET: f64 = 0.80;
/// The frames and iterations of the search the batched target is stated for.
pub(crate) const BATCHED_FRAMES: f64 = 16.0;
pub(crate) const BATCHED_ITERATIONS: f64 = 5.0;

/// The unit of a rate in `dtype`: int8 products are integer operations, not floating-point ones.
fn rate_unit(dtype: &str) -> &'static str {
    if dtype == "int8" { "GOP/s" } else { "GFLOP/s" }
}

/// The peer head's description and network precision.
pub(crate) fn peer_head(name: &str) -> (&str, &str) {
    PEER_HEADS
        .iter()
        .find(|(n, _, _)| *n == name)
        .map_or((name, "float32"), |(_, what, dtype)| (*what, *dtype))
}

/// The side-by-side section from the peer bench's summary (its JSON, as benches/peer.rs writes
/// it): per head, K and B, both medians, the speed-up, and the rounds they come from.
pub(crate) fn peer_section(summary: &serde_json::Value) -> Result<String> {
    let cells = summary["cells"]
        .as_array()
        .context("peer summary without cells")?;
    let mut s = format!("{PEER_HEADING}\n\n");
    writeln!(
        s,
        "The same search written as the public TOAD code writes it (PyTorch {threads} threads, batched \
         tensors; toad-scorer-torch's benches/reference_loop.py), driving the same TorchScript file as \
         `Optimizer::optimize_frames` on the same frames and {proposals} proposals each, M = {samples}, \
         E = 8. One Rust call and one PyTorch call alternate, round after round, so both see the same \
         load; each side times its own call, and the medians are compared. Both make the same scorer \
         calls: K of B × 64 samples (one `forward_frames` call when the head has it) and one of \
         (τ_mean, τ_base) per frame.\n",
        threads = summary["threads"],
        proposals = summary["proposals"],
        samples = summary["samples"],
    )?;
    let settings = crate::heap_trim::recorded_settings(&summary["malloc_env"]);
    writeln!(
        s,
        "Both processes ran with {settings}. Page faults are each side's minor page faults per search (the median over the rounds; \
         counted by the kernel): memory its allocator had handed back to the OS and maps in \
         again, as glibc's defaults allow (\"glibc's malloc settings, side by side\", below).\n"
    )?;
    writeln!(
        s,
        "| head | K | B | Rust per call | PyTorch per call | PyTorch / Rust | page faults, Rust / PyTorch | rounds |"
    )?;
    writeln!(s, "|---|---|---|---|---|---|---|---|")?;
    for cell in cells {
        let head = cell["head"].as_str().context("peer cell without head")?;
        let (what, _) = peer_head(head);
        let get = |k: &str| field(cell, k);
        let (rust, torch) = (get("rust_s")?, get("pytorch_s")?);
        // Summaries from before the faults were counted have none.
        let faults = match (
            cell["rust_minor_faults"].as_f64(),
            cell["pytorch_minor_faults"].as_f64(),
        ) {
            (Some(r), Some(t)) => format!("{r:.0} / {t:.0}"),
            _ => "—".into(),
        };
        writeln!(
            s,
            "| {what} | {} | {} | {} | {} | {:.2}× | {faults} | {} |",
            get("iterations")?,
            get("frames")?,
            human(rust * 1e9),
            human(torch * 1e9),
            torch / rust,
            get("rounds")?
        )?;
    }
    s.push('\n');
    for skip in summary["skipped"].as_array().into_iter().flatten() {
        let head = skip["head"].as_str().unwrap_or_default();
        writeln!(
            s,
            "Not run: {} (`{head}.pt`) does not load on this CPU ({}).\n",
            peer_head(head).0,
            crate::bench_latency::short_reason(skip["reason"].as_str().unwrap_or_default())
        )?;
    }
    s.push_str(&time_and_roofline(summary)?);
    s.push_str(&selection_section(summary)?);
    Ok(s)
}

/// What `select_fastest` chose on this machine between the DrivoR-size exports.
fn selection_section(summary: &serde_json::Value) -> Result<String> {
    let Some(reports) = summary["selection"].as_array().filter(|r| !r.is_empty()) else {
        return Ok(String::new());
    };
    let mut s = String::from(
        "### The export `select_fastest` picks on this machine\n\n\
         `toad_scorer_torch::select_fastest` (docs/scorer-contract.md) on one frame of 64 \
         distinct trajectories, the float32 export as the reference: each export's median \
         scoring call (21 interleaved rounds) on B copies of the frame per call (B × 64 \
         trajectories, as B frames in lockstep) and Spearman's ρ of its scores against \
         float32's; an export is a candidate at ρ ≥ 0.99.\n\n\
         | B | export | call | Spearman ρ vs float32 | candidate | chosen |\n\
         |---|---|---|---|---|---|\n",
    );
    for r in reports {
        let yes = |k: &str| {
            if r[k].as_bool() == Some(true) {
                "yes"
            } else {
                "no"
            }
        };
        writeln!(
            s,
            "| {} | {} | {} | {:.4} | {} | {} |",
            field(r, "frames")?,
            r["name"].as_str().unwrap_or_default(),
            human(field(r, "call_s")? * 1e9),
            field(r, "agreement")?,
            yes("accepted"),
            yes("chosen"),
        )?;
    }
    s.push('\n');
    Ok(s)
}

/// A number field of a peer-summary object.
pub(crate) fn field(v: &serde_json::Value, k: &str) -> Result<f64> {
    v[k].as_f64()
        .with_context(|| format!("peer summary entry without {k}"))
}

/// Where a search call's time goes (inside its scorer calls, against the whole call) and each
/// head call, timed alone and back to back, as a fraction of the machine's matmul rate in its
/// precision at B × 64 rows.
fn time_and_roofline(summary: &serde_json::Value) -> Result<String> {
    let empty = Vec::new();
    let calls = summary["calls"].as_array().unwrap_or(&empty);
    let cells = summary["cells"].as_array().unwrap_or(&empty);
    let roofline = summary["roofline"].as_array().unwrap_or(&empty);
    if calls.is_empty() || roofline.is_empty() {
        return Ok(String::new());
    }
    let encodes = summary["encodes"].as_array().unwrap_or(&empty);
    let mut s = String::from(
        "### Where the time goes\n\n\
         Each Rust search call above, split into the time inside the head's module (the \
         TorchScript methods themselves, `TorchScorer::stats().module_time`; K calls on B × 64 \
         samples and one on B × 2), the wrapper around it (`TorchScorer`: staging the poses as a \
         float32 tensor, stacking the frames' features, checking and reading back the scores) and \
         the search's own work (sampling, rollouts, costs, elites, refit, selection). Encoding \
         each frame's observation happens before the call, once per frame; its column is the B \
         frames' `encode` calls timed alone. Target: call ≤ 1.01 × its module time, the part no \
         wrapper can avoid.\n\n\
         | head | K | B | search call | in the module | wrapper | search's own work | encode (B frames, before the call) | call / module time |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for cell in cells {
        let head = cell["head"].as_str().unwrap_or_default();
        if head == "none" {
            continue;
        }
        let (whole, inside) = (field(cell, "rust_s")?, field(cell, "rust_in_scorer_s")?);
        let frames = field(cell, "frames")?;
        // Summaries from before the module time was recorded have no split of the scorer calls.
        let module = cell["rust_in_module_s"].as_f64();
        let encode = encodes
            .iter()
            .find(|e| e["head"] == head)
            .map(|e| field(e, "encode_s"))
            .transpose()?;
        let dash = || "—".to_string();
        writeln!(
            s,
            "| {} | {} | {frames} | {} | {} | {} | {} | {} | {} |",
            peer_head(head).0,
            field(cell, "iterations")?,
            human(whole * 1e9),
            module.map_or_else(dash, |m| human(m * 1e9)),
            module.map_or_else(dash, |m| human((inside - m) * 1e9)),
            human((whole - inside) * 1e9),
            encode.map_or_else(dash, |e| human(frames * e * 1e9)),
            module.map_or_else(dash, |m| format!("{:.3}", whole / m)),
        )?;
    }
    s.push_str(
        "\n### Each head call against the machine's roofline\n\n\
         Each call timed alone, back to back (so warmer than inside a search that alternates with \
         the PyTorch loop). The roofline is this machine's matmul rate in the head's precision, [B × 64, 256] @ [256, 1024] \
         (a DrivoR-size head's MLP shape) on the same threads, timed once after each call and \
         taken as the median of those timings, so that a call and its roofline see the same load \
         from the rest of the machine; the FLOPs of a call are PyTorch's own \
         count (torch.utils.flop_counter, 2 per multiply-add) of the same file on the same shapes. \
         For the int8 head the roofline is the rate of the product it calls, PyTorch's \
         quantized::linear_with_input_q_dq_qweight_dq_output_fp32 (activations rounded to uint8 \
         on a fixed range, an int8 weight, float32 out), at the same shape, in G operations/s; its calls are counted the same way (2 per multiply-add, its \
         int8 products and its float32 attention together).\n\n\
         | head | B | GFLOP per call | call | achieved | roofline | fraction of roofline |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for c in calls {
        if field(c, "trajectories")? != 64.0 {
            continue;
        }
        let head = c["head"].as_str().unwrap_or_default();
        let (what, dtype) = peer_head(head);
        let frames = field(c, "frames")?;
        let rows = 64.0 * frames;
        let peak = entry_roofline(c, roofline, dtype, rows)?;
        let (flops, t) = (field(c, "flops")?, field(c, "forward_s")?);
        let achieved = flops / t * 1e-9;
        let unit = rate_unit(dtype);
        let (peak_text, fraction) = match peak {
            Some(p) => (
                format!("{p:.0} {unit} ({dtype})"),
                format!("{:.0} %", 100.0 * achieved / p),
            ),
            None => ("—".into(), "—".into()),
        };
        writeln!(
            s,
            "| {what} | {frames} | {:.3} | {} | {achieved:.0} {unit} | {peak_text} | {fraction} |",
            flops * 1e-9,
            human(t * 1e9),
        )?;
    }
    s.push('\n');
    s.push_str(&batched_target(calls, cells, roofline)?);
    s.push_str(&moonshot_floor(calls, cells, roofline)?);
    Ok(s)
}

/// The entry of `head` at `frames` frames whose field `key` is `value`, if the bench made it:
/// a call timed alone (`key` "trajectories") or a cell of the side-by-side grid ("iterations").
fn entry_of<'a>(
    entries: &'a [serde_json::Value],
    head: &str,
    frames: f64,
    key: &str,
    value: f64,
) -> Option<&'a serde_json::Value> {
    entries.iter().find(|e| {
        e["head"] == head && e["frames"].as_f64() == Some(frames) && e[key].as_f64() == Some(value)
    })
}

/// A head's timed-alone call on `frames` × `trajectories`.
fn call_of<'a>(
    calls: &'a [serde_json::Value],
    head: &str,
    frames: f64,
    trajectories: f64,
) -> Option<&'a serde_json::Value> {
    entry_of(calls, head, frames, "trajectories", trajectories)
}

/// The side-by-side grid's cell of `head` at `iterations` and `frames`.
fn cell_of<'a>(
    cells: &'a [serde_json::Value],
    head: &str,
    iterations: f64,
    frames: f64,
) -> Option<&'a serde_json::Value> {
    entry_of(cells, head, frames, "iterations", iterations)
}

/// A head's two timed-alone calls that a search over `frames` frames makes: on 64 samples per
/// frame (each iteration) and on 2 (τ_mean and τ_base, once).
pub(crate) fn search_calls<'a>(
    calls: &'a [serde_json::Value],
    head: &str,
    frames: f64,
) -> Option<(&'a serde_json::Value, &'a serde_json::Value)> {
    Some((
        call_of(calls, head, frames, 64.0)?,
        call_of(calls, head, frames, 2.0)?,
    ))
}

/// Field `key` of a K-iteration search's calls summed: K times the 64-sample call's and once the
/// 2-sample call's.
pub(crate) fn search_total(
    (big, small): (&serde_json::Value, &serde_json::Value),
    iterations: f64,
    key: &str,
) -> Result<f64> {
    Ok(iterations * field(big, key)? + field(small, key)?)
}

/// The roofline (GFLOP/s, G operations/s for int8) an entry of the summary (a call timed alone
/// or a search cell) is set against: its own, sampled between its calls, or else the rate in
/// `dtype` at `rows` rows measured once after every head (summaries from before the sampling).
fn entry_roofline(
    entry: &serde_json::Value,
    roofline: &[serde_json::Value],
    dtype: &str,
    rows: f64,
) -> Result<Option<f64>> {
    match entry["roofline"]["gflops"].as_f64() {
        Some(rate) => Ok(Some(rate)),
        None => roofline_rate(roofline, dtype, rows),
    }
}

/// The batched target per DrivoR-size head: its whole K = 5 search over B = 16 frames (the
/// side-by-side grid's Rust call: K calls on B × 64 samples and one on B × 2, and the search's
/// own work) as a share of the roofline at B × 64 rows, against [`BATCHED_TARGET`].
fn batched_target(
    calls: &[serde_json::Value],
    cells: &[serde_json::Value],
    roofline: &[serde_json::Value],
) -> Result<String> {
    let (b, k) = (BATCHED_FRAMES, BATCHED_ITERATIONS);
    let mut rows = String::new();
    let (mut met, mut missed) = (Vec::new(), Vec::new());
    for (head, what, dtype) in PEER_HEADS {
        if !head.starts_with("drivor") {
            continue;
        }
        let Some(pair) = search_calls(calls, head, b) else {
            continue;
        };
        let Some(cell) = cell_of(cells, head, k, b) else {
            continue;
        };
        let (search, peak) = (
            field(cell, "rust_s")?,
            entry_roofline(cell, roofline, dtype, 64.0 * b)?,
        );
        let Some(peak) = peak else {
            continue;
        };
        let flops = search_total(pair, k, "flops")?;
        let achieved = flops / search * 1e-9;
        let share = achieved / peak;
        let unit = rate_unit(dtype);
        let verdict = if share >= BATCHED_TARGET {
            met.push(*what);
            "✓"
        } else {
            missed.push(*what);
            "✗"
        };
        writeln!(
            rows,
            "| {what} | {} | {:.2} | {achieved:.0} {unit} | {peak:.0} {unit} ({dtype}) | {:.0} % {verdict} |",
            human(search * 1e9),
            flops * 1e-9,
            100.0 * share,
        )?;
    }
    if rows.is_empty() {
        return Ok(String::new());
    }
    let list = |names: &[&str]| {
        if names.is_empty() {
            "none".to_string()
        } else {
            names.join("; ")
        }
    };
    Ok(format!(
        "### The batched target against the roofline\n\n\
         The target of the batched search, stated so that it means the same on both CPU kinds: \
         a DrivoR-size head's K = {k} search over B = {b} frames (the Rust call of the first \
         table: {k} scorer calls on B × 64 samples, one on B × 2, and the search's own work) at \
         ≥ {target:.0} % of this machine's roofline in the head's precision at B × 64 rows \
         (timed once after each round of the first table's grid, the median). Achieved: the \
         FLOPs of its scorer calls (the counts above) over the whole call's time. \
         Met on this machine by: {met}. Missed by: {missed}.\n\n\
         | head | search (K = {k}, B = {b}) | GFLOP in its calls | achieved | roofline | share (target ≥ {target:.0} %) |\n\
         |---|---|---|---|---|---|\n{rows}\n",
        target = 100.0 * BATCHED_TARGET,
        met = list(&met),
        missed = list(&missed),
    ))
}

/// The machine's matmul rate (GFLOP/s) in `dtype` at `rows` rows, if the bench measured it.
fn roofline_rate(roofline: &[serde_json::Value], dtype: &str, rows: f64) -> Result<Option<f64>> {
    roofline
        .iter()
        .find(|r| r["dtype"] == dtype && r["rows"].as_f64() == Some(rows))
        .map(|r| field(r, "gflops"))
        .transpose()
}

/// The K = 5, B = 1 search against its floors, per head: a K = 5 search makes K calls on 64
/// samples and one on 2 (τ_mean and τ_base). Two floors: the FLOPs of those calls at the
/// roofline's rate, and the same calls timed alone (what the search could reach with no
/// overhead of its own); the 2-sample call is the cost a call has whatever its rows.
fn moonshot_floor(
    calls: &[serde_json::Value],
    cells: &[serde_json::Value],
    roofline: &[serde_json::Value],
) -> Result<String> {
    const K: f64 = 5.0;
    let mut rows = String::new();
    for c in calls {
        let head = c["head"].as_str().unwrap_or_default();
        if !head.starts_with("drivor")
            || c["frames"].as_f64() != Some(1.0)
            || c["trajectories"].as_f64() != Some(64.0)
        {
            continue;
        }
        let Some(pair @ (big, small)) = search_calls(calls, head, 1.0) else {
            continue;
        };
        let (what, dtype) = peer_head(head);
        let Some(peak) = entry_roofline(big, roofline, dtype, 64.0)? else {
            continue;
        };
        let peak = peak * 1e9;
        let flops = search_total(pair, K, "flops")?;
        let alone = search_total(pair, K, "forward_s")?;
        let fixed = field(small, "forward_s")?;
        let search = cell_of(cells, head, K, 1.0)
            .map(|x| field(x, "rust_s"))
            .transpose()?;
        writeln!(
            rows,
            "| {what} | {} | {} | {} | {} | {:.0} % |",
            search.map_or("—".into(), |t| human(t * 1e9)),
            human(alone * 1e9),
            human(flops / peak * 1e9),
            human((K + 1.0) * fixed * 1e9),
            100.0 * (flops / peak) / 10e-3,
        )?;
    }
    if rows.is_empty() {
        return Ok(String::new());
    }
    Ok(format!(
        "### The K = 5, B = 1 search against its floors (the ≤ 10 ms target)\n\n\
         A K = 5 search on one frame makes 5 scorer calls on 64 samples and one on 2. \
         **Calls alone**: those six calls timed alone (the table above; what the search would take \
         with no work of its own). **FLOPs at the roofline**: their FLOPs at this machine's matmul \
         rate at 64 rows in the head's precision (for the int8 head, its operations at the int8 \
         product's rate), the bound no implementation of this network in that precision beats \
         here. **Per-call \
         cost × 6**: six times the 2-sample call, the part of every call that does not shrink \
         with the rows (weights streamed from memory, one oneDNN call per layer, the \
         interpreter). The last column: the roofline bound as a share of 10 ms, the efficiency \
         every call would need for 10 ms to be possible.\n\n\
         | head | search (K = 5, B = 1) | calls alone | FLOPs at the roofline | per-call cost × 6 | roofline bound / 10 ms |\n\
         |---|---|---|---|---|---|\n{rows}\n"
    ))
}

#[cfg(test)]
mod tests {
    use super::peer_section;

    #[test]
    fn the_peer_section_reports_each_cell_with_its_speed_up() {
        let summary = serde_json::json!({
            "threads": 2, "samples": 64, "proposals": 16,
            "cells": [
                {"head": "none", "iterations": 5, "frames": 1, "rust_s": 2e-5,
                 "pytorch_s": 2.1e-3, "rounds": 30},
                {"head": "drivor_bf16", "iterations": 100, "frames": 16, "rust_s": 2.0,
                 "pytorch_s": 1.5, "rounds": 5, "rust_minor_faults": 0.0,
                 "pytorch_minor_faults": 102816.0},
            ],
        });
        let s = peer_section(&summary).unwrap();
        assert!(s.starts_with("## Side by side with a PyTorch loop"));
        assert!(s.contains("PyTorch 2 threads"));
        assert!(s.contains("Both processes ran with glibc's default malloc settings."));
        let mut set = summary.clone();
        set["malloc_env"] = serde_json::json!({
            "MALLOC_TRIM_THRESHOLD_": "4000000000", "MALLOC_MMAP_THRESHOLD_": null,
        });
        assert!(
            peer_section(&set)
                .unwrap()
                .contains("Both processes ran with `MALLOC_TRIM_THRESHOLD_=4000000000`.")
        );
        assert!(s.contains(
            "| no scorer (returns 0): the search work alone | 5 | 1 | 20.00 µs | 2.100 ms | 105.00× | — | 30 |"
        ));
        assert!(s.contains(
            "| DrivoR-size head, bfloat16 network | 100 | 16 | 2.00 s | 1.50 s | 0.75× | 0 / 102816 | 5 |"
        ));
        assert!(
            !s.contains("Where the time goes"),
            "without timed calls there is no breakdown"
        );
        let mut full = summary.clone();
        full["cells"] = serde_json::json!([
            {"head": "small", "iterations": 5, "frames": 16, "rust_s": 0.0106,
             "rust_in_scorer_s": 0.0105, "rust_in_module_s": 0.0104, "pytorch_s": 0.02,
             "rounds": 10},
        ]);
        full["encodes"] = serde_json::json!([{"head": "small", "encode_s": 2e-5}]);
        full["calls"] = serde_json::json!([
            {"head": "small", "frames": 16, "trajectories": 64, "forward_s": 0.002, "flops": 1e9},
            {"head": "small", "frames": 16, "trajectories": 2, "forward_s": 0.0005, "flops": 4e7},
        ]);
        full["roofline"] = serde_json::json!([
            {"dtype": "float32", "rows": 1024, "gflops": 1000.0},
        ]);
        let s = peer_section(&full).unwrap();
        // 10.4 ms of the 10.6 ms call in the module, 0.1 ms in the wrapper, 0.1 ms the search's
        // own; 16 encodes of 20 µs before it.
        assert!(
            s.contains(
                "| small head, float32 | 5 | 16 | 10.600 ms | 10.400 ms | 100.00 µs | 100.00 µs | 320.00 µs | 1.019 |"
            ),
            "{s}"
        );
        // A summary without the module split shows the rest of the row.
        let mut old = full.clone();
        old["cells"][0]
            .as_object_mut()
            .unwrap()
            .remove("rust_in_module_s");
        old.as_object_mut().unwrap().remove("encodes");
        assert!(
            peer_section(&old).unwrap().contains(
                "| small head, float32 | 5 | 16 | 10.600 ms | — | — | 100.00 µs | — | — |"
            ),
            "{s}"
        );
        // 1 GFLOP in 2 ms is 500 GFLOP/s, half the float32 rate at 1 024 rows.
        assert!(
            s.contains("| small head, float32 | 16 | 1.000 | 2.000 ms | 500 GFLOP/s | 1000 GFLOP/s (float32) | 50 % |"),
            "{s}"
        );
        // `--peer-only` swaps the section with its subsections and keeps what follows.
        let doc = format!("# P\n\n## A\n\nx\n\n{s}## Library choices\n\ny\n");
        let again = peer_section(&summary).unwrap();
        let out =
            crate::bench_latency::replace_section(&doc, crate::bench_latency::PEER_HEADING, &again);
        assert!(!out.contains("Where the time goes"), "{out}");
        assert!(
            out.contains("## A\n\nx\n\n## Side by side")
                && out.ends_with("## Library choices\n\ny\n")
        );
        assert!(
            !s.contains("against its floors"),
            "no DrivoR-size head, no floor table"
        );
        // The floors of a K = 5, B = 1 search: 5 calls of 64 rows (4 ms, 0.8 GFLOP each) and one
        // of 2 (1.5 ms, 0.05 GFLOP): 21.5 ms alone, 4.05 GFLOP at 200 GFLOP/s = 20.25 ms, 6 ×
        // 1.5 ms = 9 ms, and 20.25 ms is 202 % of 10 ms.
        let mut drivor = summary.clone();
        drivor["cells"] = serde_json::json!([
            {"head": "drivor", "iterations": 5, "frames": 1, "rust_s": 0.0216,
             "rust_in_scorer_s": 0.0215, "pytorch_s": 0.03, "rounds": 10},
        ]);
        drivor["calls"] = serde_json::json!([
            {"head": "drivor", "frames": 1, "trajectories": 64, "forward_s": 0.004, "flops": 8e8},
            {"head": "drivor", "frames": 1, "trajectories": 2, "forward_s": 0.0015, "flops": 5e7},
        ]);
        drivor["roofline"] = serde_json::json!([
            {"dtype": "float32", "rows": 64, "gflops": 200.0},
        ]);
        let s = peer_section(&drivor).unwrap();
        assert!(
            s.contains("| DrivoR-size head, float32 | 21.600 ms | 21.500 ms | 20.250 ms | 9.000 ms | 202 % |"),
            "{s}"
        );
        let mut chosen = drivor.clone();
        chosen["selection"] = serde_json::json!([
            {"frames": 1, "name": "float32", "call_s": 0.006, "agreement": 1.0,
             "accepted": true, "chosen": false},
            {"frames": 16, "name": "bf16 network", "call_s": 0.003, "agreement": 0.9998,
             "accepted": true, "chosen": true},
        ]);
        let s = peer_section(&chosen).unwrap();
        assert!(
            s.contains("| 16 | bf16 network | 3.000 ms | 0.9998 | yes | yes |")
                && s.contains("| 1 | float32 | 6.000 ms | 1.0000 | yes | no |"),
            "{s}"
        );
        assert!(
            !peer_section(&drivor)
                .unwrap()
                .contains("picks on this machine")
        );
        // The int8 head is set against the int8 product's rate, in operations.
        let mut with_int8 = drivor.clone();
        with_int8["calls"]
            .as_array_mut()
            .unwrap()
            .push(serde_json::json!(
                {"head": "drivor_int8", "frames": 1, "trajectories": 64, "forward_s": 0.002,
                 "flops": 3.0e8}
            ));
        with_int8["roofline"]
            .as_array_mut()
            .unwrap()
            .push(serde_json::json!({"dtype": "int8", "rows": 64, "gflops": 300.0}));
        let s = peer_section(&with_int8).unwrap();
        assert!(
            s.contains(
                "| DrivoR-size head, int8 products | 1 | 0.300 | 2.000 ms | 150 GOP/s | 300 GOP/s (int8) | 50 % |"
            ),
            "{s}"
        );
        assert!(
            !s.contains("The batched target against the roofline"),
            "no B = 16 search, no batched-target table"
        );
        // The batched target: the K = 5, B = 16 search's scorer FLOPs (5 × 10 GFLOP + 0.2) over
        // its whole call (0.1 s) is 502 GFLOP/s: 84 % of a 600 GFLOP/s float32 roofline at
        // 1 024 rows (met), 50 % of a 1 000 GOP/s int8 one (missed).
        let mut batched = drivor.clone();
        batched["cells"] = serde_json::json!([
            {"head": "drivor", "iterations": 5, "frames": 16, "rust_s": 0.1,
             "rust_in_scorer_s": 0.0995, "pytorch_s": 0.12, "rounds": 10},
            {"head": "drivor_int8", "iterations": 5, "frames": 16, "rust_s": 0.1,
             "rust_in_scorer_s": 0.0995, "pytorch_s": 0.12, "rounds": 10},
        ]);
        let mut calls = Vec::new();
        for head in ["drivor", "drivor_int8"] {
            calls.push(serde_json::json!(
                {"head": head, "frames": 16, "trajectories": 64, "forward_s": 0.019, "flops": 1e10}
            ));
            calls.push(serde_json::json!(
                {"head": head, "frames": 16, "trajectories": 2, "forward_s": 0.002, "flops": 2e8}
            ));
        }
        batched["calls"] = serde_json::json!(calls);
        batched["roofline"] = serde_json::json!([
            {"dtype": "float32", "rows": 1024, "gflops": 600.0},
            {"dtype": "int8", "rows": 1024, "gflops": 1000.0},
        ]);
        let s = peer_section(&batched).unwrap();
        assert!(
            s.contains(
                "| DrivoR-size head, float32 | 100.000 ms | 50.20 | 502 GFLOP/s | 600 GFLOP/s (float32) | 84 % ✓ |"
            ) && s.contains(
                "| DrivoR-size head, int8 products | 100.000 ms | 50.20 | 502 GOP/s | 1000 GOP/s (int8) | 50 % ✗ |"
            ),
            "{s}"
        );
        assert!(
            s.contains(
                "### The batched target against the roofline\n\nThe target of the batched \
                 search, stated so that it means the same on both CPU kinds: a DrivoR-size head's"
            ) && s.contains(
                "Met on this machine by: DrivoR-size head, float32. Missed by: DrivoR-size head, \
                 int8 products.\n\n| head | search (K = 5, B = 16) |"
            ),
            "{s}"
        );
        // A rate sampled beside the search (its own roofline) replaces the one measured at the
        // end: 502 GFLOP/s against 1 004 is 50 %, missed; likewise for a call timed alone.
        let mut sampled = batched.clone();
        sampled["cells"][0]["roofline"] = serde_json::json!({"dtype": "float32", "gflops": 1004.0});
        sampled["calls"][0]["roofline"] = serde_json::json!({"dtype": "float32", "gflops": 2000.0});
        let s = peer_section(&sampled).unwrap();
        assert!(
            s.contains(
                "| DrivoR-size head, float32 | 100.000 ms | 50.20 | 502 GFLOP/s | 1004 GFLOP/s (float32) | 50 % ✗ |"
            ) && s.contains("| DrivoR-size head, float32 | 16 | 10.000 | 19.000 ms | 526 GFLOP/s | 2000 GFLOP/s (float32) | 26 % |"),
            "{s}"
        );
        // A head the machine could not load is named, with the reason, and has no rows.
        let mut without_bf16 = drivor.clone();
        without_bf16["skipped"] = serde_json::json!([
            {"head": "drivor_bf16", "reason": "forward: no inner product."},
        ]);
        let s = peer_section(&without_bf16).unwrap();
        assert!(
            s.contains(
                "Not run: DrivoR-size head, bfloat16 network (`drivor_bf16.pt`) does not load \
                 on this CPU (forward: no inner product)."
            ),
            "{s}"
        );
        assert!(!s.contains("| DrivoR-size head, bfloat16 network |"));
        let broken = serde_json::json!({"cells": [{"head": "small"}]});
        assert!(
            peer_section(&broken).is_err(),
            "a cell without its figures is an error"
        );
    }
}
