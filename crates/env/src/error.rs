/// What can go wrong inside an environment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EnvError {
    /// The action is outside `0..n_actions`.
    #[error("action {action} is out of range: the environment has {n_actions} actions")]
    InvalidAction { action: usize, n_actions: usize },
    /// `step` was called after the episode ended, without a `reset`.
    #[error("step called on a finished episode: call reset first")]
    EpisodeOver,
    /// A configuration value is out of its range.
    #[error("invalid value for `{key}`: {message}")]
    InvalidConfig { key: String, message: String },
    /// A BGM input file is malformed.
    #[error("{file}:{line}: {problem}")]
    Csv {
        file: String,
        line: usize,
        problem: CsvProblem,
    },
    /// A BGM input file, or a cached calibration, cannot be read.
    #[error("cannot read {file}: {message}")]
    ReadFile { file: String, message: String },
    /// A file cannot be written.
    #[error("cannot write {file}: {message}")]
    WriteFile { file: String, message: String },
    /// An SMC pulse onset is not after the one before it.
    #[error("SMC onset {index} at {onset_ms} ms is not after the previous one at {previous_ms} ms")]
    SmcOnsetNotIncreasing {
        index: usize,
        previous_ms: f64,
        onset_ms: f64,
    },
    /// An SMC pulse onset is negative or not finite.
    #[error("SMC onset {index} at {onset_ms} ms: onsets must be finite and >= 0")]
    SmcOnsetOutOfRange { index: usize, onset_ms: f64 },
    /// A DBS frequency is negative, not finite, or so high that pulses would overlap.
    #[error("DBS frequency {frequency_hz} Hz is outside 0..={max_hz} Hz")]
    InvalidDbsFrequency { frequency_hz: f64, max_hz: f64 },
    /// A batched BGM step got inputs for a different number of networks.
    #[error("got {found} DBS currents for a batch of {expected} networks")]
    LaneCountMismatch { expected: usize, found: usize },
}

/// What is wrong with a line of a BGM input file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CsvProblem {
    /// The first line is not the expected header.
    #[error("header is `{found}`, expected `{expected}`")]
    Header { expected: String, found: String },
    /// A row has the wrong number of cells.
    #[error("{found} columns, expected {expected}")]
    ColumnCount { expected: usize, found: usize },
    /// A cell is not a number.
    #[error("column {column}: `{text}` is not a number")]
    NotANumber { column: String, text: String },
    /// A cell is NaN or infinite.
    #[error("column {column}: {value} is not a finite number")]
    NotFinite { column: String, value: f64 },
    /// An SMC onset is not after the one on the line before.
    #[error("onset {onset_ms} ms is not after the previous onset {previous_ms} ms")]
    OnsetNotIncreasing { previous_ms: f64, onset_ms: f64 },
    /// An SMC onset is negative.
    #[error("onset {onset_ms} ms is negative")]
    OnsetNegative { onset_ms: f64 },
    /// The file has a header but no data rows (or nothing at all).
    #[error("no data rows")]
    NoRows,
}
