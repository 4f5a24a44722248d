//! The one error type of the scenario layer. Every variant displays as one line, because the CLI
//! prints it as `error: {e}` and exits 2 (the README).

use std::fmt::Display;

/// Why a scenario, a faults file or a command-line override was rejected.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Something in a file: `FILE:LINE: KEY: what is wrong (got VALUE)`.
    #[error("{file}:{line}: {key}: {message}")]
    Invalid {
        file: String,
        /// 1-based.
        line: usize,
        /// Path form: `vehicle[2] ("AUV 3").spread_m`, `fault[0].channel`, `trigger.alpha`;
        /// `syntax` for TOML syntax errors.
        key: String,
        message: String,
    },
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    /// A command-line value that changes the scenario (`--seed`, `--duration`, `--set`).
    #[error("{option}: {message}")]
    Argument { option: String, message: String },
}

impl ScenarioError {
    pub(crate) fn invalid(file: &str, line: usize, key: &str, message: impl Display) -> Self {
        ScenarioError::Invalid {
            file: one_line(file),
            line,
            key: one_line(key),
            message: one_line(&message.to_string()),
        }
    }

    pub(crate) fn argument(option: &str, message: impl Display) -> Self {
        ScenarioError::Argument {
            option: one_line(option),
            message: one_line(&message.to_string()),
        }
    }

    /// The file the error is in (`None` for command-line values).
    #[cfg(test)]
    pub(crate) fn file(&self) -> Option<&str> {
        match self {
            ScenarioError::Invalid { file, .. } | ScenarioError::Io { file, .. } => Some(file),
            ScenarioError::Argument { .. } => None,
        }
    }

    /// The 1-based line, for errors inside a file.
    #[cfg(test)]
    pub(crate) fn line(&self) -> Option<usize> {
        match self {
            ScenarioError::Invalid { line, .. } => Some(*line),
            _ => None,
        }
    }

    /// The key path, for errors inside a file.
    #[cfg(test)]
    pub(crate) fn key(&self) -> Option<&str> {
        match self {
            ScenarioError::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}

/// Collapses every run of whitespace (newlines included) to one space, so that no message can
/// break the one-line contract, whatever a parser or a user-supplied name put into it.
pub(crate) fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}
