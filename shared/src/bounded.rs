//! Reading a file whole, but never more of it than its format can sensibly hold: a config,
//! a `camera.json` or a trajectory that is gigabytes long (a sparse file, a wrong path) is
//! refused before it is read, instead of filling the memory.

use std::io::Read;
use std::path::Path;

/// Largest TOML config, `camera.json`, `meta.json`, `hand_eye.json` or answer file (1 MiB).
pub const MAX_SMALL_FILE_BYTES: u64 = 1 << 20;
/// Largest `plan.json` (16 MiB).
pub const MAX_PLAN_BYTES: u64 = 16 << 20;
/// Largest `trajectory.csv` (512 MiB: hours of samples at the arm's 1 kHz).
pub const MAX_TRAJECTORY_BYTES: u64 = 512 << 20;

/// Reads `path` as UTF-8 text if it holds at most `max_bytes`; a longer file is an
/// `InvalidData` error that says how long it is and what the most is.
pub fn read_text(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    let file = std::fs::File::open(path)?;
    let len = file.metadata()?.len();
    let too_long = |len: u64| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("is {len} bytes long; the most this file may hold is {max_bytes} bytes"),
        )
    };
    if len > max_bytes {
        return Err(too_long(len));
    }
    let mut text = String::with_capacity(len as usize);
    // A file that grows while it is read is still cut at the limit.
    file.take(max_bytes + 1).read_to_string(&mut text)?;
    if text.len() as u64 > max_bytes {
        return Err(too_long(text.len() as u64));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_over_the_limit_is_refused_before_it_is_read() {
        let dir = std::env::temp_dir().join(format!("osil-bounded-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("big.csv");
        let file = std::fs::File::create(&path).unwrap();
        // Sparse: 4 GiB long, nothing on disk.
        file.set_len(4 << 30).unwrap();
        let e = read_text(&path, 1 << 20).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert!(e.to_string().contains("4294967296 bytes"), "{e}");
        std::fs::write(&path, "index,t_s\n").unwrap();
        assert_eq!(read_text(&path, 1 << 20).unwrap(), "index,t_s\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
