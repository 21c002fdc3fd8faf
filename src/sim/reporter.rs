//! How a run tells what it is doing. The library never prints: it sends [`Event`]s to a
//! [`Reporter`] that the caller supplies (the binary prints them and draws a progress bar;
//! tests and studies pass `&()`, which drops them).

use super::preflight::Preflight;
use crate::sph::timestep::Binding;
use std::path::Path;

/// Where a run stands, sent after every step.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Simulated time, s.
    pub time: f64,
    /// The run's end time, s.
    pub end: f64,
    pub step: u64,
    /// The last step, s.
    pub dt: f64,
    pub binding: Binding,
    /// Wall-clock seconds since the run started.
    pub elapsed: f64,
}

/// Something a run reports.
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// What the run will cost, before it starts.
    Preflight(&'a Preflight),
    /// The run continues from a snapshot at time `time` (s), step `step`.
    Restart {
        path: &'a Path,
        time: f64,
        step: u64,
    },
    /// After every step.
    Progress(Progress),
    /// Something the user should know: a limit exceeded, a setting that may not do what was
    /// meant. Each is sent once.
    Warning(&'a str),
    /// The run is over (or stopped early): a progress display can go.
    Stopped,
    /// A run reached its end: `steps` steps to `time` (s) in `wall` seconds, at
    /// `particle_steps_per_second`, with the largest |volume error| `volume_error_max`;
    /// `out` is where its files are, when it wrote any.
    Finished {
        scene: &'a str,
        steps: u64,
        time: f64,
        wall: f64,
        particle_steps_per_second: f64,
        volume_error_max: f64,
        out: Option<&'a Path>,
    },
    /// A line of a study's progress.
    Line(&'a str),
}

/// Receives a run's events.
pub trait Reporter: Sync {
    fn report(&self, event: Event<'_>);
}

/// The silent reporter: drops every event.
impl Reporter for () {
    fn report(&self, _: Event<'_>) {}
}
