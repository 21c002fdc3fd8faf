//! Mirror ghost particles (see [`crate::walls`]): one per (particle, wall) pair within 2h + skin
//! of the wall at the last list build, reflected through the wall's closest point, with images
//! in the symmetry planes the ghost is near. Their velocity is the stick (2v_w − v_i, with a
//! capped quadratic correction for the first layer), slip (the normal component reversed) or
//! Coulomb (a blend by the stick fraction β) extension of the source's; their stress continues
//! the source's (linear extension for stick, reflection for slip) and their pressure follows
//! Adami et al. (2012), Eq. 27.

use crate::material::Sym3;
use crate::sph::domain::Domain;
use crate::sph::kernel::Kernel;
use crate::sph::neighbors::NeighborList;
use crate::sph::pairs::{
    for_each_pair, outer, stress_over_rho2, Fluid, ForceSource, NeighborSource,
};
use crate::sph::particles::Particles;
use crate::sph::reduce::REDUCE_CHUNK;
use crate::walls::{Creases, PreimageScratch, Probe, Wall, NO_PLANE, SQUARE};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Stick ghosts of particles closer to the wall than this (× dx: the first layer, at dx/2 on a
/// lattice) take the quadratic velocity extension.
const STICK_QUADRATIC_DISTANCE: f64 = 0.6;

/// The quadratic extension's change to the mirror velocity, at most this fraction of |v_i − v_w|.
const STICK_QUADRATIC_CAP: f64 = 0.5;

/// Mirror ghost particles: one per (particle, wall) pair near the wall, and its images.
#[derive(Debug, Clone, Default)]
pub struct Ghosts {
    /// Source particle.
    pub src: Vec<u32>,
    /// Wall index.
    pub wall: Vec<u16>,
    /// Position, m.
    pub x: Vec<DVec3>,
    /// Velocity, m/s.
    pub v: Vec<DVec3>,
    /// Wall normal at the source's closest point, into the fluid (R = I − 2nn reflects).
    pub n: Vec<DVec3>,
    /// σ/ρ² of the ghost, Pa·m⁶/kg².
    pub s: Vec<Sym3>,
    /// Kernel-gradient correction of the ghost (R B_src R).
    pub b: Vec<DMat3>,
    /// Velocity gradient of the ghost's mirrored field (stick −L R, slip R L R), 1/s.
    pub l: Vec<DMat3>,
    /// Stick fraction β (1 stick, 0 slip; between for Coulomb friction).
    pub beta: Vec<f64>,
    /// Ghost volume (and mass) per unit source volume: the mirror map's Jacobian
    /// ([`crate::walls::Wall::ghost_volume_ratio`]).
    pub jac: Vec<f64>,
    /// Symmetry images (bit k: the k-th symmetry wall) applied after the wall's mirror; 0 for
    /// a plain ghost. An image is the ghost seen in the mirror planes of the part, the method
    /// of images for orthogonal planes (corners where a symmetry plane meets another wall).
    pub images: Vec<u8>,
    /// The symmetry images' reflection R_S (identity for a plain ghost).
    pub reflect: Vec<DMat3>,
    /// The source's distance from the ghost's wall, m (the primary ghost is 2d behind it).
    pub dist: Vec<f64>,
    /// The ghost was near one of its wall's creases at the list build: its volume is shared
    /// with the other ghosts that land there ([`Wall::mirror_preimages`]).
    pub crease: Vec<bool>,
    /// The reach the ghosts were found with (2h + skin), m.
    pub reach: f64,
    /// The concave-crease planes a ghost is reflected in ([`Wall::crease_ghosts`]): the first
    /// instead of its source's closest point, the second after it; [`NO_PLANE`] for none.
    pub via: Vec<[u32; 2]>,
    /// The second wall of a two-wall concave corner whose tangent plane the ghost is imaged
    /// in after its own wall's mirror ([`NO_WALL`] for none).
    pub other: Vec<u16>,
    /// Stick fraction of a corner image's second reflection.
    pub beta2: Vec<f64>,
    /// The ghost's velocity as an affine map of its source's, v_g = A v_src + c, for the
    /// implicit step ([`crate::sph::implicit`]): A (`va`, dimensionless) and c (`vc`, m/s). A
    /// is the composed mirrors' (the wall's, then a crease's, corner's or symmetry plane's); the
    /// first layer's quadratic stick term enters c as its value at the step's start (lagged),
    /// so the map gives `v` at the source's current velocity.
    pub va: Vec<DMat3>,
    pub vc: Vec<DVec3>,
    /// The ghost is its source's image in a symmetry plane (with any further images): the
    /// mirrored part of the fluid itself, not a wall's extension, so the stick sources' M and
    /// stress gradients, which read the fluid alone, read it as fluid.
    pub fluid: Vec<bool>,
}

impl Ghosts {
    /// Ghost `k`'s whole reflection: its wall's mirror, then its further images (a symmetry
    /// image's stress is its source's reflected by it).
    pub fn image_reflection(&self, k: usize) -> DMat3 {
        self.reflect[k] * (DMat3::IDENTITY - outer(self.n[k], self.n[k]) * 2.0)
    }

    /// The primary mirror's offset x_g − x_src (m) of ghost `k`, over which a stick ghost's
    /// stress is continued.
    pub fn stick_offset(&self, k: usize) -> DVec3 {
        self.n[k] * (-2.0 * self.dist[k])
    }
}

/// The affine velocity map of a mirror in the plane with unit normal `n` of a wall moving at
/// `vw` (m/s) with stick fraction `beta`: v ↦ β(2v_w − v) + (1 − β)(v − 2((v − v_w)·n)n), as
/// (A, c).
fn mirror_map(n: DVec3, vw: DVec3, beta: f64) -> (DMat3, DVec3) {
    stick_slip_map(n, vw, beta, vw * 2.0)
}

/// The affine map v ↦ β(c_stick − v) + (1 − β)(v − 2((v − v_w)·n)n) of a mirror whose stick
/// extension is c_stick − v (c_stick m/s: 2v_w, plus the first layer's quadratic term), as
/// (A, c).
fn stick_slip_map(n: DVec3, vw: DVec3, beta: f64, c_stick: DVec3) -> (DMat3, DVec3) {
    let reflect = DMat3::IDENTITY - outer(n, n) * 2.0;
    (
        DMat3::IDENTITY * -beta + reflect * (1.0 - beta),
        c_stick * beta + n * (2.0 * vw.dot(n) * (1.0 - beta)),
    )
}

/// No second wall.
pub const NO_WALL: u16 = u16::MAX;

impl Ghosts {
    /// Whether ghost `k` is its source's plain mirror at its wall (not an image): the one the
    /// contact and the friction law use.
    pub fn is_plain(&self, k: usize) -> bool {
        self.images[k] == 0 && self.via[k][0] == NO_PLANE && self.other[k] == NO_WALL
    }

    /// Ghost `k`'s kernel-gradient correction R_s R B_src R R_sᵀ from its source's `b_src`
    /// (R the mirror in its wall's tangent plane, R_s its further reflection).
    pub fn kernel_correction(&self, k: usize, b_src: DMat3) -> DMat3 {
        let n = self.n[k];
        let (rk, rs) = (DMat3::IDENTITY - outer(n, n) * 2.0, self.reflect[k]);
        rs * rk * b_src * rk * rs.transpose()
    }

    pub fn len(&self) -> usize {
        self.src.len()
    }

    pub fn is_empty(&self) -> bool {
        self.src.is_empty()
    }

    /// The ghosts of every particle within `reach` (m) of a wall at time `t` (s), with their
    /// symmetry images; positions and fields are set by [`Ghosts::update_kinematics`] and
    /// [`Ghosts::update_stress`].
    pub fn find(x: &[DVec3], walls: &[Wall], creases: &[Creases], reach: f64, t: f64) -> Ghosts {
        let mut g = Ghosts {
            reach,
            ..Ghosts::default()
        };
        if walls.is_empty() {
            return g;
        }
        let found: Vec<Vec<(u32, u16)>> = x
            .par_chunks(REDUCE_CHUNK)
            .enumerate()
            .map(|(c, ch)| {
                let mut out = Vec::new();
                for (k, xi) in ch.iter().enumerate() {
                    for (w, wall) in walls.iter().enumerate() {
                        if wall.probe(*xi, t).distance < reach {
                            out.push(((c * REDUCE_CHUNK + k) as u32, w as u16));
                        }
                    }
                }
                out
            })
            .collect();
        let sym: Vec<usize> = (0..walls.len()).filter(|&w| walls[w].symmetry).collect();
        let mut extra = Vec::new();
        let found: Vec<(u32, u16)> = found.into_iter().flatten().collect();
        for (f, &(i, w)) in found.iter().enumerate() {
            g.src.push(i);
            g.wall.push(w);
            g.images.push(0);
            g.via.push([NO_PLANE; 2]);
            g.other.push(NO_WALL);
            let wall = &walls[w as usize];
            // The image in each later wall that meets this one at a concave right angle here
            // (a plunger in its reservoir): the two walls' ghosts leave the quadrant opposite
            // the fluid empty, and the image in the second wall's tangent plane fills it.
            let xi = x[i as usize];
            for &(j, b) in found[f + 1..].iter().take_while(|(j, _)| *j == i) {
                debug_assert_eq!(j, i);
                let wb = &walls[b as usize];
                if wall.symmetry || wb.symmetry {
                    continue;
                }
                let (pa, pb) = (wall.probe(xi, t), wb.probe(xi, t));
                let y = xi - pa.normal * (2.0 * pa.distance);
                let db = (y - pb.point).dot(pb.normal);
                if pa.normal.dot(pb.normal).abs() < SQUARE && db > 0.0 && pb.distance > 0.0 {
                    g.src.push(i);
                    g.wall.push(w);
                    g.images.push(0);
                    g.via.push([NO_PLANE; 2]);
                    g.other.push(b);
                }
            }
            if creases[w as usize].has_inner() {
                // The images behind the wall's concave right-angle creases.
                let pr = wall.probe(x[i as usize], t);
                extra.clear();
                wall.crease_ghosts(
                    &creases[w as usize],
                    x[i as usize],
                    &pr,
                    reach,
                    t,
                    &mut extra,
                );
                for via in &extra {
                    g.src.push(i);
                    g.wall.push(w);
                    g.images.push(0);
                    g.via.push(*via);
                    g.other.push(NO_WALL);
                }
            }
            if sym.is_empty() {
                continue;
            }
            // Images in the symmetry planes that the ghost is near, each set once: a ghost
            // of symmetry plane k only takes the planes after k.
            let pr = wall.probe(x[i as usize], t);
            let first = sym
                .iter()
                .position(|&s| s == w as usize)
                .map_or(0, |k| k + 1);
            let mut stack = vec![(x[i as usize] - pr.normal * (2.0 * pr.distance), 0u8, first)];
            while let Some((xg, set, from)) = stack.pop() {
                for (k, &s) in sym.iter().enumerate().skip(from) {
                    let ps = walls[s].probe(xg, t);
                    if ps.distance.abs() < reach {
                        let next = set | (1u8 << k);
                        g.src.push(i);
                        g.wall.push(w);
                        g.images.push(next);
                        g.via.push([NO_PLANE; 2]);
                        g.other.push(NO_WALL);
                        stack.push((xg - ps.normal * (2.0 * ps.distance), next, k + 1));
                    }
                }
            }
        }
        let n = g.src.len();
        g.fluid = g.wall.iter().map(|&w| walls[w as usize].symmetry).collect();
        g.x = vec![DVec3::ZERO; n];
        g.v = vec![DVec3::ZERO; n];
        g.n = vec![DVec3::ZERO; n];
        g.s = vec![Sym3::ZERO; n];
        g.b = vec![DMat3::IDENTITY; n];
        g.l = vec![DMat3::ZERO; n];
        g.beta = vec![1.0; n];
        g.beta2 = vec![1.0; n];
        g.jac = vec![1.0; n];
        g.reflect = vec![DMat3::IDENTITY; n];
        g.dist = vec![0.0; n];
        g.va = vec![DMat3::IDENTITY; n];
        g.vc = vec![DVec3::ZERO; n];
        // A ghost moves by at most twice its source's displacement (under skin/2 < reach)
        // between builds, and its preimages' creases are within 2 × reach of it.
        g.crease = (0..n)
            .into_par_iter()
            .map(|k| {
                let (i, w) = (g.src[k] as usize, g.wall[k] as usize);
                let c = &creases[w];
                (!c.is_empty() || c.has_inner()) && {
                    let pr = walls[w].probe(x[i], t);
                    walls[w].near_crease(c, x[i] - pr.normal * (2.0 * pr.distance), 3.0 * reach, t)
                }
            })
            .collect();
        g
    }

    /// Ghost positions, velocities and reflections from their sources at time `t` (s); `dx` is
    /// the lattice spacing, m.
    pub fn update_kinematics(
        &mut self,
        p: &Particles,
        walls: &[Wall],
        creases: &[Creases],
        domain: &Domain,
        dx: f64,
        t: f64,
    ) {
        if self.is_empty() {
            return;
        }
        let g = self;
        let (src, wall, images, crease, via, other, reach) = (
            &g.src, &g.wall, &g.images, &g.crease, &g.via, &g.other, g.reach,
        );
        let nw = walls.len();
        let sym: Vec<&Wall> = walls.iter().filter(|w| w.symmetry).collect();
        let first_layer = STICK_QUADRATIC_DISTANCE * dx;
        g.x.par_iter_mut()
            .zip(g.v.par_iter_mut())
            .zip(g.n.par_iter_mut())
            .zip(g.beta.par_iter_mut())
            .zip(g.jac.par_iter_mut())
            .zip(g.reflect.par_iter_mut())
            .zip(g.dist.par_iter_mut())
            .zip(g.beta2.par_iter_mut())
            .zip(g.va.par_iter_mut().zip(g.vc.par_iter_mut()))
            .enumerate()
            .for_each_init(
                PreimageScratch::default,
                |scratch,
                 (k, ((((((((x, v), normal), beta), jac), reflect), dist), beta2), (va, vc)))| {
                    let i = src[k] as usize;
                    let w = &walls[wall[k] as usize];
                    let c = &creases[wall[k] as usize];
                    let pr = if via[k][0] == NO_PLANE {
                        let pr = w.probe(p.x[i], t);
                        *jac = w.ghost_volume_ratio(p.x[i], &pr, t);
                        pr
                    } else {
                        // Reflected in a face plane of a concave crease (flat: volume kept).
                        let (o, n) = w.crease_plane(c, via[k][0], t);
                        let d = (p.x[i] - o).dot(n);
                        *jac = 1.0;
                        Probe {
                            distance: d,
                            normal: n,
                            point: p.x[i] - n * d,
                        }
                    };
                    let n = pr.normal;
                    let mut y = p.x[i] - n * (2.0 * pr.distance);
                    let vw = w.velocity(t);
                    // Stick: the mirror extension 2v_w − v_i, exact for a linear profile. For the
                    // first layer, the quadratic through the wall velocity, v_i and the particle's
                    // normal derivative L_i n adds 2(d L_i n − (v_i − v_w)); that term is capped at
                    // half of |v_i − v_w| (uncapped it diverges where L_i is poor, at contact lines).
                    // The implicit step's map keeps the mirror's −v_i and takes the capped
                    // quadratic term as it is now, at the step's start, into its constant c.
                    let w_rel = p.v[i] - vw;
                    let mut stick = vw - w_rel;
                    let mut quadratic = DVec3::ZERO;
                    if pr.distance < first_layer {
                        let c = (p.l[i] * n * pr.distance - w_rel) * 2.0;
                        let cap = STICK_QUADRATIC_CAP * w_rel.length();
                        let cl = c.length();
                        quadratic = if cl > cap { c * (cap / cl) } else { c };
                        stick += quadratic;
                    }
                    let slip = p.v[i] - n * (2.0 * (p.v[i] - vw).dot(n));
                    *beta = p.wall_beta[i * nw + wall[k] as usize];
                    *v = stick * *beta + slip * (1.0 - *beta);
                    (*va, *vc) = stick_slip_map(n, vw, *beta, vw * 2.0 + quadratic);
                    *normal = n;
                    *dist = pr.distance;
                    *reflect = DMat3::IDENTITY;
                    if via[k][1] != NO_PLANE {
                        // The image in the crease's second face: the same wall's extension again.
                        let (o, n2) = w.crease_plane(c, via[k][1], t);
                        y -= n2 * (2.0 * (y - o).dot(n2));
                        let slip2 = *v - n2 * (2.0 * (*v - vw).dot(n2));
                        *v = (vw * 2.0 - *v) * *beta + slip2 * (1.0 - *beta);
                        let (a2, c2) = mirror_map(n2, vw, *beta);
                        (*va, *vc) = (a2 * *va, a2 * *vc + c2);
                        *reflect = DMat3::IDENTITY - outer(n2, n2) * 2.0;
                        *beta2 = *beta;
                    }
                    if other[k] != NO_WALL {
                        // The image in the second wall's tangent plane, with that wall's extension.
                        let b = other[k] as usize;
                        let wb = &walls[b];
                        let pb = wb.probe(p.x[i], t);
                        let n2 = pb.normal;
                        y -= n2 * (2.0 * (y - pb.point).dot(n2));
                        let vb = wb.velocity(t);
                        *beta2 = p.wall_beta[i * nw + b];
                        let slip2 = *v - n2 * (2.0 * (*v - vb).dot(n2));
                        *v = (vb * 2.0 - *v) * *beta2 + slip2 * (1.0 - *beta2);
                        let (a2, c2) = mirror_map(n2, vb, *beta2);
                        (*va, *vc) = (a2 * *va, a2 * *vc + c2);
                        *reflect = DMat3::IDENTITY - outer(n2, n2) * 2.0;
                    }
                    if crease[k] && other[k] == NO_WALL {
                        // Shared with the other ghosts of this wall at the same place (a
                        // two-wall corner image is counted by neither wall's creases: it fills
                        // its quadrant once by construction).
                        *jac /= w.mirror_preimages(c, p.x[i], y, reach, t, scratch) as f64;
                    }
                    *x = domain.wrap(y);
                    if images[k] != 0 {
                        // The ghost's images in the (static) symmetry planes, in their order.
                        let mut xg = p.x[i] - n * (2.0 * pr.distance);
                        for (b, s) in sym.iter().enumerate() {
                            if images[k] & (1 << b) != 0 {
                                let ps = s.probe(xg, t);
                                xg -= ps.normal * (2.0 * ps.distance);
                                *v -= ps.normal * (2.0 * v.dot(ps.normal));
                                let rs = DMat3::IDENTITY - outer(ps.normal, ps.normal) * 2.0;
                                *reflect = rs * *reflect;
                                (*va, *vc) = (rs * *va, rs * *vc);
                            }
                        }
                        *x = domain.wrap(xg);
                    }
                },
            );
    }

    /// Ghost stresses from their sources after the material pass.
    ///
    /// A stick ghost's deviatoric stress continues its source's linearly, with the gradient of
    /// the deviatoric stress at the source from its fluid neighbours only (the symmetry images
    /// among the ghosts included, with their reflected stress), under the first-order
    /// kernel correction of that truncated neighbourhood (Bonet & Lok 1999):
    /// ∇τ_c = M⁻ᵀ Σ_j V_j (τ_j − τ_i)_c ∇W_ij for the six components c (xx, yy, zz, yz, xz, xy),
    /// M = −Σ_j V_j r_ij ⊗ ∇W_ij, Pa/m. M⁻ᵀ (`stick_mt`, zero where it is not used) comes from
    /// the gradient pass; the sums run after the material pass (with the previous step's
    /// stress, from the gradient pass, the isotropic disk front led by +5.5% at 63% fill instead
    /// of +1%). Where the neighbourhood is too thin for M to be inverted safely
    /// (det M < (1/2)³, a contact line or a lone particle), the ghost takes −RτR. `b` is the
    /// fluid's kernel-gradient correction, `gravity` the body force per unit mass (m/s²).
    #[allow(clippy::too_many_arguments)]
    pub fn update_stress<K: Kernel>(
        &mut self,
        p: &Particles,
        lists: &NeighborList,
        ghost_lists: &NeighborList,
        domain: &Domain,
        h: f64,
        gravity: DVec3,
        b: &[DMat3],
        stick_mt: &[DMat3],
        scratch: &mut StickScratch,
    ) {
        if self.is_empty() {
            return;
        }
        scratch.stress_gradients::<K>(p, lists, self, ghost_lists, domain, h, stick_mt);
        let grads = &scratch.grad;
        let g = self;
        let (src, x, normal) = (&g.src, &g.x, &g.n);
        g.s.par_iter_mut()
            .zip(g.b.par_iter_mut())
            .zip(g.l.par_iter_mut())
            .enumerate()
            .for_each(|(k, ((s, bg), lg))| {
                let i = src[k] as usize;
                let rk = DMat3::IDENTITY - outer(normal[k], normal[k]) * 2.0;
                let reflected = Sym3::sym(&(rk * p.tau[i].to_mat3() * rk));
                // Stick: −RτR; slip: RτR; Coulomb blends them with the stick fraction β.
                let beta = g.beta[k];
                // Stick: the source's stress continued linearly to the primary ghost, where its
                // gradient is known; −RτR (even shear, odd normal components) otherwise.
                let stick = match grads[i] {
                    Some(gr) => p.tau[i] + continued_increment(&gr, normal[k] * (-2.0 * g.dist[k])),
                    None => reflected * -1.0,
                };
                let tau = stick * beta + reflected * (1.0 - beta);
                // Adami et al. (2012), Eq. 27, for a wall at rest or moving uniformly.
                let pg = p.p[i] + hydrostatic_increment(p.rho[i], gravity, x[k] - p.x[i]);
                let rs = g.reflect[k];
                let rt = rs.transpose();
                // A concave crease's image is the wall's extension applied twice: the second
                // reflection is odd (stick) or even (slip) again; a symmetry image is even.
                let double = g.via[k][1] != NO_PLANE || g.other[k] != NO_WALL;
                let beta2 = g.beta2[k];
                let tau = if g.images[k] != 0 {
                    Sym3::sym(&(rs * tau.to_mat3() * rt))
                } else if double {
                    Sym3::sym(&(rs * tau.to_mat3() * rt)) * (1.0 - 2.0 * beta2)
                } else {
                    tau
                };
                *s = stress_over_rho2(tau, pg, p.rho[i]);
                *bg = rs * rk * b[i] * rk * rt;
                *lg = mirror_gradient(p.l[i], rk, beta, rs, double, beta2);
            });
    }

    /// Ghost `k`'s velocity gradient (1/s) for its source's gradient `l` (1/s): the mirrored
    /// field's, as the explicit step's ghosts carry it ([`Self::update_stress`]); linear in
    /// `l`, for the implicit step's hourglass pairs.
    pub fn gradient_map(&self, k: usize, l: DMat3) -> DMat3 {
        let (rk, double) = self.gradient_map_parts(k);
        mirror_gradient(l, rk, self.beta[k], self.reflect[k], double, self.beta2[k])
    }

    /// The adjoint of [`Self::gradient_map`] under the Frobenius product (⟨map(l), x⟩ =
    /// ⟨l, adjoint(x)⟩): where a ghost pair's term through the ghost's gradient goes back to
    /// its source's.
    pub fn gradient_map_adjoint(&self, k: usize, x: DMat3) -> DMat3 {
        let (rk, double) = self.gradient_map_parts(k);
        let (beta, beta2, rs) = (self.beta[k], self.beta2[k], self.reflect[k]);
        let rt = rs.transpose();
        // L ↦ P L Q has the adjoint X ↦ Pᵀ X Qᵀ; R_k is symmetric.
        let xa = if double {
            (x * rt) * (-beta2) + (rt * x * rs) * (1.0 - beta2)
        } else {
            rt * x * rs
        };
        (xa * rk) * (-beta) + (rk * xa * rk) * (1.0 - beta)
    }

    /// The wall's reflection R = I − 2nn of ghost `k` and whether a second wall extension (a
    /// concave crease's second face, a two-wall corner) follows it.
    fn gradient_map_parts(&self, k: usize) -> (DMat3, bool) {
        let n = self.n[k];
        (
            DMat3::IDENTITY - outer(n, n) * 2.0,
            self.via[k][1] != NO_PLANE || self.other[k] != NO_WALL,
        )
    }
}

/// The mirrored field's velocity gradient (1/s) of a source's gradient `l` (1/s) across a wall
/// of reflection `rk` with stick fraction `beta`: stick −L R, slip R L R, Coulomb blending them;
/// then the further reflection `rs`, as a symmetry image (R_s · R_sᵀ) or, when `double`, as a
/// second wall extension of stick fraction `beta2`.
fn mirror_gradient(l: DMat3, rk: DMat3, beta: f64, rs: DMat3, double: bool, beta2: f64) -> DMat3 {
    let la = (l * rk) * (-beta) + (rk * l * rk) * (1.0 - beta);
    let rt = rs.transpose();
    if double {
        (la * rs) * (-beta2) + (rs * la * rt) * (1.0 - beta2)
    } else {
        rs * la * rt
    }
}

/// The six components' gradient sums Σ_j V_j (τ_j − τ_i)_c ∇W_ij (xx, yy, zz, yz, xz, xy) of a
/// stick source's stress, Pa/m before the kernel correction: the explicit step's ghost stress
/// ([`Ghosts::update_stress`]) and the implicit step's stick continuation
/// ([`crate::sph::implicit`]) both continue the stress with them.
#[derive(Debug, Clone, Copy, Default)]
pub struct StressGradientSums([DVec3; 6]);

impl StressGradientSums {
    /// Adds one neighbour's V_j ∇W_ij (`grad`, 1/m) and stress difference `d` (Pa).
    #[inline(always)]
    pub fn add(&mut self, grad: DVec3, d: Sym3) {
        for (c, s) in [d.xx, d.yy, d.zz, d.yz, d.xz, d.xy]
            .iter()
            .zip(self.0.iter_mut())
        {
            *s += grad * *c;
        }
    }

    /// The corrected gradients M⁻ᵀ Σ … (Pa/m) under the neighbourhood's `mt` = M⁻ᵀ.
    pub fn finish(self, mt: DMat3) -> [DVec3; 6] {
        self.0.map(|s| mt * s)
    }
}

/// The stress increment ∇τ · `dx` (Pa) of the gradients `grad` (Pa/m, as
/// [`StressGradientSums::finish`]) over the offset `dx` (m).
pub fn continued_increment(grad: &[DVec3; 6], dx: DVec3) -> Sym3 {
    let c = grad.map(|v| v.dot(dx));
    Sym3::new(c[0], c[1], c[2], c[3], c[4], c[5])
}

/// The stick sources' stress gradients (kept between steps, reused).
#[derive(Debug, Clone, Default)]
pub struct StickScratch {
    /// ∇τ at each stick source after the material pass, six components, Pa/m; None for the
    /// other particles.
    pub grad: Vec<Option<[DVec3; 6]>>,
    /// Particle volumes m/ρ, m³.
    vol: Vec<f64>,
}

impl StickScratch {
    /// ∇τ at the sources of stick (or Coulomb) ghosts, into `grad`: over the fluid neighbours
    /// and the symmetry images among the ghosts (`ghosts.fluid`; an image's stress is its
    /// source's reflected, R τ Rᵀ with R the image's whole reflection), as M is.
    #[allow(clippy::too_many_arguments)]
    fn stress_gradients<K: Kernel>(
        &mut self,
        p: &Particles,
        lists: &NeighborList,
        ghosts: &Ghosts,
        ghost_lists: &NeighborList,
        domain: &Domain,
        h: f64,
        mt: &[DMat3],
    ) {
        self.vol.clear();
        self.vol
            .par_extend(p.m.par_iter().zip(&p.rho).map(|(m, r)| m / r));
        self.grad.resize(p.len(), None);
        let vol = &self.vol;
        let fluid = Fluid::new(p, &[], &[]);
        let images = ghosts.fluid.iter().any(|&f| f);
        let gsrc = GhostSource::new(ghosts, p);
        self.grad.par_iter_mut().enumerate().for_each(|(i, out)| {
            if mt[i] == DMat3::ZERO {
                *out = None;
                return;
            }
            let ti = p.tau[i];
            let mut sums = StressGradientSums::default();
            for_each_pair::<K, _>(&fluid, lists.of(i), p.x[i], domain, h, |j, r, _, f| {
                sums.add(r * (f * vol[j]), p.tau[j] - ti);
            });
            if images {
                for_each_pair::<K, _>(&gsrc, ghost_lists.of(i), p.x[i], domain, h, |k, r, _, f| {
                    if ghosts.fluid[k] {
                        let j = ghosts.src[k] as usize;
                        let rm = ghosts.image_reflection(k);
                        let tau = Sym3::sym(&(rm * p.tau[j].to_mat3() * rm.transpose()));
                        sums.add(r * (f * gsrc.vol(k)), tau - ti);
                    }
                });
            }
            *out = Some(sums.finish(mt[i]));
        });
    }
}

/// The wall ghosts as neighbours (their sources' particles give density, mass and stiffness range).
pub struct GhostSource<'a> {
    g: &'a Ghosts,
    m: &'a [f64],
    rho: &'a [f64],
    lam_min: &'a [f64],
    lam_max: &'a [f64],
}

impl<'a> GhostSource<'a> {
    /// The ghosts `g` of the particles `p`.
    pub fn new(g: &'a Ghosts, p: &'a Particles) -> GhostSource<'a> {
        GhostSource {
            g,
            m: &p.m,
            rho: &p.rho,
            lam_min: &p.lambda_min,
            lam_max: &p.lambda_max,
        }
    }
}

impl NeighborSource for GhostSource<'_> {
    #[inline(always)]
    fn x(&self, k: usize) -> DVec3 {
        self.g.x[k]
    }
    #[inline(always)]
    fn v(&self, k: usize) -> DVec3 {
        self.g.v[k]
    }
    #[inline(always)]
    fn mass(&self, k: usize) -> f64 {
        self.m[self.g.src[k] as usize] * self.g.jac[k]
    }
    #[inline(always)]
    fn rho(&self, k: usize) -> f64 {
        self.rho[self.g.src[k] as usize]
    }
}

impl ForceSource for GhostSource<'_> {
    #[inline(always)]
    fn s(&self, k: usize) -> Sym3 {
        self.g.s[k]
    }
    #[inline(always)]
    fn b(&self, k: usize) -> DMat3 {
        self.g.b[k]
    }
    #[inline(always)]
    fn l(&self, k: usize) -> DMat3 {
        self.g.l[k]
    }
    #[inline(always)]
    fn lam_min(&self, k: usize) -> f64 {
        self.lam_min[self.g.src[k] as usize]
    }
    #[inline(always)]
    fn lam_max(&self, k: usize) -> f64 {
        self.lam_max[self.g.src[k] as usize]
    }
}

/// The hydrostatic increment of a ghost's pressure over its source's, ρ_s g·(x_g − x_s) (Pa;
/// Adami et al. 2012, Eq. 27, for a wall at rest or moving uniformly): `rho` the source's
/// density (kg/m³), `gravity` (m/s²), `dx` = x_g − x_s (m). Shared by the explicit step's ghost
/// pressure and the implicit step's ([`crate::sph::implicit::Pairs::hydrostatic_force`]).
pub fn hydrostatic_increment(rho: f64, gravity: DVec3, dx: DVec3) -> f64 {
    rho * gravity.dot(dx)
}
