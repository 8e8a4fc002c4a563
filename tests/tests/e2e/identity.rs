//! What was tested, in every report: `--json` (per run and for the
//! session), JUnit `<properties>` (still valid against junit-10.xsd) and
//! the table's header name the device kind, the firmware's build id and
//! version, the board id, the protocol, the port and the plant.

use sledge_e2e::{json_schema_check, junit_xsd_check, repo_root, runs, sledge};

use crate::board::{image, SERIAL};

fn property(xml: &str, name: &str) -> Option<String> {
    let key = format!("<property name=\"{name}\" value=\"");
    let at = xml.find(&key)? + key.len();
    Some(xml[at..at + xml[at..].find('"')?].to_string())
}

#[test]
fn board_run_names_the_emulated_board_and_the_image_build_id() {
    let Some(elf) = image() else { return };
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let want = msp430_emu::Image::load(&elf)
        .unwrap()
        .build_id()
        .expect("SLEDGE_BUILD_ID in the image");
    let want = format!("{want:08x}");
    let dir = tempfile::tempdir().unwrap();
    let junit = dir.path().join("junit.xml");
    let out = sledge(&[
        "run",
        "fast-travel",
        "--board",
        elf.to_str().unwrap(),
        "--out",
        dir.path().join("rec").to_str().unwrap(),
        "--json",
        "--junit",
        junit.to_str().unwrap(),
    ]);
    let doc = out.json();
    assert_eq!(doc["schema_version"], 2, "{}", out.stdout);
    // The document with its device is valid against the shipped schema.
    let json = dir.path().join("report.json");
    std::fs::write(&json, &out.stdout).unwrap();
    let checked = json_schema_check(&repo_root().join("docs/report.schema.json"), &[json]);
    assert_eq!(checked[0]["valid"], true, "{}", checked[0]);
    let r = runs(&doc);
    assert_eq!(r.len(), 1);
    let d = &r[0]["device"];
    assert_eq!(d["kind"], "emulated-board", "{d}");
    assert_eq!(d["firmware_build_id"], want.as_str(), "{d}");
    assert!(d["firmware_version"]
        .as_str()
        .is_some_and(|v| v.split('.').count() == 3));
    assert!(d["board_id"].as_str().is_some_and(|b| b.len() == 8), "{d}");
    assert!(d["schema_fingerprint"]
        .as_str()
        .is_some_and(|f| f.starts_with("0x")));
    assert!(
        d["image"]
            .as_str()
            .is_some_and(|i| i.ends_with("sledge-firmware")),
        "{d}"
    );
    assert!(d["plant"]["seed"].is_u64(), "{d}");
    assert_eq!(doc["device"]["kind"], "emulated-board");
    assert_eq!(doc["device"]["firmware_build_id"], want.as_str());
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert_eq!(
        property(&xml, "device_kind").as_deref(),
        Some("emulated-board"),
        "{xml}"
    );
    assert_eq!(
        property(&xml, "firmware_build_id"),
        Some(want.clone()),
        "{xml}"
    );
    assert_eq!(
        property(&xml, "board_id"),
        d["board_id"].as_str().map(String::from)
    );
    assert!(property(&xml, "firmware_image").is_some(), "{xml}");
    assert!(xml.contains("device: emulated-board, firmware"), "{xml}");
    let (ok, why) = junit_xsd_check(&junit);
    assert!(ok, "JUnit with device properties fails junit-10.xsd: {why}");
}

/// The built-in virtual device: kind, plant seed and variations in every
/// report; the table's header says it first.
#[test]
fn virtual_run_names_the_device_and_its_plant() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let junit = dir.path().join("junit.xml");
    let out = sledge(&[
        "run",
        "fast-travel",
        "--seed",
        "5",
        "--plant",
        "current_noise_ma=2",
        "--out",
        rec.to_str().unwrap(),
        "--junit",
        junit.to_str().unwrap(),
    ]);
    // The header: its first line and the indented lines it wraps onto.
    let mut header = out.stdout.lines();
    let mut first = header.next().unwrap_or_default().to_string();
    for l in header.take_while(|l| l.starts_with("  ")) {
        first += l;
    }
    assert!(
        first.starts_with("device: virtual, firmware "),
        "{}\n{}",
        out.stdout,
        out.stderr
    );
    assert!(
        first.contains("seed 5") && first.contains("current_noise"),
        "{first}"
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert_eq!(property(&xml, "device_kind").as_deref(), Some("virtual"));
    assert_eq!(property(&xml, "plant_seed").as_deref(), Some("5"));
    assert!(
        property(&xml, "plant").is_some_and(|p| p.contains("current_noise")),
        "{xml}"
    );
    assert!(property(&xml, "port").is_some(), "{xml}");
    let (ok, why) = junit_xsd_check(&junit);
    assert!(ok, "{why}");
    let out = sledge(&[
        "run",
        "fast-travel",
        "--seed",
        "5",
        "--out",
        rec.to_str().unwrap(),
        "--json",
    ]);
    let r = runs(&out.json());
    assert_eq!(r[0]["device"]["kind"], "virtual");
    assert_eq!(r[0]["device"]["plant"]["seed"], 5);
    assert_eq!(r[0]["device"]["plant"]["speed"], "max");
    // `replay` names the device from the recorded Hello and run record.
    let again = sledge(&["replay", r[0]["recording"].as_str().unwrap(), "--json"]);
    let d = &runs(&again.json())[0]["device"];
    assert_eq!(d["kind"], "virtual", "{}", again.stderr);
    assert_eq!(d["board_id"], r[0]["device"]["board_id"]);
    assert_eq!(d["firmware_build_id"], r[0]["device"]["firmware_build_id"]);
    assert_eq!(d["port"], r[0]["device"]["port"]);
}
