//! From a validated scene to a solver: the scene's lattice fill ([`crate::scene::lattice`]),
//! masses from the density, the scene's fiber population on every particle and the initial
//! velocity field.

use crate::error::{Error, Result};
use crate::scene::lattice::{fill_lattice, initial_velocity};
use crate::scene::{Fill, Scene, SceneSetup, SphSetup};
use crate::sph::particles::Particles;
use crate::sph::solver::Solver;
use glam::DVec3;
use rand::{Rng, SeedableRng};

/// Builds the particles of an SPH scene.
pub fn particles(scene: &Scene, setup: &SphSetup) -> Particles {
    let mut x = fill_lattice(&setup.fill, &setup.domain, setup.dx, &setup.walls);
    if setup.jitter > 0.0 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(setup.seed);
        let amp = setup.jitter * setup.dx;
        for p in x.iter_mut() {
            let d = DVec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            *p = setup.domain.wrap(*p + d * amp);
        }
    }
    let n = x.len();
    let rho0 = scene.material.density;
    let m = rho0 * setup.dx.powi(3);
    let (np, dirs, w) = match &scene.fibers {
        Some(f) => {
            let np = f.population.len();
            let mut d = Vec::with_capacity(n * np);
            let mut ww = Vec::with_capacity(n * np);
            let mut rng = f
                .random
                .map(|r| (r, rand_chacha::ChaCha8Rng::seed_from_u64(r.seed)));
            for _ in 0..n {
                match rng.as_mut() {
                    Some((r, g)) => {
                        for _ in 0..r.count {
                            let a: f64 = g.random_range(-r.half_angle..=r.half_angle);
                            d.push(DVec3::new(a.cos(), a.sin(), 0.0));
                        }
                    }
                    None => d.extend_from_slice(&f.population.directions),
                }
                ww.extend_from_slice(&f.population.weights);
            }
            (np, d, ww)
        }
        None => (0, vec![], vec![]),
    };
    // The centre of the fill: the mean of the lattice (exact for a symmetric fill).
    let centre = x.iter().copied().sum::<DVec3>() / x.len().max(1) as f64;
    let v = x
        .iter()
        .map(|p| initial_velocity(&setup.initial, &setup.domain, centre, *p))
        .collect();
    // A hydrostatic reference starts in the penalty law's equilibrium:
    // P = ρ0 |g| (y_top − y), J = 1 − P/K, ρ = ρ0/J.
    let rho: Vec<f64> = match (setup.reference, setup.fill) {
        (Some(crate::scene::schema::ReferenceName::Hydrostatic), Fill::Box { max, .. }) => {
            let g = setup.solver.gravity.length();
            x.iter()
                .map(|p| rho0 / (1.0 - rho0 * g * (max.y - p.y) / scene.material.bulk_modulus))
                .collect()
        }
        _ => vec![rho0; n],
    };
    Particles::new(x, v, m, rho0, rho, np, dirs, w)
}

/// The SPH part of a scene, or a usage error.
pub fn sph_setup(scene: &Scene) -> Result<&SphSetup> {
    match &scene.setup {
        SceneSetup::Sph(s) => Ok(s),
        _ => Err(Error::Usage(format!(
            "`{}` is not a particle scene (kind = \"sph\")",
            scene.name
        ))),
    }
}

/// A solver ready to run the scene.
pub fn solver(scene: &Scene) -> Result<Solver> {
    let setup = sph_setup(scene)?;
    let p = particles(scene, setup);
    if p.is_empty() {
        return Err(Error::invalid(
            "geometry",
            "the fill holds no particle at this particles.dx",
        ));
    }
    Ok(Solver::with_walls(
        p,
        setup.domain,
        scene.material,
        setup.solver.clone(),
        setup.walls.clone(),
    ))
}

/// Estimated memory of a run's heap, bytes, for `particles` with `np` fibers each, `nw` walls
/// and `neighbors_with_skin` list entries a particle (the wall ghosts, and the implicit step's
/// pairs, are counted by the preflight on the built solver): the particles' storage, the
/// passes' scratch and the Verlet lists, and at their peak a rebuild's new lists beside the
/// old and the snapshot writer, [`SNAPSHOT_WRITE_FACTOR`] times the file.
pub fn memory_estimate(particles: usize, np: usize, nw: usize, neighbors_with_skin: f64) -> u64 {
    // Scratch a particle: the gradient pass's B, M⁻¹ of the fluid alone, the stick extension's
    // matrix (3 × 72), its density rate, volume error and flag (17); the force pass's stress
    // (48); the step's move, shift and its Jacobian (40); the lists' build positions (24); the
    // walls' forces (24 nw) and the stick fractions beyond the first wall's (8 (nw − 1)).
    let scratch = 3 * 72 + 17 + 48 + 40 + 24 + 24 * nw + 8 * nw.saturating_sub(1);
    let per = Particles::bytes_per_particle(np) + scratch;
    let lists = 4.0 * neighbors_with_skin;
    let snapshot = SNAPSHOT_WRITE_FACTOR
        * crate::output::snapshot::Snapshot::bytes_per_particle(np, nw) as f64;
    (particles as f64 * (per as f64 + 2.0 * lists + snapshot)) as u64
}

/// The snapshot writer holds the fields' flat copies, the datasets' bytes, their chunks through
/// the Fletcher32 filter and the file's (hdf5-pure builds the file in memory): 3.5 times the
/// file at its peak before the filter (heaptrack, seed-resolution disk: 180 MB for a 51.6 MB
/// file), 6.0 times with it (`tests/alloc.rs`'s counting allocator on the 4-across disk: a
/// 23.9 MB peak, of which 8.1 MB the solver's, for a 2.6 MB file); 6.5 with a margin for
/// other wall and fiber counts.
pub const SNAPSHOT_WRITE_FACTOR: f64 = 6.5;
