//! `cargo xtask bench-latency`: runs the criterion benchmarks of the search, the scorer bridge
//! and the benchmark's scoring, and writes their figures, with the machine they ran on, into
//! the performance page of that machine's CPU kind (`cpu_pages::performance_doc`).

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use anyhow::{Context, Result};

use crate::cpu_pages::{cpu_kind, link_pages, machine_description, performance_doc};
use crate::heap_trim::{RECOMMENDED, recorded_settings, with_malloc_settings};
use crate::peer_report::peer_section;
use crate::{cargo, run};

/// A benchmark, where criterion leaves its estimate, and the target it must meet.
struct Bench {
    package: &'static str,
    bench: &'static str,
    /// Path under target/criterion/ (criterion's group/function/parameter layout; a `/` inside
    /// a group name becomes `_`).
    id: &'static str,
    what: &'static str,
    target_ns: Option<f64>,
}

const BENCHES: &[Bench] = &[
    Bench {
        package: "toad-kin",
        bench: "rollout",
        id: "bm_rollout_8x0.5s",
        what: "BM of one 8 × 0.5 s trajectory",
        target_ns: Some(100.0),
    },
    Bench {
        package: "toad-kin",
        bench: "rollout",
        id: "bm_inverse_8x0.5s",
        what: "BM⁻¹ of one 8 × 0.5 s trajectory",
        target_ns: None,
    },
    Bench {
        package: "toad",
        bench: "optimize",
        id: "optimize_zero_scorer/K/5",
        what: "optimize, zero-cost scorer, K = 5, M = 64, E = 8, 64 proposals",
        target_ns: Some(20_000.0),
    },
    Bench {
        package: "toad",
        bench: "optimize",
        id: "optimize_zero_scorer_exact_inverse/K/5",
        what: "the same, K = 5, with the exact BM⁻¹ for the proposals (the default is smoothed, ρ = 1)",
        target_ns: Some(20_000.0),
    },
    Bench {
        package: "toad",
        bench: "optimize",
        id: "optimize_zero_scorer/K/100",
        what: "optimize, zero-cost scorer, K = 100, M = 64, E = 8, 64 proposals",
        target_ns: Some(400_000.0),
    },
];

/// Issue 14's target for one 20 s closed-loop episode with TOAD (oracle reward), ns.
const CLOSED_LOOP_TARGET_NS: f64 = 0.5e9;

/// The closed-loop benches (toad's benches/closed_loop.rs), one 20 s episode per iteration.
const CLOSED_LOOP: &[Bench] = &[
    Bench {
        package: "toad",
        bench: "closed_loop",
        id: "closed_loop_episode_20s/free_road",
        what: "a 20 s closed-loop episode (free road), imitation planner + TOAD every 0.5 s, noisy oracle, one thread",
        target_ns: Some(CLOSED_LOOP_TARGET_NS),
    },
    Bench {
        package: "toad",
        bench: "closed_loop",
        id: "closed_loop_episode_20s/intersection",
        what: "the same, an intersection",
        target_ns: Some(CLOSED_LOOP_TARGET_NS),
    },
    Bench {
        package: "toad",
        bench: "closed_loop",
        id: "closed_loop_episode_20s/highway",
        what: "the same, a 3–4 lane highway in dense traffic",
        target_ns: Some(CLOSED_LOOP_TARGET_NS),
    },
];

/// toad-sim's scoring benches: one trajectory per scenario family, and the bulk throughput.
const SIM_FAMILIES: [&str; 7] = [
    "free_road",
    "lead_braking",
    "cut_in",
    "parked_car",
    "intersection",
    "narrow_passage",
    "oncoming",
];
/// Target of scoring one trajectory, ns.
const SIM_SCORE_TARGET_NS: f64 = 50_000.0;
/// Target of generating and scoring 1 000 scenes × 64 trajectories, ns.
const SIM_BULK_TARGET_NS: f64 = 10e9;

/// The TorchScript heads the scorer bench runs (fixtures/scorers/<name>.pt).
const HEADS: &[(&str, &str)] = &[
    ("small", "small head (d 32, 2 blocks, 16 scene tokens)"),
    (
        "drivor",
        "DrivoR-size head (d 256, 4 blocks, 64 scene tokens)",
    ),
];

/// The heads of the lockstep bench: the float32 heads and the folded, packed float32, bf16,
/// packed bf16 and int8 DrivoR-size heads.
const FRAME_HEADS: &[(&str, &str)] = &[
    ("small", "small head, float32"),
    ("drivor", "DrivoR-size head, float32"),
    ("drivor_folded", "DrivoR-size head, folded, float32"),
    ("drivor_packed", "DrivoR-size head, packed weights, float32"),
    ("drivor_bf16", "DrivoR-size head, bfloat16 network"),
    (
        "drivor_bf16_packed",
        "DrivoR-size head, bfloat16 network, packed weights",
    ),
    ("drivor_int8", "DrivoR-size head, int8 products"),
];

/// Frames per call in the lockstep bench (benches/frames.rs of toad-scorer-torch).
const FRAMES: [usize; 4] = [1, 4, 16, 64];

/// The deadline bench's grid runs twice: on the machine as it is, and with one busy process per
/// core competing for the CPUs. Each run leaves its p50/p99/max summary here (under target/).
const DEADLINE_RUNS: [(&str, &str); 2] = [
    ("quiet", "criterion/deadline/quiet.json"),
    ("loaded", "criterion/deadline/loaded.json"),
];

/// Library choices measured side by side: a criterion group, the variants timed in it (the one
/// the code uses first; a variant this CPU cannot run has no estimate and is left out), and what
/// they are.
struct Choice {
    package: &'static str,
    bench: &'static str,
    /// Cargo features the bench needs.
    features: &'static str,
    group: &'static str,
    what: &'static str,
    variants: &'static [(&'static str, &'static str)],
}

const CHOICES: &[Choice] = &[
    Choice {
        package: "toad-kin",
        bench: "spd_solve",
        features: "",
        group: "spd_solve_8",
        what: "smoothed BM⁻¹ normal equations, 8 × 8 SPD, per proposal",
        variants: &[
            ("handwritten", "hand-written stack Cholesky (kept)"),
            ("nalgebra_fixed", "nalgebra `SMatrix<f64, 8, 8>` Cholesky"),
            ("nalgebra_dynamic", "nalgebra `DMatrix` Cholesky"),
        ],
    },
    Choice {
        package: "toad-sim",
        bench: "linalg",
        features: "",
        group: "linalg_velocity_40x40_40rhs",
        what: "tracker velocity operator, 40 × 40 SPD × 40 right-hand sides, once per process",
        variants: &[
            ("nalgebra", "nalgebra `DMatrix` Cholesky (used)"),
            ("handwritten", "old hand-written Cholesky"),
        ],
    },
    Choice {
        package: "toad-sim",
        bench: "linalg",
        features: "",
        group: "linalg_savgol_3x3",
        what: "Savitzky–Golay weights, 3 × 3, once per filter",
        variants: &[
            ("nalgebra", "nalgebra `DMatrix` LU (used)"),
            ("handwritten", "old hand-written Gaussian elimination"),
        ],
    },
    Choice {
        package: "toad-sim",
        bench: "linalg",
        features: "",
        group: "linalg_savgol_4x4",
        what: "Savitzky–Golay weights, 4 × 4, once per filter",
        variants: &[
            ("nalgebra", "nalgebra `DMatrix` LU (used)"),
            ("handwritten", "old hand-written Gaussian elimination"),
        ],
    },
    Choice {
        package: "toad-sim",
        bench: "polygon",
        features: "",
        group: "point_in_polygon_star_90_4096",
        what: "4 096 point-in-polygon queries, concave star of 90 vertices",
        variants: &[
            ("grid", "`Polygon::contains`, occupancy grid (used)"),
            ("no_index", "`point_in_ring`, plain crossing number"),
        ],
    },
    Choice {
        package: "toad-sim",
        bench: "polygon",
        features: "",
        group: "point_in_polygon_corridor_402_4096",
        what: "4 096 point-in-polygon queries, winding corridor of 402 vertices",
        variants: &[
            ("grid", "`Polygon::contains`, occupancy grid (used)"),
            ("no_index", "`point_in_ring`, plain crossing number"),
        ],
    },
    Choice {
        package: "toad",
        bench: "population",
        features: "bench-internals",
        group: "population_pass",
        what: "one iteration's BM, C_comf and C_anchor of M = 64 samples, n_p = 8",
        variants: &[
            (
                "avx512",
                "hand-written population pass, 8 lanes, AVX-512 (used where present)",
            ),
            (
                "avx2",
                "the same pass compiled for AVX2 (used without AVX-512)",
            ),
            ("portable", "the same pass, portable build (SSE2)"),
            (
                "one_by_one",
                "one sample at a time (toad-kin `rollout_trusted`, toad-reward C_comf)",
            ),
        ],
    },
];

/// Heading of the library-choice section, which `--libraries-only` replaces in place.
const CHOICES_HEADING: &str = "## Library choices (dense solves, polygon index, the SIMD pass)";

/// Runs the benches and regenerates this CPU kind's performance page.
pub fn bench_latency(root: &Path, quick: bool, report_only: bool) -> Result<()> {
    if !report_only {
        run_benches(root, quick)?;
        run_choice_benches(root, quick)?;
    }
    report(root)
}

/// Runs only the library-choice benches and rewrites their section of this CPU kind's page,
/// leaving the rest of the document as the last full run wrote it.
pub fn libraries_only(root: &Path, quick: bool) -> Result<()> {
    run_choice_benches(root, quick)?;
    let path = performance_doc(root);
    let doc = fs::read_to_string(&path).with_context(|| format!("no {}", path.display()))?;
    let doc = replace_section(&doc, CHOICES_HEADING, &choices_section(root)?);
    fs::write(&path, doc)?;
    println!("wrote {}", path.display());
    link_pages(root)
}

/// `doc` with the section under `heading` (up to the next `## `) replaced by `section`, or with
/// `section` appended when there is no such heading.
pub fn replace_section(doc: &str, heading: &str, section: &str) -> String {
    match doc.find(heading) {
        Some(start) => {
            let rest = &doc[start + heading.len()..];
            let end = rest
                .find("\n## ")
                .map_or(doc.len(), |i| start + heading.len() + i + 1);
            format!("{}{section}{}", &doc[..start], &doc[end..])
        }
        None => format!(
            "{}\n{section}",
            doc.trim_end_matches('\n').to_owned() + "\n"
        ),
    }
}

fn run_choice_benches(root: &Path, quick: bool) -> Result<()> {
    let mut seen = Vec::new();
    for c in CHOICES {
        if seen.contains(&(c.package, c.bench)) {
            continue;
        }
        seen.push((c.package, c.bench));
        let mut cmd = cargo(root);
        cmd.args(["bench", "-p", c.package, "--bench", c.bench]);
        if !c.features.is_empty() {
            cmd.args(["--features", c.features]);
        }
        cmd.arg("--");
        if quick {
            cmd.args(["--warm-up-time", "1", "--measurement-time", "2"]);
        }
        run(&mut cmd)?;
    }
    Ok(())
}

/// The library-choice section: each variant's time and its ratio to the first (the one used).
fn choices_section(root: &Path) -> Result<String> {
    let machine = machine_description();
    let mut s = format!(
        "{CHOICES_HEADING}\n\n\
         Where a library could replace hand-written code, both are benchmarked in one criterion run\n\
         (toad-kin's benches/spd_solve.rs, toad-sim's benches/linalg.rs and benches/polygon.rs, toad's\n\
         benches/population.rs for the hand-written SIMD pass), so\n\
         read the ratio column, not the absolute times. The solvers' numerical rules and the\n\
         agreement tests are described in toad-kin's `smoothed.rs` and toad-sim's `linalg.rs`.\n\
         Measured on {machine} (shared with other work, so noisy).\n\n\
         | computation | variant | mean | 95 % CI | vs first row |\n|---|---|---|---|---|\n"
    );
    for c in CHOICES {
        let mut first = None;
        for (id, variant) in c.variants {
            let path = root
                .join("target/criterion")
                .join(c.group)
                .join(id)
                .join("new/estimates.json");
            if c.package == "toad" && !path.exists() {
                continue; // an instruction set this CPU does not have
            }
            let e = read_estimate(root, &format!("{}/{id}", c.group))?;
            let base = *first.get_or_insert(e.mean);
            writeln!(
                s,
                "| {} | {variant} | {} | {} – {} | {:.2}× |",
                c.what,
                human(e.mean),
                human(e.low),
                human(e.high),
                e.mean / base
            )?;
        }
    }
    s.push('\n');
    Ok(s)
}

fn run_benches(root: &Path, quick: bool) -> Result<()> {
    let mut seen = Vec::new();
    for b in BENCHES.iter().chain(CLOSED_LOOP) {
        if seen.contains(&(b.package, b.bench)) {
            continue;
        }
        seen.push((b.package, b.bench));
        let mut cmd = cargo(root);
        cmd.args(["bench", "-p", b.package, "--bench", b.bench, "--"]);
        if quick {
            cmd.args(["--warm-up-time", "1", "--measurement-time", "2"]);
        }
        run(&mut cmd)?;
    }
    for (load, summary) in DEADLINE_RUNS {
        let burners = if load == "loaded" {
            spawn_burners(std::thread::available_parallelism().map_or(2, |n| n.get()))?
        } else {
            Vec::new()
        };
        let mut cmd = cargo(root);
        cmd.args(["bench", "-p", "toad", "--bench", "deadline", "--"])
            .env("TOAD_DEADLINE_SUMMARY", root.join("target").join(summary));
        if quick {
            cmd.args(["--warm-up-time", "0.2", "--measurement-time", "0.5"]);
        }
        let result = run(&mut cmd);
        for mut burner in burners {
            let _ = burner.kill();
            let _ = burner.wait();
        }
        result?;
    }
    let mut cmd = cargo(root);
    cmd.args(["bench", "-p", "toad-sim", "--bench", "scoring", "--"]);
    if quick {
        cmd.args(["--warm-up-time", "1", "--measurement-time", "2"]);
    }
    run(&mut cmd)?;
    let lt = crate::libtorch::ensure(root)?;
    let mut cmd = cargo(root);
    with_malloc_settings(&mut cmd, RECOMMENDED);
    lt.apply(&mut cmd)
        .args(["bench", "-p", "toad-scorer-torch", "--bench", "score", "--"]);
    if quick {
        cmd.args(["--warm-up-time", "1", "--measurement-time", "3"]);
    }
    run(&mut cmd)?;
    let mut cmd = cargo(root);
    with_malloc_settings(&mut cmd, RECOMMENDED);
    lt.apply(&mut cmd).args([
        "bench",
        "-p",
        "toad-scorer-torch",
        "--bench",
        "frames",
        "--",
    ]);
    run(&mut cmd)?;
    run_peer_bench(root, quick)?;
    crate::heap_trim::run_processes(root, quick)
}

/// The PyTorch peer bench, in the venv whose torch matches libtorch (installed on first use).
fn run_peer_bench(root: &Path, quick: bool) -> Result<()> {
    let lt = crate::libtorch::ensure(root)?;
    // Absolute but not canonicalised: the venv's python is a symlink whose target is the
    // interpreter without the venv's packages.
    let python = crate::fixtures::venv(root)?;
    // Made before the run, not after: on a fresh target (`--peer-only` before any criterion
    // bench) the bench would otherwise fail at its last step, writing the summary.
    let summary = root.join(PEER_SUMMARY);
    if let Some(dir) = summary.parent() {
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut cmd = cargo(root);
    with_malloc_settings(&mut cmd, RECOMMENDED);
    lt.apply(&mut cmd)
        .args(["bench", "-p", "toad-scorer-torch", "--bench", "peer"])
        .env("TOAD_PEER_PYTHON", &python)
        .env("TOAD_PEER_SUMMARY", &summary);
    if quick {
        cmd.env("TOAD_PEER_BUDGET_S", "2");
    }
    run(&mut cmd)
}

/// Where the frames bench records its malloc settings (its `MALLOC_ENV_FILE`).
const FRAMES_MALLOC_ENV: &str = "target/criterion/frames_malloc_env.json";

/// Heading of the closed-loop section, which `--closed-loop-only` replaces in place.
const CLOSED_LOOP_HEADING: &str = "## A closed-loop episode (toad-sim's runner with TOAD)";

/// The closed-loop section: what one iteration does, and the table against the target.
fn closed_loop_section(root: &Path) -> Result<String> {
    Ok(format!(
        "{CLOSED_LOOP_HEADING}\n\n\
         One 20 s episode per iteration (toad's benches/closed_loop.rs): 40 key frames, each the\n\
         scene the ego is in, 16 imitation proposals ranked by the noisy oracle, TOAD's search\n\
         (K = 5, M = 64, E = 8: 322 oracle scorings), 0.5 s of tracker and bicycle model, the\n\
         reactive world, and HUGSIM's scores at the end; one thread. Most of it is the oracle's\n\
         scoring of PDMS alone (`SceneEval::aggregate`, which skips what PDMS does not read and\n\
         stops where it is 0): the ego's simulation, its footprint against the drivable area,\n\
         the comfort filters, and the reactive agents a plan can reach (the highway's dense\n\
         traffic, whose leader searches dominate there); each frame also builds its scene (the\n\
         map in the ego's frame, the expert's and the reference planner's rollouts).\n\n{}\n",
        bench_table(root, CLOSED_LOOP)?
    ))
}

/// Runs only the closed-loop benches and rewrites only their section of this CPU kind's page,
/// leaving the rest as the last full run wrote it.
pub fn closed_loop_only(root: &Path, quick: bool) -> Result<()> {
    let mut cmd = cargo(root);
    cmd.args(["bench", "-p", "toad", "--bench", "closed_loop", "--"]);
    if quick {
        cmd.args(["--warm-up-time", "1", "--measurement-time", "2"]);
    }
    run(&mut cmd)?;
    let path = performance_doc(root);
    let doc = fs::read_to_string(&path).with_context(|| format!("no {}", path.display()))?;
    if !doc.contains(CLOSED_LOOP_HEADING) {
        anyhow::bail!(
            "{} has no section {CLOSED_LOOP_HEADING:?}: run `cargo xtask bench-latency` once",
            path.display()
        );
    }
    let section = closed_loop_section(root)?;
    fs::write(&path, replace_section(&doc, CLOSED_LOOP_HEADING, &section))?;
    println!("wrote {}", path.display());
    Ok(())
}

/// Heading of the side-by-side section, which `--peer-only` replaces in place.
pub(crate) const PEER_HEADING: &str =
    "## Side by side with a PyTorch loop (the reference's semantics)";

/// Runs only the PyTorch peer bench and rewrites only its section of this CPU kind's page (with
/// its subsections), leaving the rest as the last full run wrote it.
pub fn peer_only(root: &Path, quick: bool) -> Result<()> {
    run_peer_bench(root, quick)?;
    let path = performance_doc(root);
    let doc = fs::read_to_string(&path).with_context(|| format!("no {}", path.display()))?;
    let summary = read_peer_summary(root)?;
    let section = peer_section(&summary)?;
    if !doc.contains(PEER_HEADING) {
        anyhow::bail!(
            "{} has no section {PEER_HEADING:?}: run `cargo xtask bench-latency` once",
            path.display()
        );
    }
    fs::write(&path, replace_section(&doc, PEER_HEADING, &section))?;
    println!("wrote {}", path.display());
    Ok(())
}

/// The peer bench's summary (target/criterion/peer.json).
fn read_peer_summary(root: &Path) -> Result<serde_json::Value> {
    let path = root.join(PEER_SUMMARY);
    let text = fs::read_to_string(&path)
        .with_context(|| format!("no {} (run the peer bench)", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("malformed {}", path.display()))
}

/// Where the peer bench (toad-scorer-torch's benches/peer.rs) leaves its medians.
const PEER_SUMMARY: &str = "target/criterion/peer.json";

/// `count` processes that spin until killed: the load of the deadline bench's second run.
fn spawn_burners(count: usize) -> Result<Vec<std::process::Child>> {
    (0..count)
        .map(|_| {
            std::process::Command::new("sh")
                .args(["-c", "while :; do :; done"])
                .spawn()
                .context("could not start a busy process for the loaded deadline run")
        })
        .collect()
}

/// The deadline table of one run (the summary benches/deadline.rs of toad writes): p50, p99 and
/// max against the budget, with the targets (p99 ≤ budget + 5 %, max ≤ budget + 10 %) marked.
fn deadline_table(root: &Path, summary: &str) -> Result<String> {
    let path = root.join("target").join(summary);
    let text = fs::read_to_string(&path)
        .with_context(|| format!("no deadline summary {}", path.display()))?;
    let cells: Vec<serde_json::Value> =
        serde_json::from_str(&text).with_context(|| format!("malformed {}", path.display()))?;
    let mut table = String::new();
    writeln!(
        table,
        "| scorer per call | budget | calls | p50 | p99 | max | p99 / budget | max / budget | iterations (p50) | τ_base unscored |"
    )?;
    writeln!(table, "|---|---|---|---|---|---|---|---|---|---|")?;
    for c in &cells {
        let get = |k: &str| {
            c[k].as_f64()
                .with_context(|| format!("{k} missing in {}", path.display()))
        };
        let budget_ms = get("budget_ms")?;
        let budget = budget_ms * 1e6;
        let (p50, p99, max) = (get("p50_ns")?, get("p99_ns")?, get("max_ns")?);
        let mark = |ratio: f64, limit: f64| if ratio <= limit { "" } else { " ✗" };
        writeln!(
            table,
            "| {} | {} ms | {} | {} | {} | {} | {:.3}{} | {:.3}{} | {} | {:.1} % |",
            human(get("scorer_us")? * 1e3),
            budget_ms,
            get("calls")?,
            human(p50),
            human(p99),
            human(max),
            p99 / budget,
            mark(p99 / budget, 1.05),
            max / budget,
            mark(max / budget, 1.10),
            get("iterations_p50")?,
            100.0 * get("unscored_share")?
        )?;
    }
    Ok(table)
}

/// Writes this CPU kind's performance page from the results criterion left under
/// target/criterion (the line linking the other kinds' pages is added by [`link_pages`]).
fn report(root: &Path) -> Result<()> {
    let machine = machine_description();
    let kind = cpu_kind();
    let path = performance_doc(root);
    let table = bench_table(root, BENCHES)?;
    let closed_loop = closed_loop_section(root)?;
    let mut sim = String::new();
    writeln!(
        sim,
        "| benchmark | mean | 95 % CI | target | mean / target |"
    )?;
    writeln!(sim, "|---|---|---|---|---|")?;
    let sim_rows = SIM_FAMILIES
        .iter()
        .map(|f| {
            (
                format!("score/one_trajectory_{f}"),
                format!("score one trajectory (LQR + bicycle at 10 Hz, every sub-metric), {f}"),
                SIM_SCORE_TARGET_NS,
            )
        })
        .chain(["Navtest", "Navhard"].map(|split| {
            (
                format!("throughput/generate_and_score_1000x64_{split}"),
                format!("generate and score 1 000 scenes × 64 trajectories (rayon), {split}-like"),
                SIM_BULK_TARGET_NS,
            )
        }));
    for (id, what, target) in sim_rows {
        let e =
            read_estimate(root, &id).with_context(|| format!("no criterion estimate for {id}"))?;
        writeln!(
            sim,
            "| {what} | {} | {} – {} | {} | {:.2} |",
            human(e.mean),
            human(e.low),
            human(e.high),
            human(target),
            e.mean / target
        )?;
    }
    let mut torch = String::new();
    writeln!(
        torch,
        "| head | module forward | TorchScorer::score | wrapper overhead (target ≤ 2 %) | rounds |"
    )?;
    writeln!(torch, "|---|---|---|---|---|")?;
    // One process times every head, so the first head's record holds for all.
    let mut score_malloc = None;
    for (name, what) in HEADS {
        let path = root
            .join("target/criterion")
            .join(format!("score_64_{name}/interleaved.json"));
        let json: serde_json::Value = serde_json::from_str(&fs::read_to_string(&path)?)
            .with_context(|| format!("malformed {}", path.display()))?;
        score_malloc.get_or_insert_with(|| recorded_settings(&json["malloc_env"]));
        let get = |k: &str| json[k].as_f64().context("malformed interleaved.json");
        let (module, wrapper) = (get("module_ns")?, get("wrapper_ns")?);
        writeln!(
            torch,
            "| {what} | {} | {} | {:+.2} % | {} |",
            human(module),
            human(wrapper),
            100.0 * (wrapper / module - 1.0),
            get("rounds")?
        )?;
    }
    let mut frames = String::new();
    writeln!(
        frames,
        "| head | B | time per call | frames / s | vs B = 1 |"
    )?;
    writeln!(frames, "|---|---|---|---|---|")?;
    for (name, what) in FRAME_HEADS {
        let group = format!("frames_{name}");
        if let Some(reason) = skipped(root, &group) {
            writeln!(
                frames,
                "| {what} | — | not run: the head does not load on this CPU ({reason}) | — | — |"
            )?;
            continue;
        }
        let mut single = None;
        for b in FRAMES {
            let e = read_estimate(root, &format!("frames_{name}/{b}"))?;
            let rate = b as f64 / (e.mean * 1e-9);
            let base = *single.get_or_insert(rate);
            writeln!(
                frames,
                "| {what} | {b} | {} | {rate:.1} | {:.2}× |",
                human(e.mean),
                rate / base
            )?;
        }
    }
    let frames_malloc = match fs::read_to_string(root.join(FRAMES_MALLOC_ENV)) {
        Ok(text) => recorded_settings(
            &serde_json::from_str(&text)
                .with_context(|| format!("malformed {FRAMES_MALLOC_ENV}"))?,
        ),
        // Runs from before the bench recorded its settings used glibc's default.
        Err(_) => recorded_settings(&serde_json::Value::Null),
    };
    let score_malloc = score_malloc.context("no TorchScript head was timed")?;
    let peer = peer_section(&read_peer_summary(root)?)?;
    let heap_trim = crate::heap_trim::section_of_last_run(root)?;
    let deadline_quiet = deadline_table(root, DEADLINE_RUNS[0].1)?;
    let deadline_loaded = deadline_table(root, DEADLINE_RUNS[1].1)?;
    let doc = format!(
        "# Performance\n\n\
         Generated by `cargo xtask bench-latency` (criterion, release build); do not edit by hand.\n\n\
         Machine: {machine}.\n\n\
         These machines are shared and noisy: read the ratios of figures taken in one run, not\n\
         absolute values across runs.\n\n\
         ## The search without a scorer\n\n{table}\n\
         For scale, the same search in PyTorch with a scorer that returns 0 is the first rows of\n\
         \"Side by side with a PyTorch loop\" below (measured in this run).\n\n\
         ## The deadline (ToadConfig::deadline)\n\n\
         `optimize` with K = 100 (so the budget always binds), M = 64, 8 proposals and a scorer that\n\
         busy-waits a fixed time per call, its cost configured as `iteration_estimate`; every call's\n\
         wall time after the optimiser's first (toad's benches/deadline.rs, criterion). An iteration\n\
         starts only when it and the final selection are predicted to fit, so the call as a whole\n\
         should end within the budget: target p99 ≤ budget + 5 %, max ≤ budget + 10 % on a quiet\n\
         machine (✗ where missed). Where not even the selection fits, τ_base comes back at once,\n\
         unscored (the last column).\n\n\
         On the machine as it is:\n\n{deadline_quiet}\n\
         With one busy process per core competing (the same grid, run right after): the scheduler\n\
         preempts the search mid-iteration, and the overshoot is what a preemption costs.\n\n{deadline_loaded}\n\
         ## The benchmark's scoring (toad-sim)\n\n{sim}\n\
         {closed_loop}\
         ## Scoring 64 trajectories with a TorchScript head (toad-scorer-torch)\n\n\
         The module's own `forward` on a prebuilt float32 tensor, and `TorchScorer::score` (pose\n\
         conversion, the call, reading the scores back): medians of calls alternated one by one in\n\
         the same run (robust to load from other processes), libtorch 2.15.0 on 2 intra-op threads.\n\
         The bench process ran with {score_malloc} (docs/scorer-contract.md, \"Memory between calls\").\n\n{torch}\n\
         ## Frames in lockstep (Optimizer::optimize_frames with a TorchScript scorer)\n\n\
         B frames optimised together, K = 5, M = 64, 16 proposals each: every iteration makes one\n\
         `forward_frames` call for all B × 64 samples. The folded head (fixtures/scorers/make_folded.py)\n\
         is the float32 head with its attention projections folded and its score heads fused (the\n\
         same function, 16 % fewer multiply-adds). The bf16 head (fixtures/scorers/make_bf16.py)\n\
         runs its network in bfloat16 and aggregates the scores in float32; the packed heads\n\
         (fixtures/scorers/make_packed.py) are its network in float32 and in bfloat16 with each\n\
         oneDNN product's weight packed once, at load, in the layout this CPU's kernels read; the int8 head\n\
         (fixtures/scorers/make_int8.py) rounds every product's inputs to uint8 on a range fixed at\n\
         export, row by row, so its `forward_frames` batches frames too (docs/scorer-contract.md). The speed-up over\n\
         B = 1 depends on how well this CPU runs B = 1, so the batched target is stated against the\n\
         machine's roofline instead (\"The batched target against the roofline\", below). The bench\n\
         process ran with {frames_malloc}.\n\n{frames}\n\
         {peer}\
         {heap_trim}\
         {choices}\
         {ablation}",
        choices = choices_section(root)?,
        ablation = crate::ablation_cost::section_for_kind(root, kind)?,
    );
    fs::write(&path, doc)?;
    println!("wrote {}", path.display());
    link_pages(root)
}

/// The table of `benches`: each one's criterion estimate against its target.
fn bench_table(root: &Path, benches: &[Bench]) -> Result<String> {
    let mut table = String::new();
    writeln!(
        table,
        "| benchmark | mean | 95 % CI | target | mean / target |"
    )?;
    writeln!(table, "|---|---|---|---|---|")?;
    for b in benches {
        let estimate = read_estimate(root, b.id)
            .with_context(|| format!("no criterion estimate for {}", b.id))?;
        let ratio = b
            .target_ns
            .map(|t| format!("{:.2}", estimate.mean / t))
            .unwrap_or_else(|| "—".into());
        writeln!(
            table,
            "| {} | {} | {} – {} | {} | {} |",
            b.what,
            human(estimate.mean),
            human(estimate.low),
            human(estimate.high),
            b.target_ns.map(human).unwrap_or_else(|| "—".into()),
            ratio
        )?;
    }
    Ok(table)
}

/// Why a bench skipped criterion group `group` on this machine (the marker the torch benches
/// write in its results' directory when a head does not load), or `None` when it ran.
fn skipped(root: &Path, group: &str) -> Option<String> {
    fs::read_to_string(
        root.join("target/criterion")
            .join(group)
            .join("skipped.txt"),
    )
    .ok()
    .map(|r| short_reason(&r))
}

/// A load failure's reason in one clause: the message without the TorchScript interpreter's
/// traceback header, up to its first full stop (oneDNN appends a hint to rerun verbosely).
pub(crate) fn short_reason(reason: &str) -> String {
    let reason = reason.trim().replace(
        "The following operation failed in the TorchScript interpreter. ",
        "",
    );
    match reason.find(". ") {
        Some(end) => reason[..end].to_string(),
        None => reason.trim_end_matches('.').to_string(),
    }
}

struct Estimate {
    mean: f64,
    low: f64,
    high: f64,
}

fn read_estimate(root: &Path, id: &str) -> Result<Estimate> {
    let path = root
        .join("target/criterion")
        .join(id)
        .join("new/estimates.json");
    let json: serde_json::Value = serde_json::from_str(&fs::read_to_string(&path)?)?;
    let mean = &json["mean"];
    let get = |v: &serde_json::Value| v.as_f64().context("malformed estimates.json");
    Ok(Estimate {
        mean: get(&mean["point_estimate"])?,
        low: get(&mean["confidence_interval"]["lower_bound"])?,
        high: get(&mean["confidence_interval"]["upper_bound"])?,
    })
}

pub(crate) fn human(ns: f64) -> String {
    if ns < 1e3 {
        format!("{ns:.1} ns")
    } else if ns < 1e6 {
        format!("{:.2} µs", ns / 1e3)
    } else if ns < 1e9 {
        format!("{:.3} ms", ns / 1e6)
    } else {
        format!("{:.2} s", ns / 1e9)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_load_failure_is_reported_in_one_clause() {
        assert_eq!(
            super::short_reason(
                "`forward` failed: The following operation failed in the TorchScript \
                 interpreter. could not create a primitive. Run workload with ONEDNN_VERBOSE.\n"
            ),
            "`forward` failed: could not create a primitive"
        );
        assert_eq!(super::short_reason("no such file."), "no such file");
    }
}
