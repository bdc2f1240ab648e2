//! Moment arms of a model read from JSON (musdisc.io.osim.read_osim's output) at poses read from
//! a raw float64 file (p x n_coordinates, row-major): `MUSDISC_BENCH_MODEL=model.json
//! MUSDISC_BENCH_POSES=q.bin cargo bench --bench momentarms`. Skips with a message when the
//! variables are unset (the models are shared data, not in the repository).
//!
//! A model with wrap objects is timed twice: as read, and with every path's wraps removed (the
//! same paths, points and poses), so that the cost of wrapping per pair is measured on the same
//! model (`wrapped_over_unwrapped`, CPU time).
use musdisc_core::multibody::kinematics::{
    lengths_and_moment_arms, lengths_and_spanned_moment_arms,
};
use musdisc_core::multibody::Model;
use std::time::Instant;

mod cpu_time;
use cpu_time::cpu_seconds;

fn main() {
    let (Ok(model), Ok(poses)) = (
        std::env::var("MUSDISC_BENCH_MODEL"),
        std::env::var("MUSDISC_BENCH_POSES"),
    ) else {
        eprintln!("momentarms: set MUSDISC_BENCH_MODEL and MUSDISC_BENCH_POSES; skipped");
        return;
    };
    let text = std::fs::read_to_string(model).unwrap();
    let model = Model::from_json(&text).unwrap();
    // the same model with its paths' wraps removed
    let mut value: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut wraps = 0;
    for m in value["muscles"].as_array_mut().unwrap() {
        if let Some(w) = m.get_mut("wraps").and_then(|w| w.as_array_mut()) {
            wraps += w.len();
            w.clear();
        }
    }
    let unwrapped = Model::from_json(&value.to_string()).unwrap();
    let bytes = std::fs::read(poses).unwrap();
    let q: Vec<f64> = bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let nc = model.n_coordinates();
    let np = q.len() / nc;
    let pairs: usize = (0..model.n_muscles()).map(|m| model.spanned(m).len()).sum();
    let reps: usize = std::env::var("MUSDISC_BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    if let Ok(out) = std::env::var("MUSDISC_BENCH_OUT") {
        // lengths then dense moment arms, raw float64 (for comparing builds)
        let (l, r) = lengths_and_moment_arms(&model, &q).unwrap();
        let bytes: Vec<u8> = l.iter().chain(&r).flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(out, bytes).unwrap();
    }
    let mut sparse_cpu = Vec::new();
    let variants: &[(&str, &Model)] = if wraps > 0 {
        &[("as read", &model), ("removed", &unwrapped)]
    } else {
        &[("none", &model)]
    };
    for &(kind, model) in variants {
        for (name, sparse) in [("dense", false), ("sparse", true)] {
            let mut times = Vec::new();
            let mut cpu = Vec::new();
            for _ in 0..reps {
                let (t0, c0) = (Instant::now(), cpu_seconds());
                let r = if sparse {
                    lengths_and_spanned_moment_arms(model, &q).unwrap()
                } else {
                    lengths_and_moment_arms(model, &q).unwrap()
                };
                std::hint::black_box(r);
                times.push(t0.elapsed().as_secs_f64());
                cpu.push(cpu_seconds() - c0);
            }
            times.sort_by(|a, b| a.partial_cmp(b).unwrap());
            cpu.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let (med, cmed) = (times[times.len() / 2], cpu[cpu.len() / 2]);
            let per = |s: f64| 1e6 * s / (np * pairs) as f64;
            if sparse {
                sparse_cpu.push(per(cmed));
            }
            println!(
                "{{\"output\": \"{name}\", \"wraps\": \"{kind}\", \"poses\": {np}, \"pairs\": {pairs}, \"threads\": {}, \"median_s\": {med:.6}, \"best_s\": {:.6}, \"us_per_pair\": {:.5}, \"cpu_us_per_pair\": {:.5}}}",
                rayon::current_num_threads(),
                times[0],
                per(med),
                per(cmed),
            );
        }
    }
    if let [wrapped, unwrapped] = sparse_cpu[..] {
        println!(
            "{{\"wrap_objects\": {wraps}, \"wrapped_over_unwrapped\": {:.3}}}",
            wrapped / unwrapped
        );
    }
}
