//! The scene's initial particles as points: the cubic lattice of the fill (cut by the symmetry
//! planes) and the initial velocity field. Geometry only; the engine is not involved.

use super::{Fill, Initial};
use crate::config::Domain;
use glam::DVec3;
use std::f64::consts::PI;

/// Lattice points of the fill, spacing dx, offset by dx/2 from the lower corner.
pub fn lattice(fill: &Fill, domain: &Domain, dx: f64) -> Vec<DVec3> {
    let (lo, hi) = fill.bounds();
    let size = hi - lo;
    let mut n = [0usize; 3];
    for a in 0..3 {
        let k = size[a] / dx;
        n[a] = if domain.periodic[a] {
            k.round() as usize
        } else {
            (k + 1e-9).floor() as usize
        }
        .max(1);
    }
    let mut pts = Vec::with_capacity(n[0] * n[1] * n[2]);
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let p = lo
                    + DVec3::new(
                        (i as f64 + 0.5) * dx,
                        (j as f64 + 0.5) * dx,
                        (k as f64 + 0.5) * dx,
                    );
                let inside = match *fill {
                    Fill::Box { .. } => true,
                    Fill::Cylinder { center, radius, .. } => {
                        let d = p - center;
                        d.x * d.x + d.y * d.y < radius * radius
                    }
                };
                if inside {
                    pts.push(p);
                }
            }
        }
    }
    pts
}

/// The lattice of a fill cut by the scene's symmetry planes: the points on the fluid side of
/// every symmetry wall (a scene models the part on one side of each mirror plane).
pub fn fill_lattice(
    fill: &Fill,
    domain: &Domain,
    dx: f64,
    walls: &[crate::walls::Wall],
) -> Vec<DVec3> {
    let mut x = lattice(fill, domain, dx);
    for w in walls.iter().filter(|w| w.symmetry) {
        x.retain(|p| w.probe(*p, 0.0).distance > 0.0);
    }
    x
}

/// The initial velocity at a position; `centre` is the centre of the fill, m.
pub fn initial_velocity(initial: &Initial, domain: &Domain, centre: DVec3, x: DVec3) -> DVec3 {
    let size = domain.size();
    let r = x - domain.min;
    match *initial {
        Initial::Rest => DVec3::ZERO,
        Initial::Extension { rate } => {
            let c = x - centre;
            DVec3::new(c.x, -0.5 * c.y, -0.5 * c.z) * rate
        }
        Initial::Uniform(v) => v,
        Initial::ShearWave { amplitude } => {
            DVec3::new(amplitude * (2.0 * PI * r.z / size.z).sin(), 0.0, 0.0)
        }
        Initial::TaylorGreen { amplitude } => {
            let k = 2.0 * PI / size.x;
            DVec3::new(
                amplitude * (k * r.x).sin() * (k * r.y).cos(),
                -amplitude * (k * r.x).cos() * (k * r.y).sin(),
                0.0,
            )
        }
    }
}
