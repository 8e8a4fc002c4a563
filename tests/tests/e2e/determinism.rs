//! The same seed, plant and sequence give the same run, tick for tick,
//! through the real binary over the PTY: `--speed max`, `--speed 5`, and
//! `--speed max` while other runs and busy loops load the machine.
//!
//! The built-in virtual device runs in lock step with the host
//! (`sledge_virtual::lockstep`): it holds until the host's first Ping, and
//! every command lands at the tick its wait condition was met + the lead.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use sledge_e2e::{bin, recordings, runs};
use sledge_protocol::{Event, Telemetry};

/// A run that waits, moves, clamps and acts during a move: every kind of
/// step whose timing used to follow the host (`glass-open-during-fast`
/// opens the glass 300 ms into a fast move).
const SEQUENCE: &str = "glass-open-during-fast";
const SEED: &str = "7";

fn run(dir: &Path, speed: &str) -> Child {
    Command::new(bin())
        .args(["run", SEQUENCE, "--seed", SEED, "--json", "--speed", speed])
        .arg("--out")
        .arg(dir)
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/sledge-bench-e2e.sock")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("running sledge-bench")
}

/// What one run recorded, and the device tick its last step ended at.
struct Recorded {
    telemetry: Vec<Telemetry>,
    events: Vec<Event>,
    end_tick: u32,
    verdict: String,
    travel: Vec<(String, f64)>,
}

fn finish(child: Child, dir: &Path) -> Recorded {
    let out = child.wait_with_output().expect("sledge-bench");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}): {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let run = &runs(&report)[0];
    let files: Vec<PathBuf> = recordings(dir);
    assert_eq!(files.len(), 1, "{files:?}");
    let r = sledge_record::replay::load(&files[0]).expect("replay");
    let end_tick = r
        .data
        .step_outcomes
        .iter()
        .filter_map(|o| o.end_tick)
        .max()
        .expect("steps ran");
    let travel = run["measurements"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["name"].as_str().unwrap().starts_with("travel_time["))
        .map(|m| {
            (
                m["name"].as_str().unwrap().to_string(),
                m["value"].as_f64().unwrap(),
            )
        })
        .collect();
    Recorded {
        telemetry: r.data.telemetry,
        events: r.data.events,
        end_tick,
        verdict: run["verdict"].as_str().unwrap_or("?").to_string(),
        travel,
    }
}

/// Frames up to the run's end (after it, the idle device is cut off
/// wherever the host detached: not part of the run).
fn within(r: &Recorded) -> (Vec<Telemetry>, Vec<Event>) {
    let t = r
        .telemetry
        .iter()
        .filter(|t| t.tick <= r.end_tick)
        .copied()
        .collect();
    let e = r
        .events
        .iter()
        .filter(|e| e.tick <= r.end_tick)
        .copied()
        .collect();
    (t, e)
}

fn assert_same(name: &str, a: &Recorded, b: &Recorded) {
    assert_eq!(
        a.end_tick, b.end_tick,
        "{name}: the run ends at another tick"
    );
    let (ta, ea) = within(a);
    let (tb, eb) = within(b);
    assert_eq!(ta.len(), tb.len(), "{name}: telemetry frames");
    for (x, y) in ta.iter().zip(&tb) {
        assert_eq!(x, y, "{name}: first difference at tick {}", x.tick);
    }
    assert_eq!(ea, eb, "{name}: events");
    assert_eq!(a.travel, b.travel, "{name}: travel times");
    assert_eq!(a.verdict, b.verdict, "{name}");
}

#[test]
fn the_same_seed_gives_the_same_telemetry_at_any_speed_and_load() {
    let base = tempfile::tempdir().unwrap();
    let dir = |n: &str| {
        let d = base.path().join(n);
        std::fs::create_dir_all(&d).unwrap();
        d
    };

    let (d_max, d_five, d_load) = (dir("max"), dir("five"), dir("load"));
    let max = finish(run(&d_max, "max"), &d_max);
    let five = finish(run(&d_five, "5"), &d_five);

    // Load: busy loops on every core and two other runs at once.
    let stop = Arc::new(AtomicBool::new(false));
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let spinners: Vec<_> = (0..cores)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            })
        })
        .collect();
    let others: Vec<(Child, PathBuf)> = (0..2)
        .map(|i| {
            let d = dir(&format!("other{i}"));
            (run(&d, "max"), d)
        })
        .collect();
    let loaded = finish(run(&d_load, "max"), &d_load);
    let others: Vec<Recorded> = others.into_iter().map(|(c, d)| finish(c, &d)).collect();
    stop.store(true, Ordering::Relaxed);
    for s in spinners {
        s.join().unwrap();
    }

    // The run is all there: moves, the glass event, the final rest.
    let (t, _) = within(&max);
    assert!(t.len() > 500, "{} frames", t.len());
    assert_eq!(t[0].tick, 1, "the device holds until the host's first Ping");
    assert!(
        t.windows(2).all(|w| w[1].tick == w[0].tick + 1),
        "every tick at 250 Hz"
    );
    assert!(!max.travel.is_empty());

    assert_same("--speed 5 vs max", &five, &max);
    assert_same("under load vs max", &loaded, &max);
    for (i, o) in others.iter().enumerate() {
        assert_same(&format!("parallel run {i} vs max"), o, &max);
    }
}
