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
