//! The error of one value that parsed but does not make sense, named by its dotted field
//! path; the file's loader ties it to the file ([`crate::config::ConfigError`]).

/// One invalid field of a configuration or file, before it is tied to its file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct FieldError {
    /// Dotted path of the field (`tracking.gain`, `subtasks[1].keyframe`).
    pub field: String,
    /// What is wrong with its value.
    pub problem: String,
}

impl FieldError {
    /// `field` is wrong because of `problem`.
    pub fn new(field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            problem: problem.into(),
        }
    }

    /// The same error for a field inside section `section` (`gain` → `tracking.gain`).
    pub fn within(self, section: &str) -> Self {
        Self {
            field: format!("{section}.{}", self.field),
            problem: self.problem,
        }
    }
}
/// `Ok` when `value` is a number in `lo..=hi`; else an error for `field` that names the range
/// (and `unit`). NaN is never in range.
pub fn in_range(field: &str, value: f64, lo: f64, hi: f64, unit: &str) -> Result<(), FieldError> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(FieldError::new(
            field,
            format!("must be {lo}–{hi}{unit}, got {value}"),
        ))
    }
}

/// `Ok` when `value` is a count in `lo..=hi`; else an error for `field` that names the range.
pub fn count_in_range(field: &str, value: usize, lo: usize, hi: usize) -> Result<(), FieldError> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(FieldError::new(
            field,
            format!("must be {lo}–{hi}, got {value}"),
        ))
    }
}
