//! Sampling an attachment area with m points, by one of two schemes.
//!
//! * `Strips` (the chapter's): a line gets m points at equal arc-length spacing including both
//!   ends; a plane is divided into k = m/2 strips of equal length along its long axis and each
//!   strip gets two points, at one and three quarters of the chord through the strip's middle
//!   (so a plane takes an even number of points).
//! * `EqualArea`: a line is divided into m pieces of equal arc length, a plane into m cells of
//!   equal area (strips of equal area along the long axis, each cut into cells of equal area
//!   across); one point at each cell's centroid (mid-arc on lines). This is a midpoint
//!   quadrature of the attachment and converges faster.
//!
//! m = 1 gives the centroid (mean of the measured points) for every shape and scheme.
use super::fit::{clip_axis, polygon_area_centroid, Fit, LineFit, PlaneFit};
use crate::geom::P3;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    Strips,
    EqualArea,
}

impl Scheme {
    pub fn name(&self) -> &'static str {
        match self {
            Scheme::Strips => "strips",
            Scheme::EqualArea => "equal-area",
        }
    }
    pub fn parse(s: &str) -> Option<Scheme> {
        match s {
            "strips" => Some(Scheme::Strips),
            "equal-area" | "equal_area" => Some(Scheme::EqualArea),
            _ => None,
        }
    }
}

/// m sample points of an area, with their (strip, position-in-strip) structure used by the
/// bundle map to choose the orientation of a correspondence.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    pub points: Vec<P3>,
    /// strip index of each point (the position along the long axis / along the line)
    pub strip: Vec<usize>,
    /// number of strips
    pub n_strips: usize,
}

/// Samples `fit` with `m` points. `pairs`: under `Strips`, the number of points per strip
/// position of a line (2 when the line is paired with a plane, so that every point on the line
/// corresponds to two points on the plane).
///
/// `n_strips`: under `EqualArea`, the number of strips of a plane (None: its own choice,
/// [`strip_count`]); the bundle map gives every plane of a path the same number so that the
/// correspondence between two planes converges to one smooth map as m grows.
pub fn sample(
    fit: &Fit,
    m: usize,
    scheme: Scheme,
    pairs: usize,
    n_strips: Option<usize>,
) -> Samples {
    let mut s = Samples::default();
    sample_into(fit, m, scheme, pairs, n_strips, &mut s);
    s
}

/// [`sample`] into `out`, reusing its buffers (points and lines allocate nothing once `out` has
/// held m samples).
pub fn sample_into(
    fit: &Fit,
    m: usize,
    scheme: Scheme,
    pairs: usize,
    n_strips: Option<usize>,
    out: &mut Samples,
) {
    out.points.clear();
    out.strip.clear();
    if m <= 1 {
        out.points.push(fit.centroid());
        out.strip.push(0);
        out.n_strips = 1;
        return;
    }
    match fit {
        Fit::Point(p) => {
            out.points.resize(m, p.centroid);
            out.strip.extend(0..m);
            out.n_strips = m;
        }
        Fit::Line(l) => sample_line(l, m, scheme, pairs, out),
        Fit::Plane(p) => {
            *out = match scheme {
                Scheme::Strips => sample_plane_strips(p, m),
                Scheme::EqualArea => {
                    sample_plane_equal_area(p, m, n_strips.unwrap_or_else(|| strip_count(p, m)))
                }
            }
        }
    }
}

/// Samples of a line into `s` (cleared by the caller).
fn sample_line(l: &LineFit, m: usize, scheme: Scheme, pairs: usize, s: &mut Samples) {
    let pairs = pairs.max(1);
    let k = m / pairs; // positions along the line
    match scheme {
        Scheme::Strips => {
            let k = k.max(1);
            s.n_strips = k;
            for j in 0..k {
                let f = if k == 1 {
                    0.5
                } else {
                    j as f64 / (k - 1) as f64
                };
                let p = l.at_arc_fraction(f);
                for _ in 0..pairs {
                    s.points.push(p);
                    s.strip.push(j);
                }
            }
        }
        Scheme::EqualArea => {
            s.n_strips = m;
            // the parameter t of every sample first (independent lookups, kept in x), then the
            // points: l.at_arc_fraction of each fraction
            s.points.resize(m, P3::zeros());
            for (j, p) in s.points.iter_mut().enumerate() {
                p.x = l.t_at_arc_fraction((j as f64 + 0.5) / m as f64);
            }
            for p in s.points.iter_mut() {
                *p = l.eval(p.x);
            }
            s.strip.extend(0..m);
        }
    }
}

/// Extent [lo, hi] of the polygon along v on the chord u = const.
fn chord(poly: &[[f64; 2]], u: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let n = poly.len();
    for i in 0..n {
        let (p, q) = (poly[i], poly[(i + 1) % n]);
        let (a, b) = (p[0].min(q[0]), p[0].max(q[0]));
        if u < a || u > b {
            continue;
        }
        let v = if (q[0] - p[0]).abs() < 1e-300 {
            lo = lo.min(p[1].min(q[1]));
            hi = hi.max(p[1].max(q[1]));
            continue;
        } else {
            p[1] + (u - p[0]) / (q[0] - p[0]) * (q[1] - p[1])
        };
        lo = lo.min(v);
        hi = hi.max(v);
    }
    (lo, hi)
}

fn sample_plane_strips(p: &PlaneFit, m: usize) -> Samples {
    let k = (m / 2).max(1);
    let [u0, u1] = p.u_range;
    let mut s = Samples {
        points: Vec::with_capacity(2 * k),
        strip: Vec::with_capacity(2 * k),
        n_strips: k,
    };
    for j in 0..k {
        let u = u0 + (j as f64 + 0.5) * (u1 - u0) / k as f64;
        let (lo, hi) = chord(&p.polygon, u);
        for f in [0.25, 0.75] {
            s.points.push(p.to_3d([u, lo + f * (hi - lo)]));
            s.strip.push(j);
        }
    }
    s
}

fn area_of(poly: &[[f64; 2]]) -> f64 {
    polygon_area_centroid(poly).0.abs()
}

/// The coordinate c (along `axis`) such that the part of `poly` with coord <= c has `target` area.
fn split_at_area(poly: &[[f64; 2]], axis: usize, lo: f64, hi: f64, target: f64) -> f64 {
    let (mut a, mut b) = (lo, hi);
    for _ in 0..60 {
        let c = 0.5 * (a + b);
        if area_of(&clip_axis(poly, axis, c, true)) < target {
            a = c;
        } else {
            b = c;
        }
        if b - a <= 1e-15 * (hi - lo).abs().max(1e-300) {
            break;
        }
    }
    0.5 * (a + b)
}

/// Number of cells of each strip: `m` cells over `n_u` strips, spread evenly and
/// mirror-symmetrically (strip j and strip n_u - 1 - j get the same count), so that the cells of
/// a mirror-symmetric area do not depend on the sign of its long axis. Needs `n_u` odd or
/// `m % n_u` even (see [`symmetric_strip_count`]).
pub fn cells_per_strip(m: usize, n_u: usize) -> Vec<usize> {
    let (base, mut r) = (m / n_u, m % n_u);
    let mut c = vec![base; n_u];
    if r % 2 == 1 {
        debug_assert!(n_u % 2 == 1, "an odd remainder needs an odd strip count");
        c[n_u / 2] += 1;
        r -= 1;
    }
    let (half, pairs) = (n_u / 2, r / 2);
    for i in 0..half {
        if (i + 1) * pairs / half - i * pairs / half == 1 {
            c[i] += 1;
            c[n_u - 1 - i] += 1;
        }
    }
    c
}

/// The strip count nearest `n_u` for which [`cells_per_strip`] is mirror-symmetric.
pub fn symmetric_strip_count(m: usize, n_u: usize) -> usize {
    let n_u = n_u.clamp(1, m.max(1));
    if n_u % 2 == 0 && (m % n_u) % 2 == 1 {
        if n_u < m {
            n_u + 1
        } else {
            n_u - 1
        }
    } else {
        n_u
    }
}

/// Number of equal-area strips of a plane for m cells: about sqrt(m * long / short), so that
/// cells are roughly square.
pub fn strip_count(p: &PlaneFit, m: usize) -> usize {
    let (lu, lv) = (p.extents[0].max(1e-300), p.extents[1].max(1e-300));
    let n_u = ((m as f64 * lu / lv).sqrt().round() as usize).clamp(1, m.max(1));
    symmetric_strip_count(m, n_u)
}

fn sample_plane_equal_area(p: &PlaneFit, m: usize, n_u: usize) -> Samples {
    let poly = &p.polygon;
    let total = area_of(poly);
    let n_u = symmetric_strip_count(m, n_u);
    let counts = cells_per_strip(m, n_u);
    let mut s = Samples {
        points: Vec::with_capacity(m),
        strip: Vec::with_capacity(m),
        n_strips: n_u,
    };
    let [umin, umax] = p.u_range;
    let mut u_lo = umin;
    let mut done = 0usize;
    for (j, &c) in counts.iter().enumerate() {
        done += c;
        let u_hi = if j + 1 == n_u {
            umax
        } else {
            split_at_area(poly, 0, umin, umax, total * done as f64 / m as f64)
        };
        let strip = clip_axis(&clip_axis(poly, 0, u_lo, false), 0, u_hi, true);
        let a_strip = area_of(&strip);
        let (vmin, vmax) = strip
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| {
                (a.min(q[1]), b.max(q[1]))
            });
        let mut v_lo = vmin;
        for i in 0..c {
            let v_hi = if i + 1 == c {
                vmax
            } else {
                split_at_area(&strip, 1, vmin, vmax, a_strip * (i + 1) as f64 / c as f64)
            };
            let cell = clip_axis(&clip_axis(&strip, 1, v_lo, false), 1, v_hi, true);
            let (_, cen) = polygon_area_centroid(&cell);
            s.points.push(p.to_3d(cen));
            s.strip.push(j);
            v_lo = v_hi;
        }
        u_lo = u_hi;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretise::fit::{fit_plane, FitOptions};

    fn rect() -> PlaneFit {
        let mut pts = Vec::new();
        for i in 0..=4 {
            for j in 0..=2 {
                pts.push(P3::new(0.02 * i as f64, 0.01 * j as f64, 0.0));
            }
        }
        fit_plane(&pts, false, &FitOptions::default()).unwrap()
    }

    #[test]
    fn equal_area_cells_on_a_rectangle_are_a_regular_grid() {
        let p = rect(); // 80 mm x 20 mm
        let s = sample_plane_equal_area(&p, 8, strip_count(&p, 8));
        assert_eq!(s.points.len(), 8);
        let mean = s.points.iter().fold(P3::zeros(), |a, q| a + q) / 8.0;
        assert!((mean - P3::new(0.04, 0.01, 0.0)).norm() < 1e-9);
        let s = sample_plane_equal_area(&p, 16, strip_count(&p, 16)); // 8 strips of 2 cells
        let mut xs: Vec<f64> = s.points.iter().map(|q| q.x).collect();
        xs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert!((xs[0] - 0.005).abs() < 1e-9, "{xs:?}");
        let mut ys: Vec<f64> = s.points.iter().map(|q| q.y).collect();
        ys.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert!(
            (ys[0] - 0.005).abs() < 1e-9 && (ys[15] - 0.015).abs() < 1e-9,
            "{ys:?}"
        );
    }

    #[test]
    fn strips_place_two_points_per_strip_at_the_chord_quarters() {
        let p = rect();
        let s = sample_plane_strips(&p, 4);
        assert_eq!(s.points.len(), 4);
        let mut pts: Vec<(f64, f64)> = s.points.iter().map(|q| (q.x, q.y)).collect();
        pts.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let want = [(0.02, 0.005), (0.02, 0.015), (0.06, 0.005), (0.06, 0.015)];
        for (g, w) in pts.iter().zip(want) {
            assert!(
                (g.0 - w.0).abs() < 1e-9 && (g.1 - w.1).abs() < 1e-9,
                "{pts:?}"
            );
        }
    }

    #[test]
    fn cells_per_strip_sums_to_m() {
        for m in 1..80 {
            for n_u in 1..=m {
                let n_u = symmetric_strip_count(m, n_u);
                let c = cells_per_strip(m, n_u);
                assert_eq!(c.iter().sum::<usize>(), m);
                assert!(c.iter().all(|&k| k >= 1));
                let rev: Vec<usize> = c.iter().rev().copied().collect();
                assert_eq!(c, rev, "m {m} n_u {n_u}");
                assert!(c.iter().max().unwrap() - c.iter().min().unwrap() <= 1);
            }
        }
    }
}
