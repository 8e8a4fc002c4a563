//! Where the daemon's socket lives and who may use it. The socket carries
//! run plans one way and verdicts the other, so both ends check the other:
//! the socket sits in a directory only this user can write (mode 0700), the
//! client talks only to a socket it owns served by a process of its own
//! uid (`SO_PEERCRED`), and the daemon answers only its own user.

use std::fs;
use std::io;
use std::os::unix::fs::{DirBuilderExt, FileTypeExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use tokio::net::UnixStream;

/// Environment variable naming the socket (overrides the default).
pub const SOCKET_ENV: &str = "SLEDGE_BENCH_SOCKET";

/// Socket file name inside the per-user directory.
const SOCKET_NAME: &str = "sledge-bench.sock";

#[derive(Debug, thiserror::Error)]
pub enum SocketError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error(
        "{path}: owned by uid {owner}, not by you (uid {me}); refusing it (another user may be \
         impersonating the daemon). Remove it, or set {SOCKET_ENV}"
    )]
    NotOwned { path: PathBuf, owner: u32, me: u32 },
    #[error(
        "{path}: directory mode {mode:o} lets other users replace the socket; the daemon needs a \
         directory only you can write (mode 0700; XDG_RUNTIME_DIR, or set {SOCKET_ENV})"
    )]
    OpenDirectory { path: PathBuf, mode: u32 },
    #[error("{path}: not a directory (a symlink or file is in the way); refusing it")]
    NotADirectory { path: PathBuf },
    #[error("{path}: exists and is not a socket; refusing to delete it")]
    NotASocket { path: PathBuf },
    #[error("daemon socket {path}: served by uid {peer}, not by you (uid {me}); refusing it")]
    PeerNotOwner { path: PathBuf, peer: u32, me: u32 },
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> SocketError + '_ {
    move |source| SocketError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// This process's effective uid.
pub fn my_uid() -> u32 {
    nix::unistd::geteuid().as_raw()
}

/// The socket path: `$SLEDGE_BENCH_SOCKET`, else
/// `$XDG_RUNTIME_DIR/sledge-bench.sock`, else
/// `$TMPDIR/sledge-bench-<uid>/sledge-bench.sock` (a private directory the
/// daemon creates with mode 0700 and both ends check). When another user
/// made that directory first, or its mode lets others in (R20), it is
/// said once on stderr and `~/.cache/sledge-bench/` is used instead, by the
/// daemon and its clients alike.
pub fn default_socket() -> PathBuf {
    if let Some(p) = std::env::var_os(SOCKET_ENV) {
        return PathBuf::from(p);
    }
    match std::env::var_os("XDG_RUNTIME_DIR") {
        Some(d) if !d.is_empty() => PathBuf::from(d).join(SOCKET_NAME),
        _ => socket_dir().join(SOCKET_NAME),
    }
}

/// `$TMPDIR/sledge-bench-<uid>`.
pub fn private_dir() -> PathBuf {
    std::env::temp_dir().join(format!("sledge-bench-{}", my_uid()))
}

/// `$HOME/.cache/sledge-bench`: where the socket goes when the private
/// directory in `$TMPDIR` is taken (an absolute `$HOME` only).
pub fn fallback_dir() -> Option<PathBuf> {
    let home = PathBuf::from(std::env::var_os("HOME")?);
    home.is_absolute()
        .then(|| home.join(".cache").join("sledge-bench"))
}

/// Why [`private_dir`] cannot hold the socket (someone else's, a symlink or
/// file, open to others), if it exists and cannot.
pub fn private_dir_problem() -> Option<SocketError> {
    let dir = private_dir();
    match fs::symlink_metadata(&dir) {
        Err(e) if e.kind() == io::ErrorKind::NotFound => None,
        Err(e) => Some(io_err(&dir)(e)),
        Ok(_) => check_dir(&dir).err(),
    }
}

/// The directory of the default socket: the private one, or the fallback
/// when the private one is unfit (said once per process).
fn socket_dir() -> PathBuf {
    static TOLD: std::sync::Once = std::sync::Once::new();
    let Some(problem) = private_dir_problem() else {
        return private_dir();
    };
    match fallback_dir() {
        Some(f) => {
            TOLD.call_once(|| {
                crate::note!(
                    "warning: {problem}\nusing {} for the daemon socket instead",
                    f.display()
                )
            });
            f
        }
        // No home to go to: the daemon reports the problem when it binds.
        None => private_dir(),
    }
}

/// `path` (whose metadata is `m`) belongs to this user.
fn check_owner(path: &Path, m: &fs::Metadata) -> Result<(), SocketError> {
    let me = my_uid();
    if m.uid() != me {
        return Err(SocketError::NotOwned {
            path: path.to_path_buf(),
            owner: m.uid(),
            me,
        });
    }
    Ok(())
}

/// A directory fit to hold the socket: a real directory (not a symlink),
/// owned by this user, writable by nobody else.
fn check_dir(dir: &Path) -> Result<(), SocketError> {
    let m = fs::symlink_metadata(dir).map_err(io_err(dir))?;
    if !m.file_type().is_dir() {
        return Err(SocketError::NotADirectory {
            path: dir.to_path_buf(),
        });
    }
    check_owner(dir, &m)?;
    let mode = m.mode() & 0o7777;
    if mode & 0o022 != 0 {
        return Err(SocketError::OpenDirectory {
            path: dir.to_path_buf(),
            mode,
        });
    }
    Ok(())
}

/// Daemon side, before `bind`: makes the private directory if that is
/// where the socket goes, checks the directory, and removes a stale socket
/// of ours (nothing else: a file, or someone else's socket, is refused).
/// `Ok(true)` if a daemon already answers there.
pub async fn prepare_bind(path: &Path) -> Result<bool, SocketError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if dir == private_dir() || Some(&dir) == fallback_dir().as_ref() {
        if let Some(parent) = dir.parent() {
            fs::create_dir_all(parent).map_err(io_err(parent))?;
        }
        match fs::DirBuilder::new().mode(0o700).create(&dir) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(io_err(&dir)(e)),
        }
    }
    check_dir(&dir)?;
    match fs::symlink_metadata(path) {
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(io_err(path)(e)),
        Ok(m) => {
            if !m.file_type().is_socket() {
                return Err(SocketError::NotASocket {
                    path: path.to_path_buf(),
                });
            }
            check_owner(path, &m)?;
            if UnixStream::connect(path).await.is_ok() {
                return Ok(true);
            }
            // Ours, and nobody listens: left by a killed daemon.
            fs::remove_file(path).map_err(io_err(path))?;
            Ok(false)
        }
    }
}

/// Daemon side, after `bind`: only the owner may connect.
pub fn restrict(path: &Path) -> Result<(), SocketError> {
    fs::set_permissions(path, fs::Permissions::from_mode(0o600)).map_err(io_err(path))
}

/// Whether a peer of uid `peer` may talk to a process of uid `me`.
pub fn same_user(peer: u32, me: u32) -> bool {
    peer == me
}

/// Client side: the socket file, if there is one, must be ours.
/// `Ok(false)` when there is no socket at all (no daemon).
pub fn check_socket_file(path: &Path) -> Result<bool, SocketError> {
    match fs::symlink_metadata(path) {
        Err(e)
            if matches!(
                e.kind(),
                io::ErrorKind::NotFound | io::ErrorKind::NotADirectory
            ) =>
        {
            Ok(false)
        }
        Err(e) => Err(io_err(path)(e)),
        Ok(m) => {
            check_owner(path, &m)?;
            if !m.file_type().is_socket() {
                return Err(SocketError::NotASocket {
                    path: path.to_path_buf(),
                });
            }
            Ok(true)
        }
    }
}

/// Client side, once connected: the process serving it must be ours.
pub fn check_peer(stream: &UnixStream, path: &Path) -> Result<(), SocketError> {
    let cred = stream.peer_cred().map_err(io_err(path))?;
    let me = my_uid();
    if !same_user(cred.uid(), me) {
        return Err(SocketError::PeerNotOwner {
            path: path.to_path_buf(),
            peer: cred.uid(),
            me,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn the_private_directory_is_made_0700_and_checked() {
        let base = tempfile::tempdir().unwrap();
        let dir = base.path().join("d");
        fs::DirBuilder::new().mode(0o700).create(&dir).unwrap();
        let sock = dir.join("s.sock");
        assert!(!prepare_bind(&sock).await.unwrap());
        // World-writable (like /tmp itself): refused.
        fs::set_permissions(&dir, fs::Permissions::from_mode(0o1777)).unwrap();
        assert!(matches!(
            prepare_bind(&sock).await,
            Err(SocketError::OpenDirectory { .. })
        ));
        // A symlink in place of the directory: refused.
        let link = base.path().join("l");
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        assert!(matches!(
            check_dir(&link),
            Err(SocketError::NotADirectory { .. })
        ));
    }

    #[tokio::test]
    async fn prepare_bind_never_deletes_what_is_not_a_stale_socket_of_ours() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("precious.txt");
        fs::write(&file, "keep me").unwrap();
        assert!(matches!(
            prepare_bind(&file).await,
            Err(SocketError::NotASocket { .. })
        ));
        assert_eq!(fs::read_to_string(&file).unwrap(), "keep me");
        // A stale socket of ours is removed; a live one is reported.
        let sock = dir.path().join("d.sock");
        let live = tokio::net::UnixListener::bind(&sock).unwrap();
        assert!(prepare_bind(&sock).await.unwrap(), "a daemon answers");
        drop(live);
        assert!(!prepare_bind(&sock).await.unwrap());
        assert!(!sock.exists());
    }

    #[test]
    fn only_the_same_user_passes() {
        assert!(same_user(1000, 1000));
        assert!(!same_user(1001, 1000));
        assert!(!same_user(0, 1000));
    }

    #[test]
    fn a_missing_socket_means_no_daemon() {
        assert!(!check_socket_file(Path::new("/nonexistent/x.sock")).unwrap());
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("f");
        fs::write(&f, "").unwrap();
        assert!(matches!(
            check_socket_file(&f),
            Err(SocketError::NotASocket { .. })
        ));
    }
}
