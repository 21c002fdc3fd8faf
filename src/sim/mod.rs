//! The run driver above the engine: from a scene to a solver ([`setup`]), the cost before a run
//! ([`preflight`]), the step loop ([`run`]) with its typed history rows ([`history`]),
//! checkpoints ([`checkpoint`]), guards ([`monitors`]) and what it reports ([`reporter`]); the
//! throughput benchmark ([`bench`]).

pub mod bench;
pub mod checkpoint;
pub mod history;
pub mod monitors;
pub mod preflight;
pub mod reporter;
pub mod run;
pub mod setup;

pub use history::HistoryRow;
pub use preflight::{preflight, Preflight};
pub use reporter::{Event, Progress, Reporter};
pub use run::{run, run_with, RunOptions, RunOutcome};
