//! An adaptive Dormand–Prince 5(4) integrator with the step-size rules of SciPy's
//! `solve_ivp(method="RK45")`: Hairer, Nørsett and Wanner's initial-step heuristic (Solving ODEs I,
//! §II.4), an RMS error norm scaled by `atol + max(|y|, |y_new|)·rtol`, a safety factor of 0.9 and
//! step changes clamped to [0.2, 10] (at most 1 right after a rejection), the last step cut to land
//! on the end of the interval. Tasks whose reference integrates with SciPy (Drift-v0) use it to
//! follow the same steps.
//!
//! Fixed-size state (`N` values) and no allocation: the right-hand side writes into a buffer.

/// Nodes of the Dormand–Prince tableau.
const C: [f64; 6] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0];
/// Stage coefficients (row s uses the first s entries).
const A: [[f64; 5]; 6] = [
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
    ],
];
/// Fifth-order weights.
const B: [f64; 6] = [
    35.0 / 384.0,
    0.0,
    500.0 / 1113.0,
    125.0 / 192.0,
    -2187.0 / 6784.0,
    11.0 / 84.0,
];
/// Fifth- minus fourth-order weights over the six stages and the derivative at the new point.
const E: [f64; 7] = [
    -71.0 / 57600.0,
    0.0,
    71.0 / 16695.0,
    -71.0 / 1920.0,
    17253.0 / 339200.0,
    -22.0 / 525.0,
    1.0 / 40.0,
];
const SAFETY: f64 = 0.9;
const MIN_FACTOR: f64 = 0.2;
const MAX_FACTOR: f64 = 10.0;
/// −1 / (error estimator order 4 + 1).
const ERROR_EXPONENT: f64 = -0.2;

/// Why an integration stopped before the end of its interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rk45Error {
    /// The step size fell below 10 ulps of the current time (SciPy's "Required step size is less
    /// than spacing between numbers").
    StepTooSmall { t: f64 },
}

fn rms<const N: usize>(x: &[f64; N]) -> f64 {
    (x.iter().map(|v| v * v).sum::<f64>()).sqrt() / (N as f64).sqrt()
}

/// Integrates `dy/dt = f(t, y)` from `t = 0` to `t_end` (> 0) starting at `y`, which holds the
/// solution at `t_end` on return. `f(t, y, out)` writes the derivative into `out`.
pub fn integrate<const N: usize>(
    mut f: impl FnMut(f64, &[f64; N], &mut [f64; N]),
    y: &mut [f64; N],
    t_end: f64,
    rtol: f64,
    atol: f64,
) -> Result<(), Rk45Error> {
    let mut t = 0.0_f64;
    let mut fy = [0.0; N];
    f(t, y, &mut fy);
    let mut h_abs = initial_step(&mut f, y, &fy, t_end, rtol, atol);
    let mut k = [[0.0; N]; 7];
    let mut y_new = [0.0; N];
    let mut stage = [0.0; N];
    while t < t_end {
        let min_step = 10.0 * (next_up(t) - t);
        if h_abs < min_step {
            h_abs = min_step;
        }
        let mut rejected = false;
        loop {
            if h_abs < min_step {
                return Err(Rk45Error::StepTooSmall { t });
            }
            let mut t_new = t + h_abs;
            if t_new - t_end > 0.0 {
                t_new = t_end;
            }
            let h = t_new - t;
            h_abs = h.abs();
            // The six stages, then the fifth-order solution and its derivative (the FSAL stage).
            k[0] = fy;
            for s in 1..6 {
                for i in 0..N {
                    let mut dy = 0.0;
                    for (j, a) in A[s][..s].iter().enumerate() {
                        dy += k[j][i] * a;
                    }
                    stage[i] = y[i] + dy * h;
                }
                let mut ks = [0.0; N];
                f(t + C[s] * h, &stage, &mut ks);
                k[s] = ks;
            }
            for i in 0..N {
                let mut acc = 0.0;
                for (j, b) in B.iter().enumerate() {
                    acc += k[j][i] * b;
                }
                y_new[i] = y[i] + h * acc;
            }
            let mut f_new = [0.0; N];
            f(t + h, &y_new, &mut f_new);
            k[6] = f_new;
            let mut err = [0.0; N];
            for i in 0..N {
                let mut acc = 0.0;
                for (j, e) in E.iter().enumerate() {
                    acc += k[j][i] * e;
                }
                let scale = atol + y[i].abs().max(y_new[i].abs()) * rtol;
                err[i] = acc * h / scale;
            }
            let error_norm = rms(&err);
            if error_norm < 1.0 {
                let mut factor = if error_norm == 0.0 {
                    MAX_FACTOR
                } else {
                    MAX_FACTOR.min(SAFETY * error_norm.powf(ERROR_EXPONENT))
                };
                if rejected {
                    factor = factor.min(1.0);
                }
                h_abs *= factor;
                t = t_new;
                *y = y_new;
                fy = k[6];
                break;
            }
            h_abs *= MIN_FACTOR.max(SAFETY * error_norm.powf(ERROR_EXPONENT));
            rejected = true;
        }
    }
    Ok(())
}

/// The first step's size: SciPy's `select_initial_step` for a fourth-order error estimator.
fn initial_step<const N: usize>(
    f: &mut impl FnMut(f64, &[f64; N], &mut [f64; N]),
    y0: &[f64; N],
    f0: &[f64; N],
    t_end: f64,
    rtol: f64,
    atol: f64,
) -> f64 {
    let interval = t_end.abs();
    if interval == 0.0 {
        return 0.0;
    }
    let scale: [f64; N] = std::array::from_fn(|i| atol + y0[i].abs() * rtol);
    let d0 = rms::<N>(&std::array::from_fn(|i| y0[i] / scale[i]));
    let d1 = rms::<N>(&std::array::from_fn(|i| f0[i] / scale[i]));
    let h0 = if d0 < 1e-5 || d1 < 1e-5 {
        1e-6
    } else {
        0.01 * d0 / d1
    }
    .min(interval);
    let y1: [f64; N] = std::array::from_fn(|i| y0[i] + h0 * f0[i]);
    let mut f1 = [0.0; N];
    f(h0, &y1, &mut f1);
    let d2 = rms::<N>(&std::array::from_fn(|i| (f1[i] - f0[i]) / scale[i])) / h0;
    let h1 = if d1 <= 1e-15 && d2 <= 1e-15 {
        (h0 * 1e-3).max(1e-6)
    } else {
        (0.01 / d1.max(d2)).powf(0.2)
    };
    (100.0 * h0).min(h1).min(interval)
}

/// The next float above `t` (t ≥ 0 here).
fn next_up(t: f64) -> f64 {
    if t == 0.0 {
        f64::from_bits(1)
    } else {
        f64::from_bits(t.to_bits() + 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponential_decay_to_the_tolerance() {
        // y' = -y: y(1) = e^-1, within the tolerances asked for.
        let mut y = [1.0];
        integrate(
            |_, y, out: &mut [f64; 1]| out[0] = -y[0],
            &mut y,
            1.0,
            1e-6,
            1e-9,
        )
        .unwrap();
        assert!((y[0] - (-1.0f64).exp()).abs() < 1e-6, "{}", y[0]);
    }

    #[test]
    fn harmonic_oscillator_keeps_its_phase() {
        // x'' = -x from (1, 0): after 2π the state is back at (1, 0); loose tolerances give a
        // loose answer, tight ones a tight one.
        let rhs = |_: f64, y: &[f64; 2], out: &mut [f64; 2]| {
            out[0] = y[1];
            out[1] = -y[0];
        };
        let tau = 2.0 * std::f64::consts::PI;
        let mut loose = [1.0, 0.0];
        integrate(rhs, &mut loose, tau, 1e-3, 1e-5).unwrap();
        let mut tight = [1.0, 0.0];
        integrate(rhs, &mut tight, tau, 1e-10, 1e-12).unwrap();
        let err = |y: [f64; 2]| ((y[0] - 1.0).powi(2) + y[1].powi(2)).sqrt();
        assert!(err(loose) < 1e-2, "{loose:?}");
        assert!(err(tight) < 1e-8, "{tight:?}");
        assert!(err(tight) < err(loose));
    }

    #[test]
    fn zero_derivative_leaves_the_state() {
        let mut y = [3.0, -2.0];
        integrate(
            |_, _, out: &mut [f64; 2]| *out = [0.0; 2],
            &mut y,
            0.1,
            1e-3,
            1e-5,
        )
        .unwrap();
        assert_eq!(y, [3.0, -2.0]);
    }
}
