//! The element driver's CSV: one row per increment.
//!
//! Columns: `step, segment, t, F11…F33 (row-major), J, pressure, tau11, tau22, tau33, tau23,
//! tau13, tau12, a11, a22, a33, a23, a13, a12, strain, apparent_viscosity, D11, D22, D33, D23,
//! D13, D12`, then `fiber{n}_x, fiber{n}_y, fiber{n}_z` for every fiber n from 0. Units: s, Pa,
//! Pa·s, 1/s. Numbers carry 17 significant digits; orientation cells are empty without fibers.

use super::{num, write_atomic};
use crate::element::ElementRun;
use crate::error::Result;
use std::io::Write;
use std::path::Path;

/// The header line (without newline).
pub fn header(fiber_count: usize) -> String {
    let mut h: Vec<String> = ["step", "segment", "t"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    for i in 1..=3 {
        for j in 1..=3 {
            h.push(format!("F{i}{j}"));
        }
    }
    h.push("J".into());
    h.push("pressure".into());
    for c in ["11", "22", "33", "23", "13", "12"] {
        h.push(format!("tau{c}"));
    }
    for c in ["11", "22", "33", "23", "13", "12"] {
        h.push(format!("a{c}"));
    }
    h.push("strain".into());
    h.push("apparent_viscosity".into());
    for c in ["11", "22", "33", "23", "13", "12"] {
        h.push(format!("D{c}"));
    }
    for n in 0..fiber_count {
        for a in ["x", "y", "z"] {
            h.push(format!("fiber{n}_{a}"));
        }
    }
    h.join(",")
}

pub fn write(path: &Path, run: &ElementRun) -> Result<()> {
    write_atomic(path, |w| write_to(w, run))
}

pub fn write_to(w: &mut dyn Write, run: &ElementRun) -> std::io::Result<()> {
    writeln!(w, "{}", header(run.fiber_count))?;
    let mut line = String::with_capacity(1024);
    for r in &run.rows {
        line.clear();
        line.push_str(&format!("{},{},{}", r.step, r.segment, num(r.t)));
        for i in 0..3 {
            for j in 0..3 {
                line.push(',');
                line.push_str(&num(r.f.col(j)[i]));
            }
        }
        for v in [r.j, r.pressure] {
            line.push(',');
            line.push_str(&num(v));
        }
        for v in r.tau.to_array() {
            line.push(',');
            line.push_str(&num(v));
        }
        match r.a2 {
            Some(a) => a.to_array().iter().for_each(|v| {
                line.push(',');
                line.push_str(&num(*v));
            }),
            None => line.push_str(",,,,,,"),
        }
        for v in [r.strain, r.apparent_viscosity] {
            line.push(',');
            line.push_str(&num(v));
        }
        for v in r.d.to_array() {
            line.push(',');
            line.push_str(&num(v));
        }
        for p in &r.fibers {
            for v in [p.x, p.y, p.z] {
                line.push(',');
                line.push_str(&num(v));
            }
        }
        writeln!(w, "{line}")?;
    }
    Ok(())
}
