//! Hostile files and outputs, through the real binary: concurrent runs into
//! one folder, a full disk, a reader that goes away, FIFOs and devices
//! instead of recordings, damaged recordings, temp files left behind.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use sledge_e2e::{bin, recordings, runs};

/// `sledge-bench ARGS` with no daemon and a private TMPDIR.
fn bench(tmp: &Path) -> Command {
    let mut c = Command::new(bin());
    c.env("SLEDGE_BENCH_SOCKET", "/nonexistent/e2e.sock")
        .env("TMPDIR", tmp)
        .env("SLEDGE_MCAP_ZSTD_LEVEL", "9");
    c
}

fn svgs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "svg"))
        .collect();
    v.sort();
    v
}

/// Eight runs at once into one folder: eight recordings, eight plots,
/// each beside its recording, every recording replayable.
#[test]
fn concurrent_runs_never_share_a_file() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("rec");
    let children: Vec<_> = (0..8)
        .map(|_| {
            bench(tmp.path())
                .args(["run", "fast-travel", "--controller", "sf", "--out"])
                .arg(&out)
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let mut printed = vec![];
    for c in children {
        let o = c.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(0), "{err}");
        for l in err.lines() {
            if let Some(p) = l.strip_prefix("recording: ") {
                printed.push(PathBuf::from(p));
            }
        }
    }
    printed.sort();
    printed.dedup();
    assert_eq!(printed.len(), 8, "eight distinct recordings: {printed:?}");
    let files = recordings(&out);
    assert_eq!(files.len(), 8);
    let plots = svgs(&out);
    assert_eq!(plots.len(), 8, "one plot per run: {plots:?}");
    for f in &files {
        assert!(f.with_extension("svg").exists(), "plot beside {f:?}");
        let r = bench(tmp.path())
            .args(["replay", f.to_str().unwrap(), "--json"])
            .output()
            .unwrap();
        assert_eq!(r.status.code(), Some(0), "{f:?}");
    }
}

/// A recording that cannot be written (file size limit: the disk is
/// full for it): the run stops at once with one clear message, the run
/// finished before is still reported with its plot, later runs do not start.
#[test]
fn a_full_disk_stops_at_once_and_keeps_the_judged_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("rec");
    let campaign = tmp.path().join("c.toml");
    // The limit lies between the fast-travel and the slow-travel file of
    // this campaign (zstd 3 with message indexes, every run from power-up,
    // with the plant's truth: ~325 KB and ~546 KB).
    std::fs::write(
        &campaign,
        "name = \"full\"\nsequences = [\"fast-travel\", \"slow-travel\", \"clamp-speed-check\"]\n\n[[controller]]\npreset = \"state-feedback\"\n",
    )
    .unwrap();
    let mut cmd = bench(tmp.path());
    cmd.arg("run")
        .arg("--campaign")
        .arg(&campaign)
        .args(["--speed", "4", "--json", "--out"])
        .arg(&out);
    let o = sledge_e2e::full_disk_at(&mut cmd, 420 * 1024)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stdout}\n{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}\n{stderr}"));
    let r = runs(&report);
    assert_eq!(r.len(), 2, "the third run never starts: {stderr}");
    assert_eq!(r[0]["verdict"], "pass", "{stderr}");
    // Failed mid-run (an error) or while closing the file (judged, noted).
    let told = format!("{}{}", r[1]["errors"], r[1]["notes"]);
    assert!(told.contains("recording"), "{}", r[1]);
    let failures = stderr.matches("recording failed").count();
    assert!(
        stderr.lines().count() < 30 && failures <= 3,
        "one clear message, not a flood: {stderr}"
    );
    assert!(
        stderr.contains("File too large") || stderr.contains("No space"),
        "{stderr}"
    );
    // The first run's recording and plot are there.
    let first = recordings(&out)
        .into_iter()
        .find(|f| f.to_string_lossy().contains("fast-travel"))
        .unwrap();
    assert!(first.with_extension("svg").exists());
}

/// The disk fills mid-run: the run stops at once (motor off) as an error.
#[test]
fn a_write_error_mid_run_stops_the_run_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("rec");
    let mut cmd = bench(tmp.path());
    // ~10 s of device time at 2x (5 s); the first chunks do not fit.
    cmd.args(["run", "slow-travel", "--speed", "2", "--json", "--out"])
        .arg(&out);
    let started = Instant::now();
    let o = sledge_e2e::full_disk_at(&mut cmd, 16 * 1024)
        .output()
        .unwrap();
    let took = started.elapsed();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stdout}\n{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let r = runs(&report);
    assert_eq!(r[0]["verdict"], "error");
    assert!(
        r[0]["errors"].to_string().contains("recording failed"),
        "{}",
        r[0]
    );
    // Stopped at once, not after the run: judged on the device's clock
    // (the whole sequence is ~10 s of it), not on this machine's load.
    let device_s = r[0]["device_time_s"].as_f64().unwrap();
    assert!(
        device_s < 7.0,
        "stopped after {device_s} s of device time ({took:?} wall): not at once"
    );
    assert!(stderr.lines().count() < 30, "{stderr}");
}

/// A reader that closes stdout early: no panic, the plot is still written.
#[test]
fn a_closed_stdout_ends_quietly() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("rec");
    let check = |args: &[&str]| {
        let mut c = bench(tmp.path());
        c.args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut child = c.spawn().unwrap();
        drop(child.stdout.take()); // `| true`
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_ne!(o.status.code(), Some(101), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        o.status.code()
    };
    let out_s = out.to_str().unwrap();
    assert_eq!(
        check(&["run", "fast-travel", "--json", "--out", out_s]),
        Some(0)
    );
    assert_eq!(check(&["run", "fast-travel", "--out", out_s]), Some(0));
    let files = recordings(&out);
    assert_eq!(files.len(), 2);
    for f in &files {
        assert!(f.with_extension("svg").exists(), "plot written: {f:?}");
    }
    assert_eq!(
        check(&["replay", files[0].to_str().unwrap(), "--json"]),
        Some(0)
    );
    check(&["ports", "--json"]);
}

/// `run` with the built-in device leaves nothing in TMPDIR.
#[test]
fn a_run_leaves_no_temp_directory_behind() {
    let tmp = tempfile::tempdir().unwrap();
    let scratch = tmp.path().join("scratch");
    std::fs::create_dir(&scratch).unwrap();
    let o = bench(&scratch)
        .args(["run", "fast-travel", "--out"])
        .arg(tmp.path().join("rec"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let left: Vec<_> = std::fs::read_dir(&scratch)
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.path())
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// FIFOs, devices and empty files instead of recordings: a clear error at
/// once, no hang, no memory exhaustion.
#[test]
fn replay_and_recover_refuse_what_is_not_a_recording() {
    let tmp = tempfile::tempdir().unwrap();
    let fifo = tmp.path().join("fifo.mcap");
    nix::unistd::mkfifo(&fifo, nix::sys::stat::Mode::S_IRWXU).unwrap();
    let magic_only = tmp.path().join("magic.mcap");
    std::fs::write(&magic_only, b"\x89MCAP0\r\n").unwrap();
    for (cmd, file) in [
        ("replay", fifo.as_path()),
        ("recover", fifo.as_path()),
        ("replay", Path::new("/dev/zero")),
        ("recover", Path::new("/dev/zero")),
        ("recover", magic_only.as_path()),
    ] {
        let started = Instant::now();
        let mut c = bench(tmp.path());
        c.arg(cmd).arg(file);
        if cmd == "recover" {
            c.arg("--out").arg(tmp.path().join("x.mcap"));
        }
        let o = c.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{cmd} {file:?}: {err}");
        assert!(
            err.contains("not a regular file") || err.contains("nothing to recover"),
            "{cmd} {file:?}: {err}"
        );
        assert!(started.elapsed() < Duration::from_secs(20));
    }
}

/// 64 flipped bytes in the middle of a recording: replay and recover keep
/// everything after the damaged chunk.
#[test]
fn a_damaged_recording_keeps_what_follows_the_damage() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("rec");
    let o = bench(tmp.path())
        .args(["run", "slow-travel", "--speed", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let file = recordings(&out).remove(0);
    let good = sledge_record::Recording::open(&file).unwrap();
    let mut bytes = std::fs::read(&file).unwrap();
    // The middle of the middle chunk (message indexes and the summary sit
    // between and after the chunks).
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut chunks: Vec<(u64, u64)> = summary
        .chunk_indexes
        .iter()
        .map(|c| (c.chunk_start_offset, c.chunk_length))
        .collect();
    chunks.sort();
    let (start, len) = chunks[chunks.len() / 2];
    let mid = (start + len / 2) as usize;
    for b in &mut bytes[mid..mid + 64] {
        *b ^= 0xA5;
    }
    let damaged = tmp.path().join("damaged.mcap");
    std::fs::write(&damaged, &bytes).unwrap();
    let rec = sledge_record::Recording::open(&damaged).unwrap();
    assert!(!rec.complete);
    assert_eq!(
        rec.rx.last().map(|m| m.data.clone()),
        good.rx.last().map(|m| m.data.clone()),
        "the last frame survives"
    );
    // About a second of frames (one chunk: at --speed 2, 500 ticks of
    // telemetry and as many truth frames) is lost, not the rest.
    let lost = good.rx.len() - rec.rx.len();
    assert!(lost > 0 && lost < 1_600, "lost {lost} of {}", good.rx.len());
    let rv = bench(tmp.path())
        .args(["recover", damaged.to_str().unwrap(), "--out"])
        .arg(tmp.path().join("fixed.mcap"))
        .output()
        .unwrap();
    assert_eq!(rv.status.code(), Some(0), "{rv:?}");
    let fixed = sledge_record::Recording::open(&tmp.path().join("fixed.mcap")).unwrap();
    assert!(fixed.complete);
    assert_eq!(fixed.rx.len(), rec.rx.len());
    // Replay judges what is left (the run record survived: it is first).
    let rp = bench(tmp.path())
        .args(["replay", damaged.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(matches!(rp.status.code(), Some(0..=2)), "{rp:?}");
    assert!(String::from_utf8_lossy(&rp.stderr).contains("cut short"));
}

/// Small inputs that expand to huge work are refused before any memory
/// is spent: a campaign's total runs, `--repeat`.
#[test]
fn inputs_that_expand_to_too_many_runs_are_refused_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let mut text = String::from(
        "name = \"big\"\nrepetitions = 10000\nsequences = [\"fast-travel\", \"slow-travel\"]\nslot_pairs = [",
    );
    for a in 1..=6 {
        for b in 1..=6 {
            if a != b {
                text += &format!("[{a}, {b}], ");
            }
        }
    }
    text += "]\nmodes = [\"slow\", \"fast\"]\n";
    for i in 0..4 {
        text += &format!("\n[[controller]]\nname = \"c{i}\"\npreset = \"state-feedback\"\n");
    }
    let big = tmp.path().join("big.toml");
    std::fs::write(&big, text).unwrap();
    for args in [
        vec!["check", big.to_str().unwrap()],
        vec!["run", "--campaign", big.to_str().unwrap()],
        vec!["run", "fast-travel", "--repeat", "4294967295"],
        vec!["run", "fast-travel", "--repeat", "10001"],
    ] {
        let mut c = bench(tmp.path()); // builds the binary once, untimed
        let started = Instant::now();
        let o = c.args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("expands to") || err.contains("10000"),
            "{args:?}: {err}"
        );
        assert!(started.elapsed() < Duration::from_secs(10), "{args:?}");
    }
}
