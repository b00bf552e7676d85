//! Monte Carlo runs past one machine: a run's jobs split into shards for a scheduler's job
//! array, each shard's partial result, and the merge that gives back the unsharded record.

use super::run::{RunDescription, execute, results};
use super::{ExperimentError, Instance, Result, Results};
use direx_core::{Observer, SeriesResult};
use serde::{Deserialize, Serialize};

/// The version of the [`Partial`] record.
pub const PARTIAL_SCHEMA: u32 = 1;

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
    /// A part whose jobs are not its shard's.
    #[error("{part}: its jobs are not those of shard {shard} of {total} jobs")]
    Jobs {
        /// The part.
        part: String,
        /// Its shard.
        shard: Shard,
        /// The run's jobs.
        total: usize,
    },
    /// Shards no part holds.
    #[error("shards missing: {} (of {count})", missing.join(", "))]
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
    /// start at 0), or a Kubernetes Indexed Job's `JOB_COMPLETION_INDEX` with the count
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
            let index = id
                .checked_sub(first)
                .ok_or_else(|| shard_error(ShardError::BelowMin { id, min: first }))?;
            let count = match (shards, number("SLURM_ARRAY_TASK_COUNT")?, max) {
                (Some(n), _, _) | (None, Some(n), _) => n,
                (None, None, Some(max)) => max + 1 - first.min(max + 1),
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
    Ok(Partial {
        schema: PARTIAL_SCHEMA,
        hash: description.hash(),
        description: description.clone(),
        shard,
        jobs,
        series,
        threads,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// The results record of the run the `parts` belong to, equal to the unsharded run's in
/// every cost, bit for bit; `threads` is the most any part used and `wall_s` the parts'
/// sum. `names` label the parts in errors (e.g. their files).
///
/// Errors, each naming what is wrong: no parts; a part of another schema, or whose
/// description does not match its hash; parts of different runs (by hash) or split
/// differently; a shard given twice; shards missing; a part whose jobs are not its slice.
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
                hash: p.hash.clone(),
            }));
        }
        if p.hash != first.hash {
            return Err(shard_error(ShardError::OtherRun {
                part: name(k),
                first: name(0),
                hash: p.hash.clone(),
                first_hash: first.hash.clone(),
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
    let count = first.shard.count;
    let description = &first.description;
    let total = description.jobs()?;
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
        if p.jobs != p.shard.jobs(total) || p.series.len() != p.jobs.len() {
            return Err(shard_error(ShardError::Jobs {
                part: name(k),
                shard: p.shard,
                total,
            }));
        }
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
