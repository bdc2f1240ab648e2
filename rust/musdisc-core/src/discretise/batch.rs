//! Batches: many muscles x line counts x poses in parallel, one workspace per thread.
use super::effect::{generalised_force_poses, y_len, Pose, Workspace};
use super::lines::{Lines, LinesWorkspace, MuscleGeometry};
use super::sampling::Scheme;
use crate::error::Error;
use rayon::prelude::*;

/// Per-thread scratch space of a sweep: line generation, the lines, and Y.
#[derive(Debug, Default)]
struct SweepWorkspace {
    lines_ws: LinesWorkspace,
    lines: Lines,
    effect: Workspace,
}

/// Y (12 entries: F_o, M_o, F_i, M_i) of every muscle, line count and pose, as one array of
/// shape (muscles, ns, poses, 12), C order. Inadmissible line counts give NaN rows.
/// `forces[m]` is muscle m's PCSA * sigma (N), shared evenly over its n lines.
///
/// Every (muscle, n) task writes its own block of the output with the same arithmetic on any
/// thread, so the result does not depend on the thread count; the first error in task order is
/// returned.
pub fn sweep(
    models: &[&MuscleGeometry],
    forces: &[f64],
    ns: &[usize],
    poses: &[Pose],
    scheme: Scheme,
) -> Result<Vec<f64>, Error> {
    let block = poses.len() * y_len(0);
    let tasks = models.len() * ns.len();
    let mut out = vec![f64::NAN; tasks * block];
    if block == 0 {
        return Ok(out);
    }
    let errors: Vec<Error> = out
        .par_chunks_mut(block)
        .enumerate()
        .map_init(SweepWorkspace::default, |ws, (task, out)| {
            let (model, n) = (models[task / ns.len()], ns[task % ns.len()]);
            if !model.admissible(n, scheme) {
                return None;
            }
            if let Err(e) = model.lines_into(n, scheme, &mut ws.lines_ws, &mut ws.lines) {
                return Some(e.into());
            }
            let u = forces[task / ns.len()] / n as f64;
            let (c_o, c_i) = (&model.origin_centroid, &model.insertion_centroid);
            generalised_force_poses(&ws.lines, u, poses, c_o, c_i, &mut ws.effect, out);
            None
        })
        .flatten() // the errors only, in task order
        .collect();
    match errors.into_iter().next() {
        Some(e) => Err(e),
        None => Ok(out),
    }
}
