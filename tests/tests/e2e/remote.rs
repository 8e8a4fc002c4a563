//! Remote ports: `--port tcp://HOST:PORT`, raw TCP as ser2net and labgrid's
//! `NetworkSerialPort` export a serial port. The test bridges the virtual
//! device's PTY to a local TCP listener (what ser2net does with a tty) and
//! runs through it; a dropped connection is reconnected as an unplugged
//! adapter is.

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use sledge_e2e::{bench_on_port, recordings, runs, VirtualDevice};

/// A ser2net-style bridge: one PTY, the latest TCP client gets its bytes.
pub struct Bridge {
    pub addr: String,
    client: Arc<Mutex<Option<TcpStream>>>,
    pub accepted: Arc<AtomicUsize>,
}

impl Bridge {
    pub fn start(pty: &Path) -> Bridge {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap().to_string();
        let tty = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(pty)
            .unwrap();
        let client: Arc<Mutex<Option<TcpStream>>> = Arc::new(Mutex::new(None));
        let accepted = Arc::new(AtomicUsize::new(0));
        // PTY -> the current client (bytes with no client are dropped, as
        // ser2net does).
        let mut from_tty = tty.try_clone().unwrap();
        let to_client = client.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = from_tty.read(&mut buf) {
                if n == 0 {
                    break;
                }
                if let Some(c) = to_client.lock().unwrap().as_mut() {
                    c.write_all(&buf[..n]).ok();
                }
            }
        });
        let slot = client.clone();
        let count = accepted.clone();
        std::thread::spawn(move || {
            for conn in listener.incoming() {
                let Ok(conn) = conn else { break };
                conn.set_nodelay(true).ok();
                let mut from_client = conn.try_clone().unwrap();
                *slot.lock().unwrap() = Some(conn);
                count.fetch_add(1, Ordering::SeqCst);
                let mut to_tty = tty.try_clone().unwrap();
                std::thread::spawn(move || {
                    let mut buf = [0u8; 4096];
                    while let Ok(n) = from_client.read(&mut buf) {
                        if n == 0 || to_tty.write_all(&buf[..n]).is_err() {
                            break;
                        }
                    }
                });
            }
        });
        Bridge {
            addr,
            client,
            accepted,
        }
    }

    /// Drops the current connection (a network outage, ser2net restarted).
    pub fn drop_client(&self) {
        if let Some(c) = self.client.lock().unwrap().take() {
            c.shutdown(Shutdown::Both).ok();
        }
    }
}

#[test]
fn fast_travel_through_a_tcp_bridge_passes() {
    let dev = VirtualDevice::start("2", &[]);
    let bridge = Bridge::start(&dev.link);
    let dir = tempfile::tempdir().unwrap();
    let port = format!("tcp://{}", bridge.addr);
    let out = bench_on_port(&["run", "fast-travel", "--json"], &port, dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let doc: serde_json::Value =
        serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}\n{stderr}"));
    let r = runs(&doc);
    assert_eq!(r.len(), 1);
    assert_eq!(r[0]["errors"], serde_json::json!([]), "{stderr}");
    assert_eq!(r[0]["verdict"], "pass", "{stdout}\n{stderr}");
    assert_eq!(out.status.code(), Some(0));
    // The report names the remote port, with no baud rate (TCP has none).
    assert_eq!(r[0]["device"]["port"], port.as_str());
    assert_eq!(r[0]["device"]["kind"], "virtual");
    assert!(r[0]["device"]["baud"].is_null(), "{}", r[0]["device"]);
    assert_eq!(recordings(dir.path()).len(), 1);
    assert_eq!(bridge.accepted.load(Ordering::SeqCst), 1);
}

/// The connection drops during a campaign: the link reconnects through the
/// bridge and the next run passes, as after an unplugged adapter.
#[test]
fn a_dropped_tcp_connection_is_reconnected() {
    let dev = VirtualDevice::start("2", &[]);
    let bridge = Arc::new(Bridge::start(&dev.link));
    let dir = tempfile::tempdir().unwrap();
    let port = format!("tcp://{}", bridge.addr);
    let child = bench_on_port(
        &["run", "fast-travel", "--repeat", "3", "--json"],
        &port,
        dir.path(),
    )
    .spawn()
    .unwrap();
    // Once the first run is under way, cut the connection.
    let b = bridge.clone();
    let cutter = std::thread::spawn(move || {
        let t0 = std::time::Instant::now();
        while b.accepted.load(Ordering::SeqCst) == 0 && t0.elapsed().as_secs() < 20 {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        std::thread::sleep(std::time::Duration::from_millis(1500));
        b.drop_client();
    });
    let out = child.wait_with_output().unwrap();
    cutter.join().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let doc: serde_json::Value =
        serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}\n{stderr}"));
    let r = runs(&doc);
    assert_eq!(r.len(), 3, "{stdout}");
    for run in &r {
        println!("{}: {} {}", run["run_name"], run["verdict"], run["errors"]);
    }
    assert!(
        bridge.accepted.load(Ordering::SeqCst) >= 2,
        "no reconnect: {stderr}"
    );
    // The cut run is never a false pass; a later one passes again.
    assert_eq!(r[2]["verdict"], "pass", "{stdout}\n{stderr}");
    assert!(
        r.iter().any(|run| run["verdict"] != "pass"),
        "a run cut mid-way passed: {stdout}"
    );
}

/// Nothing listening, and RFC 2217: clear errors, exit 2.
#[test]
fn a_closed_tcp_port_and_rfc2217_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    // A port that was just free: nothing listens there.
    let addr = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let port = format!("tcp://{addr}");
    let out = bench_on_port(&["run", "fast-travel"], &port, dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&port) && stderr.contains("refused"),
        "{stderr}"
    );
    let out = bench_on_port(&["run", "fast-travel"], "rfc2217://lab:4001", dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("RFC 2217 is not supported"), "{stderr}");
}

/// The daemon on a remote port: it attaches through the bridge, runs a
/// client's request, and the report names the remote port and the device.
#[test]
fn the_daemon_serves_a_tcp_port_and_names_it_in_the_report() {
    let dev = VirtualDevice::start("3", &[]);
    let bridge = Bridge::start(&dev.link);
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("daemon.sock");
    let rec = dir.path().join("rec");
    let port = format!("tcp://{}", bridge.addr);
    let mut daemon = sledge_e2e::daemon(&port, &socket, &rec, &[], std::process::Stdio::inherit());
    let run = std::process::Command::new(sledge_e2e::bin())
        .args(["run", "fast-travel", "--daemon", "--json", "--out"])
        .arg(dir.path().join("out"))
        .env("SLEDGE_BENCH_SOCKET", &socket)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    let stop = std::process::Command::new(sledge_e2e::bin())
        .arg("stop")
        .env("SLEDGE_BENCH_SOCKET", &socket)
        .status()
        .unwrap();
    assert!(stop.success());
    daemon.wait().unwrap();
    let doc: serde_json::Value =
        serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}\n{stderr}"));
    let r = runs(&doc);
    assert_eq!(r.len(), 1, "{stdout}");
    assert_eq!(r[0]["verdict"], "pass", "{stdout}\n{stderr}");
    assert_eq!(r[0]["device"]["port"], port.as_str(), "{}", r[0]["device"]);
    assert_eq!(r[0]["device"]["kind"], "virtual");
    assert_eq!(doc["device"]["port"], port.as_str());
}
