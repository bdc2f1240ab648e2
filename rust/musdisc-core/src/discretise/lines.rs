//! Lines of action between origin and insertion areas, through via areas, by a bundle map.
//!
//! # The bundle map
//! A muscle is a set of bundles, each joining one origin sub-area to one insertion sub-area
//! through the muscle's via areas (the path). n lines are shared among the bundles in proportion
//! to their weights (largest remainder; each bundle gets at least its granularity). Along a
//! bundle's path every area is sampled with the same number of points m ([`super::sampling`]),
//! and the k-th sample of each area is joined to the k-th of the next:
//! * point-anything: all lines end at the point;
//! * line-line: matching arc-length fraction;
//! * plane-line (strips): every point on the line corresponds to two points on the plane;
//! * plane-plane: strip to strip, and within a strip point to point.
//!
//! The orientation of each correspondence (the order of the next area's samples: as is,
//! reversed, strips reversed, or reversed within strips) is the one with the least total squared
//! line length, so that lines do not cross; ties keep the first candidate. It is decided once, at
//! 64 lines per bundle, and used for every n, so that every n samples the same map.
//!
//! n = 1 is the centroid-to-centroid line (through the via areas' centroids).
//!
//! # Forces
//! A single-bundle muscle carries u = F / n on every line (F = PCSA sigma). With several bundles,
//! bundle b carries exactly the share w_b / W of F, spread evenly over its m_b lines, so that
//! the integer allocation of lines does not change the bundles' shares (u = F / n whenever
//! m_b / n = w_b / W); see [`Lines::shares`].
use super::fit::{classify, fit_shape, ClassifyOptions, Fit, FitOptions, Shape};
use super::sampling::{sample_into, strip_count, Samples, Scheme};
use crate::error::{Error, FitError, LinesError};
use crate::geom::P3;

/// The body an area is fixed to. Poses move the insertion body relative to the origin body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Body {
    Origin,
    Insertion,
}

#[derive(Debug, Clone)]
pub struct Bundle {
    pub origin: usize,
    pub insertion: usize,
    pub weight: f64,
}

/// Raw input of one area: points (metres), an optional forced shape, and whether the points are
/// ordered (a line digitised from one end, or a plane's outline polygon).
#[derive(Debug, Clone)]
pub struct AreaInput {
    pub points: Vec<P3>,
    pub shape: Option<Shape>,
    pub ordered: bool,
    pub body: Body,
}

/// An immutable, fitted muscle: the model half of the model/workspace pair.
#[derive(Debug, Clone)]
pub struct MuscleGeometry {
    pub origins: Vec<Fit>,
    pub insertions: Vec<Fit>,
    pub vias: Vec<(Fit, Body)>,
    pub bundles: Vec<Bundle>,
    /// Mean of all origin (insertion) points: the reference points of the chapter's moments.
    pub origin_centroid: P3,
    pub insertion_centroid: P3,
    /// Length of the origin (insertion) attachment, metres: the sum of its sub-areas' longest
    /// principal extents (the distance between separate sub-areas is not attachment).
    pub origin_longest: f64,
    pub insertion_longest: f64,
    /// Orientation of every correspondence of every bundle's path, per scheme (strips,
    /// equal-area), decided once at build time.
    orders: [Vec<Vec<usize>>; 2],
}

fn scheme_slot(s: Scheme) -> usize {
    match s {
        Scheme::Strips => 0,
        Scheme::EqualArea => 1,
    }
}

fn fit_area(a: &AreaInput, c: &ClassifyOptions, o: &FitOptions) -> Result<Fit, FitError> {
    let shape = match a.shape {
        Some(s) => s,
        None => classify(&a.points, a.ordered, c, o)?.shape,
    };
    fit_shape(&a.points, shape, a.ordered, o)
}

impl MuscleGeometry {
    /// Fits every area and checks the pairing. `bundles`: (origin, insertion, weight); None pairs
    /// k-th with k-th when the counts match, or every sub-area with the single one opposite.
    pub fn build(
        origins: &[AreaInput],
        insertions: &[AreaInput],
        vias: &[AreaInput],
        bundles: Option<&[(usize, usize, Option<f64>)]>,
        c: &ClassifyOptions,
        o: &FitOptions,
    ) -> Result<Self, Error> {
        let fit_side = |side: &str, areas: &[AreaInput]| -> Result<Vec<Fit>, Error> {
            areas
                .iter()
                .enumerate()
                .map(|(index, a)| {
                    fit_area(a, c, o).map_err(|error| Error::Area {
                        side: side.into(),
                        index,
                        error,
                    })
                })
                .collect()
        };
        let of = fit_side("origin", origins)?;
        let inf = fit_side("insertion", insertions)?;
        let vf = fit_side("via", vias)?;
        let err = Error::Lines;
        if of.is_empty() || inf.is_empty() {
            return Err(err(LinesError::NoBundles));
        }
        let pairs: Vec<(usize, usize, Option<f64>)> = match bundles {
            Some(b) => b.to_vec(),
            None if of.len() == inf.len() => (0..of.len()).map(|k| (k, k, None)).collect(),
            None if inf.len() == 1 => (0..of.len()).map(|k| (k, 0, None)).collect(),
            None if of.len() == 1 => (0..inf.len()).map(|k| (0, k, None)).collect(),
            None => {
                return Err(err(LinesError::BadPairing {
                    bundle: 0,
                    side: format!(
                        "{} origin and {} insertion sub-areas need an explicit `bundles` pairing;",
                        of.len(),
                        inf.len()
                    ),
                    index: 0,
                    count: 0,
                }))
            }
        };
        if pairs.is_empty() {
            return Err(err(LinesError::NoBundles));
        }
        let mut out = Vec::with_capacity(pairs.len());
        for (b, &(oi, ii, w)) in pairs.iter().enumerate() {
            if oi >= of.len() {
                return Err(err(LinesError::BadPairing {
                    bundle: b,
                    side: "origin".into(),
                    index: oi,
                    count: of.len(),
                }));
            }
            if ii >= inf.len() {
                return Err(err(LinesError::BadPairing {
                    bundle: b,
                    side: "insertion".into(),
                    index: ii,
                    count: inf.len(),
                }));
            }
            let weight = w.unwrap_or(of[oi].longest() + inf[ii].longest());
            let weight = if weight > 0.0 {
                weight
            } else if w.is_none() {
                1.0
            } else {
                weight
            };
            if !(weight.is_finite() && weight > 0.0) {
                return Err(err(LinesError::BadWeight { bundle: b, weight }));
            }
            out.push(Bundle {
                origin: oi,
                insertion: ii,
                weight,
            });
        }
        let all = |areas: &[AreaInput]| -> Vec<P3> {
            areas
                .iter()
                .flat_map(|a| a.points.iter().copied())
                .collect()
        };
        let (po, pi) = (all(origins), all(insertions));
        let (pro, pri) = (super::fit::principal(&po), super::fit::principal(&pi));
        // plane normals point at the other end of the muscle, which fixes the handedness of
        // each plane's frame by anatomy rather than by the order of the data
        let (mut of, mut inf, mut vf) = (of, inf, vf);
        for f in of.iter_mut() {
            orient_plane(f, &pri.centroid);
        }
        for f in inf.iter_mut().chain(vf.iter_mut()) {
            orient_plane(f, &pro.centroid);
        }
        let mut g = MuscleGeometry {
            origin_longest: of.iter().map(Fit::longest).sum(),
            insertion_longest: inf.iter().map(Fit::longest).sum(),
            origins: of,
            insertions: inf,
            vias: vf.into_iter().zip(vias.iter().map(|a| a.body)).collect(),
            bundles: out,
            origin_centroid: pro.centroid,
            insertion_centroid: pri.centroid,
            orders: [Vec::new(), Vec::new()],
        };
        for scheme in [Scheme::Strips, Scheme::EqualArea] {
            let orders = (0..g.bundles.len())
                .map(|b| {
                    let path = g.path(b);
                    let pairs = g.granularity(&g.bundles[b], scheme);
                    let mut used = Vec::new();
                    let mut ws = LinesWorkspace::default();
                    sample_path_into(
                        &path,
                        ORIENTATION_SAMPLES,
                        scheme,
                        pairs,
                        None,
                        &mut ws,
                        &mut used,
                    );
                    used
                })
                .collect();
            g.orders[scheme_slot(scheme)] = orders;
        }
        Ok(g)
    }

    /// The areas of bundle b's path: origin sub-area, vias, insertion sub-area.
    fn path(&self, b: usize) -> Vec<&Fit> {
        let b = &self.bundles[b];
        std::iter::once(&self.origins[b.origin])
            .chain(self.vias.iter().map(|(f, _)| f))
            .chain(std::iter::once(&self.insertions[b.insertion]))
            .collect()
    }

    /// Longest dimension of the muscle's attachments (the longer of origin and insertion, each
    /// the sum of its sub-areas' longest extents), metres: the base of the line density.
    pub fn longest(&self) -> f64 {
        self.origin_longest.max(self.insertion_longest)
    }

    /// Number of path points of every line (origin, vias, insertion).
    pub fn path_len(&self) -> usize {
        2 + self.vias.len()
    }

    fn bundle_has_plane(&self, b: &Bundle) -> bool {
        self.origins[b.origin].shape() == Shape::Plane
            || self.insertions[b.insertion].shape() == Shape::Plane
            || self.vias.iter().any(|(f, _)| f.shape() == Shape::Plane)
    }

    /// Lines per bundle admitted step: 2 under strips when the path has a plane, else 1.
    pub fn granularity(&self, b: &Bundle, scheme: Scheme) -> usize {
        if scheme == Scheme::Strips && self.bundle_has_plane(b) {
            2
        } else {
            1
        }
    }

    /// Shares n lines among the bundles. n = 1 is the whole-muscle centroid line.
    pub fn allocate(&self, n: usize, scheme: Scheme) -> Result<Vec<usize>, LinesError> {
        if n == 0 {
            return Err(LinesError::InadmissibleN {
                n,
                reason: "a muscle needs at least one line".into(),
            });
        }
        if n == 1 {
            return Ok(vec![]);
        }
        let g: Vec<usize> = self
            .bundles
            .iter()
            .map(|b| self.granularity(b, scheme))
            .collect();
        if g.len() == 1 && n % g[0] == 0 {
            // one bundle takes every line (what the loop below gives, without n steps)
            return Ok(vec![n]);
        }
        let mut m = g.clone();
        let used: usize = m.iter().sum();
        if used > n {
            return Err(LinesError::InadmissibleN {
                n,
                reason: format!(
                    "{} bundles need at least {used} lines under `{}` (granularity {:?}); use n = 1 or n >= {used}",
                    self.bundles.len(),
                    scheme.name(),
                    g
                ),
            });
        }
        let wsum: f64 = self.bundles.iter().map(|b| b.weight).sum();
        let mut left = n - used;
        while left > 0 {
            let mut best: Option<usize> = None;
            let mut best_def = f64::NEG_INFINITY;
            for (k, b) in self.bundles.iter().enumerate() {
                if g[k] > left {
                    continue;
                }
                let deficit = (n as f64 * b.weight / wsum - m[k] as f64) / g[k] as f64;
                if deficit > best_def + 1e-12 {
                    best_def = deficit;
                    best = Some(k);
                }
            }
            match best {
                Some(k) => {
                    m[k] += g[k];
                    left -= g[k];
                }
                None => {
                    return Err(LinesError::InadmissibleN {
                        n,
                        reason: format!(
                            "`{}` samples a plane with two points per strip, so this muscle takes an even number of lines (or 1); use {} or {}",
                            scheme.name(),
                            n - 1,
                            n + 1
                        ),
                    })
                }
            }
        }
        Ok(m)
    }

    pub fn admissible(&self, n: usize, scheme: Scheme) -> bool {
        self.allocate(n, scheme).is_ok()
    }

    /// Smallest admissible n >= `n`.
    pub fn next_admissible(&self, n: usize, scheme: Scheme) -> usize {
        let mut k = n.max(1);
        while !self.admissible(k, scheme) {
            k += 1;
        }
        k
    }

    /// Generates n lines: `n * path_len()` points, line-major (line 0's path, then line 1's ...).
    pub fn lines(&self, n: usize, scheme: Scheme) -> Result<Lines, LinesError> {
        let mut out = Lines::default();
        self.lines_into(n, scheme, &mut LinesWorkspace::default(), &mut out)?;
        Ok(out)
    }

    /// [`Self::lines`] into `out`, reusing its buffers and the scratch space `ws` (a batch
    /// allocates nothing per line count once they have held its largest n). On error `out`
    /// holds no valid lines.
    pub fn lines_into(
        &self,
        n: usize,
        scheme: Scheme,
        ws: &mut LinesWorkspace,
        out: &mut Lines,
    ) -> Result<(), LinesError> {
        let alloc = self.allocate(n, scheme)?;
        let l = self.path_len();
        out.n = n;
        out.path_len = l;
        out.points.clear();
        out.points.reserve(n * l);
        out.shares.clear();
        out.shares.reserve(n);
        let wsum: f64 = self.bundles.iter().map(|b| b.weight).sum();
        if n == 1 {
            out.shares.push(1.0);
            out.points.push(self.origin_centroid);
            for (v, _) in &self.vias {
                out.points.push(v.centroid());
            }
            out.points.push(self.insertion_centroid);
        } else {
            let mut used = Vec::new(); // stays empty: the orders are given
            for (bi, (b, &m)) in self.bundles.iter().zip(&alloc).enumerate() {
                let path = self.path(bi);
                let pairs = self.granularity(b, scheme);
                let orders = &self.orders[scheme_slot(scheme)][bi];
                sample_path_into(&path, m, scheme, pairs, Some(orders), ws, &mut used);
                let cols = &ws.cols[..path.len()];
                // the bundle carries the share w_b / W of the force, spread evenly over its lines;
                // as a factor of the mean force per line F / n
                let share = n as f64 * b.weight / wsum / m as f64;
                let base = out.points.len();
                out.points.resize(base + m * l, P3::zeros());
                let lines = out.points[base..].chunks_exact_mut(l);
                if let [o, i] = cols {
                    // origin to insertion: the common case, without the loop over the path
                    for ((line, o), i) in lines.zip(&o[..m]).zip(&i[..m]) {
                        line[0] = *o;
                        line[1] = *i;
                    }
                } else {
                    for (k, line) in lines.enumerate() {
                        for (p, c) in line.iter_mut().zip(cols) {
                            *p = c[k];
                        }
                    }
                }
                out.shares.resize(out.shares.len() + m, share);
            }
        }
        out.bodies.clear();
        out.bodies.push(Body::Origin);
        out.bodies.extend(self.vias.iter().map(|(_, b)| *b));
        out.bodies.push(Body::Insertion);
        out.check()
    }
}

/// Turns a plane fit's frame so that its normal points towards `target` (v = normal x u).
fn orient_plane(f: &mut Fit, target: &P3) {
    if let Fit::Plane(p) = f {
        if (target - p.centroid).dot(&p.normal) < 0.0 {
            p.normal = -p.normal;
            p.v_axis = -p.v_axis;
            for q in p.polygon.iter_mut() {
                q[1] = -q[1];
            }
            p.polygon.reverse(); // keep it counter-clockwise in (u, v)
        }
    }
}

/// Groups of consecutive samples sharing a strip index.
fn groups(strip: &[usize]) -> Vec<(usize, usize)> {
    let mut g = Vec::new();
    let mut start = 0;
    for i in 1..=strip.len() {
        if i == strip.len() || strip[i] != strip[start] {
            g.push((start, i));
            start = i;
        }
    }
    g
}

/// The candidate orders of `next`'s samples: as is, reversed, strips reversed, reversed within
/// strips.
fn candidates(next: &Samples) -> [Vec<usize>; 4] {
    let n = next.points.len();
    let g = groups(&next.strip);
    [
        (0..n).collect(),
        (0..n).rev().collect(),
        g.iter().rev().flat_map(|&(a, b)| a..b).collect(),
        g.iter().flat_map(|&(a, b)| (a..b).rev()).collect(),
    ]
}

/// Index of the candidate order of `next` with the least total squared length to `prev`
/// (ties keep the first).
fn best_order(prev: &[P3], next: &Samples) -> usize {
    let pts = &next.points;
    let cands = candidates(next);
    let scale: f64 = prev
        .iter()
        .zip(pts)
        .map(|(a, b)| (a - b).norm_squared())
        .sum::<f64>()
        .max(1e-300);
    let mut best = (f64::INFINITY, 0usize);
    for (k, c) in cands.iter().enumerate() {
        let cost: f64 = prev
            .iter()
            .zip(c)
            .map(|(a, &j)| (a - pts[j]).norm_squared())
            .sum();
        if cost < best.0 - 1e-12 * scale {
            best = (cost, k);
        }
    }
    best.1
}

/// `next`'s samples in candidate order `k` of [`candidates`], into `out` (without building the
/// candidates; as is or reversed, `next`'s points are swapped into `out`, not copied).
fn apply_order_into(next: &mut Samples, k: usize, out: &mut Vec<P3>) {
    if k < 2 {
        if k == 1 {
            next.points.reverse();
        }
        std::mem::swap(&mut next.points, out);
        return;
    }
    let pts = &next.points;
    out.clear();
    match k {
        2 => {
            for &(a, b) in groups(&next.strip).iter().rev() {
                out.extend_from_slice(&pts[a..b]);
            }
        }
        _ => {
            for &(a, b) in &groups(&next.strip) {
                out.extend(pts[a..b].iter().rev());
            }
        }
    }
}

/// Scratch space of line generation: the ordered samples of every area of a path, and one
/// area's samples before ordering.
#[derive(Debug, Default)]
pub struct LinesWorkspace {
    cols: Vec<Vec<P3>>,
    samples: Samples,
}

/// Samples of every area of a path with m points each, into `ws.cols[..path.len()]`, in the
/// order given by `orders` (one per edge of the path), or in the least-squared-length order when
/// `orders` is None; the orders chosen are appended to `used` (None only).
fn sample_path_into(
    path: &[&Fit],
    m: usize,
    scheme: Scheme,
    pairs: usize,
    orders: Option<&[usize]>,
    ws: &mut LinesWorkspace,
    used: &mut Vec<usize>,
) {
    // every plane of the path gets the strip count of the first one
    let n_strips = path.iter().find_map(|f| match f {
        Fit::Plane(p) => Some(strip_count(p, m)),
        _ => None,
    });
    if ws.cols.len() < path.len() {
        ws.cols.resize_with(path.len(), Vec::new);
    }
    for (e, f) in path.iter().enumerate() {
        let per = if f.shape() == Shape::Plane { 1 } else { pairs };
        sample_into(f, m, scheme, per, n_strips, &mut ws.samples);
        let k = if e == 0 {
            0
        } else {
            match orders {
                Some(o) => o[e - 1],
                None => {
                    let k = best_order(&ws.cols[e - 1], &ws.samples);
                    used.push(k);
                    k
                }
            }
        };
        apply_order_into(&mut ws.samples, k, &mut ws.cols[e]);
    }
}

/// Resolution at which the orientation of every correspondence is decided, once for all n, so
/// that the bundle map is the same map at every line count.
const ORIENTATION_SAMPLES: usize = 64;

/// n lines of action; each a polyline of `path_len` points (origin, vias, insertion).
#[derive(Debug, Clone, Default)]
pub struct Lines {
    pub n: usize,
    pub path_len: usize,
    pub points: Vec<P3>,
    /// body of each path point
    pub bodies: Vec<Body>,
    /// force of each line as a multiple of F / n: 1 for a single-bundle muscle; with several
    /// bundles, n (w_b / W) / m_b, so that bundle b carries exactly its share w_b / W of F
    pub shares: Vec<f64>,
}

impl Lines {
    /// Index j of the segment (j, j + 1) that crosses from the origin body to the insertion body
    /// (the last origin-body path point).
    pub fn crossing(&self) -> usize {
        let l = self.bodies.len();
        (0..l - 1)
            .rev()
            .find(|&j| self.bodies[j] == Body::Origin && self.bodies[j + 1] == Body::Insertion)
            .unwrap_or(0)
    }

    pub fn line(&self, k: usize) -> &[P3] {
        &self.points[k * self.path_len..(k + 1) * self.path_len]
    }

    fn check(&self) -> Result<(), LinesError> {
        let lines = self.points.chunks_exact(self.path_len).take(self.n);
        for (k, p) in lines.enumerate() {
            for (j, s) in p.windows(2).enumerate() {
                // the square root only near zero: norm < 1e-12 needs norm^2 < 1.0001e-24
                let d = s[1] - s[0];
                if d.norm_squared() < 1.0001e-24 && d.norm() < 1e-12 {
                    return Err(LinesError::ZeroLength {
                        line: k,
                        from: j,
                        to: j + 1,
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(a: P3, b: P3, n: usize) -> Vec<P3> {
        (0..n)
            .map(|i| a + (b - a) * (i as f64 / (n - 1) as f64))
            .collect()
    }

    fn input(points: Vec<P3>, shape: Shape, body: Body) -> AreaInput {
        AreaInput {
            points,
            shape: Some(shape),
            ordered: false,
            body,
        }
    }

    #[test]
    fn line_line_matches_t_without_crossing() {
        let o = input(
            seg(P3::new(0.0, 0.0, 0.0), P3::new(0.05, 0.0, 0.0), 11),
            Shape::Line(1),
            Body::Origin,
        );
        // insertion digitised in the opposite direction: the map must still not cross
        let i = input(
            seg(P3::new(0.05, 0.0, 0.1), P3::new(0.0, 0.0, 0.1), 11),
            Shape::Line(1),
            Body::Insertion,
        );
        let m = MuscleGeometry::build(
            &[o],
            &[i],
            &[],
            None,
            &ClassifyOptions::default(),
            &FitOptions::default(),
        )
        .unwrap();
        for scheme in [Scheme::Strips, Scheme::EqualArea] {
            let l = m.lines(5, scheme).unwrap();
            for k in 0..5 {
                let p = l.line(k);
                assert!(
                    (p[1] - p[0] - P3::new(0.0, 0.0, 0.1)).norm() < 1e-9,
                    "{scheme:?} {p:?}"
                );
            }
        }
    }

    #[test]
    fn n1_is_centroid_to_centroid() {
        let o = input(
            seg(P3::new(0.0, 0.0, 0.0), P3::new(0.05, 0.01, 0.0), 7),
            Shape::Line(1),
            Body::Origin,
        );
        let i = input(
            vec![P3::new(0.0, 0.0, 0.1), P3::new(0.002, 0.0, 0.1)],
            Shape::Point,
            Body::Insertion,
        );
        let m = MuscleGeometry::build(
            std::slice::from_ref(&o),
            std::slice::from_ref(&i),
            &[],
            None,
            &ClassifyOptions::default(),
            &FitOptions::default(),
        )
        .unwrap();
        let l = m.lines(1, Scheme::Strips).unwrap();
        let co = o.points.iter().fold(P3::zeros(), |a, p| a + p) / 7.0;
        let ci = i.points.iter().fold(P3::zeros(), |a, p| a + p) / 2.0;
        assert!((l.line(0)[0] - co).norm() < 1e-12 && (l.line(0)[1] - ci).norm() < 1e-12);
    }

    #[test]
    fn strips_need_even_n_with_a_plane() {
        let mut pts = Vec::new();
        for a in 0..5 {
            for b in 0..3 {
                pts.push(P3::new(0.01 * a as f64, 0.01 * b as f64, 0.0));
            }
        }
        let o = input(pts, Shape::Plane, Body::Origin);
        let i = input(vec![P3::new(0.0, 0.0, 0.1)], Shape::Point, Body::Insertion);
        let m = MuscleGeometry::build(
            &[o],
            &[i],
            &[],
            None,
            &ClassifyOptions::default(),
            &FitOptions::default(),
        )
        .unwrap();
        assert!(m.admissible(1, Scheme::Strips));
        assert!(!m.admissible(3, Scheme::Strips));
        assert!(m.admissible(4, Scheme::Strips));
        assert!(m.admissible(3, Scheme::EqualArea));
        assert!(matches!(
            m.lines(3, Scheme::Strips),
            Err(LinesError::InadmissibleN { n: 3, .. })
        ));
    }
}
