//! Arbitrary bytes as a plan and the data of a run (postcard, as compact as
//! the fuzzer's input): the evaluator, which replay runs on whatever a
//! recording holds, never panics and gives a verdict for every run.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sledge_judge::eval::{evaluate, RunData};
use sledge_judge::plan::RunPlan;

fuzz_target!(|data: &[u8]| {
    if let Ok((plan, run)) = postcard::from_bytes::<(RunPlan, RunData)>(data) {
        let result = evaluate(&plan, &run, &plan.limits);
        let _ = result.verdict;
    }
});
