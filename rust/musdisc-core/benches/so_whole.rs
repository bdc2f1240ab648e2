//! Whole static optimisation (inverse dynamics, moment arms, actuator columns and the QP) on
//! inputs dumped from musdisc as JSON (`model`: the model JSON text; `q`, `qd`, `qdd`: frames x
//! coordinates; `loads`: frames x loads x 9 (force, point, torque); `load_bodies`; `actuators`:
//! the actuators' JSON text; `rows`; `lower`, `upper`: the muscles' bounds), e.g. by capturing
//! `musdisc.gait.pipeline.static_optimization`'s arguments: `MUSDISC_BENCH_SO=so.json cargo
//! bench --bench so_whole` (threads: `RAYON_NUM_THREADS`). Prints the median wall and CPU time
//! per frame; `MUSDISC_BENCH_OUT=f` writes the controls (raw float64) for comparing builds.
//! Skips with a message when the variable is unset.
use musdisc_core::gait::{static_optimization, ActuatorSpec, Strength};
use musdisc_core::multibody::dynamics::ExternalLoad;
use musdisc_core::multibody::Model;
use nalgebra::Vector3;
use serde::Deserialize;
use std::time::Instant;

mod cpu_time;
use cpu_time::cpu_seconds;

#[derive(Deserialize)]
struct Inputs {
    model: String,
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    qdd: Vec<Vec<f64>>,
    loads: Vec<Vec<[f64; 9]>>,
    load_bodies: Vec<usize>,
    actuators: String,
    rows: Vec<usize>,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

fn main() {
    let Ok(path) = std::env::var("MUSDISC_BENCH_SO") else {
        eprintln!("so_whole: set MUSDISC_BENCH_SO; skipped");
        return;
    };
    let inp: Inputs = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let model = Model::from_json(&inp.model).unwrap();
    let acts: Vec<ActuatorSpec> = serde_json::from_str(&inp.actuators).unwrap();
    let flat = |v: &[Vec<f64>]| v.concat();
    let (q, qd, qdd) = (flat(&inp.q), flat(&inp.qd), flat(&inp.qdd));
    let np = inp.q.len();
    let loads: Vec<Vec<ExternalLoad>> = inp
        .loads
        .iter()
        .map(|frame| {
            frame
                .iter()
                .zip(&inp.load_bodies)
                .map(|(l, &body)| ExternalLoad {
                    body,
                    force: Vector3::new(l[0], l[1], l[2]),
                    point: Vector3::new(l[3], l[4], l[5]),
                    torque: Vector3::new(l[6], l[7], l[8]),
                })
                .collect()
        })
        .collect();
    let run = || {
        static_optimization(
            &model,
            &q,
            &qd,
            &qdd,
            &loads,
            &acts,
            (&inp.lower, &inp.upper),
            &inp.rows,
            None,
            Strength::Ideal,
        )
        .unwrap()
    };
    let frames = run();
    if let Ok(out) = std::env::var("MUSDISC_BENCH_OUT") {
        let bytes: Vec<u8> = frames
            .iter()
            .flat_map(|f| f.controls.iter().chain(&f.tau))
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(out, bytes).unwrap();
    }
    let reps: usize = std::env::var("MUSDISC_BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(50);
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    for _ in 0..reps {
        let (t0, c0) = (Instant::now(), cpu_seconds());
        std::hint::black_box(run());
        wall.push(t0.elapsed().as_secs_f64());
        cpu.push(cpu_seconds() - c0);
    }
    wall.sort_by(|a, b| a.partial_cmp(b).unwrap());
    cpu.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let per = |s: f64| 1e6 * s / np as f64;
    let iters: usize = frames.iter().map(|f| f.iterations).sum();
    println!(
        "{{\"frames\": {np}, \"threads\": {}, \"median_us_per_frame\": {:.2}, \"best_us_per_frame\": {:.2}, \"cpu_median_us_per_frame\": {:.2}, \"cpu_best_us_per_frame\": {:.2}, \"iterations_per_frame\": {:.2}}}",
        rayon::current_num_threads(),
        per(wall[reps / 2]),
        per(wall[0]),
        per(cpu[reps / 2]),
        per(cpu[0]),
        iters as f64 / np as f64
    );
}
