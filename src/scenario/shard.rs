//! A suite split across CI runners: `handeye suite --shard I/N` runs every N-th unit of work (one
//! scenario on one world seed, or one recorded suite) and writes its reports; `handeye merge` joins
//! the N shards' files into the summaries, checks and verdict a single run gives.
//!
//! A shard judges nothing: the summaries over seeds and every check are computed at the merge, from
//! the per-seed reports, by the same [`super::suite::conclude`] a single run ends with. The numbers a seed
//! report holds go through JSON unchanged (`serde_json` with `float_roundtrip`; non-finite values
//! are written as `null` and read back as missing, see [`crate::base::serde_f64`]), so the merged
//! summaries equal a single run's to the last digit; only the wall times differ (a merged
//! scenario's is the sum of its seeds').
//!
//! Each shard's file holds the whole plan (every scenario's path and seeds, the options that
//! change numbers), so the merge checks that the shards belong together and that none is missing.
//!
//! ```
//! use handeye::scenario::shard::{Plan, PlanEntry, Shard};
//! let plan = Plan {
//!     entries: vec![
//!         PlanEntry::Simulated { path: "a.json".into(), seeds: vec![1, 2, 3] },
//!         PlanEntry::Recorded { path: "r.json".into() },
//!     ],
//!     weighting: None,
//! };
//! // Four units: a.json on seeds 1, 2, 3, then r.json; shard 1/2 runs the first and third.
//! let s: Shard = "1/2".parse().unwrap();
//! let units: Vec<_> = plan.units_of(s).collect();
//! assert_eq!(units.len(), 2);
//! assert_eq!((units[0].entry, units[0].seed), (0, Some(1)));
//! assert_eq!((units[1].entry, units[1].seed), (0, Some(3)));
//! assert!("0/2".parse::<Shard>().is_err() && "3/2".parse::<Shard>().is_err());
//! ```

use super::recorded::{judge_recorded, RecordedSuite, RecordedSummary};
use super::run::SeedReport;
use super::suite::conclude;
use super::summary::ScenarioSummary;
use super::{Scenario, ScenarioError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The shard files' format.
pub const SHARD_FORMAT: &str = "handeye-shard/1";

/// One of N shards: `index` counts from 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// Which, from 1.
    pub index: usize,
    /// Of how many.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;

    /// `I/N` with 1 <= I <= N.
    fn from_str(s: &str) -> Result<Shard, String> {
        let bad = || format!("`{s}`: give I/N with 1 <= I <= N, e.g. 2/4");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// One file of a suite's plan.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PlanEntry {
    /// A simulated scenario on its seeds (one unit each).
    Simulated {
        /// The scenario file, as given to the suite.
        path: String,
        /// Its seeds, in order.
        seeds: Vec<u64>,
    },
    /// A recorded suite (one unit).
    Recorded {
        /// The suite's file.
        path: String,
    },
}

impl PlanEntry {
    /// The file.
    pub fn path(&self) -> &str {
        match self {
            PlanEntry::Simulated { path, .. } | PlanEntry::Recorded { path } => path,
        }
    }
}

/// Everything a suite run does, in order, and the options that change its numbers.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Plan {
    /// The files, in the suite's order.
    pub entries: Vec<PlanEntry>,
    /// The `--weighting` given, if any.
    pub weighting: Option<String>,
}

/// One unit of work: an entry of the plan, and its seed for a simulated scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Unit {
    /// The entry's index in the plan.
    pub entry: usize,
    /// The world seed (None: a recorded suite).
    pub seed: Option<u64>,
}

impl Plan {
    /// Every unit, in order: each scenario's seeds, in the plan's order.
    pub fn units(&self) -> impl Iterator<Item = Unit> + '_ {
        self.entries
            .iter()
            .enumerate()
            .flat_map(|(entry, e)| match e {
                PlanEntry::Simulated { seeds, .. } => seeds
                    .iter()
                    .map(|&s| Unit {
                        entry,
                        seed: Some(s),
                    })
                    .collect::<Vec<_>>(),
                PlanEntry::Recorded { .. } => vec![Unit { entry, seed: None }],
            })
    }

    /// The units of `shard`: every `count`-th, from the `index`-th (so a scenario's seeds spread
    /// over the shards, and the shards take about equal time).
    pub fn units_of(&self, shard: Shard) -> impl Iterator<Item = Unit> + '_ {
        self.units()
            .enumerate()
            .filter(move |(k, _)| k % shard.count == shard.index - 1)
            .map(|(_, u)| u)
    }
}

/// A simulated scenario's report on one seed, as a shard writes it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SeedUnit {
    /// The scenario file (the plan's path).
    pub path: String,
    /// Its report on the seed.
    pub report: SeedReport,
}

/// What one shard writes.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ShardFile {
    /// [`SHARD_FORMAT`].
    pub format: String,
    /// Which shard.
    pub shard: Shard,
    /// The whole suite's plan (the same in every shard).
    pub plan: Plan,
    /// The simulated units' reports, in plan order.
    pub seeds: Vec<SeedUnit>,
    /// The recorded suites' results (judged again at the merge).
    pub recorded: Vec<RecordedSummary>,
}

impl ShardFile {
    /// Reads and checks a shard's file.
    pub fn load(path: &Path) -> Result<ShardFile, ScenarioError> {
        let f: ShardFile = crate::io::read_json(path)?;
        if f.format != SHARD_FORMAT {
            return Err(invalid(
                path,
                "format",
                format!(
                    "`{}`: expected `{SHARD_FORMAT}` (a file of `handeye suite --shard I/N --json FILE`)",
                    f.format
                ),
            ));
        }
        if f.shard.index == 0 || f.shard.index > f.shard.count {
            return Err(invalid(path, "shard", format!("{}: not I/N", f.shard)));
        }
        Ok(f)
    }
}

fn invalid(path: &Path, field: &str, message: String) -> ScenarioError {
    ScenarioError::Invalid {
        path: path.display().to_string(),
        field: field.into(),
        message,
    }
}

/// The suite a set of shards makes up: every scenario's summary and checks, every recorded suite's
/// result judged, in the plan's order.
#[derive(Clone, Debug)]
pub struct Merged {
    /// The plan.
    pub plan: Plan,
    /// The simulated scenarios.
    pub scenarios: Vec<ScenarioSummary>,
    /// The recorded suites.
    pub recorded: Vec<RecordedSummary>,
}

/// Joins shard files (each with the path it was read from, for errors) into the suite a single
/// run gives. The shards must share one plan, and be all of them: 1 to N, each once. The scenario
/// and recorded files are read again (from the plan's paths) to judge the checks, with the
/// baselines beside them.
pub fn merge(shards: Vec<(PathBuf, ShardFile)>) -> Result<Merged, ScenarioError> {
    let Some((first_path, first)) = shards.first() else {
        return Err(ScenarioError::Invalid {
            path: "merge".into(),
            field: "shards".into(),
            message: "no shard files given".into(),
        });
    };
    let (plan, count) = (first.plan.clone(), first.shard.count);
    let mut seen: Vec<Option<&Path>> = vec![None; count];
    for (p, s) in &shards {
        if s.plan != plan || s.shard.count != count {
            return Err(invalid(
                p,
                "plan",
                format!(
                    "shard {} is not of the same suite as {} (shard {}): other scenario files, seeds, shard count or --weighting; run every shard with the same arguments",
                    s.shard,
                    first_path.display(),
                    first.shard
                ),
            ));
        }
        if let Some(other) = seen[s.shard.index - 1] {
            return Err(invalid(
                p,
                "shard",
                format!(
                    "shard {} is given twice (also {})",
                    s.shard,
                    other.display()
                ),
            ));
        }
        seen[s.shard.index - 1] = Some(p);
    }
    let missing: Vec<String> = (1..=count)
        .filter(|i| seen[i - 1].is_none())
        .map(|i| format!("{i}/{count}"))
        .collect();
    if !missing.is_empty() {
        return Err(invalid(
            first_path,
            "shard",
            format!(
                "shard(s) {} missing: give every shard's file",
                missing.join(", ")
            ),
        ));
    }
    // Each shard's reports, consumed in plan order: shard k holds units k-1, k-1+N, ...
    let mut seeds: Vec<std::vec::IntoIter<SeedUnit>> = vec![Vec::new().into_iter(); count];
    let mut recorded: Vec<std::vec::IntoIter<RecordedSummary>> =
        vec![Vec::new().into_iter(); count];
    let mut files: Vec<PathBuf> = vec![PathBuf::new(); count];
    for (p, s) in shards {
        let i = s.shard.index - 1;
        seeds[i] = s.seeds.into_iter();
        recorded[i] = s.recorded.into_iter();
        files[i] = p;
    }
    let mut per_entry: Vec<Vec<SeedReport>> = vec![Vec::new(); plan.entries.len()];
    let mut per_recorded: Vec<Option<RecordedSummary>> = vec![None; plan.entries.len()];
    for (k, unit) in plan.units().enumerate() {
        let i = k % count;
        let entry = &plan.entries[unit.entry];
        let lacks = |what: String| {
            invalid(
                &files[i],
                "seeds",
                format!("{what}: the shard's file is incomplete (was its run cut short?)"),
            )
        };
        match unit.seed {
            Some(seed) => {
                let u = seeds[i]
                    .next()
                    .ok_or_else(|| lacks(format!("no report of {} seed {seed}", entry.path())))?;
                if u.path != entry.path() || u.report.seed != seed {
                    return Err(lacks(format!(
                        "{} seed {} where the plan has {} seed {seed}",
                        u.path,
                        u.report.seed,
                        entry.path()
                    )));
                }
                per_entry[unit.entry].push(u.report);
            }
            None => {
                let r = recorded[i]
                    .next()
                    .ok_or_else(|| lacks(format!("no result of {}", entry.path())))?;
                per_recorded[unit.entry] = Some(r);
            }
        }
    }
    for (i, rest) in seeds.iter().enumerate() {
        if rest.len() > 0 {
            return Err(invalid(
                &files[i],
                "seeds",
                "reports beyond the plan's units".into(),
            ));
        }
    }
    let mut out = Merged {
        plan: plan.clone(),
        scenarios: Vec::new(),
        recorded: Vec::new(),
    };
    for ((entry, reports), rec) in plan.entries.iter().zip(per_entry).zip(per_recorded) {
        match entry {
            PlanEntry::Simulated { path, .. } => {
                let sc = Scenario::load(Path::new(path))?;
                let wall = reports.iter().map(|r| r.wall_time_s).sum();
                out.scenarios.push(conclude(&sc, reports, wall)?);
            }
            PlanEntry::Recorded { path } => {
                let suite = RecordedSuite::load(Path::new(path))?;
                let base = suite.baseline()?;
                let mut r = rec.expect("every recorded entry has its unit");
                r.checks = judge_recorded(&suite, &r, base.as_ref());
                out.recorded.push(r);
            }
        }
    }
    Ok(out)
}
