//! Arbitrary bytes as one daemon request line: the parser never panics, and
//! every plan a `run` request carries can be judged (on no data) without a
//! panic: the daemon hands such plans straight to the runner and evaluator.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sledge_bench::daemon::{parse_request, Request};
use sledge_judge::eval::{evaluate, RunData};

fuzz_target!(|data: &[u8]| {
    if let Ok(line) = parse_request(data) {
        if let Request::Run { plans, .. } = line.request {
            for plan in plans.iter().take(16) {
                let _ = evaluate(plan, &RunData::default(), &plan.limits);
            }
        }
    }
});
