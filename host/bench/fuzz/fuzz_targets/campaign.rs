//! Arbitrary text as a campaign file: `parse` never panics, a campaign it
//! accepts expands to exactly `run_count()` plans, within the limit.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sledge_judge::campaign::{Campaign, MAX_RUNS};

fuzz_target!(|text: &str| {
    if let Ok(c) = Campaign::parse(text, "fuzz.toml") {
        let n = c.run_count();
        assert!(n <= MAX_RUNS);
        let _ = c.summary();
        // Expanding is linear in the count; keep each input quick.
        if n <= 2_000 {
            assert_eq!(c.plans().len() as u64, n);
        }
    }
});
