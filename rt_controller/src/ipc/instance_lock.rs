//! One controller per link instance: `serve` and `record` hold an exclusive lock on
//! `$TMPDIR/osil/<instance>.controller.lock` while they publish on `osil/<instance>/…`, and a
//! second controller started on the same instance refuses, naming the first one's pid.
//!
//! The lock is the kernel's (`flock`), so it goes with the process however it ends: a
//! controller killed with `kill -9` leaves a file but no lock, and the next start takes it.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::PathBuf;

/// Why the instance could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum InstanceLockError {
    /// Another controller holds the instance.
    #[error("another rt_controller (pid {pid}) already serves link instance {instance:?} (lock {}); stop it, or give this one another [link] instance", lock.display())]
    Taken {
        /// The instance.
        instance: String,
        /// The holder's pid as it wrote it ("unknown" if unreadable).
        pid: String,
        /// The lock file.
        lock: PathBuf,
    },
    /// The lock file could not be made or locked.
    #[error("{}: cannot lock link instance {instance:?}: {problem}", lock.display())]
    Io {
        /// The instance.
        instance: String,
        /// The lock file.
        lock: PathBuf,
        /// What failed.
        problem: std::io::Error,
    },
}

/// The held lock of one instance; released when dropped (or when the process ends).
#[derive(Debug)]
pub struct InstanceLock {
    _file: File,
}

/// The lock file of `instance`.
pub fn lock_path(instance: &str) -> PathBuf {
    std::env::temp_dir()
        .join("osil")
        .join(format!("{instance}.controller.lock"))
}

impl InstanceLock {
    /// Takes `instance` for this process, or names the controller that has it.
    pub fn acquire(instance: &str) -> Result<Self, InstanceLockError> {
        let lock = lock_path(instance);
        let io = |problem| InstanceLockError::Io {
            instance: instance.to_string(),
            lock: lock.clone(),
            problem,
        };
        if let Some(dir) = lock.parent() {
            if !dir.is_dir() {
                std::fs::create_dir_all(dir).map_err(io)?;
                // Shared like /tmp (sticky, writable by all): another user's controller can
                // lock its own instances beside ours. Best effort: a failure changes nothing.
                let _ = std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o1777));
            }
        }
        let writable = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o666)
            .open(&lock);
        // Another user's lock file opens read-only: flock needs no write access, only our pid
        // then goes unwritten.
        let mut file = match writable {
            Ok(file) => file,
            Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
                File::open(&lock).map_err(io)?
            }
            Err(e) => return Err(io(e)),
        };
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut pid = String::new();
                let _ = file.read_to_string(&mut pid);
                let pid = pid.trim();
                return Err(InstanceLockError::Taken {
                    instance: instance.to_string(),
                    pid: if pid.is_empty() { "unknown" } else { pid }.to_string(),
                    lock,
                });
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        // The pid is for the next one's message only; the lock holds without it.
        let _ = file
            .set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| writeln!(file, "{}", std::process::id()));
        Ok(Self { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_with_the_first_ones_pid_until_it_lets_go() {
        let instance = format!("lock-test-{}", std::process::id());
        let first = InstanceLock::acquire(&instance).unwrap();
        let e = InstanceLock::acquire(&instance).unwrap_err();
        let text = e.to_string();
        assert!(
            matches!(&e, InstanceLockError::Taken { pid, .. } if *pid == std::process::id().to_string()),
            "{text}"
        );
        assert!(text.contains(&instance), "{text}");
        drop(first);
        let again = InstanceLock::acquire(&instance).unwrap();
        drop(again);
        let _ = std::fs::remove_file(lock_path(&instance));
    }
}
