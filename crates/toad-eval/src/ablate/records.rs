//! The ablation's per-scene records, their files (CSV and JSON Lines), shards and merging.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;
use std::str::FromStr;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

/// One (table, variant, scene) of a run: where it is, what the scorer said, what won and what
/// it is truly worth. The Markdown tables are computed from these alone ([`super::markdown`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneRecord {
    /// The table's position in the run (0-based; the page's order).
    pub table_no: usize,
    /// The table's title (several tables share one, one per planner).
    pub table: String,
    /// `Navtest` or `Navhard`.
    pub split: String,
    /// `PDMS` or `EPDMS`, the split's metric.
    pub metric: String,
    /// The planner whose frames the table runs on.
    pub planner: String,
    /// The row's position in its table (0-based; row 0 is vanilla).
    pub row_no: usize,
    /// The row's name.
    pub variant: String,
    /// The subset the scenes come from (`Test`, or `Val` where settings are being chosen).
    pub subset: String,
    /// The scene's index in the split's subset.
    pub scene_index: u64,
    /// The run's scenes per split (`--scenes`; a shard holds some of them).
    pub scenes: u64,
    /// The seed the scene was generated from.
    pub scene_seed: u64,
    /// The scene's family (`FreeRoad`, `LeadBraking`, …).
    pub family: String,
    /// The true metric (PDMS or EPDMS, 0–1) of the trajectory the row returned.
    pub score: f64,
    /// No at-fault collision.
    pub nc: f64,
    /// Drivable-area compliance.
    pub dac: f64,
    /// Time to collision (v1 under PDMS, v2 under EPDMS).
    pub ttc: f64,
    /// Ego progress (v1 under PDMS, v2 under EPDMS).
    pub ep: f64,
    /// Comfort.
    pub c: f64,
    /// The reward's S(τ_mean) as the outcome reports it (none when not computed: vanilla,
    /// smoothing, re-scoring, or not finite).
    pub mean_score: Option<f64>,
    /// The reward's S(τ_base) (none where not computed).
    pub base_score: Option<f64>,
    /// The trajectory that won: `vanilla` (nothing ran), `base`, `mean`, `smoothed` or
    /// `proposal` (with [`SceneRecord::proposal`]).
    pub choice: String,
    /// The winning proposal's index when `choice` is `proposal`.
    pub proposal: Option<usize>,
    /// Whether the returned trajectory is not τ_base.
    pub changed: bool,
    /// The optimiser's wall time for this frame, ms (0 for vanilla).
    pub millis: f64,
}

impl SceneRecord {
    /// The canonical order of a run's records: table, row, scene.
    pub fn key(&self) -> (usize, usize, u64) {
        (self.table_no, self.row_no, self.scene_index)
    }
}

/// A NaN (what the outcome reports for a score it did not compute) as none.
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// One slice of the scenes: scene `k` belongs to shard `k mod count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard (0-based, below `count`).
    pub index: usize,
    /// How many shards the scenes are split into (≥ 1).
    pub count: usize,
}

impl Shard {
    /// The whole run as one shard.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// A checked shard.
    pub fn new(index: usize, count: usize) -> Result<Self, ShardError> {
        if count == 0 {
            return Err(ShardError::NoShards);
        }
        if index >= count {
            return Err(ShardError::OutOfRange { index, count });
        }
        Ok(Self { index, count })
    }

    /// Whether scene `k` is this shard's.
    pub fn holds(&self, k: usize) -> bool {
        k % self.count == self.index
    }

    /// The scene indices of this shard among `0..scenes`.
    pub fn scenes(&self, scenes: usize) -> Vec<usize> {
        (self.index..scenes).step_by(self.count).collect()
    }

    /// The file name's tag: `shard-3-of-8`.
    pub fn tag(&self) -> String {
        format!("shard-{}-of-{}", self.index, self.count)
    }
}

/// What `--shard` refuses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShardError {
    /// Not `i/n` with two whole numbers.
    Format(String),
    /// `n` is 0.
    NoShards,
    /// `i` is not below `n`.
    OutOfRange {
        /// The shard asked for.
        index: usize,
        /// The shard count.
        count: usize,
    },
}

impl fmt::Display for ShardError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ShardError::Format(s) => write!(
                f,
                "`{s}` is not a shard: write i/n with 0 ≤ i < n, e.g. 0/8 (a SLURM array's \
                 $SLURM_ARRAY_TASK_ID/8)"
            ),
            ShardError::NoShards => write!(f, "a shard count of 0: n in i/n must be at least 1"),
            ShardError::OutOfRange { index, count } => write!(
                f,
                "shard {index}/{count} does not exist: shards are numbered 0 to {} (0-based)",
                count - 1
            ),
        }
    }
}

impl std::error::Error for ShardError {}

impl FromStr for Shard {
    type Err = ShardError;

    fn from_str(s: &str) -> Result<Self, ShardError> {
        let format = || ShardError::Format(s.to_string());
        let (i, n) = s.trim().split_once('/').ok_or_else(format)?;
        let i = i.trim().parse().map_err(|_| format())?;
        let n = n.trim().parse().map_err(|_| format())?;
        Shard::new(i, n)
    }
}

/// Writes `records` as CSV (a header row, one record a line; empty cells for none) to `path`.
pub fn write_csv(path: &Path, records: &[SceneRecord]) -> Result<()> {
    create_parent(path)?;
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    for r in records {
        w.serialize(r)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    w.flush()
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// Writes `records` as JSON Lines (one object a line; null for none) to `path`.
pub fn write_jsonl(path: &Path, records: &[SceneRecord]) -> Result<()> {
    create_parent(path)?;
    let mut text = String::new();
    for r in records {
        text.push_str(&serde_json::to_string(r)?);
        text.push('\n');
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

fn create_parent(path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(())
}

/// Reads a record file written by [`write_csv`] (`.csv`) or [`write_jsonl`] (`.jsonl`).
pub fn read_records(path: &Path) -> Result<Vec<SceneRecord>> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    match ext {
        "jsonl" => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            text.lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
                .map(|(i, l)| {
                    serde_json::from_str(l).with_context(|| {
                        format!("{} line {}: not an ablation record", path.display(), i + 1)
                    })
                })
                .collect()
        }
        "csv" => {
            let mut r = csv::Reader::from_path(path)
                .with_context(|| format!("reading {}", path.display()))?;
            r.deserialize()
                .enumerate()
                .map(|(i, rec)| {
                    rec.with_context(|| {
                        format!(
                            "{} record {}: not an ablation record",
                            path.display(),
                            i + 1
                        )
                    })
                })
                .collect()
        }
        _ => bail!(
            "{}: a shard file ends in .jsonl or .csv (what `--shard` writes)",
            path.display()
        ),
    }
}

/// Combines the records of several shards into one run's, in canonical order, refusing
/// overlaps (a shard given twice) and gaps (a shard missing: every table must hold every row
/// on the scenes 0..n of its split, each once).
pub fn merge(mut records: Vec<SceneRecord>) -> Result<Vec<SceneRecord>> {
    if records.is_empty() {
        bail!("no records to merge: pass the .jsonl or .csv files the shards wrote");
    }
    if let Some(other) = records.iter().find(|r| r.subset != records[0].subset) {
        bail!(
            "the records mix the {} and {} subsets: merge the shards of one run",
            records[0].subset,
            other.subset
        );
    }
    records.sort_by_key(SceneRecord::key);
    for pair in records.windows(2) {
        if pair[0].key() == pair[1].key() {
            bail!(
                "scene {} of table {} row `{}` appears twice: is a shard's file given twice, or \
                 are shards of different runs mixed?",
                pair[0].scene_index,
                pair[0].table_no,
                pair[0].variant
            );
        }
    }
    check_complete(&records)?;
    Ok(records)
}

/// Every row of a table has the same scenes, and each split's scenes are 0..n.
fn check_complete(records: &[SceneRecord]) -> Result<()> {
    let mut rows: BTreeMap<(usize, usize), BTreeSet<u64>> = BTreeMap::new();
    let mut splits: BTreeMap<&str, BTreeSet<u64>> = BTreeMap::new();
    for r in records {
        rows.entry((r.table_no, r.row_no))
            .or_default()
            .insert(r.scene_index);
        splits.entry(&r.split).or_default().insert(r.scene_index);
    }
    for (split, scenes) in &splits {
        let last = scenes.last().copied().unwrap_or_default();
        let expected = records
            .iter()
            .filter(|r| r.split == *split)
            .map(|r| r.scenes)
            .max()
            .unwrap_or_default();
        if let Some(missing) = (0..expected.max(last + 1)).find(|k| !scenes.contains(k)) {
            bail!(
                "the {split} scenes are not 0..{expected} (the run's --scenes): scene {missing} \
                 is missing (is a shard's file left out, or were the shards run with different \
                 --scenes?)"
            );
        }
    }
    for ((table, row), scenes) in &rows {
        let split = records
            .iter()
            .find(|r| r.table_no == *table)
            .map(|r| r.split.as_str())
            .unwrap_or_default();
        let all = &splits[split];
        if scenes != all {
            let missing = all.difference(scenes).next().copied().unwrap_or_default();
            bail!(
                "table {table} row {row} lacks scene {missing} of {split}: the shards are of \
                 different runs, or one is incomplete"
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn record(table_no: usize, row_no: usize, scene: u64) -> SceneRecord {
        SceneRecord {
            table_no,
            table: "T".into(),
            split: "Navhard".into(),
            metric: "EPDMS".into(),
            planner: "p".into(),
            row_no,
            variant: if row_no == 0 {
                "vanilla".into()
            } else {
                format!("v{row_no}")
            },
            scene_index: scene,
            scenes: 4,
            scene_seed: u64::MAX - scene,
            subset: "Test".into(),
            family: "CutIn".into(),
            score: 0.1 * scene as f64 + 0.01 * row_no as f64 + 1.0 / 3.0,
            nc: 1.0,
            dac: 0.5,
            ttc: 1.0,
            ep: 0.123_456_789_012_345_67,
            c: 1.0,
            mean_score: (row_no > 0).then_some(-0.25),
            base_score: None,
            choice: if row_no == 0 {
                "vanilla".into()
            } else {
                "proposal".into()
            },
            proposal: (row_no > 0).then_some(3),
            changed: row_no > 0,
            millis: 1.5,
        }
    }

    #[test]
    fn shards_parse_and_refuse_what_is_not_one() {
        assert_eq!("3/8".parse::<Shard>(), Ok(Shard { index: 3, count: 8 }));
        assert_eq!("0/1".parse::<Shard>(), Ok(Shard::WHOLE));
        assert_eq!(
            "8/8".parse::<Shard>(),
            Err(ShardError::OutOfRange { index: 8, count: 8 })
        );
        assert_eq!("0/0".parse::<Shard>(), Err(ShardError::NoShards));
        for bad in ["", "3", "a/8", "-1/8", "1/8/2", "1.5/8"] {
            assert!(
                matches!(bad.parse::<Shard>(), Err(ShardError::Format(_))),
                "{bad}"
            );
        }
        assert!(
            "8/8"
                .parse::<Shard>()
                .unwrap_err()
                .to_string()
                .contains("0 to 7")
        );
    }

    #[test]
    fn shards_cover_the_scenes_once() {
        let n = 3;
        let mut all: Vec<usize> = (0..n)
            .flat_map(|i| Shard::new(i, n).unwrap().scenes(10))
            .collect();
        all.sort();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert_eq!(Shard::new(1, 3).unwrap().scenes(10), vec![1, 4, 7]);
        assert!(Shard::new(1, 3).unwrap().holds(4));
        assert_eq!(Shard::new(5, 9).unwrap().scenes(3), Vec::<usize>::new());
    }

    #[test]
    fn both_files_give_back_the_records_exactly() {
        let dir = std::env::temp_dir().join(format!("toad-eval-records-{}", std::process::id()));
        let records: Vec<SceneRecord> = (0..3)
            .flat_map(|s| [record(0, 0, s), record(0, 1, s)])
            .collect();
        for ext in ["csv", "jsonl"] {
            let path = dir.join(format!("r.{ext}"));
            if ext == "csv" {
                write_csv(&path, &records).unwrap();
            } else {
                write_jsonl(&path, &records).unwrap();
            }
            assert_eq!(read_records(&path).unwrap(), records, "{ext}");
        }
        let csv = std::fs::read_to_string(dir.join("r.csv")).unwrap();
        assert!(
            csv.starts_with(
                "table_no,table,split,metric,planner,row_no,variant,subset,scene_index"
            )
        );
        // None is an empty cell in CSV and null in JSON.
        assert!(
            csv.lines().nth(1).unwrap().contains(",,vanilla,,false,"),
            "{csv}"
        );
        let jsonl = std::fs::read_to_string(dir.join("r.jsonl")).unwrap();
        assert!(
            jsonl
                .lines()
                .next()
                .unwrap()
                .contains("\"mean_score\":null")
        );
        assert!(read_records(&dir.join("r.txt")).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn merging_orders_and_refuses_overlaps_and_gaps() {
        let whole: Vec<SceneRecord> = (0..2)
            .flat_map(|row| (0..4).map(move |s| record(0, row, s)))
            .collect();
        let mut shuffled = whole.clone();
        shuffled.reverse();
        assert_eq!(merge(shuffled).unwrap(), whole);
        let mut twice = whole.clone();
        twice.push(record(0, 1, 2));
        assert!(merge(twice).unwrap_err().to_string().contains("twice"));
        let gap: Vec<SceneRecord> = whole
            .iter()
            .filter(|r| r.scene_index != 1)
            .cloned()
            .collect();
        assert!(
            merge(gap)
                .unwrap_err()
                .to_string()
                .contains("scene 1 is missing")
        );
        let row_gap: Vec<SceneRecord> = whole
            .iter()
            .filter(|r| r.key() != (0, 1, 3))
            .cloned()
            .collect();
        assert!(
            merge(row_gap)
                .unwrap_err()
                .to_string()
                .contains("lacks scene 3")
        );
        assert!(merge(Vec::new()).is_err());
        // The last shard missing leaves no gap below the largest index; the run's count tells.
        let tail: Vec<SceneRecord> = whole
            .iter()
            .filter(|r| r.scene_index != 3)
            .cloned()
            .collect();
        assert!(
            merge(tail)
                .unwrap_err()
                .to_string()
                .contains("scene 3 is missing")
        );
    }
}
