//! The static-optimisation QP alone, on problems dumped from musdisc (raw float64: p, m, n, then
//! A (p, m, n) row-major, rhs (p, m), lower (n), upper (n); e.g. from
//! `Kinematics.static_optimization_problems`): `MUSDISC_BENCH_QP=so_qp.bin cargo bench --bench
//! so_qp`. Solves every frame warm-started within chunks of 8 frames, as static optimisation
//! does, and prints the median time per frame and the iterations. Skips with a message when the
//! variable is unset.
use musdisc_core::solvers::qp::solve;
use nalgebra::{DMatrix, DVector};
use std::time::Instant;

fn main() {
    let Ok(path) = std::env::var("MUSDISC_BENCH_QP") else {
        eprintln!("so_qp: set MUSDISC_BENCH_QP; skipped");
        return;
    };
    let bytes = std::fs::read(path).unwrap();
    let v: Vec<f64> = bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let (p, m, n) = (v[0] as usize, v[1] as usize, v[2] as usize);
    let mut o = 3;
    let mats: Vec<DMatrix<f64>> = (0..p)
        .map(|k| DMatrix::from_row_slice(m, n, &v[o + k * m * n..o + (k + 1) * m * n]))
        .collect();
    o += p * m * n;
    let rhs: Vec<DVector<f64>> = (0..p)
        .map(|k| DVector::from_column_slice(&v[o + k * m..o + (k + 1) * m]))
        .collect();
    o += p * m;
    let (lb, ub) = (&v[o..o + n], &v[o + n..o + 2 * n]);
    let reps: usize = std::env::var("MUSDISC_BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let mut times = Vec::with_capacity(reps);
    let mut iters = 0;
    for _ in 0..reps {
        let t0 = Instant::now();
        iters = 0;
        for s in (0..p).step_by(8) {
            let mut warm: Option<Vec<f64>> = None;
            for k in s..(s + 8).min(p) {
                let sol = solve(&mats[k], &rhs[k], lb, ub, warm.as_deref(), 500);
                iters += sol.iterations;
                warm = Some(sol.lambda);
            }
        }
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!(
        "{{\"frames\": {p}, \"rows\": {m}, \"variables\": {n}, \"median_us_per_frame\": {:.3}, \"best_us_per_frame\": {:.3}, \"iterations_per_frame\": {:.2}}}",
        1e6 * times[reps / 2] / p as f64,
        1e6 * times[0] / p as f64,
        iters as f64 / p as f64
    );
}
