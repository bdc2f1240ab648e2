//! A muscle over a wrapping cylinder through the public model API: the path is never shorter
//! than the straight line, wraps for some poses and not others, and its moment arm is -dL/dq.

use musdisc_core::multibody::{kinematics::lengths_and_moment_arms, Model};

const MODEL: &str = r#"{
  "name": "wrap", "gravity": [0, -9.81, 0], "wrapping": "geodesic",
  "bodies": [{"name": "ground", "mass": 0, "com": [0,0,0], "inertia": [0,0,0,0,0,0]},
             {"name": "link", "mass": 1, "com": [0,-0.2,0], "inertia": [0.01,0.01,0.01,0,0,0]}],
  "coordinates": [{"name": "q", "joint": 0, "default": 0, "range": [-1.5, 1.5], "locked": false,
                   "clamped": true, "motion_type": "rotational"}],
  "joints": [{"name": "pin", "type": "CustomJoint", "parent": 0, "child": 1,
              "parent_offset": {"translation": [0,0,0], "orientation": [0,0,0]},
              "child_offset": {"translation": [0,0,0], "orientation": [0,0,0]},
              "axes": [{"kind": "rotation", "axis": [0,0,1], "coordinates": [0],
                        "function": {"type": "Linear", "slope": 1.0, "intercept": 0.0}}]}],
  "muscles": [{"name": "m", "max_isometric_force": 100,
               "points": [{"type": "fixed", "body": 0, "location": [0.004, 0.16, 0.01]},
                          {"type": "fixed", "body": 1, "location": [0.01, -0.12, -0.02]}],
               "wraps": [{"name": "cyl", "body": 0, "radius": 0.03,
                          "offset": {"translation": [0, 0.05, 0], "orientation": [0.4, 0, 0]}}]}]
}"#;

#[test]
fn wrapped_moment_arm_is_minus_dl_dq() {
    let model = Model::from_json(MODEL).unwrap();
    let qs: Vec<f64> = (0..41).map(|k| -1.2 + 0.06 * k as f64).collect();
    let (l, r) = lengths_and_moment_arms(&model, &qs).unwrap();
    let h = 1e-6;
    let plus: Vec<f64> = qs.iter().map(|q| q + h).collect();
    let minus: Vec<f64> = qs.iter().map(|q| q - h).collect();
    let (lp, _) = lengths_and_moment_arms(&model, &plus).unwrap();
    let (lm, _) = lengths_and_moment_arms(&model, &minus).unwrap();
    let mut wrapped = 0;
    for (k, q) in qs.iter().enumerate() {
        let fd = -(lp[k] - lm[k]) / (2.0 * h);
        assert!((r[k] - fd).abs() < 1e-7, "q = {q}: {} vs {fd}", r[k]);
        // the straight length: origin to the insertion rotated by q about z
        let (c, s) = (q.cos(), q.sin());
        let ins = [0.01 * c + 0.12 * s, 0.01 * s - 0.12 * c, -0.02];
        let d = [ins[0] - 0.004, ins[1] - 0.16, ins[2] - 0.01];
        let straight = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        assert!(l[k] >= straight - 1e-12);
        if l[k] > straight + 1e-6 {
            wrapped += 1;
        }
    }
    assert!(
        wrapped > 0 && wrapped < qs.len(),
        "wrapped at {wrapped} of {} poses",
        qs.len()
    );
}

#[test]
fn a_wrap_with_no_radius_is_refused() {
    let bad = MODEL.replace("\"radius\": 0.03", "\"radius\": 0.0");
    let e = Model::from_json(&bad).unwrap_err().to_string();
    assert!(e.contains("radius"), "{e}");
}
