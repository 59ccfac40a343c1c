//! Dataset export for training scorers: (observation tokens, trajectories, sub-score targets) as
//! a safetensors file (`safetensors.torch.load_file` reads it directly).
//!
//! Tensors (S scenes, M trajectories per scene):
//!
//! | name | dtype | shape | content |
//! |---|---|---|---|
//! | `tokens` | F32 | [S, TOKENS, TOKEN_DIM] | [`crate::Observation`] tokens |
//! | `trajectories` | F32 | [S, M, 8, 3] | (x, y, heading) per pose |
//! | `targets` | F32 | [S, M, 13] | columns of [`TARGET_COLUMNS`] |
//! | `perceived_targets` | F32 | [S, M, 13] | the same columns in the perceived world ([`SceneEval::predicted`] with the agents at constant velocity): what the observation determines |
//! | `scene_seed` | I64 | \[S\] | the seed each scene was generated from |
//! | `family` | I64 | \[S\] | index into `Family::ALL` |
//! | `source` | I64 | [S, M] | 0 vocabulary, 1 control-space perturbation, 2 position-space perturbation, 3 expert, 4 imitation-planner proposal, 5 search-like sample, 6 hard negative drifting off the road, 7 hard negative braking to a crawl, 12 hard negative closing in (other writers of [`write_dataset`] use 8–11) |
//!
//! Rows of a scene come in that order: vocabulary, imitation proposals, control-space
//! perturbations, position-space perturbations, search-like samples, hard negatives, expert.
//! [`SceneRows::label`] and [`write_dataset`] write the same format for rows chosen elsewhere
//! (toad-eval's search-in-the-loop data). `__metadata__` (a
//! string-to-string map, as safetensors requires) records the split, the base seed, S, M, the
//! column names, the perturbation bases, the observation layout (`layout_version`: `"2"`;
//! `token_types`: the JSON list of [`crate::observation::token_types`], one type per token row) and the
//! generator and scene-format versions.

use std::io::Write;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use toad_kin::{ComfortLimits, Control, Horizon, KinematicModel, Pose, Trajectory};

use crate::SimError;
use crate::evaluation::Metrics;
use crate::generate::Benchmark;
use crate::observation::{AgentMotion, OBSERVATION_LAYOUT_VERSION, TOKEN_DIM, TOKENS, token_types};
use crate::planners::{ImitationFlaws, Vocabulary, imitation_proposals};
use crate::reference::pdm_candidates;
use crate::scene::{Family, Split, Subset};
use crate::scene_eval::SceneEval;

pub use crate::render::{render_episode_svg, render_svg};

/// Columns of the `targets` tensor.
pub const TARGET_COLUMNS: [&str; 13] = [
    "nc", "dac", "ddc", "tlc", "ep", "ep_v1", "ttc", "ttc_v1", "lk", "c", "hc", "pdms", "epdms",
];

/// A [`Metrics`] as the row of [`TARGET_COLUMNS`].
fn target_columns(met: &Metrics) -> [f32; 13] {
    [
        met.nc,
        met.dac,
        met.ddc,
        met.tlc,
        met.ep,
        met.ep_v1,
        met.ttc,
        met.ttc_v1,
        met.lk,
        met.c,
        met.hc,
        met.pdms(),
        met.epdms(),
    ]
    .map(|v| v as f32)
}

/// What the free perturbations are drawn around.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PerturbationBases {
    /// The 15 PDM-Closed proposals (privileged) and the expert.
    PdmClosed,
    /// The proposals of [`crate::ImitationPlanner`] with these settings, which are also exported
    /// as rows (source 4): the training set of a scorer that must judge what an on-the-fly
    /// planner proposes and what a search around it samples.
    Imitation {
        /// Proposals per scene.
        proposals: usize,
        /// The planner's flaws.
        flaws: ImitationFlaws,
        /// The planner's seed.
        seed: u64,
    },
}

/// What to export.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetConfig {
    /// The split.
    pub split: Split,
    /// Number of scenes.
    pub n_scenes: usize,
    /// Base seed of the scenes (e.g. [`crate::Subset::base_seed`]).
    pub seed: u64,
    /// Vocabulary trajectories per scene (a seeded random subset).
    pub from_vocabulary: usize,
    /// What the perturbations are drawn around.
    pub bases: PerturbationBases,
    /// Control-space perturbations per scene.
    pub control_perturbations: usize,
    /// Position-space perturbations (smooth lateral and longitudinal noise) per scene.
    pub position_perturbations: usize,
    /// Search-like samples per scene (source 5): drawn as a TOAD search's population around one
    /// base proposal would be, u ~ N(u_base, diag (s·σ0)²) with σ0 = max(β·std(U), ε) over the
    /// bases' controls U (β = 0.5, ε = (0.1 m/s², 0.025 rad/s)), s ~ U(0.25, 1) per scene (later
    /// CEM iterations are narrower), clamped to 1.5 × the comfort limits and rolled out by BM.
    pub search_samples: usize,
    /// Hard negatives per scene, half of each kind around a random base: the base's controls
    /// with a yaw-rate bias from some step on, drifting off the road (source 6), and with a
    /// hard deceleration from some step on, braking to a crawl (source 7). The failures a
    /// search finds first when its reward is optimistic about them.
    pub hard_negatives: usize,
    /// Hard negatives that close in on what is ahead (source 12): a random base's controls
    /// with an acceleration bias of +0.5 … +2 m/s² from some step on. Where an agent is ahead
    /// within the horizon they fail TTC (or NC) while staying comfortable and on the road, the
    /// failure a TTC head must see to judge a search that speeds up; elsewhere they are merely
    /// faster. 0 in every set of the committed scorers.
    pub closing_negatives: usize,
    /// Whether the expert trajectory is a row.
    pub include_expert: bool,
    /// Perception seed of the tokens.
    pub perception_seed: u64,
}

impl Default for DatasetConfig {
    /// A mixed set on the navtest-like training subset: 16 vocabulary rows, 8 + 8 perturbations
    /// of the PDM-Closed proposals, the expert.
    fn default() -> Self {
        let split = Split::Navtest;
        Self {
            split,
            n_scenes: 100,
            seed: Subset::Train.base_seed(split),
            from_vocabulary: 16,
            bases: PerturbationBases::PdmClosed,
            control_perturbations: 8,
            position_perturbations: 8,
            search_samples: 0,
            hard_negatives: 0,
            closing_negatives: 0,
            include_expert: true,
            perception_seed: 0,
        }
    }
}

impl DatasetConfig {
    /// Trajectories per scene (M), saturating at `usize::MAX` (which [`export_dataset`]
    /// refuses).
    pub fn per_scene(&self) -> usize {
        let imitation = match self.bases {
            PerturbationBases::PdmClosed => 0,
            PerturbationBases::Imitation { proposals, .. } => proposals,
        };
        [
            self.from_vocabulary,
            imitation,
            self.control_perturbations,
            self.position_perturbations,
            self.search_samples,
            self.hard_negatives,
            self.closing_negatives,
            usize::from(self.include_expert),
        ]
        .into_iter()
        .fold(0, usize::saturating_add)
    }
}

/// One scene's rows of a dataset: its observation tokens and, per trajectory, the poses, the
/// true sub-metrics ([`TARGET_COLUMNS`]) and where the trajectory came from.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneRows {
    tokens: Vec<f32>,
    trajs: Vec<f32>,
    targets: Vec<f32>,
    perceived_targets: Vec<f32>,
    source: Vec<i64>,
    seed: i64,
    family: i64,
}

impl SceneRows {
    /// Perceives `scene` with `perception_seed` and labels every `(source, trajectory)` with its
    /// true sub-metrics and with those in the perceived world ([`SceneEval::predicted`], agents
    /// at constant velocity); trajectories of another length are an error.
    pub fn label(
        scene: &SceneEval,
        perception_seed: u64,
        rows: &[(i64, Trajectory)],
    ) -> Result<SceneRows, SimError> {
        let obs = scene.perceive(perception_seed);
        // The same columns in the world the observation predicts (its agents at constant
        // velocity): a label free of the agents' unknown futures, for auxiliary targets.
        let perceived = scene.predicted(&obs, AgentMotion::ConstantVelocity)?;
        let mut out = SceneRows {
            tokens: obs.tokens,
            trajs: Vec::with_capacity(rows.len() * 24),
            targets: Vec::with_capacity(rows.len() * TARGET_COLUMNS.len()),
            perceived_targets: Vec::with_capacity(rows.len() * TARGET_COLUMNS.len()),
            source: Vec::with_capacity(rows.len()),
            seed: scene.id.seed as i64,
            family: Family::ALL
                .iter()
                .position(|f| *f == scene.family)
                .unwrap_or(0) as i64,
        };
        for (src, t) in rows {
            for p in t.poses() {
                out.trajs.extend([p.x as f32, p.y as f32, p.heading as f32]);
            }
            out.targets.extend(target_columns(&scene.score(t)?));
            out.perceived_targets
                .extend(target_columns(&perceived.score(t)?));
            out.source.push(*src);
        }
        Ok(out)
    }

    /// Trajectories in the scene.
    pub fn len(&self) -> usize {
        self.source.len()
    }

    /// True without trajectories.
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }
}

fn hard_negative(base: &Trajectory, v0: f64, drift: bool, rng: &mut Pcg64Mcg) -> Trajectory {
    let model = KinematicModel::new(Horizon::NAVSIM);
    let Ok(mut u) = model.invert(base.poses(), v0) else {
        return base.clone();
    };
    let from = rng.random_range(0..4);
    if drift {
        let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let bias = sign * rng.random_range(0.04..0.25);
        for c in &mut u[from..] {
            *c = Control::new(c.accel, c.yaw_rate + bias);
        }
    } else {
        let decel = rng.random_range(1.5..5.0);
        for c in &mut u[from..] {
            *c = Control::new(-decel, c.yaw_rate);
        }
    }
    model
        .rollout(&u, v0)
        .map_or_else(|_| base.clone(), |r| Trajectory::new(r.poses().to_vec()))
}

/// A closing-in hard negative: `base`'s controls with an acceleration bias from some step on.
fn closing_negative(base: &Trajectory, v0: f64, rng: &mut Pcg64Mcg) -> Trajectory {
    let model = KinematicModel::new(Horizon::NAVSIM);
    let Ok(mut u) = model.invert(base.poses(), v0) else {
        return base.clone();
    };
    let from = rng.random_range(0..4);
    let bias = rng.random_range(0.5..2.0);
    for c in &mut u[from..] {
        *c = Control::new(c.accel + bias, c.yaw_rate);
    }
    model
        .rollout(&u, v0)
        .map_or_else(|_| base.clone(), |r| Trajectory::new(r.poses().to_vec()))
}

fn perturb_controls(base: &Trajectory, v0: f64, rng: &mut Pcg64Mcg) -> Trajectory {
    let model = KinematicModel::new(Horizon::NAVSIM);
    let n = Normal::new(0.0, 1.0).expect("unit normal");
    let Ok(mut u) = model.invert(base.poses(), v0) else {
        return base.clone();
    };
    let (sa, sw) = (rng.random_range(0.2..1.5), rng.random_range(0.01..0.12));
    for c in &mut u {
        *c = Control::new(
            c.accel + sa * n.sample(rng),
            c.yaw_rate + sw * n.sample(rng),
        );
    }
    model
        .rollout(&u, v0)
        .map_or_else(|_| base.clone(), |r| Trajectory::new(r.poses().to_vec()))
}

fn perturb_positions(base: &Trajectory, rng: &mut Pcg64Mcg) -> Trajectory {
    let n = Normal::new(0.0, 1.0).expect("unit normal");
    let (lat, lon) = (
        rng.random_range(0.1..2.0) * n.sample(rng),
        rng.random_range(0.05..0.3) * n.sample(rng),
    );
    let wobble = rng.random_range(0.0..0.3);
    let poses = base
        .poses()
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let f = (k + 1) as f64 / 8.0;
            let (s, c) = p.heading.sin_cos();
            let dl = lat * f + wobble * n.sample(rng);
            let ds = lon * f * p.x.hypot(p.y);
            Pose::new(
                p.x + c * ds - s * dl,
                p.y + s * ds + c * dl,
                p.heading + lat * 0.05,
            )
        })
        .collect();
    Trajectory::new(poses)
}

/// `count` samples of a TOAD-like search population around `base` (see
/// [`DatasetConfig::search_samples`]). Bases whose controls cannot be recovered are skipped in
/// σ0; if `base` itself cannot be inverted the samples are copies of it.
fn search_like(
    base: &Trajectory,
    bases: &[Trajectory],
    v0: f64,
    count: usize,
    rng: &mut Pcg64Mcg,
) -> Vec<Trajectory> {
    const BETA: f64 = 0.5;
    const FLOOR: (f64, f64) = (0.1, 0.025);
    let model = KinematicModel::new(Horizon::NAVSIM);
    let Ok(mu) = model.invert(base.poses(), v0) else {
        return vec![base.clone(); count];
    };
    let controls: Vec<Vec<Control>> = bases
        .iter()
        .filter_map(|b| model.invert(b.poses(), v0).ok())
        .collect();
    let n = controls.len().max(1) as f64;
    let std = |k: usize, f: fn(&Control) -> f64| {
        let mean = controls.iter().map(|u| f(&u[k])).sum::<f64>() / n;
        (controls
            .iter()
            .map(|u| (f(&u[k]) - mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    };
    let scale = rng.random_range(0.25..1.0);
    let sigma: Vec<(f64, f64)> = (0..mu.len())
        .map(|k| {
            (
                scale * (BETA * std(k, |c| c.accel)).max(FLOOR.0),
                scale * (BETA * std(k, |c| c.yaw_rate)).max(FLOOR.1),
            )
        })
        .collect();
    let (lo, hi) = ComfortLimits::NUPLAN.control_box(1.5);
    let unit = Normal::new(0.0, 1.0).expect("unit normal");
    (0..count)
        .map(|_| {
            let u: Vec<Control> = mu
                .iter()
                .zip(&sigma)
                .map(|(c, (sa, sw))| {
                    Control::new(
                        (c.accel + sa * unit.sample(rng)).clamp(lo.accel, hi.accel),
                        (c.yaw_rate + sw * unit.sample(rng)).clamp(lo.yaw_rate, hi.yaw_rate),
                    )
                })
                .collect();
            model
                .rollout(&u, v0)
                .map_or_else(|_| base.clone(), |r| Trajectory::new(r.poses().to_vec()))
        })
        .collect()
}

/// The most rows [`export_dataset`] writes per scene.
pub const MAX_ROWS_PER_SCENE: usize = 4096;

/// Generates `config.n_scenes` scenes, draws the trajectories, scores them, and writes one
/// safetensors file at `path`. Returns the number of rows (S·M).
pub fn export_dataset(
    path: &Path,
    config: &DatasetConfig,
    vocabulary: &Vocabulary,
) -> Result<usize, SimError> {
    if config.n_scenes == 0 || config.per_scene() == 0 {
        return Err(SimError::InvalidArgument(
            "a dataset needs at least one scene and one trajectory per scene".into(),
        ));
    }
    // Counts that cannot be meant (a wrapped-around subtraction upstream) would exhaust memory.
    let counts = [
        config.from_vocabulary,
        config.control_perturbations,
        config.position_perturbations,
        config.search_samples,
        config.hard_negatives,
        config.closing_negatives,
    ];
    if counts.iter().any(|&c| c > MAX_ROWS_PER_SCENE) || config.per_scene() > MAX_ROWS_PER_SCENE {
        return Err(SimError::InvalidArgument(format!(
            "a dataset scene holds at most {MAX_ROWS_PER_SCENE} rows; the config asks for {counts:?} \
             (vocabulary, control, position, search-like, hard and closing negatives)"
        )));
    }
    if config.from_vocabulary > 0 && vocabulary.is_empty() {
        return Err(SimError::InvalidArgument(
            "vocabulary rows were asked for but the vocabulary is empty".into(),
        ));
    }
    let bench = Benchmark::new(config.split, config.n_scenes, config.seed);
    let m = config.per_scene();
    let rows: Vec<SceneRows> = (0..config.n_scenes)
        .into_par_iter()
        .map(|i| -> Result<SceneRows, SimError> {
            let scene = SceneEval::new(bench.scene(i)?)?;
            let mut rng = Pcg64Mcg::seed_from_u64(scene.id.seed ^ 0xDA7A);
            let mut trajs: Vec<(i64, Trajectory)> = Vec::with_capacity(m);
            for _ in 0..config.from_vocabulary {
                let k = rng.random_range(0..vocabulary.len());
                trajs.push((0, vocabulary.trajectories()[k].clone()));
            }
            let bases = match config.bases {
                PerturbationBases::PdmClosed => {
                    let mut b = pdm_candidates(&scene);
                    b.push(scene.expert.clone());
                    b
                }
                PerturbationBases::Imitation {
                    proposals,
                    flaws,
                    seed,
                } => {
                    let b = imitation_proposals(&scene, proposals, &flaws, seed);
                    trajs.extend(b.iter().map(|t| (4, t.clone())));
                    b
                }
            };
            if bases.is_empty()
                && config.control_perturbations
                    + config.position_perturbations
                    + config.search_samples
                    + config.hard_negatives
                    + config.closing_negatives
                    > 0
            {
                return Err(SimError::InvalidArgument(
                    "perturbations need at least one base proposal".into(),
                ));
            }
            for _ in 0..config.control_perturbations {
                let b = &bases[rng.random_range(0..bases.len())];
                trajs.push((1, perturb_controls(b, scene.ego.speed, &mut rng)));
            }
            for _ in 0..config.position_perturbations {
                let b = &bases[rng.random_range(0..bases.len())];
                trajs.push((2, perturb_positions(b, &mut rng)));
            }
            if config.search_samples > 0 {
                let base = &bases[rng.random_range(0..bases.len())];
                for t in search_like(
                    base,
                    &bases,
                    scene.ego.speed,
                    config.search_samples,
                    &mut rng,
                ) {
                    trajs.push((5, t));
                }
            }
            for k in 0..config.hard_negatives {
                let b = &bases[rng.random_range(0..bases.len())];
                let drift = k % 2 == 0;
                let src = if drift { 6 } else { 7 };
                trajs.push((src, hard_negative(b, scene.ego.speed, drift, &mut rng)));
            }
            for _ in 0..config.closing_negatives {
                let b = &bases[rng.random_range(0..bases.len())];
                trajs.push((12, closing_negative(b, scene.ego.speed, &mut rng)));
            }
            if config.include_expert {
                trajs.push((3, scene.expert.clone()));
            }
            SceneRows::label(&scene, config.perception_seed, &trajs)
        })
        .collect::<Result<_, _>>()?;

    let mut meta = serde_json::Map::new();
    meta.insert("split".into(), format!("{:?}", config.split).into());
    meta.insert("seed".into(), config.seed.to_string().into());
    meta.insert(
        "perception_seed".into(),
        config.perception_seed.to_string().into(),
    );
    meta.insert("bases".into(), format!("{:?}", config.bases).into());
    meta.insert(
        "rows".into(),
        {
            let mut rows = format!(
                "vocabulary {}, control perturbations {}, position perturbations {}, search-like {}, hard negatives {}, expert {}",
                config.from_vocabulary,
                config.control_perturbations,
                config.position_perturbations,
                config.search_samples,
                config.hard_negatives,
                config.include_expert
            );
            // Only sets that hold them say so (older sets' metadata stays byte for byte).
            if config.closing_negatives > 0 {
                rows.push_str(&format!(", closing negatives {}", config.closing_negatives));
            }
            rows
        }
        .into(),
    );
    write_dataset(path, &rows, meta)
}

/// Writes scenes' rows as one dataset file (the format of [`export_dataset`]) with `metadata`
/// added to the common entries (scenes, rows per scene, columns, observation layout, generator).
/// Returns the number of rows. Every scene must have the same number of rows.
pub fn write_dataset(
    path: &Path,
    rows: &[SceneRows],
    mut meta: serde_json::Map<String, serde_json::Value>,
) -> Result<usize, SimError> {
    let Some(first) = rows.first() else {
        return Err(SimError::InvalidArgument(
            "a dataset needs at least one scene".into(),
        ));
    };
    let m = first.len();
    if m == 0 || rows.iter().any(|r| r.len() != m) {
        return Err(SimError::InvalidArgument(format!(
            "every scene of a dataset needs the same, non-zero number of rows (the first has {m})"
        )));
    }
    let s = rows.len();
    let cat_f32 = |f: &dyn Fn(&SceneRows) -> &Vec<f32>| -> Vec<u8> {
        rows.iter()
            .flat_map(|r| f(r).iter().flat_map(|v| v.to_le_bytes()))
            .collect()
    };
    let tensors: Vec<(&str, &str, Vec<usize>, Vec<u8>)> = vec![
        (
            "tokens",
            "F32",
            vec![s, TOKENS, TOKEN_DIM],
            cat_f32(&|r| &r.tokens),
        ),
        (
            "trajectories",
            "F32",
            vec![s, m, 8, 3],
            cat_f32(&|r| &r.trajs),
        ),
        (
            "targets",
            "F32",
            vec![s, m, TARGET_COLUMNS.len()],
            cat_f32(&|r| &r.targets),
        ),
        (
            "perceived_targets",
            "F32",
            vec![s, m, TARGET_COLUMNS.len()],
            cat_f32(&|r| &r.perceived_targets),
        ),
        (
            "scene_seed",
            "I64",
            vec![s],
            rows.iter().flat_map(|r| r.seed.to_le_bytes()).collect(),
        ),
        (
            "family",
            "I64",
            vec![s],
            rows.iter().flat_map(|r| r.family.to_le_bytes()).collect(),
        ),
        (
            "source",
            "I64",
            vec![s, m],
            rows.iter()
                .flat_map(|r| r.source.iter().flat_map(|v| v.to_le_bytes()))
                .collect(),
        ),
    ];
    meta.insert("n_scenes".into(), s.to_string().into());
    meta.insert("per_scene".into(), m.to_string().into());
    meta.insert("target_columns".into(), TARGET_COLUMNS.join(",").into());
    // safetensors metadata is a string-to-string map (a number would make its readers reject
    // the file): the layout version as "2", the row types as a JSON list.
    meta.insert(
        "layout_version".into(),
        OBSERVATION_LAYOUT_VERSION.to_string().into(),
    );
    meta.insert(
        "token_types".into(),
        serde_json::to_string(&token_types().to_vec())
            .map_err(|e| SimError::Encode(e.to_string()))?
            .into(),
    );
    meta.insert(
        "generator".into(),
        format!(
            "toad-sim {} (scene format {})",
            env!("CARGO_PKG_VERSION"),
            crate::scene::SCENE_FORMAT_VERSION
        )
        .into(),
    );
    write_safetensors(path, &tensors, meta)?;
    Ok(s * m)
}

/// Writes tensors (name, dtype, shape, little-endian bytes) in the safetensors format: an
/// 8-byte little-endian header length, a JSON header (padded with spaces to a multiple of 8),
/// then the data.
fn write_safetensors(
    path: &Path,
    tensors: &[(&str, &str, Vec<usize>, Vec<u8>)],
    metadata: serde_json::Map<String, serde_json::Value>,
) -> Result<(), SimError> {
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), serde_json::Value::Object(metadata));
    let mut offset = 0usize;
    for (name, dtype, shape, bytes) in tensors {
        let mut e = serde_json::Map::new();
        e.insert("dtype".into(), (*dtype).into());
        e.insert("shape".into(), serde_json::json!(shape));
        e.insert(
            "data_offsets".into(),
            serde_json::json!([offset, offset + bytes.len()]),
        );
        header.insert((*name).to_string(), serde_json::Value::Object(e));
        offset += bytes.len();
    }
    let mut h = serde_json::to_vec(&serde_json::Value::Object(header))
        .map_err(|e| SimError::Encode(e.to_string()))?;
    while h.len() % 8 != 0 {
        h.push(b' ');
    }
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    f.write_all(&(h.len() as u64).to_le_bytes())?;
    f.write_all(&h)?;
    for (_, _, _, bytes) in tensors {
        f.write_all(bytes)?;
    }
    f.flush()?;
    Ok(())
}
