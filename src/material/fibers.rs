//! Fiber populations: a set of unit directions with volume weights carried by one material point.
//!
//! Orientation averages are exact sums over the population (no closure approximation):
//! a_ij = Σ v p_i p_j and a4:D = Σ v (p·D·p) p⊗p (DESIGN §2). The population is moved affinely
//! by the flow, p ← FΔ p / |FΔ p| — Jeffery's equation in the limit of infinite aspect ratio
//! (Jeffery 1922; the seed paper's fiber update).
//!
//! The functions work on slices so that the element driver (one population) and the particle
//! solver (structure of arrays, N_p directions per particle) share one implementation.

use super::tensor::Sym3;
use glam::{DMat3, DVec3};

/// How fiber directions evolve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FiberUpdate {
    /// Affine motion with the incremental deformation gradient (default).
    Affine,
    /// Directions never change (for frozen-orientation checks).
    Frozen,
}

/// A fiber population owned by one material point (element driver, tests).
#[derive(Debug, Clone, PartialEq)]
pub struct FiberPopulation {
    /// Unit directions (dimensionless).
    pub directions: Vec<DVec3>,
    /// Volume weights, positive and summing to one.
    pub weights: Vec<f64>,
}

impl FiberPopulation {
    /// Builds a population, normalising directions to unit length and weights to sum one.
    /// The caller has validated that directions are non-zero and weights positive.
    pub fn new(directions: Vec<DVec3>, weights: Vec<f64>) -> Self {
        let mut p = FiberPopulation {
            directions,
            weights,
        };
        normalize_directions(&mut p.directions);
        normalize_weights(&mut p.weights);
        p
    }

    /// A single fiber along `p`.
    pub fn single(p: DVec3) -> Self {
        FiberPopulation::new(vec![p], vec![1.0])
    }

    pub fn len(&self) -> usize {
        self.directions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.directions.is_empty()
    }

    pub fn view(&self) -> Fibers<'_> {
        Fibers {
            directions: &self.directions,
            weights: &self.weights,
        }
    }

    /// The affine update in place (see [`affine_update`]).
    pub fn apply_affine(&mut self, f_inc: &DMat3) {
        affine_update(&mut self.directions, f_inc);
    }
}

/// A borrowed fiber population: N_p directions and their weights.
#[derive(Debug, Clone, Copy)]
pub struct Fibers<'a> {
    pub directions: &'a [DVec3],
    pub weights: &'a [f64],
}

impl Fibers<'_> {
    /// Second-order orientation tensor a = Σ v p⊗p (trace one).
    pub fn a2(&self) -> Sym3 {
        let mut a = Sym3::ZERO;
        for (p, &v) in self.directions.iter().zip(self.weights) {
            a += Sym3::dyad(*p) * v;
        }
        a
    }

    /// The contraction a4:D = Σ v (p·D·p) p⊗p, without forming the fourth-order tensor.
    pub fn a4_ddot(&self, d: Sym3) -> Sym3 {
        let mut s = Sym3::ZERO;
        for (p, &v) in self.directions.iter().zip(self.weights) {
            s += Sym3::dyad(*p) * (v * d.quad(*p));
        }
        s
    }

    /// Both a and a4:D in one pass over the population (the stress hot path).
    #[inline]
    pub fn a2_and_a4_ddot(&self, d: Sym3) -> (Sym3, Sym3) {
        let mut a = Sym3::ZERO;
        let mut s = Sym3::ZERO;
        for (p, &v) in self.directions.iter().zip(self.weights) {
            let pp = Sym3::dyad(*p);
            a += pp * v;
            s += pp * (v * d.quad(*p));
        }
        (a, s)
    }

    /// Component a_ijkl of the fourth-order orientation tensor (for tests and reports).
    pub fn a4(&self, i: usize, j: usize, k: usize, l: usize) -> f64 {
        self.directions
            .iter()
            .zip(self.weights)
            .map(|(p, &v)| v * p[i] * p[j] * p[k] * p[l])
            .sum()
    }
}

/// Affine update p ← FΔ p / |FΔ p| of every direction, renormalised each update (DESIGN §2).
#[inline]
pub fn affine_update(directions: &mut [DVec3], f_inc: &DMat3) {
    for p in directions.iter_mut() {
        *p = (*f_inc * *p).normalize();
    }
}

/// Scales every direction to unit length.
pub fn normalize_directions(directions: &mut [DVec3]) {
    for p in directions.iter_mut() {
        *p = p.normalize();
    }
}

/// Scales the weights so that they sum to exactly one (to round-off).
pub fn normalize_weights(weights: &mut [f64]) {
    let s: f64 = weights.iter().sum();
    for w in weights.iter_mut() {
        *w /= s;
    }
}
