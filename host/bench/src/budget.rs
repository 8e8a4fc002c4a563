//! Memory bounded by a budget, not by the campaign (R7): a campaign within
//! the run limit (1,000,000) could still need gigabytes once its plans are
//! expanded (100 variants × 18 plant keys × 10,000 repetitions: 1.86 GB,
//! then an abort under `ulimit -v`). Before anything expands a campaign,
//! its plans' memory is estimated from a small sample of them, and a
//! campaign over the budget is refused (exit 2) with the figures.

use sledge_judge::campaign::{Campaign, Variant};
use sledge_judge::plan::RunPlan;

/// Default budget for a campaign's expanded plans, bytes.
pub const PLAN_BUDGET_BYTES: u64 = 512 << 20;

/// Environment variable overriding [`PLAN_BUDGET_BYTES`], in MiB.
pub const BUDGET_ENV: &str = "SLEDGE_MEMORY_BUDGET_MB";

/// Variants the sample takes (they are alike; the sample stays small).
const SAMPLE_VARIANTS: usize = 16;

#[derive(Debug, thiserror::Error)]
pub enum BudgetError {
    #[error(
        "campaign `{name}` expands to {runs} runs of about {per_run} bytes each in memory \
         ({need_mib} MiB), more than the budget of {budget_mib} MiB ({BUDGET_ENV} sets it): \
         split it (fewer repetitions, variants or controllers per file)"
    )]
    OverBudget {
        name: String,
        runs: u64,
        per_run: u64,
        need_mib: u64,
        budget_mib: u64,
    },
}

/// The budget in bytes: `$SLEDGE_MEMORY_BUDGET_MB`, else the default.
pub fn budget_bytes() -> u64 {
    std::env::var(BUDGET_ENV)
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
        .filter(|&mb| mb > 0)
        .map(|mb| mb.saturating_mul(1 << 20))
        .unwrap_or(PLAN_BUDGET_BYTES)
}

/// What a campaign's expansion costs, from a sample of its plans (one
/// controller, one repetition, a few variants or one sweep point): never
/// more than a few hundred plans are made.
#[derive(Debug, Clone)]
pub struct Estimate {
    pub runs: u64,
    /// Bytes of the largest sampled plan (its JSON form, about its size
    /// in memory: 1.05 GB measured for 1,000,000 plans of ~1 KB).
    pub per_run: u64,
    /// Some run needs the virtual device (plant settings, simulated glass).
    pub requires_virtual: bool,
}

impl Estimate {
    pub fn bytes(&self) -> u64 {
        self.runs.saturating_mul(self.per_run)
    }
}

/// A few of `c`'s plans: linear in the file (never the product).
pub fn sample_plans(c: &Campaign) -> Vec<RunPlan> {
    let mut s = c.clone();
    s.controllers.truncate(1);
    s.repetitions = 1;
    if let Some(sweep) = &c.sweep {
        // The last point's name is the longest.
        let last = sweep.points().saturating_sub(1);
        let width = last.to_string().len();
        s.sweep = None;
        s.variants = vec![Variant {
            name: format!("p{last:0width$}"),
            overrides: sweep.point(last),
        }];
    } else {
        s.variants.truncate(SAMPLE_VARIANTS);
    }
    s.plans()
}

/// Estimates `c`'s expansion without expanding it.
pub fn estimate(c: &Campaign) -> Estimate {
    let sample = sample_plans(c);
    let per_run = sample
        .iter()
        .map(|p| serde_json::to_vec(p).map(|v| v.len() as u64).unwrap_or(4096))
        .max()
        .unwrap_or(0)
        // Controller names differ in length; the longest counts.
        + c.controllers.iter().map(|k| k.name.len() as u64).max().unwrap_or(0);
    Estimate {
        runs: c.run_count(),
        per_run,
        requires_virtual: c.sweep.is_some()
            || c.variants.iter().any(|v| !v.overrides.is_empty())
            || sample.iter().any(|p| p.requires_virtual),
    }
}

/// `Ok` with the estimate when `c`'s plans fit the budget.
pub fn check(c: &Campaign) -> Result<Estimate, BudgetError> {
    within(c, estimate(c))
}

/// `Ok` when a sweep of `c` fits the budget: it makes its plans run by
/// run but holds every run's result, `result_per_run` bytes each
/// (`sweep::result_bytes_per_run`), not the plans.
pub fn check_sweep(c: &Campaign, result_per_run: u64) -> Result<Estimate, BudgetError> {
    let e = Estimate {
        per_run: result_per_run,
        ..estimate(c)
    };
    within(c, e)
}

fn within(c: &Campaign, e: Estimate) -> Result<Estimate, BudgetError> {
    let budget = budget_bytes();
    if e.bytes() > budget {
        return Err(BudgetError::OverBudget {
            name: c.name.clone(),
            runs: e.runs,
            per_run: e.per_run,
            need_mib: e.bytes().div_ceil(1 << 20),
            budget_mib: budget >> 20,
        });
    }
    Ok(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn campaign(variants: usize, repetitions: u32) -> Campaign {
        let mut t = format!(
            "name = \"b\"\nrepetitions = {repetitions}\nsequences = [\"fast-travel\"]\n\
             [[controller]]\npreset = \"pi\"\n"
        );
        for v in 0..variants {
            t += &format!("[[variant]]\nname = \"v{v}\"\nr_a = 1.01\nk_t = 0.99\nsupply = 1.02\n");
        }
        Campaign::parse(&t, "b.toml").unwrap()
    }

    #[test]
    fn the_estimate_is_close_to_the_plans_and_made_from_a_sample() {
        let c = campaign(40, 5);
        let e = estimate(&c);
        let plans = c.plans();
        assert_eq!(e.runs, plans.len() as u64);
        let real: u64 = plans
            .iter()
            .map(|p| serde_json::to_vec(p).unwrap().len() as u64)
            .sum();
        assert!(e.bytes() >= real, "{} < {real}", e.bytes());
        assert!(e.bytes() < real * 2, "{} vs {real}", e.bytes());
        // The sample: one controller, one repetition, 16 variants.
        assert_eq!(sample_plans(&c).len(), SAMPLE_VARIANTS);
        assert!(e.requires_virtual);
    }

    #[test]
    fn a_campaign_over_the_budget_is_refused_before_expanding() {
        // 100 variants × 10,000 repetitions: within the run limit, ~1 GB.
        let c = campaign(100, 10_000);
        let err = check(&c).unwrap_err().to_string();
        assert!(err.contains("1000000 runs") && err.contains("MiB"), "{err}");
        assert!(check(&campaign(3, 2)).is_ok());
    }
}
