//! The virtual device's end of a pseudo-terminal pair.
//!
//! We keep only the master open. On Linux a master with no slave open
//! reports `POLLHUP` and its reads fail with `EIO`: that is how we know that
//! no host is connected, and why we never wait on the master while nobody is
//! (the poll would return at once, forever).

use std::io;
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};

use nix::errno::Errno;
use nix::fcntl::{fcntl, FcntlArg, OFlag};
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use nix::pty::openpty;
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};

use crate::VirtualError;

/// An open PTY master in non-blocking mode.
#[derive(Debug)]
pub(crate) struct Pty {
    master: OwnedFd,
    slave_path: PathBuf,
}

/// What a non-blocking read found.
pub(crate) enum ReadOutcome {
    Data(usize),
    /// Nothing to read right now.
    Empty,
    /// No slave open (host closed the port or never opened it).
    Hangup,
}

impl Pty {
    /// A new pair with the slave in raw mode (no echo, no line discipline,
    /// 8 bits), so a host that opens it without configuring it still sees
    /// the bytes unchanged.
    pub fn open() -> Result<Self, VirtualError> {
        let pair = openpty(None, None).map_err(|e| VirtualError::Pty("openpty", e))?;
        let mut t = tcgetattr(&pair.slave).map_err(|e| VirtualError::Pty("tcgetattr", e))?;
        cfmakeraw(&mut t);
        tcsetattr(&pair.slave, SetArg::TCSANOW, &t)
            .map_err(|e| VirtualError::Pty("tcsetattr", e))?;
        let slave_path = nix::unistd::ttyname(pair.slave.as_fd())
            .map_err(|e| VirtualError::Pty("ttyname", e))?;
        let flags = fcntl(pair.master.as_raw_fd(), FcntlArg::F_GETFL)
            .map_err(|e| VirtualError::Pty("fcntl", e))?;
        let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
        fcntl(pair.master.as_raw_fd(), FcntlArg::F_SETFL(flags))
            .map_err(|e| VirtualError::Pty("fcntl", e))?;
        // Closing our slave fd: from now on only a host holds it open.
        drop(pair.slave);
        Ok(Self {
            master: pair.master,
            slave_path,
        })
    }

    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// Whether a host holds the slave open (and, when `want_write`, whether
    /// the master would accept a write); waits up to `timeout_ms` for input
    /// or writability only while connected.
    pub fn wait(&self, want_write: bool, timeout_ms: u16) -> io::Result<Readiness> {
        let mut events = PollFlags::POLLIN;
        if want_write {
            events |= PollFlags::POLLOUT;
        }
        // First a non-blocking look: HUP means nobody is connected.
        let mut fds = [PollFd::new(self.master.as_fd(), events)];
        poll(&mut fds, PollTimeout::ZERO).map_err(io::Error::from)?;
        let r = fds[0].revents().unwrap_or(PollFlags::empty());
        if r.contains(PollFlags::POLLHUP) {
            return Ok(Readiness::Disconnected);
        }
        if !r.intersects(PollFlags::POLLIN | PollFlags::POLLOUT) && timeout_ms > 0 {
            let mut fds = [PollFd::new(self.master.as_fd(), events)];
            match poll(&mut fds, PollTimeout::from(timeout_ms)) {
                Ok(_) | Err(Errno::EINTR) => {}
                Err(e) => return Err(e.into()),
            }
            let r = fds[0].revents().unwrap_or(PollFlags::empty());
            if r.contains(PollFlags::POLLHUP) {
                return Ok(Readiness::Disconnected);
            }
            return Ok(Readiness::Connected {
                readable: r.contains(PollFlags::POLLIN),
                writable: r.contains(PollFlags::POLLOUT),
            });
        }
        Ok(Readiness::Connected {
            readable: r.contains(PollFlags::POLLIN),
            writable: r.contains(PollFlags::POLLOUT),
        })
    }

    pub fn read(&self, buf: &mut [u8]) -> io::Result<ReadOutcome> {
        match nix::unistd::read(self.master.as_raw_fd(), buf) {
            Ok(0) => Ok(ReadOutcome::Hangup),
            Ok(n) => Ok(ReadOutcome::Data(n)),
            Err(Errno::EAGAIN) | Err(Errno::EINTR) => Ok(ReadOutcome::Empty),
            Err(Errno::EIO) => Ok(ReadOutcome::Hangup),
            Err(e) => Err(e.into()),
        }
    }

    /// Writes what the master takes now; `Ok(0)` when it is full.
    pub fn write(&self, buf: &[u8]) -> io::Result<usize> {
        match nix::unistd::write(&self.master, buf) {
            Ok(n) => Ok(n),
            Err(Errno::EAGAIN) | Err(Errno::EINTR) => Ok(0),
            Err(Errno::EIO) => Err(io::Error::new(
                io::ErrorKind::BrokenPipe,
                "pty slave closed",
            )),
            Err(e) => Err(e.into()),
        }
    }
}

/// Result of [`Pty::wait`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Readiness {
    Disconnected,
    Connected { readable: bool, writable: bool },
}

/// Points `link` at `target`, replacing an existing link atomically; a
/// regular file, folder or anything else but a symlink at `link` is left
/// alone and refused (R9: `--link` never deletes a user's file).
pub(crate) fn point_link(link: &Path, target: &Path) -> Result<(), VirtualError> {
    let in_the_way =
        |p: &Path| std::fs::symlink_metadata(p).is_ok_and(|m| !m.file_type().is_symlink());
    if in_the_way(link) {
        return Err(VirtualError::Link(
            link.to_path_buf(),
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "something that is not a symlink is there; not replacing it (choose another --link path)",
            ),
        ));
    }
    let tmp = link.with_file_name(format!(
        ".{}.tmp-{}",
        link.file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("sledge"),
        std::process::id()
    ));
    if !in_the_way(&tmp) {
        let _ = std::fs::remove_file(&tmp);
    }
    std::os::unix::fs::symlink(target, &tmp)
        .map_err(|e| VirtualError::Link(link.to_path_buf(), e))?;
    std::fs::rename(&tmp, link).map_err(|e| VirtualError::Link(link.to_path_buf(), e))
}

/// Removes `link` if it is a symlink (never a regular file someone put there).
pub(crate) fn remove_link(link: &Path) {
    if let Ok(m) = std::fs::symlink_metadata(link) {
        if m.file_type().is_symlink() {
            let _ = std::fs::remove_file(link);
        }
    }
}
