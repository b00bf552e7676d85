//! Monte Carlo runs past one machine: a run's jobs split into shards for a scheduler's job
//! array, each shard's partial result, and the merge that gives back the unsharded record.

use super::run::{RunDescription, execute, results};
use super::{ExperimentError, Instance, Result, Results};
use direx_core::{Observer, SeriesResult};
use serde::{Deserialize, Serialize};

/// The version of the [`Partial`] record (2: the content digest).
pub const PARTIAL_SCHEMA: u32 = 2;

/// The most shards a run may be split into.
pub const MAX_SHARDS: usize = 100_000;

/// Slice `index` (0-based) of `count` slices of a run's jobs. Job j belongs to slice
/// j mod count: deterministic, and balanced across learners and settings, whose jobs cost
/// differently, because consecutive jobs go to different slices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Shard {
    /// Which slice, from 0.
    pub index: usize,
    /// How many slices.
    pub count: usize,
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Why a shard could not be named or found, or parts do not merge.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ShardError {
    /// A shard outside 0 ≤ index < count ≤ [`MAX_SHARDS`].
    #[error("shard {index}/{count}: need 0 <= index < count <= {MAX_SHARDS}")]
    Range {
        /// The index given.
        index: usize,
        /// The count given.
        count: usize,
    },
    /// `--shard` text that is not `i/n`.
    #[error("--shard `{0}`: expected i/n, e.g. 0/4, or auto")]
    Syntax(String),
    /// A scheduler variable that is not a count.
    #[error("{name}=`{value}` is not a non-negative integer")]
    Variable {
        /// The variable.
        name: &'static str,
        /// Its value.
        value: String,
    },
    /// A Slurm array task below the array's first index.
    #[error("SLURM_ARRAY_TASK_ID={id} is below SLURM_ARRAY_TASK_MIN={min}")]
    BelowMin {
        /// The task's id.
        id: usize,
        /// The array's first index.
        min: usize,
    },
    /// The scheduler's environment does not say what `--shard auto` needs.
    #[error("{0}")]
    Environment(&'static str),
    /// `merge` with nothing to merge.
    #[error("merge: no parts given")]
    NoParts,
    /// A part written by another version of the partial format.
    #[error("{part}: partial schema {schema}, this direx reads {PARTIAL_SCHEMA}")]
    Schema {
        /// The part.
        part: String,
        /// Its schema.
        schema: u32,
    },
    /// A part whose description was changed after it was written.
    #[error("{part}: its description does not match its hash {hash} (edited or corrupted)")]
    Tampered {
        /// The part.
        part: String,
        /// The hash it carries.
        hash: String,
    },
    /// Parts of two different runs.
    #[error("{part} belongs to another run than {first} (run hash {hash} vs {first_hash})")]
    OtherRun {
        /// The part.
        part: String,
        /// The first part.
        first: String,
        /// The part's run hash.
        hash: String,
        /// The first part's.
        first_hash: String,
    },
    /// Parts that split the run into different numbers of shards.
    #[error(
        "{part} is shard {shard} but {first} is shard {first_shard}: the parts split the run differently"
    )]
    Split {
        /// The part.
        part: String,
        /// Its shard.
        shard: Shard,
        /// The first part.
        first: String,
        /// Its shard.
        first_shard: Shard,
    },
    /// One shard given by two parts.
    #[error("shard {shard} is given twice: {first} and {second}")]
    Twice {
        /// The shard.
        shard: Shard,
        /// The first part holding it.
        first: String,
        /// The second.
        second: String,
    },
    /// A part whose results were changed after it was written.
    #[error("{part}: its results do not match its digest {digest} (edited or corrupted)")]
    Edited {
        /// The part.
        part: String,
        /// The digest it carries.
        digest: String,
    },
    /// A field of a part outside what its run allows.
    #[error("{part}: {problem}")]
    Field {
        /// The part.
        part: String,
        /// Which field, and what it should be.
        problem: String,
    },
    /// Shards no part holds.
    #[error("shards missing: {}{} (of {count})", missing.iter().take(10).cloned().collect::<Vec<_>>().join(", "), if missing.len() > 10 { format!(" and {} more", missing.len() - 10) } else { String::new() })]
    Missing {
        /// The missing shards, `i/n`.
        missing: Vec<String>,
        /// The shard count.
        count: usize,
    },
}

/// A shard error as the experiment path's.
fn shard_error(e: ShardError) -> ExperimentError {
    ExperimentError::Shard(e)
}

impl Shard {
    /// Slice `index` of `count`; `index < count ≤` [`MAX_SHARDS`].
    pub fn new(index: usize, count: usize) -> Result<Self> {
        if count == 0 || count > MAX_SHARDS || index >= count {
            return Err(shard_error(ShardError::Range { index, count }));
        }
        Ok(Self { index, count })
    }

    /// `i/n`, as `--shard` takes it.
    pub fn parse(text: &str) -> Result<Self> {
        let bad = || shard_error(ShardError::Syntax(text.to_owned()));
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let i = i.trim().parse().map_err(|_| bad())?;
        let n = n.trim().parse().map_err(|_| bad())?;
        Self::new(i, n)
    }

    /// The shard a cluster scheduler assigned, from its environment (`var` reads a
    /// variable): a Slurm job array's `SLURM_ARRAY_TASK_ID` with `SLURM_ARRAY_TASK_COUNT`
    /// (or with `SLURM_ARRAY_TASK_MIN` and `SLURM_ARRAY_TASK_MAX`, for arrays that do not
    /// start at 0; `SLURM_ARRAY_TASK_STEP` for arrays with a step, whose k-th task is shard
    /// k), or a Kubernetes Indexed Job's `JOB_COMPLETION_INDEX` with the count
    /// given as `shards` (`--shards N`; it overrides Slurm's count too).
    pub fn from_env(var: &dyn Fn(&str) -> Option<String>, shards: Option<usize>) -> Result<Self> {
        let number = |name: &'static str| -> Result<Option<usize>> {
            match var(name) {
                None => Ok(None),
                Some(v) => v.trim().parse().map(Some).map_err(|_| {
                    shard_error(ShardError::Variable {
                        name,
                        value: v.clone(),
                    })
                }),
            }
        };
        if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            let (min, max) = (
                number("SLURM_ARRAY_TASK_MIN")?,
                number("SLURM_ARRAY_TASK_MAX")?,
            );
            let first = min.unwrap_or(0);
            // An array with a step (`--array=0-8:4`) numbers its tasks first, first + step, …
            let step = number("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1);
            if step == 0 {
                return Err(shard_error(ShardError::Environment(
                    "SLURM_ARRAY_TASK_STEP=0: an array step is at least 1",
                )));
            }
            let offset = id
                .checked_sub(first)
                .ok_or_else(|| shard_error(ShardError::BelowMin { id, min: first }))?;
            if offset % step != 0 {
                return Err(shard_error(ShardError::Environment(
                    "SLURM_ARRAY_TASK_ID is not SLURM_ARRAY_TASK_MIN plus a multiple of SLURM_ARRAY_TASK_STEP",
                )));
            }
            let index = offset / step;
            let count = match (shards, number("SLURM_ARRAY_TASK_COUNT")?, max) {
                (Some(n), _, _) | (None, Some(n), _) => n,
                (None, None, Some(max)) => (max.saturating_sub(first)) / step + 1,
                (None, None, None) => {
                    return Err(shard_error(ShardError::Environment(
                        "SLURM_ARRAY_TASK_ID is set but neither SLURM_ARRAY_TASK_COUNT nor \
                         SLURM_ARRAY_TASK_MAX is; give --shards N",
                    )));
                }
            };
            return Self::new(index, count);
        }
        if let Some(index) = number("JOB_COMPLETION_INDEX")? {
            let count = shards.ok_or_else(|| {
                shard_error(ShardError::Environment(
                    "JOB_COMPLETION_INDEX is set; give the number of shards (the Job's \
                     completions) with --shards N",
                ))
            })?;
            return Self::new(index, count);
        }
        Err(shard_error(ShardError::Environment(
            "--shard auto: neither SLURM_ARRAY_TASK_ID (a Slurm job array) nor \
             JOB_COMPLETION_INDEX (a Kubernetes Indexed Job) is set",
        )))
    }

    /// The jobs of a run with `total` jobs that this slice holds, in order.
    pub fn jobs(&self, total: usize) -> Vec<usize> {
        (self.index..total).step_by(self.count).collect()
    }
}

/// One shard's part of a run, as `partial.json` holds it: the whole run's description, the
/// slice, and the series of the slice's jobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Partial {
    /// [`PARTIAL_SCHEMA`].
    pub schema: u32,
    /// The whole run.
    pub description: RunDescription,
    /// [`RunDescription::hash`] of it.
    pub hash: String,
    /// The slice this part holds.
    pub shard: Shard,
    /// The job indices, in order.
    pub jobs: Vec<usize>,
    /// The series of those jobs, in the same order.
    pub series: Vec<SeriesResult>,
    /// Worker threads used.
    pub threads: usize,
    /// Wall-clock seconds of the part's Monte Carlo work.
    pub wall_s: f64,
    /// [`Partial::content_digest`] as the part was written: `merge` refuses a part whose
    /// shard, jobs, series, threads or time were edited since. It detects edits and
    /// corruption, not forgery (anyone can recompute it).
    pub digest: String,
}

impl Partial {
    /// The digest of everything `merge` takes from this part (its run's hash, shard, jobs,
    /// series, threads and wall time): FNV-1a over their JSON, as the run's hash is.
    pub fn content_digest(&self) -> String {
        let content = (
            &self.hash,
            self.shard,
            &self.jobs,
            &self.series,
            self.threads,
            self.wall_s,
        );
        fnv1a(&serde_json::to_string(&content).unwrap_or_default())
    }

    /// Every field of this part within what its run allows, or the problem: the shard's
    /// range, one series per job with the run's series index, `iterations` costs and
    /// policy costs per series and per named part, a switch within the run, a finite wall
    /// time and at least one thread.
    fn check_fields(&self, total: usize) -> std::result::Result<(), String> {
        if Shard::new(self.shard.index, self.shard.count).is_err() {
            return Err(format!(
                "shard {}: need 0 <= index < count <= {MAX_SHARDS}",
                self.shard
            ));
        }
        if self.jobs != self.shard.jobs(total) {
            return Err(format!(
                "its jobs are not those of shard {} of {total} jobs",
                self.shard
            ));
        }
        if self.series.len() != self.jobs.len() {
            return Err(format!(
                "{} series for {} jobs",
                self.series.len(),
                self.jobs.len()
            ));
        }
        let n = self.description.iterations;
        let per = self.description.series;
        for (&job, s) in self.jobs.iter().zip(&self.series) {
            let expected = (job % per) as u64;
            if s.series != expected {
                return Err(format!(
                    "job {job} holds series {}, expected {expected}",
                    s.series
                ));
            }
            let lengths = [
                ("costs", s.costs.len()),
                ("policy_costs", s.policy_costs.len()),
            ]
            .into_iter()
            .chain(s.policy_parts.iter().map(|(k, v)| (k.as_str(), v.len())));
            for (what, len) in lengths {
                if len != n {
                    return Err(format!(
                        "series {} of job {job}: {len} values of `{}`, expected {n} (one per trial)",
                        s.series,
                        direx_policies::limits::echo(what)
                    ));
                }
            }
            if let Some(i) = s.switch_iteration
                && (i == 0 || i > n)
            {
                return Err(format!(
                    "series {} of job {job}: switch at trial {i}, outside 1..={n}",
                    s.series
                ));
            }
        }
        if !(self.wall_s.is_finite() && self.wall_s >= 0.0 && self.wall_s < 1e12) {
            return Err(format!(
                "wall_s {} is not a time in seconds (finite, >= 0, < 1e12)",
                direx_core::validate::Num(self.wall_s)
            ));
        }
        if self.threads == 0 || self.threads > 1 << 20 {
            return Err(format!("threads {} is not 1 to 2^20", self.threads));
        }
        Ok(())
    }
}

/// FNV-1a, 64 bits, of `text`, as 16 hex digits.
pub(crate) fn fnv1a(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Runs only shard `shard` of the run `description` on `experiment` (see [`Shard`]), on
/// `threads` threads.
pub fn run_shard(
    experiment: &Instance,
    description: &RunDescription,
    shard: Shard,
    threads: usize,
    observer: &dyn Observer,
) -> Result<Partial> {
    let jobs = shard.jobs(description.jobs()?);
    let threads = threads.min(jobs.len()).max(1);
    let started = std::time::Instant::now();
    let series = execute(experiment, description, &jobs, threads, observer)?;
    let mut part = Partial {
        schema: PARTIAL_SCHEMA,
        hash: description.hash(),
        description: description.clone(),
        shard,
        jobs,
        series,
        threads,
        wall_s: started.elapsed().as_secs_f64(),
        digest: String::new(),
    };
    part.digest = part.content_digest();
    Ok(part)
}

/// The results record of the run the `parts` belong to, equal to the unsharded run's in
/// every cost, bit for bit; `threads` is the most any part used and `wall_s` the parts'
/// sum. `names` label the parts in errors (e.g. their files).
///
/// Errors, each naming what is wrong, all found before anything is built: no parts; a part
/// of another schema, whose description does not match its hash or whose content does not
/// match its digest; a field out of range (see `check_fields`); parts of different runs (by
/// hash) or split differently; a shard given twice; shards missing.
pub fn merge(parts: &[Partial], names: &[String]) -> Result<Results> {
    let name = |k: usize| names.get(k).cloned().unwrap_or_else(|| format!("part {k}"));
    let first = parts.first().ok_or(shard_error(ShardError::NoParts))?;
    for (k, p) in parts.iter().enumerate() {
        if p.schema != PARTIAL_SCHEMA {
            return Err(shard_error(ShardError::Schema {
                part: name(k),
                schema: p.schema,
            }));
        }
        if p.description.hash() != p.hash {
            return Err(shard_error(ShardError::Tampered {
                part: name(k),
                hash: direx_policies::limits::echo(&p.hash),
            }));
        }
        if p.content_digest() != p.digest {
            return Err(shard_error(ShardError::Edited {
                part: name(k),
                digest: direx_policies::limits::echo(&p.digest),
            }));
        }
        p.check_fields(p.description.jobs()?).map_err(|problem| {
            shard_error(ShardError::Field {
                part: name(k),
                problem,
            })
        })?;
        if p.hash != first.hash || p.description != first.description {
            return Err(shard_error(ShardError::OtherRun {
                part: name(k),
                first: name(0),
                hash: direx_policies::limits::echo(&p.hash),
                first_hash: direx_policies::limits::echo(&first.hash),
            }));
        }
        if p.shard.count != first.shard.count {
            return Err(shard_error(ShardError::Split {
                part: name(k),
                shard: p.shard,
                first: name(0),
                first_shard: first.shard,
            }));
        }
    }
    // Every series names the same cost parts (the learning curves' parts line up).
    let part_names = |s: &SeriesResult| s.policy_parts.keys().cloned().collect::<Vec<_>>();
    if let Some(reference) = first.series.first().map(part_names) {
        for (k, p) in parts.iter().enumerate() {
            if let Some(s) = p.series.iter().find(|s| part_names(s) != reference) {
                return Err(shard_error(ShardError::Field {
                    part: name(k),
                    problem: format!(
                        "series {} has the cost parts [{}], the others [{}]",
                        s.series,
                        direx_policies::limits::echo(&part_names(s).join(", ")),
                        direx_policies::limits::echo(&reference.join(", "))
                    ),
                }));
            }
        }
    }
    let description = &first.description;
    let total = description.jobs()?;
    let count = first.shard.count;
    let mut owner: Vec<Option<usize>> = vec![None; count];
    for (k, p) in parts.iter().enumerate() {
        if let Some(other) = owner[p.shard.index] {
            return Err(shard_error(ShardError::Twice {
                shard: p.shard,
                first: name(other),
                second: name(k),
            }));
        }
        owner[p.shard.index] = Some(k);
    }
    let missing: Vec<String> = owner
        .iter()
        .enumerate()
        .filter(|(_, o)| o.is_none())
        .map(|(i, _)| format!("{i}/{count}"))
        .collect();
    if !missing.is_empty() {
        return Err(shard_error(ShardError::Missing { missing, count }));
    }
    let mut by_job: Vec<Option<SeriesResult>> = vec![None; total];
    for p in parts {
        for (&j, s) in p.jobs.iter().zip(&p.series) {
            by_job[j] = Some(s.clone());
        }
    }
    let series: Vec<SeriesResult> = by_job.into_iter().flatten().collect();
    let threads = parts.iter().map(|p| p.threads).max().unwrap_or(1);
    let wall_s = parts.iter().map(|p| p.wall_s).sum();
    results(description, series, threads, wall_s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn slices_are_disjoint_and_cover_every_job(count in 1usize..=64, total in 0usize..500) {
            let mut seen = vec![0usize; total];
            for index in 0..count {
                let jobs = Shard::new(index, count).unwrap().jobs(total);
                // Balanced: slice sizes differ by at most one.
                prop_assert!(jobs.len() == total / count || jobs.len() == total / count + 1);
                for j in jobs {
                    seen[j] += 1;
                }
            }
            prop_assert!(seen.iter().all(|&c| c == 1));
        }
    }

    fn env(vars: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let vars: Vec<(String, String)> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |name| vars.iter().find(|(k, _)| k == name).map(|(_, v)| v.clone())
    }

    #[test]
    fn shards_come_from_slurm_or_kubernetes() {
        let s = Shard::from_env(
            &env(&[
                ("SLURM_ARRAY_TASK_ID", "2"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
            ]),
            None,
        );
        assert_eq!(s.unwrap(), Shard { index: 2, count: 4 });
        let s = Shard::from_env(
            &env(&[
                ("SLURM_ARRAY_TASK_ID", "7"),
                ("SLURM_ARRAY_TASK_MIN", "5"),
                ("SLURM_ARRAY_TASK_MAX", "8"),
            ]),
            None,
        );
        assert_eq!(s.unwrap(), Shard { index: 2, count: 4 });
        // `--array=0-8:4`: tasks 0, 4 and 8 are shards 0, 1 and 2 of 3.
        let stepped = |id: &'static str| {
            Shard::from_env(
                &env(&[
                    ("SLURM_ARRAY_TASK_ID", id),
                    ("SLURM_ARRAY_TASK_MIN", "0"),
                    ("SLURM_ARRAY_TASK_MAX", "8"),
                    ("SLURM_ARRAY_TASK_STEP", "4"),
                    ("SLURM_ARRAY_TASK_COUNT", "3"),
                ]),
                None,
            )
        };
        assert_eq!(stepped("4").unwrap(), Shard { index: 1, count: 3 });
        assert_eq!(stepped("8").unwrap(), Shard { index: 2, count: 3 });
        assert!(stepped("5").unwrap_err().to_string().contains("STEP"));
        let no_count = Shard::from_env(
            &env(&[
                ("SLURM_ARRAY_TASK_ID", "8"),
                ("SLURM_ARRAY_TASK_MIN", "0"),
                ("SLURM_ARRAY_TASK_MAX", "8"),
                ("SLURM_ARRAY_TASK_STEP", "4"),
            ]),
            None,
        );
        assert_eq!(no_count.unwrap(), Shard { index: 2, count: 3 });
        let s = Shard::from_env(&env(&[("JOB_COMPLETION_INDEX", "0")]), Some(3));
        assert_eq!(s.unwrap(), Shard { index: 0, count: 3 });
        let none = Shard::from_env(&env(&[]), Some(3)).unwrap_err().to_string();
        assert!(none.contains("neither SLURM_ARRAY_TASK_ID"), "{none}");
        let k8s = Shard::from_env(&env(&[("JOB_COMPLETION_INDEX", "1")]), None).unwrap_err();
        assert!(k8s.to_string().contains("--shards N"), "{k8s}");
        let bad = Shard::from_env(&env(&[("SLURM_ARRAY_TASK_ID", "x")]), None).unwrap_err();
        assert!(bad.to_string().contains("SLURM_ARRAY_TASK_ID=`x`"), "{bad}");
        assert!(Shard::from_env(&env(&[("JOB_COMPLETION_INDEX", "3")]), Some(3)).is_err());
    }

    #[test]
    fn shard_names_parse() {
        assert_eq!(Shard::parse("1/3").unwrap(), Shard { index: 1, count: 3 });
        for bad in ["3/3", "1", "a/b", "0/0", "-1/2"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }
}
