//! The implicit velocity operator against a dense assembly: symmetry, positive definiteness,
//! its exact diagonal blocks, the adjoint identity of its divergence, momentum, and the CG solve
//! against a dense Cholesky solve. A small jittered periodic box, 6³ particles, anisotropic
//! fibers rotated differently at every particle.

use crate::common::{metric, run_scene};
use fibersph::material::Sym3;
use fibersph::scene;
use fibersph::sph::implicit::{add_bulk, solve, BlockJacobi, Mandel, Pairs, ViscousOperator};
use fibersph::sph::kernel::{Kernel, WendlandC2};
use fibersph::sph::passes::forces::{
    ghost_hourglass_viscosity, hourglass_residual, hourglass_viscosity,
};
use glam::{DMat3, DQuat, DVec3};

/// A deterministic pseudo-random number in [−1, 1) from an integer (splitmix64).
fn rnd(seed: u64) -> f64 {
    let mut z = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

fn rvec(seed: u64) -> DVec3 {
    DVec3::new(rnd(3 * seed), rnd(3 * seed + 1), rnd(3 * seed + 2))
}

/// The box's solver after its gradient pass, with each particle's fibers rotated by its own
/// rotation, and the tangents C_i = η(fibers_i) + K J Δt I⊗I at the step `dt`. η11/η12 = 1e3.
/// K = 1e5 Pa: K Δt = 100 Pa·s at Δt = 1 ms, below η11. (With the box's derived K = 1.8e8 Pa
/// the penalty term, 1.8e5 Pa·s, is 18 η11, and block-Jacobi CG does not reach 1e-12 in 1000
/// iterations: the penalty's conditioning, which the solver's measurements take up.)
fn setup(dt: f64) -> (fibersph::sph::solver::Solver, Vec<Mandel>) {
    let s = scene::load(
        "at-rest",
        &[
            "geometry.max=[0.006,0.006,0.006]".into(),
            "sph.kernel=\"wendland-c2\"".into(),
            "material.eta11=1.0e4".into(),
            "material.eta22=50.0".into(),
            "material.bulk_modulus=1.0e5".into(),
        ],
    )
    .unwrap();
    prepare(&s, dt)
}

/// The same material between walls: a 6 × 6 × 6 box periodic in x and z, jittered by 0.2 dx,
/// on a stick floor under a moving slip lid, and the tangents at `dt`.
fn walled(dt: f64) -> (fibersph::sph::solver::Solver, Vec<Mandel>) {
    let sets: Vec<String> = WALLED.iter().map(|s| s.to_string()).collect();
    prepare(&scene::load("couette", &sets).unwrap(), dt)
}

/// `couette`'s overrides for [`walled`]'s box.
const WALLED: [&str; 10] = [
    "geometry.max=[0.006,0.006,0.006]",
    "walls[1].position=[0,0.006,0]",
    "walls[1].contact=\"slip\"",
    "particles.jitter=0.2",
    "material.model=\"anisotropic\"",
    "material.eta11=1.0e4",
    "material.eta22=50.0",
    "material.eta12=10.0",
    "material.bulk_modulus=1.0e5",
    "fibers.directions=[[1,0,0],[0,1,0],[0.5,0.5,0.7]]",
];

/// The walls' maps at their most general: a small center-gated disk mold (cavity radius 3 mm,
/// gap 0.8 mm, reservoir radius 1.6 mm with a 0.4 mm fillet, all slip) cut in half by a
/// symmetry plane x = 0, its charge filling the reservoir to a slip plunger, dx = 0.4 mm. A
/// ghost of the reservoir's curved wall has the hoop ratio r_ghost/r_src as its volume
/// (jac ≠ 1), and its image in the symmetry plane the map R_S (I − 2nnᵀ) with n radial, not
/// normal to the plane: not symmetric. The material is the walled box's; the tangents at `dt`.
fn halved_disk(dt: f64) -> (fibersph::sph::solver::Solver, Vec<Mandel>) {
    let b = scene::builtin::find("center-gated-disk").unwrap();
    let mut t: toml::Table = toml::from_str(b.text).unwrap();
    let walls = t["walls"].as_array_mut().unwrap();
    walls.push(toml::Value::Table(
        toml::from_str(
            "name = \"symmetry-x\"\nshape = \"half-space\"\nnormal = [1.0, 0.0, 0.0]\n\
             contact = \"slip\"\nsymmetry = true",
        )
        .unwrap(),
    ));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("halved-disk.toml");
    std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
    let mut sets: Vec<String> = [
        "particles.dx=0.0004",
        "geometry.radius=0.0016",
        "geometry.height=0.0024",
        "walls[0].radius=0.003",
        "walls[0].gap=0.0008",
        "walls[0].gate_radius=0.0016",
        "walls[0].reservoir_height=0.0016",
        "walls[0].gate_fillet=0.0004",
        "walls[0].contact=\"slip\"",
        "walls[1].position=[0,0,0.0024]",
    ]
    .map(String::from)
    .to_vec();
    sets.extend(WALLED[4..9].iter().map(|s| s.to_string()));
    let (solver, c) = prepare(&scene::load(path.to_str().unwrap(), &sets).unwrap(), dt);
    // The case holds what it is for: maps that are not symmetric, volumes other than 1.
    let g = &solver.boundary.ghosts;
    let asym =
        g.va.iter()
            .map(|a| {
                (*a - a.transpose())
                    .to_cols_array()
                    .into_iter()
                    .fold(0.0f64, |m, x| m.max(x.abs()))
            })
            .fold(0.0, f64::max);
    let curved = g.jac.iter().filter(|j| (**j - 1.0).abs() > 0.01).count();
    eprintln!(
        "halved disk: {} particles, {} ghosts, largest |A - A^T| {asym:.2e}, {curved} volumes off 1",
        solver.state.particles.len(),
        g.len()
    );
    assert!(asym > 0.1, "the ghost maps are symmetric ({asym:e})");
    assert!(curved > 0, "every ghost volume is 1");
    (solver, c)
}

fn prepare(s: &scene::Scene, dt: f64) -> (fibersph::sph::solver::Solver, Vec<Mandel>) {
    let mut solver = fibersph::sim::setup::solver(s).unwrap();
    {
        let p = &mut solver.state.particles;
        let np = p.np;
        for i in 0..p.len() {
            let q = DQuat::from_scaled_axis(rvec(1000 + i as u64) * 3.0);
            for d in &mut p.fiber_dir[i * np..(i + 1) * np] {
                *d = (q * *d).normalize();
            }
            // A velocity field for the gradient pass's L, which the operator's G must repeat.
            p.v[i] = rvec(7 + i as u64) * 0.01;
        }
    }
    solver.stage_gradient();
    let p = &solver.state.particles;
    let law = solver.material.viscosity;
    let k = solver.material.bulk_modulus;
    let c = (0..p.len())
        .map(|i| {
            let mut c = law.mandel_stiffness(p.fibers(i));
            add_bulk(&mut c, k, p.j(i), dt);
            c
        })
        .collect();
    (solver, c)
}

/// The implicit operator's pairs of the solver's particles after its gradient pass.
fn pairs_of(solver: &fibersph::sph::solver::Solver) -> Pairs<'_, WendlandC2> {
    Pairs::new(
        &solver.state.particles,
        &solver.grad.b,
        &solver.state.lists,
        &solver.boundary.ghosts,
        &solver.boundary.ghost_lists,
        &solver.domain,
        solver.config.h,
    )
}

/// The largest difference between `v` and the dense solution of A x = `rhs` (Cholesky for a
/// symmetric A, LU with partial pivoting otherwise), and the largest entry of that solution,
/// m/s.
fn off_dense(a: &faer::Mat<f64>, rhs: &[DVec3], v: &[DVec3], symmetric: bool) -> (f64, f64) {
    use faer::linalg::solvers::Solve;
    let b = faer::Mat::<f64>::from_fn(3 * rhs.len(), 1, |i, _| rhs[i / 3][i % 3]);
    let x = if symmetric {
        a.llt(faer::Side::Lower).expect("dense Cholesky").solve(&b)
    } else {
        a.partial_piv_lu().solve(&b)
    };
    let (mut err, mut norm) = (0.0f64, 0.0f64);
    for (k, vk) in v.iter().enumerate() {
        for c in 0..3 {
            err = err.max((vk[c] - x[(3 * k + c, 0)]).abs());
            norm = norm.max(x[(3 * k + c, 0)].abs());
        }
    }
    (err, norm)
}

/// The largest |a_ij − a_ji| of a dense operator and its largest diagonal entry, kg/s.
fn asymmetry(a: &faer::Mat<f64>) -> (f64, f64) {
    let m = a.nrows();
    let scale = (0..m).map(|i| a[(i, i)]).fold(0.0, f64::max);
    let mut asym = 0.0f64;
    for i in 0..m {
        for j in 0..i {
            asym = asym.max((a[(i, j)] - a[(j, i)]).abs());
        }
    }
    (asym, scale)
}

/// A applied to every unit vector: the dense 3N × 3N matrix, kg/s.
fn dense(op: &ViscousOperator<'_, WendlandC2>, n: usize) -> faer::Mat<f64> {
    let mut a = faer::Mat::<f64>::zeros(3 * n, 3 * n);
    let mut e = vec![DVec3::ZERO; n];
    let mut out = vec![DVec3::ZERO; n];
    for col in 0..3 * n {
        e.fill(DVec3::ZERO);
        e[col / 3][col % 3] = 1.0;
        op.apply_vec(&e, &mut out);
        for (k, o) in out.iter().enumerate() {
            for c in 0..3 {
                a[(3 * k + c, col)] = o[c];
            }
        }
    }
    a
}

/// The operator without the stick walls' stress continuation (`pairs_of` builds the pairs
/// without it): its symmetric part, which the continuation's non-symmetric wall rows are added
/// to (tested by the coarse Poiseuille profiles below, and the solve by BiCGSTAB against the
/// dense solve).
#[test]
fn the_implicit_operator_is_symmetric_positive_definite_with_exact_diagonal_blocks() {
    let dt = 1e-3; // s: the viscous terms are ~1e3 times M/Δt, a stiff step
    check_operator(setup(dt), dt);
    check_operator(walled(dt), dt);
    check_operator(halved_disk(dt), dt);
}

fn check_operator((solver, c): (fibersph::sph::solver::Solver, Vec<Mandel>), dt: f64) {
    assert_eq!(solver.boundary.ghosts.is_empty(), solver.walls().is_empty());
    let p = &solver.state.particles;
    let n = p.len();
    let pairs = pairs_of(&solver);
    let op = ViscousOperator::new(&pairs, &c, &[], 1.0 / dt);
    let a = dense(&op, n);
    let (asym, scale) = asymmetry(&a);
    let m_min = p.m.iter().copied().fold(f64::INFINITY, f64::min);
    // Symmetric to round-off: the sums of a pair's two terms differ only in their order.
    assert!(asym < 1e-12 * scale, "asymmetry {asym:e} of {scale:e}");
    let sym = faer::Mat::<f64>::from_fn(3 * n, 3 * n, |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let eig = sym.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    let (lo, hi) = eig.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), x| {
        (lo.min(*x), hi.max(*x))
    });
    eprintln!(
        "{n} particles: eigenvalues of A {lo:.4e} .. {hi:.4e} kg/s, M/Δt ≥ {:.4e}, asymmetry {asym:.2e} of {scale:.2e}",
        m_min / dt
    );
    // A = M/Δt + GᵀVCG with C ≥ 0: no eigenvalue below the smallest M/Δt (round-off of the
    // largest eigenvalue allowed), and the viscous part makes the step stiff.
    assert!(lo >= m_min / dt - 1e-12 * hi, "smallest eigenvalue {lo:e}");
    assert!(
        hi > 100.0 * m_min / dt,
        "largest eigenvalue {hi:e}: not a stiff step"
    );
    // The preconditioner's blocks are A's diagonal blocks (in the halved disk also those of
    // the particles that see a ghost of k but not k).
    let mut d = vec![DMat3::ZERO; n];
    pairs.diagonal(&c, &[], 1.0 / dt, &mut d);
    let mut worst = 0.0f64;
    for (k, b) in d.iter().enumerate() {
        for r in 0..3 {
            for s in 0..3 {
                worst = worst.max((b.col(s)[r] - a[(3 * k + r, 3 * k + s)]).abs());
            }
        }
    }
    assert!(worst < 1e-12 * scale, "diagonal blocks off by {worst:e}");
    // With hourglass control the operator stays symmetric, and positive definite: its pair
    // viscosities lagged from the box's random velocities, so that the sensor reads a share of
    // λ_max on some pairs.
    let mu_hg = pairs.hourglass_weights(0.1, &p.v, &p.l, &p.lambda_min, &p.lambda_max);
    // Between walls the ghost pairs follow the fluid pairs (the operator then holds the first
    // layers against their mirror images as the explicit step does).
    assert_eq!(mu_hg.len(), pairs.hourglass_pair_count());
    assert_eq!(
        mu_hg.len() > pairs.pair_count(),
        !solver.walls().is_empty(),
        "ghost pairs in the hourglass weights"
    );
    let top = |l: &[f64], f: fn(f64, f64) -> f64, x0| 0.05 * l.iter().copied().fold(x0, f);
    let (lo, lo_top, hi) = (
        top(&p.lambda_min, f64::min, f64::INFINITY),
        top(&p.lambda_min, f64::max, 0.0),
        top(&p.lambda_max, f64::max, 0.0),
    );
    // Between the resolved modes' c_hg (λ_min,i + λ_min,j)/4 and the odd–even mode's λ_max;
    // the ghost pairs carry the sensor's stiff part alone, from zero.
    let (fluid, ghost) = mu_hg.split_at(pairs.pair_count());
    assert!(fluid
        .iter()
        .all(|&m| m >= lo * (1.0 - 1e-12) && m <= hi * (1.0 + 1e-12)));
    assert!(ghost.iter().all(|&m| m >= 0.0 && m <= hi * (1.0 + 1e-12)));
    assert!(
        ghost.is_empty() || ghost.iter().any(|&m| m > 0.0),
        "no ghost pair's sensor reads an unresolved residual"
    );
    let stiff = mu_hg.iter().filter(|&&m| m > lo_top).count();
    eprintln!(
        "{stiff} of {} pairs above the resolved modes' viscosity",
        mu_hg.len()
    );
    assert!(stiff > 0, "the sensor reads no unresolved pair");
    let op = ViscousOperator::new(&pairs, &c, &mu_hg, 1.0 / dt);
    let a = dense(&op, n);
    let asym = asymmetry(&a).0;
    assert!(
        asym < 1e-12 * scale,
        "asymmetry with hourglass control {asym:e} of {scale:e}"
    );

    let sym = faer::Mat::<f64>::from_fn(3 * n, 3 * n, |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let eig = sym.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    let lo = eig.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(
        lo >= m_min / dt - 1e-12 * scale,
        "smallest eigenvalue with hourglass control {lo:e}"
    );
}

/// The implicit step's ghost map v_g = A_g v_src + c_g gives every ghost the velocity the
/// explicit step's extension gives it (stick with the first layer's capped quadratic term, in
/// c_g; slip; the images composed after the wall's mirror), at the sources' velocities and
/// gradients: between the stick floor and the moving slip lid of [`walled`] (jittered:
/// first-layer particles 0.3–0.7 dx from the floor), in the one-eighth Stefan model (symmetry
/// images of the stick plate) and in the center-gated disk (the plunger's corner images in the
/// reservoir, the fillet's crease ghosts), each with a random velocity field and its gradient.
#[test]
fn the_implicit_ghost_map_repeats_the_explicit_ghost_velocities_first_layer_included() {
    let (walled, _) = walled(1e-3);
    ghost_map_gap("walled box", walled, false);
    for name in ["stefan-squeeze", "center-gated-disk"] {
        let (solver, _) = prepare(&scene::load(name, &[]).unwrap(), 1e-3);
        ghost_map_gap(name, solver, true);
    }
}

/// Hourglass control's ghost pairs carry a ghost's gradient 𝓛_g(L_s) back to its source
/// through the adjoint map: ⟨𝓛_g(A), X⟩ = ⟨A, 𝓛_gᵀ(X)⟩ (Frobenius) for random A and X at every
/// ghost of the walled box (stick floor, slip lid), the one-eighth Stefan model (symmetry
/// images) and the center-gated disk (the plunger's corner images, the fillet's creases), to
/// the round-off of a few 3×3 products.
#[test]
fn the_ghosts_gradient_map_and_its_adjoint_agree() {
    let (walled, _) = walled(1e-3);
    let mut solvers = vec![("walled box", walled)];
    for name in ["stefan-squeeze", "center-gated-disk"] {
        solvers.push((name, prepare(&scene::load(name, &[]).unwrap(), 1e-3).0));
    }
    let dot = |a: DMat3, b: DMat3| {
        let (a, b) = (a.to_cols_array(), b.to_cols_array());
        a.iter().zip(&b).map(|(x, y)| x * y).sum::<f64>()
    };
    let mat = |seed: u64| DMat3::from_cols(rvec(seed), rvec(seed + 1), rvec(seed + 2));
    for (name, solver) in solvers {
        let g = &solver.boundary.ghosts;
        let mut worst = 0.0f64;
        let mut nontrivial = 0;
        for k in 0..g.len() {
            let (a, x) = (mat(3 * k as u64), mat(1_000_003 + 3 * k as u64));
            let (lhs, rhs) = (
                dot(g.gradient_map(k, a), x),
                dot(a, g.gradient_map_adjoint(k, x)),
            );
            worst = worst.max((lhs - rhs).abs());
            nontrivial += usize::from(!g.is_plain(k));
        }
        eprintln!(
            "{name}: {} ghosts ({nontrivial} not plain mirrors), adjoint off by {worst:e}",
            g.len()
        );
        assert!(!g.is_empty());
        assert!(
            name == "walled box" || nontrivial > 0,
            "{name}: no image or crease ghost"
        );
        // Entries of order one, products of three orthogonal matrices: round-off.
        assert!(worst < 1e-13, "{name}: adjoint off by {worst:e}");
    }
}

/// Hourglass control's part of the operator is the Hessian of its pair energy: for random
/// velocity fields v with their discrete gradients L = G v, vᵀ(A_hg − A)v = 2E with
/// 2E = ½ Σ_i Σ_j w_ij |e_ij|² + Σ_i Σ_g w_ig |e_ig|², e = (v_j − v_i) + ½(L_i + L_j)(x_i − x_j),
/// w = −2 μ V_i V_j (dW/dr)/r, summed here over every pair within the support found by brute
/// force: the fluid pairs, and each fluid particle's pairs with the wall ghosts, the ghost at
/// A_g v_s with the mirrored gradient 𝓛_g(L_s) and its source's mass times the map's Jacobian.
/// Each pair's viscosity μ is the sensor's, evaluated here from the pair's own lagged state
/// (the gradient pass's velocities and gradients), so a viscosity read from another pair's
/// entry fails too; and for two such fields u and v, uᵀ(A_hg − A)v and vᵀ(A_hg − A)u are
/// the energy's bilinear form (so its antisymmetric part is zero). The preconditioner's blocks
/// gain the Hessian's diagonal blocks of the energy's direct part (the residuals without their L terms: Σ w I over the fluid pairs, w BᵀB
/// over the ghost pairs with B = A_g [k is the source] − I [k is the particle]), summed here the
/// same brute-force way. In the walled box (stick floor, slip lid) and the one-eighth Stefan
/// model (the stick plate's symmetry images).
#[test]
fn hourglass_control_is_the_hessian_of_its_pair_energy_ghost_pairs_included() {
    let (walled, _) = walled(1e-3);
    // The Stefan model made anisotropic as the walled box is (the ghost pairs carry only the
    // sensor's stiff part, zero for an isotropic fluid).
    let sets: Vec<String> = WALLED[4..].iter().map(|s| s.to_string()).collect();
    let stefan = prepare(&scene::load("stefan-squeeze", &sets).unwrap(), 1e-3).0;
    let c_hg = 0.3;
    for (name, solver) in [("walled box", walled), ("stefan-squeeze", stefan)] {
        let (p, g) = (&solver.state.particles, &solver.boundary.ghosts);
        let n = p.len();
        let h = solver.config.h;
        let pairs = pairs_of(&solver);
        let c: Vec<Mandel> = (0..n)
            .map(|i| solver.material.viscosity.mandel_stiffness(p.fibers(i)))
            .collect();
        let mu_hg = pairs.hourglass_weights(c_hg, &p.v, &p.l, &p.lambda_min, &p.lambda_max);
        // Two random fields and their gradients: the form at (v, v) is 2E; at (u, v) and
        // (v, u) its bilinear form, which sees the operator's antisymmetric part too.
        let field = |seed: u64| -> (Vec<DVec3>, Vec<DMat3>) {
            let v: Vec<DVec3> = (0..n).map(|i| rvec(seed + i as u64) * 0.01).collect();
            let mut l = vec![DMat3::ZERO; n];
            pairs.gradient(&v, &mut l);
            (v, l)
        };
        let fields = [field(50_000), field(90_000)];
        // aᵀ A b with and without hourglass control.
        let form = |a: &[DVec3], b: &[DVec3], mu: &[f64]| {
            let mut ab = vec![DVec3::ZERO; n];
            ViscousOperator::new(&pairs, &c, mu, 1.0).apply_vec(b, &mut ab);
            a.iter().zip(&ab).map(|(x, y)| x.dot(*y)).sum::<f64>()
        };
        let vol = |i: usize| p.m[i] / p.rho[i];
        let lam = |i: usize, j: usize| {
            (
                (p.lambda_min[i], p.lambda_min[j]),
                (p.lambda_max[i], p.lambda_max[j]),
            )
        };
        // The brute-force sums per pair of fields (a, b): 2B(a, b) = ½ Σ_ij w e(a)·e(b) +
        // Σ_ig w e_g(a)·e_g(b), split into its fluid and ghost parts, and Σ |terms|.
        let combos = [(0, 0), (0, 1), (1, 0)];
        let mut sums = [[0.0f64; 3]; 3];
        let (mut terms, mut sensed) = (0usize, 0usize);
        // The preconditioner's hourglass blocks: the Hessian's diagonal blocks of the energy's
        // direct part (the residuals without their L terms), ∂²E/∂v_k² = Σ w BᵀB with
        // B = ∂e/∂v_k.
        let mut blocks = vec![DMat3::ZERO; n];
        for i in 0..n {
            for j in 0..n {
                let r = solver.domain.separation(p.x[i], p.x[j]);
                let d = r.length();
                if i == j || d >= 2.0 * h {
                    continue;
                }
                let (res, resolved) = hourglass_residual(p.v[j] - p.v[i], p.l[i] + p.l[j], r);
                let (lmin, lmax) = lam(i, j);
                let mu = hourglass_viscosity(c_hg, res, resolved, lmin, lmax);
                let w = -2.0 * mu * vol(i) * vol(j) * WendlandC2::f(d, h);
                let e =
                    |(v, l): &(Vec<DVec3>, Vec<DMat3>)| (v[j] - v[i]) + (l[i] + l[j]) * (r * 0.5);
                for (sum, &(a, b)) in sums.iter_mut().zip(&combos) {
                    let t = 0.5 * w * e(&fields[a]).dot(e(&fields[b]));
                    sum[0] += t;
                    sum[2] += t.abs();
                }
                blocks[i] += DMat3::IDENTITY * w;
                terms += 1;
            }
            for k in 0..g.len() {
                let r = solver.domain.separation(p.x[i], g.x[k]);
                let d = r.length();
                if d >= 2.0 * h {
                    continue;
                }
                let s = g.src[k] as usize;
                let (v0, l0) = (g.va[k] * p.v[s] + g.vc[k], g.gradient_map(k, p.l[s]));
                let (res, resolved) = hourglass_residual(v0 - p.v[i], p.l[i] + l0, r);
                let (lmin, lmax) = lam(i, s);
                let mu = ghost_hourglass_viscosity(c_hg, res, resolved, lmin, lmax);
                sensed += usize::from(mu > 0.0);
                let vol_g = p.m[s] * g.jac[k] / p.rho[s];
                let w = -2.0 * mu * vol(i) * vol_g * WendlandC2::f(d, h);
                let e = |(v, l): &(Vec<DVec3>, Vec<DMat3>)| {
                    (g.va[k] * v[s] - v[i]) + (l[i] + g.gradient_map(k, l[s])) * (r * 0.5)
                };
                for (sum, &(a, b)) in sums.iter_mut().zip(&combos) {
                    let t = w * e(&fields[a]).dot(e(&fields[b]));
                    sum[1] += t;
                    sum[2] += t.abs();
                }
                let a = g.va[k];
                if s == i {
                    blocks[i] += (a - DMat3::IDENTITY).transpose() * (a - DMat3::IDENTITY) * w;
                } else {
                    blocks[i] += DMat3::IDENTITY * w;
                    blocks[s] += a.transpose() * a * w;
                }
                terms += 1;
            }
        }
        assert_eq!(terms, pairs.hourglass_pair_count(), "{name}: pairs");
        let [fluid, ghost, _] = sums[0];
        // The ghost pairs must carry a share worth testing.
        assert!(
            sensed > 0 && ghost > 1e-3 * fluid,
            "{name}: ghost pairs {ghost:e}"
        );
        for (sum, &(a, b)) in sums.iter().zip(&combos) {
            let (fa, fb) = (&fields[a].0, &fields[b].0);
            let (with, without) = (form(fa, fb, &mu_hg), form(fa, fb, &[]));
            let reference = sum[0] + sum[1];
            let off = (with - without - reference).abs();
            // Round-off: each side is a sum of about `terms` products, and the code's side is
            // the difference of two forms that carry the viscous GᵀVCG part as well; so the
            // bound is (pairs × ε) of the largest of those sums' magnitudes.
            let scale = with.abs() + without.abs() + sum[2];
            let bound = terms as f64 * f64::EPSILON * scale;
            eprintln!(
                "{name} ({a}, {b}): {:.9e} against {reference:.9e} (fluid {:.3e}, ghost pairs {:.3e}), off by {:.1e} of it, bound {:.1e} ({terms} pairs, {sensed} ghost pairs sensed)",
                with - without,
                sum[0],
                sum[1],
                off / reference.abs(),
                bound / reference.abs()
            );
            assert!(
                off < bound,
                "{name} ({a}, {b}): off by {off:e}, bound {bound:e}"
            );
        }
        let (mut with, mut without) = (vec![DMat3::ZERO; n], vec![DMat3::ZERO; n]);
        pairs.diagonal(&c, &mu_hg, 1.0, &mut with);
        pairs.diagonal(&c, &[], 1.0, &mut without);
        let entries = |m: DMat3| m.to_cols_array();
        let largest = |b: &[DMat3]| {
            b.iter()
                .flat_map(|b| entries(*b))
                .fold(0.0f64, |a, x| a.max(x.abs()))
        };
        let worst = (0..n)
            .flat_map(|k| {
                let (code, bf) = (entries(with[k] - without[k]), entries(blocks[k]));
                (0..9).map(move |e| (code[e] - bf[e]).abs())
            })
            .fold(0.0f64, f64::max);
        let scale = largest(&with);
        eprintln!(
            "{name}: hourglass diagonal blocks off by {worst:.1e} kg/s, the blocks up to {:.3e} with it, {scale:.3e} in all",
            largest(&blocks)
        );
        // The code's side is the difference of two blocks that carry the inertia and the
        // viscous parts too, each a sum of a few hundred short products: round-off of the
        // largest entry (1e-12 of it is 1e4 ε).
        assert!(
            worst < 1e-12 * scale,
            "{name}: the preconditioner's hourglass blocks off by {worst:e} of {scale:e}"
        );
    }
}

/// Checks `solver`'s ghost map against its ghost velocities after updating them from the
/// particles' velocities and gradients; `images`: the scene must have image ghosts.
fn ghost_map_gap(name: &str, mut solver: fibersph::sph::solver::Solver, images: bool) {
    let t = solver.state.time;
    let dx = solver.config.dx;
    let domain = solver.domain;
    solver
        .boundary
        .update_kinematics(&solver.state.particles, &domain, dx, t);
    let (p, g) = (&solver.state.particles, &solver.boundary.ghosts);
    let (mut worst, mut quadratic, mut imaged) = (0.0f64, 0, 0);
    for k in 0..g.len() {
        let mapped = g.va[k] * p.v[g.src[k] as usize] + g.vc[k];
        worst = worst.max((mapped - g.v[k]).length());
        // A plain first-layer stick ghost's constant carries the quadratic term besides 2 v_w.
        let vw = solver.walls()[g.wall[k] as usize].velocity(t);
        quadratic += usize::from(g.is_plain(k) && g.beta[k] == 1.0 && g.vc[k] != vw * 2.0);
        imaged += usize::from(!g.is_plain(k));
    }
    let vmax = p.v.iter().map(|v| v.length()).fold(0.0, f64::max);
    eprintln!(
        "{name}: {} ghosts, {quadratic} with the quadratic term, {imaged} images: map off by {worst:e} of {vmax:e} m/s",
        g.len()
    );
    assert!(
        quadratic > 0,
        "{name}: no first-layer stick ghost took the quadratic term"
    );
    assert!(!images || imaged > 0, "{name}: no image ghosts");
    // The two evaluate the same terms in another order: round-off of the velocities.
    assert!(
        worst < 1e-13 * vmax.max(1e-3),
        "{name}: map off by {worst:e}"
    );
}

/// The walls' reactions balance the fluid's momentum change: after an implicit step in
/// [`walled`]'s box (a random start velocity, S = 1), with and without hourglass control,
/// Σ_i m_i (v¹_i − v⁰_i)/Δt − Σ_i m_i g = −Σ_w F_w, Newton's third law between the fluid and
/// the walls. The ghost maps cancel from this sum (each ghost's share goes to the fluid or to
/// its wall), so it checks that the reactions carry every stress the solve's force does (it
/// failed, 2.5% off, before hourglass control's share through L was added), not the maps
/// themselves; and that the slip lid takes no tangential reaction. A third case makes the
/// bottom plate a Coulomb wall under gravity whose particles slide within the step (the active
/// set's passes): the friction loads the solve used reach the fluid, and the plate carries
/// exactly their reaction.
#[test]
fn the_implicit_wall_reactions_balance_the_fluid_s_momentum_change() {
    for (hourglass, coulomb) in [("0", false), ("0.3", false), ("0.3", true)] {
        let mut sets: Vec<String> = WALLED.iter().map(|s| s.to_string()).collect();
        sets.extend([
            "time.integrator=\"implicit\"".to_string(),
            "time.dt=1e-4".to_string(),
            "time.mass_scaling=1".to_string(),
            // The balance holds to the solve's residual: solved to near round-off here.
            "time.cg_tolerance=1e-12".to_string(),
            format!("sph.hourglass={hourglass}"),
        ]);
        if coulomb {
            sets.extend([
                "walls[0].contact=\"coulomb\"".to_string(),
                "walls[0].friction=0.05".to_string(),
                "sph.gravity=[0,-9.81,0]".to_string(),
            ]);
        }
        let s = scene::load("couette", &sets).unwrap();
        let mut solver = fibersph::sim::setup::solver(&s).unwrap();
        for (i, v) in solver.state.particles.v.iter_mut().enumerate() {
            *v = rvec(31 + i as u64) * 0.01;
        }
        solver.advance(f64::INFINITY);
        if coulomb {
            let st = solver.implicit_stats;
            eprintln!(
                "coulomb: {} passes, settled {}",
                st.friction_passes, st.friction_settled
            );
            assert!(st.friction_passes > 0, "no particle slid");
        }
        let p = &solver.state.particles;
        let g = solver.config.gravity;
        let change: DVec3 = (0..p.len()).map(|i| (p.a[i] - g) * p.m[i]).sum();
        let forces = solver.boundary.wall_forces(p.len());
        let walls: DVec3 = forces.iter().copied().sum();
        let scale: f64 = forces.iter().map(|f| f.length()).sum();
        let gap = (change + walls).length();
        let lid_tangential = forces[1] - DVec3::Y * forces[1].y;
        eprintln!(
            "hourglass {hourglass}, coulomb {coulomb}: momentum change {change:?} N, walls {walls:?} N, off by {gap:e} of {scale:e}; lid tangential {lid_tangential:?}"
        );
        // Sums of the same pair terms in another order, and the solve's residual (1e-12 of
        // the right-hand side, which is of the walls' forces' size here): measured 1.4e-14 of
        // the reactions with the stick continuation (BiCGSTAB), 7.3e-13 and 1.0e-12 before
        // (CG); 1e-10 leaves room for the summation order.
        assert!(
            gap < 1e-10 * scale,
            "hourglass {hourglass}: off by {gap:e} of {scale:e}"
        );
        assert!(
            lid_tangential.length() < 1e-12 * scale,
            "slip lid's tangential reaction {lid_tangential:?}"
        );
    }
}

/// Σ_k v_k · f(S)_k, Σ_i V_i S_i : L_i, Σ_i |V_i S_i : L_i| and f(S) for the velocities `v`,
/// their gradients `l` and the stresses `s`.
fn adjoint_gap(
    pairs: &Pairs<'_, WendlandC2>,
    p: &fibersph::sph::particles::Particles,
    v: &[DVec3],
    s: &[Sym3],
    l: &[DMat3],
) -> (f64, f64, f64, Vec<DVec3>) {
    let n = v.len();
    let mut f = vec![DVec3::ZERO; n];
    let sm: Vec<DMat3> = s.iter().map(|s| s.to_mat3()).collect();
    pairs.force(&sm, &mut f);
    let work: f64 = v.iter().zip(&f).map(|(v, f)| v.dot(*f)).sum();
    let term = |i: usize| p.m[i] / p.rho[i] * s[i].ddot(Sym3::sym(&l[i]));
    let power: f64 = (0..n).map(term).sum();
    let mag: f64 = (0..n).map(|i| term(i).abs()).sum();
    (work, power, mag, f)
}

#[test]
fn the_implicit_divergence_is_the_negative_adjoint_of_the_gradient_and_conserves_momentum() {
    let (solver, _) = setup(1e-3);
    let p = &solver.state.particles;
    let n = p.len();
    let pairs = pairs_of(&solver);
    // The operator's G is the gradient pass's corrected velocity gradient.
    let v = p.v.clone();
    let mut l = vec![DMat3::ZERO; n];
    pairs.gradient(&v, &mut l);
    let largest = |m: &DMat3| m.abs().to_cols_array().iter().copied().fold(0.0, f64::max);
    let lscale = l.iter().map(largest).fold(0.0, f64::max);
    for (a, b) in l.iter().zip(&p.l) {
        assert!(
            largest(&(*a - *b)) < 1e-12 * lscale,
            "G v {a} against the gradient pass {b}"
        );
    }
    // Σ_k v_k · f(S)_k = −Σ_i V_i S_i : L_i(v) for any stresses S: f = −Gᵀ V S.
    let s: Vec<Sym3> = (0..n)
        .map(|i| {
            let a = rvec(5000 + 2 * i as u64) * 100.0;
            let b = rvec(5001 + 2 * i as u64) * 100.0;
            Sym3::new(a.x, a.y, a.z, b.x, b.y, b.z)
        })
        .collect();
    let (work, power, mag, f) = adjoint_gap(&pairs, p, &v, &s, &l);
    eprintln!("work {work:.6e} against −Σ V S:L = {:.6e}", -power);
    assert!(
        (work + power).abs() < 1e-12 * mag,
        "adjoint identity: {work:e} vs {:e}",
        -power
    );
    // Pairwise antisymmetric: the internal forces sum to zero.
    let total: DVec3 = f.iter().copied().sum();
    let fmag: f64 = f.iter().map(|f| f.length()).sum();
    assert!(total.length() < 1e-13 * fmag, "net internal force {total}");
    // Between walls the ghosts' share comes back to their sources through the adjoint: the
    // identity holds with the ghosts' linear velocity maps in G.
    let (solver, _) = walled(1e-3);
    let p = &solver.state.particles;
    let n = p.len();
    let pairs = pairs_of(&solver);
    let v = p.v.clone();
    let mut l = vec![DMat3::ZERO; n];
    pairs.gradient(&v, &mut l);
    let (work, power, mag, _) = adjoint_gap(&pairs, p, &v, &s[..n], &l);
    eprintln!(
        "between walls ({} ghosts): work {work:.6e} against −Σ V S:L = {:.6e}",
        solver.boundary.ghosts.len(),
        -power
    );
    assert!(!solver.boundary.ghosts.is_empty());
    assert!(
        (work + power).abs() < 1e-12 * mag,
        "adjoint identity between walls: {work:e} vs {:e}",
        -power
    );
}

#[test]
fn block_jacobi_cg_solves_the_implicit_step_as_a_dense_cholesky_solve_does() {
    let dt = 1e-3;
    let (solver, c) = setup(dt);
    let p = &solver.state.particles;
    let n = p.len();
    let pairs = pairs_of(&solver);
    let op = ViscousOperator::new(&pairs, &c, &[], 1.0 / dt);
    let mut d = vec![DMat3::ZERO; n];
    pairs.diagonal(&c, &[], 1.0 / dt, &mut d);
    let pre = BlockJacobi::new(&d);
    let rhs: Vec<DVec3> = (0..n).map(|i| rvec(90_000 + i as u64) * 1e-5).collect();
    let mut v = vec![DVec3::ZERO; n];
    let info = solve(&op, &pre, &rhs, &mut v, 1e-12, 1000).expect("CG converges");
    let a = dense(&op, n);
    let (err, norm) = off_dense(&a, &rhs, &v, true);
    eprintln!(
        "CG: {} iterations, residual {:.2e}; against the dense solve {:.2e} of {:.2e}",
        info.iterations, info.rel_residual, err, norm
    );
    // A relative residual of 1e-12 bounds the error by cond(A) × 1e-12 (cond ~ 1e3 here).
    assert!(err < 1e-8 * norm, "CG solution off by {err:e}");
}

/// With the stick walls' stress continuation (the walled box's stick floor) the operator is not
/// symmetric, and the step is solved by BiCGSTAB: its solution against a dense LU solve of the
/// assembled operator.
#[test]
fn bicgstab_solves_the_implicit_step_with_the_stick_continuation_as_a_dense_lu_solve_does() {
    let dt = 1e-3;
    let (solver, c) = walled(dt);
    let n = solver.state.particles.len();
    let pairs = pairs_of(&solver).with_stick_continuation(&solver.grad.stick_mt);
    assert!(pairs.has_continuation());
    let op = ViscousOperator::new(&pairs, &c, &[], 1.0 / dt);
    assert!(op.continued);
    let a = dense(&op, n);
    let (asym, scale) = asymmetry(&a);
    // The continuation's wall rows are not symmetric: far above round-off.
    assert!(asym > 1e-6 * scale, "asymmetry {asym:e} of {scale:e}");
    let mut d = vec![DMat3::ZERO; n];
    pairs.diagonal(&c, &[], 1.0 / dt, &mut d);
    let pre = BlockJacobi::new(&d);
    let rhs: Vec<DVec3> = (0..n).map(|i| rvec(91_000 + i as u64) * 1e-5).collect();
    let mut v = vec![DVec3::ZERO; n];
    let info = solve(&op, &pre, &rhs, &mut v, 1e-12, 1000).expect("BiCGSTAB converges");
    let (err, norm) = off_dense(&a, &rhs, &v, false);
    eprintln!(
        "BiCGSTAB: {} iterations, residual {:.2e}, asymmetry {asym:.2e} of {scale:.2e}; against the dense solve {err:.2e} of {norm:.2e}",
        info.iterations, info.rel_residual
    );
    // As the CG test's: a relative residual of 1e-12 bounds the error by cond(A) × 1e-12.
    assert!(err < 1e-8 * norm, "BiCGSTAB solution off by {err:e}");
}

/// The two-level preconditioner's aggregate cell for the solver's smoothing length, m.
fn tl_cell(solver: &fibersph::sph::solver::Solver) -> f64 {
    fibersph::sph::coarse::COARSE_CELL * solver.config.h
}

#[test]
fn the_two_level_coarse_matrix_is_the_galerkin_product_of_the_operator_and_cg_solves_with_it() {
    use fibersph::sph::coarse::TwoLevel;
    let dt = 1e-3;
    // Without hourglass control and with it (c_hg = 0.3, the weights of the gradient pass's
    // state), each in the periodic box and between walls (a stick floor and a slip lid, where
    // A_c holds the ghost pairs through their velocity and gradient maps).
    // The halved disk (curved walls, symmetry images: maps that are not symmetric, ghost
    // volumes other than 1) with aggregates of half the cell, or it would hold two.
    let cases = [
        (setup(dt), 0.0, 1.0),
        (walled(dt), 0.0, 1.0),
        (setup(dt), 0.3, 1.0),
        (walled(dt), 0.3, 1.0),
        (halved_disk(dt), 0.0, 0.5),
        (halved_disk(dt), 0.3, 0.5),
    ];
    for (solver, c, c_hg, cell) in cases.map(|((s, c), hg, cell)| (s, c, hg, cell)) {
        let cell = cell * tl_cell(&solver);
        let p = &solver.state.particles;
        let n = p.len();
        let pairs = pairs_of(&solver);
        let mu = if c_hg > 0.0 {
            pairs.hourglass_weights(c_hg, &p.v, &p.l, &p.lambda_min, &p.lambda_max)
        } else {
            Vec::new()
        };
        // Between walls with hourglass control the ghost pairs must hold weight, or the case
        // would not test them.
        let ghost_weights = mu
            .iter()
            .skip(pairs.pair_count())
            .filter(|w| **w > 0.0)
            .count();
        if c_hg > 0.0 && !solver.boundary.ghosts.is_empty() {
            assert!(ghost_weights > 0, "no ghost pair carries hourglass weight");
        }
        let op = ViscousOperator::new(&pairs, &c, &mu, 1.0 / dt);
        let mut d = vec![DMat3::ZERO; n];
        pairs.diagonal(&c, &mu, 1.0 / dt, &mut d);
        let tl =
            TwoLevel::new(&pairs, &d, &c, &mu, 1.0 / dt, cell).expect("the coarse matrix factors");
        let na = tl.aggregates();
        assert!(na > 1 && na < n, "{na} aggregates of {n} particles");
        // The reference: Pᵀ A P from the dense operator, P the aggregates' translations.
        let a = dense(&op, n);
        let agg = tl.aggregate_of();
        let pm = faer::Mat::<f64>::from_fn(3 * n, 3 * na, |r, col| {
            f64::from(agg[r / 3] as usize == col / 3 && r % 3 == col % 3)
        });
        let reference = pm.transpose() * &a * &pm;
        let coarse = tl.coarse_dense();
        let scale = (0..3 * na).map(|i| reference[(i, i)]).fold(0.0, f64::max);
        let mut err = 0.0f64;
        for r in 0..3 * na {
            for col in 0..3 * na {
                err = err.max((coarse[(r, col)] - reference[(r, col)]).abs());
            }
        }
        eprintln!(
            "{} ghosts ({ghost_weights} ghost pairs with hourglass weight), {n} particles, {na} aggregates, c_hg {c_hg}: A_c against P^T A P {err:.2e} of {scale:.2e}",
            solver.boundary.ghosts.len()
        );
        // The same sums in another order: round-off of the largest entry.
        assert!(
            err < 1e-12 * scale,
            "coarse matrix off by {err:e} of {scale:e}"
        );
        if ghost_weights > 0 {
            // The ghost pairs' part is far above that: A_c without it is off by a share of
            // the scale.
            let mut fluid_only = mu.clone();
            fluid_only[pairs.pair_count()..].fill(0.0);
            let without = TwoLevel::new(&pairs, &d, &c, &fluid_only, 1.0 / dt, cell)
                .expect("the coarse matrix factors")
                .coarse_dense();
            let off = (0..3 * na)
                .flat_map(|r| (0..3 * na).map(move |col| (r, col)))
                .map(|(r, col)| (without[(r, col)] - reference[(r, col)]).abs())
                .fold(0.0, f64::max);
            eprintln!("without the ghost pairs: {off:.2e} of {scale:.2e}");
            assert!(
                off > 1e-3 * scale,
                "the ghost pairs weigh {off:e} of {scale:e}"
            );
        }
        // CG with it solves the system as the dense Cholesky solve does (its iterations are
        // printed, not asserted: the coarse space does not cut them, see sph::coarse).
        let rhs: Vec<DVec3> = (0..n).map(|i| rvec(90_000 + i as u64) * 1e-5).collect();
        let mut v = vec![DVec3::ZERO; n];
        let info = solve(&op, &tl, &rhs, &mut v, 1e-12, 1000).expect("CG converges");
        let mut vj = vec![DVec3::ZERO; n];
        let jacobi = solve(&op, &BlockJacobi::new(&d), &rhs, &mut vj, 1e-12, 1000).unwrap();
        let (e, norm) = off_dense(&a, &rhs, &v, true);
        eprintln!(
            "CG iterations: two-level {}, block Jacobi {}; against the dense solve {e:.2e} of {norm:.2e}",
            info.iterations, jacobi.iterations
        );
        // As the block-Jacobi test: the residual 1e-12 times cond(A) ~ 1e3.
        assert!(e < 1e-8 * norm, "two-level CG off by {e:e}");
    }
}

/// The η12 shear wave v1 = U sin(k x3) through fibers frozen along x1 (20 particles per
/// wavelength, η12 = 100 Pa·s, η22 = 50 η12 or 2η11) with the implicit step at steps far above
/// the explicit viscous limit (∝ ρh²/η11: 1e4 times it at η11/η12 = 1e4). On the perfect
/// lattice the wave is an eigenmode of the discrete operator, with the rate γ = η12 ĝ(k)²/ρ of
/// the corrected gradient's lattice symbol ĝ (an independent lattice sum,
/// `decay_rate_discrete`), and backward Euler multiplies its amplitude by exactly
/// 1/(1 + γΔt) a step: the measured rate is ln(1 + γΔt)/Δt. What is left is CG's residual
/// (it stops at 1e-8 of the right-hand side, which the 15 steps carry into the rate) and
/// round-off: measured 2e-12 (the wave is an eigenvector, solved by CG's first iteration).
#[test]
fn the_implicit_step_decays_the_eta12_shear_wave_as_backward_euler_does_at_any_anisotropy() {
    for ratio in [10.0, 1e3, 1e4] {
        let eta12 = 100.0;
        let dx = 0.001;
        let dt = 2e-5; // s: γΔt ≈ 0.13
        let sets: Vec<String> = vec![
            format!("particles.dx={dx:e}"),
            format!("geometry.max=[{:e},{:e},0.02]", 6.0 * dx, 6.0 * dx),
            "material.model=anisotropic".into(),
            format!("material.eta11={:e}", ratio * eta12),
            format!("material.eta22={:e}", (50.0f64).min(2.0 * ratio) * eta12),
            format!("material.eta12={eta12:e}"),
            "fibers.directions=[[1,0,0]]".into(),
            "fibers.update=frozen".into(),
            "sph.hourglass=0".into(),
            "time.integrator=\"implicit\"".into(),
            format!("time.dt={dt:e}"),
            "time.end=3e-4".into(),
        ];
        let o = run_scene("shear-wave", &sets);
        let (rate, gamma) = (metric(&o, "decay_rate"), metric(&o, "decay_rate_discrete"));
        let expected = (1.0 + gamma * dt).ln() / dt;
        let s = scene::load("shear-wave", &sets).unwrap();
        let solver = fibersph::sim::setup::solver(&s).unwrap();
        let explicit = solver.limits().viscous;
        eprintln!(
            "η11/η12 = {ratio:e}: rate {rate:.3}/s, backward Euler {expected:.3}/s ({:+.2e}); the step {:.0} times the explicit viscous limit {explicit:.2e} s",
            rate / expected - 1.0,
            dt / explicit
        );
        assert!(dt > 5.0 * explicit);
        assert!((rate / expected - 1.0).abs() < 1e-6, "{rate} vs {expected}");
    }
}

/// A jittered Taylor–Green box (24 × 24 × 6 particles) with three fibers per particle at
/// η11/η12 = 1e3 and a fixed step
/// of 1e-5 s (100 times the explicit viscous limit), with a CG budget of `budget` iterations.
fn budgeted_run(
    budget: usize,
    out: &std::path::Path,
) -> fibersph::Result<fibersph::sim::run::RunOutcome> {
    let sets: Vec<String> = [
        "geometry.max=[0.024,0.024,0.006]",
        "time.integrator=\"implicit\"",
        "time.dt=1e-5",
        "time.end=3e-5",
        "particles.jitter=0.2",
        "material.model=\"anisotropic\"",
        "material.eta11=1e4",
        "material.eta22=500",
        "material.eta12=10",
        "fibers.directions=[[1,0,0],[0,1,0],[0.5,0.5,0.7]]",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([format!("time.cg_max_iterations={budget}")])
    .collect();
    let s = scene::load("taylor-green", &sets).unwrap();
    let opts = fibersph::sim::run::RunOptions {
        out: Some(out.to_path_buf()),
        threads: 0,
        restart: None,
        stop: None,
    };
    fibersph::sim::run::run(&s, &opts)
}

/// The solve's guard: a step whose CG solve does not converge within its budget is retried with
/// a quarter of the step (the inertia term m/Δt then dominates and CG needs fewer iterations),
/// and a step that fails every retry stops the run with a named error (exit status 1) that
/// names the residual, the budget and the step, keeping its history and a last snapshot. The
/// full step needs 32–34 iterations here, a quarter of it 15–16 (measured), so a budget of 20
/// takes the retry.
#[test]
fn an_implicit_solve_over_its_budget_is_retried_with_smaller_steps_then_stops_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("retried");
    if let Err(e) = budgeted_run(20, &ok) {
        panic!("the retried run stopped: {e}");
    }
    let mut rd = csv::Reader::from_path(ok.join("history.csv")).unwrap();
    let h = rd.headers().unwrap().clone();
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    let (dt, it, res, retries) = (
        col("dt"),
        col("cg_iterations"),
        col("cg_residual"),
        col("cg_retries"),
    );
    let rows: Vec<csv::StringRecord> = rd.records().map(|r| r.unwrap()).skip(1).collect();
    let num = |r: &csv::StringRecord, c: usize| r[c].parse::<f64>().unwrap();
    assert!(
        rows.iter().any(|r| num(r, retries) >= 1.0),
        "no step was retried"
    );
    for r in &rows {
        assert!(num(r, it) <= 20.0 && num(r, res) <= 1e-8, "row {r:?}");
        // A retried step is the full step over 4^retries (or the end's remainder).
        assert!(
            num(r, dt) <= 1e-5 / 4f64.powf(num(r, retries)) * (1.0 + 1e-12),
            "row {r:?}"
        );
    }
    let failed = dir.path().join("failed");
    let Err(e) = budgeted_run(1, &failed) else {
        panic!("one iteration solved the step");
    };
    let text = e.to_string();
    assert!(
        matches!(e, fibersph::Error::SolveFailed { step: 1, .. }),
        "{text}"
    );
    assert_eq!(e.exit_code(), 1);
    assert!(
        text.contains("time.cg_max_iterations = 1") && text.contains("retried 3 times"),
        "{text}"
    );
    // Its history holds the failed solve's row (its residual and retries), and a last snapshot
    // written at the stop (index 1, after the initial one) is readable.
    let mut rd = csv::Reader::from_path(failed.join("history.csv")).unwrap();
    let h = rd.headers().unwrap().clone();
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    let rows: Vec<csv::StringRecord> = rd.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 2, "the initial row and the failed step's");
    let last = &rows[1];
    assert_eq!(last[col("cg_retries")].parse::<f64>().unwrap(), 3.0);
    assert!(last[col("cg_residual")].parse::<f64>().unwrap() > 1e-8);
    let snaps = fibersph::output::snapshot::list_snapshots(&failed);
    let (index, path) = snaps.last().expect("a last snapshot");
    assert_eq!(*index, 1, "{snaps:?}");
    fibersph::output::snapshot::Snapshot::read(path).unwrap();
}

/// The odd–even (checkerboard) velocity v = (−1)^(a+b+c) e_x on a perfect lattice is a null
/// vector of the corrected gradient (every odd offset has its opposite), so the viscous
/// operator does not see it: vᵀAv = Σ m|v|²/Δt. Hourglass control gives it the energy of its
/// pair residuals e_ij = v_j − v_i (L = 0): vᵀAv − Σ m|v|²/Δt = 2E = ½ Σ_i Σ_j w_ij |v_j − v_i|²,
/// a lattice sum with w_ij = −2 μ_ij V² (dW/dr)/r. Its residual is all unresolved, so the
/// sensor lagged from it reads the stiffest mode, μ_ij = c_hg (λ_max,i + λ_max,j)/4 (the
/// scene's fibers: λ_max > λ_min).
#[test]
fn hourglass_control_gives_the_odd_even_mode_that_the_gradient_cannot_see_its_pair_energy() {
    let dt = 1e-3;
    let s = scene::load(
        "at-rest",
        &[
            "geometry.max=[0.006,0.006,0.006]".into(),
            "particles.jitter=0".into(),
            "sph.kernel=\"wendland-c2\"".into(),
            "material.bulk_modulus=1.0e5".into(),
        ],
    )
    .unwrap();
    let mut solver = fibersph::sim::setup::solver(&s).unwrap();
    solver.stage_gradient();
    let p = &solver.state.particles;
    let n = p.len();
    let law = solver.material.viscosity;
    let c: Vec<Mandel> = (0..n).map(|i| law.mandel_stiffness(p.fibers(i))).collect();
    let pairs = pairs_of(&solver);
    let dx = solver.config.dx;
    let v: Vec<DVec3> =
        p.x.iter()
            .map(|x| {
                let k = (x / dx - 0.5).round();
                let odd = (k.x + k.y + k.z) as i64 % 2 != 0;
                DVec3::X * if odd { -1.0 } else { 1.0 }
            })
            .collect();
    let mut l = vec![DMat3::ZERO; n];
    pairs.gradient(&v, &mut l);
    let lmax = l
        .iter()
        .map(|m| m.abs().to_cols_array().iter().copied().fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(lmax < 1e-9, "G v = {lmax:e} for the checkerboard");
    let quad = |op: &ViscousOperator<'_, WendlandC2>| {
        let mut av = vec![DVec3::ZERO; n];
        op.apply_vec(&v, &mut av);
        let inertia: f64 = (0..n).map(|k| p.m[k] * v[k].length_squared() / dt).sum();
        (
            v.iter().zip(&av).map(|(a, b)| a.dot(*b)).sum::<f64>() - inertia,
            inertia,
        )
    };
    let (off, inertia) = quad(&ViscousOperator::new(&pairs, &c, &[], 1.0 / dt));
    assert!(
        off.abs() < 1e-9 * inertia,
        "viscous energy of the checkerboard {off:e}"
    );
    // The pair viscosities lagged from the checkerboard itself: its residual is all
    // unresolved (L = 0), so the sensor reads the stiffest mode, c_hg (λ_max,i + λ_max,j)/4.
    let mu_hg = pairs.hourglass_weights(0.1, &v, &l, &p.lambda_min, &p.lambda_max);
    let (on, _) = quad(&ViscousOperator::new(&pairs, &c, &mu_hg, 1.0 / dt));
    // The lattice sum over every pair within the support.
    let h = solver.config.h;
    let mut expected = 0.0;
    for i in 0..n {
        for j in 0..n {
            let r = solver.domain.separation(p.x[i], p.x[j]);
            let d = r.length();
            if i != j && d < 2.0 * h {
                let vol = p.m[i] / p.rho[i] * (p.m[j] / p.rho[j]);
                let mu = 0.25 * 0.1 * (p.lambda_max[i] + p.lambda_max[j]);
                let w = -2.0 * mu * vol * WendlandC2::f(d, h);
                expected += 0.5 * w * (v[j] - v[i]).length_squared();
            }
        }
    }
    eprintln!("checkerboard: hourglass energy {on:.6e} against the lattice sum {expected:.6e}, viscous {off:.2e}, inertia {inertia:.3e}");
    assert!((on / expected - 1.0).abs() < 1e-12, "{on} vs {expected}");
}

/// The hydrostatic column with the implicit step (S = 1) for ten times the explicit test's
/// duration, over 15 steps that grow from the explicit one (2.9e-6 s) by the start
/// rule to 0.024 s: the column keeps the exact profile p = ρg(H − y) within the explicit test's
/// 1e-3 of ρgH, three times the penalty law's own compression ρgH/K = 2.9e-4 at the K it was
/// derived for (measured 2.9e-4), at rest. The floor's ghosts carry their hydrostatic pressure
/// ρ_s g·(x_g − x_s) on top of the adjoint's zero order ([`Pairs::hydrostatic_force`]):
/// without it the column holds an odd–even pressure mode, layers alternating by ±3% of ρgH
/// (measured 3.1e-2), which the gradient's adjoint cannot see.
#[test]
fn the_implicit_hydrostatic_column_keeps_the_pressure_profile_and_stays_at_rest() {
    let o = run_scene(
        "hydrostatic",
        &[
            "time.integrator=\"implicit\"".into(),
            "time.mass_scaling=1".into(),
            "time.end=5e-2".into(),
            // The explicit test's K, for which its limit is three times the penalty law's
            // compression ρgH/K = 2.9e-4 (the scene's derived K, 2.9e5 Pa, makes it 1e-3).
            "material.bulk_modulus=1.0e6".into(),
        ],
    );
    crate::walls::check_hydrostatic_profile(&o);
    // The floor carries the weight ρgH through the adjoint's reactions and the ghosts'
    // hydrostatic share's (with the latter's sign flipped it reads −5.6e-2: measured), within
    // the profile's own 1e-3 of ρgH, as the mass-scaling test reads it.
    let bottom = metric(&o, "bottom_pressure_error");
    assert!(bottom.abs() < 1e-3, "bottom pressure error {bottom:e}");
    eprintln!(
        "{} steps, largest {} s, bottom pressure error {:e}",
        o.summary["steps"],
        o.summary["dt_max"],
        metric(&o, "bottom_pressure_error")
    );
}

/// Start-up Couette flow at 20 particles across with the implicit step at Δt = 2e-5 s, seven
/// times the explicit viscous limit (2.9e-6 s), against the series solution at 0.05, 0.1, 0.2,
/// 0.5 and 1 diffusion times H²/ν, within the explicit test's 2% of U (measured 0.90%, 0.47%,
/// 0.35%, 0.06% and 1e-5 with the stick walls' stress continuation; before it 0.62%, 0.33%,
/// 0.29%, 0.05% and 1e-5 with the first layer's quadratic stick term in the ghost map and 1.68%,
/// 0.83%, 0.49%, 0.07% with the plain mirror; the explicit run's error is 0.26% at 0.05), and the
/// wall shear μU/H on each plate at steady state within the explicit test's 1%. Hourglass
/// control (the default) holds the odd–even mode: without it the profile ends as a staircase
/// of layer pairs moving together (measured, 2.5% of U at steady state).
#[test]
fn implicit_couette_start_up_follows_the_series_solution_and_the_wall_shear() {
    let sets: Vec<String> = vec!["time.integrator=\"implicit\"".into(), "time.dt=2e-5".into()];
    let o = run_scene("couette", &sets);
    let i = o
        .columns
        .iter()
        .position(|c| *c == "profile_error")
        .unwrap();
    let t_diff = 0.02f64.powi(2) / (100.0 / 1500.0);
    for frac in [0.05, 0.1, 0.2, 0.5, 1.0] {
        let row = o
            .history
            .iter()
            .min_by(|a, b| {
                (a.time - frac * t_diff)
                    .abs()
                    .total_cmp(&(b.time - frac * t_diff).abs())
            })
            .unwrap();
        assert!((row.time / t_diff - frac).abs() < 0.02);
        let e = row.extra[i];
        eprintln!("t = {frac} H²/ν: profile error {e:.5}");
        assert!(e < 0.02, "profile error {e} at {frac} H^2/nu");
    }
    let forces = o.solver.wall_forces();
    let expected = 100.0 * 0.001 / 0.02 * 0.006 * 0.006;
    eprintln!("wall forces {forces:?} against ±{expected:e} N");
    assert!(
        (forces[0].x / expected - 1.0).abs() < 0.01 && (forces[1].x / expected + 1.0).abs() < 0.01,
        "{forces:?}"
    );
}

/// Coulomb friction in the implicit step, the explicit test's case and bounds
/// (`tests/walls.rs`): the Couette cell's bottom plate loaded by gravity (normal traction
/// ρgH/2 ≈ 147 Pa against the stick shear μU/H = 5 Pa), at the implicit Couette test's
/// Δt = 2e-5 s (300 steps, about H²/ν), the sliding particles found by the step's active set.
/// Friction 0 takes no shear (round-off); friction 0.1 sticks: the series profile within the
/// explicit test's 2% at the end, and the plate's shear over its normal force within the
/// wall-shear bound of the implicit Couette test (1%, `implicit_couette_start_up_…`) of
/// (μU/H)/(ρgH/2) = 5/147.15 (the closed cell's penalty pressure keeps its mean: the plate
/// carries half the column's weight). Friction 0.02 slides: its shear over normal at the
/// limit (the sliding particles' loads are μ_f N by construction, so this checks that every
/// particle slides and that the sticking ones stay under the limit; that the loads reach the
/// fluid is the momentum-balance test's), and the fluid slips: the profile leaves the stick
/// series by more than the stick case's 2%. Every step's active set settles. In the long tier
/// since the stick continuation's BiCGSTAB (39 s of the fast tier's time).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn implicit_coulomb_friction_limits_the_wall_shear() {
    let ratio = |mu: f64| -> (f64, f64) {
        let sets: Vec<String> = vec![
            "time.integrator=\"implicit\"".into(),
            "time.dt=2e-5".into(),
            "walls[0].contact=\"coulomb\"".into(),
            format!("walls[0].friction={mu}"),
            "sph.gravity=[0,-9.81,0]".into(),
        ];
        let o = run_scene("couette", &sets);
        assert_eq!(o.summary["friction_unsettled_steps"], 0, "friction {mu}");
        let f = o.solver.wall_forces()[0];
        let i = o
            .columns
            .iter()
            .position(|c| *c == "profile_error")
            .unwrap();
        (f.x / f.y.abs(), o.history.last().unwrap().extra[i])
    };
    let (r0, _) = ratio(0.0);
    eprintln!("friction 0: shear / normal {r0:e}");
    assert!(r0.abs() < 1e-6, "no friction, no shear: {r0}");
    let (r_stick, err) = ratio(0.1);
    let stick = (100.0 * 0.001 / 0.02) / (1500.0 * 9.81 * 0.02 / 2.0);
    eprintln!(
        "friction 0.1: shear / normal {r_stick:.5} against {stick:.5}, profile error {err:.5}"
    );
    assert!(
        (r_stick / stick - 1.0).abs() < 0.01 && err < 0.02,
        "friction 0.1 sticks: ratio {r_stick}, profile error {err}"
    );
    let (r, slip_err) = ratio(0.02);
    eprintln!(
        "friction 0.02: shear / normal {r:.6}, profile off the stick series by {slip_err:.4}"
    );
    // At the limit to the active set's tolerance (loads within 1% of the last pass's).
    assert!(
        (r / 0.02 - 1.0).abs() < 0.01,
        "friction 0.02 slides at the limit: {r}"
    );
    assert!(
        slip_err > 0.02,
        "friction 0.02: the fluid does not slip ({slip_err})"
    );
}

/// Body-force Poiseuille flow to steady state with the implicit step (Δt = 4e-4 s, 140 times the
/// explicit viscous limit): the centre line at gH²/(8ν) within the explicit test's 2% (measured
/// +0.06% with the stick walls' stress continuation; before it −0.36% with the first layer's
/// quadratic stick term in the ghost map, +0.97% with the plain mirror; the explicit step reads
/// +0.07%).
#[test]
fn implicit_poiseuille_reaches_the_steady_centerline_velocity() {
    let sets: Vec<String> = vec!["time.integrator=\"implicit\"".into(), "time.dt=4e-4".into()];
    let o = run_scene("poiseuille", &sets);
    let err = metric(&o, "centerline_velocity_error");
    eprintln!("centre-line error {err:+.5}");
    assert!(err.abs() < 0.02, "centre-line error {err}");
    assert_eq!(o.summary["leaks"], 0);
}

/// The Poiseuille channel coarse, 4 and 8 particles across (the center-gated disk's and the
/// Stefan squeeze's resolutions), with both steps: the whole steady profile against the series
/// solution gy(H − y)/(2ν), its largest error relative to the centre-line speed. The wall's
/// first layer carries the largest error, which falls as dx² (measured, implicit: 1.79% and
/// 0.44%, 4.1 times less; explicit 2.17% and 0.73%); the bounds, 3% and 1%, sit above both.
/// Without the stick walls' stress continuation in the implicit step (the adjoint's wall rows
/// alone continue the stress at zero order) the first layer slipped: 46.7% and 10.8%, the first
/// layer at 2.07 and 1.46 times its series velocity (README, "Implicit step").
#[test]
fn coarse_poiseuille_profiles_follow_the_series_with_both_steps() {
    for (dx, bound) in [(0.005, 0.03), (0.0025, 0.01)] {
        for integrator in ["explicit", "implicit"] {
            let mut sets: Vec<String> = vec![
                format!("particles.dx={dx}"),
                "geometry.max=[0.04, 0.02, 0.04]".into(),
                format!("time.integrator=\"{integrator}\""),
                "output.snapshot_interval=0".into(),
            ];
            if integrator == "implicit" {
                sets.push("time.dt=4e-4".into());
            }
            let o = run_scene("poiseuille", &sets);
            let err = metric(&o, "profile_error");
            eprintln!("{integrator}, {} across: profile error {err:.4}", 0.02 / dx);
            assert!(err < bound, "{integrator}, dx = {dx}: profile error {err}");
            assert_eq!(o.summary["leaks"], 0);
        }
    }
}

/// Poiseuille flow from rest with the implicit step's own limits (no `time.dt`): at rest the
/// flow and orientation limits are infinite, and the step grows from the explicit one,
/// Δt ≤ t + Δt_explicit (its first step is the explicit step, then at most doubling the time),
/// so the start-up is resolved; the run (to 0.012 s: 13 steps, every one bound by the start)
/// reaches the steady centre line within the fixed-step test's 2%.
#[test]
fn an_implicit_run_from_rest_grows_its_step_from_the_explicit_one() {
    let sets: Vec<String> = vec!["time.integrator=\"implicit\"".into()];
    let s = scene::load("poiseuille", &sets).unwrap();
    let (solver, pf) = fibersph::sim::preflight::preflight(&s).unwrap();
    let explicit = pf.dt_limits.binding().1 * solver.config.safety;
    assert!(pf.start_steps > 0, "{pf}");
    let o = run_scene("poiseuille", &sets);
    let h = &o.history;
    // history row 0 is the initial state; row k ends step k.
    assert_eq!(h[1].binding.as_str(), "start");
    assert!(
        (h[1].dt / explicit - 1.0).abs() < 1e-12,
        "{} against {explicit}",
        h[1].dt
    );
    let mut grew = 0;
    for w in h.windows(2).skip(1) {
        assert!(
            w[1].dt <= w[0].time + explicit * (1.0 + 1e-12),
            "step {}: {} after t = {}",
            w[1].step,
            w[1].dt,
            w[0].time
        );
        grew += usize::from(w[1].binding.as_str() == "start");
    }
    eprintln!(
        "{} steps, {} of them bound by the start; last dt {:e} s",
        h.len() - 1,
        grew + 1,
        h.last().unwrap().dt
    );
    // The run takes the steps `check` predicts (the end caps the last one).
    assert!(
        h.len() as u64 - 1 <= pf.predicted_steps,
        "{} steps, {pf}",
        h.len() - 1
    );
    let err = metric(&o, "centerline_velocity_error");
    eprintln!("centre-line error {err:+.5}");
    assert!(err.abs() < 0.02, "centre-line error {err}");
}

/// `fibersph check` for an implicit run: the implicit limits, the binding one, and the explicit
/// step it replaces. The squeeze's plunger closes at 1 mm/s, so the tool limit is 0.25 h over
/// that speed exactly; the step is the smallest limit, and the derived mass scaling is 1.
#[test]
fn check_prints_the_implicit_step_its_binding_limit_and_the_explicit_step_it_replaces() {
    let s = scene::load("squeeze-flow", &["time.integrator=\"implicit\"".into()]).unwrap();
    let (solver, pf) = fibersph::sim::preflight::preflight(&s).unwrap();
    let lim = pf.implicit_limits.expect("implicit limits");
    let h = solver.config.h;
    assert!(
        (lim.tool / (0.25 * h / 1e-3) - 1.0).abs() < 1e-12,
        "{lim:?}"
    );
    let smallest = lim.flow.min(lim.orientation).min(lim.tool);
    assert_eq!(pf.dt, smallest);
    assert_eq!(pf.binding_limit, lim.binding().0);
    assert_eq!(solver.config.mass_scaling, 1.0);
    let text = pf.to_string();
    let explicit = pf.dt_limits.binding().1;
    eprintln!("{text}");
    assert!(pf.dt > 100.0 * explicit, "{} vs {explicit}", pf.dt);
    assert!(
        text.contains("replaces the explicit") && text.contains(&format!("tool {:e} s", lim.tool)),
        "{text}"
    );
}

/// The implicit path is reproducible bit for bit: with one and two threads (the pair loops
/// gather, and CG's reductions run in one order), and from a snapshot (the step reads nothing a
/// snapshot does not store: the warm start is the stored velocity, the first-increment rule
/// the stored step count, the start bound the stored time). Between walls, jittered, with
/// fibers and hourglass control; at a fixed step, and at the step's own limits with the
/// two-level preconditioner (every step bound by the start, the restart inside that ramp: its
/// coarse factorisation runs on one thread); and with a Coulomb wall, whose active set
/// re-solves within the step from the stored stick fractions.
#[test]
fn the_implicit_path_repeats_bitwise_across_threads_and_from_a_restart() {
    // At a fixed step; then at the implicit step's own limits, which start from the explicit
    // step (the start bound), with the two-level preconditioner.
    repeats_bitwise(&["time.dt=1e-4"]);
    repeats_bitwise(&["time.preconditioner=\"two-level\""]);
    // A gravity-loaded Coulomb wall at the limit (as the Coulomb test's friction 0.02): the
    // active set re-solves within the step (counted below), and its stick fractions are in the
    // snapshot.
    let a = repeats_bitwise(&[
        "time.dt=1e-4",
        "walls[0].contact=\"coulomb\"",
        "walls[0].friction=0.02",
        "sph.gravity=[0, -9.81, 0]",
    ]);
    let passes = a.summary["friction_passes"].as_u64().unwrap();
    assert!(
        passes > 0,
        "the Coulomb wall never re-solved: {}",
        a.summary
    );
}

/// Runs the implicit Couette cell with `extra` overrides with 2 and 1 threads and from its
/// second snapshot, and asserts the three end bit for bit the same; returns the first.
fn repeats_bitwise(extra: &[&str]) -> fibersph::sim::run::RunOutcome {
    let step = extra.join(" ");
    let sets: Vec<String> = [
        "time.integrator=\"implicit\"",
        "time.end=8e-4",
        "output.snapshot_interval=4e-4",
        "particles.jitter=0.2",
        "material.model=\"anisotropic\"",
        "material.eta11=1.0e3",
        "material.eta22=50.0",
        "material.eta12=10.0",
        "fibers.directions=[[1,0,0],[0,1,0],[0.5,0.5,0.7]]",
    ]
    .iter()
    .chain(extra)
    .map(|s| s.to_string())
    .collect();
    let s = scene::load("couette", &sets).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run =
        |threads: usize, out: Option<std::path::PathBuf>, restart: Option<std::path::PathBuf>| {
            let opts = fibersph::sim::run::RunOptions {
                out,
                threads,
                restart,
                stop: None,
            };
            match fibersph::sim::run::run(&s, &opts) {
                Ok(o) => o,
                Err(e) => panic!("{e}"),
            }
        };
    let full = dir.path().join("full");
    let a = run(2, Some(full.clone()), None);
    // With the same snapshots: writing one re-sorts the particles as a restart does.
    let b = run(1, Some(dir.path().join("one-thread")), None);
    let bits3 = |v: &[DVec3]| -> Vec<[u64; 3]> {
        v.iter().map(|a| a.to_array().map(f64::to_bits)).collect()
    };
    let same = |p: &fibersph::sph::particles::Particles,
                q: &fibersph::sph::particles::Particles,
                what: &str| {
        assert_eq!(p.id, q.id, "{what}: ids");
        assert_eq!(bits3(&p.x), bits3(&q.x), "{what}: positions");
        assert_eq!(bits3(&p.v), bits3(&q.v), "{what}: velocities");
        assert_eq!(p.rho, q.rho, "{what}: densities");
        assert_eq!(p.tau, q.tau, "{what}: stresses");
        assert_eq!(bits3(&p.fiber_dir), bits3(&q.fiber_dir), "{what}: fibers");
        assert_eq!(p.wall_beta, q.wall_beta, "{what}: stick fractions");
    };
    same(
        &a.solver.state.particles,
        &b.solver.state.particles,
        "1 and 2 threads",
    );
    // A copy of the run's first two snapshots, continued from the second.
    let cut = dir.path().join("cut");
    std::fs::create_dir_all(cut.join("snapshots")).unwrap();
    let snaps = fibersph::output::snapshot::list_snapshots(&full);
    assert!(snaps.len() >= 3, "{snaps:?}");
    for (_, p) in &snaps[..2] {
        std::fs::copy(p, cut.join("snapshots").join(p.file_name().unwrap())).unwrap();
    }
    let from = cut.join("snapshots").join(snaps[1].1.file_name().unwrap());
    let c = run(2, Some(cut.clone()), Some(from));
    same(
        &a.solver.state.particles,
        &c.solver.state.particles,
        "restart",
    );
    assert_eq!(a.solver.state.step, c.solver.state.step);
    let start = a
        .history
        .iter()
        .filter(|r| r.binding.as_str() == "start")
        .count();
    eprintln!(
        "{step}: {} steps, {start} bound by the start",
        a.solver.state.step
    );
    a
}

/// The lubricated squeeze to h0/h = 2 (planar fibers within ±30°, 4 across, the scene's derived
/// K, real inertia S = 1) with the implicit step's default limits at η11/η12 = 10 and 100,
/// against the exact homogeneous solution within the explicit test's bounds (D1/D2 3%, press
/// force 10%). Measured (with the start from rest): D1/D2 +1.02% and +1.37%, the force −1.3%
/// and +1.1%, in 49 and 56 steps (the explicit step takes 12,016 at η11/η12 = 10 with
/// S = 15.1). Not asserted: at η11/η12 = 1000 the default step (75 steps) reads D1/D2 +3.4%
/// and the force −9.4%, over the shape's bound (README, "Explicit against implicit").
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn implicit_lubricated_squeeze_matches_the_homogeneous_solution_at_eta11_over_eta12_10_and_100() {
    for ratio in [10.0, 100.0] {
        let sets: Vec<String> = vec![
            "time.integrator=\"implicit\"".into(),
            format!("material.eta11={:e}", 10.0 * ratio),
            "time.cg_max_iterations=20000".into(),
        ];
        let o = run_scene("squeeze-flow", &sets);
        let (shape, force) = (
            metric(&o, "d1_over_d2_error"),
            metric(&o, "press_force_error"),
        );
        eprintln!(
            "η11/η12 = {ratio}: D1/D2 {shape:+.4}, press force {force:+.4}, {} steps",
            o.summary["steps"]
        );
        assert!(
            shape.abs() < 0.03,
            "D1/D2 error {shape} at η11/η12 = {ratio}"
        );
        assert!(
            force.abs() < 0.10,
            "press force error {force} at η11/η12 = {ratio}"
        );
        assert_eq!(o.summary["leaks"], 0);
    }
}

/// The STL plate mold with the implicit step (`scenes/molds/plate-step.toml`, real inertia
/// S = 1, the scene's other numerics): the whole stroke over the sharp step, against the
/// explicit test's soundness bounds (`tests/walls.rs`, `plate_mold`): no particle inside the
/// mold's solid or crossing its surface, the charge in one piece, no pair closer than a third
/// of the spacing, the volume error within the default 5%. Before the shift was kept out of
/// the contact gap ([`fibersph::sph::boundary::Boundary::clamp_shift`]) 146 of the 1,344
/// particles were shifted through the step's face (0.1 mm a step from the gap, four times
/// their own motion; none with `sph.shifting = 0`).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn implicit_stl_plate_mold_keeps_the_charge_inside_the_sharp_step() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/molds/plate-step.toml");
    let sets: Vec<String> = vec![
        "time.integrator=\"implicit\"".into(),
        "time.mass_scaling=1".into(),
        "output.snapshot_interval=0".into(),
    ];
    let o = run_scene(path, &sets);
    let closest = metric(&o, "min_pair_distance_over_dx");
    let ve = o.summary["volume_error_max"].as_f64().unwrap();
    eprintln!(
        "implicit plate mold: {} steps, leaks {}, closest pair {closest:.2} dx, volume error {ve:.2e}, {} wall corrections",
        o.summary["steps"], o.summary["leaks"], o.summary["wall_corrections"]
    );
    assert_eq!(o.summary["leaks"], 0);
    assert_eq!(metric(&o, "fragments"), 1.0);
    assert!(closest > 1.0 / 3.0, "closest pair {closest} dx");
    assert!(ve < 0.05, "volume error {ve}");
}

/// The anisotropic disk's start at η11/η12 = 100 (η11 = 1000 Pa·s) with the implicit step, to
/// t = 0.05 s, with the bulk modulus ten times the scene's as η11 is ten times the scene's (the
/// rule of `scenes/studies/integrators-disk.toml`: at the scene's 3e4 Pa the corner's pressure
/// compresses particles by up to 33%). Where the stick reservoir wall meets the slip plunger
/// the corner's odd–even modes are excited, and with hourglass control at the resolved modes'
/// λ_min alone (before its sensor was lagged into the step, `Pairs::hourglass_weights`) the
/// first layer there ran up the wall at 5–14 cm/s against the plunger's 1 cm/s: at this bulk
/// modulus 12 cm/s and 4 particles across the walls by t = 0.035 s, at the scene's 96 by 0.05 s.
/// The reference is continuity: the plunger's flow Q = U π r_g² leaves the reservoir through
/// the gate at the mean speed Q/(2π r_g b) = U r_g/(2b), 1 cm/s, and Hele-Shaw's parabolic
/// profile peaks at 1.5 times it. The flow turning at the gate's corner runs faster than that
/// peak (the explicit step's run at the scene's bulk modulus, S = 15, to 0.035 s: 2.2 cm/s,
/// 1.5 times it); the bound, three times the peak, leaves that corner room and is 0.37 of
/// the spurious corner flow's 12 cm/s. One run each: measured 3.0 cm/s (at the scene's bulk modulus
/// 2.3 cm/s) and no leaks.
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn implicit_disk_at_eta11_over_eta12_100_keeps_its_plunger_corner_and_its_particles() {
    let o = run_scene(
        "center-gated-disk",
        &implicit_disk_sets(&[
            "material.eta11=1000.0",
            "material.bulk_modulus=3.0e5",
            "time.end=0.05",
        ]),
    );
    let (u, r_g, b) = (0.01, 0.004, 0.002); // m/s, m, m: the scene's plunger, gate and gap
    let peak = 1.5 * u * r_g / (2.0 * b);
    let fastest = o.history.iter().map(|r| r.max_speed).fold(0.0, f64::max);
    eprintln!(
        "implicit disk at eta11/eta12 = 100: {} steps, fastest particle {fastest:.4} m/s (Hele-Shaw's gate peak {peak:.4}), leaks {}",
        o.summary["steps"], o.summary["leaks"]
    );
    assert_eq!(o.summary["leaks"], 0);
    assert!(fastest < 3.0 * peak, "fastest particle {fastest} m/s");
}

/// The implicit step's settings for the disk tests: real inertia S = 1, the scene's other
/// numerics, no snapshots.
fn implicit_disk_sets(extra: &[&str]) -> Vec<String> {
    [
        "time.integrator=\"implicit\"",
        "time.mass_scaling=1",
        "output.snapshot_interval=0",
    ]
    .iter()
    .chain(extra)
    .map(|s| s.to_string())
    .collect()
}

/// Stefan's law with the implicit step (real inertia S = 1, the scene's other numerics) to
/// h0/h = 1.6, in the explicit test's bins and bound (`tests/walls.rs`): the whole mid-run range
/// where the implicit force ran low before the stick walls carried the stress continuation
/// (−4.9…−9.7% from 1.15 to 1.45 and −10.4% at 1.50; the continuation is what the first
/// layer's drag needs, README, "Implicit step"). Measured to h0/h = 2 with it: −0.1% at 1.10,
/// −3.2…−7.6% from 1.15 to 1.55 (worst at 1.50), −3.7…+3.3% from 1.60 to 1.95, 614 steps
/// (1,042 s on this machine on a fast day; the run to 1.6 is 62% of it). The explicit run's
/// bins: −2.0…+3.2% to 1.6.
/// The extended tier: past 3,316 s beside another test here on a slow day when stopped, the
/// long tier's longest run until then, and the same run to h0/h = 1.3 past 1,800 s (205
/// BiCGSTAB iterations a step on the fast day, two operator applications each, where the
/// explicit step makes one force pass). The long tier holds Stefan's law with the explicit step
/// to h0/h = 1.3 (`tests/walls.rs`); the stick continuation, whose absence this run shows in one
/// bin, has its guard in the fast tier, where the coarse Poiseuille profiles' first layer slips
/// without it (46.7% and 10.8% against the test's 3% and 1%).
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn the_implicit_stefan_squeeze_follows_stefan_s_law_within_ten_percent() {
    crate::walls::stefan_squeeze_to(
        1.6,
        &["time.integrator=\"implicit\"", "time.mass_scaling=1"],
        "implicit",
        9,
    );
}

/// The whole isotropic implicit disk fill (the extended tier's gate-pressure test reads it).
#[allow(dead_code)] // read by the extended tier's test only
fn implicit_isotropic_disk() -> &'static fibersph::sim::run::RunOutcome {
    static RUN: std::sync::OnceLock<fibersph::sim::run::RunOutcome> = std::sync::OnceLock::new();
    RUN.get_or_init(|| {
        run_scene(
            "center-gated-disk",
            &implicit_disk_sets(&["material.model=\"newtonian\"", "material.viscosity=10.0"]),
        )
    })
}

/// The center-gated disk with the implicit step (4 across, real inertia S = 1, the scene's
/// other numerics), against the references of the explicit disk tests (`tests/walls.rs`): the
/// whole isotropic fill round within 3% at 63%; the gate pressure within the explicit test's
/// 10% of Hele-Shaw's 6μQ/(πb³) ln(R/r_g) (measured +0.3% at 63% fill, 720 steps, with the
/// stick walls' stress continuation; before it −3.9% and −2.8% in two runs that differ in
/// round-off, −2.4% since the shift clamp, and −13.9% with the plain mirror, before the first
/// layer's quadratic stick term entered the ghost map: the first layer slipped). The front
/// against volume conservation √(r_g² + V_in/(πb)) is printed, not asserted, as in the explicit
/// test: the sectors' mean front leads by +5.7% at 63% (+4.46% before the continuation; the
/// explicit run's lead +4.7%, ten runs +4.2% to +5.1%), and by +6.9% with the
/// volume-consistency shift (`sph.volume_shifting = 30`: volume sum 0.919 → 0.996, gate
/// pressure −20.6%; README, "Implicit step").
/// The extended tier: the whole implicit fill is one of the long tier's longest runs (859 s
/// beside another test here); the long tier holds the implicit step on the disk with the
/// planar fibers' start below and the corner at η11/η12 = 100 above, and the gate pressure
/// against Hele-Shaw with the explicit step (`tests/walls.rs`).
#[cfg_attr(feature = "extended-tests", test, ignore = "extended tier (not in CI)")]
#[allow(dead_code)] // a test with the feature only
fn implicit_center_gated_disk_gate_pressure_follows_hele_shaw_and_stays_round() {
    let o = implicit_isotropic_disk();
    assert!(metric(o, "fill_fraction") > 0.63);
    let (front, e63, e17, gate) = (
        metric(o, "front_radius_error_63"),
        metric(o, "eccentricity_63"),
        metric(o, "eccentricity_17"),
        metric(o, "gate_pressure_error_63"),
    );
    eprintln!(
        "implicit isotropic disk: front {front:+.4} at 63%, eccentricity {e17:.4} / {e63:.4}, gate pressure {gate:+.4}, {} steps, volume error {}",
        o.summary["steps"], o.summary["volume_error_max"]
    );
    assert!(gate.abs() < 0.1, "gate pressure error at 63% fill: {gate}");
    assert!(
        (e63 - 1.0).abs() < 0.03,
        "isotropic eccentricity at 63%: {e63}"
    );
    assert_eq!(metric(o, "leaks"), 0.0);
}

/// Planar fibers within ±0.5° of x1 with the implicit step, to 17% fill: more eccentric than
/// 1.2 (seed Figs. 7–8; the explicit test's bound, which the isotropic fill's round front,
/// within 3% of 1, is below; measured
/// 1.379 with the hourglass sensor lagged into the step, 1.393 before it with the stick
/// continuation, 1.355 before that, the isotropic fill 1.000).
#[test]
#[ignore = "long tier (minutes): cargo test --release -- --ignored"]
fn implicit_center_gated_disk_fronts_follow_the_fiber_spread() {
    let a = run_scene("center-gated-disk", &implicit_disk_sets(&["time.end=0.19"]));
    let ea = metric(&a, "eccentricity_17");
    eprintln!("implicit disk, θ = 0.5°: eccentricity {ea:.4} at 17% fill");
    assert!(ea > 1.2, "θ = 0.5°: {ea}");
    assert_eq!(metric(&a, "leaks"), 0.0);
}
