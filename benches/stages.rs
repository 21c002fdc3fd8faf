//! Criterion benchmarks of the particle step, stage by stage, on the periodic box of
//! `fibersph bench` (seeded fibers, a shear wave so that every stage works).
//! Run with `cargo bench --bench stages`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use fibersph::sim::bench::{solver, BenchOptions};
use fibersph::sph::passes::material::MaterialStep;
use std::hint::black_box;

fn stages(c: &mut Criterion) {
    for (name, anisotropic, fibers) in [("anisotropic-8", true, 8), ("newtonian", false, 0)] {
        let opts = BenchOptions {
            particles: 20_000,
            anisotropic,
            fibers,
            ..Default::default()
        };
        let mut s = solver(&opts);
        s.advance(f64::INFINITY);
        let dt = s.next_dt().dt;
        let n = s.state.particles.len() as u64;
        let mut g = c.benchmark_group(format!("stage/{name}"));
        g.throughput(Throughput::Elements(n));
        g.sample_size(20);
        g.bench_function("neighbors", |b| b.iter(|| s.stage_neighbors()));
        g.bench_function("gradient", |b| b.iter(|| s.stage_gradient()));
        g.bench_function("material", |b| {
            b.iter(|| s.stage_material(black_box(dt), MaterialStep::EXPLICIT))
        });
        g.bench_function("forces", |b| b.iter(|| s.stage_forces()));
        g.bench_function("integrate", |b| {
            b.iter(|| s.stage_integrate(black_box(0.0)))
        });
        g.bench_function("step", |b| b.iter(|| s.advance(black_box(dt))));
        g.finish();
    }
}

fn material_law(c: &mut Criterion) {
    use fibersph::material::{Anisotropic, FiberPopulation, Sym3, Viscosity};
    use glam::DVec3;
    let law = Viscosity::Anisotropic(Anisotropic::new(1000.0, 30.0, 10.0).unwrap());
    let mut g = c.benchmark_group("material/stress");
    for np in [1usize, 8, 32] {
        let pop = FiberPopulation::new(
            (0..np)
                .map(|k| DVec3::new((k as f64).cos(), (k as f64).sin(), 0.1))
                .collect(),
            vec![1.0; np],
        );
        let d = Sym3::new(0.1, -0.05, -0.05, 0.02, 0.3, 0.7);
        g.bench_function(format!("fibers-{np}"), |b| {
            b.iter(|| law.stress(black_box(pop.view()), black_box(d)))
        });
    }
    g.finish();
}

criterion_group!(benches, stages, material_law);
criterion_main!(benches);
