//! Kinematics of a [`Model`]: forward kinematics of its tree of bodies, muscle path lengths and
//! moment arms r = -dL/dq from the analytic path Jacobian, batched over poses.
//!
//! Moment arms are generalised forces of a unit tension: each coordinate's motion at its joint
//! is a twist in ground (omega, v) (every point p below the joint moves at omega x p + v per unit
//! of the coordinate), so the moment arm about a coordinate is the sum over the path bodies below
//! its joint of omega . M + v . F, with (M, F) the unit tension's wrench on that body (the
//! tension's directions at its points and their moments about the origin of ground). The
//! wrenches are formed once per muscle and pose, the twists once per pose; the structure of
//! which twist moves which path bodies is precomputed in the model ([`super::model`]).
//!
//! Every joint's transform is
//! `X_GB = X_G,parent * X_parent_offset * X_FM(q) * X_child_offset^-1`, with
//! `X_FM = [R1 R2 R3, t]`: rotations about the rotation axes by f_i(q) applied in sequence
//! (body-fixed), and the translation t = sum_j f_j(q) a_j along the translation axes, expressed in
//! the parent (F) frame. Path points: fixed, conditional (active while their coordinate is within
//! its range, widened by 1e-5 as OpenSim does) and moving (location components are functions of
//! their coordinates clamped to the coordinates' ranges, as OpenSim evaluates them).
use super::functions::Function;
use super::model::{Coupler, FixedAxis, Joint, Model, Point, PointKind, Wrap, Wrapping};
use super::wrap::{self, Action, WrapResult};
use crate::error::{Error, KinematicsError};
use crate::geom::{homogeneous, rigid_inverse, P3};
use nalgebra::{Matrix3, Matrix4, Rotation3, Unit, Vector3};
use rayon::prelude::*;

/// Tolerance of OpenSim's ConditionalPathPoint range test.
const CONDITIONAL_TOL: f64 = 1e-5;

/// Per-thread scratch space.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    pub(crate) xg: Vec<Matrix4<f64>>,
    /// ground twist (omega, v) of each joint coordinate ([`Model`]'s twist indices): the
    /// derivative of a point p fixed below the joint is omega x p + v
    pub(crate) twists: Vec<(P3, P3)>,
    /// the slope d dependent / d independent of each coupler at the pose
    slopes: Vec<f64>,
    pts: Vec<P3>,
    /// body of each active point (tangent points of wraps included)
    bodies: Vec<usize>,
    /// for each active point, its index among the path's points, or `NOT_A_PATH_POINT` for a
    /// wrap's tangent point
    orig: Vec<usize>,
    /// for each of the path's points that moves with coordinates (a moving point inside its
    /// coordinates' ranges): (coordinate, derivative of its location in ground) per component
    dloc: Vec<[Option<(usize, P3)>; 3]>,
    /// for each active point, the index of the path's wrap it is a tangent point of, or `NO_WRAP`
    wrap_of: Vec<usize>,
    /// length over the surface of each wrap of the path (m), for its inserted tangent points
    wrap_len: Vec<f64>,
    /// the position of each active point in ground as OpenSim's length and force directions see
    /// it: a wrap's tangent point at the place it had when first looked at during this pose's path
    /// computation (OpenSim caches a point's location in ground once per realisation, and moves
    /// tangent points without refreshing that cache); the other points where they are. Empty
    /// when the path has no wraps (then `pts`).
    seen: Vec<P3>,
    /// first-seen positions of each wrap's two tangent points during this pose's computation
    seen_tangent: Vec<[Option<P3>; 2]>,
    /// path length beyond the sum of the point-to-point distances (arcs minus chords)
    extra: f64,
    /// OpenSim's wrap order, each PathWrap's previous result and each pass's actions
    order: Vec<usize>,
    previous: Vec<WrapResult>,
    results: Vec<Action>,
    /// the unit tension's moment and force on each path body (by body slot)
    wm: Vec<P3>,
    wf: Vec<P3>,
    /// moment arms about the spanned coordinates of one muscle
    arms: Vec<f64>,
    /// the pose with the couplers applied
    pub(crate) q: Vec<f64>,
}

/// `x` applied to the point `p` (x a rigid transform).
#[inline]
fn apply(x: &Matrix4<f64>, p: &P3) -> P3 {
    Vector3::new(
        x[(0, 0)] * p.x + x[(0, 1)] * p.y + x[(0, 2)] * p.z + x[(0, 3)],
        x[(1, 0)] * p.x + x[(1, 1)] * p.y + x[(1, 2)] * p.z + x[(1, 3)],
        x[(2, 0)] * p.x + x[(2, 1)] * p.y + x[(2, 2)] * p.z + x[(2, 3)],
    )
}

/// `r` times the rotation by `angle` about coordinate axis `k` (x, y or z), in place: only the
/// two columns it turns, c col_i + s col_j and -s col_i + c col_j, the same sums as the full
/// product with the rotation matrix (whose other terms are exact zeros).
#[inline]
pub(crate) fn rotate_principal(r: &mut Matrix3<f64>, k: usize, angle: f64) {
    let (s, c) = angle.sin_cos();
    let (i, j) = match k {
        0 => (1, 2),
        1 => (2, 0),
        _ => (0, 1),
    };
    let (ci, cj) = (r.column(i).into_owned(), r.column(j).into_owned());
    if k == 1 {
        // about y the rotation's first column is (c, 0, -s) and its third (s, 0, c): col_0 is
        // c col_0 - s col_2 and col_2 is s col_0 + c col_2, with the terms in that order
        r.set_column(j, &(cj * c + ci * -s));
        r.set_column(i, &(cj * s + ci * c));
    } else {
        r.set_column(i, &(ci * c + cj * s));
        r.set_column(j, &(ci * -s + cj * c));
    }
}

const NOT_A_PATH_POINT: usize = usize::MAX;
const NO_WRAP: usize = usize::MAX;
/// OpenSim's GeometryPath stops iterating over several wrap objects when the length changes by
/// less than this (m)
const WRAP_LENGTH_TOLERANCE: f64 = 0.0005;

impl Model {
    /// Joint transform X_FM as rotation and translation (the rotation `None` when the joint does
    /// not rotate) and the twist (omega_F, v_F) of each of its coordinates in the F frame
    /// (`twists`, zero on entry, in the order of `j.coords`: d X_FM / dq X_FM^-1 =
    /// [omega_F x, v_F]).
    /// Axes of constant functions use their precomputed rotation or translation (a zero one is
    /// exactly the identity and is skipped).
    fn joint_transform(
        &self,
        j: &Joint,
        q: &[f64],
        twists: &mut [(P3, P3)],
    ) -> (Option<Matrix3<f64>>, P3) {
        let mut t = P3::zeros();
        // omega_F of a coordinate: sum over its rotation axes k of dv_k (R_1 ... R_k-1) a_k;
        // v_F = dt/dq - omega_F x t
        let mut r: Option<Matrix3<f64>> = None;
        let turn = |r: &mut Option<Matrix3<f64>>, m: &Matrix3<f64>| {
            *r = Some(match r {
                Some(r) => *r * m,
                None => *m,
            })
        };
        for a in &j.axes {
            match &a.fixed {
                FixedAxis::Nothing => continue,
                FixedAxis::Rotation(m) => {
                    turn(&mut r, m);
                    continue;
                }
                FixedAxis::Translation(d) => {
                    t += d;
                    continue;
                }
                FixedAxis::Varies => {}
            }
            let x = a.coord.map(|c| q[c]).unwrap_or(0.0);
            let (v, dv) = if a.identity { (x, 1.0) } else { a.f.eval(x) };
            if a.rotation {
                if a.slot != usize::MAX {
                    let ra = match &r {
                        Some(r) => r * a.axis,
                        None => a.axis,
                    };
                    twists[a.slot].0 += ra * dv;
                }
                match (a.principal, &mut r) {
                    (Some(k), Some(rm)) => rotate_principal(rm, k, v),
                    _ => turn(
                        &mut r,
                        Rotation3::from_axis_angle(&Unit::new_unchecked(a.axis), v).matrix(),
                    ),
                }
            } else {
                t += a.axis * v;
                if a.slot != usize::MAX {
                    twists[a.slot].1 += a.axis * dv;
                }
            }
        }
        for (w, v) in twists.iter_mut() {
            *v -= w.cross(&t);
        }
        (r, t)
    }

    /// Forward kinematics into the workspace: body transforms, the coordinates' twists in ground
    /// and the coupler slopes (paths, moment arms and the dynamics' Jacobians need no more).
    /// Transforms compose as rotation and translation: X_G,F = X_G,parent X_parent_offset, then
    /// X_G,child = X_G,F X_FM X_child_offset^-1.
    pub(crate) fn forward_positions(&self, q: &[f64], ws: &mut Workspace) {
        let nb = self.n_bodies();
        ws.q.clear();
        ws.q.extend_from_slice(q);
        self.couple(&mut ws.q);
        ws.slopes.clear();
        for c in &self.couplers {
            ws.slopes.push(c.scale * c.f.eval(ws.q[c.independent]).1);
        }
        let q = std::mem::take(&mut ws.q);
        ws.xg.clear();
        ws.xg.resize(nb, Matrix4::identity());
        ws.twists.clear();
        ws.twists.resize(self.n_twists, (P3::zeros(), P3::zeros()));
        for j in &self.joints {
            let twists = &mut ws.twists[j.twist0..j.twist0 + j.coords.len()];
            let (rf, tf) = self.joint_transform(j, &q, twists);
            let xp = &ws.xg[j.parent];
            let rp: Matrix3<f64> = xp.fixed_view::<3, 3>(0, 0).into_owned();
            let tp = P3::new(xp[(0, 3)], xp[(1, 3)], xp[(2, 3)]);
            // head = X_G,F
            let rh = rp * j.po_r;
            let th = rp * j.po_t + tp;
            let (rm, tm) = match rf {
                Some(rf) => (rh * rf, rh * tf + th),
                None => (rh, rh * tf + th),
            };
            let (rc, tc) = if j.co_identity {
                (rm, tm)
            } else {
                (rm * j.co_r, rm * j.co_t + tm)
            };
            ws.xg[j.child] = homogeneous(&rc, &tc);
            // the coordinates' twists in ground: conjugated by head = X_G,F
            for (w, v) in ws.twists[j.twist0..j.twist0 + j.coords.len()].iter_mut() {
                let wg = rh * *w;
                (*w, *v) = (wg, rh * *v + th.cross(&wg));
            }
        }
        ws.q = q;
    }

    /// Transforms of every body in ground for pose q: nb 4x4 matrices.
    pub fn body_transforms(&self, q: &[f64], ws: &mut Workspace) -> Vec<Matrix4<f64>> {
        self.forward_positions(q, ws);
        ws.xg.clone()
    }

    /// Active path points of muscle m in ground with their bodies, wrapped over the path's wrap
    /// objects, and the location derivatives of its moving points; forward kinematics already in
    /// the workspace.
    fn path_points(&self, m: usize, ws: &mut Workspace) {
        let path = &self.paths[m];
        ws.pts.clear();
        ws.bodies.clear();
        ws.orig.clear();
        ws.wrap_of.clear();
        ws.seen.clear();
        ws.extra = 0.0;
        // which path point each point is and which wrap it belongs to: for wraps and moving points
        let meta = path.has_moving || !path.wraps.is_empty();
        if path.has_moving {
            ws.dloc.clear();
            ws.dloc.resize(path.points.len(), [None, None, None]);
        }
        for (index, p) in path.points.iter().enumerate() {
            let Some((here, dirs)) = self.active_point(p, ws) else {
                continue;
            };
            if matches!(p.kind, PointKind::Moving { .. }) {
                ws.dloc[index] = dirs;
            }
            ws.pts.push(here);
            ws.bodies.push(p.body);
            if meta {
                ws.orig.push(index);
                ws.wrap_of.push(NO_WRAP);
            }
        }
        match self.wrapping {
            Wrapping::OpenSim if !path.wraps.is_empty() => self.apply_wraps(m, ws),
            Wrapping::OpenSim => {}
            Wrapping::Geodesic => {
                for w in &path.wraps {
                    self.apply_geodesic(w, ws);
                }
            }
        }
    }

    /// Inserts the tangent points r1, r2 (in the wrap body's frame) of wrap `k` of the path
    /// before point `at`, as points fixed to the wrap's body, with `length` over the surface.
    fn insert_tangent_points(
        &self,
        w: &Wrap,
        k: usize,
        at: usize,
        r: [P3; 2],
        length: f64,
        ws: &mut Workspace,
    ) {
        let xb = &ws.xg[w.body];
        let (g1, g2) = (apply(xb, &r[0]), apply(xb, &r[1]));
        ws.pts.splice(at..at, [g1, g2]);
        ws.bodies.splice(at..at, [w.body, w.body]);
        ws.orig.splice(at..at, [NOT_A_PATH_POINT, NOT_A_PATH_POINT]);
        ws.wrap_of.splice(at..at, [k, k]);
        ws.wrap_len[k] = length;
    }

    /// Removes the tangent points of wrap `k` from the current path, if it has them.
    fn remove_tangent_points(&self, k: usize, ws: &mut Workspace) {
        if let Some(at) = ws.wrap_of.iter().position(|&w| w == k) {
            ws.pts.drain(at..at + 2);
            ws.bodies.drain(at..at + 2);
            ws.orig.drain(at..at + 2);
            ws.wrap_of.drain(at..at + 2);
        }
    }

    /// The position in ground of current path point `i` as OpenSim sees it (see
    /// `Workspace::seen`): a tangent point's first-seen position during this computation.
    fn seen_point(&self, i: usize, ws: &mut Workspace) -> P3 {
        let k = ws.wrap_of[i];
        if k == NO_WRAP {
            return ws.pts[i];
        }
        let slot = usize::from(i > 0 && ws.wrap_of[i - 1] == k);
        *ws.seen_tangent[k][slot].get_or_insert(ws.pts[i])
    }

    /// Length of the current path: the distances between consecutive points (as OpenSim sees
    /// them), except between the two tangent points of a wrap, where the length over the surface
    /// counts (OpenSim's `calcLengthAfterPathComputation`).
    fn current_length(&self, m: usize, ws: &mut Workspace) -> f64 {
        let wraps = &self.paths[m].wraps;
        let mut len = 0.0;
        let mut prev = self.seen_point(0, ws);
        for k in 1..ws.pts.len() {
            let here = self.seen_point(k, ws);
            let (a, b) = (ws.wrap_of[k - 1], ws.wrap_of[k]);
            if a != NO_WRAP && b != NO_WRAP && wraps[a].object_id == wraps[b].object_id {
                if a == b {
                    len += ws.wrap_len[b];
                }
            } else {
                len += (here - prev).norm();
            }
            prev = here;
        }
        len
    }

    /// OpenSim 4.6's `GeometryPath::applyWrapObjects`: each wrap of the path in turn (up to 8
    /// passes over several wraps, until the length changes by less than 0.5 mm) wraps the segment
    /// of its range that intersects it (a mandatory wrap) or else the one whose length grows
    /// least; its tangent points are inserted as points fixed to its body. Each pose starts from
    /// no previous wrap, so results do not depend on the order poses are evaluated in.
    fn apply_wraps(&self, m: usize, ws: &mut Workspace) {
        let wraps = &self.paths[m].wraps;
        let n = wraps.len();
        if n == 0 {
            return;
        }
        ws.wrap_len.clear();
        ws.wrap_len.resize(n, 0.0);
        ws.seen_tangent.clear();
        ws.seen_tangent.resize(n, [None, None]);
        let mut order = std::mem::take(&mut ws.order);
        order.clear();
        order.extend(0..n);
        let mut previous = std::mem::take(&mut ws.previous);
        previous.clear();
        previous.resize(n, WrapResult::reset());
        let mut results = std::mem::take(&mut ws.results);
        results.clear();
        results.resize(n, Action::NoWrap);
        self.wrap_passes(m, ws, &mut order, &mut previous, &mut results);
        ws.order = order;
        ws.previous = previous;
        ws.results = results;
    }

    /// The passes of [`Model::apply_wraps`] over the path's wraps, in `order`.
    fn wrap_passes(
        &self,
        m: usize,
        ws: &mut Workspace,
        order: &mut [usize],
        previous: &mut [WrapResult],
        results: &mut [Action],
    ) {
        let wraps = &self.paths[m].wraps;
        let n = wraps.len();
        let max_iterations = if n < 2 { 1 } else { 8 };
        let mut last_length = f64::INFINITY;
        for kk in 0..max_iterations {
            for i in 0..n {
                let k = order[i];
                let w = &wraps[k];
                results[i] = Action::NoWrap;
                self.remove_tangent_points(k, ws);
                if !w.active {
                    continue;
                }
                // the first and last active points of the wrap's range, in the current path
                let in_range = |o: usize| o != NOT_A_PATH_POINT && o >= w.range.0 && o <= w.range.1;
                let (Some(start), Some(end)) = (
                    ws.orig.iter().position(|&o| in_range(o)),
                    ws.orig.iter().rposition(|&o| in_range(o)),
                ) else {
                    // no active point in the range: OpenSim stops wrapping the path here
                    self.finish_wraps(m, ws);
                    return;
                };
                let to_wrap = w.inverse * rigid_inverse(&ws.xg[w.body]);
                let local = |p: &P3| (to_wrap * p.push(1.0)).xyz();
                let mut best: Option<(usize, [P3; 2], f64, bool)> = None;
                let mut min_change = f64::INFINITY;
                for pt1 in start..end {
                    let pt2 = pt1 + 1;
                    let (a, b) = (ws.wrap_of[pt1], ws.wrap_of[pt2]);
                    if a != NO_WRAP && b != NO_WRAP && wraps[a].object_id == wraps[b].object_id {
                        continue; // both tangent points of one wrap object
                    }
                    let (p1, p2) = (local(&ws.pts[pt1]), local(&ws.pts[pt2]));
                    // a segment that cannot wrap: the same action, no result to keep
                    if let Some(action) = wrap::reject(&w.object, &p1, &p2) {
                        results[i] = action;
                        continue;
                    }
                    let (action, res, flag, surface) = wrap::wrap_line_for_path(
                        &w.object,
                        w.method,
                        &p1,
                        &p2,
                        &previous[k],
                        n == 1,
                    );
                    results[i] = action;
                    if !matches!(action, Action::Wrapped | Action::MandatoryWrap) {
                        continue;
                    }
                    // OpenSim converts the tangent points to the body frame only with its flag set
                    let body = |r: &P3| {
                        if flag {
                            (w.frame * r.push(1.0)).xyz()
                        } else {
                            *r
                        }
                    };
                    let (r1, r2) = (body(&res.r1), body(&res.r2));
                    if action == Action::MandatoryWrap {
                        best = Some((pt2, [r1, r2], res.wrap_path_length, surface));
                        previous[k] = res;
                        break;
                    }
                    // OpenSim's calcPathLengthChange, with the end points as it sees them
                    let xb = ws.xg[w.body];
                    let (g1, g2) = ((xb * r1.push(1.0)).xyz(), (xb * r2.push(1.0)).xyz());
                    let (s1, s2) = (self.seen_point(pt1, ws), self.seen_point(pt2, ws));
                    let change = (s1 - g1).norm() + res.wrap_path_length + (s2 - g2).norm()
                        - (s2 - s1).norm();
                    if change < min_change {
                        min_change = change;
                        best = Some((pt2, [r1, r2], res.wrap_path_length, surface));
                        previous[k] = res;
                    }
                }
                // a wrap without surface points (a torus whose tube cylinder missed) is no wrap
                match best {
                    Some((at, r, length, true)) => {
                        self.insert_tangent_points(w, k, at, r, length, ws)
                    }
                    _ => previous[k] = WrapResult::reset(),
                }
            }
            if max_iterations == 1 {
                break; // (the length would decide nothing; finish_wraps looks at the same points)
            }
            let length = self.current_length(m, ws);
            if (length - last_length).abs() < WRAP_LENGTH_TOLERANCE {
                break;
            }
            last_length = length;
            if kk == 0
                && n > 1
                && results[0] == Action::NoWrap
                && results[1] == Action::InsideRadius
            {
                order.swap(0, 1);
                self.remove_tangent_points(0, ws);
            }
        }
        self.finish_wraps(m, ws);
    }

    /// The positions OpenSim's length and force directions use go to `ws.seen`, and the surface
    /// lengths of the inserted wraps beyond the chords between them to `ws.extra`.
    fn finish_wraps(&self, m: usize, ws: &mut Workspace) {
        let length = self.current_length(m, ws);
        ws.seen.clear();
        for i in 0..ws.pts.len() {
            let p = self.seen_point(i, ws);
            ws.seen.push(p);
        }
        let chords: f64 = (1..ws.seen.len())
            .map(|k| (ws.seen[k] - ws.seen[k - 1]).norm())
            .sum();
        ws.extra = length - chords;
    }

    /// `wrapping = "geodesic"`: wraps the first segment of the current path that passes through
    /// the (infinite) cylinder along the exact shortest path: its two tangent points are inserted
    /// as points fixed to the cylinder's body (with their derivatives as such: by the envelope
    /// theorem, the first derivative of the shortest path is that of the path with its tangent
    /// points held fixed on the surface), and the helical arc minus its chord goes to `ws.extra`.
    /// Wrap objects other than cylinders are ignored in this mode.
    fn apply_geodesic(&self, w: &Wrap, ws: &mut Workspace) {
        let wrap::Surface::Cylinder { radius, .. } = w.object.surface else {
            return;
        };
        let to_cyl = w.inverse * rigid_inverse(&ws.xg[w.body]);
        let local = |p: &P3| (to_cyl * p.push(1.0)).xyz();
        for k in 1..ws.pts.len() {
            let Some(wr) =
                wrap::geodesic::wrap_cylinder(&local(&ws.pts[k - 1]), &local(&ws.pts[k]), radius)
            else {
                continue;
            };
            let (r1, r2) = (
                (w.frame * wr.t1.push(1.0)).xyz(),
                (w.frame * wr.t2.push(1.0)).xyz(),
            );
            let before = ws.extra;
            ws.wrap_len.clear();
            ws.wrap_len.push(0.0);
            self.insert_tangent_points(w, 0, k, [r1, r2], wr.arc, ws);
            // geodesic wraps are not tracked for removal: each wraps once, in order
            ws.wrap_of[k] = NO_WRAP;
            ws.wrap_of[k + 1] = NO_WRAP;
            ws.extra = before + wr.arc - (ws.pts[k + 1] - ws.pts[k]).norm();
            return;
        }
    }

    /// Active path points of muscle m in ground with their bodies, at the pose whose forward
    /// kinematics the workspace holds.
    pub fn path_points_in_ground(&self, m: usize, ws: &mut Workspace) -> Vec<(usize, P3)> {
        self.path_points(m, ws);
        ws.bodies
            .iter()
            .copied()
            .zip(ws.pts.iter().copied())
            .collect()
    }

    /// Path length (m) of muscle m, and -dL/dq about its spanned coordinates into `ws.arms` (in
    /// the order of [`Model::spanned`]), as OpenSim's `computeMomentArm` defines it with coupled
    /// coordinates: about an independent coordinate the dependent ones move with it; about a
    /// dependent coordinate, its independent one moves by 1 / slope (Simbody's projection of a
    /// unit speed onto the constraint). At the pose whose forward kinematics the workspace holds.
    fn spanned_arms(&self, m: usize, ws: &mut Workspace) -> f64 {
        let path = &self.paths[m];
        if path.wraps.is_empty() {
            return if path.has_moving {
                self.plain_spanned_arms::<true>(m, ws)
            } else {
                self.plain_spanned_arms::<false>(m, ws)
            };
        }
        self.path_points(m, ws);
        let ns = path.spanned.len();
        ws.arms.clear();
        ws.arms.resize(ns, 0.0);
        ws.wm.clear();
        ws.wm.resize(path.n_body_slots, P3::zeros());
        ws.wf.clear();
        ws.wf.resize(path.n_body_slots, P3::zeros());
        // the tension acts along each segment between points on different bodies, in the
        // direction OpenSim sees (GeometryPath::produceForces); a segment within one body moves
        // rigidly with it and carries no force to the bones
        let seen = if ws.seen.is_empty() {
            &ws.pts
        } else {
            &ws.seen
        };
        let mut len = ws.extra;
        for k in 1..ws.pts.len() {
            let seg = seen[k] - seen[k - 1];
            let l = seg.norm();
            len += l;
            let (b0, b1) = (ws.bodies[k - 1], ws.bodies[k]);
            if l <= 0.0 || b0 == b1 {
                continue;
            }
            let e = seg / l;
            // -e . (dp_k - dp_k-1): the start point pulled along +e, the end point along -e
            let (s0, s1) = (path.body_slot[b0], path.body_slot[b1]);
            ws.wm[s0] += ws.pts[k - 1].cross(&e);
            ws.wf[s0] += e;
            ws.wm[s1] -= ws.pts[k].cross(&e);
            ws.wf[s1] -= e;
            if path.has_moving {
                for (i, sign) in [(k - 1, 1.0), (k, -1.0)] {
                    let o = ws.orig[i];
                    if o == NOT_A_PATH_POINT {
                        continue;
                    }
                    let (slopes, arms) = (&ws.slopes, &mut ws.arms);
                    add_moving_share(
                        &path.slot,
                        &self.couplers,
                        slopes,
                        arms,
                        &ws.dloc[o],
                        &e,
                        sign,
                    );
                }
            }
        }
        self.arms_from_wrenches(m, ws);
        len
    }

    /// Location in ground of path point `p` and, for a moving point, the derivatives of its
    /// location (as [`Self::moving_point`]); None for a conditional point outside its range.
    /// Forward kinematics in the workspace.
    #[inline(always)]
    fn active_point(&self, p: &Point, ws: &Workspace) -> Option<(P3, PointDirs)> {
        match &p.kind {
            PointKind::Fixed => Some((apply(&ws.xg[p.body], &p.local), [None, None, None])),
            PointKind::Conditional { coord, range } => {
                // OpenSim's ConditionalPathPoint is active within its range widened by 1e-5; its
                // location is fixed (`local`)
                let v = ws.q[*coord];
                if v < range[0] - CONDITIONAL_TOL || v > range[1] + CONDITIONAL_TOL {
                    return None;
                }
                Some((apply(&ws.xg[p.body], &p.local), [None, None, None]))
            }
            PointKind::Moving { f } => Some(self.moving_point(p, f, ws)),
        }
    }

    /// Location in ground of a moving point of a path, and the derivative of its location in
    /// ground per component (coordinate, d location / d coordinate) for the components inside
    /// their coordinate's range; forward kinematics in the workspace.
    fn moving_point(
        &self,
        p: &Point,
        f: &[Option<(Function, usize)>; 3],
        ws: &Workspace,
    ) -> (P3, [Option<(usize, P3)>; 3]) {
        let mut loc = p.location;
        let mut dloc: [Option<(usize, f64)>; 3] = [None, None, None];
        for (k, fc) in f.iter().enumerate() {
            if let Some((func, c)) = fc {
                // OpenSim evaluates a moving point at its coordinate clamped to the coordinate's
                // range (constant beyond it)
                let (x, inside) = if *c == usize::MAX {
                    (0.0, false)
                } else {
                    let [lo, hi] = self.spec.coordinates[*c].range;
                    (ws.q[*c].clamp(lo, hi), ws.q[*c] >= lo && ws.q[*c] <= hi)
                };
                let (v, dv) = func.eval(x);
                loc[k] = v;
                if inside {
                    dloc[k] = Some((*c, dv));
                }
            }
        }
        let xg = &ws.xg[p.body];
        let here = apply(xg, &apply(&p.offset, &loc));
        let rg = xg.fixed_view::<3, 3>(0, 0);
        let mut dirs = [None, None, None];
        for (k, dl) in dloc.iter().enumerate() {
            if let Some((c, dv)) = dl {
                let col = rg * p.offset.fixed_view::<3, 1>(0, k);
                dirs[k] = Some((*c, col * *dv));
            }
        }
        (here, dirs)
    }

    /// The share `sign x e . dir` of a moving point's motion (`dirs`, per component: coordinate,
    /// d location / d coordinate) in the moment arms of muscle m, a segment of direction e
    /// starting (sign 1) or ending (sign -1) at it; an independent coordinate of a coupler gets
    /// its dependent's share times the slope.
    fn moving_share(
        &self,
        m: usize,
        dirs: &[Option<(usize, P3)>; 3],
        e: &P3,
        sign: f64,
        ws: &mut Workspace,
    ) {
        let slot = &self.paths[m].slot;
        add_moving_share(
            slot,
            &self.couplers,
            &ws.slopes,
            &mut ws.arms,
            dirs,
            e,
            sign,
        );
    }

    /// [`Model::spanned_arms`] of a path without wraps: its points in ground, the unit tension's
    /// wrench on each path body, the moving points' shares and the moment arms in one pass over
    /// the points (the same operations, in the same order, as the general case).
    /// (`MOVING`: whether the path has moving points, whose shares are then added.)
    fn plain_spanned_arms<const MOVING: bool>(&self, m: usize, ws: &mut Workspace) -> f64 {
        let path = &self.paths[m];
        let nslots = path.n_body_slots;
        ws.arms.clear();
        ws.arms.resize(path.spanned.len(), 0.0);
        if ws.wm.len() < nslots {
            ws.wm.resize(nslots, P3::zeros());
            ws.wf.resize(nslots, P3::zeros());
        }
        ws.wm[..nslots].fill(P3::zeros());
        ws.wf[..nslots].fill(P3::zeros());
        let mut len = 0.0;
        // the previous active point: position and body slot (and, with moving points, the
        // derivatives of the previous and the current point's moving components)
        let mut prev: Option<(P3, usize)> = None;
        let mut dirs0: [Option<(usize, P3)>; 3] = [None, None, None];
        let mut dirs1: [Option<(usize, P3)>; 3] = [None, None, None];
        for p in &path.points {
            if MOVING {
                dirs1 = [None, None, None];
            }
            let Some((here, dirs)) = self.active_point(p, ws) else {
                continue;
            };
            if MOVING {
                dirs1 = dirs;
            }
            let s1 = p.slot;
            if let Some((there, s0)) = prev {
                let seg = here - there;
                let l = seg.norm();
                len += l;
                // (as the general case: a segment within one body, or of no length, carries no
                // force to the bones)
                let rigid = l <= 0.0 || s0 == s1;
                if !rigid {
                    let e = seg / l;
                    ws.wm[s0] += there.cross(&e);
                    ws.wf[s0] += e;
                    ws.wm[s1] -= here.cross(&e);
                    ws.wf[s1] -= e;
                    if MOVING {
                        self.moving_share(m, &dirs0, &e, 1.0, ws);
                        self.moving_share(m, &dirs1, &e, -1.0, ws);
                    }
                }
            }
            prev = Some((here, s1));
            if MOVING {
                dirs0 = dirs1;
            }
        }
        self.arms_from_wrenches(m, ws);
        len
    }

    /// The moment arms of muscle m (`ws.arms`, already holding the moving points' shares) from
    /// the unit tension's wrench on each path body (`ws.wm`, `ws.wf`): the twists' shares, then
    /// the dependent coordinates' from their independent ones.
    fn arms_from_wrenches(&self, m: usize, ws: &mut Workspace) {
        let path = &self.paths[m];
        // the wrench on the bodies of a mask, kept for the next terms of the same mask (a
        // joint's coordinates move the same bodies)
        let (mut mask, mut msum, mut fsum) = (0u64, P3::zeros(), P3::zeros());
        for t in &path.terms {
            if t.mask != mask || mask == 0 {
                mask = t.mask;
                (msum, fsum) = (P3::zeros(), P3::zeros());
                let mut bits = t.mask;
                while bits != 0 {
                    let b = bits.trailing_zeros() as usize;
                    msum += ws.wm[b];
                    fsum += ws.wf[b];
                    bits &= bits - 1;
                }
            }
            let (w, v) = &ws.twists[t.twist];
            let share = w.dot(&msum) + v.dot(&fsum);
            ws.arms[t.s] += if t.coupler == usize::MAX {
                share
            } else {
                share * ws.slopes[t.coupler]
            };
        }
        for (k, cp) in self.couplers.iter().enumerate() {
            let sd = path.slot[cp.dependent];
            if sd != usize::MAX {
                let si = path.slot[cp.independent];
                let ind = if si == usize::MAX { 0.0 } else { ws.arms[si] };
                ws.arms[sd] = ind / ws.slopes[k];
            }
        }
    }

    /// Path length (m) of muscle m, and -dL/dq about its spanned coordinates (in the order of
    /// [`Model::spanned`]) into the workspace ([`Model::spanned_arms_of`]), as
    /// [`Model::length_and_moment_arms`]. At the pose whose forward kinematics the workspace holds.
    pub fn length_and_spanned_arms(&self, m: usize, ws: &mut Workspace) -> f64 {
        self.spanned_arms(m, ws)
    }

    /// The moment arms of the last [`Model::length_and_spanned_arms`].
    pub fn spanned_arms_of<'w>(&self, ws: &'w Workspace) -> &'w [f64] {
        &ws.arms
    }

    /// Path length (m) of muscle m, and -dL/dq for every coordinate into `ma` (len nc; zero for
    /// the coordinates it does not span), as [`Model::spanned_arms`]. At the pose whose forward
    /// kinematics the workspace holds.
    pub fn length_and_moment_arms(&self, m: usize, ws: &mut Workspace, ma: &mut [f64]) -> f64 {
        let len = self.spanned_arms(m, ws);
        ma.iter_mut().for_each(|v| *v = 0.0);
        for (s, &c) in self.paths[m].spanned.iter().enumerate() {
            ma[c] = ws.arms[s];
        }
        len
    }
}

/// A path point's location derivatives per component: (coordinate, d location / d coordinate)
/// for the components of a moving point inside their coordinate's range, None otherwise.
type PointDirs = [Option<(usize, P3)>; 3];

/// Adds `sign x e . dir` of a moving point's motion (`dirs`, per component: coordinate, d location
/// / d coordinate) to the moment arms `arms` of a path whose coordinates have the slots `slot`;
/// an independent coordinate of a coupler gets its dependent's share times the slope.
#[inline(always)]
fn add_moving_share(
    slot: &[usize],
    couplers: &[Coupler],
    slopes: &[f64],
    arms: &mut [f64],
    dirs: &[Option<(usize, P3)>; 3],
    e: &P3,
    sign: f64,
) {
    for (c, dir) in dirs.iter().flatten() {
        let g = sign * e.dot(dir);
        if slot[*c] != usize::MAX {
            arms[slot[*c]] += g;
        }
        for (kk, cp) in couplers.iter().enumerate() {
            if cp.dependent == *c && slot[cp.independent] != usize::MAX {
                arms[slot[cp.independent]] += g * slopes[kk];
            }
        }
    }
}

pub(crate) fn check_poses(model: &Model, q: &[f64]) -> Result<usize, Error> {
    let nc = model.n_coordinates();
    if nc == 0 || q.len() % nc != 0 {
        return Err(KinematicsError::PoseShape {
            expected: nc,
            got: q.len(),
        }
        .into());
    }
    Ok(q.len() / nc)
}

/// Lengths (p, muscles) and moment arms (p, muscles, coordinates) for poses q (p, nc), row-major.
pub fn lengths_and_moment_arms(model: &Model, q: &[f64]) -> Result<(Vec<f64>, Vec<f64>), Error> {
    let np = check_poses(model, q)?;
    let (nc, nm) = (model.n_coordinates(), model.n_muscles());
    let mut l = vec![0.0; np * nm];
    let mut r = vec![0.0; np * nm * nc];
    if nm == 0 || nc == 0 {
        return Ok((l, r));
    }
    l.par_chunks_mut(nm)
        .zip(r.par_chunks_mut(nm * nc))
        .enumerate()
        .for_each_init(Workspace::default, |ws, (p, (lens, mas))| {
            model.forward_positions(&q[p * nc..(p + 1) * nc], ws);
            for m in 0..nm {
                lens[m] = model.spanned_arms(m, ws);
                let row = &mut mas[m * nc..(m + 1) * nc];
                for (s, &c) in model.paths[m].spanned.iter().enumerate() {
                    row[c] = ws.arms[s];
                }
            }
        });
    Ok((l, r))
}

/// Lengths (p, muscles) and the moment arms of the spanned pairs only (p, pairs), row-major, the
/// pairs (muscle, coordinate) those of [`Model::pairs`], for poses q (p, nc).
pub fn lengths_and_spanned_moment_arms(
    model: &Model,
    q: &[f64],
) -> Result<(Vec<f64>, Vec<f64>), Error> {
    let np = check_poses(model, q)?;
    let (nc, nm, npairs) = (model.n_coordinates(), model.n_muscles(), model.pairs.len());
    let mut l = vec![0.0; np * nm];
    let mut r = vec![0.0; np * npairs];
    if nm == 0 {
        return Ok((l, r));
    }
    if npairs == 0 {
        l.par_chunks_mut(nm)
            .enumerate()
            .for_each_init(Workspace::default, |ws, (p, lens)| {
                model.forward_positions(&q[p * nc..(p + 1) * nc], ws);
                for (m, len) in lens.iter_mut().enumerate() {
                    *len = model.spanned_arms(m, ws);
                }
            });
        return Ok((l, r));
    }
    l.par_chunks_mut(nm)
        .zip(r.par_chunks_mut(npairs))
        .enumerate()
        .for_each_init(Workspace::default, |ws, (p, (lens, mas))| {
            model.forward_positions(&q[p * nc..(p + 1) * nc], ws);
            for (m, len) in lens.iter_mut().enumerate() {
                *len = model.spanned_arms(m, ws);
                let start = model.pair_start[m];
                mas[start..start + ws.arms.len()].copy_from_slice(&ws.arms);
            }
        });
    Ok((l, r))
}

/// The paths of several muscles at several poses ([`path_points_many`]): muscle `muscles[j]` at
/// pose i is `bodies` and `points` (in ground, m) from `offsets[i * muscles.len() + j]` to
/// `offsets[i * muscles.len() + j + 1]`.
#[derive(Debug, Clone, Default)]
pub struct PathsBatch {
    pub bodies: Vec<usize>,
    pub points: Vec<P3>,
    pub offsets: Vec<usize>,
}

/// The current paths (wrap tangent points included, couplers applied) of muscles `muscles` at
/// every pose of q (p, nc), row-major, as [`Model::path_points_in_ground`] gives each after the
/// pose's forward kinematics; one thread, poses in order.
pub fn path_points_many(model: &Model, muscles: &[usize], q: &[f64]) -> Result<PathsBatch, Error> {
    let np = check_poses(model, q)?;
    let (nc, nm) = (model.n_coordinates(), model.n_muscles());
    if let Some(&bad) = muscles.iter().find(|&&k| k >= nm) {
        return Err(KinematicsError::Index {
            what: "muscle".into(),
            index: bad,
            count: nm,
        }
        .into());
    }
    let mut ws = Workspace::default();
    let mut out = PathsBatch::default();
    out.offsets.reserve(np * muscles.len() + 1);
    out.offsets.push(0);
    for i in 0..np {
        model.forward_positions(&q[i * nc..(i + 1) * nc], &mut ws);
        for &k in muscles {
            model.path_points(k, &mut ws);
            out.bodies.extend_from_slice(&ws.bodies);
            out.points.extend_from_slice(&ws.pts);
            out.offsets.push(out.bodies.len());
        }
    }
    Ok(out)
}

/// Runs `f` on a rayon pool of `threads` threads (the global pool for None or when a pool cannot
/// be made); results never depend on the thread count, only the time does. The pools are made
/// once per thread count and kept (a call from Python with `threads=` would otherwise spawn and
/// join its threads every time: 0.1-1 ms, a few percent of a 1,000-pose moment-arm call).
pub fn on_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> T {
    match threads.and_then(pool_of) {
        Some(pool) => pool.install(f),
        None => f(),
    }
}

/// The kept pool of `n` threads (made on first use; None if it cannot be made).
fn pool_of(n: usize) -> Option<std::sync::Arc<rayon::ThreadPool>> {
    use std::sync::{Arc, Mutex, OnceLock};
    type Pools = Mutex<Vec<(usize, Arc<rayon::ThreadPool>)>>;
    static POOLS: OnceLock<Pools> = OnceLock::new();
    let pools = POOLS.get_or_init(|| Mutex::new(Vec::new()));
    // a panic while the lock was held leaves the list as it was: still usable
    let mut pools = pools.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, pool)) = pools.iter().find(|(k, _)| *k == n) {
        return Some(Arc::clone(pool));
    }
    let pool = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .ok()?,
    );
    pools.push((n, Arc::clone(&pool)));
    Some(pool)
}

/// Body transforms in ground (p, bodies, 4, 4), row-major.
pub fn body_transforms(model: &Model, q: &[f64]) -> Result<Vec<f64>, Error> {
    let np = check_poses(model, q)?;
    let nc = model.n_coordinates();
    let rows: Vec<Vec<f64>> = (0..np)
        .into_par_iter()
        .map_init(Workspace::default, |ws, p| {
            let x = model.body_transforms(&q[p * nc..(p + 1) * nc], ws);
            x.iter()
                .flat_map(|m| m.transpose().iter().copied().collect::<Vec<f64>>())
                .collect()
        })
        .collect();
    Ok(rows.concat())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_count_gets_one_kept_pool_of_that_size() {
        let a = pool_of(3).expect("a pool of 3 threads");
        let b = pool_of(3).expect("the same pool");
        assert!(std::sync::Arc::ptr_eq(&a, &b));
        assert_eq!(a.current_num_threads(), 3);
        assert_eq!(on_threads(Some(3), rayon::current_num_threads), 3);
        assert_eq!(on_threads(Some(1), rayon::current_num_threads), 1);
        assert!(!std::sync::Arc::ptr_eq(
            &a,
            &pool_of(1).expect("a pool of 1 thread")
        ));
    }
}
