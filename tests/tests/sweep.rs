//! `sledge-bench sweep` through the real binary: the shipped example (a
//! small shard of it), every output, the worst-run MCAPs replayed, a
//! reproduce command rerun over the PTY, and bad input.

use std::path::Path;

use sledge_e2e::{bin, sledge};

fn example() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../campaigns/sweep-mass-friction.toml")
        .display()
        .to_string()
}

#[test]
fn the_shipped_sweep_writes_every_output_and_its_runs_reproduce_over_the_pty() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let file = example();
    // Shard 98 of 100: point p49 (vertical with slot 6 up, mass and
    // friction +30 %), repetition 1, for every controller and sequence: 6 runs.
    let out = sledge(&[
        "sweep",
        &file,
        "--shard",
        "98/100",
        "--json",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(out.code == 0 || out.code == 1, "{}", out.stderr);
    let json = out.json();
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 6, "{}", out.stderr);
    assert!(runs
        .iter()
        .all(|r| r["index"].as_u64().unwrap() % 100 == 98));
    assert!(runs.iter().all(|r| r["plant"]["layout_angle_deg"] == 90.0
        && r["plant"]["m_total"] == 1.3
        && r["plant"]["f_coulomb"] == 1.3));
    // Fast travel upwards is beyond a 14 V supply at 90°: the bound is
    // reported for every controller; a run is infeasible unless it also
    // missed something the physics allows (e.g. arriving too fast 6 -> 1).
    let fast: Vec<_> = runs.iter().filter(|r| r["mode"] == "fast").collect();
    assert_eq!(fast.len(), 3);
    for r in &fast {
        assert!(
            r["outcome"] == "infeasible" || r["outcome"] == "fail",
            "{r}"
        );
        assert!(r["bounds"].to_string().contains("1->6"), "{r}");
    }
    assert!(fast.iter().any(|r| r["outcome"] == "infeasible"));
    let t = &json["throughput"];
    assert!(t["real_time_factor_wall"].as_f64().unwrap() > 1.0);
    assert!(t["cpu_s"].as_f64().unwrap() > 0.0);
    assert!(out.stderr.contains("× real time"), "{}", out.stderr);

    // The per-run table: one header, one row per run, the outcome column.
    let csv = std::fs::read_to_string(out_dir.join("runs.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "index",
        "seed",
        "m_total",
        "f_coulomb",
        "layout_angle_deg",
        "outcome",
        "reproduce",
    ] {
        assert!(header.contains(&col), "{header:?}");
    }
    assert_eq!(lines.count(), 6);
    assert!(csv.contains(",infeasible,"));
    let heat = std::fs::read_to_string(out_dir.join("heatmap.svg")).unwrap();
    assert!(heat.starts_with("<svg") && heat.trim_end().ends_with("</svg>"));
    assert!(heat.contains("infeasible"));
    let spread = std::fs::read_to_string(out_dir.join("spread.svg")).unwrap();
    assert!(spread.contains("class=\"run "));
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("sweep.json")).unwrap())
            .unwrap();
    assert_eq!(saved["runs"].as_array().unwrap().len(), 6);

    // The worst runs (3, from the file) as MCAP: each replays to the
    // verdict the sweep's evaluator gave.
    let worst: Vec<_> = std::fs::read_dir(out_dir.join("worst"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(worst.len(), 3, "{worst:?}");
    for f in &worst {
        let replay = sledge(&["replay", f.to_str().unwrap(), "--json"]);
        let r = &replay.json()["runs"][0];
        let name = r["run_name"].as_str().unwrap();
        let swept = runs.iter().find(|x| x["run_name"] == name).unwrap();
        assert_eq!(r["verdict"], swept["verdict"], "{name}: {}", replay.stderr);
        assert_eq!(r["measurements"], swept["measurements"], "{name}");
    }

    // A reproduce command over the PTY gives the same verdict.
    let fail = runs.iter().find(|r| r["mode"] == "fast").unwrap();
    let cmd = fail["reproduce"].as_str().unwrap();
    let args: Vec<&str> = cmd.split_whitespace().skip(1).collect();
    assert_eq!(args[..2], ["run", "--campaign"]);
    let rec = dir.path().join("rec");
    let mut full: Vec<&str> = args.clone();
    full.extend(["--json", "--out", rec.to_str().unwrap()]);
    let again = sledge(&full);
    let r = &again.json()["runs"][0];
    assert_eq!(r["run_name"], fail["run_name"]);
    assert_eq!(r["verdict"], fail["verdict"], "{}", again.stderr);
    assert_eq!(r["plant_seed"], fail["seed"]);
    let _ = bin();
}

#[test]
fn bad_sweep_input_is_refused_with_a_reason() {
    let dir = tempfile::tempdir().unwrap();
    let bad = sledge(&["sweep", &example(), "--shard", "3/2"]);
    assert_eq!(bad.code, 2);
    assert!(bad.stderr.contains("0 <= I < N"), "{}", bad.stderr);
    let bad = sledge(&["sweep", "/nonexistent/sweep.toml"]);
    assert_eq!(bad.code, 2);
    assert!(bad.stderr.contains("cannot read"), "{}", bad.stderr);
    let file = dir.path().join("bad.toml");
    std::fs::write(
        &file,
        "name = \"b\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi\"\n[sweep]\nsamples = 2\n[sweep.random]\nmass = { uniform = [0.7, 1.3] }\n",
    )
    .unwrap();
    let bad = sledge(&["sweep", file.to_str().unwrap()]);
    assert_eq!(bad.code, 2);
    assert!(
        bad.stderr.contains("bad.toml:5:") && bad.stderr.contains("unknown plant parameter `mass`"),
        "{}",
        bad.stderr
    );
    // Hostile output: a full stdout is reported (exit 2), not a panic.
    let file = dir.path().join("one.toml");
    std::fs::write(
        &file,
        "name = \"one\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi\"\n[sweep]\nworst = 0\n[sweep.grid]\nm_total = [1.0]\n",
    )
    .unwrap();
    let full = std::process::Command::new(sledge_e2e::bin())
        .args(["sweep", file.to_str().unwrap(), "--json", "--out"])
        .arg(dir.path().join("out-full"))
        .stdout(std::fs::File::create("/dev/full").unwrap())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&full.stderr);
    assert_eq!(full.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("No space left on device") && !stderr.contains("panicked"),
        "{stderr}"
    );
    let bad = sledge(&["run", "--campaign", &example(), "--only", "no-such-run"]);
    assert_eq!(bad.code, 2);
    assert!(
        bad.stderr.contains("no run named `no-such-run`"),
        "{}",
        bad.stderr
    );
}
