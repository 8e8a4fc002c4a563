//! Helpers for the end-to-end tests in `tests/tests/`: build and locate the
//! real `sledge-bench` binary, start `sledge-bench virtual` on a PTY, run
//! commands and read their JSON.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The `sledge-bench` binary, built once per test process with the same
/// profile as the tests.
pub fn bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        escargot::CargoBuild::new()
            .package("sledge-bench")
            .bin("sledge-bench")
            .current_release()
            .run()
            .expect("building sledge-bench")
            .path()
            .to_path_buf()
    })
}

/// `sledge-bench virtual` as a child process, reachable at a stable symlink.
pub struct VirtualDevice {
    child: Child,
    stdin: Option<ChildStdin>,
    pub link: PathBuf,
    _dir: tempfile::TempDir,
}

impl VirtualDevice {
    /// Starts the device at `speed` (`max` or a factor) and waits for its PTY.
    pub fn start(speed: &str, extra: &[&str]) -> VirtualDevice {
        let dir = tempfile::tempdir().expect("tempdir");
        let link = dir.path().join("tty");
        let mut child = Command::new(bin())
            .arg("virtual")
            .args(["--speed", speed, "--link"])
            .arg(&link)
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawning sledge-bench virtual");
        let stdout = child.stdout.take().expect("stdout");
        // First line: "device: /dev/pts/N".
        let mut line = String::new();
        BufReader::new(stdout)
            .read_line(&mut line)
            .expect("virtual device output");
        assert!(line.starts_with("device:"), "unexpected output {line:?}");
        let deadline = Instant::now() + Duration::from_secs(10);
        while !link.exists() {
            assert!(
                Instant::now() < deadline,
                "no PTY link at {}",
                link.display()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        let stdin = child.stdin.take();
        VirtualDevice {
            child,
            stdin,
            link,
            _dir: dir,
        }
    }

    /// The device process, for SIGSTOP/SIGCONT fault injection.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn port(&self) -> String {
        self.link.display().to_string()
    }

    /// Sends a stdin hook line (`unplug MS`, `garbage N`, `reset`).
    pub fn hook(&mut self, line: &str) {
        let stdin = self.stdin.as_mut().expect("stdin open");
        writeln!(stdin, "{line}").expect("writing hook");
        stdin.flush().expect("flushing hook");
    }
}

impl Drop for VirtualDevice {
    fn drop(&mut self) {
        // Our own child, by its id.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Exit status and stdout/stderr of one `sledge-bench` invocation.
pub struct Output {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

impl Output {
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.stdout).unwrap_or_else(|e| {
            panic!(
                "stdout is not JSON ({e}):\n{}\n{}",
                self.stdout, self.stderr
            )
        })
    }
}

/// `sledge-bench ARGS --port PORT --out OUT`, not started: no daemon
/// (a socket that cannot exist), stdout and stderr piped.
pub fn bench_on_port(args: &[&str], port: &str, out: &Path) -> Command {
    let mut c = Command::new(bin());
    c.args(args)
        .args(["--port", port, "--out"])
        .arg(out)
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/e2e.sock")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

/// Runs `sledge-bench ARGS` to completion.
pub fn sledge(args: &[&str]) -> Output {
    sledge_env(args, &[])
}

/// [`sledge`] with `vars` set on top of the test's environment.
pub fn sledge_env(args: &[&str], vars: &[(&str, &str)]) -> Output {
    let out = Command::new(bin())
        .args(args)
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/sledge-bench-e2e.sock")
        .envs(vars.iter().copied())
        .output()
        .expect("running sledge-bench");
    Output {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// The runs of a JSON report (`{"runs": [...]}` or a bare array).
pub fn runs(report: &serde_json::Value) -> Vec<serde_json::Value> {
    match report {
        serde_json::Value::Array(a) => a.clone(),
        v => v["runs"].as_array().cloned().unwrap_or_default(),
    }
}

/// `.mcap` files in `dir`, sorted by name (= by start time).
pub fn recordings(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .expect("tests/ has a parent")
}

/// Runs a reader script (node or python3) over `files`; one JSON object per
/// file, as the script prints them. Panics with the script's output when
/// it cannot run (readers not installed: `cargo xtask setup`).
fn reader(program: &str, script: &Path, files: &[PathBuf]) -> (bool, Vec<serde_json::Value>) {
    reader_with(program, script, files.iter().cloned(), files.len())
}

/// Foxglove's TypeScript reader (`McapIndexedReader` + `readMessages`, in
/// `tests/js/read-mcap.mjs`): every message, checked against its schema.
pub fn foxglove_read(files: &[PathBuf]) -> Vec<serde_json::Value> {
    let (ok, lines) = reader("node", &repo_root().join("tests/js/read-mcap.mjs"), files);
    for l in &lines {
        assert_eq!(
            l["problems"],
            serde_json::json!([]),
            "Foxglove's reader: {l}"
        );
    }
    assert!(ok, "read-mcap.mjs failed: {lines:?}");
    lines
}

/// Python's `mcap` reader (`tests/py/read_mcap.py`).
pub fn python_read(files: &[PathBuf]) -> Vec<serde_json::Value> {
    let (ok, lines) = reader("python3", &repo_root().join("tests/py/read_mcap.py"), files);
    for l in &lines {
        assert_eq!(l["problems"], serde_json::json!([]), "Python's reader: {l}");
    }
    assert!(ok, "read_mcap.py failed: {lines:?}");
    lines
}

/// `xmllint --schema tests/xsd/junit-10.xsd FILE`: Jenkins' JUnit schema.
/// Returns xmllint's verdict and its output.
pub fn junit_xsd_check(file: &Path) -> (bool, String) {
    let out = Command::new("xmllint")
        .arg("--noout")
        .arg("--schema")
        .arg(repo_root().join("tests/xsd/junit-10.xsd"))
        .arg(file)
        .output()
        .unwrap_or_else(|e| panic!("cannot run xmllint (run `cargo xtask setup`): {e}"));
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Validates JSON files against the JSON Schema at `schema` (Ajv, node).
pub fn json_schema_check(schema: &Path, files: &[PathBuf]) -> Vec<serde_json::Value> {
    let (_, lines) = reader_with(
        "node",
        &repo_root().join("tests/js/validate-json.mjs"),
        std::iter::once(schema.to_path_buf()).chain(files.iter().cloned()),
        files.len(),
    );
    lines
}

fn reader_with(
    program: &str,
    script: &Path,
    args: impl Iterator<Item = PathBuf>,
    expect: usize,
) -> (bool, Vec<serde_json::Value>) {
    let out = Command::new(program)
        .arg(script)
        .args(args)
        .current_dir(script.parent().expect("script dir"))
        .output()
        .unwrap_or_else(|e| panic!("cannot run {program} (run `cargo xtask setup`): {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).expect("script output is JSON"))
        .collect();
    assert_eq!(
        lines.len(),
        expect,
        "{program} {}: {stdout}\n{}\n(run `cargo xtask setup` to install the readers)",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), lines)
}

/// Waits (at most 10 s) until `path` exists: a socket, a PTY link.
pub fn wait_for(path: &Path, what: &str) {
    let deadline = Instant::now() + Duration::from_secs(10);
    while !path.exists() {
        assert!(Instant::now() < deadline, "{what} never appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `sledge-bench daemon --port PORT --socket SOCKET --out OUT EXTRA…`,
/// started and listening; its stderr as given, stdout discarded.
pub fn daemon(port: &str, socket: &Path, out: &Path, extra: &[&str], stderr: Stdio) -> Child {
    let child = Command::new(bin())
        .args(["daemon", "--port", port])
        .args(extra)
        .arg("--socket")
        .arg(socket)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .expect("spawning sledge-bench daemon");
    wait_for(socket, "daemon socket");
    child
}

/// A full disk for `cmd`: its files cannot grow past `bytes`, like ENOSPC
/// without filling a real disk. SIGXFSZ is left at its default action
/// (death): the binary itself must survive it (R5) and see EFBIG.
pub fn full_disk_at(cmd: &mut Command, bytes: u64) -> &mut Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: between fork and exec only async-signal-safe calls.
    unsafe {
        cmd.pre_exec(move || {
            nix::sys::signal::signal(
                nix::sys::signal::Signal::SIGXFSZ,
                nix::sys::signal::SigHandler::SigDfl,
            )
            .map_err(std::io::Error::from)?;
            nix::sys::resource::setrlimit(nix::sys::resource::Resource::RLIMIT_FSIZE, bytes, bytes)
                .map_err(std::io::Error::from)
        })
    }
}
