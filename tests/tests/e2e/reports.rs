//! The reports CI tools read: JUnit validated against Jenkins' `junit-10.xsd`
//! with xmllint, `--json` against its generated schema in `docs/`, for
//! passing, failing and bench-error runs, through the real binary.

use std::path::{Path, PathBuf};

use sledge_e2e::{json_schema_check, junit_xsd_check, repo_root, runs, sledge};

struct Run {
    code: i32,
    json: serde_json::Value,
    xml: String,
    stderr: String,
}

/// `sledge-bench run ARGS --json --junit DIR/NAME.xml --out DIR`, with both
/// reports checked against their schemas.
fn run(dir: &Path, name: &str, args: &[&str]) -> Run {
    let xml_path = dir.join(format!("{name}.xml"));
    let json_path = dir.join(format!("{name}.json"));
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    let out_dir = dir.join(name);
    all.extend_from_slice(&[
        "--no-daemon",
        "--json",
        "--junit",
        xml_path.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let out = sledge(&all);
    std::fs::write(&json_path, &out.stdout).unwrap();
    let (ok, why) = junit_xsd_check(&xml_path);
    assert!(ok, "{name}: JUnit fails junit-10.xsd: {why}");
    let checked = json_schema_check(&schema(), &[json_path]);
    assert_eq!(checked[0]["valid"], true, "{name}: {}", checked[0]);
    Run {
        code: out.code,
        json: out.json(),
        xml: std::fs::read_to_string(&xml_path).unwrap(),
        stderr: out.stderr,
    }
}

fn schema() -> PathBuf {
    repo_root().join("docs/report.schema.json")
}

#[test]
fn pass_fail_and_bench_error_runs_give_valid_junit_and_json() {
    let dir = tempfile::tempdir().unwrap();

    let pass = run(dir.path(), "pass", &["fast-travel"]);
    assert_eq!(pass.code, 0, "{}", pass.stderr);
    assert!(
        pass.xml.contains(r#"<testsuite name="fast-travel""#),
        "{}",
        pass.xml
    );
    assert!(pass.xml.contains(r#"errors="0""#));
    assert!(pass.xml.contains("hostname=\""));
    assert!(pass.xml.contains("<system-out>"));
    let doc = &pass.json;
    assert_eq!(doc["schema_version"], 2);
    assert_eq!(doc["verdict"], "pass");
    assert_eq!(doc["tool"]["name"], "sledge-bench");
    assert_ne!(doc["tool"]["git_revision"], "");
    let r = &runs(doc)[0];
    let recording = PathBuf::from(r["recording"].as_str().unwrap());
    assert!(recording.exists(), "{r}");
    assert!(PathBuf::from(r["plot"].as_str().unwrap()).exists(), "{r}");
    assert!(r["run_id"].as_str().unwrap().ends_with("r1"), "{r}");
    assert!(r["duration_s"].as_f64().unwrap() > 0.0);
    // fast travel 1 → 6 → 1 with waits: several seconds of device time.
    assert!(r["device_time_s"].as_f64().unwrap() > 2.0, "{r}");
    assert!(r["started"].as_str().unwrap().ends_with('Z'));

    // Ziegler-Nichols PID fails slow travel (oscillation, as in the paper).
    let fail = run(
        dir.path(),
        "fail",
        &["slow-travel", "--controller", "zn-pid"],
    );
    assert_eq!(fail.code, 1, "{}", fail.stderr);
    assert_eq!(fail.json["verdict"], "fail");
    let body = &fail.xml[fail.xml.find("<failure").unwrap()..fail.xml.find("</failure>").unwrap()];
    assert!(
        body.contains("oscillation"),
        "the reason is in the body: {body}"
    );
    assert!(
        body.contains("travel_time"),
        "and the measurement table: {body}"
    );

    // The bench cannot open the port: still a report, one error per planned run.
    let error = run(
        dir.path(),
        "error",
        &[
            "fast-travel",
            "--port",
            "/nonexistent/tty-sledge",
            "--repeat",
            "2",
        ],
    );
    assert_eq!(error.code, 2, "{}", error.stderr);
    assert_eq!(error.xml.matches("<error ").count(), 2, "{}", error.xml);
    assert!(error.xml.contains(r#"errors="2""#), "{}", error.xml);
    assert!(
        error.xml.contains("/nonexistent/tty-sledge"),
        "{}",
        error.xml
    );
    assert_eq!(error.json["verdict"], "error");
    assert_eq!(runs(&error.json).len(), 2);
}

#[test]
fn a_campaign_that_does_not_load_still_writes_a_junit_error() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = dir.path().join("broken.toml");
    std::fs::write(&campaign, "[campaign\nname = ").unwrap();
    let xml = dir.path().join("broken.xml");
    let out = sledge(&[
        "run",
        "--campaign",
        campaign.to_str().unwrap(),
        "--junit",
        xml.to_str().unwrap(),
        "--no-daemon",
    ]);
    assert_eq!(out.code, 2, "{}", out.stderr);
    let (ok, why) = junit_xsd_check(&xml);
    assert!(ok, "{why}");
    let text = std::fs::read_to_string(&xml).unwrap();
    assert!(text.contains("<error "), "{text}");
    assert!(text.contains(r#"<testsuite name="broken""#), "{text}");
}

#[test]
fn version_names_the_git_revision() {
    let out = sledge(&["--version"]);
    assert_eq!(out.code, 0);
    let v = out.stdout.trim();
    assert!(v.starts_with("sledge-bench 0."), "{v}");
    assert!(v.contains("(git "), "{v}");
    assert!(!v.contains("unknown"), "built in a checkout: {v}");
}
