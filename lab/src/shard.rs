//! The shards of one sweep: `shard.json`, what `shoal sweep … --shard K/N` ran, and
//! `shoal sweep-merge`, which checks that a set of shards is one whole sweep and gives back its
//! runs in plan order, for the `sweep.csv` and `sweep.md` of the sweep run in one go.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::sweep::{Grid, Job, MAX_SHARDS, Shard, SweepRun, setting_label};

/// A shard folder's record of its runs.
pub(crate) const FILE: &str = "shard.json";

/// Bumped when [`ShardFile`] changes meaning.
const FORMAT: &str = "shoal-sweep-shard/1";

/// `shard.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct ShardFile {
    pub format: String,
    pub shoal_version: String,
    /// `git describe` of the build: another commit may run the same options differently.
    pub shoal_git: String,
    pub grid: Grid,
    /// [`fingerprint`] of the whole grid's plan.
    pub fingerprint: String,
    pub shard: Shard,
    /// A signal stopped it before every run finished; `runs` holds those that did.
    pub interrupted: bool,
    /// This shard's runs, in plan order, with their index in the whole plan.
    pub runs: Vec<SweepRun>,
}

impl ShardFile {
    pub(crate) fn new(
        grid: Grid,
        fingerprint: String,
        shard: Shard,
        interrupted: bool,
        runs: Vec<SweepRun>,
    ) -> ShardFile {
        ShardFile {
            format: FORMAT.into(),
            shoal_version: env!("CARGO_PKG_VERSION").into(),
            shoal_git: shoal_orchestrator::run::BUILD_GIT.into(),
            grid,
            fingerprint,
            shard,
            interrupted,
            runs,
        }
    }
}

/// SHA-256 over every job's resolved scenario, in plan order: what the runs are, however the
/// options spelled it, the scenario file's content included.
pub(crate) fn fingerprint(jobs: &[Job]) -> String {
    let mut h = Sha256::new();
    for j in jobs {
        let toml = j.scenario.to_resolved_toml();
        h.update((toml.len() as u64).to_le_bytes());
        h.update(toml.as_bytes());
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Why shards were not written, read or merged. One line each: the CLI prints `error: {e}`.
#[derive(Debug, thiserror::Error)]
pub(crate) enum ShardError {
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    #[error(
        "{dir}: no {FILE} (not a `shoal sweep --shard` folder, or its shard was killed before \
         it finished)"
    )]
    NoShardFile { dir: String },
    #[error("{dir}: {FILE} is not a sweep shard's: {reason}")]
    Corrupt { dir: String, reason: String },
    /// A figure JSON cannot carry exactly (a NaN or an infinity: serde_json writes them as null).
    #[error(
        "run {index} ({setting}, seed {seed}): its metrics do not survive {FILE} exactly (a \
         non-finite figure?), so this shard could not be merged"
    )]
    NotExact {
        index: usize,
        setting: String,
        seed: u64,
    },
    #[error(
        "{dir}: made by Shoal {theirs}, this is Shoal {ours}: merge with the build that ran \
         the shards"
    )]
    Version {
        dir: String,
        theirs: String,
        ours: String,
    },
    #[error("{dir}: not the same sweep as {reference}: {reason}")]
    Mismatch {
        dir: String,
        reference: String,
        reason: String,
    },
    #[error(
        "{dir}: shard {shard} was interrupted after {done} of its {planned} runs: run it again \
         (same options, --force)"
    )]
    Interrupted {
        dir: String,
        shard: Shard,
        done: usize,
        planned: usize,
    },
    #[error("{dir}: shard {shard} again (also {other})")]
    Overlap {
        dir: String,
        other: String,
        shard: Shard,
    },
    #[error("no shard folder given")]
    NoShards,
    #[error("missing shard{plural} {shards}, with {runs} of the {total} runs")]
    Incomplete {
        plural: &'static str,
        shards: String,
        runs: usize,
        total: usize,
    },
}

fn io(path: &Path, e: impl std::fmt::Display) -> ShardError {
    ShardError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Write `dir/shard.json`, whole or not at all (a kill half-way leaves no file to merge), after
/// checking it reads back equal: a merge must see the very figures the runs gave.
pub(crate) fn write(dir: &Path, file: &ShardFile) -> Result<(), ShardError> {
    let text = serde_json::to_string_pretty(file).map_err(|e| io(&dir.join(FILE), e))?;
    let back: Option<ShardFile> = serde_json::from_str(&text).ok();
    if back.as_ref() != Some(file) {
        for r in &file.runs {
            let same = serde_json::to_string(r)
                .ok()
                .and_then(|t| serde_json::from_str::<SweepRun>(&t).ok());
            if same.as_ref() != Some(r) {
                return Err(ShardError::NotExact {
                    index: r.index,
                    setting: setting_label(&r.setting),
                    seed: r.seed,
                });
            }
        }
        return Err(io(&dir.join(FILE), "does not read back as written"));
    }
    let partial = dir.join(format!("{FILE}.partial"));
    std::fs::write(&partial, text + "\n").map_err(|e| io(&partial, e))?;
    std::fs::rename(&partial, dir.join(FILE)).map_err(|e| io(&dir.join(FILE), e))
}

/// Remove a `shard.json` an earlier run left in `dir`, so that a shard killed before it writes
/// its own is not mistaken for finished.
pub(crate) fn remove_stale(dir: &Path) -> Result<(), ShardError> {
    match std::fs::remove_file(dir.join(FILE)) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io(&dir.join(FILE), e)),
        _ => Ok(()),
    }
}

/// Read `dir/shard.json`.
pub(crate) fn read(dir: &Path) -> Result<ShardFile, ShardError> {
    let shown = dir.display().to_string();
    if !dir.is_dir() {
        return Err(io(dir, "no such folder"));
    }
    let path = dir.join(FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(ShardError::NoShardFile { dir: shown });
        }
        Err(e) => return Err(io(&path, e)),
    };
    // The format first, so that a later format is named as such rather than as bad JSON.
    let format = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("format").and_then(|f| f.as_str()).map(String::from));
    match format {
        Some(f) if f == FORMAT => {}
        Some(f) => {
            return Err(ShardError::Corrupt {
                dir: shown,
                reason: format!("format {f:?}; this Shoal reads {FORMAT:?}"),
            });
        }
        None => {
            return Err(ShardError::Corrupt {
                dir: shown,
                reason: "no \"format\" (not JSON, or not a shard file)".into(),
            });
        }
    }
    let file: ShardFile = serde_json::from_str(&text).map_err(|e| ShardError::Corrupt {
        dir: shown.clone(),
        reason: e.to_string(),
    })?;
    let Shard { k, n } = file.shard;
    if !(1..=n).contains(&k) || n > MAX_SHARDS {
        return Err(ShardError::Corrupt {
            dir: shown,
            reason: format!("shard {k}/{n} is not K/N with 1 ≤ K ≤ N ≤ {MAX_SHARDS}"),
        });
    }
    Ok(file)
}

/// The first option two grids differ in, as `theirs, not ours`.
fn difference(theirs: &Grid, ours: &Grid) -> String {
    let q = |v: &[String]| {
        if v.is_empty() {
            return "no --set".to_string();
        }
        v.iter()
            .map(|s| format!("--set '{s}'"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let d = |v: Option<f64>| v.map_or_else(|| "none".into(), |d| d.to_string());
    if theirs.scenario != ours.scenario {
        format!("scenario {}, not {}", theirs.scenario, ours.scenario)
    } else if theirs.seeds != ours.seeds {
        format!("seeds {}, not {}", theirs.seeds, ours.seeds)
    } else if theirs.sets != ours.sets {
        format!("{}, not {}", q(&theirs.sets), q(&ours.sets))
    } else if theirs.duration != ours.duration {
        format!(
            "--duration {}, not {}",
            d(theirs.duration),
            d(ours.duration)
        )
    } else {
        "the same options, but the scenario's content differs".into()
    }
}

/// The first few shards of a list, and how many more: a merge given 3 of 1 000 shards says so in
/// one line.
fn listed(shards: &[Shard]) -> String {
    const SHOWN: usize = 8;
    let mut s = shards
        .iter()
        .take(SHOWN)
        .map(Shard::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    if shards.len() > SHOWN {
        s.push_str(&format!(" and {} more", shards.len() - SHOWN));
    }
    s
}

/// Check that `shards` (folder, file) are every shard of one sweep, each once and complete, made
/// by this build; give back the grid and every run in plan order.
pub(crate) fn merge(shards: &[(PathBuf, ShardFile)]) -> Result<(Grid, Vec<SweepRun>), ShardError> {
    let Some((ref_dir, first)) = shards.first() else {
        return Err(ShardError::NoShards);
    };
    let shown = |p: &Path| p.display().to_string();
    let ours = format!(
        "{} (git {})",
        env!("CARGO_PKG_VERSION"),
        shoal_orchestrator::run::BUILD_GIT
    );
    let layout = first.grid.layout().map_err(|reason| ShardError::Corrupt {
        dir: shown(ref_dir),
        reason,
    })?;
    let total = first.grid.runs;
    if layout.len() != total {
        return Err(ShardError::Corrupt {
            dir: shown(ref_dir),
            reason: format!("{total} runs, but its options make {}", layout.len()),
        });
    }
    let n = first.shard.n;
    let mut owner: Vec<Option<&Path>> = vec![None; n];
    let mut runs: Vec<Option<&SweepRun>> = vec![None; total];
    for (dir, f) in shards {
        let theirs = format!("{} (git {})", f.shoal_version, f.shoal_git);
        if theirs != ours {
            return Err(ShardError::Version {
                dir: shown(dir),
                theirs,
                ours,
            });
        }
        let mismatch = |reason: String| ShardError::Mismatch {
            dir: shown(dir),
            reference: shown(ref_dir),
            reason,
        };
        if f.grid != first.grid || f.fingerprint != first.fingerprint {
            return Err(mismatch(difference(&f.grid, &first.grid)));
        }
        if f.shard.n != n {
            return Err(mismatch(format!(
                "shard {} of {}, not of {n}",
                f.shard, f.shard.n
            )));
        }
        let planned = f.shard.len_of(total);
        if f.interrupted {
            return Err(ShardError::Interrupted {
                dir: shown(dir),
                shard: f.shard,
                done: f.runs.len(),
                planned,
            });
        }
        let slot = &mut owner[f.shard.k - 1];
        if let Some(other) = slot {
            return Err(ShardError::Overlap {
                dir: shown(dir),
                other: shown(other),
                shard: f.shard,
            });
        }
        *slot = Some(dir.as_path());
        let corrupt = |reason: String| ShardError::Corrupt {
            dir: shown(dir),
            reason,
        };
        if f.runs.len() != planned {
            return Err(corrupt(format!(
                "{} runs, but shard {} of {total} has {planned}",
                f.runs.len(),
                f.shard
            )));
        }
        for r in &f.runs {
            let fits = layout
                .get(r.index)
                .is_some_and(|(s, seed)| *s == r.setting && *seed == r.seed);
            if !fits || !f.shard.owns(r.index) || runs[r.index].is_some() {
                return Err(corrupt(format!(
                    "run {} ({}, seed {}) is not one of shard {}'s",
                    r.index,
                    setting_label(&r.setting),
                    r.seed,
                    f.shard
                )));
            }
            runs[r.index] = Some(r);
        }
    }
    let missing: Vec<Shard> = (1..=n)
        .filter(|k| owner[k - 1].is_none())
        .map(|k| Shard { k, n })
        .collect();
    if !missing.is_empty() {
        return Err(ShardError::Incomplete {
            plural: if missing.len() == 1 { "" } else { "s" },
            shards: listed(&missing),
            runs: missing.iter().map(|s| s.len_of(total)).sum(),
            total,
        });
    }
    // Every shard present, complete and disjoint, so every slot is filled.
    Ok((
        first.grid.clone(),
        runs.into_iter().flatten().cloned().collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::{self, parse_seeds, parse_set, plan, settings};
    use shoal_engine::Stop;
    use shoal_orchestrator::metrics::Metrics;
    use shoal_orchestrator::scenario::Scenario;

    /// The grid `paper --seeds 1..3 --set trigger.hold=zoh,formation --duration 2`, with `runs`
    /// as its results.
    fn grid() -> (Grid, Vec<Job>) {
        let sets = vec!["trigger.hold=zoh,formation".to_string()];
        let mut base = Scenario::paper().expect("paper");
        base.clip_duration(2.0).expect("clip");
        let seeds = parse_seeds("1..3").expect("seeds");
        let axes: Vec<_> = sets.iter().map(|s| parse_set(s).expect("set")).collect();
        let jobs = plan(&base, &seeds, &settings(&axes)).expect("plan");
        let g = Grid::new("paper", &base, &seeds, &sets, Some(2.0), jobs.len());
        (g, jobs)
    }

    fn shards_of(runs: &[SweepRun], g: &Grid, fp: &str, n: usize) -> Vec<(PathBuf, ShardFile)> {
        (1..=n)
            .map(|k| {
                let s = Shard { k, n };
                let mine = runs.iter().filter(|r| s.owns(r.index)).cloned().collect();
                (
                    PathBuf::from(format!("shards/{k}")),
                    ShardFile::new(g.clone(), fp.into(), s, false, mine),
                )
            })
            .collect()
    }

    #[test]
    fn shards_merge_back_into_the_plan_and_refuse_what_does_not_fit() {
        let (g, jobs) = grid();
        let fp = fingerprint(&jobs);
        assert_eq!(
            g.layout().expect("layout"),
            jobs.iter()
                .map(|j| (j.setting.clone(), j.seed))
                .collect::<Vec<_>>(),
            "the layout from the options alone is the plan's"
        );
        let runs = sweep::run(jobs, &Stop::new(), &|_, _| {});
        assert_eq!(runs.len(), 6);
        let shards = shards_of(&runs, &g, &fp, 4);
        let (merged_grid, merged) = merge(&shards).expect("merge");
        assert_eq!((merged_grid, &merged), (g.clone(), &runs));
        // In any order of the folders.
        let mut rev = shards.clone();
        rev.reverse();
        assert_eq!(merge(&rev).expect("merge").1, runs);

        let err = |s: &[(PathBuf, ShardFile)]| merge(s).expect_err("refused").to_string();
        let e = err(&shards[..2]);
        assert_eq!(e, "missing shards 3/4, 4/4, with 2 of the 6 runs");
        let many: Vec<Shard> = (3..=20).map(|k| Shard { k, n: 20 }).collect();
        assert_eq!(
            listed(&many),
            "3/20, 4/20, 5/20, 6/20, 7/20, 8/20, 9/20, 10/20 and 10 more"
        );
        let e = err(&[shards[0].clone(), shards[1].clone(), shards[1].clone()]);
        assert!(
            e.starts_with("shards/2: shard 2/4 again (also shards/2)"),
            "{e}"
        );

        let mut other = shards.clone();
        other[2].1.grid.seeds = "1..4".into();
        let e = err(&other);
        assert_eq!(
            e,
            "shards/3: not the same sweep as shards/1: seeds 1..4, not 1..3"
        );
        let mut other = shards.clone();
        other[1].1.grid.sets.clear();
        assert_eq!(
            err(&other),
            "shards/2: not the same sweep as shards/1: no --set, not --set \
             'trigger.hold=zoh,formation'"
        );
        let mut other = shards.clone();
        other[1].1.fingerprint = "0".repeat(64);
        assert!(err(&other).contains("the scenario's content differs"));
        let mut other = shards.clone();
        other[1].1.shoal_version = "0.0.0".into();
        assert!(err(&other).starts_with("shards/2: made by Shoal 0.0.0"));
        let mut other = shards.clone();
        other[3].1.shard.n = 5;
        assert!(err(&other).contains("shard 4/5 of 5, not of 4"));

        let mut cut = shards.clone();
        cut[1].1.interrupted = true;
        cut[1].1.runs.pop();
        assert_eq!(
            err(&cut),
            "shards/2: shard 2/4 was interrupted after 1 of its 2 runs: run it again (same \
             options, --force)"
        );
        // A run moved to another shard's file.
        let mut moved = shards.clone();
        let r = moved[0].1.runs.remove(0);
        moved[1].1.runs.push(r);
        assert!(err(&moved).starts_with("shards/1: shard.json is not"));
    }

    #[test]
    fn the_shard_file_carries_every_figure_exactly() {
        let (g, jobs) = grid();
        let fp = fingerprint(&jobs);
        let mut runs = sweep::run(jobs, &Stop::new(), &|_, _| {});
        // Figures whose shortest decimal form has 17 digits: serde_json's default parser rounds
        // some of them off by one ulp (hence its float_roundtrip feature).
        let m: &mut Metrics = runs[0].outcome.as_mut().expect("ok");
        m.followers[0].rmse_m = Some(1.7622199848739948e-7);
        m.wall_s = 5.092632229387017e-10;
        runs[1].outcome = Err("diverged: the plant state is not finite".into());
        let file = ShardFile::new(g.clone(), fp.clone(), Shard { k: 1, n: 1 }, false, runs);
        let tmp = tempfile::tempdir().expect("tmp");
        write(tmp.path(), &file).expect("write");
        assert_eq!(read(tmp.path()).expect("read"), file);
        assert!(!tmp.path().join("shard.json.partial").exists());
        // Shard numbers a merge could not index by: refused as it is read, not a panic later.
        for (k, n) in [(0, 3), (4, 3), (1, 0), (1, MAX_SHARDS + 1)] {
            let mut bad = file.clone();
            bad.shard = Shard { k, n };
            write(tmp.path(), &bad).expect("write");
            let e = read(tmp.path()).expect_err("bad shard").to_string();
            assert!(
                e.ends_with(&format!(
                    "shard {k}/{n} is not K/N with 1 ≤ K ≤ N ≤ {MAX_SHARDS}"
                )),
                "{e}"
            );
        }

        // A NaN would come back as None (or not at all): refused rather than merged wrongly.
        let mut nan = file.clone();
        nan.runs[2].outcome.as_mut().expect("ok").followers[0].rmse_m = Some(f64::NAN);
        let e = write(tmp.path(), &nan).expect_err("NaN").to_string();
        assert!(e.starts_with("run 2 (trigger.hold=zoh, seed 3)"), "{e}");

        let none = tempfile::tempdir().expect("tmp");
        assert!(matches!(
            read(none.path()),
            Err(ShardError::NoShardFile { .. })
        ));
        std::fs::write(
            none.path().join(FILE),
            r#"{"format": "shoal-sweep-shard/9"}"#,
        )
        .expect("write");
        let e = read(none.path()).expect_err("format").to_string();
        assert!(e.contains("format \"shoal-sweep-shard/9\""), "{e}");
        remove_stale(none.path()).expect("remove");
        remove_stale(none.path()).expect("nothing to remove is fine");
        assert!(!none.path().join(FILE).exists());
    }
}
