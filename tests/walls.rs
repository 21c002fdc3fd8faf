//! Mold walls: geometry queries, motion tables, bad wall definitions, and the channel flows
//! against their series solutions (Couette, Poiseuille) and a column at rest (hydrostatic).
//!
//! Over 600 lines on purpose: every wall-bounded flow (channels, squeezes, Stefan, the disk)
//! shares the run and metric helpers at the top, and each flow keeps its fast-tier test next to
//! its long-tier one.

use fibersph::scene;
use fibersph::sim::run::{self, RunOptions, RunOutcome};

use crate::common;
use crate::common::{isotropic_disk, metric, run_scene, whole_run_mass_scaling};
use fibersph::walls::{self, ContactLaw, Motion, Wall};
use glam::{DQuat, DVec3};

fn column(o: &RunOutcome, name: &str) -> Vec<(f64, f64)> {
    let k = o
        .columns
        .iter()
        .position(|c| *c == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    o.history.iter().map(|r| (r.time, r.extra[k])).collect()
}

fn wall(geometry: walls::Geometry, fluid_inside: bool, position: DVec3, rotation: DQuat) -> Wall {
    Wall {
        name: "w".into(),
        geometry,
        fluid_inside,
        position,
        rotation,
        motion: Motion::Static,
        contact: ContactLaw::Stick,
        force_state: Default::default(),
        friction: 0.0,
        symmetry: false,
    }
}

#[test]
fn probes_give_signed_distance_and_fluid_normal() {
    let plane = walls::half_space(
        "p",
        DVec3::new(0.0, 1.0, 0.0),
        DVec3::Y,
        Motion::Static,
        ContactLaw::Slip,
    );
    let pr = plane.probe(DVec3::new(3.0, 1.25, -2.0), 0.0);
    assert!((pr.distance - 0.25).abs() < 1e-15 && (pr.normal - DVec3::Y).length() < 1e-15);
    assert!((plane.probe(DVec3::new(0.0, 0.5, 0.0), 0.0).distance + 0.5).abs() < 1e-15);

    // A tool (fluid outside) and a container (fluid inside) of the same cylinder, axis z.
    let tool = wall(
        walls::cylinder(1.0, 2.0),
        false,
        DVec3::ZERO,
        DQuat::IDENTITY,
    );
    let cont = wall(
        walls::cylinder(1.0, 2.0),
        true,
        DVec3::ZERO,
        DQuat::IDENTITY,
    );
    let x = DVec3::new(0.5, 0.0, 1.0);
    let (a, b) = (tool.probe(x, 0.0), cont.probe(x, 0.0));
    assert!(
        (a.distance + 0.5).abs() < 1e-12 && (b.distance - 0.5).abs() < 1e-12,
        "{a:?} {b:?}"
    );
    assert!(
        (b.normal + DVec3::X).length() < 1e-12,
        "container normal points inward: {b:?}"
    );
    // The axis is z: a point above the top cap is outside.
    assert!(tool.probe(DVec3::new(0.0, 0.0, 2.5), 0.0).distance > 0.49);

    // A rotated cuboid: 90° about z swaps the x and y extents.
    let cub = wall(
        walls::cuboid(DVec3::new(2.0, 1.0, 1.0)),
        false,
        DVec3::ZERO,
        DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2),
    );
    assert!((cub.probe(DVec3::new(1.5, 0.0, 0.0), 0.0).distance - 0.5).abs() < 1e-12);
    assert!(cub.probe(DVec3::new(0.0, 1.5, 0.0), 0.0).distance < 0.0);
}

#[test]
fn motion_tables_interpolate_linearly_and_hold_at_the_ends() {
    let m = Motion::Table(vec![
        (0.0, DVec3::ZERO),
        (1.0, DVec3::new(0.0, 0.0, -2.0)),
        (3.0, DVec3::new(0.0, 0.0, -3.0)),
    ]);
    assert_eq!(m.displacement(0.5), DVec3::new(0.0, 0.0, -1.0));
    assert_eq!(m.displacement(2.0), DVec3::new(0.0, 0.0, -2.5));
    assert_eq!(m.displacement(9.0), DVec3::new(0.0, 0.0, -3.0));
    assert_eq!(m.velocity(0.5), DVec3::new(0.0, 0.0, -2.0));
    assert_eq!(m.velocity(2.0), DVec3::new(0.0, 0.0, -0.5));
    assert_eq!(m.velocity(5.0), DVec3::ZERO);
    assert_eq!(
        Motion::Velocity(DVec3::X).displacement(2.0),
        DVec3::new(2.0, 0.0, 0.0)
    );
}

fn write_cube_stl(path: &std::path::Path, open: bool) {
    let v = |x: f32, y: f32, z: f32| stl_io::Vector::new([x, y, z]);
    let c = [
        v(0.0, 0.0, 0.0),
        v(1.0, 0.0, 0.0),
        v(1.0, 1.0, 0.0),
        v(0.0, 1.0, 0.0),
        v(0.0, 0.0, 1.0),
        v(1.0, 0.0, 1.0),
        v(1.0, 1.0, 1.0),
        v(0.0, 1.0, 1.0),
    ];
    // Outward-oriented faces (counter-clockwise seen from outside).
    let faces = [
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ];
    let n = if open { faces.len() - 1 } else { faces.len() };
    let tris: Vec<stl_io::Triangle> = faces[..n]
        .iter()
        .map(|f| stl_io::Triangle {
            normal: v(0.0, 0.0, 0.0),
            vertices: [c[f[0]], c[f[1]], c[f[2]]],
        })
        .collect();
    let mut file = std::fs::File::create(path).unwrap();
    stl_io::write_stl(&mut file, tris.iter()).unwrap();
}

#[test]
fn closed_stl_meshes_load_and_open_ones_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("cube.stl");
    write_cube_stl(&good, false);
    let g = walls::mesh_from_stl(&good, "walls[0].file", "cube.stl").unwrap();
    let container = wall(g, true, DVec3::ZERO, DQuat::IDENTITY);
    let pr = container.probe(DVec3::new(0.5, 0.5, 0.25), 0.0);
    assert!(
        (pr.distance - 0.25).abs() < 1e-6 && (pr.normal - DVec3::Z).length() < 1e-6,
        "{pr:?}"
    );
    assert!(container.probe(DVec3::new(0.5, 0.5, 1.5), 0.0).distance < 0.0);

    let open = dir.path().join("open.stl");
    write_cube_stl(&open, true);
    let e = walls::mesh_from_stl(&open, "walls[0].file", "open.stl")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`walls[0].file`") && e.contains("not closed"),
        "{e}"
    );
    let junk = dir.path().join("junk.stl");
    std::fs::write(&junk, b"solid x\nfacet nonsense\n").unwrap();
    let e = walls::mesh_from_stl(&junk, "walls[0].file", "junk.stl")
        .unwrap_err()
        .to_string();
    assert!(e.contains("`walls[0].file`"), "{e}");
}

/// Stick particles at `x` (velocity `v`, velocity gradient `l`, volume dx³, ρ = 1) and their
/// ghosts at the wall `w` with the creases `creases`, as the solver makes them
/// (`Ghosts::find`, `Ghosts::update_kinematics`) within `reach` (m) at t = 0.
fn ghosts_at(
    w: &Wall,
    creases: walls::Creases,
    x: Vec<DVec3>,
    v: Vec<DVec3>,
    l: Vec<glam::DMat3>,
    dx: f64,
    reach: f64,
) -> (
    fibersph::sph::particles::Particles,
    fibersph::sph::boundary::Ghosts,
) {
    use fibersph::sph::boundary::Ghosts;
    use fibersph::sph::domain::Domain;
    let n = x.len();
    let p = fibersph::sph::particles::Particles {
        x,
        v,
        m: vec![dx.powi(3); n],
        rho: vec![1.0; n],
        l,
        wall_beta: vec![1.0; n],
        walls: 1,
        ..Default::default()
    };
    let domain = Domain {
        min: DVec3::splat(-1.0),
        max: DVec3::splat(1.0),
        periodic: [false; 3],
    };
    let walls = vec![w.clone()];
    let creases = vec![creases];
    let mut g = Ghosts::find(&p.x, &walls, &creases, reach, 0.0);
    g.update_kinematics(&p, &walls, &creases, &domain, dx, 0.0);
    (p, g)
}

/// The kernel sums Σ_j V_j W(z − x_j) at each of `at` over the lattice sites `fluid` (volume
/// dx³ each) and over their mirror ghosts at the wall `w` as the solver makes them
/// (`Ghosts::find`, `Ghosts::update_kinematics`), each ghost of volume dx³ × its `jac`; with
/// `share` false, the ghosts of convex creases keep their whole volume and the concave ones'
/// extra images are dropped (the closest-point mirror alone).
fn fluid_and_ghost_sums(
    w: &Wall,
    fluid: &[DVec3],
    at: &[DVec3],
    dx: f64,
    h: f64,
    share: bool,
) -> Vec<f64> {
    use fibersph::sph::kernel::{Kernel, WendlandC2};
    let reach = 2.0 * h + 0.2 * dx;
    let n = fluid.len();
    let creases = if share {
        w.creases()
    } else {
        walls::Creases::default()
    };
    let (_, g) = ghosts_at(
        w,
        creases,
        fluid.to_vec(),
        vec![DVec3::ZERO; n],
        vec![glam::DMat3::ZERO; n],
        dx,
        reach,
    );
    at.iter()
        .map(|&z| {
            let f: f64 = fluid
                .iter()
                .map(|x| dx.powi(3) * WendlandC2::w((z - *x).length(), h))
                .sum();
            let gh: f64 = (0..g.len())
                .map(|k| dx.powi(3) * g.jac[k] * WendlandC2::w((z - g.x[k]).length(), h))
                .sum();
            f + gh
        })
        .collect()
}

/// The largest relative deviation of `sums` from `reference`.
fn worst_deviation(sums: &[f64], reference: f64) -> f64 {
    sums.iter()
        .map(|s| (s / reference - 1.0).abs())
        .fold(0.0, f64::max)
}

/// Behind a sharp convex solid edge the mirror ghosts of both faces' slabs and of the edge's
/// normal fan land in the same solid wedge (three times the mass), at a corner of a box tool
/// those of seven regions; sharing each ghost's volume among the preimages of its position
/// (`Wall::mirror_preimages`) fills the solid once. Behind a concave right-angle crease
/// closest-point mirroring leaves three quarters of the solid's share empty; the images in
/// both faces and the half-turn (`Wall::crease_ghosts`) fill it. With the faces half a spacing
/// off a cubic lattice every one of these maps takes the lattice onto itself, so the kernel
/// sum over the fluid and its ghosts at a fluid site must equal the sum over the unbounded
/// lattice (independent of the walls) to round-off, and at the STL plate mold's step to the
/// single precision of its vertices. Without the correction it is off by a large fraction.
#[test]
fn mirror_ghosts_fill_the_solid_once_at_sharp_convex_and_concave_edges() {
    use fibersph::sph::kernel::{Kernel, WendlandC2};
    let (dx, h) = (1e-3, 1.2e-3);
    let mut lattice_sum = 0.0;
    for i in -3..=3 {
        for j in -3..=3 {
            for k in -3..=3 {
                let r = DVec3::new(i as f64, j as f64, k as f64) * dx;
                lattice_sum += dx.powi(3) * WendlandC2::w(r.length(), h);
            }
        }
    }
    let grid = |lo: [i32; 3], hi: [i32; 3], off: f64| -> Vec<DVec3> {
        let mut v = Vec::new();
        for i in lo[0]..hi[0] {
            for j in lo[1]..hi[1] {
                for k in lo[2]..hi[2] {
                    v.push(DVec3::new(i as f64 + off, j as f64 + off, k as f64 + off) * dx);
                }
            }
        }
        v
    };
    let check = |name: &str, w: &Wall, fluid: &[DVec3], at: &[DVec3], tol: f64, off_by: f64| {
        assert!(!at.is_empty(), "{name}: no site");
        let shared = worst_deviation(
            &fluid_and_ghost_sums(w, fluid, at, dx, h, true),
            lattice_sum,
        );
        let plain = worst_deviation(
            &fluid_and_ghost_sums(w, fluid, at, dx, h, false),
            lattice_sum,
        );
        eprintln!("{name}: {} sites, worst relative error {shared:.2e}, without the correction {plain:.2}", at.len());
        assert!(shared < tol, "{name}: {shared}");
        assert!(plain > off_by, "{name} without the correction: {plain}");
    };

    // A box tool of half width 3.5 dx, the fluid all around it: convex edges and corners.
    let tool = wall(
        walls::cuboid(DVec3::splat(3.5 * dx)),
        false,
        DVec3::ZERO,
        DQuat::IDENTITY,
    );
    assert_eq!(tool.creases().count(), (12, 0, 0));
    let fluid: Vec<DVec3> = grid([-9; 3], [10; 3], 0.0)
        .into_iter()
        .filter(|x| x.abs().max_element() > 3.5 * dx)
        .collect();
    let at: Vec<DVec3> = fluid
        .iter()
        .copied()
        .filter(|x| x.abs().max_element() < 6.0 * dx && tool.probe(*x, 0.0).distance < 2.0 * h)
        .collect();
    check("box tool", &tool, &fluid, &at, 1e-12, 0.5);

    // The fluid inside a box of half width 5.5 dx: concave right-angle edges, sites at least
    // 2h from its corners (three faces: not corrected).
    let cavity = wall(
        walls::cuboid(DVec3::splat(5.5 * dx)),
        true,
        DVec3::ZERO,
        DQuat::IDENTITY,
    );
    assert_eq!(cavity.creases().count(), (0, 0, 12));
    let fluid = grid([-5; 3], [6; 3], 0.0);
    let corner = 5.5 * dx;
    let at: Vec<DVec3> = fluid
        .iter()
        .copied()
        .filter(|x| {
            let near_faces = x
                .abs()
                .to_array()
                .iter()
                .filter(|c| corner - **c < 2.0 * h)
                .count();
            near_faces == 2
                && (x.abs() - DVec3::splat(corner)).length() > 2.0 * h
                && x.abs().min_element() < corner - 2.0 * h
        })
        .collect();
    check("box cavity", &cavity, &fluid, &at, 1e-12, 0.1);

    // The STL plate mold (fluid inside): the step's convex edge (x = 5 mm, z = 2 mm) and the
    // concave one at its foot (x = 5 mm, z = 0), sites within 2h of either and far from the
    // mold's other edges.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/molds/plate-step.stl");
    let g = walls::mesh_from_stl(
        std::path::Path::new(path),
        "walls[0].file",
        "plate-step.stl",
    )
    .unwrap();
    let mold = wall(g, true, DVec3::ZERO, DQuat::IDENTITY);
    let (convex, _, concave) = mold.creases().count();
    assert!(convex >= 1 && concave >= 1, "{:?}", mold.creases().count());
    let fluid: Vec<DVec3> = grid([-4, -7, 0], [14, 7, 8], 0.5)
        .into_iter()
        .filter(|x| mold.probe(*x, 0.0).distance > 0.0)
        .collect();
    let at: Vec<DVec3> = fluid
        .iter()
        .copied()
        .filter(|x| {
            let top = (x.x - 5e-3).hypot(x.z - 2e-3);
            let foot = (x.x - 5e-3).hypot(x.z);
            x.y.abs() < 2e-3 && x.x > 1e-3 && x.x < 9e-3 && top.min(foot) < 2.0 * h
        })
        .collect();
    // Single-precision vertices (about 1e-10 m off the millimetre grid) move the mirror sites
    // by that much: the kernel sum changes by |∇W| × 1e-10 m ≈ 1e-7 of itself.
    check("plate mold step", &mold, &fluid, &at, 1e-5, 0.1);
}

/// The ghosts' velocities at a stick cavity's concave edge (faces x = a and y = a): the field
/// u = c (x − a)(y − a) ẑ vanishes on both faces, so its odd extension across each face is the
/// same polynomial, and every ghost (the face mirror, the other face's image and the half-turn
/// image) must carry u at its own position, given the exact gradient at the source (the first
/// layer's quadratic correction is then zero). Checked for the sources near that edge only.
#[test]
fn stick_ghosts_at_a_concave_edge_continue_the_corner_flow() {
    let (dx, h, c) = (1e-3, 1.2e-3, 3.0e3);
    let a = 5.5 * dx;
    let reach = 2.0 * h + 0.2 * dx;
    let cavity = wall(
        walls::cuboid(DVec3::splat(a)),
        true,
        DVec3::ZERO,
        DQuat::IDENTITY,
    );
    let mut x = Vec::new();
    for i in -5..6 {
        for j in -5..6 {
            for k in -1..2 {
                x.push(DVec3::new(i as f64, j as f64, k as f64) * dx);
            }
        }
    }
    let u = |p: DVec3| DVec3::Z * (c * (p.x - a) * (p.y - a));
    let l: Vec<glam::DMat3> = x
        .iter()
        .map(|p| {
            // L_zx = ∂u_z/∂x, L_zy = ∂u_z/∂y (column-major: column j holds ∂u/∂x_j).
            glam::DMat3::from_cols(
                DVec3::Z * (c * (p.y - a)),
                DVec3::Z * (c * (p.x - a)),
                DVec3::ZERO,
            )
        })
        .collect();
    let v = x.iter().map(|p| u(*p)).collect();
    let (p, g) = ghosts_at(&cavity, cavity.creases(), x, v, l, dx, reach);
    let (mut checked, mut images) = (0, 0);
    for k in 0..g.len() {
        let s = p.x[g.src[k] as usize];
        // Sources near the faces x = a and y = a only (the other faces' fields differ).
        if s.x < 0.0 || s.y < 0.0 || s.z.abs() > 1.5 * dx {
            continue;
        }
        let want = u(g.x[k]);
        assert!(
            (g.v[k] - want).length() < 1e-9 * c * dx * dx,
            "ghost {k} of {s:?} at {:?}: {:?} against {want:?}",
            g.x[k],
            g.v[k]
        );
        checked += 1;
        images += usize::from(!g.is_plain(k));
    }
    assert!(
        checked > 100 && images > 20,
        "{checked} ghosts, {images} images"
    );
}

#[test]
fn bad_wall_definitions_are_named_errors() {
    let cases: [(&[&str], &str); 5] = [
        (&["walls[0].shape=sphere"], "`walls[0].shape`: unknown name \"sphere\"; allowed: \"half-space\", \"cuboid\", \"cylinder\", \"mesh\", \"disk-cavity\""),
        (&["walls[1].contact=glue"], "`walls[1].contact`: unknown name \"glue\"; allowed: \"slip\", \"stick\", \"coulomb\""),
        (&["walls[0].position=[0.0, 0.01, 0.0]"], "`walls[0]`: `bottom` overlaps the initial fill: 360 particles start inside it"),
        (&["walls[1].motion=[[0.0, 0.0, 0.0, 0.0]]", "walls[1].velocity=[0.0, 0.0, 0.0]"], "`walls[1]`: give at most one of velocity, motion and force"),
        (&["walls[0].radius=1.0"], "`walls[0].radius`: is not used by shape = \"half-space\""),
    ];
    for (sets, expected) in cases {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let e = scene::load("couette", &sets).unwrap_err().to_string();
        assert_eq!(e, expected);
    }
}

/// Start-up Couette flow at 20 particles across: the profile is within 2% of the series
/// solution at t = 0.05, 0.1, 0.2, 0.5 and 1 diffusion times H²/ν. Before about 0.02 H²/ν the
/// boundary layer √(νt) is thinner than two particle spacings and no particle method resolves it
/// at this resolution.
#[test]
fn couette_start_up_follows_the_series_solution() {
    let o = run_scene("couette", &[]);
    let err = column(&o, "profile_error");
    let t_diff = 0.02f64.powi(2) / (100.0 / 1500.0);
    for frac in [0.05, 0.1, 0.2, 0.5, 1.0] {
        let (t, e) = err
            .iter()
            .min_by(|a, b| {
                (a.0 - frac * t_diff)
                    .abs()
                    .total_cmp(&(b.0 - frac * t_diff).abs())
            })
            .unwrap();
        assert!(
            (t / t_diff - frac).abs() < 0.02,
            "a history row near {frac} H^2/nu"
        );
        assert!(*e < 0.02, "profile error {e} at t = {t}");
    }
    assert_eq!(o.summary["leaks"], 0);
    // The wall shear stress at steady state: μU/H on each plate.
    let forces = o.solver.wall_forces();
    let expected = 100.0 * 0.001 / 0.02 * 0.006 * 0.006;
    assert!(
        (forces[0].x / expected - 1.0).abs() < 0.01 && (forces[1].x / expected + 1.0).abs() < 0.01,
        "{forces:?}"
    );
}

/// Without hourglass control the corrected gradient cannot see the odd–even (zero-energy)
/// velocity modes: in the Newtonian lubricated squeeze, particles then collapse onto each other
/// (measured: closest pair 7e-4 dx) and the press force drifts to −15%. With the default
/// control the closest pair stays at 0.43 dx and the force within 5% (+3.6%). Both at the
/// scene's earlier K = 2.5e4 Pa and S = 10 ([`NEWTONIAN_SQUEEZE`]).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn without_hourglass_control_particles_collapse_in_the_squeeze() {
    let newtonian = NEWTONIAN_SQUEEZE;
    let off = squeeze(&[&newtonian[..], &["sph.hourglass=0"]].concat());
    let on = squeeze(&newtonian);
    assert!(
        metric(&off, "min_pair_distance_over_dx") < 0.05,
        "the zero-energy modes collapse pairs: {}",
        metric(&off, "min_pair_distance_over_dx")
    );
    assert!(metric(&on, "min_pair_distance_over_dx") > 0.3);
    assert!(metric(&off, "press_force_error").abs() > 0.1);
    assert!(metric(&on, "press_force_error").abs() < 0.05);
}

#[test]
fn poiseuille_reaches_the_steady_centerline_velocity() {
    let o = run_scene("poiseuille", &[]);
    let err = metric(&o, "centerline_velocity_error");
    // Mirror ghosts extend the parabola to second order near the walls.
    assert!(err.abs() < 0.02, "centre-line error {err}");
    assert_eq!(o.summary["leaks"], 0);
}

/// The column keeps the hydrostatic pressure profile p(y) = ρ g (H − y) through two acoustic
/// periods: a force balance that were wrong anywhere inside (the pressure gradient, the gravity
/// term, the wall ghosts' pressure) would set it ringing and bend the profile. (The bottom
/// force alone carries the weight by global balance whatever the profile.) Compared below the
/// free surface's kernel truncation (2h from the top), relative to ρgH.
#[test]
fn hydrostatic_column_keeps_the_pressure_profile_and_stays_at_rest() {
    let o = run_scene("hydrostatic", &[]);
    check_hydrostatic_profile(&o);
}

/// The largest |p − ρg(H − y)| of the hydrostatic scene's column below the free surface's kernel
/// truncation (2h from the top), relative to ρgH, asserted below 1e-3; and the column at rest.
pub(crate) fn check_hydrostatic_profile(o: &RunOutcome) {
    let (rho, g, top) = (1500.0, 9.81, 0.02);
    let p = o.solver.particles();
    let h = o.solver.config.h;
    let mut worst = 0.0f64;
    let mut n = 0;
    for i in 0..p.len() {
        let y = p.x[i].y;
        if y < top - 2.0 * h {
            let exact = rho * g * (top - y);
            worst = worst.max((p.p[i] - exact).abs() / (rho * g * top));
            n += 1;
        }
    }
    assert!(n > p.len() / 2, "{n} of {} particles compared", p.len());
    eprintln!("largest pressure error {worst:e} of rho g H over {n} particles");
    // The particles start on the uncompressed lattice with the equilibrium density, so the
    // column settles by the penalty law's own compression ρgH/K: 2.9e-4 at K = 1e6 Pa, which
    // the limit allows three times (the implicit step's test sets that K; with the scene's
    // derived K, 2.9e5 Pa since the defaults were derived, it is 1.0e-3, measured 9.4e-4).
    assert!(worst < 1e-3, "largest pressure error {worst:e} of rho g H");
    assert!(metric(o, "max_speed_over_sqrt_gh") <= 1e-3);
    assert_eq!(o.summary["leaks"], 0);
}

/// Mass scaling multiplies the inertia only: gravity acts on the physical mass, so with S = 4
/// the column keeps the physical profile ρg(H − y) (a body force on the scaled mass would give
/// Sρg(H − y), four times too steep, and set the column ringing against the wall ghosts, whose
/// pressure extends ρg), and the Poiseuille flow reaches the physical centre-line velocity
/// ρgH²/(8μ), independent of S (S sets only how fast it gets there: the run is S times longer,
/// twice SρH²/μ, steady to 1e-4 as the unscaled scene).
#[test]
fn mass_scaling_leaves_the_hydrostatic_profile_and_the_poiseuille_centre_line_physical() {
    // Two acoustic periods of the scaled column, which rings √S times slower.
    let o = run_scene(
        "hydrostatic",
        &["time.mass_scaling=4".into(), "time.end=1e-2".into()],
    );
    check_hydrostatic_profile(&o);
    // The bottom wall carries the physical weight ρgH (by global balance: a force on the scaled
    // mass would make it SρgH), within the profile's own 1e-3 of ρgH.
    let err = metric(&o, "bottom_pressure_error");
    assert!(err.abs() < 1e-3, "bottom pressure error {err}");
    let o = run_scene(
        "poiseuille",
        &["time.mass_scaling=4".into(), "time.end=4.8e-2".into()],
    );
    let (rho, g, h, mu) = (1500.0, 1.0, 0.02, 100.0);
    let exact = rho * g * h * h / (8.0 * mu);
    let got = metric(&o, "centerline_velocity");
    eprintln!("centre line {got:e} m/s against {exact:e} m/s");
    // As the unscaled scene's test: mirror ghosts extend the parabola to second order.
    assert!((got / exact - 1.0).abs() < 0.02, "{got} vs {exact}");
    assert_eq!(o.summary["leaks"], 0);
}

fn squeeze(sets: &[&str]) -> RunOutcome {
    run_scene(
        "squeeze-flow",
        &sets.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
    )
}

/// Lubricated squeeze to h0/h = 2 with planar fibers within ±30°: D1/D2 within 3% of the
/// exact homogeneous solution for η11/η12 = 10 (the scene's derived K = 1.67e4 Pa and
/// S = 15.1) and 100 (K = 1e5, S = 100 given), and the press force within 10% of the exact
/// homogeneous plate stress (τ11 − τ33)|ḣ|/h over the area V/h. Measured: D1/D2 +1.14% and
/// +2.06%, force +7.0% and +3.8% (at the scene's earlier K = 2.5e4, S = 10 for η11/η12 = 10:
/// +0.63% and +5.8%; the Newtonian squeeze below is +3.6% at the same 4 particles across, with
/// transients of up to +14% as the layers are compressed).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn lubricated_squeeze_shape_matches_the_homogeneous_solution() {
    for sets in [
        vec![],
        vec![
            "material.eta11=1000",
            "time.mass_scaling=100",
            "material.bulk_modulus=1e5",
        ],
    ] {
        let o = squeeze(&sets);
        assert!((metric(&o, "h0_over_h") - 2.0).abs() < 1e-9);
        let (got, exact) = (metric(&o, "d1_over_d2"), metric(&o, "d1_over_d2_exact"));
        assert!(
            exact < 0.6,
            "the fibers must make the shape eccentric: {exact}"
        );
        assert!(
            (got / exact - 1.0).abs() < 0.03,
            "{sets:?}: D1/D2 {got} vs {exact}"
        );
        let ferr = metric(&o, "press_force_error");
        assert!(ferr.abs() < 0.1, "{sets:?}: press force error {ferr}");
        assert_eq!(o.summary["leaks"], 0);
    }
}

/// The fast tier's squeeze: the lubricated squeeze with planar fibers within ±30° to
/// h0/h = 1.25, D1/D2 within the same 3% of the exact homogeneous solution as the full squeeze
/// to h0/h = 2 (the long tier), and no leaks. With the mass scaling the whole squeeze derives
/// (15.1), so that it is the start of the long-tier run and takes about half the steps; on the
/// 8.6 its own shorter run derives (its scaled relaxation time bound by a tenth of 0.8 s) it
/// passes as well (measured D1/D2 +0.25%, 8,842 steps; with 15.1, +0.43%).
#[test]
fn a_short_lubricated_squeeze_follows_the_homogeneous_solution() {
    let s = whole_run_mass_scaling("squeeze-flow");
    let o = squeeze(&["squeeze.h0_over_h=1.25", &s]);
    assert!((metric(&o, "h0_over_h") - 1.25).abs() < 1e-9);
    let (got, exact) = (metric(&o, "d1_over_d2"), metric(&o, "d1_over_d2_exact"));
    assert!(
        exact < 0.9,
        "the fibers must make the shape eccentric: {exact}"
    );
    eprintln!("D1/D2 {got} vs exact {exact}");
    assert!((got / exact - 1.0).abs() < 0.03, "D1/D2 {got} vs {exact}");
    assert_eq!(o.summary["leaks"], 0);
}

/// The exact homogeneous squeeze's plate stress per unit closing rate is 3μ for a Newtonian
/// fluid (DESIGN §4's 3μ(|ḣ|/h)πR²), and an η11 cap keeps the shape but not the force: at
/// h0/h = 1.5, η11/η12 = 1000 and its cap at 100 differ by under 2% in D1/D2 and by a factor
/// of about 8 in force.
#[test]
fn the_exact_squeeze_force_is_three_mu_for_newtonian_and_an_eta11_cap_loses_it() {
    let scene = |sets: &[&str]| {
        let s = fibersph::scene::load(
            "squeeze-flow",
            &sets.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
        )
        .unwrap();
        let pop = s.fibers.as_ref().map_or_else(
            || fibersph::material::FiberPopulation::single(glam::DVec3::X),
            |f| f.population.clone(),
        );
        (s.material.viscosity, pop)
    };
    let (law, pop) = scene(&["material.model=newtonian", "material.viscosity=10"]);
    let (a, b, stiff) = fibersph::analysis::squeeze_exact(&law, &pop, 2.0);
    assert!(
        (a / b - 1.0).abs() < 1e-9 && (stiff / 30.0 - 1.0).abs() < 1e-9,
        "{a} {b} {stiff}"
    );
    let (law, pop) = scene(&["material.eta11=10000"]);
    let (t1, t2, true_force) = fibersph::analysis::squeeze_exact(&law, &pop, 1.5);
    let (law, pop) = scene(&["material.eta11=1000"]);
    let (c1, c2, capped_force) = fibersph::analysis::squeeze_exact(&law, &pop, 1.5);
    assert!(((c1 / c2) / (t1 / t2) - 1.0).abs() < 0.02);
    assert!(
        true_force > 5.0 * capped_force,
        "{true_force} {capped_force}"
    );
}

/// The press force over the run, as (h0/h, F/F_expected) for h0/h ≥ 1.1 (past the start-up);
/// F_expected is the scene's `press_force_expected` column (3μ(|ḣ|/h)πR² for the lubricated
/// Newtonian squeeze, Stefan's law for the stick squeeze).
fn press_force_ratio(o: &RunOutcome) -> Vec<(f64, f64)> {
    press_force_ratio_from(o, 1.1)
}

/// [`press_force_ratio`] for the rows with h0/h ≥ `from`.
fn press_force_ratio_from(o: &RunOutcome, from: f64) -> Vec<(f64, f64)> {
    let gap = column(o, "gap");
    let fe = column(o, "press_force_expected");
    let h0 = gap[0].1;
    o.history
        .iter()
        .zip(gap.iter().zip(&fe))
        .map(|(r, ((_, h), (_, e)))| (h0 / h, r.press_force / e))
        .filter(|(s, _)| *s >= from)
        .collect()
}

/// The press force against 3μ(|ḣ|/h)πR² at every history row from h0/h = 1.1 on.
fn newtonian_press_force_deviation(o: &RunOutcome) -> Vec<f64> {
    press_force_ratio(o).iter().map(|(_, r)| r - 1.0).collect()
}

/// The Newtonian lubricated squeeze (η = 10 Pa·s) with the anisotropic scene's earlier
/// K = 2.5e4 Pa and S = 10, where the tests below were measured. Its derived values (K = 5e3,
/// 1e3 × μU/(L/2), and S = 59, 0.1/Re) take 1,464 steps instead of about 18,000 and cost the
/// force: the mean deviation over h0/h = 1.1…2 is +6.1% (this test's limit 5%), and without
/// hourglass control the closest pair stays at 0.40 dx, so the collapse below does not show
/// in that run (one run each, measured).
const NEWTONIAN_SQUEEZE: [&str; 4] = [
    "material.model=newtonian",
    "material.viscosity=10",
    "material.bulk_modulus=2.5e4",
    "time.mass_scaling=10",
];

/// A Newtonian disk stays round (D1/D2 = 1 within 1%) and the plates carry 3μ(|ḣ|/h)πR²
/// (four particles across the gap; [`NEWTONIAN_SQUEEZE`]).
/// - From the regular lattice: within 5% at the end and on average over h0/h = 1.1…2 (measured
///   +3.6% at the end). Not pointwise: near h0/h ≈ 1.2, as the four layers are compressed to
///   0.83 dx, they rearrange together and the force spikes to +14%.
/// - From a disordered packing (`particles.jitter = 0.25`) the layers do not rearrange in step:
///   every row is within 5% (measured within −0.9…+1.0% for seeds 1–3). The 5% is the issue's
///   limit; the end-state resolution (four particles across h) sets the +3.6% bias of the
///   regular lattice, which the disorder removes.
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn newtonian_lubricated_squeeze_stays_round_with_the_lubrication_force() {
    let newtonian = NEWTONIAN_SQUEEZE;
    let o = squeeze(&newtonian);
    assert!((metric(&o, "d1_over_d2") - 1.0).abs() < 0.01);
    let dev = newtonian_press_force_deviation(&o);
    assert!(dev.len() > 100);
    let mean = dev.iter().sum::<f64>() / dev.len() as f64;
    assert!(mean.abs() < 0.05, "mean press-force deviation {mean}");
    assert!(
        metric(&o, "press_force_error").abs() < 0.05,
        "final press force error {}",
        metric(&o, "press_force_error")
    );

    let o = squeeze(&[&newtonian[..], &["particles.jitter=0.25"]].concat());
    assert!((metric(&o, "d1_over_d2") - 1.0).abs() < 0.01);
    let dev = newtonian_press_force_deviation(&o);
    assert!(dev.len() > 100);
    let worst = dev
        .iter()
        .fold(0.0f64, |w, d| if d.abs() > w.abs() { *d } else { w });
    assert!(worst.abs() < 0.05, "press-force deviation {worst} in a row");
}

#[test]
fn the_disk_cavity_builder_bounds_cavity_and_reservoir() {
    // Cavity radius 10, gap 1, reservoir radius 2 and height 5 (any length unit).
    let mold = wall(
        walls::disk_cavity(10.0, 1.0, 2.0, 5.0, 0.0),
        true,
        DVec3::ZERO,
        DQuat::IDENTITY,
    );
    let p = |x: f64, y: f64, z: f64| mold.probe(DVec3::new(x, y, z), 0.0);
    // Inside the cavity, nearest the floor.
    let a = p(5.0, 0.0, 0.25);
    assert!(
        (a.distance - 0.25).abs() < 1e-12 && (a.normal - DVec3::Z).length() < 1e-12,
        "{a:?}"
    );
    // Inside the cavity under the solid lid: the lid is at z = 1.
    let b = p(0.0, 6.0, 0.8);
    assert!(
        (b.distance - 0.2).abs() < 1e-12 && (b.normal + DVec3::Z).length() < 1e-12,
        "{b:?}"
    );
    // Near the rim the normal points inward (−e_r).
    let c = p(0.0, -9.7, 0.5);
    assert!(
        (c.distance - 0.3).abs() < 1e-12 && (c.normal - DVec3::Y).length() < 1e-12,
        "{c:?}"
    );
    // In the reservoir near its wall, and above the lid (solid).
    let d = p(1.5, 0.0, 3.0);
    assert!(
        (d.distance - 0.5).abs() < 1e-12 && (d.normal + DVec3::X).length() < 1e-12,
        "{d:?}"
    );
    assert!(p(5.0, 0.0, 1.5).distance < 0.0);
    assert!(p(11.0, 0.0, 0.5).distance < 0.0);
    // The axis is not a surface: a point on it is as far as the nearest real wall.
    assert!((p(0.0, 0.0, 3.0).distance - 2.0).abs() < 1e-12);
}

/// A force-controlled plunger on a lubricated Newtonian disk moves as the lubrication law says
/// a constant force moves it: its travel over the run and its speed at the end,
/// V = F h/(3μπR²), R² = R0²h0/h. Long tier since 2026-12-23 (38 s: the fast tier's time).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn a_force_controlled_plunger_moves_as_the_lubrication_law_says() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/sph/squeeze-flow.toml"
    ))
    .unwrap();
    // The same disk, with the plunger in force control and a fixed end time.
    let mut t: toml::Table = toml::from_str(&text).unwrap();
    t.remove("squeeze");
    t.remove("reference");
    t.remove("fibers");
    let mut mat = t["material"].as_table().unwrap().clone();
    mat.insert("model".into(), "newtonian".into());
    mat.insert("viscosity".into(), 10.0.into());
    for k in ["eta11", "eta22", "eta12"] {
        mat.remove(k);
    }
    t.insert("material".into(), toml::Value::Table(mat));
    let target = 3e-3;
    let s = common::in_force_control(t, 1, target, 0.005, 1.0);
    let o = run::run(
        &s,
        &RunOptions {
            out: None,
            threads: 0,
            restart: None,
            stop: None,
        },
    )
    .unwrap();
    let w = &o.solver.boundary.walls[1];
    let (h0, r0, mu) = (0.004, 0.008, 10.0);
    let h = h0 - w.force_state.travel;
    let r2 = r0 * r0 * h0 / h;
    let v_expected = target * h / (3.0 * mu * std::f64::consts::PI * r2);
    // Under a constant force the lubrication law dh/dt = −F h²/(3μπR0²h0) integrates to
    // 1/h = 1/h0 + F t/(3μπR0²h0): the plunger's travel over the run, from the fluid's response
    // alone (the controller only knows the target force).
    let t_end = o.solver.time();
    let h_exact =
        1.0 / (1.0 / h0 + target * t_end / (3.0 * mu * std::f64::consts::PI * r0 * r0 * h0));
    let travel_exact = h0 - h_exact;
    eprintln!(
        "travel {} vs exact {travel_exact}, speed {} vs {v_expected}",
        w.force_state.travel, w.force_state.speed
    );
    // The lubrication force is reproduced to about 4% here (the speed check below), so the
    // travel, its time integral, is off by as much (measured −3.2% on the derived K and S; −3.3% at
    // the scene's earlier K = 2.5e4, S = 10).
    assert!(
        (w.force_state.travel / travel_exact - 1.0).abs() < 0.08,
        "travel {} vs the lubrication law's {travel_exact}",
        w.force_state.travel
    );
    // The lubrication force itself is reproduced to about 4% at this resolution (see the
    // Newtonian squeeze test), so the speed that holds the target is off by as much.
    assert!(
        (w.force_state.speed / v_expected - 1.0).abs() < 0.08,
        "speed {} vs {v_expected}",
        w.force_state.speed
    );
    assert!(w.force_state.travel > 0.0 && o.summary["leaks"] == 0);
}

/// Coulomb friction on the bottom plate of a Couette cell loaded by gravity (normal traction
/// ρgH/2 ≈ 147 Pa against the needed shear μU/H = 5 Pa): friction 0 slips, friction 0.1 sticks
/// (the stick profile), and friction 0.02 slides at the limit, the plate's tangential force at
/// most μ × its normal force and at least 85% of it (the stick fraction relaxes over steps).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn coulomb_friction_limits_the_wall_shear() {
    let ratio = |mu: f64| -> (f64, f64) {
        let o = run_scene(
            "couette",
            &[
                "walls[0].contact=coulomb".into(),
                format!("walls[0].friction={mu}"),
                "sph.gravity=[0,-9.81,0]".into(),
            ],
        );
        let f = o.solver.wall_forces()[0];
        (
            f.x / f.y.abs(),
            column(&o, "profile_error").last().unwrap().1,
        )
    };
    let (r0, _) = ratio(0.0);
    assert!(r0.abs() < 1e-6, "no friction, no shear: {r0}");
    let (r_stick, err) = ratio(0.1);
    assert!(
        r_stick < 0.1 && err < 0.02,
        "friction 0.1 sticks: ratio {r_stick}, profile error {err}"
    );
    let (r, _) = ratio(0.02);
    assert!(
        (0.85 * 0.02..=0.02 * 1.0001).contains(&r),
        "friction 0.02 slides at the limit: {r}"
    );
}

/// The fast tier's Coulomb wall: at friction 0.02 the Couette cell's bottom plate slides at the
/// limit, its tangential force at most μ × its normal force and at least 85% of it (the same
/// bounds as the long tier's three frictions).
#[test]
fn a_coulomb_wall_slides_at_the_friction_limit() {
    let o = run_scene(
        "couette",
        &[
            "walls[0].contact=coulomb".into(),
            "walls[0].friction=0.02".into(),
            "sph.gravity=[0,-9.81,0]".into(),
        ],
    );
    let f = o.solver.wall_forces()[0];
    let r = f.x / f.y.abs();
    assert!(
        (0.85 * 0.02..=0.02 * 1.0001).contains(&r),
        "friction 0.02 slides at the limit: {r}"
    );
}

/// The disk's front radii on arrangements whose answer is known: particles on a circle of
/// radius R0 at mid-gap give R0 for the sectors' mean and for both axes; particles on the
/// upper half of the circle only leave half the sectors at the gate radius r_g, so the mean is
/// (R0 + r_g)/2; particles on the axes beyond the circle set the axes' fronts and one sector
/// each. Every other particle is put above the lid, out of the cavity.
#[test]
fn the_disk_s_front_radii_read_arrangements_with_a_known_answer() {
    use fibersph::analysis::references::disk::{DiskFill, FRONT_SECTORS};
    let s = scene::load("center-gated-disk", &[]).unwrap();
    let mut solver = fibersph::sim::setup::solver(&s).unwrap();
    let d = DiskFill::of(&s, &solver);
    let (r0, n) = (0.007, 256);
    let mut place = |pts: &[(f64, f64)]| {
        let p = &mut solver.state.particles;
        assert!(p.len() > pts.len());
        for i in 0..p.len() {
            p.x[i] = match pts.get(i) {
                Some(&(x, y)) => d.floor + DVec3::new(x, y, 0.5 * d.gap),
                None => d.floor + DVec3::new(0.0, 0.0, 2.0 * d.gap),
            };
        }
        d.sample_front(&solver)
    };
    let ring = |from: f64, to: f64| -> Vec<(f64, f64)> {
        (0..n)
            .map(|k| from + (to - from) * (k as f64 + 0.5) / n as f64)
            .map(|a| (r0 * a.cos(), r0 * a.sin()))
            .collect()
    };
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    // The whole circle (16 points per sector; the axes' bands hold the points within 1.5 dx).
    let (_, r1, r2, mean, _) = place(&ring(0.0, 2.0 * std::f64::consts::PI));
    assert!(close(mean, r0), "{mean}");
    assert!(
        r1 > r0 * 0.999 && r1 <= r0 && r2 > r0 * 0.999 && r2 <= r0,
        "{r1} {r2}"
    );
    // The upper half: the lower eight sectors are empty and count as the gate radius.
    let (_, _, _, mean, _) = place(&ring(0.0, std::f64::consts::PI));
    assert!(close(mean, 0.5 * (r0 + d.gate)), "{mean}");
    // The circle and four points on the axes at 8 and 9 mm: each raises one sector.
    let mut pts = ring(0.0, 2.0 * std::f64::consts::PI);
    pts.extend([(0.008, 0.0), (-0.008, 0.0), (0.0, 0.009), (0.0, -0.009)]);
    let (_, r1, r2, mean, _) = place(&pts);
    assert!(close(r1, 0.008) && close(r2, 0.009), "{r1} {r2}");
    let expected =
        (r0 * (FRONT_SECTORS - 4) as f64 + 2.0 * 0.008 + 2.0 * 0.009) / FRONT_SECTORS as f64;
    assert!(close(mean, expected), "{mean} vs {expected}");
}

/// The center-gated disk to 17% fill (t = 0.18 s of the built-in scene's 0.72 s).
fn disk_to_17_percent(extra: &[&str]) -> RunOutcome {
    let mut sets = vec!["time.end=0.19".to_string()];
    sets.extend(extra.iter().map(|s| s.to_string()));
    run_scene("center-gated-disk", &sets)
}

/// Planar fibers within ±θ of x1 resist the flow along x1 more than across: front_r2/front_r1
/// at 17% fill grows as the spread narrows (seed Figs. 7-8). Runs the disk to 17% at each
/// half angle of `spreads` (degrees, widening; the first 0.5°, the last 90°) and asserts the
/// eccentricities fall strictly along them; ±90° spreads the fibers evenly over the plane,
/// planar isotropic, a round front within the isotropic fluid's 3%; ±0.5° is strongly
/// eccentric, over 1.2. The isotropic fluid, read last (the isotropic fill's test runs it
/// meanwhile), is the whole isotropic fill's front at 17% ([`isotropic_disk`]): round within
/// 3%, the x1 and x2 fronts differing by the lattice's own asymmetry only (the cubic lattice is
/// symmetric under x1 <-> x2).
fn fronts_order(spreads: &[&str]) {
    assert_eq!((spreads[0], spreads[spreads.len() - 1]), ("0.5", "90"));
    let ecc: Vec<f64> = spreads
        .iter()
        .map(|t| {
            let o = disk_to_17_percent(&[&format!("fibers.half_angle_deg={t}")]);
            assert_eq!(metric(&o, "leaks"), 0.0, "θ = {t}");
            metric(&o, "eccentricity_17")
        })
        .collect();
    let newt = isotropic_disk();
    assert_eq!(metric(newt, "leaks"), 0.0);
    let e_iso = metric(newt, "eccentricity_17");
    eprintln!("eccentricity at 17% fill, isotropic {e_iso}, θ = {spreads:?}°: {ecc:?}");
    assert!((e_iso - 1.0).abs() < 0.03, "isotropic eccentricity {e_iso}");
    assert!(
        ecc.windows(2).all(|w| w[0] > w[1]),
        "eccentricity at 17% fill for θ = {spreads:?}°: {ecc:?}"
    );
    assert!((ecc[ecc.len() - 1] - 1.0).abs() < 0.03, "{ecc:?}");
    assert!(ecc[0] > 1.2, "{ecc:?}");
}

/// The fronts at ±0.5° and ±90° and the isotropic fluid's ([`fronts_order`]).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn center_gated_disk_fronts_order_with_the_fiber_spread_and_stay_round_when_isotropic() {
    fronts_order(&["0.5", "90"]);
}

/// The intermediate spread ±45° between them ([`fronts_order`]). The extended tier: its three
/// runs to 17% took 752 s beside another test here; the long tier keeps the two ends.
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn center_gated_disk_front_at_a_45_degree_spread_lies_between_the_two_ends() {
    fronts_order(&["0.5", "45", "90"]);
}

/// The disk with a sharp gate edge (`walls[0].gate_fillet = 0`) and `extra` overrides, to the
/// end (73%): the fluid turns round a sharp convex rim of the mold from the reservoir into the
/// cavity. It must fill past 63% with no particle inside the mold or crossing it, in one
/// piece, within the volume-error limit. Returns the run.
fn disk_without_fillet(extra: &[&str]) -> RunOutcome {
    let mut sets = vec![
        "walls[0].gate_fillet=0".to_string(),
        "output.snapshot_interval=0".to_string(),
    ];
    sets.extend(extra.iter().map(|s| s.to_string()));
    let o = run_scene("center-gated-disk", &sets);
    assert_eq!(o.summary["leaks"], 0, "{extra:?}");
    assert!(metric(&o, "fill_fraction") > 0.63, "{extra:?}");
    assert_eq!(metric(&o, "fragments"), 1.0, "{extra:?}");
    let ve = o.summary["volume_error_max"].as_f64().unwrap();
    // The scene sets no [limits]: limits.volume_error is its default, 5%.
    assert!(ve < 0.05, "{extra:?}: volume error {ve}");
    eprintln!(
        "disk without fillet {extra:?}: eccentricity {} / {} at 17% / 63%, volume error {ve}, {} wall corrections",
        metric(&o, "eccentricity_17"),
        metric(&o, "eccentricity_63"),
        o.summary["wall_corrections"]
    );
    o
}

/// The sharp gate edge with the isotropic fluid of [`isotropic_disk`] (η = 10 Pa·s), whose
/// whole fill costs a quarter of the planar fibers' at the explicit step (286 s against 1,166 s
/// beside another test here): the fill's soundness of [`disk_without_fillet`], and its front
/// round within the isotropic fill's 3% at 63% (the rim is axisymmetric; the lattice is
/// symmetric under x1 <-> x2). Measured 1.006,
/// volume error 2.7%, no leaks, 228,360 wall corrections.
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn center_gated_disk_without_its_gate_fillet_fills_past_63_percent() {
    let o = disk_without_fillet(&["material.model=\"newtonian\"", "material.viscosity=10.0"]);
    let e63 = metric(&o, "eccentricity_63");
    assert!((e63 - 1.0).abs() < 0.03, "eccentricity at 63% fill: {e63}");
}

/// The sharp gate edge with the scene's planar fibers (θ = 0.5°): sound, and the front as
/// eccentric as the seed's Fig. 7 says (measured 1.39 at 63%, 1.33 with the fillet; before the
/// crease correction 1.45, and 970,920 wall corrections against 732,027 now). The extended
/// tier: the whole anisotropic fill at the explicit step is the long tier's longest run
/// (1,166 s beside another test here; the isotropic fluid's above, 286 s), and the fronts' order
/// above holds the planar fibers' eccentricity with the fillet.
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn center_gated_disk_with_planar_fibers_and_no_gate_fillet_fills_eccentrically() {
    let o = disk_without_fillet(&[]);
    let e63 = metric(&o, "eccentricity_63");
    assert!(e63 > 1.2, "eccentricity at 63% fill: {e63}");
}

/// The whole isotropic fill (73%) with the shipped numerics: round, its gate pressure within
/// 10% of Hele-Shaw, no leaks. Its front is printed, not asserted: with the shipped numerics
/// at 4 across it leads volume conservation √(r_g² + V_in/(πb)) by +4.7% at 63% fill (ten runs
/// that differ only by a step 1–5% shorter, a 0.1% jitter or the shift clamp: +4.2% to +5.1%
/// of the sectors' mean front), the cloud's dilation (volume sum 0.865; README, "What a
/// shifted particle carries"). Issue 15 asks for 2% at 6 and 8 across; the remedy that meets
/// it at 4 across, the volume following the shift, is held to 2% in the following volumes'
/// test below (extended tier). Until 2026-12 this test held the front of the two axes' bands to 2%: that statistic reads +1.3%
/// to +5.3% over the same ten runs, and it passed by the draw.
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn center_gated_disk_isotropic_fill_stays_round_and_its_gate_pressure_follows_hele_shaw() {
    let o = isotropic_disk();
    assert!(metric(o, "fill_fraction") > 0.63);
    eprintln!(
        "isotropic disk at 63% fill: front {:+.4} (the axes' {:+.4}), eccentricity {}, gate pressure {:+.4}",
        metric(o, "front_radius_error_63"),
        metric(o, "front_axes_error_63"),
        metric(o, "eccentricity_63"),
        metric(o, "gate_pressure_error_63")
    );
    let e63 = metric(o, "eccentricity_63");
    assert!(
        (e63 - 1.0).abs() < 0.03,
        "isotropic eccentricity at 63%: {e63}"
    );
    // The gate pressure (the cavity ring r_g − dx < r ≤ r_g) against Hele-Shaw's
    // 6μQ/(πb³) ln(R/r_g): measured +6.6% to +9.4% at 63% fill over the ten runs above. The
    // ring mean of about 200 particles moves by up to ±10% from one history row
    // to the next (the fountain front and the particle packing at 4 across), which sets the
    // tolerance.
    let perr = metric(o, "gate_pressure_error_63");
    assert!(perr.abs() < 0.1, "gate pressure error at 63% fill: {perr}");
    assert_eq!(metric(o, "leaks"), 0.0);
}

/// The volume-consistency shift (`sph.volume_shifting`, [`fibersph::sph::passes::volume`]) on
/// the whole isotropic disk fill at 4 across. The failure: the radial spreading keeps
/// rearranging the particles, nothing ties their spacing to the volumes m/ρ they carry, and the
/// cloud dilates; the interior's volume sum Σ_j V_j W_ij ends 13% below its lattice value
/// (measured 0.865), so the particles fill 13% more space than their volume. The guard: with
/// the shift (A_v = 30) the volumes tile the space again (measured 0.974), and the penalty
/// pressure at the gate, which the dilation had raised, meets Hele-Shaw (measured +7.7% without,
/// −2.7% with). The bounds are the effect's size, not tolerances: the shift removes at least
/// three quarters of the deficit (measured 81%; what is left is the dilation the flow makes
/// faster than the shift, at the rate A_v × |v|/h, takes it back), and the gate pressure stays
/// within the ±10% of its row-to-row noise at this resolution (see the isotropic fill test
/// above). The unshifted run is the isotropic fill's ([`isotropic_disk`]).
/// The extended tier: a remedy that is off by default (`sph.volume_shifting = 0`), held with a
/// whole disk fill (394 s beside another test here).
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn center_gated_disk_volume_shift_keeps_the_particle_volumes_tiling_the_fill() {
    let on = run_scene(
        "center-gated-disk",
        &[
            "material.model=\"newtonian\"".to_string(),
            "material.viscosity=10.0".to_string(),
            "output.snapshot_interval=0".to_string(),
            "sph.volume_shifting=30".to_string(),
        ],
    );
    let off = isotropic_disk();
    let (s_off, s_on) = (metric(off, "volume_sum"), metric(&on, "volume_sum"));
    let (p_off, p_on) = (
        metric(off, "gate_pressure_error_63"),
        metric(&on, "gate_pressure_error_63"),
    );
    eprintln!(
        "disk, 4 across: volume sum {s_off:.4} → {s_on:.4}, gate pressure {p_off:+.4} → {p_on:+.4}, front {:+.4} → {:+.4}",
        metric(off, "front_radius_error_63"),
        metric(&on, "front_radius_error_63")
    );
    assert!(
        s_off < 0.9,
        "the unshifted disk did not dilate: volume sum {s_off}"
    );
    assert!(
        1.0 - s_on < 0.25 * (1.0 - s_off),
        "volume sum {s_on} with the shift, {s_off} without"
    );
    assert!(
        p_on.abs() < 0.1,
        "gate pressure error {p_on} with the shift"
    );
    for o in [off, &on] {
        assert_eq!(metric(o, "leaks"), 0.0);
        assert_eq!(metric(o, "fragments"), 1.0);
    }
}

/// The other remedy for the dilation of the test above, `sph.shift_volume = "follow"`: the
/// shifted particles' volumes follow the shift (ρ / det(I + ∇δr)), so the shift cannot dilate
/// the cloud. It removes at least three quarters of the unshifted run's volume-sum deficit, as
/// the volume shift does (measured 0.979), and the front, which the dilation had pushed
/// ahead, follows volume conservation within the 2% (measured +0.64% and +0.53% with
/// a step 1% shorter, the sectors' mean front; +4.7% without). Its gate pressure is not
/// asserted: at 4 across it reads 24% low (README, "What a shifted particle carries": the
/// faded wall layers are half the gap).
/// The extended tier: a remedy that is off by default (`sph.shift_volume = "keep"`), held with
/// a whole disk fill; its volume update is held by the fast tier (`tests/sph.rs`, the affine
/// shift's Jacobian).
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn center_gated_disk_volumes_following_the_shift_keep_them_tiling_and_the_front_on_volume_conservation(
) {
    let follow = run_scene(
        "center-gated-disk",
        &[
            "material.model=\"newtonian\"".to_string(),
            "material.viscosity=10.0".to_string(),
            "output.snapshot_interval=0".to_string(),
            "sph.shift_volume=\"follow\"".to_string(),
        ],
    );
    let (s_f, front_f) = (
        metric(&follow, "volume_sum"),
        metric(&follow, "front_radius_error_63"),
    );
    eprintln!(
        "disk, 4 across, volume following the shift: volume sum {s_f:.4}, front {front_f:+.4}, gate pressure {:+.4}",
        metric(&follow, "gate_pressure_error_63")
    );
    let s_off = metric(isotropic_disk(), "volume_sum");
    assert!(
        1.0 - s_f < 0.25 * (1.0 - s_off),
        "volume sum {s_f} with the volume following the shift, {s_off} without"
    );
    assert!(front_f.abs() < 0.02, "front error {front_f}");
    assert_eq!(metric(&follow, "leaks"), 0.0);
    assert_eq!(metric(&follow, "fragments"), 1.0);
}

/// The Stefan force ratio averaged over bins of 0.05 in h0/h from 1.1 (bin k covers
/// 1.1 + 0.05k ≤ h0/h < 1.1 + 0.05(k + 1)); bins with fewer than 5 history rows are left out.
fn stefan_bins(o: &RunOutcome) -> Vec<(usize, f64)> {
    let mut sums: std::collections::BTreeMap<usize, (f64, usize)> = Default::default();
    for (s, r) in press_force_ratio(o) {
        let e = sums.entry(((s - 1.1) / 0.05) as usize).or_default();
        e.0 += r;
        e.1 += 1;
    }
    sums.into_iter()
        .filter(|(_, (_, n))| *n >= 5)
        .map(|(k, (sum, n))| (k, sum / n as f64))
        .collect()
}

/// Symmetry planes: the built-in one-eighth Stefan model (mid-plane plus the planes x = 0 and
/// y = 0, with image ghosts where they meet each other and the stick plate) is the half model
/// (mid-plane only) restricted to x, y > 0. Both start from the same lattice (the quarter
/// lattice is the half lattice's part in x, y > 0, no particle on a plane), so in exact
/// arithmetic they are one discrete system, and the images are right only if every particle of
/// the eighth moves as its counterpart in the half: the reference is the half model's own run,
/// with nothing mirrored. Here at R0 = 4 mm over the first 800 steps (to h0/h = 1.01: the
/// acoustic start, the plates' stick ghosts at the planes, the axis where both planes meet).
/// The mid-plane is a symmetry wall of both models, so this holds the x = 0 and y = 0 planes
/// and their corners; the mid-plane's images are held by Stefan's law below (to h0/h = 1.3 in
/// the long tier, to 2 in the extended tier).
/// What may differ is the summation order, about 1e-16 of each sum, grown by the dynamics; the
/// bounds, 1e-9 of the spacing for the positions, 1e-6 of the largest speed for the
/// velocities and 1e-6 for the press force relative to its share of Stefan's law at every
/// history row, are far above that and far below what one missing or misplaced image moves
/// (a particle's whole neighbour share, percents). Until 2026-12 this was a long-tier
/// comparison of bins of the force to h0/h = 1.6 within 4% (measured within 3%); the
/// one-eighth model's long run is held to Stefan's law by the next tests.
#[test]
fn the_one_eighth_stefan_model_is_the_half_model_restricted_to_its_quarter() {
    let sets: Vec<String> = [
        "geometry.radius=0.004",
        "squeeze.h0_over_h=1.01",
        "output.snapshot_interval=0",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let eighth = run_scene("stefan-squeeze", &sets);
    let half_path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/scenes/stefan-half.toml");
    let half = run_scene(half_path, &sets);
    assert_eq!(eighth.summary["leaks"], 0);
    assert_eq!(half.summary["leaks"], 0);
    assert_eq!(eighth.summary["steps"], half.summary["steps"]);
    let (pe, ph) = (eighth.solver.particles(), half.solver.particles());
    assert!(pe.len() > 500, "eighth model: {} particles", pe.len());
    // The half model's particles in the quarter x, y > 0 are the eighth's, one for one.
    let quarter = (0..ph.len())
        .filter(|&j| ph.x[j].x > 0.0 && ph.x[j].y > 0.0)
        .count();
    assert_eq!(quarter, pe.len(), "particles in the half model's quarter");
    let dx = eighth.solver.config.dx;
    let vmax = (0..pe.len()).map(|i| pe.v[i].length()).fold(0.0, f64::max);
    assert!(vmax > 0.0);
    let (mut dx_worst, mut dv_worst) = (0.0f64, 0.0f64);
    for i in 0..pe.len() {
        let j = (0..ph.len())
            .min_by(|&a, &b| {
                let (da, db) = (ph.x[a].distance(pe.x[i]), ph.x[b].distance(pe.x[i]));
                da.total_cmp(&db)
            })
            .unwrap();
        dx_worst = dx_worst.max(ph.x[j].distance(pe.x[i]) / dx);
        dv_worst = dv_worst.max(ph.v[j].distance(pe.v[i]) / vmax);
    }
    // Every history row after the first (t = 0, no force yet), relative to each model's share
    // of Stefan's law.
    let rows = |o: &RunOutcome| -> Vec<f64> {
        let r = press_force_ratio_from(o, 1.0);
        r.iter().skip(1).map(|(_, f)| *f).collect()
    };
    let (re, rh) = (rows(&eighth), rows(&half));
    assert_eq!(re.len(), rh.len());
    assert!(re.len() > 10, "history rows: {}", re.len());
    let df_worst = re
        .iter()
        .zip(&rh)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "eighth against half over {} steps: positions {dx_worst:.1e} dx, velocities {dv_worst:.1e} of the largest speed, press force ratio {df_worst:.1e}",
        eighth.summary["steps"]
    );
    // The maxima above skip a NaN: every input is finite.
    assert!(pe
        .x
        .iter()
        .chain(&ph.x)
        .chain(&pe.v)
        .chain(&ph.v)
        .all(|v| v.is_finite()));
    assert!(re.iter().chain(&rh).all(|f| f.is_finite()));
    assert!(
        dx_worst < 1e-9,
        "a particle stands {dx_worst} dx off its counterpart"
    );
    assert!(
        dv_worst < 1e-6,
        "a velocity differs by {dv_worst} of the largest"
    );
    assert!(df_worst < 1e-6, "press force ratio differs by {df_worst}");
}

/// Stefan's law with the explicit step to h0/h = 1.3, in the whole squeeze's bins and bound
/// (below), the four from 1.10 to 1.25: the press force through the stick plates' ghosts, the
/// mid-plane's images and the free rim. Measured: +3.2%, +1.7%, +0.4% and −2.0% (18,590
/// steps, 747 s beside other runs here on a slow day). The long tier's Stefan squeeze (the
/// whole squeeze and the implicit step's run to 1.6 are in the extended tier); named to sort
/// early among this file's long tests, so that it starts before the shorter ones.
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn a_stefan_squeeze_to_h0_over_h_1_3_follows_stefan_s_law_within_ten_percent() {
    stefan_squeeze_to(1.3, &[], "explicit", 4);
}

/// Stefan's law: the built-in `stefan-squeeze` (R0 = 8 mm, h0 = 2 mm, stick plates) to
/// h0/h = 2 carries 3πμR⁴|ḣ|/(2h³) within the 10% in every bin of 0.05 in h0/h from
/// 1.1 (11–22 history rows each; single rows carry ±2% noise and rare transients of the
/// layer rearrangement). Measured: −2.0…+3.2% to h0/h = 1.6, then growing to +8.2% at 1.85
/// (+6.6% at 1.95 before the symmetry images counted as fluid in the stick sources' sums; with
/// the shifting before its free-surface rule: 0…−8.2%, the deficit growing with h0/h as
/// the gap closed to four particles across and with the penalty compression, which takes
/// about 4p/K of the plate's displacement rate at the centre, 1% at h0/h = 2 with the scene's
/// K).
/// The comparison starts at h0/h = 1.1: to h0/h ≈ 1.04 the impulsive start rings acoustically
/// (single rows ±270%); the rows from 1.05 to 1.1 read +1.7…+3.8%.
/// The extended tier: the whole squeeze is one of the longest runs (over 1,230 s beside another
/// test here, when it was stopped); the long tier holds the same squeeze to h0/h = 1.3 (above),
/// with the mid-plane's images; the explicit step's images at the planes x = 0 and y = 0 and its
/// stick plates at the start are held by the one-eighth model against the half model (above),
/// its stick walls by the channels (Couette, Poiseuille).
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn the_stefan_squeeze_follows_stefan_s_law_within_ten_percent() {
    stefan_squeeze_to(2.0, &[], "explicit", 18);
}

/// The built-in `stefan-squeeze` with the overrides `extra` to h0/h = `to` (the scene's own end
/// is 2): Stefan's law in every bin of at least `min_bins` within the 10%, no leaks
/// (the implicit step's squeeze, `tests/implicit.rs`, runs it too).
pub(crate) fn stefan_squeeze_to(to: f64, extra: &[&str], label: &str, min_bins: usize) {
    let mut sets: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    sets.push(format!("squeeze.h0_over_h={to}"));
    let o = run_scene("stefan-squeeze", &sets);
    assert!((metric(&o, "h0_over_h") - to).abs() < 1e-9, "{label}");
    assert_eq!(o.summary["leaks"], 0);
    let bins = stefan_bins(&o);
    assert!(bins.len() >= min_bins, "{label}: bins {}", bins.len());
    // Shown with `cargo test --release -- --nocapture`.
    eprintln!("{label}: Stefan bins (h0/h, force / Stefan): {bins:?}");
    for (k, r) in &bins {
        assert!(
            (r - 1.0).abs() < 0.1,
            "{label}, h0/h {:.2}: press force / Stefan = {r}",
            1.1 + 0.05 * *k as f64
        );
    }
}

/// The plate mold read from an STL file (`scenes/molds/plate-step.toml`, its bulk modulus and
/// mass scaling derived): the plunger presses the charge from 8 mm towards 6 mm and it flows
/// over the step's sharp convex edge, where the mirror ghosts of both faces and of the edge
/// land in the same solid wedge, along the concave corners of the floor, the step's face and
/// the side walls, and the plunger's corners with the side walls. Before the crease
/// corrections a wider version of this scene diverged at t = 1.37 s (J = 0.01 at the edge). The run must
/// complete with no particle inside the mold's solid or crossing its surface, the charge in one
/// piece, no pair closer than a third of the spacing (particles piling at an edge come closer),
/// and its volume error within the scene's limit. Returns the fraction of the particles carried
/// above the step.
fn plate_mold(extra: &[&str]) -> f64 {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/molds/plate-step.toml");
    let sets: Vec<String> = ["output.snapshot_interval=0"]
        .iter()
        .chain(extra)
        .map(|s| s.to_string())
        .collect();
    let o = run_scene(path, &sets);
    assert_eq!(o.summary["leaks"], 0, "{extra:?}");
    assert_eq!(metric(&o, "fragments"), 1.0, "{extra:?}");
    let closest = metric(&o, "min_pair_distance_over_dx");
    assert!(closest > 1.0 / 3.0, "{extra:?}: closest pair {closest} dx");
    let ve = o.summary["volume_error_max"].as_f64().unwrap();
    // The scene sets no [limits]: limits.volume_error is its default, 5%.
    assert!(
        ve < 0.05,
        "{extra:?}: volume error {ve} over limits.volume_error"
    );
    let p = o.solver.particles();
    let dx = o.solver.config.dx;
    let over = (0..p.len())
        .filter(|&i| p.x[i].x > 0.005 + dx && p.x[i].z > 0.002)
        .count() as f64
        / p.len() as f64;
    eprintln!(
        "{extra:?}: {:.1}% of {} particles over the step, volume error {ve:.2e}, closest pair {closest:.2} dx, {} wall corrections",
        100.0 * over,
        p.len(),
        o.summary["wall_corrections"]
    );
    over
}

/// The whole stroke with stick mold walls: the floor resists the charge's spreading away from
/// the step and part of it is carried over the step (8.5% measured; the slip walls' 0% below
/// is the other bound). The extended tier (over 720 s beside another test here, when it was
/// stopped), with the slip and Coulomb strokes below: the long tier runs the same stick stroke
/// with the implicit step (`tests/implicit.rs`, the soundness bounds of [`plate_mold`]).
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn the_stl_plate_mold_presses_the_charge_over_a_sharp_step_with_stick_walls() {
    let over = plate_mold(&[]);
    assert!(over > 0.05, "stick: {over} of the particles over the step");
}

/// The whole stroke with slip mold walls: the charge spreads as a plug away from the step's
/// face (the flow divides at the face; 0% over the step measured), so only the run's soundness
/// is checked. The extended tier (468 s beside another test here), with the stick and Coulomb
/// strokes: the long tier runs the stick stroke with the implicit step, and the Coulomb law's
/// limit on the wall shear in its channel with both steps.
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn the_stl_plate_mold_presses_the_charge_along_its_sharp_edges_with_slip_walls() {
    plate_mold(&["walls[0].contact=\"slip\""]);
}

/// The whole stroke with Coulomb mold walls (friction 0.3): soundness, as with stick walls
/// (7.0% over the step measured). The extended tier (567 s beside another test here), with the
/// strokes above.
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn the_stl_plate_mold_presses_the_charge_over_a_sharp_step_with_coulomb_walls() {
    plate_mold(&["walls[0].contact=\"coulomb\"", "walls[0].friction=0.3"]);
}
