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
    straight: Straight,
}

/// Lines in SIMD lanes of this width (the kernel's partial sums): 4 f64, two SSE2 registers.
const LANES: usize = 4;

/// Straight lines (origin to insertion, no via points) in blocks of [`LANES`] lines, each block
/// a structure of arrays (origin points relative to the origin centroid, origin points,
/// insertion points in the reference pose, shares); the last block padded with lines of zero
/// share.
#[derive(Debug, Default)]
struct Straight {
    blocks: Vec<Block>,
}

#[derive(Debug, Clone, Copy)]
struct Block {
    a: [[f64; LANES]; 3],
    o: [[f64; LANES]; 3],
    i: [[f64; LANES]; 3],
    s: [f64; LANES],
}

/// Padding: a unit-length line of zero share, which adds exactly zero to every sum.
const PAD: Block = Block {
    a: [[0.0; LANES]; 3],
    o: [[0.0; LANES]; 3],
    i: [[1.0; LANES], [0.0; LANES], [0.0; LANES]],
    s: [0.0; LANES],
};

impl Straight {
    fn fill(&mut self, lines: &Lines, c_o: &P3) {
        self.blocks.clear();
        self.blocks.resize(lines.n.div_ceil(LANES), PAD);
        let chunks = lines
            .points
            .chunks(2 * LANES)
            .zip(lines.shares.chunks(LANES));
        for (b, (points, shares)) in self.blocks.iter_mut().zip(chunks) {
            for (j, (p, &s)) in points.chunks_exact(2).zip(shares).enumerate() {
                for d in 0..3 {
                    b.a[d][j] = p[0][d] - c_o[d];
                    b.o[d][j] = p[0][d];
                    b.i[d][j] = p[1][d];
                }
                b.s[j] = s;
            }
        }
    }

    /// Y of the lines in every pose into `out` (12 per pose), force `u` per line, with the
    /// widest vectors the CPU has: AVX where the CPU has it (detected at run time), else SSE2.
    /// The same operations in the same order either way, so the same numbers on every machine.
    fn y_poses(&self, u: f64, poses: &[Pose], c_i: &P3, out: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: `y_poses_avx` only needs the CPU to support AVX, which was just checked.
            unsafe { self.y_poses_avx(u, poses, c_i, out) };
            return;
        }
        self.y_poses_any(u, poses, c_i, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    fn y_poses_avx(&self, u: f64, poses: &[Pose], c_i: &P3, out: &mut [f64]) {
        self.y_poses_any(u, poses, c_i, out);
    }

    #[inline(always)]
    fn y_poses_any(&self, u: f64, poses: &[Pose], c_i: &P3, out: &mut [f64]) {
        let yl = y_len(0);
        for (pose, o) in poses.iter().zip(out.chunks_exact_mut(yl)) {
            let y = Self::y(&self.blocks, pose, c_i);
            for (d, v) in y.iter().enumerate() {
                for j in 0..3 {
                    o[3 * d + j] = v[j] * u;
                }
            }
        }
    }

    /// [F_o, M_o, F_i, M_i] / u of the lines in `pose` (insertion centroid `c_i` in the
    /// reference pose): per line, the insertion point moved, one square root and one division.
    /// One pass over the blocks (a first pass for the square roots and divisions alone, their
    /// results stored, measured 1.8x slower). Partial sums over lanes k mod LANES, added in lane
    /// order at the end (the same numbers for any thread count).
    #[inline(always)]
    fn y(blocks: &[Block], pose: &Pose, c_i: &P3) -> [P3; 4] {
        let r = &pose.rotation;
        let t = &pose.translation;
        let ci = r * c_i + t;
        let (r00, r01, r02) = (r[(0, 0)], r[(0, 1)], r[(0, 2)]);
        let (r10, r11, r12) = (r[(1, 0)], r[(1, 1)], r[(1, 2)]);
        let (r20, r21, r22) = (r[(2, 0)], r[(2, 1)], r[(2, 2)]);
        let z = [0.0; LANES];
        let (mut fx, mut fy, mut fz) = (z, z, z);
        let (mut mox, mut moy, mut moz) = (z, z, z);
        let (mut mix, mut miy, mut miz) = (z, z, z);
        for b in blocks {
            let ([ax, ay, az], [ox, oy, oz], [ix, iy, iz], s) = (&b.a, &b.o, &b.i, &b.s);
            for j in 0..LANES {
                // the insertion point in the pose, and the line from the origin point to it
                let qx = r00 * ix[j] + r01 * iy[j] + r02 * iz[j] + t.x;
                let qy = r10 * ix[j] + r11 * iy[j] + r12 * iz[j] + t.y;
                let qz = r20 * ix[j] + r21 * iy[j] + r22 * iz[j] + t.z;
                let (vx, vy, vz) = (qx - ox[j], qy - oy[j], qz - oz[j]);
                let w = s[j] / (vx * vx + vy * vy + vz * vz).sqrt();
                let (ex, ey, ez) = (vx * w, vy * w, vz * w);
                fx[j] += ex;
                fy[j] += ey;
                fz[j] += ez;
                // (p_o - c_o) x e_o
                mox[j] += ay[j] * ez - az[j] * ey;
                moy[j] += az[j] * ex - ax[j] * ez;
                moz[j] += ax[j] * ey - ay[j] * ex;
                // (p_i - c_i) x e_i with e_i = -e_o
                let (dx, dy, dz) = (qx - ci.x, qy - ci.y, qz - ci.z);
                mix[j] += ey * dz - ez * dy;
                miy[j] += ez * dx - ex * dz;
                miz[j] += ex * dy - ey * dx;
            }
        }
        let sum = |v: [f64; LANES]| v.iter().fold(0.0, |a, b| a + b);
        let f = P3::new(sum(fx), sum(fy), sum(fz));
        [
            f,
            P3::new(sum(mox), sum(moy), sum(moz)),
            -f,
            P3::new(sum(mix), sum(miy), sum(miz)),
        ]
    }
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
/// Writes Y = u [F_o, M_o, F_i, M_i] (the sums over the lines of unit tension, scaled by the
/// force u) into `out[..12]`.
fn write_y(out: &mut [f64], u: f64, sums: [P3; 4]) {
    for (d, v) in sums.iter().enumerate() {
        out[3 * d..3 * d + 3].copy_from_slice((v * u).as_slice());
    }
}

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
        write_y(out, u, [fo, mo, fi, mi]);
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
    write_y(out, u, [fo, mo, fi, mi]);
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

/// Y for `lines` in every pose of `poses`, force `u` on every line, no extra reference points,
/// written into `out` (poses.len() * 12, pose-major). Lines without via points go through one
/// vectorised kernel for all poses; others pose by pose through [`generalised_force_into`].
pub fn generalised_force_poses(
    lines: &Lines,
    u: f64,
    poses: &[Pose],
    c_o: &P3,
    c_i: &P3,
    ws: &mut Workspace,
    out: &mut [f64],
) {
    let yl = y_len(0);
    if lines.path_len != 2 || lines.bodies != [Body::Origin, Body::Insertion] {
        for (p, pose) in poses.iter().enumerate() {
            let o = &mut out[p * yl..(p + 1) * yl];
            generalised_force_into(lines, u, pose, c_o, c_i, &[], ws, o);
        }
        return;
    }
    ws.straight.fill(lines, c_o);
    ws.straight
        .y_poses(u, poses, c_i, &mut out[..poses.len() * yl]);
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
