//! `--shard`: which part of a sweep this process runs. Given as `I/N`, or
//! `auto` / `auto/N`, taken from the job engine that started the process,
//! so one manifest runs every shard: a Kubernetes Indexed Job, a Slurm job
//! array, or GitLab's `parallel:` jobs (docs/sweeps.md has each one).

use std::fmt;
use std::str::FromStr;

/// What `--shard` was given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShardSpec {
    /// Shard `I` of `N` (runs with index % N == I), counted from 0.
    Fixed(usize, usize),
    /// From the job engine's variables; `Some(N)` where the engine gives
    /// no count (Kubernetes) or to check the one it gives.
    Auto(Option<usize>),
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShardError {
    #[error(
        "shard must be I/N with 0 <= I < N (counted from 0: the shards of 3 are 0/3, 1/3, 2/3), \
         or auto, or auto/N; not `{0}`"
    )]
    Syntax(String),
    #[error(
        "--shard auto: no job engine's index in the environment (looked for \
         JOB_COMPLETION_INDEX (Kubernetes Indexed Job), SLURM_ARRAY_TASK_ID (Slurm job array), \
         CI_NODE_INDEX (GitLab parallel jobs)); give --shard I/N"
    )]
    NoEngine,
    #[error("--shard auto: {var}=`{value}` is not {what}")]
    BadVariable {
        var: &'static str,
        value: String,
        what: &'static str,
    },
    #[error(
        "--shard auto: {engine} gives no shard count; give it as --shard auto/N \
         (N = the job's {count_is})"
    )]
    NoCount {
        engine: &'static str,
        count_is: &'static str,
    },
    #[error("--shard auto/{given}: {engine} runs {engine_count} shards ({var}), not {given}")]
    CountMismatch {
        engine: &'static str,
        var: &'static str,
        engine_count: usize,
        given: usize,
    },
    #[error("--shard auto: {engine} gives shard index {index} of {count} ({from}): out of range")]
    OutOfRange {
        engine: &'static str,
        from: String,
        index: usize,
        count: usize,
    },
}

impl FromStr for ShardSpec {
    type Err = ShardError;

    fn from_str(s: &str) -> Result<Self, ShardError> {
        let bad = || ShardError::Syntax(s.to_string());
        let count = |n: &str| match n.parse::<usize>() {
            Ok(n) if n > 0 => Ok(n),
            _ => Err(bad()),
        };
        if s == "auto" {
            return Ok(ShardSpec::Auto(None));
        }
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        if i == "auto" {
            return Ok(ShardSpec::Auto(Some(count(n)?)));
        }
        let (i, n) = (i.parse::<usize>().map_err(|_| bad())?, count(n)?);
        if i >= n {
            return Err(bad());
        }
        Ok(ShardSpec::Fixed(i, n))
    }
}

/// A shard and where it came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
    /// The engine and its variables (`None`: given as I/N).
    pub from: Option<String>,
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "shard {}/{}", self.index, self.count)?;
        match &self.from {
            Some(from) => write!(f, " (from {from})"),
            None => Ok(()),
        }
    }
}

impl ShardSpec {
    /// The shard, from the process's environment for `auto`.
    pub fn resolve(self) -> Result<Shard, ShardError> {
        self.resolve_in(|k| std::env::var(k).ok())
    }

    /// The shard, with `env` for the environment. Engines are tried in a
    /// fixed order (Kubernetes, Slurm, GitLab): the first whose index
    /// variable is set decides.
    pub fn resolve_in(self, env: impl Fn(&str) -> Option<String>) -> Result<Shard, ShardError> {
        let given = match self {
            ShardSpec::Fixed(index, count) => {
                return Ok(Shard {
                    index,
                    count,
                    from: None,
                })
            }
            ShardSpec::Auto(n) => n,
        };
        let num = |var: &'static str, what: &'static str| -> Result<Option<usize>, ShardError> {
            env(var)
                .map(|v| {
                    v.trim()
                        .parse::<usize>()
                        .map_err(|_| ShardError::BadVariable {
                            var,
                            value: v.clone(),
                            what,
                        })
                })
                .transpose()
        };
        let (engine, index, count, from) =
            if let Some(i) = num("JOB_COMPLETION_INDEX", "a shard index (0, 1, ...)")? {
                let n = given.ok_or(ShardError::NoCount {
                    engine: "a Kubernetes Indexed Job",
                    count_is: "`completions`",
                })?;
                (
                    "a Kubernetes Indexed Job",
                    i,
                    n,
                    format!("JOB_COMPLETION_INDEX={i}"),
                )
            } else if let Some(id) = num("SLURM_ARRAY_TASK_ID", "a task id")? {
                // `--array=1-8` or `--array=0-15:2`: the tasks' index from 0.
                let min = num("SLURM_ARRAY_TASK_MIN", "a task id")?.unwrap_or(0);
                let step = num("SLURM_ARRAY_TASK_STEP", "a step")?.unwrap_or(1).max(1);
                let bad = || ShardError::BadVariable {
                    var: "SLURM_ARRAY_TASK_ID",
                    value: id.to_string(),
                    what: "a task of the array (SLURM_ARRAY_TASK_MIN, _STEP)",
                };
                let off = id.checked_sub(min).ok_or_else(bad)?;
                if off % step != 0 {
                    return Err(bad());
                }
                let engine = "a Slurm job array";
                let count = count_of(
                    engine,
                    "SLURM_ARRAY_TASK_COUNT",
                    num("SLURM_ARRAY_TASK_COUNT", "a task count")?,
                    given,
                    "array size",
                )?;
                (
                    engine,
                    off / step,
                    count,
                    format!("SLURM_ARRAY_TASK_ID={id}, SLURM_ARRAY_TASK_COUNT={count}"),
                )
            } else if let Some(i) = num("CI_NODE_INDEX", "a node index (1, 2, ...)")? {
                let engine = "GitLab parallel jobs";
                let count = count_of(
                    engine,
                    "CI_NODE_TOTAL",
                    num("CI_NODE_TOTAL", "a node count")?,
                    given,
                    "`parallel:` count",
                )?;
                // GitLab counts from 1.
                let index = i.checked_sub(1).ok_or(ShardError::BadVariable {
                    var: "CI_NODE_INDEX",
                    value: i.to_string(),
                    what: "a node index (GitLab counts from 1)",
                })?;
                (
                    engine,
                    index,
                    count,
                    format!("CI_NODE_INDEX={i}, CI_NODE_TOTAL={count}"),
                )
            } else {
                return Err(ShardError::NoEngine);
            };
        if count == 0 || index >= count {
            return Err(ShardError::OutOfRange {
                engine,
                from,
                index,
                count,
            });
        }
        Ok(Shard {
            index,
            count,
            from: Some(format!("{engine}, {from}")),
        })
    }
}

/// The shard count: the engine's (`var`), which `auto/N` must match, or
/// `auto/N`'s where the engine's is not set.
fn count_of(
    engine: &'static str,
    var: &'static str,
    engine_count: Option<usize>,
    given: Option<usize>,
    count_is: &'static str,
) -> Result<usize, ShardError> {
    match (engine_count, given) {
        (Some(c), Some(g)) if c != g => Err(ShardError::CountMismatch {
            engine,
            var,
            engine_count: c,
            given: g,
        }),
        (Some(c), _) | (None, Some(c)) => Ok(c),
        (None, None) => Err(ShardError::NoCount { engine, count_is }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resolve(spec: &str, vars: &[(&str, &str)]) -> Result<Shard, ShardError> {
        let spec: ShardSpec = spec.parse()?;
        spec.resolve_in(|k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        })
    }

    fn at(r: Result<Shard, ShardError>) -> (usize, usize) {
        let s = r.unwrap();
        (s.index, s.count)
    }

    #[test]
    fn fixed_shards_count_from_zero() {
        assert_eq!(at(resolve("0/3", &[])), (0, 3));
        assert_eq!(at(resolve("2/3", &[])), (2, 3));
        for bad in [
            "3/3", "1/0", "x/2", "1", "-1/2", "auto/0", "auto/x", "", "/",
        ] {
            let e = resolve(bad, &[]).unwrap_err().to_string();
            assert!(e.contains("counted from 0"), "{bad}: {e}");
        }
        // An engine's variables don't change a shard given outright.
        assert_eq!(at(resolve("1/2", &[("CI_NODE_INDEX", "3")])), (1, 2));
    }

    #[test]
    fn each_engine_gives_its_index_from_zero() {
        let k8s = [("JOB_COMPLETION_INDEX", "3")];
        assert_eq!(at(resolve("auto/4", &k8s)), (3, 4));
        let e = resolve("auto", &k8s).unwrap_err().to_string();
        assert!(e.contains("auto/N") && e.contains("completions"), "{e}");
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", "5"),
            ("SLURM_ARRAY_TASK_COUNT", "6"),
        ];
        assert_eq!(at(resolve("auto", &slurm)), (5, 6));
        assert_eq!(at(resolve("auto/6", &slurm)), (5, 6));
        // --array=1-6 and --array=0-10:2
        let from_one = [
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "6"),
        ];
        assert_eq!(at(resolve("auto", &from_one)), (0, 6));
        let stepped = [
            ("SLURM_ARRAY_TASK_ID", "8"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "6"),
        ];
        assert_eq!(at(resolve("auto", &stepped)), (4, 6));
        let gitlab = [("CI_NODE_INDEX", "1"), ("CI_NODE_TOTAL", "3")];
        assert_eq!(at(resolve("auto", &gitlab)), (0, 3));
        let last = [("CI_NODE_INDEX", "3"), ("CI_NODE_TOTAL", "3")];
        assert_eq!(at(resolve("auto", &last)), (2, 3));
        let s = resolve("auto", &gitlab).unwrap().to_string();
        assert!(s.contains("GitLab") && s.contains("CI_NODE_INDEX=1"), "{s}");
        // Kubernetes first, then Slurm, then GitLab.
        let both = [
            ("JOB_COMPLETION_INDEX", "0"),
            ("CI_NODE_INDEX", "2"),
            ("CI_NODE_TOTAL", "2"),
        ];
        assert_eq!(at(resolve("auto/2", &both)), (0, 2));
    }

    #[test]
    fn wrong_or_missing_variables_are_refused_with_the_reason() {
        let e = |spec: &str, vars: &[(&str, &str)]| resolve(spec, vars).unwrap_err().to_string();
        assert!(e("auto", &[]).contains("JOB_COMPLETION_INDEX"));
        assert!(e("auto/4", &[("JOB_COMPLETION_INDEX", "4")]).contains("out of range"));
        assert!(e("auto/4", &[("JOB_COMPLETION_INDEX", "two")]).contains("`two`"));
        let m = e(
            "auto/4",
            &[
                ("SLURM_ARRAY_TASK_ID", "0"),
                ("SLURM_ARRAY_TASK_COUNT", "6"),
            ],
        );
        assert!(m.contains("6 shards") && m.contains("not 4"), "{m}");
        assert!(e("auto", &[("SLURM_ARRAY_TASK_ID", "0")]).contains("auto/N"));
        assert!(e(
            "auto",
            &[
                ("SLURM_ARRAY_TASK_ID", "3"),
                ("SLURM_ARRAY_TASK_MIN", "0"),
                ("SLURM_ARRAY_TASK_STEP", "2"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
            ]
        )
        .contains("task of the array"));
        assert!(e("auto", &[("CI_NODE_INDEX", "0"), ("CI_NODE_TOTAL", "2")]).contains("from 1"));
        assert!(
            e("auto", &[("CI_NODE_INDEX", "3"), ("CI_NODE_TOTAL", "2")]).contains("out of range")
        );
        assert!(e("auto/3", &[("CI_NODE_INDEX", "1"), ("CI_NODE_TOTAL", "2")]).contains("not 3"));
    }
}
