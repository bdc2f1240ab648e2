//! The OpenSim wrap objects of `multibody::wrap` against OpenSim 4.6 itself: fixtures recorded
//! by `tests/data/make_wrap_fixtures.py` (2-point paths over a WrapCylinder / WrapSphere in
//! every quadrant, fresh state and reset previous wrap per sample).
//!
//! For each sample the segment p1 -> p2 is wrapped with [`wrap_line`] and OpenSim's
//! `GeometryPath::applyWrapObjects` choice is applied to the outcome (a `MandatoryWrap` is
//! taken; a `Wrapped` one only if its length change is below +infinity, so not NaN); then the
//! wrapped / straight outcome, the tangent points, the wrap length, the total length and the
//! surface points must match OpenSim's.

use musdisc_core::geom::P3;
use musdisc_core::multibody::wrap::{
    cylinder, wrap_line, Action, Method, Quadrant, Surface, WrapObject, WrapResult,
};
use serde::Deserialize;

/// Tolerance on points and lengths (m). The fixtures hold 10 significant digits of values
/// below 1 m (5e-11 m at most), and both implementations follow the same operations.
const TOL: f64 = 1e-9;

#[derive(Deserialize)]
struct Fixture {
    opensim: String,
    scenarios: Vec<Scenario>,
}

#[derive(Deserialize)]
struct Scenario {
    quadrant: String,
    single_wrap: bool,
    #[serde(default)]
    visualization: bool,
    radius: f64,
    #[serde(default)]
    length: f64,
    samples: Vec<Sample>,
}

#[derive(Deserialize)]
struct Sample {
    p1: [f64; 3],
    p2: [f64; 3],
    length: f64,
    wrapped: bool,
    r1: Option<[f64; 3]>,
    r2: Option<[f64; 3]>,
    wrap_length: Option<f64>,
    n_pts: Option<usize>,
    pt1: Option<[f64; 3]>,
    pt_last: Option<[f64; 3]>,
}

fn quadrant(name: &str) -> Quadrant {
    Quadrant::parse(name).unwrap_or_else(|| panic!("quadrant {name}"))
}

fn p3(a: &[f64; 3]) -> P3 {
    P3::new(a[0], a[1], a[2])
}

/// The coverage of a fixture and the largest differences found.
#[derive(Default, Debug)]
struct MaxDiff {
    samples: usize,
    /// wrapped in OpenSim's path
    wrapped: usize,
    /// outcomes of `wrap_line`
    inside: usize,
    mandatory: usize,
    /// `Wrapped` but rejected by GeometryPath (a NaN length change)
    rejected: usize,
    /// wrapped over more than half the circumference (cylinder) or with OpenSim's negative
    /// far-side length (sphere)
    long_or_far: usize,
    tangent: f64,
    wrap_length: f64,
    length: f64,
    surface: f64,
}

fn check(file: &str, surface: impl Fn(&Scenario) -> Surface) -> MaxDiff {
    let path = format!("{}/tests/data/{file}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    let fx: Fixture = serde_json::from_str(&text).unwrap();
    assert_eq!(fx.opensim, "4.6");
    let mut max = MaxDiff::default();
    let mut failures = Vec::new();
    for (k, sc) in fx.scenarios.iter().enumerate() {
        let object = WrapObject {
            surface: surface(sc),
            quadrant: quadrant(&sc.quadrant),
        };
        for (i, s) in sc.samples.iter().enumerate() {
            let (p1, p2) = (p3(&s.p1), p3(&s.p2));
            let previous = WrapResult::reset();
            let (action, res, _) = match object.surface {
                // the cylinder's surface points depend on the model's display hints
                Surface::Cylinder { radius, length } => cylinder::wrap_line_with_visualization(
                    radius,
                    length,
                    object.quadrant,
                    &p1,
                    &p2,
                    &previous,
                    sc.single_wrap,
                    sc.visualization,
                ),
                _ => wrap_line(&object, Method::Hybrid, &p1, &p2, &previous, sc.single_wrap),
            };
            let straight = (p2 - p1).norm();
            let total = (res.r1 - p1).norm() + res.wrap_path_length + (p2 - res.r2).norm();
            let taken = !res.wrap_pts.is_empty()
                && match action {
                    Action::MandatoryWrap => true,
                    Action::Wrapped => total - straight < f64::INFINITY,
                    Action::NoWrap | Action::InsideRadius => false,
                };
            let id = format!(
                "{file} scenario {k} ({}) sample {i} {action:?}",
                sc.quadrant
            );
            max.samples += 1;
            match action {
                Action::InsideRadius => max.inside += 1,
                Action::MandatoryWrap => max.mandatory += 1,
                Action::Wrapped if !taken => max.rejected += 1,
                _ => {}
            }
            if taken != s.wrapped {
                failures.push(format!("{id}: wrapped {taken}, OpenSim {}", s.wrapped));
                continue;
            }
            if !taken {
                let e = (straight - s.length).abs();
                max.length = max.length.max(e);
                if e > TOL {
                    failures.push(format!("{id}: straight length off by {e:e}"));
                }
                continue;
            }
            max.wrapped += 1;
            let long = match object.surface {
                Surface::Cylinder { radius, .. } => {
                    let rise = res.r2.z - res.r1.z;
                    res.wrap_path_length.powi(2) - rise * rise
                        > (std::f64::consts::PI * radius).powi(2)
                }
                _ => res.wrap_path_length < 0.0,
            };
            max.long_or_far += usize::from(long);
            let e_t = (res.r1 - p3(&s.r1.unwrap()))
                .norm()
                .max((res.r2 - p3(&s.r2.unwrap())).norm());
            let e_w = (res.wrap_path_length - s.wrap_length.unwrap()).abs();
            let e_l = (total - s.length).abs();
            let n = s.n_pts.unwrap();
            let e_s = if n == res.wrap_pts.len() {
                let second = res.wrap_pts[1.min(n - 1)];
                (second - p3(&s.pt1.unwrap()))
                    .norm()
                    .max((res.wrap_pts[n - 1] - p3(&s.pt_last.unwrap())).norm())
            } else {
                failures.push(format!(
                    "{id}: {} surface points, OpenSim {n}",
                    res.wrap_pts.len()
                ));
                0.0
            };
            max.tangent = max.tangent.max(e_t);
            max.wrap_length = max.wrap_length.max(e_w);
            max.length = max.length.max(e_l);
            max.surface = max.surface.max(e_s);
            if e_t > TOL || e_w > TOL || e_l > TOL || e_s > TOL {
                failures.push(format!(
                    "{id}: tangent {e_t:e}, wrap length {e_w:e}, length {e_l:e}, surface {e_s:e}"
                ));
            }
        }
    }
    eprintln!("{file}: {max:?}");
    assert!(
        failures.is_empty(),
        "{} of {} samples differ from OpenSim:\n{}",
        failures.len(),
        max.samples,
        failures.join("\n")
    );
    max
}

#[test]
fn cylinder_matches_opensim() {
    let max = check("wrap_cylinder.json", |sc| Surface::Cylinder {
        radius: sc.radius,
        length: sc.length,
    });
    assert!(max.samples >= 300 && max.wrapped >= 150, "{max:?}");
    assert!(
        max.inside >= 10 && max.mandatory >= 50 && max.long_or_far >= 10,
        "{max:?}"
    );
}

#[test]
fn sphere_matches_opensim() {
    let max = check("wrap_sphere.json", |sc| Surface::Sphere {
        radius: sc.radius,
    });
    assert!(max.samples >= 300 && max.wrapped >= 100, "{max:?}");
    // the through-centre cases are the rejected ones
    assert!(
        max.inside >= 10 && max.mandatory >= 20 && max.rejected >= 5,
        "{max:?}"
    );
    assert!(max.long_or_far >= 5, "{max:?}");
}
