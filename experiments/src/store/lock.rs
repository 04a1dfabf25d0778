//! One writer per results folder and shard: OS advisory locks on lock files in the folder.
//!
//! The locks are the standard library's `File::lock` / `File::try_lock` (`flock` on Linux), so
//! the operating system releases them when the process exits, however it exits (`kill -9`
//! included), and no stale lock is ever left to clean up by hand.
//!
//! * `<out>/.config.lock` is held, waiting if need be, while a run compares its configuration
//!   with the folder's `config.json` and writes it: two runs started at the same moment cannot
//!   both find the folder empty.
//! * `<out>/.writer-I-of-N.lock` is held for the whole run of shard I/N (`0-of-1` unsharded)
//!   and refused when another process holds it: the message names the folder and the process
//!   (PID, host, command line, start time), which the holder writes into the file. With `--wait`
//!   (a cluster task that may land beside a duplicate of itself) it is waited for instead, and
//!   the task then resumes from what the holder finished. Shards of one configuration run side
//!   by side; two runs of the same shard never write at once.
//!
//! `report` takes no lock: it reads only files that are written atomically.

use crate::store::Shard;
use anyhow::{Context, Result, bail};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The writer lock of one shard, held until dropped.
#[derive(Debug)]
pub struct WriterLock {
    _file: File,
    path: PathBuf,
}

impl WriterLock {
    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

fn open(path: &Path) -> Result<File> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating results folder {}", dir.display()))?;
    }
    OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .with_context(|| format!("opening lock file {}", path.display()))
}

/// Takes the writer lock of `shard` in `root`: waiting for the holder to finish when `wait`,
/// else failing with a message naming the process that holds it.
///
/// # Errors
/// Another process holds it (and `wait` is false); the folder cannot be created.
pub fn writer(root: &Path, shard: Shard, wait: bool) -> Result<WriterLock> {
    let path = root.join(format!(".writer-{}-of-{}.lock", shard.index, shard.count));
    let mut file = open(&path)?;
    let taken = if wait {
        file.lock().map_err(TryLockError::Error)
    } else {
        file.try_lock()
    };
    match taken {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            bail!(
                "{} is being written by another process ({}); wait for it to finish or use another --out",
                root.display(),
                if holder.is_empty() {
                    "its details are not written yet"
                } else {
                    holder
                }
            );
        }
        Err(TryLockError::Error(e)) => {
            return Err(e).with_context(|| format!("locking {}", path.display()));
        }
    }
    let args: Vec<String> = std::env::args().collect();
    let since = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let me = format!(
        "pid {} on {}, `{}`, since unix time {since}",
        std::process::id(),
        std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map_or_else(|_| "this host".into(), |h| h.trim().to_string()),
        args.join(" ")
    );
    file.set_len(0)
        .and_then(|_| file.rewind())
        .and_then(|_| file.write_all(me.as_bytes()))
        .and_then(|_| file.flush())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(WriterLock { _file: file, path })
}

/// Runs `f` holding the folder's configuration lock (waiting for another process's check to
/// finish).
///
/// # Errors
/// The lock cannot be taken, or whatever `f` returns.
pub fn with_config_lock<T>(root: &Path, f: impl FnOnce() -> Result<T>) -> Result<T> {
    let path = root.join(".config.lock");
    let file = open(&path)?;
    file.lock()
        .with_context(|| format!("locking {}", path.display()))?;
    let out = f();
    let _ = file.unlock();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_of_a_shard_is_refused_and_other_shards_are_not() {
        let root = std::env::temp_dir().join(format!("experiments-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let held = writer(&root, Shard::ALL, false).unwrap();
        // A second open file description conflicts even within one process (flock semantics).
        let e = writer(&root, Shard::ALL, false).unwrap_err().to_string();
        assert!(
            e.contains("another process") && e.contains(&format!("pid {}", std::process::id())),
            "{e}"
        );
        let other = writer(&root, Shard { index: 1, count: 2 }, false).unwrap();
        // A waiting writer gets the lock once the holder lets go.
        let waiter = std::thread::spawn({
            let root = root.clone();
            move || writer(&root, Shard::ALL, true).map(|_| ())
        });
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(
            !waiter.is_finished(),
            "the waiting writer went ahead of the holder"
        );
        drop(held);
        waiter.join().unwrap().unwrap();
        writer(&root, Shard::ALL, false).unwrap();
        drop(other);
        assert_eq!(with_config_lock(&root, || Ok(7)).unwrap(), 7);
    }
}
