//! `sledge-bench params` and `design` through the real binary: good and
//! bad parameter files, targets, output paths.

use sledge_e2e::sledge;

#[test]
fn params_then_design_writes_a_campaign_that_check_accepts() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("board.toml");
    let out = sledge(&["params"]);
    assert_eq!(out.code, 0, "{}", out.stderr);
    std::fs::write(&params, &out.stdout).unwrap();
    let campaign = dir.path().join("designed.toml");
    let out = sledge(&[
        "design",
        "--params",
        params.to_str().unwrap(),
        "--campaign",
        campaign.to_str().unwrap(),
    ]);
    assert_eq!(out.code, 0, "{}", out.stderr);
    for want in [
        "PI with anti-windup",
        "state feedback",
        "gain margin",
        "phase margin",
        "placed:",
        "corners",
    ] {
        assert!(out.stdout.contains(want), "{want}: {}", out.stdout);
    }
    let check = sledge(&["check", campaign.to_str().unwrap()]);
    assert_eq!(check.code, 0, "{}{}", check.stdout, check.stderr);
    assert!(check.stdout.contains("designed-pi") && check.stdout.contains("designed-sf"));

    let json = sledge(&["design", "--params", params.to_str().unwrap(), "--json"]).json();
    let gm = json["pi_anti_windup"]["gain_margin_db"].as_f64().unwrap();
    assert!(gm > 6.0, "{json}");
    assert_eq!(json["state_feedback"]["poles"].as_array().unwrap().len(), 7);
}

#[test]
fn bad_parameter_files_and_targets_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let nominal = sledge(&["params"]).stdout;
    let cases = [
        (
            nominal.replace("unit = \"kg\"", "unit = \"g\""),
            "unit `g` is not `kg`",
        ),
        (nominal.replace("value = 0.059", "value = -0.059"), "`k_t`"),
        ("not toml [".to_string(), "bad.toml"),
        (String::new(), "missing field"),
    ];
    for (text, want) in cases {
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, &text).unwrap();
        let campaign = dir.path().join("never.toml");
        let out = sledge(&[
            "design",
            "--params",
            p.to_str().unwrap(),
            "--campaign",
            campaign.to_str().unwrap(),
        ]);
        assert_eq!(out.code, 2, "{want}: {}", out.stdout);
        assert!(out.stderr.contains(want), "want {want:?}: {}", out.stderr);
        assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
        assert!(!campaign.exists(), "no campaign from a refused file");
        // The input is left as it was.
        assert_eq!(std::fs::read_to_string(&p).unwrap(), text);
    }
    for (args, want) in [
        (vec!["--pi-zeta", "2"], "ζ = 2"),
        (vec!["--sf-wn", "9000"], "ω_n·Ts"),
        (vec!["--pi-wn", "nan"], "ω_n = NaN"),
        (
            vec!["--params", "/nonexistent/p.toml"],
            "/nonexistent/p.toml",
        ),
        (
            vec!["--campaign", "/nonexistent/dir/c.toml"],
            "writing /nonexistent/dir/c.toml",
        ),
    ] {
        let mut a = vec!["design"];
        a.extend(args);
        let out = sledge(&a);
        assert_eq!(out.code, 2, "{a:?}: {}", out.stdout);
        assert!(out.stderr.contains(want), "{a:?}: {}", out.stderr);
    }
}

/// The perturbed plant of the acceptance test: mass, friction,
/// R_a, K_t (= K_e) and L_a off by 10-30 %.
const PERTURBED: &str =
    "m_total=1.25,f_coulomb=0.8,f_static=0.85,k_viscous=1.3,r_a=1.15,k_t=1.1,k_e=1.1,l_a=1.2";

fn value(text: &str, table: &str) -> f64 {
    let v: toml::Value = toml::from_str(text).unwrap();
    v[table]["value"]
        .as_float()
        .unwrap_or_else(|| panic!("{table}"))
}

/// `identify --plant PLANT` on the built-in virtual device into a fresh
/// folder: the folder, the parameter file `NAME.toml`, the recordings'
/// folder and the command's output (asserted to succeed).
fn identify(
    plant: &str,
    name: &str,
) -> (
    tempfile::TempDir,
    std::path::PathBuf,
    std::path::PathBuf,
    sledge_e2e::Output,
) {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join(format!("{name}.toml"));
    let rec = dir.path().join("rec");
    let out = sledge(&[
        "identify",
        "--plant",
        plant,
        "--params-out",
        params.to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert_eq!(out.code, 0, "{}\n{}", out.stdout, out.stderr);
    (dir, params, rec, out)
}

/// Every `(table, truth)` of the parameter file `text` within `pct` %.
fn assert_within(text: &str, truth: &[(&str, f64)], pct: f64, report: &str) {
    for &(name, want) in truth {
        let got = value(text, name);
        assert!(
            ((got - want) / want).abs() < pct / 100.0,
            "{name}: {got} vs {want} (±{pct} %)\n{report}"
        );
    }
}

/// identify → design → run, on a perturbed virtual plant, through the real
/// binary: every identified parameter within 5 % of the truth (L_a, from
/// the current bursts, within 10 %), the bursts in the recording as a
/// channel Foxglove's reader takes, and both
/// laws designed from the identified file (with the file's end of a fast
/// move, `Command::SetStopRule`) pass fast and slow travel on that plant.
#[test]
fn identify_recovers_a_perturbed_plant_and_its_design_passes_on_it() {
    let (dir, params, rec, out) = identify(PERTURBED, "board");
    assert!(
        out.stdout.contains("eq. 14") && out.stdout.contains("break-away"),
        "{}",
        out.stdout
    );
    let text = std::fs::read_to_string(&params).unwrap();
    let n = sledge_core::model::M_TOTAL_KG;
    let truth = [
        ("m_total", n * 1.25),
        ("f_coulomb", sledge_core::model::F_COULOMB_N * 0.8),
        ("f_static", sledge_core::model::F_STATIC_N * 0.85),
        ("k_viscous", sledge_core::model::K_VISCOUS_N_PER_M_S * 1.3),
        ("r_a", sledge_core::model::R_A_OHM * 1.15),
        ("k_t", sledge_core::model::K_T_NM_PER_A * 1.1),
        ("k_e", sledge_core::model::K_E_V_S_PER_RAD * 1.1),
    ];
    assert_within(&text, &truth, 5.0, &out.stdout);
    assert_within(
        &text,
        &[("l_a", sledge_core::model::L_A_H * 1.2)],
        10.0,
        &out.stdout,
    );
    assert!(
        out.stdout.contains("current rise, 8 burst(s)"),
        "{}",
        out.stdout
    );
    // A horizontal bench has no gravity term.
    assert!(!text.contains("[gravity]"), "{text}");
    // K_f and F_c (within 5 % above) from the free coast-down (§4.3.1),
    // the force balance over the rises and eq. 15 beside them.
    let file: toml::Value = toml::from_str(&text).unwrap();
    for p in ["k_viscous", "f_coulomb"] {
        let source = file[p]["source"].as_str().unwrap();
        assert!(
            source.starts_with("free coast-down after 14 V")
                && source.contains("force balance over the rises")
                && source.contains("eq. 15"),
            "{p}: {source}"
        );
        let runs = file[p]["runs"].as_array().unwrap();
        assert_eq!(runs.len(), 1, "{runs:?}");
        assert_eq!(runs[0].as_str(), Some("identify-coast-down"));
    }
    assert!(
        out.stdout
            .contains("free coast-down M a = −K_f v − F_c (§4.3.1)")
            && out.stdout.contains("over 8 coast(s)"),
        "{}",
        out.stdout
    );
    // The probe and the four experiments.
    let recordings = sledge_e2e::recordings(&rec);
    assert_eq!(recordings.len(), 5, "{recordings:?}");
    let bursts = recordings
        .iter()
        .find(|r| r.to_string_lossy().contains("identify-break-away"))
        .expect("the break-away run holds the bursts");
    let fox = sledge_e2e::foxglove_read(std::slice::from_ref(bursts));
    assert_eq!(fox[0]["topics"]["/burst"]["count"], 8 * 16, "{}", fox[0]);
    assert_eq!(fox[0]["topics"]["/burst"]["schema"], "sledge.BurstSample");
    assert!(dir.path().join("board.report.txt").exists());

    // validate (Fig. 12): the recordings of this plant replayed through
    // the nominal model drift (exit 1, named), through the identified one
    // they do not.
    let nominal = dir.path().join("nominal.toml");
    std::fs::write(&nominal, sledge(&["params"]).stdout).unwrap();
    let plots = dir.path().join("plots");
    let mut args = vec![
        "validate".to_string(),
        "--params".into(),
        nominal.to_str().unwrap().into(),
        "--plot-dir".into(),
        plots.to_str().unwrap().into(),
    ];
    args.extend(recordings.iter().map(|p| p.to_str().unwrap().to_string()));
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let v = sledge(&a);
    assert_eq!(v.code, 1, "{}\n{}", v.stdout, v.stderr);
    assert!(
        v.stderr
            .contains("5 of 5 recording(s) drift from the model of")
            && v.stdout.contains("DRIFT (RMS speed error")
            && v.stdout.contains("time-constant error"),
        "{}\n{}",
        v.stdout,
        v.stderr
    );
    let svgs: Vec<_> = std::fs::read_dir(&plots).unwrap().collect();
    assert_eq!(svgs.len(), 5);
    let svg = std::fs::read_to_string(svgs[0].as_ref().unwrap().path()).unwrap();
    assert!(svg.contains("speed-model") && svg.contains("current-measured"));
    // Numeric axes with units.
    let ticks = crate::sweep::numeric_labels(&svg);
    assert!(ticks.len() >= 20, "{ticks:?}");
    for unit in ["speed [m/s]", "current [A]", "voltage [V]"] {
        assert!(svg.contains(&format!("\n{unit}\n</text>")), "{unit}");
    }
    args[2] = params.to_str().unwrap().into();
    args.truncate(3);
    args.push("--json".into());
    args.extend(recordings.iter().map(|p| p.to_str().unwrap().to_string()));
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let v = sledge(&a);
    assert_eq!(v.code, 0, "{}\n{}", v.stdout, v.stderr);
    let j = v.json();
    for r in j["runs"].as_array().unwrap() {
        assert_eq!(r["finding"], false, "{r}");
        // The open-loop steps (Fig. 12's comparison) at half the 5 %
        // threshold (measured ~1 %); the slow closed-loop runs (probe,
        // break-away creep, of a 0.17-0.25 m/s peak: friction irregularities
        // the model does not have weigh most there; 2.8-4.4 % with L_a
        // in the perturbation, ~1 % without) only below the threshold.
        let name = r["recording"].as_str().unwrap_or_default();
        if name.contains("identify-steps")
            || name.contains("identify-added-mass")
            || name.contains("identify-coast-down")
        {
            assert!(r["rms_speed_error_pct"].as_f64().unwrap() < 2.5, "{r}");
        }
        assert!(r["driven_samples"].as_u64().unwrap() > 500, "{r}");
    }
    // Bad input: a clear error naming it (exit 2), no panic.
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"not an mcap").unwrap();
    let p = params.to_str().unwrap();
    let steps = recordings[0].to_str().unwrap();
    for (args, want) in [
        (
            vec!["--params", p, garbage.to_str().unwrap()],
            "garbage.mcap",
        ),
        (
            vec!["--params", p, "/nonexistent/x.mcap"],
            "/nonexistent/x.mcap",
        ),
        (
            vec!["--params", "/nonexistent/p.toml", steps],
            "/nonexistent/p.toml",
        ),
        (
            vec!["--params", p, "--threshold-pct", "0", steps],
            "--threshold-pct 0",
        ),
    ] {
        let mut a = vec!["validate"];
        a.extend(args);
        let v = sledge(&a);
        assert_eq!(v.code, 2, "{a:?}: {}", v.stdout);
        assert!(
            v.stderr.contains(want) && !v.stderr.contains("panicked"),
            "{a:?}: {}",
            v.stderr
        );
    }

    let campaign = dir.path().join("designed.toml");
    let d = sledge(&[
        "design",
        "--params",
        params.to_str().unwrap(),
        "--campaign",
        campaign.to_str().unwrap(),
        "--json",
    ]);
    // Both laws pass their closed-loop check on the file's plant.
    assert_eq!(d.code, 0, "{}\n{}", d.stdout, d.stderr);
    let design = d.json();
    for law in ["pi_anti_windup", "state_feedback"] {
        assert_eq!(design[law]["check"]["passed"], true, "{law}: {design}");
    }
    // The end of a fast move for this sledge (heavier, less friction than
    // the paper's): a slower approach and a weaker stop rule than the
    // firmware's compiled 200 mm/s and ~6,100 mm/s².
    let rule = &design["stop_rule"];
    let approach = rule["fast_approach_mm_s"].as_u64().unwrap();
    let decel = rule["fast_decel_mm_s2"].as_u64().unwrap();
    assert!((80..200).contains(&approach), "{design}");
    assert!((2_500..5_500).contains(&decel), "{design}");
    let text = std::fs::read_to_string(&campaign).unwrap();
    assert!(
        text.contains(&format!("stop_fast_approach_mm_s = {approach}"))
            && text.contains(&format!("stop_fast_decel_mm_s2 = {decel}")),
        "{text}"
    );
    let run = sledge(&[
        "run",
        "--campaign",
        campaign.to_str().unwrap(),
        "--plant",
        PERTURBED,
        "--out",
        rec.to_str().unwrap(),
        "--json",
    ]);
    // Judged from the measured track (slot crossing in the 1 mm band,
    // arrival speed there, rest, end-stop contact, oscillation), over the
    // PTY, on the true plant: both designed laws pass fast and slow travel.
    let runs = sledge_e2e::runs(&run.json());
    assert_eq!(runs.len(), 4, "{}", run.stdout);
    // The campaign's [validate] (written by design) compared every run with
    // the identified model: no drift on the plant it was identified on.
    for r in &runs {
        let name = r["run_name"].as_str().unwrap();
        eprintln!("{name}: {} {}", r["verdict"], r["notes"]);
        assert_eq!(r["verdict"], "pass", "{name}: {r}\n{design}");
        assert!(
            r["notes"].to_string().contains("validate against"),
            "{name}: {r}"
        );
        assert!(!r["findings"].to_string().contains("drifts"), "{name}: {r}");
    }
    assert_eq!(run.code, 0, "{}\n{}", run.stdout, run.stderr);

    // The identified file is the plant of `run --params` too.
    let twin = sledge(&[
        "run",
        "fast-travel",
        "--params",
        params.to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(twin.code, 0, "{}", twin.stderr);
    let runs = sledge_e2e::runs(&twin.json());
    assert!(
        runs[0]["plant"].to_string().contains("m_total_kg"),
        "{}",
        twin.stdout
    );
    assert_eq!(runs[0]["verdict"], "pass");
}

/// A tilted bench (eq. 6): the rises both ways separate the constant
/// gravity force from the Coulomb friction; `identify` writes it, and the
/// file's twin is tilted by the same angle.
#[test]
fn identify_recovers_a_set_tilt() {
    let (_dir, params, rec, out) = identify("layout_angle_deg=20", "tilted");
    assert!(
        out.stdout.contains("gravity along the track"),
        "{}",
        out.stdout
    );
    let text = std::fs::read_to_string(&params).unwrap();
    use sledge_core::model as m;
    let f_g = -m::M_SLEDGE_KG * m::G_M_S2 * 20f64.to_radians().sin();
    assert_within(
        &text,
        &[
            ("gravity", f_g),
            ("m_total", m::M_TOTAL_KG),
            ("f_coulomb", m::F_COULOMB_N),
            ("k_viscous", m::K_VISCOUS_N_PER_M_S),
            ("f_static", m::F_STATIC_N),
            ("r_a", m::R_A_OHM),
            ("l_a", m::L_A_H),
        ],
        5.0,
        &out.stdout,
    );
    let twin = sledge(&[
        "run",
        "slow-travel",
        "--params",
        params.to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
        "--json",
    ]);
    assert_ne!(twin.code, 2, "{}", twin.stderr);
    let runs = sledge_e2e::runs(&twin.json());
    let plant = runs[0]["plant"].to_string();
    assert!(plant.contains("layout_angle_deg"), "{plant}");
}

/// Slot 1 up (−30°: the firmware's homing pushes at the full supply when
/// 9 V cannot break the sledge away uphill): the gravity force and the
/// rest within 5 %, M_t from eq. 14 averaged with the force balance (eq.
/// 14 alone read −5 % here), no coast-down (said so).
#[test]
fn identify_a_bench_with_slot_1_up() {
    let (_dir, params, _rec, out) = identify("layout_angle_deg=-30", "slot1up");
    let text = std::fs::read_to_string(&params).unwrap();
    use sledge_core::model as m;
    assert_within(
        &text,
        &[
            (
                "gravity",
                -m::M_SLEDGE_KG * m::G_M_S2 * (-30f64).to_radians().sin(),
            ),
            ("m_total", m::M_TOTAL_KG),
            ("f_coulomb", m::F_COULOMB_N),
            ("k_viscous", m::K_VISCOUS_N_PER_M_S),
            ("f_static", m::F_STATIC_N),
            ("r_a", m::R_A_OHM),
        ],
        5.0,
        &out.stdout,
    );
    let file: toml::Value = toml::from_str(&text).unwrap();
    assert!(
        file["m_total"]["source"]
            .as_str()
            .unwrap()
            .starts_with("inverse-variance mean of eq. 14"),
        "{text}"
    );
    assert!(
        out.stdout.contains("no free coast-down run"),
        "{}",
        out.stdout
    );
}

/// A vertical bench (slot 6 up): the probe's cruise both ways shows the
/// tilt, so the open-loop steps are chosen per direction (uphill they must
/// break the sledge away, downhill it must still stop), the 200 g mass,
/// which the sledge can neither lift nor hold at 90°, goes on lighter and
/// per move, and M_t comes from the force balance. On a board (the same
/// virtual device on `--port`) an operator cannot put a mass on per move:
/// refused before any open-loop step, naming the mass to use.
#[test]
fn identify_a_vertical_bench() {
    let (dir, params, rec, out) = identify("layout_angle_deg=90", "vertical");
    assert!(
        out.stderr
            .contains("identify-probe: gravity along the track -2.4")
            && out.stderr.contains("on for each move only"),
        "{}",
        out.stderr
    );
    assert!(
        out.stdout.contains("M_t from the force balance"),
        "{}",
        out.stdout
    );
    let text = std::fs::read_to_string(&params).unwrap();
    use sledge_core::model as m;
    assert_within(
        &text,
        &[
            ("gravity", -m::M_SLEDGE_KG * m::G_M_S2),
            ("m_total", m::M_TOTAL_KG),
            ("f_coulomb", m::F_COULOMB_N),
            ("k_viscous", m::K_VISCOUS_N_PER_M_S),
            ("f_static", m::F_STATIC_N),
            ("r_a", m::R_A_OHM),
            ("k_e", m::K_E_V_S_PER_RAD),
        ],
        5.0,
        &out.stdout,
    );

    let dev = sledge_e2e::VirtualDevice::start("max", &["--plant", "layout_angle_deg=90"]);
    let board = sledge(&[
        "identify",
        "--port",
        &dev.port(),
        "--yes",
        "--params-out",
        dir.path().join("board.toml").to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert_eq!(board.code, 2, "{}\n{}", board.stdout, board.stderr);
    assert!(
        board
            .stderr
            .contains("cannot move the sledge both ways with the 200 g mass")
            && board.stderr.contains("--added-mass-g"),
        "{}",
        board.stderr
    );
    assert!(!dir.path().join("board.toml").exists());
}

/// `run --validate FILE` and a campaign's `[validate]`: every run is
/// compared with the model of a parameter file; the figures are a note in
/// the report, a drift beyond the threshold a finding (not a verdict).
#[test]
fn runs_are_validated_against_a_parameter_file() {
    let dir = tempfile::tempdir().unwrap();
    let nominal = dir.path().join("nominal.toml");
    std::fs::write(&nominal, sledge(&["params"]).stdout).unwrap();
    let rec = dir.path().join("rec");
    let nominal_s = nominal.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut a = vec!["run", "--out", rec.to_str().unwrap(), "--json"];
        a.extend_from_slice(extra);
        sledge(&a)
    };
    // The paper's plant against the paper's model: a note, no finding.
    let ok = run(&["fast-travel", "--validate", nominal_s]);
    assert_eq!(ok.code, 0, "{}\n{}", ok.stdout, ok.stderr);
    let r = &sledge_e2e::runs(&ok.json())[0];
    let notes = r["notes"].to_string();
    assert!(
        notes.contains("validate against") && notes.contains("RMS speed error"),
        "{r}"
    );
    assert!(!r["findings"].to_string().contains("drifts"), "{r}");
    // The perturbed plant against it: a finding naming the file; the
    // verdict stays the sledge's (no error).
    let off = run(&["fast-travel", "--plant", PERTURBED, "--validate", nominal_s]);
    assert_ne!(off.code, 2, "{}\n{}", off.stdout, off.stderr);
    let r = &sledge_e2e::runs(&off.json())[0];
    let findings = r["findings"].to_string();
    assert!(
        findings.contains("drifts from the model of") && findings.contains("nominal.toml"),
        "{r}"
    );
    assert_ne!(r["verdict"], "error", "{r}");
    // The same from a campaign's [validate], the file relative to it.
    let campaign = dir.path().join("c.toml");
    std::fs::write(
        &campaign,
        "name = \"v\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi\"\n\
         [plant]\nm_total = 1.25\nf_coulomb = 0.8\nk_viscous = 1.3\n\
         [validate]\nparams = \"nominal.toml\"\nthreshold_pct = 5\n",
    )
    .unwrap();
    let c = run(&["--campaign", campaign.to_str().unwrap()]);
    assert_ne!(c.code, 2, "{}\n{}", c.stdout, c.stderr);
    let r = &sledge_e2e::runs(&c.json())[0];
    assert!(
        r["findings"]
            .to_string()
            .contains("drifts from the model of"),
        "{r}"
    );
    // Bad input: an error before anything runs, naming it.
    let before = sledge_e2e::recordings(&rec).len();
    let missing = dir.path().join("missing.toml");
    for (args, want) in [
        (
            vec!["fast-travel", "--validate", missing.to_str().unwrap()],
            "missing.toml",
        ),
        (
            vec![
                "fast-travel",
                "--validate",
                nominal_s,
                "--validate-threshold-pct",
                "0",
            ],
            "positive percentage",
        ),
    ] {
        let out = run(&args);
        assert_eq!(out.code, 2, "{args:?}: {}", out.stdout);
        assert!(
            out.stderr.contains(want) && !out.stderr.contains("panicked"),
            "{args:?}: {}",
            out.stderr
        );
    }
    std::fs::write(
        &campaign,
        "name = \"v\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi\"\n\
         [validate]\nparams = \"missing.toml\"\n",
    )
    .unwrap();
    let out = run(&["--campaign", campaign.to_str().unwrap()]);
    assert_eq!(out.code, 2, "{}", out.stdout);
    assert!(
        out.stderr.contains("[validate] of") && out.stderr.contains("missing.toml"),
        "{}",
        out.stderr
    );
    assert_eq!(sledge_e2e::recordings(&rec).len(), before, "nothing ran");
}

/// `design --robust`: the gains are judged over a sweep's plants, checked on
/// ten plant seeds of each, and written as a sweep of the same plants with
/// the paper's presets beside them.
#[test]
fn robust_design_judges_over_the_sweep_and_writes_its_campaign() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = dir.path().join("two.toml");
    std::fs::write(
        &sweep,
        "name = \"two\"\nsequences = [\"fast-travel\", \"slow-travel\"]\n[[controller]]\npreset = \"pi-anti-windup\"\n\
         [sweep]\nseed = 5\n[sweep.grid]\nm_total = [0.9, 1.1]\n",
    )
    .unwrap();
    let written = dir.path().join("robust.toml");
    let out = sledge(&[
        "design",
        "--robust",
        sweep.to_str().unwrap(),
        "--campaign",
        written.to_str().unwrap(),
        "--json",
    ]);
    assert!(out.code <= 1, "{}", out.stderr);
    let json = out.json();
    let laws = json.as_array().unwrap();
    assert_eq!(laws.len(), 2, "{json}");
    let mut short = false;
    for law in laws {
        let groups = law["check"].as_array().unwrap();
        assert_eq!(groups.len(), 2, "fast and slow: {law}");
        for g in groups {
            let n: u64 = ["pass", "fail", "infeasible", "error"]
                .iter()
                .map(|k| g[k].as_u64().unwrap())
                .sum();
            // 2 plants × 10 seeds per mode.
            assert_eq!(n, 20, "{g}");
            short |= g["pass_rate_of_feasible"].as_f64().unwrap() < 0.95;
        }
    }
    // The exit code says whether every group reached 95 %.
    assert_eq!(out.code, i32::from(short), "{}", out.stderr);
    let check = sledge(&["check", written.to_str().unwrap()]);
    assert_eq!(check.code, 0, "{}{}", check.stdout, check.stderr);
    for name in [
        "zn-pid",
        "pi-anti-windup",
        "state-feedback",
        "robust-pi",
        "robust-sf",
    ] {
        assert!(check.stdout.contains(name), "{name}: {}", check.stdout);
    }
    // Without a [sweep] table there is nothing to be robust over.
    let plain = dir.path().join("plain.toml");
    std::fs::write(
        &plain,
        "name = \"plain\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"zn-pid\"\n",
    )
    .unwrap();
    let no = sledge(&["design", "--robust", plain.to_str().unwrap()]);
    assert_eq!(no.code, 2, "{}", no.stderr);
    assert!(no.stderr.contains("has no [sweep] table"), "{}", no.stderr);
    let missing = sledge(&["design", "--robust", "/nonexistent/s.toml"]);
    assert_eq!(missing.code, 2, "{}", missing.stderr);
    assert!(
        missing.stderr.contains("/nonexistent/s.toml"),
        "{}",
        missing.stderr
    );
}
