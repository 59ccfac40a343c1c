//! The Rust optimiser side by side with a PyTorch loop that has the public reference's
//! semantics (benches/reference_loop.py), on the same TorchScript head, frames and proposals.
//!
//! For each head and each (K, B) cell, one Rust `optimize_frames` call and one call of the
//! PyTorch loop alternate, round after round, so that both see the same load from whatever
//! else runs on the machine; each side times its own call (the PyTorch one inside its process,
//! without the pipe). Medians and their ratio go to the JSON file `TOAD_PEER_SUMMARY` names.
//!
//! Run through `cargo xtask bench-latency`, which provides the Python (target/torch-venv, with
//! the PyTorch that matches libtorch) and libtorch: `TOAD_PEER_PYTHON=<python>` is required.
//! `TOAD_PEER_HEADS` (default `none,small,drivor,drivor_folded,drivor_packed,drivor_bf16,
//! drivor_bf16_packed,drivor_int8`; `none` is a scorer that returns 0, the search work alone)
//! picks the heads, and `TOAD_PEER_BUDGET_S` (default 20) the seconds per cell, spent on 3 to 30
//! rounds after one warm-up round.
//! `TOAD_PEER_ITERATIONS` (default `5,100`) picks the grid's K, and `TOAD_PEER_GRID_ONLY=1` runs
//! the grid alone (no calls timed alone, no end-of-run rates, no export selection): the form
//! `cargo xtask bench-latency --heap-trim-only` runs in alternating processes under different
//! glibc malloc settings (`MALLOC_TRIM_THRESHOLD_`, `MALLOC_MMAP_THRESHOLD_`, which the summary
//! records as glibc read them at the process's start). Each cell also records the minor page
//! faults per search call on both sides.
//!
//! Then, per head, its calls timed alone (no search around them) with PyTorch's FLOP count of
//! each. The machine's roofline at the head's shapes (float32 and bfloat16 matmul rates, the int8
//! quantised linear's) is sampled between the head's calls, in the grid and alone, so that each
//! figure is set against the rate of the same moment; the rates measured once at the end are
//! kept too.

#![allow(missing_docs)]

mod support;

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use toad::{
    FrameRequest, Optimizer, Pose, Problem, RewardError, Scorer, ToadConfig, Trajectory,
    TrajectoryBatch, ZeroScorer,
};
use toad_scorer_torch::TorchScorer;
use toad_scorer_torch::tch::{Kind, Tensor};

use support::{fixture, observation, proposal_controls, proposals, speed, try_load};

/// The frame counts and (unless `TOAD_PEER_ITERATIONS` says otherwise) iteration counts of the
/// grid.
const FRAMES: [usize; 2] = [1, 16];
const ITERATIONS: &str = "5,100";
/// Rounds before timing starts (the first calls load kernels and grow buffers).
const WARM_UP: usize = 1;
/// At least this many timed rounds: the DrivoR-size head at K = 100 and B = 16 takes about half a
/// minute per call and side, so a cell's budget buys only a few.
const MIN_ROUNDS: usize = 3;
const MAX_ROUNDS: usize = 30;
/// Intra-op threads on both sides.
const THREADS: usize = 2;
/// The head name of a scorer that returns 0: the search work alone.
const ZERO_HEAD: &str = "none";

/// The PyTorch loop as a child process speaking one JSON line per command.
struct Peer {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Peer {
    fn spawn(python: &str) -> Peer {
        let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benches/reference_loop.py");
        let mut child = Command::new(python)
            .arg(&script)
            .arg(THREADS.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {python} {}: {e}", script.display()));
        let stdin = child.stdin.take().expect("piped");
        let stdout = BufReader::new(child.stdout.take().expect("piped"));
        Peer {
            child,
            stdin,
            stdout,
        }
    }

    fn ask(&mut self, message: &Value) -> String {
        writeln!(self.stdin, "{message}").expect("the PyTorch loop reads its stdin");
        self.stdin.flush().expect("flush");
        let mut line = String::new();
        self.stdout.read_line(&mut line).expect("reply");
        assert!(
            !line.is_empty(),
            "the PyTorch loop exited (its error is above)"
        );
        line.trim().to_string()
    }

    /// The int8 product's rate at `rows` rows (G operations/s), the median of `samples`
    /// timings in the PyTorch process.
    fn int8_rate(&mut self, rows: i64, samples: usize) -> f64 {
        let reply = self.ask(&json!({"cmd": "rate", "rows": rows, "samples": samples}));
        reply
            .parse::<f64>()
            .unwrap_or_else(|_| panic!("the PyTorch loop answered {reply:?}"))
    }

    /// One search of the first `frames` frames: its own time in seconds and the minor page
    /// faults the PyTorch process took during it.
    fn run(&mut self, iterations: usize, frames: usize) -> (f64, f64) {
        let reply = self.ask(&json!({"cmd": "run", "k": iterations, "frames": frames}));
        let numbers: Vec<f64> = reply.split(' ').filter_map(|x| x.parse().ok()).collect();
        match numbers[..] {
            [nanoseconds, faults] => (nanoseconds * 1e-9, faults),
            _ => panic!("the PyTorch loop answered {reply:?}"),
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "{}", json!({"cmd": "quit"}));
        let _ = self.child.wait();
    }
}

fn tensor_json(t: &Tensor) -> Value {
    let t = t.to_kind(Kind::Float).contiguous();
    let values = Vec::<f32>::try_from(t.flatten(0, -1)).expect("float tensor");
    json!([t.size(), values])
}

fn trajectory_json(t: &Trajectory) -> Value {
    Value::Array(
        t.poses()
            .iter()
            .map(|p| json!([p.x, p.y, p.heading]))
            .collect(),
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A scorer that adds the time spent in its calls to `spent`: what a search call's time inside
/// the scorer is, as opposed to its own work.
struct Timed<S> {
    inner: S,
    spent: Duration,
}

impl<S: Scorer> Scorer for Timed<S> {
    type Observation = S::Observation;
    type Features = S::Features;

    fn encode(&mut self, observation: &Self::Observation) -> Result<Self::Features, RewardError> {
        self.inner.encode(observation)
    }

    fn score(
        &mut self,
        features: &Self::Features,
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        let start = Instant::now();
        let result = self.inner.score(features, batch, scores);
        self.spent += start.elapsed();
        result
    }

    fn score_frames(
        &mut self,
        features: &[&Self::Features],
        batch: TrajectoryBatch<'_>,
        scores: &mut [f64],
    ) -> Result<(), RewardError> {
        let start = Instant::now();
        let result = self.inner.score_frames(features, batch, scores);
        self.spent += start.elapsed();
        result
    }
}

/// What each timed Rust search call of a cell spent inside its scorer and its module (seconds),
/// and the minor page faults it took.
#[derive(Default)]
struct Split {
    in_scorer: Vec<f64>,
    in_module: Vec<f64>,
    faults: Vec<f64>,
}

/// Every (K, B) cell of one head: Rust and the PyTorch loop alternating. `module_time` reads
/// the scorer's time inside its module so far (zero for a scorer without one): the part of its
/// calls that is the network, as opposed to the wrapper around it.
#[allow(clippy::too_many_arguments)]
fn measure<S: Scorer>(
    head: &str,
    scorer: &mut S,
    module_time: fn(&S) -> Duration,
    features: &[S::Features],
    plans: &[Vec<Trajectory>],
    peer: &mut Peer,
    mut roofline: Option<&mut Roofline>,
    grid: &Grid,
    cells: &mut Vec<Value>,
) {
    let budget = grid.budget;
    for &iterations in &grid.iterations {
        for &b in &FRAMES {
            let requests: Vec<FrameRequest<'_, S::Features>> = (0..b)
                .map(|f| FrameRequest {
                    features: &features[f],
                    problem: Problem::new(&plans[f], 0, speed(f)),
                    seed: f as u64,
                })
                .collect();
            let config = ToadConfig {
                iterations,
                ..ToadConfig::default()
            };
            let mut optimizer = Optimizer::new(config).expect("valid config");
            let mut timed = Timed {
                inner: &mut *scorer,
                spent: Duration::ZERO,
            };
            // Per timed call: its time inside the scorer and inside the module, and its minor
            // page faults (memory glibc had handed back to the OS, mapped in again).
            let mut split = Split::default();
            let mut rust_call = |split: &mut Split| {
                timed.spent = Duration::ZERO;
                let before = module_time(&*timed.inner);
                let faults_before = support::minor_faults();
                let start = Instant::now();
                let results = optimizer.optimize_frames(&mut timed, &requests);
                let t = start.elapsed().as_secs_f64();
                let faults = support::faults_since(faults_before);
                assert!(
                    results
                        .iter()
                        .all(|r| r.as_ref().is_ok_and(|o| o.scorer_error.is_none()))
                );
                split.in_scorer.push(timed.spent.as_secs_f64());
                split
                    .in_module
                    .push((module_time(&*timed.inner) - before).as_secs_f64());
                split.faults.extend(faults.map(|f| f as f64));
                t
            };
            // The PyTorch side's (time, page faults) per search.
            let (mut rust, mut torch) = (Vec::new(), Vec::<(f64, f64)>::new());
            for _ in 0..WARM_UP {
                rust.push(rust_call(&mut split));
                torch.push(peer.run(iterations, b));
            }
            let per_round = (rust.iter().sum::<f64>() + torch.iter().map(|(t, _)| t).sum::<f64>())
                / WARM_UP as f64;
            let rounds = ((budget / per_round) as usize).clamp(MIN_ROUNDS, MAX_ROUNDS);
            rust.clear();
            torch.clear();
            split = Split::default();
            let mut rates = Vec::new();
            for _ in 0..rounds {
                rust.push(rust_call(&mut split));
                torch.push(peer.run(iterations, b));
                if let Some(roofline) = roofline.as_deref_mut() {
                    rates.push(roofline.sample(64 * b as i64, peer));
                }
            }
            let (torch, torch_faults): (Vec<f64>, Vec<f64>) = torch.into_iter().unzip();
            let (r, t) = (median(rust), median(torch));
            let (inside, module) = (median(split.in_scorer), median(split.in_module));
            let rust_faults = (!split.faults.is_empty()).then(|| median(split.faults));
            let own_roofline = roofline
                .as_deref()
                .map(|roofline| roofline.record(median(rates)));
            eprintln!(
                "peer: {head} K = {iterations} B = {b}: Rust {:.3} ms, PyTorch {:.3} ms, \
                 PyTorch / Rust {:.2} ({rounds} rounds)",
                r * 1e3,
                t * 1e3,
                t / r
            );
            cells.push(json!({
                "head": head, "iterations": iterations, "frames": b,
                "rust_s": r, "rust_in_scorer_s": inside, "rust_in_module_s": module,
                "pytorch_s": t, "rounds": rounds, "roofline": own_roofline,
                "rust_minor_faults": rust_faults, "pytorch_minor_faults": median(torch_faults),
            }));
        }
    }
}

/// Starts the PyTorch loop on `head` (`none`: a scorer that returns 0) with the frames' proposals;
/// also returns PyTorch's FLOP count of one head call for each of [`FLOP_SHAPES`].
fn start_peer(python: &str, head: &str, plans: &[Vec<Trajectory>]) -> (Peer, Vec<f64>) {
    let mut peer = Peer::spawn(python);
    let frames: Vec<Value> = plans
        .iter()
        .enumerate()
        .map(|(b, p)| {
            let controls: Vec<Value> = proposal_controls(b)
                .iter()
                .map(|u| u.iter().map(|c| json!([c.accel, c.yaw_rate])).collect())
                .collect();
            json!({
                "speed": speed(b),
                "proposals": p.iter().map(trajectory_json).collect::<Vec<_>>(),
                "controls": controls,
            })
        })
        .collect();
    let (module, observation) = if head == ZERO_HEAD {
        (Value::Null, Vec::new())
    } else {
        let module = support::fixture(&format!("{head}.pt"))
            .display()
            .to_string();
        (
            json!(module),
            observation(head).iter().map(tensor_json).collect(),
        )
    };
    let reply = peer.ask(&json!({
        "cmd": "load", "module": module, "observation": observation, "frames": frames,
    }));
    let numbers: Vec<f64> = reply
        .strip_prefix("ok ")
        .map(|rest| rest.split(' ').filter_map(|x| x.parse().ok()).collect())
        .unwrap_or_default();
    assert_eq!(
        numbers.len(),
        1 + FLOP_SHAPES.len(),
        "the PyTorch loop could not load {head}: {reply:?}"
    );
    let round_trip = numbers[0];
    // Float32 rollouts of 4 s at ≤ 7 m/s: rounding stays far below a millimetre.
    assert!(
        round_trip < 1e-3,
        "the PyTorch loop's kinematics differ from toad-kin's BM: its rollout puts the proposals' \
         controls up to {round_trip} m away from them"
    );
    (peer, numbers[1..].to_vec())
}

/// The (frames, trajectories per frame) of the head calls whose FLOPs the peer counts: the
/// search's calls on M samples and its final call on (τ_mean, τ_base), at B = 1 and 16.
const FLOP_SHAPES: [(usize, usize); 4] = [(1, 64), (16, 64), (1, 2), (16, 2)];

/// Median time of one head call on `frames` × `n` trajectories, alone (no search around it);
/// with a roofline, also the median of its samples at `frames` × 64 rows, one after each call.
fn forward_alone<S: Scorer>(
    scorer: &mut S,
    features: &[S::Features],
    plans: &[Vec<Trajectory>],
    frames: usize,
    n: usize,
    budget: f64,
    mut roofline: Option<(&mut Roofline, &mut Peer)>,
) -> (f64, Option<f64>) {
    let poses: Vec<Pose> = (0..frames)
        .flat_map(|f| {
            (0..n).flat_map(move |i| plans[f][i % plans[f].len()].poses().iter().copied())
        })
        .collect();
    let refs: Vec<&S::Features> = features[..frames].iter().collect();
    let mut scores = vec![0.0; frames * n];
    let call = || {
        let batch = TrajectoryBatch::new(&poses, 8).expect("8 poses each");
        let start = Instant::now();
        scorer
            .score_frames(&refs, batch, &mut scores)
            .expect("the head scores");
        start.elapsed().as_secs_f64()
    };
    let mut rates = Vec::new();
    let t = median_of_rounds(budget, call, || {
        if let Some((roofline, peer)) = roofline.as_mut() {
            rates.push(roofline.sample(64 * frames as i64, peer));
        }
    });
    (t, (!rates.is_empty()).then(|| median(rates)))
}

/// Median time of one `encode` of the head's observation, alone: the once-per-frame part of a
/// search that stays outside `optimize_frames` (the caller encodes each frame's observation).
fn encode_alone(scorer: &mut TorchScorer, observation: &[Tensor], budget: f64) -> f64 {
    let call = || {
        let start = Instant::now();
        scorer.encode(observation).expect("the head encodes");
        start.elapsed().as_secs_f64()
    };
    median_of_rounds(budget, call, || {})
}

/// The median of `call`'s times (seconds) over as many rounds as `budget` seconds buy at the
/// first call's time (3 to 200, the first not counted), `between` run after each timed call.
fn median_of_rounds(budget: f64, mut call: impl FnMut() -> f64, mut between: impl FnMut()) -> f64 {
    let first = call();
    let rounds = ((budget / first.max(1e-6)) as usize).clamp(MIN_ROUNDS, 200);
    let times = (0..rounds)
        .map(|_| {
            let t = call();
            between();
            t
        })
        .collect();
    median(times)
}

/// The precision a fixture head's network computes in, which its roofline is measured in.
fn precision(head: &str) -> &'static str {
    match head {
        "drivor_bf16" | "drivor_bf16_packed" => "bfloat16",
        "drivor_int8" => "int8",
        _ => "float32",
    }
}

/// The product [rows, 256] @ [256, 1024] in `kind` (a DrivoR-size head's MLP over `rows`
/// trajectories), and how many of it make one timing (about 0.2 GFLOP).
struct Matmul {
    a: Tensor,
    b: Tensor,
    flops: f64,
    repeats: usize,
}

impl Matmul {
    fn new(kind: Kind, rows: i64) -> Matmul {
        let options = (kind, toad_scorer_torch::tch::Device::Cpu);
        let (a, b) = (
            Tensor::randn([rows, 256], options),
            Tensor::randn([256, 1024], options),
        );
        let flops = 2.0 * rows as f64 * 256.0 * 1024.0;
        let repeats = ((0.2e9 / flops) as usize).max(3);
        Matmul {
            a,
            b,
            flops,
            repeats,
        }
    }

    /// GFLOP/s of one timing, after as many products untimed: those wake the thread pool and
    /// bring the operands back into cache after the head (or the other process) ran.
    fn rate(&self) -> f64 {
        for _ in 0..self.repeats {
            let _ = self.a.matmul(&self.b);
        }
        let start = Instant::now();
        for _ in 0..self.repeats {
            let _ = self.a.matmul(&self.b);
        }
        self.flops * self.repeats as f64 / start.elapsed().as_secs_f64() * 1e-9
    }
}

/// The machine's matmul rate (GFLOP/s) for [rows, 256] @ [256, 1024] in `kind` on the bench's
/// threads: the shapes of a DrivoR-size head's MLP over B × 64 trajectories; the median of 15
/// timings.
fn matmul_rate(kind: Kind, rows: i64) -> f64 {
    let product = Matmul::new(kind, rows);
    median((0..15).map(|_| product.rate()).collect())
}

/// A head's roofline sampled between its calls (one timing after each), so that a call and the
/// rate it is set against see the same load from the rest of the machine: matmuls in the head's
/// precision from Rust, or the int8 product from the PyTorch process.
struct Roofline {
    dtype: &'static str,
    products: Vec<(i64, Matmul)>,
}

impl Roofline {
    fn new(head: &str) -> Roofline {
        Roofline {
            dtype: precision(head),
            products: Vec::new(),
        }
    }

    /// One timing at `rows` rows, in GFLOP/s (G operations/s for int8).
    fn sample(&mut self, rows: i64, peer: &mut Peer) -> f64 {
        let kind = match self.dtype {
            "int8" => return peer.int8_rate(rows, 1),
            "bfloat16" => Kind::BFloat16,
            _ => Kind::Float,
        };
        let i = match self.products.iter().position(|(r, _)| *r == rows) {
            Some(i) => i,
            None => {
                self.products.push((rows, Matmul::new(kind, rows)));
                self.products.len() - 1
            }
        };
        self.products[i].1.rate()
    }

    /// The summary's record of a sampled rate.
    fn record(&self, gflops: f64) -> Value {
        json!({"dtype": self.dtype, "gflops": gflops})
    }
}

/// What the grid covers and how long each cell may take, from the environment.
struct Grid {
    /// The K of the grid (`TOAD_PEER_ITERATIONS`, default [`ITERATIONS`]).
    iterations: Vec<usize>,
    /// Seconds per cell (`TOAD_PEER_BUDGET_S`, default 20).
    budget: f64,
    /// The grid alone (`TOAD_PEER_GRID_ONLY=1`): no calls timed alone, no end-of-run rates, no
    /// export selection.
    only: bool,
}

impl Grid {
    fn from_env() -> Grid {
        let var = |name: &str| std::env::var(name).ok();
        let iterations = var("TOAD_PEER_ITERATIONS")
            .unwrap_or_else(|| ITERATIONS.into())
            .split(',')
            .map(|k| {
                k.trim()
                    .parse()
                    .expect("TOAD_PEER_ITERATIONS: K, comma-separated")
            })
            .collect();
        let budget = var("TOAD_PEER_BUDGET_S")
            .map_or(20.0, |s| s.parse().expect("TOAD_PEER_BUDGET_S: seconds"));
        Grid {
            iterations,
            budget,
            only: var("TOAD_PEER_GRID_ONLY").is_some_and(|v| v == "1"),
        }
    }
}

/// The machine's rates at the heads' shapes, each measured once after every head ran: float32
/// and bfloat16 matmuls from Rust, the int8 quantised linear from a PyTorch process.
fn end_of_run_rates(python: &str) -> Vec<Value> {
    toad_scorer_torch::tch::set_num_threads(THREADS as i32);
    let mut roofline = Vec::new();
    for (kind, name) in [(Kind::Float, "float32"), (Kind::BFloat16, "bfloat16")] {
        for rows in [64, 1024] {
            let rate = matmul_rate(kind, rows);
            eprintln!("peer: {name} matmul [{rows}, 256] @ [256, 1024]: {rate:.0} GFLOP/s");
            roofline.push(json!({"dtype": name, "rows": rows, "gflops": rate}));
        }
    }
    // The int8 head's products are PyTorch's quantised linear, which tch does not expose: its
    // rate comes from the PyTorch process (the same libtorch, the same threads).
    let mut peer = Peer::spawn(python);
    for rows in [64, 1024] {
        let rate = peer.int8_rate(rows, 15);
        eprintln!("peer: int8 quantised linear [{rows}, 256] @ [256, 1024]: {rate:.0} GOP/s");
        roofline.push(json!({"dtype": "int8", "rows": rows, "gflops": rate}));
    }
    roofline
}

fn main() {
    let python = std::env::var("TOAD_PEER_PYTHON").unwrap_or_else(|_| {
        eprintln!(
            "peer: set TOAD_PEER_PYTHON to a Python with torch 2.15 (`cargo xtask bench-latency` \
             runs this bench with target/torch-venv)"
        );
        std::process::exit(2)
    });
    let heads = std::env::var("TOAD_PEER_HEADS").unwrap_or_else(|_| {
        format!(
            "{ZERO_HEAD},small,drivor,drivor_folded,drivor_packed,drivor_bf16,\
             drivor_bf16_packed,drivor_int8"
        )
    });
    let grid = Grid::from_env();
    let budget = grid.budget;
    let max_frames = FRAMES[FRAMES.len() - 1];
    let plans: Vec<Vec<Trajectory>> = (0..max_frames).map(|b| proposals(speed(b), b)).collect();
    let mut cells = Vec::new();
    let mut calls = Vec::new();
    let mut head_flops = Vec::new();
    let mut skipped = Vec::new();
    let mut encodes = Vec::new();
    for head in heads.split(',') {
        if head == ZERO_HEAD {
            let (mut peer, _) = start_peer(&python, head, &plans);
            let features = vec![(); max_frames];
            measure(
                head,
                &mut ZeroScorer,
                |_| Duration::ZERO,
                &features,
                &plans,
                &mut peer,
                None,
                &grid,
                &mut cells,
            );
            continue;
        }
        // A head this machine cannot run (the bf16 one below AVX-512) is reported, not timed.
        let (mut scorer, features) = match try_load(head, max_frames) {
            Ok(loaded) => loaded,
            Err(reason) => {
                eprintln!("peer: {head}.pt does not load here, skipped: {reason}");
                skipped.push(json!({"head": head, "reason": reason}));
                continue;
            }
        };
        let (mut peer, flops) = start_peer(&python, head, &plans);
        for (&(frames, n), &flops) in FLOP_SHAPES.iter().zip(&flops) {
            head_flops.push(json!({
                "head": head, "frames": frames, "trajectories": n, "flops": flops,
            }));
        }
        let mut roofline = Roofline::new(head);
        measure(
            head,
            &mut scorer,
            |s| s.stats().module_time,
            &features,
            &plans,
            &mut peer,
            Some(&mut roofline),
            &grid,
            &mut cells,
        );
        if grid.only {
            continue;
        }
        let encode_s = encode_alone(&mut scorer, &observation(head), budget / 8.0);
        eprintln!("peer: {head} encode alone: {:.3} ms", encode_s * 1e3);
        encodes.push(json!({"head": head, "encode_s": encode_s}));
        for (&(frames, n), flops) in FLOP_SHAPES.iter().zip(flops) {
            // The roofline is set against the calls on 64 trajectories per frame only.
            let sampler = (n == 64).then_some((&mut roofline, &mut peer));
            let (t, rate) = forward_alone(
                &mut scorer,
                &features,
                &plans,
                frames,
                n,
                budget / 4.0,
                sampler,
            );
            eprintln!(
                "peer: {head} alone on {frames} × {n}: {:.3} ms, {:.1} GFLOP/s{}",
                t * 1e3,
                flops / t * 1e-9,
                rate.map_or(String::new(), |r| format!(" (roofline beside it {r:.0})"))
            );
            calls.push(json!({
                "head": head, "frames": frames, "trajectories": n, "forward_s": t, "flops": flops,
                "roofline": rate.map(|r| roofline.record(r)),
            }));
        }
        drop(peer);
    }
    let (roofline, selection) = if grid.only {
        (Vec::new(), json!([]))
    } else {
        (end_of_run_rates(&python), select_export(&heads))
    };
    let summary = json!({
        "threads": THREADS, "samples": 64, "proposals": 16, "cells": cells, "calls": calls,
        "head_flops": head_flops, "encodes": encodes,
        "roofline": roofline, "selection": selection, "skipped": skipped,
        // glibc reads these once, when the process starts; the PyTorch child inherits them.
        "malloc_env": support::malloc_env(),
    });
    match std::env::var("TOAD_PEER_SUMMARY") {
        Ok(path) => std::fs::write(&path, format!("{summary:#}\n"))
            .unwrap_or_else(|e| panic!("writing {path}: {e}")),
        Err(_) => println!("{summary:#}"),
    }
}

/// What `select_fastest` picks on this machine between the DrivoR-size float32 export, its
/// folded float32 one, its bf16 one and its int8 one, on one frame of 64 distinct trajectories (the 16 proposals at four accelerations),
/// timed at B = 1 and B = 16 frames per call: each export's median call and Spearman ρ against
/// float32, and the choice. Empty when the bench runs without the float32 head; an export is
/// left out where it does not load.
fn select_export(heads: &str) -> Value {
    let wanted: Vec<&str> = heads.split(',').collect();
    if !wanted.contains(&"drivor") {
        return json!([]);
    }
    let model = toad::KinematicModel::new(toad::Horizon::NAVSIM);
    let poses: Vec<Pose> = (0..4)
        .flat_map(|k| {
            proposal_controls(0).into_iter().map(move |controls| {
                controls
                    .iter()
                    .map(|c| toad::Control::new(c.accel + 0.3 * k as f64, c.yaw_rate))
                    .collect::<Vec<_>>()
            })
        })
        .flat_map(|controls| {
            model
                .rollout(&controls, speed(0))
                .expect("finite")
                .into_parts()
                .0
        })
        .collect();
    let batch = TrajectoryBatch::new(&poses, 8).expect("8 poses each");
    let mut out = Vec::new();
    for frames in FRAMES {
        let mut variants = Vec::new();
        for (name, file) in [
            ("float32", "drivor.pt"),
            ("folded float32", "drivor_folded.pt"),
            ("packed float32", "drivor_packed.pt"),
            ("bf16 network", "drivor_bf16.pt"),
            ("packed bf16 network", "drivor_bf16_packed.pt"),
            ("int8 products", "drivor_int8.pt"),
        ] {
            match toad_scorer_torch::TorchScorer::options()
                .intra_op_threads(THREADS)
                .load(fixture(file))
            {
                Ok(scorer) => variants.push(toad_scorer_torch::Variant::new(name, scorer)),
                Err(e) => eprintln!("peer: {file} does not load here ({e}); not a candidate"),
            }
        }
        let options = toad_scorer_torch::SelectOptions::default()
            .rounds(21)
            .frames(frames);
        let selection =
            toad_scorer_torch::select_fastest(variants, &observation("drivor"), batch, &options)
                .expect("select_fastest runs");
        for (i, r) in selection.reports.iter().enumerate() {
            eprintln!(
                "peer: select_fastest at B = {frames}: {} {:.3} ms, Spearman {:.4}{}",
                r.name,
                r.call.as_secs_f64() * 1e3,
                r.agreement,
                if i == selection.chosen {
                    " (chosen)"
                } else {
                    ""
                }
            );
            out.push(json!({
                "frames": frames, "name": r.name, "call_s": r.call.as_secs_f64(),
                "agreement": r.agreement, "accepted": r.accepted, "chosen": i == selection.chosen,
            }));
        }
    }
    json!(out)
}
