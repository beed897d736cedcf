//! Pseudo-terminals for the byte-level emulators: the emulator holds the master side, and the
//! real backend opens the slave side as if it were `/dev/rfcomm0` or `/dev/ttyUSB0`.
//!
//! The slave is put in raw mode (no echo, no line editing, no `\n` -> `\r\n`), so bytes pass
//! unchanged both ways, as on a serial line. Slave names (`/dev/pts/N`) change every time, so a
//! [`Pty`] can publish a stable name: a symlink to the slave, replacing a stale one left by an
//! earlier run, and removed again when the `Pty` is dropped. Unix only; not for production IO.

use crate::{Result, RigError};
use nix::fcntl::{FcntlArg, OFlag, fcntl};
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};
use std::fs::File;
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};

/// One pseudo-terminal pair. The slave side stays open too, so the master never sees a hangup
/// while no client has the device open (as a real port would not).
#[derive(Debug)]
pub struct Pty {
    master: File,
    /// Held, never read: keeps the terminal alive between clients.
    _slave: OwnedFd,
    slave_path: PathBuf,
    link: Option<PathBuf>,
}

fn io_error(file: &Path, error: impl Into<std::io::Error>) -> RigError {
    RigError::Io {
        file: file.to_path_buf(),
        error: error.into(),
    }
}

impl Pty {
    /// Opens a raw pseudo-terminal; with `link`, also creates `link` as a symlink to the slave
    /// device, replacing an existing symlink (a stale one from a crashed run) but never a file.
    pub fn open(link: Option<&Path>) -> Result<Pty> {
        let ptmx = Path::new("/dev/ptmx");
        let pair = nix::pty::openpty(
            None::<&nix::pty::Winsize>,
            None::<&nix::sys::termios::Termios>,
        )
        .map_err(|e| io_error(ptmx, e))?;
        let slave_path = nix::unistd::ttyname(&pair.slave).map_err(|e| io_error(ptmx, e))?;
        let mut termios = tcgetattr(&pair.slave).map_err(|e| io_error(&slave_path, e))?;
        cfmakeraw(&mut termios);
        tcsetattr(&pair.slave, SetArg::TCSANOW, &termios).map_err(|e| io_error(&slave_path, e))?;
        let mut pty = Pty {
            master: File::from(pair.master),
            _slave: pair.slave,
            slave_path,
            link: None,
        };
        if let Some(link) = link {
            publish(link, &pty.slave_path)?;
            pty.link = Some(link.to_path_buf());
        }
        Ok(pty)
    }

    /// The master side: what is written here is read from the device, and the other way round.
    pub fn master(&self) -> &File {
        &self.master
    }

    /// Makes reads and writes on the master return `WouldBlock` instead of waiting, so an
    /// emulator thread can watch its stop handle (and drop lines nobody reads, as a radio would).
    pub fn set_nonblocking(&self) -> Result<()> {
        let flags = fcntl(&self.master, FcntlArg::F_GETFL).map_err(|e| io_error(self.path(), e))?;
        let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
        fcntl(&self.master, FcntlArg::F_SETFL(flags)).map_err(|e| io_error(self.path(), e))?;
        Ok(())
    }

    /// The slave device (`/dev/pts/N`).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The name clients should open: the symlink if one was asked for, else the slave device.
    pub fn path(&self) -> &Path {
        self.link.as_deref().unwrap_or(&self.slave_path)
    }
}

/// Points `link` at `target`, atomically (a client never sees the name missing or half-made).
fn publish(link: &Path, target: &Path) -> Result<()> {
    if let Ok(meta) = std::fs::symlink_metadata(link)
        && !meta.file_type().is_symlink()
    {
        return Err(io_error(
            link,
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "exists and is not a symlink; not replacing it",
            ),
        ));
    }
    let name = link
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    let tmp = link.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    std::fs::remove_file(&tmp).ok();
    std::os::unix::fs::symlink(target, &tmp).map_err(|e| io_error(&tmp, e))?;
    std::fs::rename(&tmp, link).map_err(|e| {
        std::fs::remove_file(&tmp).ok();
        io_error(link, e)
    })
}

impl Drop for Pty {
    fn drop(&mut self) {
        // Remove the name only while it still points at this pty: another emulator may have
        // taken it over since.
        if let Some(link) = &self.link
            && std::fs::read_link(link).is_ok_and(|t| t == self.slave_path)
        {
            std::fs::remove_file(link).ok();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    #[test]
    fn bytes_pass_raw_both_ways_and_the_link_comes_and_goes() {
        let Ok(dir) = tempfile::tempdir() else {
            panic!("no temp dir")
        };
        let link = dir.path().join("rfcomm-test");
        // A stale link from an earlier run is replaced.
        std::os::unix::fs::symlink("/dev/null", &link).ok();
        let Ok(pty) = Pty::open(Some(link.as_path())) else {
            panic!("no pty")
        };
        assert_eq!(
            std::fs::read_link(&link).ok().as_deref(),
            Some(pty.slave_path())
        );
        assert_eq!(pty.path(), link);

        let Ok(mut client) = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&link)
        else {
            panic!("cannot open the slave")
        };
        let mut master = pty.master();
        assert!(master.write_all(b"a\nb\r\n").is_ok());
        let mut got = [0u8; 5];
        assert!(client.read_exact(&mut got).is_ok());
        assert_eq!(&got, b"a\nb\r\n", "no translation in raw mode");
        assert!(client.write_all(b"OK\n").is_ok());
        let mut back = [0u8; 3];
        assert!(master.read_exact(&mut back).is_ok());
        assert_eq!(&back, b"OK\n", "and no echo");

        drop(pty);
        assert!(std::fs::symlink_metadata(&link).is_err(), "link removed");
    }

    #[test]
    fn a_regular_file_is_not_clobbered() {
        let Ok(dir) = tempfile::tempdir() else {
            panic!("no temp dir")
        };
        let file = dir.path().join("ttyUSB0");
        assert!(std::fs::write(&file, b"keep").is_ok());
        match Pty::open(Some(file.as_path())) {
            Err(e) => assert!(e.to_string().contains("ttyUSB0"), "{e}"),
            Ok(_) => panic!("replaced a file"),
        }
        assert_eq!(std::fs::read(&file).ok().as_deref(), Some(&b"keep"[..]));
    }
}
