//! The mechanical effect of a muscle: the generalised force vector Y_n = A_n U_n.
//!
//! For every line, the force on the origin bone acts at the origin point along the first
//! segment (towards the next path point) and the force on the insertion bone acts at the
//! insertion point along the last segment (towards the previous path point); without via
//! points the two are opposite. With u = PCSA * sigma / n on every line (times the line's
//! bundle share factor, 1 for single-bundle muscles, see `Lines::shares`):
//!
//! `Y = [F_o, M_o, F_i, M_i, (M_o(r), M_i(r)) for each extra reference point r]`
//!
//! with F_o, M_o the force at the origin attachment and its moment about the origin centroid,
//! F_i, M_i the same at the insertion (the loads on the attachment areas, as the chapter); and
//! M_o(r), M_i(r) the moments about r of the net load of the muscle on the origin and the
//! insertion bone: the tension along the segment that crosses from the last origin-body path
//! point to the first insertion-body one (via points fixed to a bone pass the tension on within
//! that bone; without via points it is the whole line). Newtons and newton-metres.
use super::lines::{Body, Lines};
use crate::error::EffectError;
use crate::geom::P3;
use nalgebra::Matrix3;

/// Rigid pose of the insertion body relative to its reference pose: x' = R x + t.
#[derive(Debug, Clone, Copy)]
pub struct Pose {
    pub rotation: Matrix3<f64>,
    pub translation: P3,
}

impl Pose {
    pub fn identity() -> Self {
        Pose {
            rotation: Matrix3::identity(),
            translation: P3::zeros(),
        }
    }
    #[inline]
    pub fn apply(&self, body: Body, p: &P3) -> P3 {
        match body {
            Body::Origin => *p,
            Body::Insertion => self.rotation * p + self.translation,
        }
    }
}

/// A point about which moments are also reported, fixed to a body.
#[derive(Debug, Clone, Copy)]
pub struct RefPoint {
    pub point: P3,
    pub body: Body,
}

/// Number of entries of Y for `k` extra reference points.
pub const fn y_len(k: usize) -> usize {
    12 + 6 * k
}

/// Per-thread scratch space.
#[derive(Debug, Default)]
pub struct Workspace {
    moved: Vec<P3>,
}

/// The unit directions at the origin and insertion ends of line `k`, with the end points.
#[inline]
fn ends(p: &[P3]) -> (P3, P3, P3, P3) {
    let l = p.len();
    let eo = (p[1] - p[0]).normalize();
    let ei = (p[l - 2] - p[l - 1]).normalize();
    (p[0], eo, p[l - 1], ei)
}

/// Moves the path points of `lines` into the workspace for `pose`.
fn moved<'a>(lines: &Lines, pose: &Pose, ws: &'a mut Workspace) -> &'a [P3] {
    ws.moved.clear();
    for k in 0..lines.n {
        for (j, p) in lines.line(k).iter().enumerate() {
            ws.moved.push(pose.apply(lines.bodies[j], p));
        }
    }
    &ws.moved
}

/// Y for `lines` in `pose`, with force `u` on every line, written into `out` (len y_len(refs)).
#[allow(clippy::too_many_arguments)]
pub fn generalised_force_into(
    lines: &Lines,
    u: f64,
    pose: &Pose,
    c_o: &P3,
    c_i: &P3,
    refs: &[RefPoint],
    ws: &mut Workspace,
    out: &mut [f64],
) {
    let c_i = pose.apply(Body::Insertion, c_i);
    let l = lines.path_len;
    let (mut fo, mut mo, mut fi, mut mi) = (P3::zeros(), P3::zeros(), P3::zeros(), P3::zeros());
    if l == 2 && refs.is_empty() {
        // origin to insertion without via points: the insertion end moves, and its direction is
        // the origin's negated (-v / |v| = -(v / |v|) exactly), so one normalisation per line and
        // no moved copy of the points (the same numbers as the general loop below)
        let (bo, bi) = (lines.bodies[0], lines.bodies[1]);
        for k in 0..lines.n {
            let p = lines.line(k);
            let (po, pi) = (pose.apply(bo, &p[0]), pose.apply(bi, &p[1]));
            let eo = (pi - po).normalize();
            let (eo, ei) = (eo * lines.shares[k], -eo * lines.shares[k]);
            fo += eo;
            mo += (po - c_o).cross(&eo);
            fi += ei;
            mi += (pi - c_i).cross(&ei);
        }
        let (fo, mo, fi, mi) = (fo * u, mo * u, fi * u, mi * u);
        for (d, v) in [fo, mo, fi, mi].iter().enumerate() {
            out[3 * d..3 * d + 3].copy_from_slice(v.as_slice());
        }
        return;
    }
    let pts = moved(lines, pose, ws);
    for k in 0..lines.n {
        let (po, eo, pi, ei) = ends(&pts[k * l..(k + 1) * l]);
        let (eo, ei) = (eo * lines.shares[k], ei * lines.shares[k]);
        fo += eo;
        mo += (po - c_o).cross(&eo);
        fi += ei;
        mi += (pi - c_i).cross(&ei);
    }
    let (fo, mo, fi, mi) = (fo * u, mo * u, fi * u, mi * u);
    for (d, v) in [fo, mo, fi, mi].iter().enumerate() {
        out[3 * d..3 * d + 3].copy_from_slice(v.as_slice());
    }
    if refs.is_empty() {
        return;
    }
    // the net load on each bone: the segment crossing from the last origin-body point to the
    // first insertion-body point (via points on a bone pass the tension on within that bone)
    let kc = lines.crossing();
    let (mut fc, mut mco, mut mci) = (P3::zeros(), P3::zeros(), P3::zeros());
    for k in 0..lines.n {
        let p = &pts[k * l..(k + 1) * l];
        let e = (p[kc + 1] - p[kc]).normalize() * lines.shares[k];
        fc += e;
        mco += (p[kc] - c_o).cross(&e);
        mci += (p[kc + 1] - c_i).cross(&(-e));
    }
    let (fc, mco, mci) = (fc * u, mco * u, mci * u);
    for (r, rp) in refs.iter().enumerate() {
        let x = pose.apply(rp.body, &rp.point);
        // moment about x = moment about the centroid + (centroid - x) x F
        let mox = mco + (c_o - x).cross(&fc);
        let mix = mci + (c_i - x).cross(&(-fc));
        out[12 + 6 * r..15 + 6 * r].copy_from_slice(mox.as_slice());
        out[15 + 6 * r..18 + 6 * r].copy_from_slice(mix.as_slice());
    }
}

pub fn generalised_force(
    lines: &Lines,
    u: f64,
    pose: &Pose,
    c_o: &P3,
    c_i: &P3,
    refs: &[RefPoint],
) -> Vec<f64> {
    let mut out = vec![0.0; y_len(refs.len())];
    generalised_force_into(
        lines,
        u,
        pose,
        c_o,
        c_i,
        refs,
        &mut Workspace::default(),
        &mut out,
    );
    out
}

/// The matrix A (12 x n, column k = Y of line k with unit force): Y = A U, U_k = u * share_k.
pub fn matrix_a(lines: &Lines, pose: &Pose, c_o: &P3, c_i: &P3) -> faer::Mat<f64> {
    let c_i = pose.apply(Body::Insertion, c_i);
    let mut ws = Workspace::default();
    let pts = moved(lines, pose, &mut ws);
    let l = lines.path_len;
    let mut a = faer::Mat::<f64>::zeros(12, lines.n);
    for k in 0..lines.n {
        let (po, eo, pi, ei) = ends(&pts[k * l..(k + 1) * l]);
        let cols = [eo, (po - c_o).cross(&eo), ei, (pi - c_i).cross(&ei)];
        for (d, v) in cols.iter().enumerate() {
            for j in 0..3 {
                a[(3 * d + j, k)] = v[j];
            }
        }
    }
    a
}

/// Default relative tolerance of the numerical rank.
pub const RANK_RTOL: f64 = 1e-8;

/// Numerical rank of A: the number of singular values above `rtol` times the largest, after
/// dividing the moment rows by `length_scale` (m) so that all rows are forces (newtons) and the
/// tolerance does not depend on the units.
pub fn rank(
    lines: &Lines,
    pose: &Pose,
    c_o: &P3,
    c_i: &P3,
    length_scale: f64,
    rtol: f64,
) -> Result<(usize, Vec<f64>), EffectError> {
    if !(length_scale.is_finite() && length_scale > 0.0) {
        return Err(EffectError::BadParameter {
            what: "length scale".into(),
            value: length_scale,
        });
    }
    let mut a = matrix_a(lines, pose, c_o, c_i);
    for k in 0..a.ncols() {
        for r in [3, 4, 5, 9, 10, 11] {
            a[(r, k)] /= length_scale;
        }
    }
    let s = a.singular_values().map_err(|_| EffectError::SvdFailed {
        rows: a.nrows(),
        cols: a.ncols(),
    })?;
    let smax = s.iter().cloned().fold(0.0, f64::max);
    let r = s.iter().filter(|&&x| x > rtol * smax).count();
    Ok((r, s))
}
