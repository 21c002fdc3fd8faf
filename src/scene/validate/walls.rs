//! Validation of the `[[walls]]` tables: shapes, poses, motion, contact laws.

use super::*;

pub(super) fn walls(
    files: &[schema::WallFile],
    base: &std::path::Path,
) -> Result<Vec<crate::walls::Wall>> {
    use crate::walls::{self as w, Motion, Wall};
    let mut out = Vec::with_capacity(files.len());
    for (k, f) in files.iter().enumerate() {
        let p = format!("walls[{k}]");
        let name = f.name.clone().unwrap_or_else(|| format!("wall{k}"));
        let position = match &f.position {
            Some(v) => vec3(&format!("{p}.position"), v)?,
            None => DVec3::ZERO,
        };
        let rotation = match &f.rotation {
            Some(v) => {
                let a = vec3(&format!("{p}.rotation"), v)?;
                if a.length() > 0.0 {
                    glam::DQuat::from_scaled_axis(a)
                } else {
                    glam::DQuat::IDENTITY
                }
            }
            None => glam::DQuat::IDENTITY,
        };
        let only = |key: &str, present: bool, shape: &str| -> Result<()> {
            if present {
                Err(Error::invalid(
                    format!("{p}.{key}"),
                    format!("is not used by shape = \"{shape}\""),
                ))
            } else {
                Ok(())
            }
        };
        use schema::WallShapeName as S;
        let shape_name = match f.shape {
            S::HalfSpace => "half-space",
            S::Cuboid => "cuboid",
            S::Cylinder => "cylinder",
            S::Mesh => "mesh",
            S::DiskCavity => "disk-cavity",
        };
        only(
            "normal",
            f.normal.is_some() && f.shape != S::HalfSpace,
            shape_name,
        )?;
        only(
            "half_extents",
            f.half_extents.is_some() && f.shape != S::Cuboid,
            shape_name,
        )?;
        only(
            "radius",
            f.radius.is_some() && !matches!(f.shape, S::Cylinder | S::DiskCavity),
            shape_name,
        )?;
        only(
            "gap",
            f.gap.is_some() && f.shape != S::DiskCavity,
            shape_name,
        )?;
        only(
            "gate_radius",
            f.gate_radius.is_some() && f.shape != S::DiskCavity,
            shape_name,
        )?;
        only(
            "reservoir_height",
            f.reservoir_height.is_some() && f.shape != S::DiskCavity,
            shape_name,
        )?;
        only(
            "gate_fillet",
            f.gate_fillet.is_some() && f.shape != S::DiskCavity,
            shape_name,
        )?;
        only(
            "half_height",
            f.half_height.is_some() && f.shape != S::Cylinder,
            shape_name,
        )?;
        only("file", f.file.is_some() && f.shape != S::Mesh, shape_name)?;
        only(
            "fluid",
            f.fluid.is_some() && f.shape == S::HalfSpace,
            shape_name,
        )?;
        let geometry = match f.shape {
            S::HalfSpace => {
                let n = unit(
                    &format!("{p}.normal"),
                    required(
                        &f.normal,
                        &format!("{p}.normal"),
                        " (required by shape = \"half-space\")",
                    )?,
                )?;
                w::plane(n)
            }
            S::Cuboid => {
                let he = vec3(
                    &format!("{p}.half_extents"),
                    required(
                        &f.half_extents,
                        &format!("{p}.half_extents"),
                        " (m, required by shape = \"cuboid\")",
                    )?,
                )?;
                if he.min_element() <= 0.0 {
                    return Err(Error::Range {
                        path: format!("{p}.half_extents"),
                        value: format!("{:?}", he.to_array()),
                        allowed: "> 0 m on every axis".into(),
                    });
                }
                w::cuboid(he)
            }
            S::Cylinder => {
                let r = positive(
                    &format!("{p}.radius"),
                    *required(&f.radius, &format!("{p}.radius"), " (m)")?,
                    "m",
                )?;
                let hh = positive(
                    &format!("{p}.half_height"),
                    *required(&f.half_height, &format!("{p}.half_height"), " (m)")?,
                    "m",
                )?;
                w::cylinder(r, hh)
            }
            S::DiskCavity => {
                let num = |v: &Option<f64>, key: &str| -> Result<f64> {
                    let x = *required(
                        v,
                        &format!("{p}.{key}"),
                        " (m, required by shape = \"disk-cavity\")",
                    )?;
                    positive(&format!("{p}.{key}"), x, "m")
                };
                let radius = num(&f.radius, "radius")?;
                let gap = num(&f.gap, "gap")?;
                let gate = num(&f.gate_radius, "gate_radius")?;
                let reservoir = num(&f.reservoir_height, "reservoir_height")?;
                if gate >= radius {
                    return Err(Error::range(
                        format!("{p}.gate_radius"),
                        gate,
                        format!("< radius = {radius} m"),
                    ));
                }
                let fillet = f.gate_fillet.unwrap_or(0.0);
                let most = (radius - gate).min(reservoir);
                if !(0.0..most).contains(&fillet) {
                    return Err(Error::range(
                        format!("{p}.gate_fillet"),
                        fillet,
                        format!("0 <= gate_fillet < min(radius - gate_radius, reservoir_height) = {most} m"),
                    ));
                }
                w::disk_cavity(radius, gap, gate, reservoir, fillet)
            }
            S::Mesh => {
                let file = required(
                    &f.file,
                    &format!("{p}.file"),
                    " (an STL file, required by shape = \"mesh\")",
                )?;
                w::mesh_from_stl(&base.join(file), &format!("{p}.file"), file)?
            }
        };
        let given = [f.velocity.is_some(), f.motion.is_some(), f.force.is_some()]
            .iter()
            .filter(|x| **x)
            .count();
        if given > 1 {
            return Err(Error::invalid(
                p,
                "give at most one of velocity, motion and force",
            ));
        }
        let motion = match (&f.velocity, &f.motion) {
            (Some(_), Some(_)) => unreachable!("checked above"),
            (None, None) if f.force.is_some() => {
                let fc = f.force.as_ref().expect("checked");
                let axis = unit(&format!("{p}.force.axis"), &fc.axis)?;
                let target = positive(&format!("{p}.force.target"), fc.target, "N")?;
                let max_speed = positive(&format!("{p}.force.max_speed"), fc.max_speed, "m/s")?;
                Motion::Force {
                    axis,
                    target,
                    max_speed,
                }
            }
            (Some(v), None) => Motion::Velocity(vec3(&format!("{p}.velocity"), v)?),
            (None, Some(rows)) => {
                let mut table = Vec::with_capacity(rows.len());
                for (r, row) in rows.iter().enumerate() {
                    if row.len() != 4 {
                        return Err(Error::invalid(
                            format!("{p}.motion[{r}]"),
                            format!("must be [t, dx, dy, dz] (s, m), got {} numbers", row.len()),
                        ));
                    }
                    if r > 0 && row[0] <= table.last().map_or(f64::MIN, |x: &(f64, DVec3)| x.0) {
                        return Err(Error::range(
                            format!("{p}.motion[{r}]"),
                            row[0],
                            "times increasing from row to row",
                        ));
                    }
                    table.push((row[0], DVec3::new(row[1], row[2], row[3])));
                }
                if table.len() < 2 {
                    return Err(Error::invalid(
                        format!("{p}.motion"),
                        "needs at least two rows",
                    ));
                }
                Motion::Table(table)
            }
            (None, None) => Motion::Static,
        };
        let friction = match (f.contact, f.friction) {
            (crate::walls::ContactLaw::Coulomb, Some(mu)) => {
                if !(0.0..=100.0).contains(&mu) {
                    return Err(Error::range(
                        format!("{p}.friction"),
                        mu,
                        "0 <= friction <= 100",
                    ));
                }
                mu
            }
            (crate::walls::ContactLaw::Coulomb, None) => {
                return Err(Error::MissingKey {
                    path: format!("{p}.friction"),
                    why: " (required by contact = \"coulomb\")".into(),
                })
            }
            (_, Some(_)) => {
                return Err(Error::invalid(
                    format!("{p}.friction"),
                    "needs contact = \"coulomb\"",
                ))
            }
            (_, None) => 0.0,
        };
        let symmetry = f.symmetry.unwrap_or(false);
        if symmetry {
            let why = if f.shape != S::HalfSpace {
                Some("needs shape = \"half-space\"")
            } else if f.contact != crate::walls::ContactLaw::Slip {
                Some("needs contact = \"slip\"")
            } else if !matches!(motion, Motion::Static) {
                Some("needs a static wall (no velocity, motion or force)")
            } else {
                None
            };
            if let Some(why) = why {
                return Err(Error::invalid(
                    format!("{p}.symmetry"),
                    format!("a symmetry plane is a static slip half-space: {why}"),
                ));
            }
        }
        let mut force_state = w::ForceState::default();
        if let Motion::Force { max_speed, .. } = motion {
            force_state.speed = max_speed;
        }
        out.push(Wall {
            friction,
            force_state,
            name,
            geometry,
            fluid_inside: f.fluid == Some(schema::FluidSide::Inside) || f.shape == S::DiskCavity,
            position,
            rotation,
            motion,
            contact: f.contact,
            symmetry,
        });
    }
    Ok(out)
}
