//! The demonstration trajectory file `trajectory.csv`: one row per frame with the frame
//! index, time, `O_T_EE` (16 numbers, row-major) and the gripper width.
//!
//! The writer appends and fsyncs every row, so a crash loses at most the row in flight; the
//! reader accepts a file whose last line was cut off mid-write and reports that it did.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;

use crate::se3::{isometry_from_rows, isometry_to_rows};

/// The header line of `trajectory.csv`.
pub const TRAJECTORY_HEADER: &str =
    "index,t_s,T00,T01,T02,T03,T10,T11,T12,T13,T20,T21,T22,T23,T30,T31,T32,T33,gripper_width_m";

/// One recorded frame of the arm: when, where the flange was, how wide the gripper was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoSample {
    /// Frame index (matches `frames/<index>.*`).
    pub index: u64,
    /// Time since the recording started (s).
    pub t_s: f64,
    /// `O_T_EE` at that time.
    pub pose: Isometry3<f64>,
    /// Gripper opening (m).
    pub gripper_width_m: f64,
}

/// A problem in a trajectory file, naming the file, the line and the column.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// The file could not be opened or read.
    #[error("{}: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A row is malformed.
    #[error("{}: line {line}, column `{column}`: {message}", file.display())]
    Row {
        /// The file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The column's header name.
        column: String,
        /// What is wrong.
        message: String,
    },
    /// The file holds no samples.
    #[error("{}: no samples", file.display())]
    Empty {
        /// The file.
        file: PathBuf,
    },
}

/// Samples read from a trajectory file, and whether its last line was cut off.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// The complete rows, in file order.
    pub samples: Vec<DemoSample>,
    /// True when the final line had no newline (a write interrupted by a crash) and was skipped.
    pub truncated_tail: bool,
}

fn column_name(i: usize) -> &'static str {
    TRAJECTORY_HEADER.split(',').nth(i).unwrap_or("?")
}

fn parse_row(file: &Path, line_no: usize, line: &str) -> Result<DemoSample, TrajectoryError> {
    let err = |col: usize, message: String| TrajectoryError::Row {
        file: file.to_path_buf(),
        line: line_no,
        column: column_name(col).to_string(),
        message,
    };
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if fields.len() != 19 {
        return Err(err(
            fields.len().min(18),
            format!("expected 19 columns, found {}", fields.len()),
        ));
    }
    let mut numbers = [0.0f64; 19];
    for (i, f) in fields.iter().enumerate() {
        numbers[i] = f
            .parse::<f64>()
            .map_err(|_| err(i, format!("`{f}` is not a number")))?;
        if !numbers[i].is_finite() {
            return Err(err(i, format!("`{f}` is not finite")));
        }
    }
    if numbers[0] < 0.0 || numbers[0].fract() != 0.0 {
        return Err(err(0, format!("`{}` is not a frame index", fields[0])));
    }
    let rows: [[f64; 4]; 4] =
        std::array::from_fn(|r| std::array::from_fn(|c| numbers[2 + 4 * r + c]));
    let pose =
        isometry_from_rows(&rows).map_err(|e| err(2, format!("O_T_EE is not a pose: {e}")))?;
    let width = numbers[18];
    if width < 0.0 {
        return Err(err(18, format!("negative gripper width {width}")));
    }
    Ok(DemoSample {
        index: numbers[0] as u64,
        t_s: numbers[1],
        pose,
        gripper_width_m: width,
    })
}

/// Reads `trajectory.csv`; times must not decrease.
pub fn read_trajectory(path: &Path) -> Result<Trajectory, TrajectoryError> {
    let io = |source| TrajectoryError::Io {
        file: path.to_path_buf(),
        source,
    };
    let text = crate::bounded::read_text(path, crate::bounded::MAX_TRAJECTORY_BYTES).map_err(io)?;
    let truncated_tail = !text.is_empty() && !text.ends_with('\n');
    let mut lines: Vec<&str> = text.lines().collect();
    if truncated_tail {
        lines.pop();
    }
    let mut samples = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        let line_no = i + 1;
        if line.trim().is_empty() || (i == 0 && line.starts_with("index")) {
            continue;
        }
        let sample = parse_row(path, line_no, line)?;
        if let Some(prev) = samples.last().map(|s: &DemoSample| s.t_s) {
            if sample.t_s < prev {
                return Err(TrajectoryError::Row {
                    file: path.to_path_buf(),
                    line: line_no,
                    column: "t_s".into(),
                    message: format!("time goes backwards ({} after {prev})", sample.t_s),
                });
            }
        }
        samples.push(sample);
    }
    if samples.is_empty() {
        return Err(TrajectoryError::Empty {
            file: path.to_path_buf(),
        });
    }
    Ok(Trajectory {
        samples,
        truncated_tail,
    })
}

/// Appends rows to `trajectory.csv`, fsyncing each so a crash keeps every row written.
pub struct TrajectoryWriter {
    file: File,
}

impl TrajectoryWriter {
    /// Creates (or appends to) the file, writing the header when the file is new.
    pub fn open(path: &Path) -> std::io::Result<Self> {
        let mut file = OpenOptions::new().create(true).append(true).open(path)?;
        if file.metadata()?.len() == 0 {
            writeln!(file, "{TRAJECTORY_HEADER}")?;
            file.sync_data()?;
        }
        Ok(Self { file })
    }

    /// Appends one sample and flushes it to disk.
    pub fn append(&mut self, s: &DemoSample) -> std::io::Result<()> {
        let rows = isometry_to_rows(&s.pose);
        let mut line = format!("{},{}", s.index, s.t_s);
        for v in rows.iter().flatten() {
            line.push(',');
            line.push_str(&v.to_string());
        }
        line.push(',');
        line.push_str(&s.gripper_width_m.to_string());
        line.push('\n');
        self.file.write_all(line.as_bytes())?;
        self.file.sync_data()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("osil-demo-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("trajectory.csv")
    }

    fn sample(i: u64) -> DemoSample {
        DemoSample {
            index: i,
            t_s: i as f64 / 30.0,
            pose: Isometry3::new(
                Vector3::new(0.3, 0.01 * i as f64, 0.4),
                Vector3::new(3.1, 0.0, 0.1),
            ),
            gripper_width_m: 0.08,
        }
    }

    #[test]
    fn written_rows_read_back_exactly() {
        let path = tmp("roundtrip");
        let _ = std::fs::remove_file(&path);
        let mut w = TrajectoryWriter::open(&path).unwrap();
        for i in 0..5 {
            w.append(&sample(i)).unwrap();
        }
        let t = read_trajectory(&path).unwrap();
        assert_eq!(t.samples.len(), 5);
        assert!(!t.truncated_tail);
        assert_eq!(t.samples[3].pose, sample(3).pose);
    }

    #[test]
    fn a_row_cut_off_mid_write_is_skipped_not_fatal() {
        let path = tmp("truncated");
        let _ = std::fs::remove_file(&path);
        let mut w = TrajectoryWriter::open(&path).unwrap();
        w.append(&sample(0)).unwrap();
        w.append(&sample(1)).unwrap();
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        write!(f, "2,0.066,1,0,0").unwrap();
        let t = read_trajectory(&path).unwrap();
        assert_eq!(t.samples.len(), 2);
        assert!(t.truncated_tail);
    }

    #[test]
    fn malformed_rows_name_line_and_column() {
        let path = tmp("bad");
        std::fs::write(
            &path,
            format!("{TRAJECTORY_HEADER}\n0,0.0,1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1,abc\n"),
        )
        .unwrap();
        let e = read_trajectory(&path).unwrap_err().to_string();
        assert!(
            e.contains("line 2") && e.contains("gripper_width_m") && e.contains("abc"),
            "{e}"
        );
        std::fs::write(&path, "0,0.0,2,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1,0.08\n").unwrap();
        let e = read_trajectory(&path).unwrap_err().to_string();
        assert!(e.contains("not a pose"), "{e}");
    }
}
