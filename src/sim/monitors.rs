//! The run's guards (DESIGN §6 and the scene's `[limits]`): the volume error of every history
//! row, and at the end the inertia of a mass-scaled run, leaks, pairing and tearing. Each
//! returns the message of an exceeded limit; the run warns or stops as the scene asks.

use super::history::HistoryRow;
use crate::analysis::Arrangement;
use crate::scene::{Limits, DEFAULT_SHIFTING};

/// A pair of particles closer than this (× dx) has collapsed: the pairing warning needs one.
pub const COLLAPSED_PAIR: f64 = 0.1;

/// The volume error of a row beyond `limits.volume_error`.
pub fn volume(row: &HistoryRow, limits: &Limits) -> Option<String> {
    (row.volume_error.abs() > limits.volume_error).then(|| {
        format!(
            "volume error {:.2}% at t = {:e} s (step {}) exceeds limits.volume_error = {}%: the penalty bulk modulus is low for this stress level (raise material.bulk_modulus)",
            100.0 * row.volume_error,
            row.time,
            row.step,
            100.0 * limits.volume_error
        )
    })
}

/// The inertia monitor: kinetic energy against the viscous work done so far (trapezoid over
/// the history rows), the largest value after the first tenth of the run (before that the work
/// is still near zero); mass scaling is acceptable while this stays small. Returns
/// (viscous work J, the largest ratio).
pub fn inertia(history: &[HistoryRow], end: f64) -> (f64, f64) {
    let mut work = 0.0;
    let mut ratio = 0.0f64;
    for w in history.windows(2) {
        work += 0.5 * (w[0].viscous_power + w[1].viscous_power) * (w[1].time - w[0].time);
        if work > 0.0 && w[1].time >= 0.1 * end {
            ratio = ratio.max(w[1].kinetic_energy / work);
        }
    }
    (work, ratio)
}

/// What the end of a run exceeded.
pub struct EndState {
    /// Kinetic energy / viscous work ([`inertia`]).
    pub kinetic_to_viscous: f64,
    pub mass_scaling: f64,
    pub leaks: u64,
    pub arrangement: Arrangement,
    /// Pieces of the fluid at the start.
    pub fragments_start: usize,
    /// The run's shifting coefficient.
    pub shifting: f64,
}

/// The messages of every limit the end of a run exceeded.
pub fn at_end(e: &EndState, limits: &Limits) -> Vec<String> {
    let mut beyond = Vec::new();
    if e.kinetic_to_viscous > limits.kinetic_to_viscous && e.mass_scaling > 1.0 {
        beyond.push(format!(
            "kinetic energy / viscous work = {:.3} exceeds limits.kinetic_to_viscous = {}: the scaled inertia is not negligible with time.mass_scaling = {} (lower it)",
            e.kinetic_to_viscous, limits.kinetic_to_viscous, e.mass_scaling
        ));
    }
    if e.leaks as i64 > limits.leaks {
        beyond.push(format!(
            "{} particles were found outside the mold or inside a tool (limits.leaks = {}): a tool moves too fast for the contact (lower its speed or refine particles.dx)",
            e.leaks, limits.leaks
        ));
    }
    // Pairing: many close pairs and at least one collapsed pair. Either alone is not enough: an
    // affine squeeze to h0/h = 2 brings half of the lattice to dx/2 without pairing it, and the
    // disk fill's clumping leaves a few coincident pairs among 8–9% close ones.
    let a = &e.arrangement;
    let (close, closest) = (a.close_pair_fraction, a.min_pair_distance_over_dx);
    if close > limits.close_pairs && closest < COLLAPSED_PAIR {
        beyond.push(format!(
            "{:.1}% of the particles have a neighbour closer than dx/2 at the end (limits.close_pairs = {}) and the closest pair is {closest:.2e} dx (below {COLLAPSED_PAIR} dx): the particles have paired; raise sph.hourglass (1.0 keeps pairs apart at h = 2 dx) or lower sph.h_factor",
            100.0 * close,
            limits.close_pairs,
        ));
    }
    if a.fragments > e.fragments_start {
        beyond.push(format!(
            "the fluid is in {} pieces at the end ({} at the start): groups of particles separated beyond the kernel support, the tensile instability of a stretching flow; this run has sph.shifting = {} (the default {DEFAULT_SHIFTING} keeps the free extension of a bar whole, 50 lets it tear)",
            a.fragments, e.fragments_start, e.shifting
        ));
    }
    beyond
}
