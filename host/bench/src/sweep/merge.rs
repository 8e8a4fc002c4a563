//! `sledge-bench sweep FILE --merge SHARD…`: the shards of one sweep, run
//! anywhere (`--shard I/N` on a job array), made into the result the whole
//! sweep gives. A run's identity is its index in the campaign's run list
//! and its seeds depend on that index only, so a shard's runs are exactly
//! those of the whole; the merge takes each run's judgement from its shard
//! and everything else from the campaign, and refuses shards cut from other
//! runs, runs given twice and runs missing.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use sledge_judge::campaign::Campaign;
use sledge_judge::eval::{Measurement, Verdict};

use super::compare::CoreSide;
use super::{axes_of, describe, heatmap_of, plans_fingerprint, Judged, Outcome};
use super::{SweepResult, Throughput};
use sledge_judge::feasibility::Bound;

#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    #[error("no shard given: `--merge DIR|sweep.json …`")]
    Nothing,
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not a sweep's sweep.json: {reason}")]
    Parse { path: PathBuf, reason: String },
    #[error(
        "{path} has no run-list fingerprint (written by an older sledge-bench): run that shard again"
    )]
    Old { path: PathBuf },
    #[error(
        "{path} was swept from other runs than {file} ({theirs} runs, fingerprint {theirs_sha:.12}…; \
         this file: {ours} runs, {ours_sha:.12}…): was the campaign changed after the shards ran?"
    )]
    OtherRuns {
        path: PathBuf,
        file: String,
        theirs: usize,
        theirs_sha: String,
        ours: usize,
        ours_sha: String,
    },
    #[error("{path}: run {index} is `{theirs}` there but `{ours}` in {file}")]
    Mismatch {
        path: PathBuf,
        index: usize,
        theirs: String,
        ours: String,
        file: String,
    },
    #[error("run {index} (`{name}`) is in both {first} and {second}")]
    Twice {
        index: usize,
        name: String,
        first: PathBuf,
        second: PathBuf,
    },
    #[error("{path}: ran on {theirs}, the other shards on {ours}: shards merge only with shards of the same device")]
    OtherDevice {
        path: PathBuf,
        theirs: String,
        ours: String,
    },
    #[error(
        "{missing} of {total} runs are in no shard given (the first: {first}); shards: {shards}"
    )]
    Missing {
        missing: usize,
        total: usize,
        first: String,
        shards: String,
    },
}

/// The parts of a shard's `sweep.json` the merge reads.
#[derive(Deserialize)]
struct ShardFile {
    campaign: Option<ShardCampaign>,
    /// The image a `sweep --board` ran on.
    #[serde(default)]
    board: Option<PathBuf>,
    shard: Option<ShardOf>,
    throughput: ShardThroughput,
    runs: Vec<ShardRun>,
}

#[derive(Deserialize)]
struct ShardCampaign {
    plans_sha256: String,
    runs: usize,
}

#[derive(Deserialize)]
struct ShardOf {
    index: usize,
    of: usize,
}

#[derive(Deserialize)]
struct ShardThroughput {
    threads: usize,
    simulated_s: f64,
    wall_s: f64,
    cpu_s: f64,
}

#[derive(Deserialize)]
struct ShardRun {
    index: usize,
    run_name: String,
    seed: u64,
    outcome: Outcome,
    verdict: Verdict,
    bounds: Vec<Bound>,
    errors: Vec<String>,
    measurements: Vec<ShardMeasurement>,
    simulated_s: f64,
    /// `sweep --board --compare`: the host core's side.
    #[serde(default)]
    core: Option<ShardCore>,
}

#[derive(Deserialize)]
struct ShardCore {
    outcome: Outcome,
    verdict: Verdict,
    measurements: Vec<ShardMeasurement>,
    errors: Vec<String>,
}

impl From<ShardCore> for CoreSide {
    fn from(c: ShardCore) -> Self {
        CoreSide {
            outcome: c.outcome,
            verdict: c.verdict,
            measurements: c.measurements.into_iter().map(Measurement::from).collect(),
            errors: c.errors,
        }
    }
}

/// A measurement as `report::to_json` writes it (`value` null when not finite).
#[derive(Deserialize)]
struct ShardMeasurement {
    name: String,
    value: Option<f64>,
    unit: String,
    low: Option<f64>,
    high: Option<f64>,
    verdict: Verdict,
    note: Option<String>,
}

impl From<ShardMeasurement> for Measurement {
    fn from(m: ShardMeasurement) -> Self {
        Measurement {
            name: m.name,
            value: m.value.unwrap_or(f64::NAN),
            unit: m.unit,
            low: m.low,
            high: m.high,
            verdict: m.verdict,
            note: m.note,
        }
    }
}

/// A shard given as its output folder or its `sweep.json`.
fn json_path(p: &Path) -> PathBuf {
    if p.is_dir() {
        p.join("sweep.json")
    } else {
        p.to_path_buf()
    }
}

fn read_shard(path: &Path) -> Result<ShardFile, MergeError> {
    let text = std::fs::read_to_string(path).map_err(|source| MergeError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| MergeError::Parse {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Merges the shards `inputs` of the sweep `campaign` (read from `file`).
/// Its plans are made one at a time, as the runs are checked (R7).
pub fn merge(
    campaign: &Campaign,
    file: &str,
    inputs: &[PathBuf],
) -> Result<SweepResult, MergeError> {
    if inputs.is_empty() {
        return Err(MergeError::Nothing);
    }
    let total = usize::try_from(campaign.run_count()).unwrap_or(usize::MAX);
    let ours_sha = plans_fingerprint(campaign.plan_iter());
    let axes = axes_of(campaign);
    let mut judged: BTreeMap<usize, (Judged, Option<CoreSide>, PathBuf)> = BTreeMap::new();
    // Every shard ran on the same device: the first one's.
    let mut board: Option<Option<PathBuf>> = None;
    let mut throughput = Throughput {
        runs: 0,
        threads: 0,
        simulated_s: 0.0,
        wall_s: 0.0,
        cpu_s: 0.0,
    };
    let mut shards: Vec<String> = Vec::new();
    for input in inputs {
        let path = json_path(input);
        let shard = read_shard(&path)?;
        let Some(c) = shard.campaign else {
            return Err(MergeError::Old { path });
        };
        match &board {
            None => board = Some(shard.board.clone()),
            Some(b) if *b != shard.board => {
                let name = |b: &Option<PathBuf>| {
                    b.as_ref().map_or_else(
                        || "the host-compiled core".to_string(),
                        |p| format!("the image {}", p.display()),
                    )
                };
                return Err(MergeError::OtherDevice {
                    path,
                    theirs: name(&shard.board),
                    ours: name(b),
                });
            }
            Some(_) => {}
        }
        if c.plans_sha256 != ours_sha || c.runs != total {
            return Err(MergeError::OtherRuns {
                path,
                file: file.to_string(),
                theirs: c.runs,
                theirs_sha: c.plans_sha256,
                ours: total,
                ours_sha: ours_sha.clone(),
            });
        }
        shards.push(match &shard.shard {
            Some(s) => format!("{}/{}", s.index, s.of),
            None => "whole".into(),
        });
        throughput.runs += shard.runs.len();
        throughput.threads += shard.throughput.threads;
        throughput.simulated_s += shard.throughput.simulated_s;
        // Shards run side by side: the merged sweep took the longest one.
        throughput.wall_s = throughput.wall_s.max(shard.throughput.wall_s);
        throughput.cpu_s += shard.throughput.cpu_s;
        for run in shard.runs {
            let Some(plan) = campaign.plan_at(run.index as u64) else {
                return Err(MergeError::Mismatch {
                    path,
                    index: run.index,
                    theirs: run.run_name,
                    ours: format!("out of range (the campaign has {total} runs)"),
                    file: file.to_string(),
                });
            };
            let seed = plan.plant_seed.unwrap_or(0);
            if plan.run_name != run.run_name || seed != run.seed {
                return Err(MergeError::Mismatch {
                    path,
                    index: run.index,
                    theirs: format!("{} (seed {})", run.run_name, run.seed),
                    ours: format!("{} (seed {seed})", plan.run_name),
                    file: file.to_string(),
                });
            }
            if let Some((_, _, first)) = judged.get(&run.index) {
                return Err(MergeError::Twice {
                    index: run.index,
                    name: run.run_name,
                    first: first.clone(),
                    second: path,
                });
            }
            let j = Judged {
                outcome: run.outcome,
                verdict: run.verdict,
                bounds: run.bounds,
                measurements: run
                    .measurements
                    .into_iter()
                    .map(Measurement::from)
                    .collect(),
                errors: run.errors,
                sim_s: run.simulated_s,
            };
            judged.insert(run.index, (j, run.core.map(CoreSide::from), path.clone()));
        }
    }
    if judged.len() != total {
        let missing: Vec<usize> = (0..total).filter(|i| !judged.contains_key(i)).collect();
        return Err(MergeError::Missing {
            missing: missing.len(),
            total,
            first: format!(
                "{} `{}`",
                missing[0],
                campaign
                    .plan_at(missing[0] as u64)
                    .map(|p| p.run_name)
                    .unwrap_or_default()
            ),
            shards: shards.join(", "),
        });
    }
    let board = board.flatten();
    let runs = judged
        .into_iter()
        .filter_map(|(i, (j, core, _))| {
            let plan = campaign.plan_at(i as u64)?;
            let mut run = describe(i, &plan, file, &axes, j, board.as_deref());
            run.core = core;
            Some(run)
        })
        .collect();
    Ok(SweepResult {
        name: campaign.name.clone(),
        runs,
        throughput,
        heatmap: heatmap_of(campaign, &axes),
        worst: campaign.sweep.as_ref().map_or(0, |s| s.worst),
        axes,
        runs_total: total,
        shard: None,
        plans_sha256: ours_sha,
        merged_shards: inputs.len(),
        board,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::{report, run_sweep, SweepOptions};

    const TEXT: &str = r#"
name = "m"
sequences = ["fast-travel"]
[[controller]]
preset = "pi-anti-windup"
[sweep]
seed = 7
[sweep.grid]
supply_v = [9, 14]
m_total = [0.9, 1.1]
"#;

    fn sweep(c: &Campaign, shard: Option<(usize, usize)>) -> SweepResult {
        let opts = SweepOptions {
            file: "m.toml".into(),
            threads: 2,
            shard,
            ..Default::default()
        };
        run_sweep(c, &opts, |_, _| {}).unwrap()
    }

    fn write(dir: &Path, name: &str, r: &SweepResult) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, report::to_json(r).to_string()).unwrap();
        p
    }

    #[test]
    fn shards_merge_into_the_whole_and_bad_sets_are_refused() {
        let c = Campaign::parse(TEXT, "m.toml").unwrap();
        let whole = sweep(&c, None);
        let dir = tempfile::tempdir().unwrap();
        let parts: Vec<PathBuf> = (0..3)
            .map(|k| write(dir.path(), &format!("s{k}.json"), &sweep(&c, Some((k, 3)))))
            .collect();
        let merged = merge(&c, "m.toml", &parts).unwrap();
        assert_eq!(merged.merged_shards, 3);
        assert_eq!(report::to_csv(&merged), report::to_csv(&whole));
        // The table's last line is the throughput: the shards' own.
        let table = |r: &SweepResult| {
            let t = report::table(r);
            t.lines()
                .filter(|l| !l.contains("× real time"))
                .collect::<Vec<_>>()
                .join("\n")
        };
        assert_eq!(table(&merged), table(&whole));
        let strip = |mut v: serde_json::Value| {
            for k in ["throughput", "shard", "merged_shards"] {
                v.as_object_mut().unwrap().remove(k);
            }
            v
        };
        assert_eq!(
            strip(report::to_json(&merged)),
            strip(report::to_json(&whole))
        );

        // A shard missing, a shard twice, a shard of other runs.
        let e = merge(&c, "m.toml", &parts[..2]).unwrap_err().to_string();
        assert!(e.contains("1 of 4 runs are in no shard"), "{e}");
        let twice = [parts.clone(), vec![parts[1].clone()]].concat();
        let e = merge(&c, "m.toml", &twice).unwrap_err().to_string();
        assert!(e.contains("is in both"), "{e}");
        let other = Campaign::parse(&TEXT.replace("seed = 7", "seed = 8"), "m.toml").unwrap();
        let e = merge(&other, "m.toml", &parts).unwrap_err().to_string();
        assert!(e.contains("swept from other runs"), "{e}");
        let junk = dir.path().join("junk.json");
        std::fs::write(&junk, "{\"runs\": 3}").unwrap();
        let e = merge(&c, "m.toml", &[junk]).unwrap_err().to_string();
        assert!(e.contains("is not a sweep's sweep.json"), "{e}");
        assert!(matches!(merge(&c, "m.toml", &[]), Err(MergeError::Nothing)));
    }
}
