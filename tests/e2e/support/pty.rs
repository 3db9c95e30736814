//! A pseudo-terminal pair standing in for the OpenMote gateway's USB serial port: the test
//! writes gateway bytes into the master end, the daemon opens the slave through tokio-serial
//! by a stable symlink (like `/dev/serial/by-id/...`) that survives a close and reopen.

use std::io;
use std::path::{Path, PathBuf};

use tokio::io::AsyncWriteExt;

/// One simulated gateway: a pty pair and a stable path to its slave end.
pub struct PtyGateway {
    master: Option<tokio_serial::SerialStream>,
    // Held open so bytes written before the daemon opens the port are kept, not flushed.
    slave: Option<tokio_serial::SerialStream>,
    link: PathBuf,
    dir: PathBuf,
}

impl PtyGateway {
    /// Opens a pty pair and a symlink to its slave in a fresh directory named after `name`.
    pub fn new(name: &str) -> io::Result<Self> {
        let dir = super::scratch_dir(name)?;
        let link = dir.join("gateway");
        let mut gateway = PtyGateway {
            master: None,
            slave: None,
            link,
            dir,
        };
        gateway.reopen()?;
        Ok(gateway)
    }

    /// The stable path the daemon opens (a symlink to the current pty's slave).
    pub fn path(&self) -> &Path {
        &self.link
    }

    /// The scratch directory of this gateway (config files of the test can go there too).
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes all of `bytes` into the master end (as the gateway's UART would).
    pub async fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        let master = self
            .master
            .as_mut()
            .ok_or_else(|| io::Error::new(io::ErrorKind::NotConnected, "pty is closed"))?;
        master.write_all(bytes).await?;
        master.flush().await
    }

    /// [`PtyGateway::write_all`] bounded by 10 s; panics if the write fails or times out (the
    /// pty is full: the daemon is not reading).
    pub async fn write_bounded(&mut self, bytes: &[u8]) {
        tokio::time::timeout(std::time::Duration::from_secs(10), self.write_all(bytes))
            .await
            .expect("pty write timed out (is the daemon reading?)")
            .expect("pty write");
    }

    /// Closes both ends: the daemon's read sees the hang-up (a USB gateway unplugged).
    pub fn close(&mut self) {
        self.master = None;
        self.slave = None;
        let _ = std::fs::remove_file(&self.link);
    }

    /// Closes the current pty if open, opens a new pair and points the stable path at it
    /// (the gateway plugged back in).
    pub fn reopen(&mut self) -> io::Result<()> {
        self.close();
        let (inheritable_master, inheritable_slave) =
            serialport::TTYPort::pair().map_err(io::Error::other)?;
        let slave_path = serialport::SerialPort::name(&inheritable_slave)
            .ok_or_else(|| io::Error::other("pty slave has no name"))?;
        // `pair()` opens both ends without close-on-exec: a daemon binary spawned by another
        // test would inherit them and keep this pty alive after `close()`. Keep only
        // close-on-exec duplicates (F_DUPFD_CLOEXEC).
        let master = inheritable_master
            .try_clone_native()
            .map_err(io::Error::other)?;
        let slave = inheritable_slave
            .try_clone_native()
            .map_err(io::Error::other)?;
        drop((inheritable_master, inheritable_slave));
        let master = tokio_serial::SerialStream::try_from(master).map_err(io::Error::other)?;
        let slave = tokio_serial::SerialStream::try_from(slave).map_err(io::Error::other)?;
        // Replace the link atomically: create beside it, then rename over it.
        let tmp = self.dir.join("gateway.tmp");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&slave_path, &tmp)?;
        std::fs::rename(&tmp, &self.link)?;
        self.master = Some(master);
        self.slave = Some(slave);
        Ok(())
    }
}

impl Drop for PtyGateway {
    fn drop(&mut self) {
        self.close();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
