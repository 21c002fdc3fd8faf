//! Validation of a particle scene: geometry, particles, numerics, time, output, limits and
//! the reference.

use super::*;

pub(super) fn sph(
    file: &SceneFile,
    fiber_update: FiberUpdate,
    base: &std::path::Path,
) -> Result<SphSetup> {
    let need = " (required by kind = \"sph\")";
    let g = required(&file.geometry, "geometry", need)?;
    let pf = required(&file.particles, "particles", need)?;
    let tf = required(&file.time, "time", need)?;
    let mut dx = positive("particles.dx", pf.dx, "m")?;
    if file.resolution == Some(schema::Resolution::Seed) {
        let count = *required(
            &pf.seed_count,
            "particles.seed_count",
            " (the seed model's particle count, required by resolution = \"seed\")",
        )?;
        if count < 1 {
            return Err(Error::range(
                "particles.seed_count",
                count as f64,
                "a whole number >= 1",
            ));
        }
        // The fill volume from the raw geometry (validated below).
        let volume = match (g.shape, &g.min, &g.max, g.radius, g.height) {
            (Some(schema::ShapeName::Cylinder), _, _, Some(r), Some(h)) => {
                std::f64::consts::PI * r * r * h
            }
            (_, Some(a), Some(b), _, _) if a.len() == 3 && b.len() == 3 => {
                (0..3).map(|k| b[k] - a[k]).product()
            }
            _ => 0.0,
        };
        if volume > 0.0 {
            dx = (volume / count as f64).cbrt();
        }
    }
    let jitter = pf.jitter.unwrap_or(0.0);
    if !(0.0..0.5).contains(&jitter) {
        return Err(Error::range(
            "particles.jitter",
            jitter,
            "0 <= jitter < 0.5 (a fraction of dx)",
        ));
    }
    let seed = pf.seed.unwrap_or(1);
    if seed < 0 {
        return Err(Error::range(
            "particles.seed",
            seed as f64,
            "a whole number >= 0",
        ));
    }
    let periodic = match &g.periodic {
        None => [false; 3],
        Some(p) if p.len() == 3 => [p[0], p[1], p[2]],
        Some(p) => {
            return Err(Error::invalid(
                "geometry.periodic",
                format!("must list 3 booleans (x, y, z), got {}", p.len()),
            ))
        }
    };
    let shape = g.shape.unwrap_or(schema::ShapeName::Box);
    let fill = match shape {
        schema::ShapeName::Box => {
            for k in ["center", "radius", "height"] {
                let present = match k {
                    "center" => g.center.is_some(),
                    "radius" => g.radius.is_some(),
                    _ => g.height.is_some(),
                };
                if present {
                    return Err(Error::invalid(
                        format!("geometry.{k}"),
                        "is only for shape = \"cylinder\"",
                    ));
                }
            }
            let min = vec3(
                "geometry.min",
                required(&g.min, "geometry.min", " (m, required by shape = \"box\")")?,
            )?;
            let max = vec3(
                "geometry.max",
                required(&g.max, "geometry.max", " (m, required by shape = \"box\")")?,
            )?;
            for a in 0..3 {
                if max[a] <= min[a] {
                    return Err(Error::Range {
                        path: "geometry.max".into(),
                        value: format!("{:?}", max.to_array()),
                        allowed: format!(
                            "greater than geometry.min = {:?} along every axis",
                            min.to_array()
                        ),
                    });
                }
            }
            Fill::Box { min, max }
        }
        schema::ShapeName::Cylinder => {
            if periodic.iter().any(|&p| p) {
                return Err(Error::invalid(
                    "geometry.periodic",
                    "periodic axes need shape = \"box\"",
                ));
            }
            let center = vec3(
                "geometry.center",
                required(
                    &g.center,
                    "geometry.center",
                    " (m, required by shape = \"cylinder\")",
                )?,
            )?;
            let radius = positive(
                "geometry.radius",
                *required(&g.radius, "geometry.radius", " (m)")?,
                "m",
            )?;
            let height = positive(
                "geometry.height",
                *required(&g.height, "geometry.height", " (m)")?,
                "m",
            )?;
            Fill::Cylinder {
                center,
                radius,
                height,
            }
        }
    };
    let (dmin, dmax) = fill.bounds();
    let domain = Domain {
        min: dmin,
        max: dmax,
        periodic,
    };

    let sf = file.sph.clone().unwrap_or_default();
    let kernel = sf.kernel.unwrap_or(KernelName::WendlandC2);
    let h_factor = sf.h_factor.unwrap_or(1.3);
    if !(0.8..=3.0).contains(&h_factor) {
        return Err(Error::range(
            "sph.h_factor",
            h_factor,
            "0.8 <= h_factor <= 3 (h = h_factor * dx)",
        ));
    }
    let h = h_factor * dx;
    let skin_f = sf.skin.unwrap_or(0.25);
    if !(0.0..=2.0).contains(&skin_f) || skin_f == 0.0 {
        return Err(Error::range(
            "sph.skin",
            skin_f,
            "0 < skin <= 2 (a fraction of h)",
        ));
    }
    let skin = skin_f * h;
    let reorder_every = sf.reorder_every.unwrap_or(20);
    if reorder_every < 1 {
        return Err(Error::range(
            "sph.reorder_every",
            reorder_every as f64,
            "a whole number >= 1",
        ));
    }
    let delta = sf.density_diffusion.unwrap_or(0.0);
    if !(0.0..=1.0).contains(&delta) {
        return Err(Error::range(
            "sph.density_diffusion",
            delta,
            "0 <= delta <= 1 (0.1 typical, 0 = off)",
        ));
    }
    let alpha = sf.artificial_viscosity.unwrap_or(0.0);
    if !(0.0..=10.0).contains(&alpha) {
        return Err(Error::range(
            "sph.artificial_viscosity",
            alpha,
            "0 <= alpha <= 10 (0 = off)",
        ));
    }
    let hourglass = sf.hourglass.unwrap_or(DEFAULT_HOURGLASS);
    if !(0.0..=1.0).contains(&hourglass) {
        return Err(Error::range(
            "sph.hourglass",
            hourglass,
            "0 <= hourglass <= 1 (0.1 default, 0 = off)",
        ));
    }
    let shifting = sf.shifting.unwrap_or(DEFAULT_SHIFTING);
    if !(0.0..=1000.0).contains(&shifting) {
        return Err(Error::range(
            "sph.shifting",
            shifting,
            "0 <= shifting <= 1000 (100 default, 0 = off)",
        ));
    }
    let volume_shifting = sf.volume_shifting.unwrap_or(0.0);
    if !(0.0..=1000.0).contains(&volume_shifting) {
        return Err(Error::range(
            "sph.volume_shifting",
            volume_shifting,
            "0 <= volume_shifting <= 1000 (0 default = off)",
        ));
    }
    let gravity = match &sf.gravity {
        Some(gv) => vec3("sph.gravity", gv)?,
        None => DVec3::ZERO,
    };
    // Periodic lengths: a whole number of lattice spacings, and at least twice the list radius
    // so that the minimum image is unique.
    let size = dmax - dmin;
    for a in 0..3 {
        if periodic[a] {
            let n = size[a] / dx;
            if (n - n.round()).abs() > 1e-6 * n.max(1.0) {
                return Err(Error::invalid(
                    "geometry",
                    format!("the periodic length along {} = {} m is not a whole number of particles.dx = {} m", ["x", "y", "z"][a], size[a], dx),
                ));
            }
            let need = 2.0 * (2.0 * h + skin);
            if size[a] < need {
                return Err(Error::invalid(
                    "geometry",
                    format!(
                        "the periodic length along {} = {} m is below 2 x (kernel support + skin) = {} m; enlarge the box or reduce dx",
                        ["x", "y", "z"][a], size[a], need
                    ),
                ));
            }
        }
    }
    let cells = (0..3).map(|a| (size[a] / dx).max(1.0)).product::<f64>();
    if cells > 5.0e7 {
        return Err(Error::range(
            "particles.dx",
            dx,
            format!("a spacing giving at most 5e7 particles (this one gives about {cells:.3e})"),
        ));
    }
    // Verlet lists dominate memory: about (4π/3)((2h + skin)/dx)³ entries of 4 bytes each.
    let list = 4.0 / 3.0 * std::f64::consts::PI * ((2.0 * h + skin) / dx).powi(3);
    let bytes = cells * (1000.0 + 4.0 * list);
    if bytes > MAX_MEMORY_BYTES {
        return Err(Error::invalid(
            "sph",
            format!(
                "this resolution needs about {:.1} GB ({cells:.3e} particles with {list:.0} list entries each); at most {:.0} GB allowed: raise particles.dx or lower sph.h_factor or sph.skin",
                bytes / 1e9,
                MAX_MEMORY_BYTES / 1e9
            ),
        ));
    }

    // A squeeze ends at a gap ratio: the closing speed of the moving plates gives the time.
    let end = match (&file.squeeze, tf.end) {
        (Some(_), Some(_)) => {
            return Err(Error::invalid(
                "time.end",
                "is derived from squeeze.h0_over_h in a squeeze scene; set one of them",
            ))
        }
        (None, None) => {
            return Err(Error::MissingKey {
                path: "time.end".into(),
                why: " (s)".into(),
            })
        }
        (None, Some(e)) => positive("time.end", e, "s")?,
        (Some(sq), None) => {
            let r = sq.h0_over_h;
            if !(r > 1.0 && r <= 20.0) {
                return Err(Error::range("squeeze.h0_over_h", r, "1 < h0_over_h <= 20"));
            }
            let h0 = match fill {
                Fill::Cylinder { height, .. } => height,
                Fill::Box { min, max } => max.z - min.z,
            };
            // The plates' closing speed (one plunger at −U over a fixed plate closes at U,
            // two plates at ±U at 2U).
            let speed = crate::analysis::lubrication::closing_speed(
                file.walls
                    .iter()
                    .filter_map(|w| w.velocity.as_ref())
                    .map(|v| v.get(2).copied().unwrap_or(0.0)),
            );
            if speed.is_nan() || speed <= 0.0 {
                return Err(Error::invalid(
                    "squeeze",
                    "needs a wall with a constant velocity along z (the moving plate)",
                ));
            }
            h0 * (1.0 - 1.0 / r) / speed
        }
    };
    let fixed_dt = match &tf.dt {
        None => None,
        Some(toml::Value::String(s)) if s == "auto" => None,
        Some(toml::Value::Float(v)) => Some(positive("time.dt", *v, "s, or \"auto\"")?),
        Some(toml::Value::Integer(v)) => Some(positive("time.dt", *v as f64, "s, or \"auto\"")?),
        Some(other) => {
            return Err(Error::invalid(
                "time.dt",
                format!("must be \"auto\" or a step in seconds, got {other}"),
            ))
        }
    };
    let safety = tf.safety.unwrap_or(1.0);
    if !(safety > 0.0 && safety <= 1.0) {
        return Err(Error::range("time.safety", safety, "0 < safety <= 1"));
    }
    // Absent: derived from the scene's Reynolds number once the setup is complete.
    let mass_scaling = tf.mass_scaling.unwrap_or(1.0);
    if !(1.0..=1e12).contains(&mass_scaling) {
        return Err(Error::range(
            "time.mass_scaling",
            mass_scaling,
            "1 <= mass_scaling <= 1e12",
        ));
    }
    let max_steps = match tf.max_steps {
        None => None,
        Some(n) if n >= 1 => Some(n as u64),
        Some(n) => return Err(Error::range("time.max_steps", n as f64, "an integer >= 1")),
    };
    let integrator = integrator(tf)?;
    if matches!(integrator, Integrator::Implicit(_)) {
        // The implicit operator holds hourglass control (in its variational form), not the
        // artificial viscosity.
        if alpha > 0.0 {
            return Err(Error::invalid(
                "sph.artificial_viscosity",
                format!("the implicit step does not take this stabiliser yet (given {alpha}); give 0, or time.integrator = \"explicit\""),
            ));
        }
    }

    let initial = match &file.initial {
        None => Initial::Rest,
        Some(i) => {
            let kind = i.velocity.unwrap_or(schema::InitialName::Rest);
            let amp = |name: &str| -> Result<f64> {
                let a = *required(
                    &i.amplitude,
                    "initial.amplitude",
                    &format!(" (m/s, required by velocity = \"{name}\")"),
                )?;
                Ok(a)
            };
            match kind {
                schema::InitialName::Rest => Initial::Rest,
                schema::InitialName::ShearWave => {
                    if !periodic[2] {
                        return Err(Error::invalid(
                            "initial.velocity",
                            "\"shear-wave\" needs a box periodic along z",
                        ));
                    }
                    Initial::ShearWave {
                        amplitude: amp("shear-wave")?,
                    }
                }
                schema::InitialName::TaylorGreen => {
                    if !(periodic[0] && periodic[1]) || (size.x - size.y).abs() > 1e-9 * size.x {
                        return Err(Error::invalid(
                            "initial.velocity",
                            "\"taylor-green\" needs a box periodic along x and y with equal x and y lengths",
                        ));
                    }
                    Initial::TaylorGreen {
                        amplitude: amp("taylor-green")?,
                    }
                }
                schema::InitialName::Uniform => {
                    let v = vec3(
                        "initial.value",
                        required(
                            &i.value,
                            "initial.value",
                            " (m/s, required by velocity = \"uniform\")",
                        )?,
                    )?;
                    Initial::Uniform(v)
                }
                schema::InitialName::Extension => {
                    if periodic.iter().any(|p| *p) {
                        return Err(Error::invalid(
                            "initial.velocity",
                            "\"extension\" needs a fill that is periodic along no axis",
                        ));
                    }
                    let rate = *required(
                        &i.rate,
                        "initial.rate",
                        " (1/s, required by velocity = \"extension\")",
                    )?;
                    if !(rate.is_finite() && rate != 0.0 && rate.abs() <= 1e6) {
                        return Err(Error::range(
                            "initial.rate",
                            rate,
                            "a stretch rate with 0 < |rate| <= 1e6 1/s",
                        ));
                    }
                    Initial::Extension { rate }
                }
            }
        }
    };
    let history_rows = file
        .output
        .as_ref()
        .and_then(|o| o.history_rows)
        .unwrap_or(200);
    if !(1..=1_000_000).contains(&history_rows) {
        return Err(Error::range(
            "output.history_rows",
            history_rows as f64,
            "1 <= history_rows <= 1e6",
        ));
    }
    let lf = file.limits.clone();
    let limits = Limits {
        volume_error: lf.as_ref().and_then(|l| l.volume_error).unwrap_or(0.05),
        kinetic_to_viscous: lf
            .as_ref()
            .and_then(|l| l.kinetic_to_viscous)
            .unwrap_or(1.0),
        leaks: lf.as_ref().and_then(|l| l.leaks).unwrap_or(0),
        close_pairs: lf.as_ref().and_then(|l| l.close_pairs).unwrap_or(0.15),
        error: lf.as_ref().and_then(|l| l.action) == Some(schema::LimitAction::Error),
    };
    for (key, v) in [
        ("limits.volume_error", limits.volume_error),
        ("limits.kinetic_to_viscous", limits.kinetic_to_viscous),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(Error::range(key, v, "a number > 0"));
        }
    }
    if !(limits.close_pairs > 0.0 && limits.close_pairs <= 1.0) {
        return Err(Error::range(
            "limits.close_pairs",
            limits.close_pairs,
            "0 < close_pairs <= 1 (a fraction of the particles)",
        ));
    }
    if limits.leaks < 0 {
        return Err(Error::range(
            "limits.leaks",
            limits.leaks as f64,
            "a whole number >= 0",
        ));
    }
    let snapshot_interval = file
        .output
        .as_ref()
        .and_then(|o| o.snapshot_interval)
        .unwrap_or(end / 10.0);
    if !(snapshot_interval >= 0.0 && snapshot_interval.is_finite()) {
        return Err(Error::range(
            "output.snapshot_interval",
            snapshot_interval,
            "a finite time >= 0 s (0 writes only the last snapshot)",
        ));
    }
    let walls = walls(&file.walls, base)?;
    // No particle may start inside a wall.
    let fill_points = crate::scene::lattice::fill_lattice(&fill, &domain, dx, &walls);
    for (k, wall) in walls.iter().enumerate() {
        let inside = fill_points
            .iter()
            .filter(|x| wall.probe(**x, 0.0).distance <= 0.0)
            .count();
        if inside > 0 {
            return Err(Error::invalid(
                format!("walls[{k}]"),
                format!(
                    "`{}` overlaps the initial fill: {inside} particles start inside it",
                    wall.name
                ),
            ));
        }
    }
    let reference = file.reference.as_ref().map(|r| r.kind);
    use schema::ReferenceName as R;
    let problem = match reference {
        Some(R::Squeeze | R::Stefan) => (!matches!(fill, Fill::Cylinder { .. })
            || file.squeeze.is_none())
        .then_some("the squeeze references need shape = \"cylinder\" and a [squeeze] table"),
        Some(R::DiskFill) => (!file
            .walls
            .iter()
            .any(|w| w.shape == schema::WallShapeName::DiskCavity))
        .then_some("\"disk-fill\" needs a wall with shape = \"disk-cavity\""),
        Some(R::Couette | R::Poiseuille | R::Hydrostatic) => (!matches!(fill, Fill::Box { .. }))
            .then_some("the channel references need shape = \"box\""),
        None => None,
    };
    if let Some(message) = problem {
        return Err(Error::invalid("reference.kind", message));
    }
    Ok(SphSetup {
        numerics: super::defaults::Numerics {
            bulk_modulus: super::defaults::Choice {
                value: f64::NAN,
                derived: None,
            },
            mass_scaling: super::defaults::Choice {
                value: mass_scaling,
                derived: None,
            },
        },
        reference,
        walls,
        fill,
        domain,
        dx,
        jitter,
        seed: seed as u64,
        solver: SolverConfig {
            kernel,
            dx,
            h,
            skin,
            reorder_every: reorder_every.min(u32::MAX as i64) as u32,
            density_diffusion: delta,
            artificial_viscosity: alpha,
            hourglass,
            shifting,
            shifting_rate: sf.shifting_rate.unwrap_or(ShiftingRate::Strain),
            volume_shifting,
            shift_volume: sf.shift_volume.unwrap_or(ShiftVolume::Keep),
            gravity,
            mass_scaling,
            safety,
            fixed_dt,
            fiber_update,
            integrator,
        },
        end,
        initial,
        history_rows: history_rows as usize,
        limits,
        snapshot_interval,
        max_steps,
    })
}

/// `time.integrator` and the implicit step's settings (named errors for settings that only the
/// implicit step reads, given to the explicit one).
fn integrator(tf: &schema::TimeFile) -> Result<Integrator> {
    let implicit = tf.integrator == Some(schema::IntegratorName::Implicit);
    if !implicit {
        for (key, given) in [
            ("time.update", tf.update.is_some()),
            ("time.xi", tf.xi.is_some()),
            ("time.cg_tolerance", tf.cg_tolerance.is_some()),
            ("time.cg_max_iterations", tf.cg_max_iterations.is_some()),
            ("time.preconditioner", tf.preconditioner.is_some()),
        ] {
            if given {
                return Err(Error::invalid(
                    key,
                    "is a setting of the implicit step: give time.integrator = \"implicit\"",
                ));
            }
        }
        return Ok(Integrator::Explicit);
    }
    let update = super::element::stress_update(tf.update, tf.xi, "time")?;
    let tolerance = tf
        .cg_tolerance
        .unwrap_or(ImplicitSettings::DEFAULT.tolerance);
    if !(tolerance > 0.0 && tolerance < 1.0) {
        return Err(Error::range(
            "time.cg_tolerance",
            tolerance,
            "0 < cg_tolerance < 1 (relative residual)",
        ));
    }
    let max_iterations = tf
        .cg_max_iterations
        .unwrap_or(ImplicitSettings::DEFAULT.max_iterations as i64);
    if !(1..=10_000_000).contains(&max_iterations) {
        return Err(Error::range(
            "time.cg_max_iterations",
            max_iterations as f64,
            "an integer from 1 to 1e7",
        ));
    }
    Ok(Integrator::Implicit(ImplicitSettings {
        update,
        tolerance,
        max_iterations: max_iterations as usize,
        retries: ImplicitSettings::DEFAULT.retries,
        preconditioner: tf
            .preconditioner
            .unwrap_or(ImplicitSettings::DEFAULT.preconditioner),
    }))
}
