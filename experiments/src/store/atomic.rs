//! Atomic writes into the results folder, and the sweep of the temporary files that writers
//! killed mid-write leave behind.

use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically: to a temporary file in the same directory
/// (`.NAME.HOST-PID.tmp`), flushed to disk, then renamed over `path`. An interrupted write
/// leaves either the old file or the new one, never a torn file; a write that fails (a full
/// disk) removes its temporary file, and one left by a killed process is removed by
/// [`sweep_stale_temps`].
///
/// # Errors
/// The I/O error, with the path.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other("path has no file name"))?;
    let tmp = dir.join(format!(
        ".{}.{}-{}.tmp",
        name.to_string_lossy(),
        host(),
        std::process::id()
    ));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// This machine's host name (Linux: `/proc/sys/kernel/hostname`), so a shared folder's
/// temporary files name the machine whose process wrote them.
fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().replace(['/', '.'], "_"))
        .ok()
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "host".into())
}

/// Removes, anywhere under `root`, the temporary files of [`write_atomic`] left by processes
/// of this machine that no longer run (killed during a save). Files of live processes and of
/// other machines are left alone. Returns how many were removed.
///
/// # Errors
/// An unreadable folder.
pub fn sweep_stale_temps(root: &Path) -> std::io::Result<usize> {
    let suffix_host = format!(".{}-", host());
    let proc_known = Path::new("/proc/self").exists();
    let mut removed = 0;
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        };
        for entry in entries {
            let entry = entry?;
            let path = entry.path();
            if entry.file_type()?.is_dir() {
                stack.push(path);
                continue;
            }
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some(stem) = name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) else {
                continue;
            };
            let Some(at) = stem.rfind(&suffix_host) else {
                continue;
            };
            let Ok(pid) = stem[at + suffix_host.len()..].parse::<u32>() else {
                continue;
            };
            let alive = !proc_known || Path::new(&format!("/proc/{pid}")).exists();
            if !alive && std::fs::remove_file(&path).is_ok() {
                removed += 1;
            }
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("experiments-atomic-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn temps(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect()
    }

    #[test]
    fn a_failed_write_leaves_no_temporary_file() {
        let d = scratch("failed");
        // The rename fails: the target is a non-empty folder (an injected write error).
        let target = d.join("model.json");
        std::fs::create_dir_all(target.join("inside")).unwrap();
        assert!(write_atomic(&target, b"{}").is_err());
        assert!(temps(&d).is_empty(), "{:?}", temps(&d));
        write_atomic(&d.join("ok.json"), b"{}").unwrap();
        assert_eq!(std::fs::read(d.join("ok.json")).unwrap(), b"{}");
        assert!(temps(&d).is_empty());
    }

    #[test]
    fn sweeping_removes_dead_writers_temporaries_only() {
        let d = scratch("sweep");
        std::fs::create_dir_all(d.join("sub")).unwrap();
        // PID 0 never names a user process; our own PID is alive.
        let dead = d.join("sub").join(format!(".a.json.{}-0.tmp", host()));
        let live = d.join(format!(".b.json.{}-{}.tmp", host(), std::process::id()));
        let other_host = d.join(".c.json.elsewhere-0.tmp");
        for p in [&dead, &live, &other_host] {
            std::fs::write(p, b"x").unwrap();
        }
        assert_eq!(sweep_stale_temps(&d).unwrap(), 1);
        assert!(!dead.exists() && live.exists() && other_host.exists());
    }
}
