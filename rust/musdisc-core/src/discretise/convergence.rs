//! Convergence of Y_n over a sweep of line densities, and the large-vs-reduced errors.
//!
//! * density d (lines per mm of the muscle's longest attachment dimension) -> n = the smallest
//!   admissible line count >= round(d * longest_mm);
//! * the large representation is the density `large_density_per_mm` (1 line/mm);
//! * the reduced representation is the smallest admissible n >= rank(A) (in the first pose);
//! * the relative error of the moment about each reference point is
//!   ||M_large - M_n|| / ||M_large||; reference points whose large moment is negligible
//!   (below 1e-9 |F| L) are not judged (a point attachment's moment about its own centroid);
//! * the converged density is the smallest density of the sweep from which the largest of these
//!   relative errors stays below the tolerance for every larger density of the sweep.
//!   Forces and moments are never mixed in one norm.
use super::effect::{generalised_force_into, rank, y_len, Pose, RefPoint, Workspace, RANK_RTOL};
use super::lines::MuscleGeometry;
use super::sampling::Scheme;
use crate::error::{EffectError, Error};
use rayon::prelude::*;

#[derive(Debug, Clone)]
pub struct ConvergenceOptions {
    pub densities_per_mm: Vec<f64>,
    pub large_density_per_mm: f64,
    pub tolerance: f64,
    pub scheme: Scheme,
    pub rank_rtol: f64,
    /// Judge convergence and the large-vs-reduced moment errors on the moments about the extra
    /// reference points (joint centres) instead of the attachment centroids.
    pub about_refs: bool,
}

impl Default for ConvergenceOptions {
    fn default() -> Self {
        Self {
            densities_per_mm: (1..=100).map(|k| k as f64 * 0.01).collect(),
            large_density_per_mm: 1.0,
            tolerance: 0.05,
            scheme: Scheme::EqualArea,
            rank_rtol: RANK_RTOL,
            about_refs: false,
        }
    }
}

/// Norm of entries [a, b) of y.
fn norm(y: &[f64], a: usize, b: usize) -> f64 {
    y[a..b].iter().map(|v| v * v).sum::<f64>().sqrt()
}

fn diff_norm(x: &[f64], y: &[f64], idx: &[(usize, usize)]) -> f64 {
    idx.iter()
        .flat_map(|&(a, b)| a..b)
        .map(|i| (x[i] - y[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn norm_of(y: &[f64], idx: &[(usize, usize)]) -> f64 {
    idx.iter()
        .flat_map(|&(a, b)| a..b)
        .map(|i| y[i] * y[i])
        .sum::<f64>()
        .sqrt()
}

/// Large-vs-reduced errors (eqs. 2.4-2.5), force and moment parts separately.
#[derive(Debug, Clone)]
pub struct Errors {
    /// ||M_large - M_reduced||, M = [M_o, M_i] about the attachment centroids, N m.
    pub e_a_moment: f64,
    pub e_r_moment_pct: f64,
    pub e_a_moment_origin: f64,
    pub e_a_moment_insertion: f64,
    pub e_r_moment_origin_pct: f64,
    pub e_r_moment_insertion_pct: f64,
    /// ||F_large - F_reduced||, F = [F_o, F_i], N.
    pub e_a_force: f64,
    pub e_r_force_pct: f64,
}

/// Errors with the moment part made of the origin-bone moments at `origin_slots` and the
/// insertion-bone moments at `insertion_slots` (offsets of 3-vectors in Y).
pub fn errors_about(
    large: &[f64],
    reduced: &[f64],
    origin_slots: &[usize],
    insertion_slots: &[usize],
) -> Errors {
    let pct = |e: f64, n: f64| if n > 0.0 { 100.0 * e / n } else { f64::NAN };
    let o: Vec<(usize, usize)> = origin_slots.iter().map(|&s| (s, s + 3)).collect();
    let i: Vec<(usize, usize)> = insertion_slots.iter().map(|&s| (s, s + 3)).collect();
    let m: Vec<(usize, usize)> = o.iter().chain(&i).copied().collect();
    let f = [(0, 3), (6, 9)];
    let (eam, nm) = (diff_norm(large, reduced, &m), norm_of(large, &m));
    let (eao, no) = (diff_norm(large, reduced, &o), norm_of(large, &o));
    let (eai, ni) = (diff_norm(large, reduced, &i), norm_of(large, &i));
    let (eaf, nf) = (diff_norm(large, reduced, &f), norm_of(large, &f));
    Errors {
        e_a_moment: eam,
        e_r_moment_pct: pct(eam, nm),
        e_a_moment_origin: eao,
        e_a_moment_insertion: eai,
        e_r_moment_origin_pct: pct(eao, no),
        e_r_moment_insertion_pct: pct(eai, ni),
        e_a_force: eaf,
        e_r_force_pct: pct(eaf, nf),
    }
}

/// Errors of the moments about the attachment centroids (the chapter's eqs. 2.4-2.5).
pub fn errors(large: &[f64], reduced: &[f64]) -> Errors {
    errors_about(large, reduced, &[3], &[9])
}

#[derive(Debug, Clone)]
pub struct SweepRow {
    pub density: f64,
    pub n: usize,
    pub y: Vec<f64>,
    /// relative moment error about each reference moment (NaN where not judged)
    pub rel_err: Vec<f64>,
}

#[derive(Debug, Clone)]
pub struct PoseConvergence {
    pub n_large: usize,
    pub y_large: Vec<f64>,
    pub n_reduced: usize,
    pub y_reduced: Vec<f64>,
    pub rank: usize,
    pub singular_values: Vec<f64>,
    pub rows: Vec<SweepRow>,
    /// whether each reference moment is judged (its large moment is not negligible)
    pub judged: Vec<bool>,
    pub density_converged: Option<f64>,
    pub n_converged: Option<usize>,
    pub errors: Errors,
}

/// Offsets of the reference moments in Y: origin centroid, insertion centroid, then for each
/// extra reference point the moment on the origin bone and on the insertion bone.
pub fn moment_slots(n_refs: usize) -> Vec<usize> {
    let mut v = vec![3, 9];
    for r in 0..n_refs {
        v.push(12 + 6 * r);
        v.push(15 + 6 * r);
    }
    v
}

/// The reduced representation: the smallest admissible n >= `rank` whose own A reaches that
/// rank (n = rank lines can fall short, e.g. three equal-area cells of a symmetric patch lie on
/// one line); at most `n_max`.
pub fn reduced_n(
    model: &MuscleGeometry,
    scheme: Scheme,
    rank_large: usize,
    n_max: usize,
    pose: &Pose,
    l_ref: f64,
    rtol: f64,
) -> Result<usize, Error> {
    let (c_o, c_i) = (model.origin_centroid, model.insertion_centroid);
    let mut n = model.next_admissible(rank_large.max(1), scheme);
    while n < n_max {
        let lines = model.lines(n, scheme)?;
        if rank(&lines, pose, &c_o, &c_i, l_ref, rtol)?.0 >= rank_large {
            return Ok(n);
        }
        n = model.next_admissible(n + 1, scheme);
    }
    Ok(n_max)
}

/// Characteristic length of a muscle for the rank's row scaling, metres.
pub fn length_scale(model: &MuscleGeometry) -> f64 {
    (model.origin_centroid - model.insertion_centroid)
        .norm()
        .max(model.longest())
        .max(1e-6)
}

/// Runs the sweep for one muscle in every pose. Poses move the insertion body.
pub fn convergence(
    model: &MuscleGeometry,
    total_force: f64,
    poses: &[Pose],
    refs: &[RefPoint],
    opts: &ConvergenceOptions,
) -> Result<Vec<PoseConvergence>, Error> {
    if !(total_force.is_finite() && total_force > 0.0) {
        return Err(EffectError::BadParameter {
            what: "muscle force PCSA*sigma (N)".into(),
            value: total_force,
        }
        .into());
    }
    if !(opts.tolerance > 0.0 && opts.tolerance < 1.0) {
        return Err(EffectError::BadParameter {
            what: "tolerance (a fraction in (0, 1))".into(),
            value: opts.tolerance,
        }
        .into());
    }
    if let Some(&d) = opts
        .densities_per_mm
        .iter()
        .find(|d| !(d.is_finite() && **d > 0.0))
    {
        return Err(EffectError::BadParameter {
            what: "density (lines/mm)".into(),
            value: d,
        }
        .into());
    }
    if poses.is_empty() {
        return Err(EffectError::Shape {
            what: "poses".into(),
            expected: "at least one pose".into(),
            got: "0".into(),
        }
        .into());
    }
    let scheme = opts.scheme;
    let longest_mm = model.longest() * 1000.0;
    let n_of = |d: f64| model.next_admissible(((d * longest_mm).round() as usize).max(1), scheme);
    let n_large = n_of(opts.large_density_per_mm);
    let densities: Vec<f64> = opts
        .densities_per_mm
        .iter()
        .copied()
        .filter(|&d| d <= opts.large_density_per_mm)
        .collect();
    if densities.is_empty() {
        let min = opts
            .densities_per_mm
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min);
        let max = opts.densities_per_mm.iter().cloned().fold(0.0, f64::max);
        return Err(EffectError::EmptySweep { min, max, n_large }.into());
    }
    let (c_o, c_i) = (model.origin_centroid, model.insertion_centroid);
    let l_ref = length_scale(model);
    let large_lines = model.lines(n_large, scheme)?;
    let ranks: Vec<(usize, Vec<f64>)> = poses
        .iter()
        .map(|p| rank(&large_lines, p, &c_o, &c_i, l_ref, opts.rank_rtol))
        .collect::<Result<_, _>>()?;
    let n_reduced = reduced_n(
        model,
        scheme,
        ranks[0].0,
        n_large,
        &poses[0],
        l_ref,
        opts.rank_rtol,
    )?;

    let mut ns: Vec<usize> = densities.iter().map(|&d| n_of(d)).collect();
    ns.push(n_large);
    ns.push(n_reduced);
    ns.sort_unstable();
    ns.dedup();
    let ylen = y_len(refs.len());
    // Y for every unique n (rows) and pose: lines once per n, then every pose
    let ys: Vec<Result<Vec<f64>, Error>> = ns
        .par_iter()
        .map_init(Workspace::default, |ws, &n| {
            let lines = model.lines(n, scheme)?;
            let u = total_force / n as f64;
            let mut out = vec![0.0; ylen * poses.len()];
            for (p, pose) in poses.iter().enumerate() {
                generalised_force_into(
                    &lines,
                    u,
                    pose,
                    &c_o,
                    &c_i,
                    refs,
                    ws,
                    &mut out[p * ylen..(p + 1) * ylen],
                );
            }
            Ok(out)
        })
        .collect();
    let ys: Vec<Vec<f64>> = ys.into_iter().collect::<Result<_, _>>()?;
    let y_at = |n: usize, p: usize| -> Vec<f64> {
        let k = ns.binary_search(&n).expect("n computed");
        ys[k][p * ylen..(p + 1) * ylen].to_vec()
    };
    let slots = moment_slots(refs.len());
    let mut out = Vec::with_capacity(poses.len());
    for (p, (rk, sv)) in ranks.into_iter().enumerate() {
        let y_large = y_at(n_large, p);
        let f_scale = norm(&y_large, 0, 3).max(norm(&y_large, 6, 9));
        let judged: Vec<bool> = slots
            .iter()
            .map(|&s| norm(&y_large, s, s + 3) > 1e-9 * f_scale * l_ref)
            .collect();
        let rows: Vec<SweepRow> = densities
            .iter()
            .map(|&d| {
                let n = n_of(d);
                let y = y_at(n, p);
                let rel_err = slots
                    .iter()
                    .zip(&judged)
                    .map(|(&s, &j)| {
                        if j {
                            diff_norm(&y_large, &y, &[(s, s + 3)]) / norm(&y_large, s, s + 3)
                        } else {
                            f64::NAN
                        }
                    })
                    .collect();
                SweepRow {
                    density: d,
                    n,
                    y,
                    rel_err,
                }
            })
            .collect();
        // smallest density from which every larger density stays below the tolerance
        let worst = |r: &SweepRow| {
            r.rel_err
                .iter()
                .filter(|e| !e.is_nan())
                .cloned()
                .fold(0.0, f64::max)
        };
        let mut conv: Option<usize> = None;
        for k in (0..rows.len()).rev() {
            if worst(&rows[k]) < opts.tolerance {
                conv = Some(k);
            } else {
                break;
            }
        }
        let y_reduced = y_at(n_reduced, p);
        let errors = if opts.about_refs {
            let o: Vec<usize> = (0..refs.len()).map(|r| 12 + 6 * r).collect();
            let i: Vec<usize> = (0..refs.len()).map(|r| 15 + 6 * r).collect();
            errors_about(&y_large, &y_reduced, &o, &i)
        } else {
            errors(&y_large, &y_reduced)
        };
        out.push(PoseConvergence {
            n_large,
            y_large,
            n_reduced,
            y_reduced,
            rank: rk,
            singular_values: sv,
            density_converged: conv.map(|k| rows[k].density),
            n_converged: conv.map(|k| rows[k].n),
            rows,
            judged,
            errors,
        });
    }
    Ok(out)
}
