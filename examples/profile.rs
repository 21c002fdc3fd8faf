use fibersph::scene;
use fibersph::sph::run::{run, RunOptions};
fn main() {
    let s = scene::load("couette", &[]).unwrap();
    let o = run(&s, &RunOptions { out: None, quiet: true, threads: 0 }).unwrap();
    let p = &o.solver.particles;
    let mut rows: Vec<(f64, f64)> = (0..p.len()).map(|i| (p.x[i].y, p.v[i].x)).collect();
    rows.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
    for r in rows.iter().step_by(36) { println!("{:.6} {:.6e} {:.6e}", r.0, r.1, r.0 / 0.02 * 0.001); }
}
