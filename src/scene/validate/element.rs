//! Validation of the `[element]` table: loading segments of the material-point driver.

use super::*;

/// The stress update of `[table]`'s `update` and `xi` (seed Eqs. 7–8): explicit (the default;
/// no xi) or regularized with ξ in [0, 0.5] (default 0.4).
pub(super) fn stress_update(
    update: Option<UpdateName>,
    xi: Option<f64>,
    table: &str,
) -> Result<StressUpdate> {
    Ok(match update.unwrap_or(UpdateName::Explicit) {
        UpdateName::Explicit => {
            if let Some(xi) = xi {
                return Err(Error::invalid(
                    format!("{table}.xi"),
                    format!(
                        "xi = {xi} needs update = \"regularized\" (the explicit update has no xi)"
                    ),
                ));
            }
            StressUpdate::Explicit
        }
        UpdateName::Regularized => {
            let xi = xi.unwrap_or(0.4);
            if !(0.0..=0.5).contains(&xi) {
                return Err(Error::range(
                    format!("{table}.xi"),
                    xi,
                    "0 <= xi <= 0.5 (0.3 to 0.45 damps rate jumps)",
                ));
            }
            StressUpdate::Regularized { xi }
        }
    })
}

pub(super) fn element(e: &schema::ElementFile) -> Result<ElementSetup> {
    let update = stress_update(e.update, e.xi, "element")?;
    if e.segment.is_empty() {
        return Err(Error::MissingKey {
            path: "element.segment".into(),
            why: " (at least one [[element.segment]])".into(),
        });
    }
    let mut total: i64 = 0;
    let mut segments = Vec::with_capacity(e.segment.len());
    for (i, s) in e.segment.iter().enumerate() {
        let p = format!("element.segment[{i}]");
        let duration = positive(&format!("{p}.duration"), s.duration, "s")?;
        if s.steps <= 0 {
            return Err(Error::range(
                format!("{p}.steps"),
                s.steps as f64,
                "a whole number of increments >= 1",
            ));
        }
        total = total.saturating_add(s.steps);
        if total > MAX_ELEMENT_STEPS {
            return Err(Error::range(
                format!("{p}.steps"),
                s.steps as f64,
                format!("at most {MAX_ELEMENT_STEPS} increments over all segments"),
            ));
        }
        let dt = duration / s.steps as f64;
        let loading = match (&s.velocity_gradient, &s.uniaxial_stress) {
            (Some(l), None) => {
                let path = format!("{p}.velocity_gradient");
                let l = mat3(&path, l)?;
                let norm = (0..3)
                    .map(|j| l.col(j).length_squared())
                    .sum::<f64>()
                    .sqrt();
                if norm * dt > MAX_INCREMENT {
                    return Err(Error::invalid(
                        path,
                        format!(
                            "the strain of one increment |L| * duration/steps = {} exceeds {MAX_INCREMENT}; use more steps",
                            norm * dt
                        ),
                    ));
                }
                Loading::VelocityGradient(l)
            }
            (None, Some(u)) => {
                let axis = unit(&format!("{p}.uniaxial_stress.axis"), &u.axis)?;
                let path = format!("{p}.uniaxial_stress.rate");
                if u.rate == 0.0 {
                    return Err(Error::range(path, u.rate, "a non-zero stretch rate (1/s)"));
                }
                if u.rate.abs() * dt > MAX_INCREMENT {
                    return Err(Error::invalid(
                        path,
                        format!(
                            "the strain of one increment |rate| * duration/steps = {} exceeds {MAX_INCREMENT}; use more steps",
                            u.rate.abs() * dt
                        ),
                    ));
                }
                Loading::UniaxialStress { axis, rate: u.rate }
            }
            _ => {
                return Err(Error::invalid(
                    p,
                    "needs exactly one of velocity_gradient or uniaxial_stress",
                ))
            }
        };
        segments.push(Segment {
            loading,
            duration,
            steps: s.steps as u64,
        });
    }
    Ok(ElementSetup { update, segments })
}
