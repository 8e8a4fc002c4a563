//! `sledge-bench sweep` through the real binary: the shipped example (a
//! small shard of it), every output, the worst-run MCAPs replayed, a
//! reproduce command rerun over the PTY, and bad input.

use std::path::Path;

use sledge_e2e::{bin, sledge, sledge_env};

fn example() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../campaigns/sweep-mass-friction.toml")
        .display()
        .to_string()
}

/// The `<text>` contents of an SVG that are numbers (tick labels).
pub fn numeric_labels(svg: &str) -> Vec<f64> {
    svg.split("</text>")
        .filter_map(|chunk| chunk.rsplit_once('>'))
        .filter_map(|(_, text)| text.trim().parse::<f64>().ok())
        .collect()
}

/// `sweep FILE --shard SHARD --json --out OUT_DIR`, which must finish with
/// a verdict (exit 0 or 1), and its JSON.
fn shard_json(file: &str, shard: &str, out_dir: &Path) -> (sledge_e2e::Output, serde_json::Value) {
    let out = sledge(&[
        "sweep",
        file,
        "--shard",
        shard,
        "--json",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(out.code == 0 || out.code == 1, "{}", out.stderr);
    let json = out.json();
    (out, json)
}

/// Every measurement the sweep made, as the PTY run made it: the lock
/// steps hand the commands to the core at the same ticks, so the runs are
/// the same tick for tick (the PTY run also judges the plant's truth).
fn assert_same_measurements(sweep: &serde_json::Value, pty: &serde_json::Value) {
    let name = sweep["run_name"].as_str().unwrap_or("?");
    let swept = sweep["measurements"].as_array().unwrap();
    assert!(!swept.is_empty(), "{name}");
    let over_pty = pty["measurements"].as_array().unwrap();
    for m in swept {
        let p = over_pty
            .iter()
            .find(|p| p["name"] == m["name"])
            .unwrap_or_else(|| panic!("{name}: {} not measured over the PTY", m["name"]));
        assert_eq!(p, m, "{name}");
    }
}

#[test]
fn the_shipped_sweep_writes_every_output_and_its_runs_reproduce_over_the_pty() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let file = example();
    // Shard 92 of 100: point p46 (vertical with slot 6 up, mass -15 %,
    // friction +30 %), repetition 1, for every controller and sequence: 6 runs.
    let (out, json) = shard_json(&file, "92/100", &out_dir);
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 6, "{}", out.stderr);
    assert!(runs
        .iter()
        .all(|r| r["index"].as_u64().unwrap() % 100 == 92));
    assert!(runs.iter().all(|r| r["plant"]["layout_angle_deg"] == 90.0
        && r["plant"]["m_total"] == 0.85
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
    // Numeric axes with units, each group's own travel-time limit.
    assert!(numeric_labels(&spread).len() >= 8, "{spread}");
    assert!(
        spread.contains("\ntravel time [s]\n</text>")
            && spread.contains("\noscillation [%]\n</text>")
    );
    assert!(spread.contains("\nlimit "), "{spread}");
    assert!(numeric_labels(&heat).len() >= 4, "{heat}");
    assert!(heat.contains("\npass rate of feasible runs [%]\n</text>"));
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

    // A reproduce command over the PTY gives the same verdict and the
    // same measurements.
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
    assert_same_measurements(fail, r);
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

/// A small sweep: 4 runs, two of them infeasible (9 V), in a second or two.
fn small_sweep(dir: &Path, seed: u32) -> String {
    let file = dir.join(format!("small-{seed}.toml"));
    std::fs::write(
        &file,
        format!(
            "name = \"small\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi-anti-windup\"\n\
             [sweep]\nseed = {seed}\nworst = 2\n[sweep.grid]\nsupply_v = [9, 14]\nm_total = [0.9, 1.1]\n\
             [sweep.random]\nf_coulomb = {{ uniform = [0.8, 1.2] }}\n"
        ),
    )
    .unwrap();
    file.display().to_string()
}

fn files(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn json_without_run_figures(path: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    for k in ["throughput", "shard", "merged_shards"] {
        v.as_object_mut().unwrap().remove(k);
    }
    v
}

#[test]
fn shards_merge_into_exactly_the_whole_sweep() {
    let dir = tempfile::tempdir().unwrap();
    // Seed 18: two passes, a fail (9 V, heavier: slower than the bound
    // allows) and an infeasible run, so the merge has every outcome to keep.
    let file = small_sweep(dir.path(), 18);
    let at = |name: &str| dir.path().join(name).display().to_string();
    let whole = sledge(&["sweep", &file, "--out", &at("whole")]);
    assert_eq!(whole.code, 1, "a fail among the runs: {}", whole.stderr);
    for k in 0..3 {
        let shard = format!("{k}/3");
        let o = sledge(&[
            "sweep",
            &file,
            "--shard",
            &shard,
            "--out",
            &at(&format!("s{k}")),
        ]);
        assert!(o.code <= 1, "{}", o.stderr);
    }
    // Given as folders and as a sweep.json, in any order.
    let s2 = at("s2/sweep.json");
    let merged = sledge(&[
        "sweep",
        &file,
        "--merge",
        &at("s1"),
        &s2,
        &at("s0"),
        "--out",
        &at("merged"),
    ]);
    assert_eq!(merged.code, whole.code, "{}", merged.stderr);
    assert!(
        merged.stderr.contains("merged from 3 shards"),
        "{}",
        merged.stderr
    );
    let strip = |t: &str| {
        t.lines()
            .filter(|l| !l.contains("× real time"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&merged.stdout), strip(&whole.stdout), "the table");
    for f in ["runs.csv", "heatmap.svg", "spread.svg"] {
        assert_eq!(
            std::fs::read(dir.path().join("merged").join(f)).unwrap(),
            std::fs::read(dir.path().join("whole").join(f)).unwrap(),
            "{f}"
        );
    }
    assert_eq!(
        json_without_run_figures(&dir.path().join("merged/sweep.json")),
        json_without_run_figures(&dir.path().join("whole/sweep.json"))
    );
    // The worst runs are recorded again: the same runs, each replays to its verdict.
    let worst = files(&dir.path().join("merged/worst"));
    assert_eq!(worst.len(), 2, "{worst:?}");
    // TIME-RUN.mcap: the same runs, recorded at another time.
    let stem = |n: &str| n.split_once('-').map(|(_, run)| run.to_string()).unwrap();
    assert_eq!(
        worst.iter().map(|n| stem(n)).collect::<Vec<_>>(),
        files(&dir.path().join("whole/worst"))
            .iter()
            .map(|n| stem(n))
            .collect::<Vec<_>>()
    );

    // Hostile sets: a shard missing, one twice, a shard of another file, junk.
    let before = files(&dir.path().join("merged"));
    let bad = sledge(&[
        "sweep",
        &file,
        "--merge",
        &at("s0"),
        &at("s1"),
        "--out",
        &at("merged"),
    ]);
    assert_eq!(bad.code, 2);
    assert!(
        bad.stderr.contains("runs are in no shard given"),
        "{}",
        bad.stderr
    );
    let bad = sledge(&[
        "sweep",
        &file,
        "--merge",
        &at("s0"),
        &at("s1"),
        &at("s2"),
        &at("s1"),
    ]);
    assert_eq!(bad.code, 2);
    assert!(bad.stderr.contains("is in both"), "{}", bad.stderr);
    let other = small_sweep(dir.path(), 12);
    let bad = sledge(&["sweep", &other, "--merge", &at("s0"), &at("s1"), &at("s2")]);
    assert_eq!(bad.code, 2);
    assert!(
        bad.stderr.contains("swept from other runs"),
        "{}",
        bad.stderr
    );
    std::fs::write(dir.path().join("junk.json"), "{\"runs\": [1, 2]}").unwrap();
    let bad = sledge(&["sweep", &file, "--merge", &at("junk.json")]);
    assert_eq!(bad.code, 2);
    assert!(
        bad.stderr.contains("is not a sweep's sweep.json"),
        "{}",
        bad.stderr
    );
    let bad = sledge(&["sweep", &file, "--merge", &at("nope")]);
    assert_eq!(bad.code, 2);
    assert!(bad.stderr.contains("cannot read"), "{}", bad.stderr);
    assert_eq!(
        files(&dir.path().join("merged")),
        before,
        "a refused merge writes nothing"
    );
}

#[test]
fn a_sweep_that_cannot_write_leaves_the_folder_as_it_was() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let first = small_sweep(dir.path(), 21);
    let o = sledge(&["sweep", &first, "--out", out.to_str().unwrap()]);
    assert!(o.code <= 1, "{}", o.stderr);
    let snapshot = |d: &Path| -> Vec<(String, Vec<u8>)> {
        let mut all = Vec::new();
        for name in files(d) {
            let p = d.join(&name);
            if p.is_dir() {
                for n in files(&p) {
                    all.push((format!("{name}/{n}"), std::fs::read(p.join(&n)).unwrap()));
                }
            } else {
                all.push((name, std::fs::read(p).unwrap()));
            }
        }
        all
    };
    let before = snapshot(&out);
    // Another sweep into the same folder on a "full disk": 16 KiB per file
    // is enough for runs.csv, not for the worst runs' MCAPs.
    let second = small_sweep(dir.path(), 22);
    let mut c = std::process::Command::new(bin());
    c.args(["sweep", &second, "--out", out.to_str().unwrap()]);
    sledge_e2e::full_disk_at(&mut c, 16 * 1024);
    let o = c.output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("nothing of this sweep was written") && !stderr.contains("panicked"),
        "{stderr}"
    );
    // No data lost: the result still reached stdout.
    assert!(String::from_utf8_lossy(&o.stdout).contains("pass rate"));
    assert_eq!(
        snapshot(&out),
        before,
        "the first sweep's outputs are intact"
    );

    // Two sweeps into one folder at once: the folder ends up with one
    // sweep's files, never a mix.
    let a = std::process::Command::new(bin())
        .args(["sweep", &first, "--out", out.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let b = std::process::Command::new(bin())
        .args(["sweep", &second, "--out", out.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    for mut p in [a, b] {
        assert!(p.wait().unwrap().code().unwrap() <= 1);
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    let seeds: Vec<String> = json["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["seed"].to_string())
        .collect();
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let col = csv
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|h| h == "seed")
        .unwrap();
    let csv_seeds: Vec<String> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap().to_string())
        .collect();
    assert_eq!(seeds, csv_seeds, "runs.csv and sweep.json of one sweep");
    assert_eq!(files(&out.join("worst")).len(), 2);
    assert!(!files(&out).iter().any(|n| n.starts_with(".sweep-staging")));
}

/// Sweeps integrate exactly by default, and their plans say so: the
/// reproduce command over the PTY (a fresh virtual device from power-up)
/// gives each run's verdict, here on plants near the limits where the
/// fixed-step integrator gives a different verdict (so the PTY device must
/// have used the exact one).
#[test]
fn reproduce_commands_use_the_sweeps_exact_integrator() {
    let dir = tempfile::tempdir().unwrap();
    let sweep_file = |integrator: &str| {
        let file = dir.path().join(format!("near{integrator}.toml"));
        std::fs::write(
            &file,
            format!(
                "name = \"near\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi-anti-windup\"\n\
                 {integrator}[sweep]\nseed = 11\nsamples = 80\n[sweep.random]\n\
                 m_total = {{ uniform = [0.7, 1.3] }}\nf_coulomb = {{ uniform = [0.7, 1.3] }}\n"
            ),
        )
        .unwrap();
        file.display().to_string()
    };
    // Points 10, 32, 54, 76 of 80 random plants (mass, friction ±30 %).
    let out_dir = dir.path().join("out");
    let shard = |file: &str| {
        shard_json(file, "10/22", &out_dir).1["runs"]
            .as_array()
            .unwrap()
            .clone()
    };
    let file = sweep_file("");
    let exact = shard(&file);
    let fixed = shard(&sweep_file("[plant]\nintegrator_kind = 0\n"));
    assert_eq!(exact.len(), 4);
    assert!(exact.iter().all(|r| r["plant"]["integrator_kind"] == 1.0));
    assert!(fixed.iter().all(|r| r["plant"]["integrator_kind"] == 0.0));
    // The integrators give different measurements on every plant (a
    // verdict may agree), so a reproduced run equal to the sweep's, value
    // for value, proves its command carried the sweep's integrator.
    let differ = exact
        .iter()
        .zip(&fixed)
        .filter(|(e, f)| e["measurements"] != f["measurements"])
        .count();
    assert_eq!(differ, exact.len(), "the integrators agree on a plant");
    for r in &exact {
        let cmd = r["reproduce"].as_str().unwrap();
        let mut args: Vec<&str> = cmd.split_whitespace().skip(1).collect();
        assert_eq!(args[..3], ["run", "--campaign", file.as_str()]);
        let rec = dir.path().join("rec");
        args.extend(["--json", "--out", rec.to_str().unwrap()]);
        let again = sledge(&args);
        let p = &again.json()["runs"][0];
        assert_eq!(p["run_name"], r["run_name"]);
        assert_eq!(p["plant_seed"], r["seed"]);
        assert_eq!(p["plant"]["integrator_kind"], 1.0);
        assert_eq!(
            p["verdict"], r["verdict"],
            "{}: {}",
            r["run_name"], again.stderr
        );
        assert_same_measurements(r, p);
    }
}

/// `--shard auto` under each job engine's own variables (Kubernetes,
/// Slurm from 1, GitLab from 1): the shards merge into exactly the
/// unsplit sweep; a missing engine or a wrong count is refused.
#[test]
fn shards_from_each_job_engine_merge_into_the_whole_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let file = small_sweep(dir.path(), 18);
    let at = |name: &str| dir.path().join(name).display().to_string();
    let whole = sledge(&["sweep", &file, "--out", &at("whole"), "--worst", "0"]);
    assert!(whole.code <= 1, "{}", whole.stderr);
    // Only the engine under test: the test's own environment may be a CI job.
    const ENGINE_VARS: [&str; 7] = [
        "JOB_COMPLETION_INDEX",
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_STEP",
        "CI_NODE_INDEX",
        "CI_NODE_TOTAL",
    ];
    let shard = |spec: &str, vars: &[(&str, String)], out: &str| {
        let mut c = std::process::Command::new(bin());
        c.args([
            "sweep", &file, "--shard", spec, "--worst", "0", "--out", out,
        ])
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/e2e.sock");
        for v in ENGINE_VARS {
            c.env_remove(v);
        }
        c.envs(vars.iter().map(|(k, v)| (*k, v.as_str())));
        let o = c.output().unwrap();
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    type Vars = Vec<(&'static str, String)>;
    /// Name, `--shard`, shards, each shard's variables, the index variable.
    type Engine = (
        &'static str,
        &'static str,
        usize,
        Box<dyn Fn(usize) -> Vars>,
        &'static str,
    );
    let engines: [Engine; 3] = [
        (
            "kubernetes",
            "auto/2",
            2,
            Box::new(|k| vec![("JOB_COMPLETION_INDEX", k.to_string())]),
            "JOB_COMPLETION_INDEX",
        ),
        (
            "slurm",
            "auto",
            3,
            // --array=1-3
            Box::new(|k| {
                vec![
                    ("SLURM_ARRAY_TASK_ID", (k + 1).to_string()),
                    ("SLURM_ARRAY_TASK_MIN", "1".into()),
                    ("SLURM_ARRAY_TASK_COUNT", "3".into()),
                ]
            }),
            "SLURM_ARRAY_TASK_ID",
        ),
        (
            "gitlab",
            "auto",
            4,
            Box::new(|k| {
                vec![
                    ("CI_NODE_INDEX", (k + 1).to_string()),
                    ("CI_NODE_TOTAL", "4".into()),
                ]
            }),
            "CI_NODE_INDEX",
        ),
    ];
    for (engine, spec, n, vars, var) in &engines {
        let mut parts = Vec::new();
        for k in 0..*n {
            let out = at(&format!("{engine}-{k}"));
            let (code, stderr) = shard(spec, &vars(k), &out);
            assert!(code <= 1, "{engine} {k}: {stderr}");
            assert!(
                stderr.contains(&format!("shard {k}/{n}")) && stderr.contains(var),
                "{engine} {k}: {stderr}"
            );
            let json: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(format!("{out}/sweep.json")).unwrap(),
            )
            .unwrap();
            assert_eq!(json["shard"]["index"], k as u64, "{engine}");
            parts.push(out);
        }
        let mut args = vec!["sweep", file.as_str(), "--worst", "0", "--out"];
        let merged_dir = at(&format!("{engine}-merged"));
        args.push(&merged_dir);
        args.push("--merge");
        args.extend(parts.iter().map(String::as_str));
        let merged = sledge(&args);
        assert_eq!(merged.code, whole.code, "{engine}: {}", merged.stderr);
        assert_eq!(
            std::fs::read(format!("{merged_dir}/runs.csv")).unwrap(),
            std::fs::read(dir.path().join("whole/runs.csv")).unwrap(),
            "{engine}"
        );
        assert_eq!(
            json_without_run_figures(Path::new(&format!("{merged_dir}/sweep.json"))),
            json_without_run_figures(&dir.path().join("whole/sweep.json")),
            "{engine}"
        );
    }
    // No engine, a count that is not the engine's, an index past the end.
    let (code, stderr) = shard("auto", &[], &at("none"));
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("JOB_COMPLETION_INDEX") && stderr.contains("--shard I/N"),
        "{stderr}"
    );
    let (code, stderr) = shard(
        "auto/3",
        &[
            ("SLURM_ARRAY_TASK_ID", "0".into()),
            ("SLURM_ARRAY_TASK_COUNT", "2".into()),
        ],
        &at("mismatch"),
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("not 3"), "{stderr}");
    let (code, stderr) = shard(
        "auto/2",
        &[("JOB_COMPLETION_INDEX", "2".into())],
        &at("past"),
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("out of range"), "{stderr}");
    for d in ["none", "mismatch", "past"] {
        assert!(
            !dir.path().join(d).exists(),
            "nothing written for a refused shard"
        );
    }
    // `sledge_env` sets variables on top: an engine's variables don't change I/N.
    let fixed = sledge_env(
        &[
            "sweep",
            &file,
            "--shard",
            "1/2",
            "--worst",
            "0",
            "--out",
            &at("fixed"),
            "--json",
        ],
        &[("CI_NODE_INDEX", "1"), ("CI_NODE_TOTAL", "2")],
    );
    assert!(fixed.code <= 1, "{}", fixed.stderr);
    assert_eq!(fixed.json()["shard"]["index"], 1);
}

/// The shipped job manifests agree with themselves and with the bench:
/// the Indexed Job's count is its `completions`, the campaign they name
/// exists, the Slurm script is valid shell, and each uses `--shard auto`.
#[test]
fn the_shipped_cluster_manifests_are_consistent() {
    let root = sledge_e2e::repo_root();
    let read = |f: &str| std::fs::read_to_string(root.join("docs/cluster").join(f)).unwrap();
    let value = |text: &str, key: &str| -> String {
        let at = text.find(key).unwrap_or_else(|| panic!("no `{key}`"));
        text[at + key.len()..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || "-_./".contains(*c))
            .collect()
    };
    let k8s = read("sweep-indexed-job.yaml");
    assert_eq!(value(&k8s, "completions: "), value(&k8s, "--shard auto/"));
    assert_eq!(value(&k8s, "completionMode: "), "Indexed");
    let slurm = read("sweep-array.sbatch");
    assert!(slurm.contains("--shard auto "), "{slurm}");
    assert_eq!(value(&slurm, "#SBATCH --array="), "0-7");
    let sh = std::process::Command::new("bash")
        .arg("-n")
        .arg(root.join("docs/cluster/sweep-array.sbatch"))
        .output()
        .unwrap();
    assert!(
        sh.status.success(),
        "{}",
        String::from_utf8_lossy(&sh.stderr)
    );
    let gitlab = read("gitlab-ci-sweep.yml");
    assert!(gitlab.contains("--shard auto ") && gitlab.contains("parallel: "));
    for text in [&k8s, &slurm, &gitlab] {
        let campaign = value(text, "sledge-bench sweep ");
        assert!(root.join(&campaign).is_file(), "{campaign}");
        let check = sledge(&["check", root.join(&campaign).to_str().unwrap()]);
        assert_eq!(check.code, 0, "{}", check.stderr);
    }
}

/// `sweep --board` with an image that is not there is refused before any
/// run, with the path, and writes nothing; `--compare` needs `--board`.
#[test]
fn a_board_sweep_without_its_image_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let file = small_sweep(dir.path(), 18);
    let out = dir.path().join("o");
    let o = sledge(&[
        "sweep",
        &file,
        "--board",
        "/nonexistent/fw.elf",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("/nonexistent/fw.elf"), "{}", o.stderr);
    assert!(!o.stderr.contains("runs"), "no run started: {}", o.stderr);
    assert!(!out.exists());
    let o = sledge(&["sweep", &file, "--compare"]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("--board"), "{}", o.stderr);
}
