//! OpenSim's scalar functions of one variable, with exact first and second derivatives.
//!
//! * `SimmSpline`: the Forsythe-Malcolm-Moler cubic spline (end conditions matching the third
//!   derivatives of cubics through the first and last four knots), linear extrapolation with the
//!   end slopes outside the knots, as OpenSim's `SimmSpline`;
//! * `NaturalCubicSpline`: OpenSim 4.6 has no such class and reads the element as a SimmSpline,
//!   so it is evaluated as one ([`Cubic::natural`] is the textbook natural spline, kept for use
//!   outside OpenSim models);
//! * `PiecewiseLinear`, `Linear`, `Constant`, `Polynomial` (coefficients from the highest
//!   power down, as SimTK::Function::Polynomial), `Multiplier` (scale x function).
use serde::Deserialize;

/// A function as described in the model JSON (`{"type": "SimmSpline", "x": [...], "y": [...]}`).
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "type")]
pub enum FunctionSpec {
    Constant {
        value: f64,
    },
    Linear {
        slope: f64,
        intercept: f64,
    },
    SimmSpline {
        x: Vec<f64>,
        y: Vec<f64>,
    },
    NaturalCubicSpline {
        x: Vec<f64>,
        y: Vec<f64>,
    },
    PiecewiseLinear {
        x: Vec<f64>,
        y: Vec<f64>,
    },
    Multiplier {
        scale: f64,
        function: Box<FunctionSpec>,
    },
    Polynomial {
        coefficients: Vec<f64>,
    },
}

/// Cubic pieces y = y_k + b dx + c dx^2 + d dx^3 on [x_k, x_k+1).
#[derive(Debug, Clone)]
pub struct Cubic {
    x: Vec<f64>,
    y: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
}

#[derive(Debug, Clone)]
pub enum Function {
    Constant(f64),
    Linear(f64, f64),
    Spline(Cubic),
    PiecewiseLinear(Vec<f64>, Vec<f64>),
    Multiplier(f64, Box<Function>),
    Polynomial(Vec<f64>),
}

const TINY: f64 = 1e-7;

impl Cubic {
    /// Forsythe, Malcolm & Moler's `spline` (as OpenSim's SimmSpline::calcCoefficients).
    fn fmm(x: &[f64], y: &[f64]) -> Cubic {
        let n = x.len();
        let (mut b, mut c, mut d) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        if n < 2 {
            return Cubic {
                x: x.to_vec(),
                y: y.to_vec(),
                b,
                c,
                d,
            };
        }
        if n == 2 {
            let t = (x[1] - x[0]).max(TINY);
            b[0] = (y[1] - y[0]) / t;
            b[1] = b[0];
            return Cubic {
                x: x.to_vec(),
                y: y.to_vec(),
                b,
                c,
                d,
            };
        }
        let (nm1, nm2) = (n - 1, n - 2);
        d[0] = (x[1] - x[0]).max(TINY);
        c[1] = (y[1] - y[0]) / d[0];
        for i in 1..nm1 {
            d[i] = (x[i + 1] - x[i]).max(TINY);
            b[i] = 2.0 * (d[i - 1] + d[i]);
            c[i + 1] = (y[i + 1] - y[i]) / d[i];
            c[i] = c[i + 1] - c[i];
        }
        b[0] = -d[0];
        b[nm1] = -d[nm2];
        c[0] = 0.0;
        c[nm1] = 0.0;
        if n > 3 {
            let d31 = (x[3] - x[1]).max(TINY);
            let d20 = (x[2] - x[0]).max(TINY);
            let d1 = (x[nm1] - x[n - 3]).max(TINY);
            let d2 = (x[nm2] - x[n - 4]).max(TINY);
            let d30 = (x[3] - x[0]).max(TINY);
            let d3 = (x[nm1] - x[n - 4]).max(TINY);
            c[0] = c[2] / d31 - c[1] / d20;
            c[nm1] = c[nm2] / d1 - c[n - 3] / d2;
            c[0] = c[0] * d[0] * d[0] / d30;
            c[nm1] = -c[nm1] * d[nm2] * d[nm2] / d3;
        }
        for i in 1..n {
            let t = d[i - 1] / b[i - 1];
            b[i] -= t * d[i - 1];
            c[i] -= t * c[i - 1];
        }
        c[nm1] /= b[nm1];
        for j in 0..nm1 {
            let i = nm2 - j;
            c[i] = (c[i] - d[i] * c[i + 1]) / b[i];
        }
        b[nm1] = (y[nm1] - y[nm2]) / d[nm2] + d[nm2] * (c[nm2] + 2.0 * c[nm1]);
        for i in 0..nm1 {
            b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i]);
            d[i] = (c[i + 1] - c[i]) / d[i];
            c[i] *= 3.0;
        }
        c[nm1] *= 3.0;
        d[nm1] = d[nm2];
        Cubic {
            x: x.to_vec(),
            y: y.to_vec(),
            b,
            c,
            d,
        }
    }

    /// Natural cubic spline (second derivative zero at both ends).
    pub fn natural(x: &[f64], y: &[f64]) -> Cubic {
        let n = x.len();
        let (mut b, mut c, mut d) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        if n < 3 {
            if n == 2 {
                b[0] = (y[1] - y[0]) / (x[1] - x[0]);
                b[1] = b[0];
            }
            return Cubic {
                x: x.to_vec(),
                y: y.to_vec(),
                b,
                c,
                d,
            };
        }
        // second derivatives m_i: tridiagonal system, m_0 = m_{n-1} = 0
        let h: Vec<f64> = (0..n - 1).map(|i| x[i + 1] - x[i]).collect();
        let mut diag = vec![0.0; n];
        let mut rhs = vec![0.0; n];
        let mut upper = vec![0.0; n];
        diag[0] = 1.0;
        diag[n - 1] = 1.0;
        for i in 1..n - 1 {
            diag[i] = 2.0 * (h[i - 1] + h[i]);
            upper[i] = h[i];
            rhs[i] = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1]);
        }
        // Thomas algorithm with lower[i] = h[i-1] for 1..n-1 (and 0 for the last row)
        let mut m = vec![0.0; n];
        let mut cp = vec![0.0; n];
        let mut dp = vec![0.0; n];
        cp[0] = upper[0] / diag[0];
        dp[0] = rhs[0] / diag[0];
        for i in 1..n {
            let lower = if i < n - 1 { h[i - 1] } else { 0.0 };
            let den = diag[i] - lower * cp[i - 1];
            cp[i] = upper[i] / den;
            dp[i] = (rhs[i] - lower * dp[i - 1]) / den;
        }
        m[n - 1] = dp[n - 1];
        for i in (0..n - 1).rev() {
            m[i] = dp[i] - cp[i] * m[i + 1];
        }
        for i in 0..n - 1 {
            b[i] = (y[i + 1] - y[i]) / h[i] - h[i] * (2.0 * m[i] + m[i + 1]) / 6.0;
            c[i] = m[i] / 2.0;
            d[i] = (m[i + 1] - m[i]) / (6.0 * h[i]);
        }
        let k = n - 2;
        b[n - 1] = b[k] + 2.0 * c[k] * h[k] + 3.0 * d[k] * h[k] * h[k];
        Cubic {
            x: x.to_vec(),
            y: y.to_vec(),
            b,
            c,
            d,
        }
    }

    fn eval(&self, t: f64) -> (f64, f64) {
        let n = self.x.len();
        if n == 0 {
            return (0.0, 0.0);
        }
        if n == 1 {
            return (self.y[0], 0.0);
        }
        if t < self.x[0] {
            return (self.y[0] + (t - self.x[0]) * self.b[0], self.b[0]);
        }
        if t > self.x[n - 1] {
            return (
                self.y[n - 1] + (t - self.x[n - 1]) * self.b[n - 1],
                self.b[n - 1],
            );
        }
        // interval k with x[k] <= t < x[k+1] (t == x[n-1] uses the last interval's end)
        let k = self
            .x
            .partition_point(|&v| v <= t)
            .saturating_sub(1)
            .min(n - 2);
        let dx = t - self.x[k];
        let (b, c, d) = (self.b[k], self.c[k], self.d[k]);
        (
            self.y[k] + dx * (b + dx * (c + dx * d)),
            b + dx * (2.0 * c + 3.0 * d * dx),
        )
    }

    /// Second derivative at t: 2c + 6d dx within the knots, 0 where the spline extrapolates
    /// linearly (and for fewer than two knots).
    fn second_derivative(&self, t: f64) -> f64 {
        let n = self.x.len();
        if n < 2 || t < self.x[0] || t > self.x[n - 1] {
            return 0.0;
        }
        let k = self
            .x
            .partition_point(|&v| v <= t)
            .saturating_sub(1)
            .min(n - 2);
        let dx = t - self.x[k];
        2.0 * self.c[k] + 6.0 * self.d[k] * dx
    }
}

impl Function {
    pub fn from_spec(s: &FunctionSpec) -> Function {
        match s {
            FunctionSpec::Constant { value } => Function::Constant(*value),
            FunctionSpec::Linear { slope, intercept } => Function::Linear(*slope, *intercept),
            FunctionSpec::SimmSpline { x, y } => Function::Spline(Cubic::fmm(x, y)),
            // OpenSim 4.6 reads a NaturalCubicSpline element as a SimmSpline
            FunctionSpec::NaturalCubicSpline { x, y } => Function::Spline(Cubic::fmm(x, y)),
            FunctionSpec::PiecewiseLinear { x, y } => {
                Function::PiecewiseLinear(x.clone(), y.clone())
            }
            FunctionSpec::Multiplier { scale, function } => {
                Function::Multiplier(*scale, Box::new(Function::from_spec(function)))
            }
            FunctionSpec::Polynomial { coefficients } => Function::Polynomial(coefficients.clone()),
        }
    }

    pub fn is_constant(&self) -> bool {
        match self {
            Function::Constant(_) => true,
            Function::Multiplier(s, f) => *s == 0.0 || f.is_constant(),
            _ => false,
        }
    }

    /// (value, derivative) at t.
    pub fn eval(&self, t: f64) -> (f64, f64) {
        match self {
            Function::Constant(v) => (*v, 0.0),
            Function::Linear(a, b) => (a * t + b, *a),
            Function::Spline(c) => c.eval(t),
            Function::PiecewiseLinear(x, y) => {
                let n = x.len();
                if n == 0 {
                    return (0.0, 0.0);
                }
                if n == 1 {
                    return (y[0], 0.0);
                }
                let k = if t <= x[0] {
                    0
                } else if t >= x[n - 1] {
                    n - 2
                } else {
                    x.partition_point(|&v| v <= t) - 1
                };
                let k = k.min(n - 2);
                let s = (y[k + 1] - y[k]) / (x[k + 1] - x[k]);
                (y[k] + s * (t - x[k]), s)
            }
            Function::Multiplier(s, f) => {
                let (v, d) = f.eval(t);
                (s * v, s * d)
            }
            Function::Polynomial(c) => {
                let (mut v, mut d) = (0.0, 0.0);
                for &a in c {
                    d = d * t + v;
                    v = v * t + a;
                }
                (v, d)
            }
        }
    }

    /// (value, first derivative, second derivative) at t. The second derivative is that of the
    /// function as evaluated: zero for constants, lines and piecewise-linear functions (also at
    /// their kinks) and where a spline extrapolates linearly.
    pub fn eval2(&self, t: f64) -> (f64, f64, f64) {
        let (v, d) = self.eval(t);
        let dd = match self {
            Function::Constant(_) | Function::Linear(..) | Function::PiecewiseLinear(..) => 0.0,
            Function::Spline(c) => c.second_derivative(t),
            Function::Multiplier(s, f) => s * f.eval2(t).2,
            Function::Polynomial(c) => {
                let (mut v, mut d, mut dd) = (0.0, 0.0, 0.0);
                for &a in c {
                    dd = dd * t + 2.0 * d;
                    d = d * t + v;
                    v = v * t + a;
                }
                dd
            }
        };
        (v, d, dd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_derivative(f: &Function, ts: &[f64]) {
        for &t in ts {
            let h = 1e-6;
            let fd = (f.eval(t + h).0 - f.eval(t - h).0) / (2.0 * h);
            assert!(
                (fd - f.eval(t).1).abs() < 1e-6 * (1.0 + fd.abs()),
                "t {t}: {fd} vs {}",
                f.eval(t).1
            );
        }
    }

    #[test]
    fn splines_interpolate_and_differentiate() {
        let x = [-2.0, -1.0, 0.0, 0.5, 1.5, 3.0];
        let y = [0.3, -0.1, 0.2, 0.25, -0.4, 0.1];
        for f in [
            Function::Spline(Cubic::fmm(&x, &y)),
            Function::Spline(Cubic::natural(&x, &y)),
        ] {
            for (a, b) in x.iter().zip(y) {
                assert!((f.eval(*a).0 - b).abs() < 1e-12);
            }
            check_derivative(&f, &[-2.5, -1.7, -0.3, 0.2, 1.0, 2.2, 3.5]);
        }
        // FMM reproduces a cubic exactly (third-derivative end conditions)
        let yc: Vec<f64> = x.iter().map(|t| 0.5 * t * t * t - t + 1.0).collect();
        let f = Function::Spline(Cubic::fmm(&x, &yc));
        for t in [-1.5, 0.1, 2.7] {
            assert!((f.eval(t).0 - (0.5 * t * t * t - t + 1.0)).abs() < 1e-10);
        }
    }

    fn check_second_derivative(f: &Function, ts: &[f64]) {
        for &t in ts {
            let h = 1e-5;
            let fd = (f.eval(t + h).1 - f.eval(t - h).1) / (2.0 * h);
            let (v, d, dd) = f.eval2(t);
            assert_eq!((v, d), f.eval(t));
            assert!(
                (fd - dd).abs() < 1e-5 * (1.0 + fd.abs()),
                "t {t}: {fd} vs {dd}"
            );
        }
    }

    #[test]
    fn second_derivatives() {
        let x = [-2.0, -1.0, 0.0, 0.5, 1.5, 3.0];
        let y = [0.3, -0.1, 0.2, 0.25, -0.4, 0.1];
        // away from the knots (the second derivative of a cubic spline is continuous there too,
        // its third is not); beyond the ends the spline is a line
        let ts = [-2.5, -1.7, -0.3, 0.2, 1.0, 2.2, 3.5];
        let spline = Function::Spline(Cubic::fmm(&x, &y));
        check_second_derivative(&spline, &ts);
        assert_eq!(spline.eval2(3.5).2, 0.0);
        assert!(spline.eval2(0.2).2.abs() > 1e-3);
        check_second_derivative(&Function::Spline(Cubic::natural(&x, &y)), &ts);
        let p = Function::Polynomial(vec![0.5, 2.0, -3.0, 1.0]); // 0.5t^3 + 2t^2 - 3t + 1
        assert!((p.eval2(2.0).2 - (3.0 * 2.0 + 4.0)).abs() < 1e-12);
        check_second_derivative(&Function::Multiplier(-1.5, Box::new(p)), &ts);
        for f in [
            Function::Linear(2.0, 1.0),
            Function::Constant(3.0),
            Function::PiecewiseLinear(x.to_vec(), y.to_vec()),
        ] {
            assert_eq!(f.eval2(0.7).2, 0.0);
        }
    }

    #[test]
    fn polynomial_is_highest_power_first() {
        let p = Function::Polynomial(vec![2.0, -3.0, 1.0]); // 2t^2 - 3t + 1
        assert_eq!(p.eval(2.0), (3.0, 5.0));
        check_derivative(&Function::Multiplier(2.0, Box::new(p)), &[0.3, 1.7]);
    }
}
