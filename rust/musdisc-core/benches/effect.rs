use criterion::{criterion_group, criterion_main, Criterion};
use musdisc_core::discretise::effect::{generalised_force, Pose};
use musdisc_core::discretise::fit::{ClassifyOptions, FitOptions, Shape};
use musdisc_core::discretise::lines::{AreaInput, Body, MuscleGeometry};
use musdisc_core::discretise::sampling::Scheme;
use musdisc_core::geom::P3;

fn bench(c: &mut Criterion) {
    let mut pts = Vec::new();
    for a in 0..8 {
        for b in 0..5 {
            pts.push(P3::new(
                0.01 * a as f64,
                0.008 * b as f64 + 0.001 * a as f64,
                0.0005 * (a * b) as f64,
            ));
        }
    }
    let o = AreaInput {
        points: pts,
        shape: Some(Shape::Plane),
        ordered: false,
        body: Body::Origin,
    };
    let ins: Vec<P3> = (0..10)
        .map(|i| {
            P3::new(
                0.03 + 0.002 * i as f64,
                0.01,
                0.15 + 0.0002 * (i * i) as f64,
            )
        })
        .collect();
    let i = AreaInput {
        points: ins,
        shape: Some(Shape::Line(3)),
        ordered: false,
        body: Body::Insertion,
    };
    let m = MuscleGeometry::build(
        &[o],
        &[i],
        &[],
        None,
        &ClassifyOptions::default(),
        &FitOptions::default(),
    )
    .unwrap();
    c.bench_function("lines+effect plane-line3 n=300 equal-area", |b| {
        b.iter(|| {
            let l = m.lines(300, Scheme::EqualArea).unwrap();
            generalised_force(
                &l,
                1.0,
                &Pose::identity(),
                &m.origin_centroid,
                &m.insertion_centroid,
                &[],
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
