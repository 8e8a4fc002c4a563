//! `sledge-bench flash`: mspdebug over 4-wire JTAG (`-j`, the F149 has no
//! Spy-Bi-Wire), `--dry-run` printing the commands, rf2500 refused with the
//! reason, and after flashing the board's `Hello` build id checked against
//! the image's: a stand-in mspdebug records what it was asked to run, the
//! emulated board running the image is the board that must match, the
//! host-compiled virtual device (another build) the one that must not.

use std::os::unix::fs::PermissionsExt;
use std::process::Command;

use sledge_e2e::{bin, VirtualDevice};

use crate::board::{image, SERIAL};

fn flash(args: &[&str], envs: &[(&str, &std::path::Path)]) -> (Option<i32>, String, String) {
    let mut c = Command::new(bin());
    c.arg("flash").args(args);
    for (k, v) in envs {
        c.env(k, v);
    }
    let out = c.output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn dry_run_shows_jtag_commands_with_dash_j() {
    let elf = "/srv/fw/sledge-firmware";
    let (code, stdout, stderr) = flash(&["--dry-run", elf], &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stdout.contains(&format!("mspdebug -j uif 'prog {elf}' 'verify {elf}'")),
        "{stdout}"
    );
    for driver in ["olimex", "olimex-iso", "tilib"] {
        let (code, stdout, stderr) = flash(
            &[
                "--dry-run",
                "--driver",
                driver,
                "--programmer",
                "/dev/ttyUSB7",
                elf,
            ],
            &[],
        );
        assert_eq!(code, Some(0), "{stderr}");
        assert!(
            stdout.contains(&format!(
                "mspdebug -j -d /dev/ttyUSB7 {driver} 'prog {elf}'"
            )),
            "{driver}: {stdout}"
        );
    }
    // The ROM BSL: over the bench's serial port, no -j.
    let (code, stdout, stderr) = flash(
        &[
            "--dry-run",
            "--driver",
            "rom-bsl",
            "--port",
            "/dev/ttyUSB0",
            elf,
        ],
        &[],
    );
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stdout.contains(&format!("mspdebug -d /dev/ttyUSB0 rom-bsl 'prog {elf}'")),
        "{stdout}"
    );
    let (code, _, stderr) = flash(&["--dry-run", "--driver", "rom-bsl", elf], &[]);
    assert_eq!(code, Some(2), "{stderr}");
    let (code, _, stderr) = flash(&["--dry-run", "--driver", "rf2500", elf], &[]);
    assert_eq!(code, Some(2));
    assert!(
        stderr.contains("Spy-Bi-Wire only") && stderr.contains("4-wire JTAG"),
        "{stderr}"
    );
}

#[test]
fn dry_run_names_the_build_id_the_board_must_report() {
    let Some(elf) = image() else { return };
    let want = msp430_emu::Image::load(&elf).unwrap().build_id().unwrap();
    let (code, stdout, stderr) = flash(
        &["--dry-run", elf.to_str().unwrap(), "--port", "/dev/ttyUSB0"],
        &[],
    );
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stdout.contains(&format!("expect build id {want:08x}")),
        "{stdout}"
    );
}

/// Flashing runs mspdebug as shown, then checks the board on `--port`.
#[test]
fn after_flashing_the_board_build_id_is_checked() {
    let Some(elf) = image() else { return };
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("mspdebug.log");
    let fake = dir.path().join("mspdebug");
    std::fs::write(
        &fake,
        format!(
            "#!/bin/sh\nfor a in \"$@\"; do printf '%s\\n' \"$a\" >> '{}'; done\n",
            log.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let elf_s = elf.to_str().unwrap();
    // The emulated board runs the image: its build id matches.
    let board = VirtualDevice::start("1", &["--board", elf_s]);
    let (code, _, stderr) = flash(
        &[elf_s, "--port", &board.port()],
        &[("SLEDGE_MSPDEBUG", fake.as_path())],
    );
    drop(board);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("the image's"), "{stderr}");
    let args = std::fs::read_to_string(&log).unwrap();
    let args: Vec<&str> = args.lines().collect();
    assert_eq!(
        args,
        [
            "-j",
            "uif",
            &format!("prog {elf_s}"),
            &format!("verify {elf_s}")
        ]
    );
    // The host-compiled virtual device is another build: a mismatch, exit 1.
    let other = VirtualDevice::start("1", &[]);
    let (code, _, stderr) = flash(
        &[elf_s, "--port", &other.port()],
        &[("SLEDGE_MSPDEBUG", fake.as_path())],
    );
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("not the image's"), "{stderr}");
    // mspdebug failing is an error, and nothing is checked.
    std::fs::write(&fake, "#!/bin/sh\nexit 3\n").unwrap();
    let (code, _, stderr) = flash(
        &[elf_s, "--port", &other.port()],
        &[("SLEDGE_MSPDEBUG", fake.as_path())],
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("failed"), "{stderr}");
}
