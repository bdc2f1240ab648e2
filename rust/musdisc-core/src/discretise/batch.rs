//! Batches: many muscles x line counts x poses in parallel, one workspace per thread.
use super::effect::{generalised_force_into, y_len, Pose, Workspace};
use super::lines::MuscleGeometry;
use super::sampling::Scheme;
use crate::error::Error;
use rayon::prelude::*;

/// Y (12 entries: F_o, M_o, F_i, M_i) of every muscle, line count and pose, as one array of
/// shape (muscles, ns, poses, 12), C order. Inadmissible line counts give NaN rows.
/// `forces[m]` is muscle m's PCSA * sigma (N), shared evenly over its n lines.
pub fn sweep(
    models: &[&MuscleGeometry],
    forces: &[f64],
    ns: &[usize],
    poses: &[Pose],
    scheme: Scheme,
) -> Result<Vec<f64>, Error> {
    let yl = y_len(0);
    let block = poses.len() * yl;
    let tasks: Vec<(usize, usize)> = (0..models.len())
        .flat_map(|m| (0..ns.len()).map(move |k| (m, k)))
        .collect();
    let blocks: Vec<Result<Vec<f64>, Error>> = tasks
        .par_iter()
        .map_init(Workspace::default, |ws, &(m, k)| {
            let model = models[m];
            let n = ns[k];
            let mut out = vec![f64::NAN; block];
            if !model.admissible(n, scheme) {
                return Ok(out);
            }
            let lines = model.lines(n, scheme)?;
            let u = forces[m] / n as f64;
            for (p, pose) in poses.iter().enumerate() {
                generalised_force_into(
                    &lines,
                    u,
                    pose,
                    &model.origin_centroid,
                    &model.insertion_centroid,
                    &[],
                    ws,
                    &mut out[p * yl..(p + 1) * yl],
                );
            }
            Ok(out)
        })
        .collect();
    let mut out = Vec::with_capacity(tasks.len() * block);
    for b in blocks {
        out.extend(b?);
    }
    Ok(out)
}
