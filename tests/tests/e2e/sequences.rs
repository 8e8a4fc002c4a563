//! Each built-in sequence with each controller, live over a PTY against
//! the bench's built-in virtual device (`run` without `--port`: a
//! `sledge-bench virtual` on a pseudo-terminal in lock step with the host,
//! seed 0), one run at a time, then replayed from its recording: the replay
//! must give the same verdicts and the same figures.
//!
//! Lock step makes the verdict a property of the code, not of the machine's
//! load: the device applies each command at the tick the host anchored it to
//! (host/virtual/src/lockstep.rs). Against a free-running `virtual --speed
//! max` the PI clamp-speed-check's marginal reversal came and went with the
//! host's timing (an unexpected pass once on a loaded CI machine).

use sledge_e2e::{recordings, runs, sledge};

/// One live run at a time (see the module doc).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs one sequence live, checks the verdict, replays the recording and
/// checks that replay judges it identically.
fn live_then_replay(sequence: &str, controller: &str, expected: &str) {
    let _one_at_a_time = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let out_dir = tempfile::tempdir().unwrap();
    let out = out_dir.path().to_str().unwrap();
    let live = sledge(&[
        "run",
        sequence,
        "--seed",
        "0",
        "--speed",
        "max",
        "--controller",
        controller,
        "--out",
        out,
        "--json",
    ]);
    let report = live.json();
    let live_runs = runs(&report);
    assert_eq!(live_runs.len(), 1, "{}", live.stdout);
    let verdict = live_runs[0]["verdict"].as_str().unwrap_or("?");
    assert_eq!(
        verdict, expected,
        "{sequence} with {controller}: {}\n{}",
        live.stdout, live.stderr
    );
    let want_code = match expected {
        "pass" => 0,
        "fail" => 1,
        _ => 2,
    };
    assert_eq!(live.code, want_code, "exit code for {expected}");

    let files = recordings(out_dir.path());
    assert_eq!(files.len(), 1, "one recording per run: {files:?}");
    let replay = sledge(&["replay", files[0].to_str().unwrap(), "--json"]);
    assert_eq!(replay.code, live.code, "{}", replay.stderr);
    let replayed = runs(&replay.json());
    assert_eq!(replayed.len(), 1);
    assert_eq!(replayed[0]["verdict"], live_runs[0]["verdict"]);
    assert_eq!(
        replayed[0]["measurements"], live_runs[0]["measurements"],
        "replay must recompute the same figures"
    );
    assert_eq!(replayed[0]["errors"], live_runs[0]["errors"]);
}

macro_rules! case {
    ($name:ident, $seq:expr, $ctl:expr, $want:expr) => {
        #[test]
        fn $name() {
            live_then_replay($seq, $ctl, $want);
        }
    };
}

case!(slow_travel_pi, "slow-travel", "pi-anti-windup", "pass");
case!(slow_travel_sf, "slow-travel", "state-feedback", "pass");
// Ziegler-Nichols fails slow mode (~4.1-4.5 s, ~72 % oscillation), a verdict,
// not a bench error: `fail`, exit code 1.
case!(slow_travel_zn_pid, "slow-travel", "zn-pid", "fail");
// 1 -> 6 in ~0.70 s against the 0.8 s demand at the 0.10 m slot pitch
// (`sledge_core::model::SLOT_PITCH_M`; at 0.11 m it was 0.76-0.80 s).
case!(fast_travel_pi, "fast-travel", "pi-anti-windup", "pass");
case!(fast_travel_sf, "fast-travel", "state-feedback", "pass");
// Ziegler-Nichols PID meets the fast demands on this plant, unlike the
// paper: holding 0.8 m/s takes 12 V of the 14 V supply, which clips the
// upward half of its limit cycle (~4.5 % instead of ~25 %). Documented at
// `sledge_core::presets::ZIEGLER_NICHOLS_PID` and checked by
// `ziegler_nichols_fast_mode_is_clipped_by_the_supply` in
// `host/virtual/tests/paper_results.rs`. In slow mode the cycle is not
// clipped and ZN fails (4.1-4.5 s, ~72 % oscillation): `slow_travel_zn_pid`.
case!(fast_travel_zn_pid, "fast-travel", "zn-pid", "pass");
// PI passes since its anti-windup recovers at full gain (eq. 17 decided on
// the new output): before, in the last fast 1 -> 6 (seed 0), the output
// pinned at the rail answered the braking at 1/(1+K_a) of K_P, the sledge
// stopped 4 mm before slot 6 and backed off ~0.9 mm (`reversals[1->6]`).
case!(
    clamp_speed_check_pi,
    "clamp-speed-check",
    "pi-anti-windup",
    "pass"
);
case!(
    clamp_speed_check_sf,
    "clamp-speed-check",
    "state-feedback",
    "pass"
);
// Fast mode again: the supply-clipped limit cycle (see `fast_travel_zn_pid`).
case!(
    clamp_speed_check_zn_pid,
    "clamp-speed-check",
    "zn-pid",
    "pass"
);
case!(
    glass_open_pi,
    "glass-open-during-fast",
    "pi-anti-windup",
    "pass"
);
case!(
    glass_open_sf,
    "glass-open-during-fast",
    "state-feedback",
    "pass"
);
// Glass open: the core drops to slow mode, where ZN oscillates (`fail`).
case!(
    glass_open_zn_pid,
    "glass-open-during-fast",
    "zn-pid",
    "fail"
);

/// A campaign's own `[[sequence]]`: run live over the PTY, judged (its
/// `expect` beside the bench's measurements), replayed identically; a
/// pause without a terminal goes on with a note; `check` names the line of
/// a malformed step.
#[test]
fn a_written_sequence_runs_is_judged_and_its_errors_name_their_line() {
    let _one_at_a_time = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let text = "name = \"written\"\nsequences = [\"hop\"]\n\n[[controller]]\npreset = \"state-feedback\"\n\n\
                [[sequence]]\nname = \"hop\"\nmode = \"fast\"\nsteps = [\n  { move_to = 3, judged = false },\n  \
                { move_to = 5 },\n  { clamp = \"engage\" },\n  { release = true },\n  { pause = \"look at the pickup\" },\n  \
                { wait_until = \"at-rest\" },\n  { move_to = 3 },\n  { expect = \"travel_time[5->3]\", max = 0.8 },\n  \
                { expect = \"travel_time[3->5]\", max = 0.01 },\n]\n";
    let file = dir.path().join("written.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.path().join("rec");
    let run = sledge(&[
        "run",
        "--campaign",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    let report = run.json();
    let r = &runs(&report)[0];
    assert_eq!(
        r["run_name"], "written/hop-fast-state-feedback-r1",
        "{report}"
    );
    let m = |name: &str| {
        r["measurements"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["name"] == name)
            .unwrap_or_else(|| panic!("{name}: {r}"))
            .clone()
    };
    // Both moves judged by the bench; the sequence's own limits beside them:
    // 0.8 s passes, 0.01 s cannot.
    assert_eq!(m("travel_time[3->5]")["verdict"], "pass", "{r}");
    assert_eq!(m("expect[travel_time[5->3]]")["verdict"], "pass", "{r}");
    assert_eq!(m("expect[travel_time[3->5]]")["verdict"], "fail", "{r}");
    assert_eq!(
        m("expect[travel_time[3->5]]")["value"],
        m("travel_time[3->5]")["value"]
    );
    assert_eq!(r["verdict"], "fail");
    assert_eq!(run.code, 1, "{}", run.stderr);
    assert!(
        run.stderr
            .contains("pause (no operator at a terminal; going on): look at the pickup"),
        "{}",
        run.stderr
    );
    let files = recordings(&out);
    let replay = sledge(&["replay", files[0].to_str().unwrap(), "--json"]);
    assert_eq!(runs(&replay.json())[0]["measurements"], r["measurements"]);

    // A malformed step: `check` names its line (12) and the problem.
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        text.replace("{ move_to = 5 }", "{ move_to = 5, speed = 1 }"),
    )
    .unwrap();
    let check = sledge(&["check", bad.to_str().unwrap()]);
    assert_eq!(check.code, 2, "{}{}", check.stdout, check.stderr);
    assert!(
        check.stderr.contains("bad.toml:12:") && check.stderr.contains("`speed` does not belong"),
        "{}",
        check.stderr
    );
    let good = sledge(&["check", file.to_str().unwrap()]);
    assert_eq!(good.code, 0, "{}{}", good.stdout, good.stderr);
}
