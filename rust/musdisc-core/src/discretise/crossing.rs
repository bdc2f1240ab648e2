//! Segment-mesh intersection: where the straight segments of lines of action meet a bone
//! surface (the check that lines go around bone, not through it).
//!
//! A [`TriangleMesh`] holds the triangles of one surface in a bounding-volume hierarchy (axis-
//! aligned boxes, split at the median of the triangle centroids along the longest axis, at
//! most [`LEAF_SIZE`] triangles a leaf). [`TriangleMesh::segment_hits`] returns the parameters
//! t in [0, 1] at which the segment a + t (b - a) meets a triangle (Moller-Trumbore, both
//! faces), sorted, meetings within [`DEDUP_M`] of each other merged (a segment through an edge
//! or a vertex meets the surface once): a segment crosses the surface wherever it has a hit,
//! whether or not the surface is closed.
use crate::error::EffectError;
use crate::geom::P3;
use rayon::prelude::*;

/// Meetings closer than this along a segment are one (an edge or vertex shared by triangles), m.
pub const DEDUP_M: f64 = 1e-9;

/// Most triangles in a leaf of the hierarchy.
pub const LEAF_SIZE: usize = 4;

#[derive(Debug, Clone)]
struct Node {
    lo: P3,
    hi: P3,
    /// leaf: first triangle and count; inner: `first` is the right child (the left is next)
    first: usize,
    count: usize,
}

/// A triangle surface in a bounding-volume hierarchy (immutable, thread-safe).
#[derive(Debug, Clone)]
pub struct TriangleMesh {
    tris: Vec<[P3; 3]>,
    nodes: Vec<Node>,
}

fn bounds(tris: &[[P3; 3]]) -> (P3, P3) {
    let mut lo = P3::repeat(f64::INFINITY);
    let mut hi = P3::repeat(f64::NEG_INFINITY);
    for t in tris {
        for p in t {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
    }
    (lo, hi)
}

impl TriangleMesh {
    /// The mesh of `vertices` (metres) and `faces` (vertex indices).
    pub fn new(vertices: &[P3], faces: &[[usize; 3]]) -> Result<Self, EffectError> {
        if let Some((k, p)) = vertices
            .iter()
            .enumerate()
            .find(|(_, p)| !p.iter().all(|v| v.is_finite()))
        {
            return Err(EffectError::Shape {
                what: format!("mesh vertex {k}"),
                expected: "finite coordinates".into(),
                got: format!("{:?}", p.as_slice()),
            });
        }
        let mut tris = Vec::with_capacity(faces.len());
        for (k, f) in faces.iter().enumerate() {
            if let Some(&bad) = f.iter().find(|&&i| i >= vertices.len()) {
                return Err(EffectError::Shape {
                    what: format!("mesh face {k}"),
                    expected: format!("vertex indices below {}", vertices.len()),
                    got: bad.to_string(),
                });
            }
            tris.push([vertices[f[0]], vertices[f[1]], vertices[f[2]]]);
        }
        let mut mesh = TriangleMesh {
            tris,
            nodes: Vec::new(),
        };
        if !mesh.tris.is_empty() {
            let n = mesh.tris.len();
            mesh.build(0, n);
        }
        Ok(mesh)
    }

    pub fn n_triangles(&self) -> usize {
        self.tris.len()
    }

    /// Builds the subtree of triangles [start, end); returns its node index.
    fn build(&mut self, start: usize, end: usize) -> usize {
        let (lo, hi) = bounds(&self.tris[start..end]);
        let id = self.nodes.len();
        self.nodes.push(Node {
            lo,
            hi,
            first: start,
            count: end - start,
        });
        if end - start <= LEAF_SIZE {
            return id;
        }
        let centroid = |t: &[P3; 3]| (t[0] + t[1] + t[2]) / 3.0;
        let (mut clo, mut chi) = (P3::repeat(f64::INFINITY), P3::repeat(f64::NEG_INFINITY));
        for t in &self.tris[start..end] {
            let c = centroid(t);
            clo = clo.inf(&c);
            chi = chi.sup(&c);
        }
        let axis = (chi - clo).imax();
        let mid = start + (end - start) / 2;
        self.tris[start..end].select_nth_unstable_by(mid - start, |a, b| {
            centroid(a)[axis]
                .partial_cmp(&centroid(b)[axis])
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        self.build(start, mid);
        let right = self.build(mid, end);
        self.nodes[id].first = right;
        self.nodes[id].count = 0;
        id
    }

    /// The sorted parameters t in [0, 1] where the segment a + t (b - a) meets the surface.
    pub fn segment_hits(&self, a: &P3, b: &P3) -> Vec<f64> {
        let mut out = Vec::new();
        if self.nodes.is_empty() {
            return out;
        }
        let d = b - a;
        let inv = d.map(|v| 1.0 / v);
        let mut stack = vec![0usize];
        while let Some(k) = stack.pop() {
            let node = &self.nodes[k];
            if !slab(a, &inv, &node.lo, &node.hi) {
                continue;
            }
            if node.count > 0 {
                for t in &self.tris[node.first..node.first + node.count] {
                    if let Some(s) = hit(a, &d, t) {
                        out.push(s);
                    }
                }
            } else {
                stack.push(node.first);
                stack.push(k + 1);
            }
        }
        out.sort_by(|x, y| x.partial_cmp(y).unwrap_or(std::cmp::Ordering::Equal));
        // a segment through an edge or a vertex meets every triangle sharing it: one meeting
        let tol = DEDUP_M / d.norm().max(f64::MIN_POSITIVE);
        out.dedup_by(|x, y| (*x - *y).abs() <= tol);
        out
    }

    /// [`Self::segment_hits`] of many segments, in parallel.
    pub fn segments_hits(&self, a: &[P3], b: &[P3]) -> Vec<Vec<f64>> {
        a.par_iter()
            .zip(b.par_iter())
            .map(|(p, q)| self.segment_hits(p, q))
            .collect()
    }
}

/// Whether the segment from `a` (t in [0, 1], 1/direction `inv`) meets the box [lo, hi].
#[inline]
fn slab(a: &P3, inv: &P3, lo: &P3, hi: &P3) -> bool {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for i in 0..3 {
        let (mut ta, mut tb) = ((lo[i] - a[i]) * inv[i], (hi[i] - a[i]) * inv[i]);
        if ta.is_nan() || tb.is_nan() {
            // direction 0 along i and a on the slab's boundary plane: inside
            if a[i] < lo[i] || a[i] > hi[i] {
                return false;
            }
            continue;
        }
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
        if t0 > t1 {
            return false;
        }
    }
    true
}

/// Moller-Trumbore: the parameter t in [0, 1] where a + t d meets triangle `tri`, either face.
#[inline]
fn hit(a: &P3, d: &P3, tri: &[P3; 3]) -> Option<f64> {
    let e1 = tri[1] - tri[0];
    let e2 = tri[2] - tri[0];
    let p = d.cross(&e2);
    let det = e1.dot(&p);
    let scale = e1.norm() * e2.norm() * d.norm();
    if det.abs() <= 1e-14 * scale {
        return None; // parallel to the triangle's plane
    }
    let inv = 1.0 / det;
    let s = a - tri[0];
    let u = s.dot(&p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(&e1);
    let v = d.dot(&q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(&q) * inv;
    (0.0..=1.0).contains(&t).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed surface of the axis-aligned cube [-h, h]^3: 12 triangles.
    fn cube(h: f64) -> TriangleMesh {
        let v: Vec<P3> = (0..8)
            .map(|k| {
                P3::new(
                    if k & 1 == 0 { -h } else { h },
                    if k & 2 == 0 { -h } else { h },
                    if k & 4 == 0 { -h } else { h },
                )
            })
            .collect();
        let quads = [
            [0, 1, 3, 2],
            [4, 6, 7, 5],
            [0, 4, 5, 1],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 5, 7, 3],
        ];
        let f: Vec<[usize; 3]> = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        TriangleMesh::new(&v, &f).unwrap()
    }

    #[test]
    fn a_segment_through_a_cube_meets_it_twice_where_expected() {
        let m = cube(0.01);
        let hits = m.segment_hits(&P3::new(-0.03, 0.002, 0.001), &P3::new(0.03, 0.002, 0.001));
        assert_eq!(hits.len(), 2);
        assert!((hits[0] - 1.0 / 3.0).abs() < 1e-12 && (hits[1] - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn a_segment_through_an_edge_or_a_vertex_meets_the_surface_once() {
        let m = cube(0.01);
        // through the diagonal edge of the -x face's two triangles, then the +x face's
        let edge = m.segment_hits(&P3::new(-0.03, 0.0, 0.0), &P3::new(0.03, 0.0, 0.0));
        // through the corner (-h, -h, -h) shared by several triangles, out through (h, h, h)
        let corner = m.segment_hits(&P3::new(-0.02, -0.02, -0.02), &P3::new(0.02, 0.02, 0.02));
        assert_eq!((edge.len(), corner.len()), (2, 2));
    }

    #[test]
    fn segments_beside_or_short_of_the_cube_do_not_meet_it() {
        let m = cube(0.01);
        let beside = m.segment_hits(&P3::new(-0.03, 0.011, 0.0), &P3::new(0.03, 0.011, 0.0));
        let short = m.segment_hits(&P3::new(-0.03, 0.0, 0.0), &P3::new(-0.0101, 0.0, 0.0));
        let inside = m.segment_hits(&P3::new(-0.005, 0.0, 0.0), &P3::new(0.005, 0.0, 0.0));
        assert!(beside.is_empty() && short.is_empty() && inside.is_empty());
    }

    #[test]
    fn the_hierarchy_finds_what_brute_force_finds() {
        // a finely tessellated sphere (many leaves) against random segments
        let (nu, nv, r) = (40usize, 20usize, 0.02);
        let mut v = vec![P3::new(0.0, 0.0, r), P3::new(0.0, 0.0, -r)];
        for j in 1..nv {
            let th = std::f64::consts::PI * j as f64 / nv as f64;
            for i in 0..nu {
                let ph = 2.0 * std::f64::consts::PI * i as f64 / nu as f64;
                v.push(P3::new(
                    r * th.sin() * ph.cos(),
                    r * th.sin() * ph.sin(),
                    r * th.cos(),
                ));
            }
        }
        let at = |j: usize, i: usize| 2 + (j - 1) * nu + i % nu;
        let mut f = Vec::new();
        for i in 0..nu {
            f.push([0, at(1, i), at(1, i + 1)]);
            f.push([1, at(nv - 1, i + 1), at(nv - 1, i)]);
            for j in 1..nv - 1 {
                f.push([at(j, i), at(j + 1, i), at(j + 1, i + 1)]);
                f.push([at(j, i), at(j + 1, i + 1), at(j, i + 1)]);
            }
        }
        let m = TriangleMesh::new(&v, &f).unwrap();
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.08
        };
        for _ in 0..300 {
            let a = P3::new(rnd(), rnd(), rnd());
            let b = P3::new(rnd(), rnd(), rnd());
            let d = b - a;
            let mut brute: Vec<f64> = m.tris.iter().filter_map(|t| hit(&a, &d, t)).collect();
            brute.sort_by(|x, y| x.partial_cmp(y).unwrap());
            brute.dedup_by(|x, y| (*x - *y).abs() * d.norm() <= DEDUP_M);
            assert_eq!(m.segment_hits(&a, &b), brute);
        }
    }

    #[test]
    fn bad_faces_are_errors() {
        let v = vec![P3::zeros(), P3::x(), P3::y()];
        assert!(TriangleMesh::new(&v, &[[0, 1, 3]]).is_err());
        let bad = vec![P3::zeros(), P3::x(), P3::new(f64::NAN, 0.0, 0.0)];
        assert!(TriangleMesh::new(&bad, &[[0, 1, 2]]).is_err());
    }
}
