//! Port diagnostics through the real binary: a pseudo-terminal whose other
//! end this test holds, and writes nothing, garbage, the bytes of a slower
//! UART, or text, gets four distinct messages; `ports --probe` tells the
//! virtual device from a silent port.

use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use sledge_e2e::{bin, VirtualDevice};

/// A PTY pair: the test is the device on the master side.
struct FakePort {
    master: OwnedFd,
    _slave: OwnedFd,
    path: String,
}

fn fake_port() -> FakePort {
    use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
    let pair = nix::pty::openpty(None, None).unwrap();
    let mut t = tcgetattr(pair.slave.as_fd()).unwrap();
    cfmakeraw(&mut t);
    tcsetattr(pair.slave.as_fd(), SetArg::TCSANOW, &t).unwrap();
    let path = nix::unistd::ttyname(pair.slave.as_fd())
        .unwrap()
        .display()
        .to_string();
    FakePort {
        master: pair.master,
        _slave: pair.slave,
        path,
    }
}

/// Writes `chunk` to the port every 30 ms and drains what the host sends,
/// until dropped.
struct Talker(Arc<AtomicBool>);

impl Drop for Talker {
    fn drop(&mut self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

fn talk(port: &FakePort, chunk: Vec<u8>) -> Talker {
    let stop = Arc::new(AtomicBool::new(false));
    let fd = port.master.try_clone().unwrap();
    let done = stop.clone();
    std::thread::spawn(move || {
        let raw = fd.as_raw_fd();
        let flags = nix::fcntl::fcntl(raw, nix::fcntl::FcntlArg::F_GETFL).unwrap();
        let flags = nix::fcntl::OFlag::from_bits_truncate(flags) | nix::fcntl::OFlag::O_NONBLOCK;
        nix::fcntl::fcntl(raw, nix::fcntl::FcntlArg::F_SETFL(flags)).unwrap();
        let mut buf = [0u8; 1024];
        while !done.load(Ordering::SeqCst) {
            if !chunk.is_empty() {
                nix::unistd::write(&fd, &chunk).ok();
            }
            while nix::unistd::read(raw, &mut buf).is_ok_and(|n| n > 0) {}
            std::thread::sleep(Duration::from_millis(30));
        }
    });
    Talker(stop)
}

/// `run fast-travel` on the port: exit code and stderr.
fn run_on(port: &str) -> (Option<i32>, String) {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(bin())
        .args(["run", "fast-travel", "--no-daemon", "--port", port, "--out"])
        .arg(dir.path())
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/e2e.sock")
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn noise(n: usize) -> Vec<u8> {
    let mut x: u32 = 0x1234_5678;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (x >> 8) as u8
        })
        .collect()
}

#[test]
fn silent_garbage_wrong_baud_and_other_firmware_are_told_apart() {
    let cases: [(&str, Vec<u8>, &str); 4] = [
        ("silent", Vec::new(), "silent port: not one byte"),
        ("garbage", noise(64), "garbage: "),
        (
            "wrong baud",
            // What a 115200 UART reads from a line driven at 9600.
            vec![
                0x00, 0x80, 0xf0, 0xff, 0x00, 0xc0, 0xfe, 0x00, 0xf8, 0x00, 0xe0, 0xfc,
            ],
            "wrong baud rate: ",
        ),
        (
            "other firmware",
            b"Arduino ready\r\n> ".to_vec(),
            "other firmware: the port sends text",
        ),
    ];
    let mut seen = Vec::new();
    for (what, bytes, expect) in cases {
        let port = fake_port();
        let _talker = talk(&port, bytes);
        let (code, stderr) = run_on(&port.path);
        println!("{what}: {}", stderr.lines().last().unwrap_or_default());
        assert_eq!(code, Some(2), "{what}: {stderr}");
        assert!(
            stderr.contains(expect),
            "{what}: expected {expect:?} in {stderr}"
        );
        assert!(
            !stderr.contains("no answer to Command(GetInfo)"),
            "{what}: {stderr}"
        );
        seen.push(stderr);
    }
}

#[test]
fn probe_tells_the_sledge_board_from_a_silent_port() {
    let dev = VirtualDevice::start("1", &[]);
    let silent = fake_port();
    let _quiet = talk(&silent, Vec::new());
    let out = std::process::Command::new(bin())
        .args(["ports", "--probe", "--port", &silent.path, "--port"])
        .arg(&dev.link)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 2, "{stdout}");
    assert!(
        lines[0].starts_with(&format!("{}: not a sledge board: ", silent.path))
            && lines[0].contains("silent port"),
        "{stdout}"
    );
    assert!(
        lines[1].contains("sledge board: virtual, firmware"),
        "{stdout}"
    );
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    // Only the silent port: no sledge board, exit 1.
    let out = std::process::Command::new(bin())
        .args(["ports", "--probe", "--json", "--port", &silent.path])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(doc[0]["device"].is_null());
    assert!(
        doc[0]["problem"].as_str().unwrap().contains("silent"),
        "{doc}"
    );
}

/// `ports` lists every port with its by-id names (none in a container
/// without USB adapters, but the field is there for each).
#[test]
fn ports_json_has_by_id_names() {
    let out = std::process::Command::new(bin())
        .args(["ports", "--json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for p in doc.as_array().unwrap() {
        assert!(p["by_id"].is_array(), "{p}");
    }
}
