//! The emulated board through the real binary: `sledge-bench run SEQUENCE
//! --board` runs the MSP430 image `cargo xtask firmware` built in the
//! emulator, with the plant on its pins, and judges what the plant did.
//! The recording says it was the emulated board, with the image's build id.
//! Every measured verdict must pass, as on the host-compiled core.

use std::path::PathBuf;

use sledge_e2e::{recordings, runs, sledge};
use sledge_record::Recording;

pub(crate) fn image() -> Option<PathBuf> {
    let p = std::env::var_os("SLEDGE_FIRMWARE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../firmware/mcu/target/msp430-none-elf/release")
        })
        .join("sledge-firmware");
    if p.exists() {
        return Some(p);
    }
    if std::env::var_os("SLEDGE_REQUIRE_FIRMWARE").is_some() {
        panic!("no image at {} (cargo xtask firmware)", p.display());
    }
    eprintln!(
        "SKIPPED: no image at {} (cargo xtask firmware)",
        p.display()
    );
    None
}

/// One live run at a time: the emulator wants a core of its own.
pub(crate) static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn run_on_board(sequence: &str) {
    run_on_board_with(sequence, "pi-anti-windup");
}

fn run_on_board_with(sequence: &str, controller: &str) {
    let Some(elf) = image() else { return };
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let out_dir = tempfile::tempdir().unwrap();
    let out = sledge(&[
        "run",
        sequence,
        "--controller",
        controller,
        "--board",
        elf.to_str().unwrap(),
        "--out",
        out_dir.path().to_str().unwrap(),
        "--json",
    ]);
    let r = runs(&out.json());
    assert_eq!(r.len(), 1, "{}\n{}", out.stdout, out.stderr);
    assert_eq!(r[0]["errors"], serde_json::json!([]), "{}", out.stderr);
    let ms = r[0]["measurements"]
        .as_array()
        .expect("measurements")
        .clone();
    for m in &ms {
        println!(
            "{sequence}: {} = {} ({})",
            m["name"], m["value"], m["verdict"]
        );
    }
    for m in &ms {
        assert_eq!(m["verdict"], "pass", "{sequence}: {m}");
    }
    // The measured track was judged, not just the device's claims.
    for name in ["travel_time", "end_stop_contact", "device_faults"] {
        assert!(
            ms.iter()
                .any(|m| m["name"].as_str().is_some_and(|n| n.starts_with(name))),
            "{sequence}: no {name} in {ms:?}"
        );
    }
    assert_eq!(r[0]["verdict"], "pass", "{}", out.stdout);
    assert_eq!(out.code, 0, "{}", out.stderr);
    let files = recordings(out_dir.path());
    assert_eq!(files.len(), 1, "{files:?}");
    let rec = Recording::open(&files[0]).unwrap();
    let run = &rec.metadata["run"];
    // The metadata value is the kind as JSON (a quoted string).
    let kind: String = serde_json::from_str(&run["device_kind"]).unwrap();
    assert_eq!(kind, "EmulatedBoard");
    let image = msp430_emu::Image::load(&elf).unwrap();
    let build_id = image.build_id().expect("SLEDGE_BUILD_ID in the image");
    assert_eq!(run["firmware_build_id"], format!("{build_id:08x}"));
}

#[test]
fn fast_travel_on_the_emulated_board() {
    run_on_board("fast-travel");
}

/// Simulation commands (the glass) reach the emulated plant once the image
/// acknowledges them; the core drops to slow mode as on the virtual device.
#[test]
fn slow_travel_on_the_emulated_board() {
    run_on_board("slow-travel");
}

/// With state feedback (PI's clamp-speed-check is a known tuning defect
/// that passes or fails with host timing, see `sequences.rs`).
#[test]
fn clamp_speed_check_on_the_emulated_board() {
    run_on_board_with("clamp-speed-check", "state-feedback");
}

#[test]
fn glass_open_during_fast_on_the_emulated_board() {
    run_on_board("glass-open-during-fast");
}

#[test]
fn a_missing_image_is_a_clear_error() {
    let out = sledge(&["run", "fast-travel", "--board", "/nonexistent/fw.elf"]);
    assert_eq!(out.code, 2, "{}\n{}", out.stdout, out.stderr);
    assert!(
        out.stderr.contains("/nonexistent/fw.elf") && out.stderr.contains("cargo xtask firmware"),
        "{}",
        out.stderr
    );
}

/// `identify --board`: identify's whole path (probe, open-loop steps, the
/// added mass by simulation command, break-away, current bursts, the free
/// coast-down) against the MSP430 image in the emulator, whose plant is the
/// paper's: every parameter within 5 % (L_a within 10 %), friction from
/// the coast-down, every recording made on the emulated board.
#[test]
fn identify_on_the_emulated_board() {
    let Some(elf) = image() else { return };
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("board.toml");
    let rec = dir.path().join("rec");
    // At 4× real time: the coast-down's `Coast` is timed by the host, and
    // the free-running emulator at `max` (~30×) can finish a move before
    // a loaded machine's answer arrives (no coast, no fit), where a board's
    // few ms of latency never would.
    let out = sledge(&[
        "identify",
        "--board",
        elf.to_str().unwrap(),
        "--speed",
        "4",
        "--params-out",
        params.to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert_eq!(out.code, 0, "{}\n{}", out.stdout, out.stderr);
    println!("{}", out.stdout);
    let file: toml::Value = toml::from_str(&std::fs::read_to_string(&params).unwrap()).unwrap();
    use sledge_core::model as m;
    for (name, want, pct) in [
        ("r_a", m::R_A_OHM, 5.0),
        ("k_e", m::K_E_V_S_PER_RAD, 5.0),
        ("k_t", m::K_T_NM_PER_A, 5.0),
        ("m_total", m::M_TOTAL_KG, 5.0),
        ("k_viscous", m::K_VISCOUS_N_PER_M_S, 5.0),
        ("f_coulomb", m::F_COULOMB_N, 5.0),
        ("f_static", m::F_STATIC_N, 5.0),
        ("l_a", m::L_A_H, 10.0),
    ] {
        let got = file[name]["value"].as_float().unwrap();
        assert!(
            ((got - want) / want).abs() < pct / 100.0,
            "{name}: {got} vs {want} (±{pct} %)\n{}",
            out.stdout
        );
    }
    let source = file["k_viscous"]["source"].as_str().unwrap();
    assert!(source.starts_with("free coast-down"), "{source}");
    assert!(
        out.stdout.contains("current rise, 8 burst(s)"),
        "{}",
        out.stdout
    );
    let files = recordings(&rec);
    assert_eq!(files.len(), 5, "{files:?}");
    // Each phase counted in the whole (it said `[1/1]` five times).
    for k in 1..=5 {
        assert!(
            out.stderr.contains(&format!("[{k}/5] identify-")),
            "{}",
            out.stderr
        );
    }
    for f in &files {
        let r = Recording::open(f).unwrap();
        let kind: String = serde_json::from_str(&r.metadata["run"]["device_kind"]).unwrap();
        assert_eq!(kind, "EmulatedBoard", "{}", f.display());
    }
    // With a port it is refused, naming the conflict; a missing image too.
    let dev = sledge(&[
        "identify",
        "--board",
        "/nonexistent/fw.elf",
        "--params-out",
        dir.path().join("x.toml").to_str().unwrap(),
    ]);
    assert_eq!(dev.code, 2, "{}", dev.stderr);
    assert!(dev.stderr.contains("/nonexistent/fw.elf"), "{}", dev.stderr);
    let both = sledge(&[
        "identify",
        "--board",
        "--port",
        "/dev/null",
        "--params-out",
        dir.path().join("y.toml").to_str().unwrap(),
    ]);
    assert_eq!(both.code, 2, "{}", both.stderr);
    assert!(
        both.stderr.contains("does not go with a port"),
        "{}",
        both.stderr
    );
    assert!(!dir.path().join("x.toml").exists() && !dir.path().join("y.toml").exists());
}

/// Issue 22's last check: the controllers `design --robust` chose for the
/// product sweep, on the MSP430 image itself (the emulated board), pass
/// every run the physics allows: the nominal plant and four corners, fast
/// and slow, horizontal; slow travel on the vertical player either end up.
/// Which runs the physics rules out comes from the sweep of the same file
/// on the host core (`infeasible`, with its bound): those may fail, never
/// with a bench error.
#[test]
fn the_robust_controllers_pass_on_the_emulated_board_wherever_feasible() {
    let Some(elf) = image() else { return };
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    // The board campaigns carry the robust controllers of the product sweep.
    let product =
        std::fs::read_to_string(root.join("campaigns/sweep-product-robust.toml")).unwrap();
    let gains = |text: &str| -> Vec<String> {
        let start = text.find("name = \"robust-pi\"").expect("robust-pi");
        text[start..]
            .lines()
            .take_while(|l| !l.starts_with("[sweep") && !l.starts_with("[[variant"))
            .filter(|l| !l.trim().is_empty())
            .map(str::to_string)
            .collect()
    };
    let mut runs_checked = 0;
    for name in ["board-robust.toml", "board-robust-vertical.toml"] {
        let file = root.join("campaigns").join(name);
        let text = std::fs::read_to_string(&file).unwrap();
        assert_eq!(
            gains(&text),
            gains(&product),
            "{name}: copy the controllers of sweep-product-robust.toml"
        );
        let dir = tempfile::tempdir().unwrap();
        let f = file.to_str().unwrap();
        let swept = sledge(&[
            "sweep",
            f,
            "--json",
            "--out",
            dir.path().join("s").to_str().unwrap(),
        ]);
        assert!(swept.code <= 1, "{}", swept.stderr);
        let outcome: std::collections::HashMap<String, String> = swept.json()["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                (
                    r["run_name"].as_str().unwrap().to_string(),
                    r["outcome"].as_str().unwrap().to_string(),
                )
            })
            .collect();
        let board = sledge(&[
            "run",
            "--campaign",
            f,
            "--board",
            elf.to_str().unwrap(),
            "--json",
            "--out",
            dir.path().join("b").to_str().unwrap(),
        ]);
        let report = board.json();
        let ran = runs(&report);
        assert_eq!(ran.len(), outcome.len(), "{}", board.stderr);
        for r in &ran {
            let run = r["run_name"].as_str().unwrap();
            let feasible = outcome.get(run).map(String::as_str) != Some("infeasible");
            let verdict = r["verdict"].as_str().unwrap();
            if feasible {
                assert_eq!(verdict, "pass", "{run} on the board: {r}");
                runs_checked += 1;
            } else {
                assert_eq!(
                    verdict, "fail",
                    "{run}: an infeasible run fails, not errors: {r}"
                );
            }
        }
    }
    // Most of the 28 runs are feasible: the test cannot pass by skipping them.
    assert!(runs_checked >= 24, "{runs_checked}");
}

/// `sweep --board --compare`: the runs on the image, the host core beside
/// them, every difference listed with its reason; a run's reproduce command
/// runs it again on the emulated board over the PTY, to the same outcome;
/// shards of the image do not merge with shards of the core.
#[test]
fn a_sweep_on_the_image_compares_with_the_core_and_reproduces_over_the_pty() {
    let Some(elf) = image() else { return };
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("small.toml");
    std::fs::write(
        &file,
        "name = \"small\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi-anti-windup\"\n\
         [sweep]\nseed = 5\nworst = 1\n[sweep.grid]\nm_total = [0.8, 1.2]\nsupply_v = [10, 14]\n",
    )
    .unwrap();
    let (file, elf) = (file.to_str().unwrap(), elf.to_str().unwrap());
    let at = |n: &str| dir.path().join(n).display().to_string();
    let out = sledge(&[
        "sweep",
        file,
        "--board",
        elf,
        "--compare",
        "--json",
        "--out",
        &at("board"),
    ]);
    assert!(out.code <= 1, "{}", out.stderr);
    let j = out.json();
    assert_eq!(j["board"], elf);
    let runs = j["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4);
    // The worst run is recorded from the image, not from the host core.
    let worst = recordings(&dir.path().join("board/worst"));
    assert_eq!(worst.len(), 1, "{worst:?}");
    let r = Recording::open(&worst[0]).unwrap();
    let kind: String = serde_json::from_str(&r.metadata["run"]["device_kind"]).unwrap();
    assert_eq!(kind, "EmulatedBoard", "{}", worst[0].display());
    let cmp = &j["compare"];
    assert_eq!(cmp["runs"], 4);
    let differ = runs
        .iter()
        .filter(|r| r["outcome"] != r["core"]["outcome"])
        .count();
    assert_eq!(cmp["agree"], 4 - differ as u64);
    let listed = cmp["differences"].as_array().unwrap();
    assert_eq!(listed.len(), differ);
    for d in listed {
        assert!(!d["reason"].as_str().unwrap().is_empty(), "{d}");
    }
    for r in runs {
        assert!(r["core"]["measurements"]
            .as_array()
            .is_some_and(|m| !m.is_empty()));
        assert!(r["errors"].as_array().unwrap().is_empty(), "{r}");
    }
    // The table says where it ran and how many agree.
    let table = sledge(&[
        "sweep",
        file,
        "--board",
        elf,
        "--compare",
        "--out",
        &at("t"),
    ]);
    assert!(
        table.stdout.contains("on the emulated board"),
        "{}",
        table.stdout
    );
    assert!(
        table.stdout.contains("image vs host core: "),
        "{}",
        table.stdout
    );

    // A run again over the PTY, on the emulated board: the same outcome.
    let run = &runs[0];
    let cmd = run["reproduce"].as_str().unwrap();
    assert!(cmd.contains(&format!("--board {elf}")), "{cmd}");
    let args: Vec<&str> = cmd.split_whitespace().skip(1).collect();
    let mut args = args;
    let rec = at("rerun");
    args.extend(["--json", "--out", &rec]);
    let again = sledge(&args);
    let verdict = sledge_e2e::runs(&again.json())[0]["verdict"].clone();
    assert_eq!(verdict, run["verdict"], "{cmd}\n{}", again.stderr);

    // Shards of the image and of the core do not merge into one sweep.
    let b0 = sledge(&[
        "sweep",
        file,
        "--board",
        elf,
        "--shard",
        "0/2",
        "--out",
        &at("b0"),
    ]);
    assert!(b0.code <= 1, "{}", b0.stderr);
    let c1 = sledge(&["sweep", file, "--shard", "1/2", "--out", &at("c1")]);
    assert!(c1.code <= 1, "{}", c1.stderr);
    let mixed = sledge(&[
        "sweep",
        file,
        "--merge",
        &at("b0"),
        &at("c1"),
        "--out",
        &at("m"),
    ]);
    assert_eq!(mixed.code, 2, "{}", mixed.stderr);
    assert!(mixed.stderr.contains("same device"), "{}", mixed.stderr);
}
