//! The Rust WrapEllipsoid and WrapTorus against OpenSim 4.6: the fixtures of
//! `tests/data/make_wrap_fixtures_ellipsoid_torus.py` (one PathWrap over the object, a fresh
//! previous wrap for each placement) give, per placement of the end points in the wrap object's
//! frame, whether OpenSim wrapped, its path length and its tangent points.

use musdisc_core::geom::P3;
use musdisc_core::multibody::wrap::{
    wrap_line, Action, Method, Quadrant, Surface, WrapObject, WrapResult,
};
use serde_json::Value;

/// The tolerance on tangent points and lengths (m). OpenSim iterates for these objects (tangent
/// points to a sum of squared residuals of 1e-8 in normalised units; the torus's closest circle
/// point by MINPACK to 1e-4), and the Rust port keeps those iterations, so it agrees far below
/// their tolerances: about 1e-10 m, the fixtures' 10 significant digits.
const TOL: f64 = 1e-8;

fn load(name: &str) -> Value {
    let path = format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap()
}

/// A number of the fixture (null for OpenSim's NaN).
fn num(v: &Value) -> f64 {
    if v.is_null() {
        f64::NAN
    } else {
        v.as_f64().unwrap()
    }
}

fn p3(v: &Value) -> P3 {
    let a = v.as_array().unwrap();
    P3::new(num(&a[0]), num(&a[1]), num(&a[2]))
}

/// |a - b|, 0 when both are NaN (OpenSim's NaN reproduced).
fn diff(a: f64, b: f64) -> f64 {
    if a.is_nan() && b.is_nan() {
        0.0
    } else {
        (a - b).abs()
    }
}

/// |a - b| of two points, 0 when both have NaN coordinates at the same places.
fn pdiff(a: &P3, b: &P3) -> f64 {
    (0..3)
        .map(|i| diff(a[i], b[i]))
        .fold(0.0, |m, d| m.hypot(d))
}

fn quadrant(name: &str) -> Quadrant {
    Quadrant::parse(name).unwrap_or_else(|| panic!("quadrant {name}"))
}

fn method(name: &str) -> Method {
    Method::parse(name).unwrap_or_else(|| panic!("method {name}"))
}

/// Whether OpenSim's GeometryPath would insert the wrap points of this result.
fn inserts_wrap_points(action: Action, res: &WrapResult, flag: bool) -> bool {
    flag && matches!(action, Action::Wrapped | Action::MandatoryWrap) && !res.wrap_pts.is_empty()
}

/// The largest differences from OpenSim over a fixture.
#[derive(Default, Debug)]
struct Worst {
    cases: usize,
    wrapped: usize,
    length: f64,
    tangent: f64,
    wrap_length: f64,
    failures: Vec<String>,
}

impl Worst {
    /// Compares one case; `inside` lists the outcomes allowed for an end point inside the object.
    fn compare(
        &mut self,
        label: &str,
        case: &Value,
        (p1, p2): (&P3, &P3),
        got: (Action, WrapResult, bool),
        inside: &[(Action, bool)],
    ) {
        let (action, res, flag) = got;
        self.cases += 1;
        let wrapped = case["wrapped"].as_bool().unwrap();
        let length = num(&case["length"]);
        let ours = inserts_wrap_points(action, &res, flag);
        if ours != wrapped {
            self.failures.push(format!(
                "{label}: OpenSim wrapped = {wrapped}, ours {action:?} ({} points)",
                res.wrap_pts.len()
            ));
            return;
        }
        if !wrapped {
            // the fixture's straight length
            assert!(
                ((p1 - p2).norm() - length).abs() < 1e-9,
                "{label}: straight length"
            );
            if case["kind"] == "inside" {
                assert!(
                    inside.contains(&(action, flag)),
                    "{label}: {action:?}, {flag}"
                );
            }
            return;
        }
        self.wrapped += 1;
        let total = (p1 - res.r1).norm() + res.wrap_path_length + (res.r2 - p2).norm();
        let dl = diff(total, length);
        let dt = pdiff(&res.r1, &p3(&case["r1"])).max(pdiff(&res.r2, &p3(&case["r2"])));
        let dw = diff(res.wrap_path_length, num(&case["wrap_length"]));
        self.length = self.length.max(dl);
        self.tangent = self.tangent.max(dt);
        self.wrap_length = self.wrap_length.max(dw);
        if !(dl <= TOL && dt <= TOL) {
            self.failures.push(format!(
                "{label}: length {total} vs {length} ({dl:.2e}), tangent points off by {dt:.2e}; \
                 ours r1 {:?} r2 {:?}, OpenSim r1 {} r2 {}",
                res.r1.as_slice(),
                res.r2.as_slice(),
                case["r1"],
                case["r2"]
            ));
        }
    }

    fn check(self, name: &str) {
        eprintln!(
            "{name}: {} cases, {} wrapped; max |length - OpenSim| = {:.2e} m, max tangent point \
             distance = {:.2e} m, max |wrap_path_length - OpenSim| = {:.2e} m",
            self.cases, self.wrapped, self.length, self.tangent, self.wrap_length
        );
        assert!(
            self.failures.is_empty(),
            "{name}: {} of {} cases differ from OpenSim:\n{}",
            self.failures.len(),
            self.cases,
            self.failures.join("\n")
        );
        assert!(self.wrapped > self.cases / 5 && self.wrapped < self.cases);
    }
}

#[test]
fn ellipsoid_matches_opensim() {
    let data = load("wrap_ellipsoid.json");
    let mut worst = Worst::default();
    for (k, obj) in data["objects"].as_array().unwrap().iter().enumerate() {
        let d = p3(&obj["dimensions"]);
        let q = quadrant(obj["quadrant"].as_str().unwrap());
        let m = method(obj["method"].as_str().unwrap());
        for (i, case) in obj["cases"].as_array().unwrap().iter().enumerate() {
            let (p1, p2) = (p3(&case["p1"]), p3(&case["p2"]));
            let object = WrapObject {
                surface: Surface::Ellipsoid {
                    dimensions: [d.x, d.y, d.z],
                },
                quadrant: q,
            };
            // the fixtures' paths have this one wrap object (OpenSim's singleWrap)
            let got = wrap_line(&object, m, &p1, &p2, &WrapResult::reset(), true);
            let label = format!("object {k} ({q:?}, {m:?}) case {i} ({})", case["kind"]);
            worst.compare(
                &label,
                case,
                (&p1, &p2),
                got,
                &[(Action::InsideRadius, false)],
            );
        }
    }
    worst.check("WrapEllipsoid");
}

#[test]
fn torus_matches_opensim() {
    let data = load("wrap_torus.json");
    let mut worst = Worst::default();
    for (k, obj) in data["objects"].as_array().unwrap().iter().enumerate() {
        let r_in = obj["inner_radius"].as_f64().unwrap();
        let r_out = obj["outer_radius"].as_f64().unwrap();
        let q = quadrant(obj["quadrant"].as_str().unwrap());
        for (i, case) in obj["cases"].as_array().unwrap().iter().enumerate() {
            let (p1, p2) = (p3(&case["p1"]), p3(&case["p2"]));
            let object = WrapObject {
                surface: Surface::Torus {
                    inner_radius: r_in,
                    outer_radius: r_out,
                },
                quadrant: q,
            };
            // one wrap object: OpenSim's singleWrap, which skips the tangent-point adjustment of
            // the torus's cylinder (with it, tangent points would move by up to 1 cm here)
            let got = wrap_line(
                &object,
                Method::Hybrid,
                &p1,
                &p2,
                &WrapResult::reset(),
                true,
            );
            let label = format!("object {k} ({q:?}) case {i} ({})", case["kind"]);
            // the torus reports its cylinder's inside as a wrap without surface points (or no
            // wrap, when a constrained quadrant finds no candidate)
            let inside = [(Action::Wrapped, false), (Action::NoWrap, true)];
            worst.compare(&label, case, (&p1, &p2), got, &inside);
        }
    }
    worst.check("WrapTorus");
}
