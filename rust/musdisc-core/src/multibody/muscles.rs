//! Muscle strength for static optimisation with muscle physiology (OpenSim 4.6's
//! `use_muscle_physiology = true`): each muscle's active fibre force at a given activation with a
//! rigid tendon at the path's length and lengthening speed (OpenSim's
//! `calcInextensibleTendonActiveFiberForce`), for the classes Thelen2003Muscle,
//! Millard2012EquilibriumMuscle and DeGrooteFregly2016Muscle. The parameters, the Millard
//! curves' quintic Bezier control points (already adjusted as OpenSim adjusts them) and the checks
//! OpenSim makes come from the Python side (`musdisc.multibody.muscles`, which documents the
//! definitions and is the reference these equal to rounding).
use serde::Deserialize;

const EPS: f64 = f64::EPSILON;

/// SimTK::SignificantReal (eps^(7/8)).
fn significant_real() -> f64 {
    EPS.powf(7.0 / 8.0)
}

/// A curve of quintic Bezier sections (OpenSim's SmoothSegmentedFunction), linear outside
/// [x0, x1] with the end values and slopes.
#[derive(Debug, Clone, Deserialize)]
pub struct BezierCurve {
    pub ctrl_x: Vec<[f64; 6]>,
    pub ctrl_y: Vec<[f64; 6]>,
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
    pub dydx0: f64,
    pub dydx1: f64,
}

/// Power-basis coefficients (constant first) of quintic Bezier control points.
fn power(p: &[f64; 6]) -> [f64; 6] {
    [
        p[0],
        5.0 * (p[1] - p[0]),
        10.0 * (p[0] - 2.0 * p[1] + p[2]),
        10.0 * (-p[0] + 3.0 * p[1] - 3.0 * p[2] + p[3]),
        5.0 * (p[0] - 4.0 * p[1] + 6.0 * p[2] - 4.0 * p[3] + p[4]),
        -p[0] + 5.0 * p[1] - 10.0 * p[2] + 10.0 * p[3] - 5.0 * p[4] + p[5],
    ]
}

fn horner(u: f64, c: &[f64; 6]) -> f64 {
    c.iter().rev().fold(0.0, |y, &ck| y * u + ck)
}

fn horner_du(u: f64, c: &[f64; 6]) -> f64 {
    (1..6).rev().fold(0.0, |y, k| y * u + k as f64 * c[k])
}

impl BezierCurve {
    /// y at x, as OpenSim's calcValue: the section whose [first, last) x holds x (the last
    /// includes its end), u solving x(u) = x (Newton's method inside a bisection bracket, to
    /// machine precision), y(u).
    pub fn value(&self, x: f64) -> f64 {
        if x < self.x0 {
            return self.y0 + self.dydx0 * (x - self.x0);
        }
        if x > self.x1 {
            return self.y1 + self.dydx1 * (x - self.x1);
        }
        let n = self.ctrl_x.len();
        let k = (0..n).rev().find(|&k| x >= self.ctrl_x[k][0]).unwrap_or(0);
        let cx = power(&self.ctrl_x[k]);
        let cy = power(&self.ctrl_y[k]);
        let (mut a, mut b) = (0.0_f64, 1.0_f64);
        let span = horner(1.0, &cx) - cx[0];
        let mut u = if span > 0.0 {
            ((x - cx[0]) / span).clamp(0.0, 1.0)
        } else {
            0.5
        };
        for _ in 0..60 {
            let f = horner(u, &cx) - x;
            if f == 0.0 {
                break;
            }
            if f < 0.0 {
                a = u;
            } else {
                b = u;
            }
            let mut un = u - f / horner_du(u, &cx);
            if !un.is_finite() || un <= a || un >= b {
                un = 0.5 * (a + b);
            }
            let done = (un - u).abs() <= 4.0 * EPS;
            u = un;
            if done {
                break;
            }
        }
        horner(u, &cy)
    }
}

/// The parameters of one muscle (the JSON written by `MusclePhysiology.core_json`): the common
/// ones and its class's.
#[derive(Debug, Clone, Deserialize)]
pub struct MuscleStrength {
    pub max_isometric_force: f64,
    pub optimal_fiber_length: f64,
    pub tendon_slack_length: f64,
    pub pennation_angle: f64,
    pub max_contraction_velocity: f64,
    /// rad (Thelen, Millard; unused by De Groote)
    pub max_pennation_angle: f64,
    #[serde(flatten)]
    pub class: MuscleClass,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "class")]
pub enum MuscleClass {
    Thelen2003Muscle {
        kshape_active: f64,
        af: f64,
        flen: f64,
        fv_linear_extrap_threshold: f64,
        minimum_activation: f64,
    },
    Millard2012EquilibriumMuscle {
        active_force_length: BezierCurve,
        force_velocity: BezierCurve,
        /// the muscle's minimum fibre length (m): at or below it the active force is 0
        min_fiber_length: f64,
        minimum_activation: f64,
    },
    DeGrooteFregly2016Muscle {
        active_force_width_scale: f64,
    },
}

/// Thelen2003Muscle's f_V for the normalised fibre velocity v (the inverse of Thelen 2003's
/// eqs. 6-7 with their linear extrapolations, in closed form).
fn thelen_fv(v: f64, a: f64, fal: f64, af: f64, flen: f64, thr: f64) -> f64 {
    let afl = a * fal;
    let k = 0.25 + 0.75 * a;
    let c = (2.0 + 2.0 / af) / (flen - 1.0);
    let fm = if v <= -k {
        (v + k) / (k / afl * (1.0 + 1.0 / af))
    } else if v <= 0.0 {
        afl * (k + v) / (k - v / af)
    } else {
        let fm0 = thr * afl * flen;
        let b0 = c * (afl * flen - fm0);
        let v_thr = k * (fm0 - afl) / b0;
        if v < v_thr {
            afl * (k + v * c * flen) / (k + v * c)
        } else {
            fm0 + (v - v_thr) / (k / b0 + k * (fm0 - afl) / (b0 * b0) * c)
        }
    };
    (fm / afl).max(0.0)
}

const DG_B: [[f64; 4]; 3] = [
    [
        0.8150671134243542,
        1.055033428970575,
        0.162384573599574,
        0.063303448465465,
    ],
    [
        0.433004984392647,
        0.716775413397760,
        -0.029947116970696,
        0.200356847296188,
    ],
    [0.1, 1.0, 0.353553390593274, 0.0],
];
const DG_D: [f64; 4] = [-0.3211346127989808, -8.149, -0.374, 0.8825327733249912];

impl MuscleStrength {
    /// MuscleFixedWidthPennationModel's minimum fibre length h / sin(phi_max).
    fn pennation_min_length(&self, h: f64) -> f64 {
        if self.max_pennation_angle > significant_real() {
            h / self.max_pennation_angle.sin()
        } else {
            0.01 * self.optimal_fiber_length
        }
    }

    /// calcPennationAngle at `fiber` (any length, even the normalised one OpenSim's Millard
    /// passes).
    fn pennation(&self, fiber: f64, h: f64, lmin: f64) -> f64 {
        if self.pennation_angle <= EPS {
            return 0.0;
        }
        if fiber > lmin {
            let s = h / fiber;
            if s < self.max_pennation_angle.sin() {
                return s.asin();
            }
        }
        self.max_pennation_angle
    }

    /// The active fibre force (N) at `activation` with a rigid tendon at path `length` (m) and
    /// lengthening `speed` (m/s): OpenSim's calcInextensibleTendonActiveFiberForce.
    pub fn active_force(&self, length: f64, speed: f64, activation: f64) -> f64 {
        let (lopt, f0) = (self.optimal_fiber_length, self.max_isometric_force);
        let h = lopt * self.pennation_angle.sin();
        let lat = length - self.tendon_slack_length;
        let vmax = lopt * self.max_contraction_velocity;
        if let MuscleClass::DeGrooteFregly2016Muscle {
            active_force_width_scale,
        } = &self.class
        {
            let fiber = (lat * lat + h * h).sqrt();
            let v = speed * lat / fiber;
            let x = (fiber / lopt - 1.0) / active_force_width_scale + 1.0;
            let fal: f64 = DG_B
                .iter()
                .map(|b| b[0] * (-0.5 * (x - b[1]).powi(2) / (b[2] + b[3] * x).powi(2)).exp())
                .sum();
            let t = DG_D[1] * v / vmax + DG_D[2];
            let fv = DG_D[0] * (t + (t * t + 1.0).sqrt()).ln() + DG_D[3];
            return f0 * activation * fal * fv;
        }
        let lmin = self.pennation_min_length(h);
        let fiber = if lat >= lmin * self.max_pennation_angle.cos() {
            (h * h + lat * lat).sqrt()
        } else {
            lmin
        };
        let phi = self.pennation(fiber, h, lmin);
        let v = speed * phi.cos();
        let (ln, vn) = (fiber / lopt, v / vmax);
        match &self.class {
            MuscleClass::Thelen2003Muscle {
                kshape_active,
                af,
                flen,
                fv_linear_extrap_threshold,
                minimum_activation,
            } => {
                if fiber <= lmin {
                    return 0.0;
                }
                let a = activation.clamp(*minimum_activation, 1.0);
                let fal = (-(ln - 1.0).powi(2) / kshape_active).exp();
                let fv = thelen_fv(vn, a, fal, *af, *flen, *fv_linear_extrap_threshold);
                f0 * a * fal * fv * phi.cos()
            }
            MuscleClass::Millard2012EquilibriumMuscle {
                active_force_length,
                force_velocity,
                min_fiber_length,
                minimum_activation,
            } => {
                if fiber <= *min_fiber_length || !v.is_finite() {
                    return 0.0;
                }
                let a = activation.clamp(*minimum_activation, 1.0);
                // OpenSim 4.6 takes the cosine at the pennation angle of the normalised length
                let phi_n = self.pennation(ln, h, lmin);
                f0 * a * active_force_length.value(ln) * force_velocity.value(vn) * phi_n.cos()
            }
            MuscleClass::DeGrooteFregly2016Muscle { .. } => unreachable!(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bezier_line_and_thelen_isometric() {
        // a straight line as one Bezier section: y = 2 x on [0, 1]
        let c = BezierCurve {
            ctrl_x: vec![[0.0, 0.2, 0.4, 0.6, 0.8, 1.0]],
            ctrl_y: vec![[0.0, 0.4, 0.8, 1.2, 1.6, 2.0]],
            x0: 0.0,
            x1: 1.0,
            y0: 0.0,
            y1: 2.0,
            dydx0: 2.0,
            dydx1: 2.0,
        };
        for x in [-0.5, 0.0, 0.3, 0.77, 1.0, 1.5] {
            assert!((c.value(x) - 2.0 * x).abs() < 1e-14, "{x}");
        }
        assert!((thelen_fv(0.0, 1.0, 1.0, 0.25, 1.4, 0.95) - 1.0).abs() < 1e-14);
        assert!(thelen_fv(-0.5, 1.0, 1.0, 0.25, 1.4, 0.95) < 1.0);
        assert!(thelen_fv(0.5, 1.0, 1.0, 0.25, 1.4, 0.95) > 1.0);
    }
}
