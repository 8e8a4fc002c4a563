//! How `check`'s work grows with the campaign (issue 23, R7 and R16):
//! parsing a campaign of N controllers (the parser's duplicate-name check)
//! and the memory-budget estimate of a 1,000,000-run campaign (made from a
//! sample, never the plans). Linear means the time per controller stays
//! flat as N doubles.
//!
//! `cargo bench -p sledge-bench --bench check` prints the figures.

use std::time::Instant;

use sledge_judge::campaign::Campaign;

fn controllers(n: usize) -> String {
    let mut t = String::from("name = \"many\"\nsequences = [\"fast-travel\"]\n");
    for i in 0..n {
        t += &format!("[[controller]]\nname = \"c{i}\"\npreset = \"pi\"\n");
    }
    t
}

fn main() {
    println!("controllers   parse s   µs per controller");
    for n in [5_000, 10_000, 20_000, 40_000] {
        let text = controllers(n);
        let t0 = Instant::now();
        let c = Campaign::parse(&text, "many.toml").expect("valid");
        let s = t0.elapsed().as_secs_f64();
        assert_eq!(c.controllers.len(), n);
        let t1 = Instant::now();
        let e = sledge_bench::budget::estimate(&c);
        let est = t1.elapsed().as_secs_f64();
        println!(
            "{n:>11}   {s:>7.3}   {:>17.1}   (budget estimate {est:.4} s, {} runs)",
            s * 1e6 / n as f64,
            e.runs
        );
    }
    let mut big = String::from(
        "name = \"big\"\nrepetitions = 10000\nsequences = [\"fast-travel\"]\n\
         [[controller]]\npreset = \"pi\"\n",
    );
    for v in 0..100 {
        big += &format!("[[variant]]\nname = \"v{v}\"\nr_a = 1.01\nk_t = 0.99\nsupply = 1.02\n");
    }
    let c = Campaign::parse(&big, "big.toml").expect("valid");
    let t0 = Instant::now();
    let e = sledge_bench::budget::estimate(&c);
    println!(
        "1,000,000-run campaign: estimate {} MiB in {:.4} s (from {} sampled plans)",
        e.bytes() >> 20,
        t0.elapsed().as_secs_f64(),
        sledge_bench::budget::sample_plans(&c).len()
    );
}
