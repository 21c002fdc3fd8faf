//! The explicit time-step limits (DESIGN §6): acoustic Δt ≤ C_a h/(c + |v|), viscous
//! Δt ≤ C_v ρ h²/μ_eq with μ_eq = λ_max/2 of the particle's Mandel stiffness plus the largest
//! hourglass viscosity c_hg λ_max/2 (× S with mass scaling), force Δt ≤ C_f √(h/|a|). The step is the safety factor times the smallest, or a
//! fixed step the scene gives.

use super::config::SolverConfig;
use super::particles::Particles;
use super::reduce::par_max;
use rayon::prelude::*;

/// Courant number of the acoustic limit.
pub const C_ACOUSTIC: f64 = 0.25;
/// Coefficient of the viscous limit Δt ≤ C_v ρ h²/μ_eq.
pub const C_VISCOUS: f64 = 0.125;
/// Coefficient of the force limit Δt ≤ C_f √(h/|a|).
pub const C_FORCE: f64 = 0.25;

/// The explicit time-step limits, s.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DtLimits {
    pub acoustic: f64,
    pub viscous: f64,
    pub force: f64,
}

/// What set a step: one of the limits, or the scene's fixed step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Binding {
    Acoustic,
    Viscous,
    Force,
    Fixed,
    /// The implicit step's flow limit max |v| Δt ≤ C h.
    Flow,
    /// The implicit step's orientation limit max ‖L‖ Δt ≤ C.
    Orientation,
    /// The implicit step's tool limit: a moving wall moves at most C_flow h a step.
    Tool,
    /// The implicit step's start: Δt ≤ t + Δt_explicit, so that a run from rest grows its
    /// step from the explicit one, at most doubling the time a step.
    Start,
}

impl Binding {
    /// Every binding, in the order of their codes in the snapshot history.
    pub const ALL: [Binding; 8] = [
        Binding::Acoustic,
        Binding::Viscous,
        Binding::Force,
        Binding::Fixed,
        Binding::Flow,
        Binding::Orientation,
        Binding::Tool,
        Binding::Start,
    ];

    /// The name used in history.csv, summary.json and messages.
    pub fn as_str(self) -> &'static str {
        match self {
            Binding::Acoustic => "acoustic",
            Binding::Viscous => "viscous",
            Binding::Force => "force",
            Binding::Fixed => "fixed",
            Binding::Flow => "flow",
            Binding::Orientation => "orientation",
            Binding::Tool => "tool",
            Binding::Start => "start",
        }
    }

    /// The numeric code stored in the snapshot history.
    pub fn code(self) -> usize {
        self as usize
    }

    /// The binding of a stored code (codes past the last read as the last).
    pub fn from_code(code: usize) -> Binding {
        Binding::ALL[code.min(Binding::ALL.len() - 1)]
    }
}

impl std::fmt::Display for Binding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl DtLimits {
    /// The smallest limit and which it is.
    pub fn binding(&self) -> (Binding, f64) {
        let mut b = (Binding::Acoustic, self.acoustic);
        if self.viscous < b.1 {
            b = (Binding::Viscous, self.viscous);
        }
        if self.force < b.1 {
            b = (Binding::Force, self.force);
        }
        b
    }
}

/// What one step did.
#[derive(Debug, Clone, Copy)]
pub struct StepInfo {
    /// The step taken, s.
    pub dt: f64,
    pub limits: DtLimits,
    pub binding: Binding,
}

/// The explicit limits of the particles' current state; `sound_speed` is the penalty sound
/// speed √(K/(Sρ0)), m/s.
pub fn limits(p: &Particles, config: &SolverConfig, sound_speed: f64) -> DtLimits {
    let h = config.h;
    let vmax = par_max(&p.v, |v| v.length());
    let amax = par_max(&p.a, |a| a.length());
    let c = sound_speed * (1.0 + 1.2 * config.artificial_viscosity);
    let acoustic = C_ACOUSTIC * h / (c + vmax);
    let s = config.mass_scaling;
    let viscous = (0..p.len())
        .into_par_iter()
        .map(|i| {
            // μ_eq = λ_max/2 plus the largest hourglass viscosity c_hg λ_max/2, which acts on top
            // of the stress where the sensor sees an unresolved mode
            // (`passes::forces::hourglass_viscosity`).
            let lam = p.lambda_max[i] * (1.0 + config.hourglass);
            2.0 * C_VISCOUS * s * p.rho[i] * h * h / lam
        })
        .reduce(|| f64::INFINITY, f64::min);
    let force = if amax > 0.0 {
        C_FORCE * (h / amax).sqrt()
    } else {
        f64::INFINITY
    };
    DtLimits {
        acoustic,
        viscous,
        force,
    }
}

/// The step to take: the safety factor times the binding limit, or the fixed step.
pub fn choose(limits: DtLimits, config: &SolverConfig) -> StepInfo {
    let (binding, lim) = limits.binding();
    match config.fixed_dt {
        Some(dt) => StepInfo {
            dt,
            limits,
            binding: Binding::Fixed,
        },
        None => StepInfo {
            dt: config.safety * lim,
            limits,
            binding,
        },
    }
}

/// Courant number of the implicit step's flow limit max |v| Δt ≤ C_flow h.
pub const C_FLOW: f64 = 0.25;
/// The implicit step's bound on the velocity gradient's change of the fibers, max ‖L‖ Δt ≤
/// C_orientation (‖·‖ the Frobenius norm; FΔ = exp(LΔt) is exact for a constant L, the bound
/// keeps the change of the fibers' stiffness over the step, which the step's one tangent does
/// not follow, small). Measured on the lubricated squeeze to h0/h = 2 at η11/η12 = 1e3: at 0.1
/// (30 steps) D1/D2 +13% and the press force −29%; at 0.025 (110 steps) +0.85% and +1.8%.
pub const C_ORIENTATION: f64 = 0.025;

/// The implicit step's limits, s: the flow (particles move at most C_flow h), the fibers'
/// rotation (‖L‖Δt ≤ C_orientation) and the tools (a moving wall moves at most C_flow h).
/// Infinite where nothing moves.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ImplicitLimits {
    pub flow: f64,
    pub orientation: f64,
    pub tool: f64,
}

impl ImplicitLimits {
    /// The smallest limit and which it is.
    pub fn binding(&self) -> (Binding, f64) {
        let mut b = (Binding::Flow, self.flow);
        if self.orientation < b.1 {
            b = (Binding::Orientation, self.orientation);
        }
        if self.tool < b.1 {
            b = (Binding::Tool, self.tool);
        }
        b
    }
}

/// The implicit limits of the particles' current velocities and velocity gradients, and of the
/// fastest tool, `tool_speed` (m/s).
pub fn implicit_limits(p: &Particles, config: &SolverConfig, tool_speed: f64) -> ImplicitLimits {
    let vmax = par_max(&p.v, |v| v.length());
    let lmax = (0..p.len())
        .into_par_iter()
        .map(|i| {
            let c = p.l[i].to_cols_array();
            c.iter().map(|x| x * x).sum::<f64>().sqrt()
        })
        .reduce(|| 0.0, f64::max);
    let lim = |num: f64, rate: f64| {
        if rate > 0.0 {
            num / rate
        } else {
            f64::INFINITY
        }
    };
    ImplicitLimits {
        flow: lim(C_FLOW * config.h, vmax),
        orientation: lim(C_ORIENTATION, lmax),
        tool: lim(C_FLOW * config.h, tool_speed),
    }
}
