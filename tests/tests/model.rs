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
