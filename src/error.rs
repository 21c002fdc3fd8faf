//! Errors are values: every failure a user can cause is an [`Error`] with a message that names
//! the field, the value and what is allowed.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The scene text is not valid TOML.
    #[error("{source_name}: TOML syntax error: {message}")]
    Syntax {
        source_name: String,
        message: String,
    },

    /// A key that the scene schema does not know.
    #[error("unknown key `{path}`{hint}")]
    UnknownKey { path: String, hint: String },

    /// A required key is absent.
    #[error("missing key `{path}`{why}")]
    MissingKey { path: String, why: String },

    /// A value of the wrong type or shape.
    #[error("`{path}`: {message}")]
    Invalid { path: String, message: String },

    /// A value outside its allowed range.
    #[error("`{path}` = {value} is out of range: allowed {allowed}")]
    Range {
        path: String,
        value: String,
        allowed: String,
    },

    /// A bad `KEY=VALUE` override (the command line's `--set`).
    #[error("override `{arg}`: {message}")]
    Override { arg: String, message: String },

    /// A scene name that is neither a built-in scene nor a readable file.
    #[error("no built-in scene or file named `{name}`; built-in scenes: {available}")]
    UnknownScene { name: String, available: String },

    /// An I/O failure on a named file.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },

    /// An implicit step whose velocity solve did not converge within its budget, after its
    /// retries with smaller steps.
    #[error("the implicit solve failed at step {step} (t = {time} s): {message}")]
    SolveFailed {
        step: u64,
        time: f64,
        message: String,
    },

    /// A run that produced a non-finite or exploding state.
    #[error("run diverged at step {step} (t = {time} s): {message}")]
    Diverged {
        step: u64,
        time: f64,
        message: String,
    },

    /// A panic in the step (a worker thread's, carried to the run loop by rayon): a bug, not
    /// bad input. The run keeps its history and its snapshots so far.
    #[error("internal error at step {step} (t = {time} s), in the {pass} pass: {message}; the history so far is in history.csv and the last good snapshot is kept (restart from it); please report this")]
    Panicked {
        step: u64,
        time: f64,
        pass: &'static str,
        message: String,
    },

    /// A panic outside a run's step (reading, setting up, writing, drawing): a bug, not bad
    /// input; what was written before it stays as it was. `message` says where (`setting up
    /// the run: …`, `at step N (t = …), between steps: …`, `at the end of the run (step N,
    /// t = …): …` or `outside a run: …`) and holds the panic's own message.
    #[error("internal error {message}; please report this")]
    Internal { message: String },

    /// A run stopped by SIGINT or SIGTERM, with its last snapshot and summary written.
    #[error("stopped by {signal} at step {step} (t = {time} s): the last snapshot is {}; `--restart` from it continues the run bit for bit", snapshot.display())]
    Interrupted {
        signal: &'static str,
        /// The signal's number (the exit status is 128 + it).
        signo: i32,
        step: u64,
        time: f64,
        snapshot: PathBuf,
    },

    /// A snapshot file that is truncated, foreign or does not fit the scene.
    #[error("snapshot {}: {message}", path.display())]
    Snapshot { path: PathBuf, message: String },

    /// A run that went beyond one of the scene's `[limits]` with `action = "error"`.
    #[error("{0}")]
    Limit(String),

    /// A failure while drawing a chart.
    #[error("plot {}: {message}", path.display())]
    Plot { path: PathBuf, message: String },

    /// An output file that could not be encoded (HDF5).
    #[error("HDF5 encoding failed: {message}")]
    Hdf5 { message: String },

    /// A command used with a scene of the wrong kind.
    #[error("{0}")]
    Usage(String),
}

impl Error {
    pub fn range(path: impl Into<String>, value: f64, allowed: impl Into<String>) -> Self {
        Error::Range {
            path: path.into(),
            value: format!("{value}"),
            allowed: allowed.into(),
        }
    }

    pub fn invalid(path: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            path: path.into(),
            message: message.into(),
        }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// Process exit code: 2 for bad input, 1 for failures during a run (I/O, encoding, a
    /// diverged run, an exceeded limit, a panic), 128 + the signal for a run a signal stopped.
    pub fn exit_code(&self) -> u8 {
        match self {
            // 130 for SIGINT, 143 for SIGTERM, as a shell reports a process the signal ended.
            Error::Interrupted { signo, .. } => (128 + signo).clamp(1, 255) as u8,
            Error::Io { .. }
            | Error::Diverged { .. }
            | Error::Panicked { .. }
            | Error::Internal { .. }
            | Error::SolveFailed { .. }
            | Error::Plot { .. }
            | Error::Hdf5 { .. }
            | Error::Limit(_) => 1,
            _ => 2,
        }
    }
}

/// The panics the hook [`quiet_panics`] saw and no caught payload has claimed yet: each one's
/// message and where it happened (`file:line:column`); the last few only.
static PANICS: std::sync::Mutex<Vec<(String, String)>> = std::sync::Mutex::new(Vec::new());

/// The text of a panic's payload (a `&str` or a `String`, as `panic!` makes).
fn payload_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Replaces the default panic hook, which prints `thread '…' panicked at …` to stderr, with one
/// that keeps each panic's message and location for the named error ([`Error::Panicked`],
/// [`Error::Internal`]) the command line prints instead. With `RUST_BACKTRACE` set (and not
/// `0`), the default hook prints as well (for a bug report).
pub fn quiet_panics() {
    let default = std::panic::take_hook();
    let verbose = std::env::var_os("RUST_BACKTRACE").is_some_and(|v| v != "0");
    std::panic::set_hook(Box::new(move |info| {
        if let Some(l) = info.location() {
            let mut seen = PANICS.lock().unwrap_or_else(|e| e.into_inner());
            if seen.len() >= 16 {
                seen.remove(0);
            }
            seen.push((
                payload_text(info.payload()),
                format!("{}:{}:{}", l.file(), l.line(), l.column()),
            ));
        }
        if verbose {
            default(info);
        }
    }));
}

/// The message of a caught panic's payload, with where it happened when [`quiet_panics`] saw
/// a panic with that message (of several worker threads' panics, the one rayon carried).
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    let text = payload_text(payload);
    let mut seen = PANICS.lock().unwrap_or_else(|e| e.into_inner());
    let at = seen
        .iter()
        .rposition(|(m, _)| *m == text)
        .map(|i| seen[i].1.clone());
    seen.clear();
    match at {
        Some(at) => format!("{text} (at {at})"),
        None => text,
    }
}

/// The fault `FIBERSPH_INJECT_PANIC=PLACE:STEP` asks for, for the reliability tests: the panic
/// message when `place` (a pass of the step; `snapshot`, half-way through writing the
/// snapshot of that step; `finish`, at the end of a run that ended at that step) is reached at
/// `step`, else None (always None when the variable is unset or malformed; read once).
pub(crate) fn injected_fault(place: &str, step: u64) -> Option<String> {
    static FAULT: std::sync::OnceLock<Option<(String, u64)>> = std::sync::OnceLock::new();
    let (p, s) = FAULT
        .get_or_init(|| {
            let v = std::env::var("FIBERSPH_INJECT_PANIC").ok()?;
            let (p, s) = v.rsplit_once(':')?;
            Some((p.to_string(), s.trim().parse().ok()?))
        })
        .as_ref()?;
    (p == place && *s == step).then(|| format!("injected fault (FIBERSPH_INJECT_PANIC={p}:{s})"))
}
