//! Lines of action through a muscle's voxelised volume: streamlines of its harmonic field and
//! string pulling against the bones (the numerics of `musdisc.multibody.volume_paths`).
//!
//! * [`VoxelField`]: the field and its gradient on a voxel grid (trilinear, clamped at the grid's
//!   faces), which voxels are inside the muscle and each voxel's nearest inside voxel (a
//!   distance transform's indices). [`VoxelField::trace`] follows the field's gradient from a
//!   point (midpoint steps of [`TraceParams::step_m`]; a step that ends outside the muscle goes
//!   to the nearest voxel inside it) until the field's end, and samples the streamline at
//!   `levels` evenly spaced field values (linear interpolation in the running maximum of the
//!   field, as `numpy.interp`).
//! * [`pulled`]: a polyline from an attachment pulled straight: from each kept point, the
//!   farthest point whose chord meets the bones no more often than the polyline does between
//!   them.
use crate::discretise::crossing::TriangleMesh;
use crate::error::EffectError;
use crate::geom::P3;
use rayon::prelude::*;

/// How a streamline is followed and sampled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceParams {
    /// step length (m)
    pub step_m: f64,
    /// the most steps
    pub max_steps: usize,
    /// a streamline stops once the field is within this of its end (0 or 1)
    pub end_u: f64,
    /// samples of each streamline, at field values evenly spaced from 0 to 1
    pub levels: usize,
}

/// The field u and its gradient on a voxel grid: voxel (i, j, k) centred at
/// `corner + pitch (i, j, k)`, values in C order (k fastest).
#[derive(Debug, Clone)]
pub struct VoxelField {
    shape: [usize; 3],
    corner: P3,
    pitch: f64,
    /// (u, du/dx, du/dy, du/dz) per voxel
    values: Vec<[f64; 4]>,
    inside: Vec<bool>,
    /// flat index of each voxel's nearest inside voxel
    near: Vec<usize>,
}

fn shape_error(what: &str, expected: String, got: usize) -> EffectError {
    EffectError::Shape {
        what: what.into(),
        expected,
        got: got.to_string(),
    }
}

impl VoxelField {
    /// The field of a grid of `shape` voxels: `values` (u and its gradient, 1/m), `inside`
    /// and `near` (flat indices) one per voxel in C order; `corner` the first voxel's centre
    /// (m), `pitch` the voxel size (m).
    pub fn new(
        shape: [usize; 3],
        corner: P3,
        pitch: f64,
        values: Vec<[f64; 4]>,
        inside: Vec<bool>,
        near: Vec<usize>,
    ) -> Result<Self, EffectError> {
        let n = shape.iter().product::<usize>();
        if n == 0 {
            return Err(shape_error("voxel grid", "at least one voxel".into(), 0));
        }
        if !(pitch.is_finite() && pitch > 0.0) {
            return Err(EffectError::BadParameter {
                what: "voxel pitch".into(),
                value: pitch,
            });
        }
        for (what, len) in [
            ("field values", values.len()),
            ("inside", inside.len()),
            ("nearest voxels", near.len()),
        ] {
            if len != n {
                return Err(shape_error(what, format!("{n} voxels ({shape:?})"), len));
            }
        }
        if let Some((k, &v)) = near.iter().enumerate().find(|(_, &v)| v >= n || !inside[v]) {
            return Err(EffectError::Shape {
                what: format!("nearest inside voxel of voxel {k}"),
                expected: format!("an inside voxel below {n}"),
                got: v.to_string(),
            });
        }
        Ok(Self {
            shape,
            corner,
            pitch,
            values,
            inside,
            near,
        })
    }

    fn flat(&self, i: [usize; 3]) -> usize {
        (i[0] * self.shape[1] + i[1]) * self.shape[2] + i[2]
    }

    fn ijk(&self, flat: usize) -> [usize; 3] {
        let k = flat % self.shape[2];
        let j = (flat / self.shape[2]) % self.shape[1];
        [flat / (self.shape[1] * self.shape[2]), j, k]
    }

    /// The voxel nearest `p` (rounded to the nearer centre, ties to even; clamped to the grid).
    fn index(&self, p: &P3) -> [usize; 3] {
        std::array::from_fn(|a| {
            let x = ((p[a] - self.corner[a]) / self.pitch).round_ties_even();
            x.clamp(0.0, (self.shape[a] - 1) as f64) as usize
        })
    }

    /// The field and its gradient at `p`, trilinear between the eight voxel centres around it
    /// (clamped at the grid's faces).
    pub fn fields(&self, p: &P3) -> [f64; 4] {
        let mut i0 = [0usize; 3];
        let mut t = [0.0f64; 3];
        let mut step = [0usize; 3];
        for a in 0..3 {
            let top = (self.shape[a] - 1) as f64;
            let x = ((p[a] - self.corner[a]) / self.pitch).clamp(0.0, top);
            let lo = x.floor().clamp(0.0, (self.shape[a].max(2) - 2) as f64);
            i0[a] = lo as usize;
            t[a] = x - lo;
            step[a] = (i0[a] + 1).min(self.shape[a] - 1) - i0[a];
        }
        let base = self.flat(i0);
        let strides = [self.shape[1] * self.shape[2], self.shape[2], 1];
        let mut out = [0.0; 4];
        for c in 0..8usize {
            let bits = [(c >> 2) & 1, (c >> 1) & 1, c & 1];
            let mut w = 1.0;
            let mut idx = base;
            for a in 0..3 {
                if bits[a] == 1 {
                    w *= t[a];
                    idx += step[a] * strides[a];
                } else {
                    w *= 1.0 - t[a];
                }
            }
            let v = &self.values[idx];
            for f in 0..4 {
                out[f] += w * v[f];
            }
        }
        out
    }

    /// The unit gradient at `p` times `sign` (zero where the gradient vanishes).
    fn direction(&self, p: &P3, sign: f64) -> P3 {
        let f = self.fields(p);
        let g = P3::new(f[1], f[2], f[3]) * sign;
        let n = g.norm();
        if n > 1e-12 {
            g / n
        } else {
            P3::zeros()
        }
    }

    /// The streamline from `start` up the field (`sign` 1) or down it (-1), sampled at
    /// `params.levels` field values from 0 to 1: from the field's 0 end to its 1 end whatever
    /// the sign.
    pub fn trace(&self, start: &P3, sign: f64, params: &TraceParams) -> Vec<P3> {
        let mut p = *start;
        let mut pts = vec![p];
        let mut us = vec![self.fields(&p)[0]];
        for _ in 0..params.max_steps {
            let mid = p + 0.5 * params.step_m * self.direction(&p, sign);
            let d = self.direction(&mid, sign);
            if d.norm() <= 0.0 {
                break;
            }
            let mut new = p + params.step_m * d;
            let k = self.flat(self.index(&new));
            if !self.inside[k] {
                // a step out of the muscle goes back to the nearest voxel inside it
                let near = self.ijk(self.near[k]);
                new = self.corner
                    + self.pitch * P3::new(near[0] as f64, near[1] as f64, near[2] as f64);
            }
            let moved = (new - p).norm() > 1e-4;
            p = new;
            let u = self.fields(&p)[0];
            pts.push(p);
            us.push(u);
            let open = if sign > 0.0 {
                u < 1.0 - params.end_u
            } else {
                u > params.end_u
            };
            if !moved || !open {
                break;
            }
        }
        if sign < 0.0 {
            pts.reverse();
            us.reverse();
        }
        for j in 1..us.len() {
            us[j] = us[j].max(us[j - 1]);
        }
        let n = params.levels;
        (0..n)
            .map(|l| {
                let x = if n > 1 {
                    l as f64 / (n - 1) as f64
                } else {
                    0.0
                };
                interp(x, &us, &pts)
            })
            .collect()
    }

    /// [`Self::trace`] from many starts, in parallel.
    pub fn trace_many(&self, starts: &[P3], sign: f64, params: &TraceParams) -> Vec<Vec<P3>> {
        starts
            .par_iter()
            .map(|s| self.trace(s, sign, params))
            .collect()
    }
}

/// `numpy.interp(x, xp, fp)` of each coordinate (`xp` non-decreasing): the end values outside
/// `xp`, else linear between the last `xp[j] <= x` and the next.
fn interp(x: f64, xp: &[f64], fp: &[P3]) -> P3 {
    let n = xp.len();
    if x < xp[0] {
        return fp[0];
    }
    if x > xp[n - 1] {
        return fp[n - 1];
    }
    let j = xp.partition_point(|&v| v <= x) - 1;
    if j == n - 1 || xp[j] == x {
        return fp[j];
    }
    let mut out = P3::zeros();
    for a in 0..3 {
        let slope = (fp[j + 1][a] - fp[j][a]) / (xp[j + 1] - xp[j]);
        out[a] = slope * (x - xp[j]) + fp[j][a];
    }
    out
}

/// `a` moved `margin` metres towards `b`, at most half way.
pub fn trimmed(a: &P3, b: &P3, margin: f64) -> P3 {
    let d = b - a;
    a + d * (margin / d.norm().max(1e-300)).min(0.5)
}

fn meetings(a: &P3, b: &P3, bones: &[&TriangleMesh]) -> usize {
    bones.iter().map(|m| m.segment_hits(a, b).len()).sum()
}

/// The indices of the points kept when `polyline` (its first point an attachment) is pulled
/// straight against `bones`: from each kept point the farthest point whose chord meets the bones
/// no more often than the polyline does between the two (a chord from the attachment without
/// its first `margin` metres). The first and last indices are always kept.
pub fn pulled(polyline: &[P3], bones: &[&TriangleMesh], margin: f64) -> Vec<usize> {
    let m = polyline.len();
    if m < 2 {
        return (0..m).collect();
    }
    let start = |at: usize, q: usize| {
        if at == 0 {
            trimmed(&polyline[0], &polyline[q], margin)
        } else {
            polyline[at]
        }
    };
    // meetings of the polyline from its start up to each point
    let mut cum = vec![0usize; m];
    for t in 0..m - 1 {
        cum[t + 1] = cum[t] + meetings(&start(t, t + 1), &polyline[t + 1], bones);
    }
    let mut kept = vec![0usize];
    let mut at = 0usize;
    while at < m - 1 {
        // the farthest clear point (the next one always is: its chord is the segment)
        let far = (at + 2..m)
            .rev()
            .find(|&q| meetings(&start(at, q), &polyline[q], bones) <= cum[q] - cum[at])
            .unwrap_or(at + 1);
        kept.push(far);
        at = far;
    }
    kept
}

/// [`pulled`] of many polylines, in parallel.
pub fn pulled_many(polylines: &[Vec<P3>], bones: &[&TriangleMesh], margin: f64) -> Vec<Vec<usize>> {
    polylines
        .par_iter()
        .map(|p| pulled(p, bones, margin))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A field linear in x on an (nx, 3, 3) grid, every voxel inside.
    fn linear(nx: usize, pitch: f64) -> VoxelField {
        let n = nx * 9;
        let values = (0..n)
            .map(|f| {
                let i = f / 9;
                let u = i as f64 / (nx - 1) as f64;
                [u, 1.0 / ((nx - 1) as f64 * pitch), 0.0, 0.0]
            })
            .collect();
        VoxelField::new(
            [nx, 3, 3],
            P3::zeros(),
            pitch,
            values,
            vec![true; n],
            (0..n).collect(),
        )
        .unwrap()
    }

    #[test]
    fn trilinear_is_exact_for_a_linear_field() {
        let f = linear(11, 0.01);
        for x in [0.0, 0.013, 0.05, 0.0999, 0.1] {
            let v = f.fields(&P3::new(x, 0.007, 0.012));
            assert!((v[0] - x / 0.1).abs() < 1e-12, "{x}: {}", v[0]);
            assert!((v[1] - 10.0).abs() < 1e-12);
        }
        // clamped outside the grid
        assert!((f.fields(&P3::new(-1.0, 0.0, 0.0))[0]).abs() < 1e-12);
    }

    #[test]
    fn a_streamline_of_a_linear_field_is_straight_and_evenly_sampled() {
        let f = linear(51, 0.002);
        let params = TraceParams {
            step_m: 0.002,
            max_steps: 1000,
            end_u: 0.005,
            levels: 11,
        };
        let up = f.trace(&P3::new(0.0, 0.002, 0.002), 1.0, &params);
        let down = f.trace(&P3::new(0.1, 0.002, 0.002), -1.0, &params);
        for (l, (a, b)) in up.iter().zip(&down).enumerate() {
            let x = 0.01 * l as f64;
            assert!((a - P3::new(x, 0.002, 0.002)).norm() < 1e-3, "{l}: {a:?}");
            assert!((b - P3::new(x, 0.002, 0.002)).norm() < 1e-3, "{l}: {b:?}");
        }
    }

    #[test]
    fn interp_matches_numpy_at_the_ends_and_on_plateaus() {
        let xp = [0.0, 0.5, 0.5, 1.0];
        let fp = [
            P3::zeros(),
            P3::repeat(1.0),
            P3::repeat(2.0),
            P3::repeat(3.0),
        ];
        assert_eq!(interp(-1.0, &xp, &fp), fp[0]);
        assert_eq!(interp(2.0, &xp, &fp), fp[3]);
        assert_eq!(interp(0.5, &xp, &fp), fp[2]);
        assert!((interp(0.25, &xp, &fp) - P3::repeat(0.5)).norm() < 1e-15);
        assert!((interp(0.75, &xp, &fp) - P3::repeat(2.5)).norm() < 1e-15);
    }

    /// A unit cube [0, 1]^3 as twelve triangles.
    fn cube() -> TriangleMesh {
        let v: Vec<P3> = (0..8)
            .map(|c| P3::new((c >> 2 & 1) as f64, (c >> 1 & 1) as f64, (c & 1) as f64))
            .collect();
        let f = vec![
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ];
        TriangleMesh::new(&v, &f).unwrap()
    }

    #[test]
    fn pulling_keeps_the_corner_round_a_box_and_drops_the_rest() {
        let bone = cube();
        // from below the cube, round its corner at x = 1.2, to above it
        let mut line: Vec<P3> = (0..=10)
            .map(|i| P3::new(0.5 + 0.07 * i as f64, 0.5, -0.2))
            .collect();
        line.extend((1..=10).map(|i| P3::new(1.2, 0.5, -0.2 + 0.14 * i as f64)));
        line.extend((1..=10).map(|i| P3::new(1.2 - 0.07 * i as f64, 0.5, 1.2)));
        let kept = pulled(&line, &[&bone], 0.0);
        assert_eq!(kept.first(), Some(&0));
        assert_eq!(kept.last(), Some(&(line.len() - 1)));
        // every kept chord keeps off the cube, and the path needs a corner
        for w in kept.windows(2) {
            assert_eq!(meetings(&line[w[0]], &line[w[1]], &[&bone]), 0, "{kept:?}");
        }
        assert!(kept.len() >= 3, "{kept:?}");
        // with nothing in the way only the ends are kept
        assert_eq!(pulled(&line, &[], 0.0), vec![0, line.len() - 1]);
    }

    #[test]
    fn bad_grids_are_shape_errors() {
        let e = VoxelField::new(
            [2, 1, 1],
            P3::zeros(),
            0.01,
            vec![[0.0; 4]; 2],
            vec![true; 2],
            vec![0],
        );
        assert!(matches!(e, Err(EffectError::Shape { .. })));
        let e = VoxelField::new(
            [2, 1, 1],
            P3::zeros(),
            0.01,
            vec![[0.0; 4]; 2],
            vec![true, false],
            vec![0, 1],
        );
        assert!(matches!(e, Err(EffectError::Shape { .. })));
        let e = VoxelField::new(
            [2, 1, 1],
            P3::zeros(),
            0.0,
            vec![[0.0; 4]; 2],
            vec![true; 2],
            vec![0, 1],
        );
        assert!(matches!(e, Err(EffectError::BadParameter { .. })));
    }
}
