//! Plant variations as data, through the real binary: campaign `[plant]`
//! parameters and `[[variant]]`s, per-run seeds, and the refusals.

use sledge_e2e::{recordings, runs, sledge, VirtualDevice};
use sledge_record::Recording;

const CAMPAIGN: &str = r#"
name = "var"
repetitions = 2
sequences = ["fast-travel"]

[[controller]]
preset = "pi-anti-windup"

[plant]
seed = 40
f_coulomb = 1.1

[[variant]]
name = "nominal"

[[variant]]
# 9 V cannot hold 0.8 m/s: fast travel takes too long.
name = "weak-supply"
supply_v = 9
"#;

#[test]
fn campaign_variants_and_per_run_seeds_reach_the_built_in_device() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("var.toml");
    std::fs::write(&file, CAMPAIGN).unwrap();
    let check = sledge(&["check", file.to_str().unwrap()]);
    assert_eq!(check.code, 0, "{}", check.stderr);
    assert!(check.stdout.contains("4 runs"), "{}", check.stdout);
    let rec = dir.path().join("rec");
    let out = sledge(&[
        "run",
        "--campaign",
        file.to_str().unwrap(),
        "--json",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert_eq!(out.code, 1, "weak supply fails: {}", out.stderr);
    let r = runs(&out.json());
    assert_eq!(r.len(), 4, "{}", out.stderr);
    // The variation reaches the plant: 9 V cannot travel 1 -> 6 in 0.8 s
    // (the run fails), 14 V can (whatever else the evaluator finds).
    for x in &r {
        let name = x["run_name"].as_str().unwrap();
        if name.contains("/nominal/") {
            let travel = x["measurements"]
                .as_array()
                .unwrap()
                .iter()
                .find(|m| m["name"] == "travel_time[1->6]")
                .unwrap_or_else(|| panic!("{name}: no travel time"));
            assert_eq!(travel["verdict"], "pass", "{name}: {travel}");
        } else {
            assert_eq!(x["verdict"], "fail", "{name}");
        }
    }
    // The plan in the report carries the variation; each run its own seed.
    assert_eq!(r[2]["plant"]["supply_v"], 9.0);
    assert_eq!(r[2]["plant"]["f_coulomb"], 1.1);
    assert_eq!(r[2]["plant_seed"], 40);
    let files = recordings(&rec);
    assert_eq!(files.len(), 4);
    let mut seeds: Vec<String> = files
        .iter()
        .map(|f| Recording::open(f).unwrap().metadata["run"]["virtual_seed"].clone())
        .collect();
    seeds.sort();
    assert_eq!(seeds, ["40", "40", "41", "41"]);
    // Different seeds, different plants: the two nominal runs differ.
    let t: Vec<f64> = r[..2]
        .iter()
        .map(|x| {
            x["measurements"]
                .as_array()
                .unwrap()
                .iter()
                .find(|m| m["name"] == "travel_time[1->6]")
                .unwrap()["value"]
                .as_f64()
                .unwrap()
        })
        .collect();
    let osc: Vec<String> = r[..2]
        .iter()
        .map(|x| x["measurements"].to_string())
        .collect();
    assert!(
        osc[0] != osc[1],
        "seeds 40 and 41 gave identical runs ({t:?})"
    );
}

#[test]
fn plant_variations_are_refused_where_they_cannot_apply() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("var.toml");
    std::fs::write(&file, CAMPAIGN).unwrap();
    let dev = VirtualDevice::start("max", &[]);
    let out = sledge(&[
        "run",
        "--campaign",
        file.to_str().unwrap(),
        "--port",
        &dev.port(),
    ]);
    assert_eq!(out.code, 2);
    assert!(
        out.stderr.contains("need the built-in virtual device"),
        "{}",
        out.stderr
    );
    let bad = sledge(&["virtual", "--plant", "mass=0.7"]);
    assert_eq!(bad.code, 2);
    assert!(
        bad.stderr.contains("unknown plant parameter `mass`"),
        "{}",
        bad.stderr
    );
    let bad = sledge(&["virtual", "--plant", "m_total_kg=0"]);
    assert_eq!(bad.code, 2);
    assert!(bad.stderr.contains("m_total_kg"), "{}", bad.stderr);
    std::fs::write(&file, CAMPAIGN.replace("f_coulomb = 1.1", "f_coulomb = -1")).unwrap();
    let bad = sledge(&["check", file.to_str().unwrap()]);
    assert_eq!(bad.code, 2);
    assert!(bad.stderr.contains("f_coulomb"), "{}", bad.stderr);
}

/// Slot 1 up from power-up (the plant's tilt, not a later sim command):
/// the firmware's homing must not take the spot where 9 V cannot break the
/// sledge away for the end stop, and the bench checks that against the
/// plant rather than the device's `Homed`.
#[test]
fn a_bench_tilted_slot_1_up_homes_at_the_stop_and_moves() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let out = sledge(&[
        "run",
        "slow-travel",
        "--speed",
        "max",
        "--plant",
        "layout_angle_deg=-60",
        "--json",
        "--out",
        rec.to_str().unwrap(),
    ]);
    let r = runs(&out.json());
    assert_eq!(r.len(), 1, "{}", out.stderr);
    let m = |name: &str| {
        r[0]["measurements"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["name"] == name)
            .unwrap_or_else(|| panic!("no {name}: {}", r[0]))
            .clone()
    };
    assert_eq!(m("truth.homed_at_end_stop")["verdict"], "pass", "{}", r[0]);
    assert_eq!(m("device_faults")["value"], 0.0, "{}", r[0]);
    // Slow mode is within reach uphill and down: the whole run passes.
    assert_eq!(out.code, 0, "{}", r[0]);
}
