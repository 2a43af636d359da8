//! ICC's optimiser (notes §3.6): Adam (Kingma & Ba 2015, Algorithm 1) with a learning rate per
//! parameter, the authors' early stop, and a guard that keeps the last parameters whose loss
//! and gradient were finite.

use super::IccConfig;

/// Parameters per object: an unnormalised quaternion `(w, x, y, z)`, then a translation.
pub(super) const PARAMS_PER_OBJECT: usize = 7;

/// Quaternion parameters at the start of each object's [`PARAMS_PER_OBJECT`].
const QUATERNION_PARAMS: usize = 4;

/// The learning rate of each of `objects x 7` parameters: [`IccConfig::lr_quaternion`] for the
/// four quaternion components, [`IccConfig::lr_translation`] (metres) for the translation.
pub(super) fn learning_rates(objects: usize, cfg: &IccConfig) -> Vec<f64> {
    (0..objects * PARAMS_PER_OBJECT)
        .map(|i| {
            if i % PARAMS_PER_OBJECT < QUATERNION_PARAMS {
                cfg.lr_quaternion
            } else {
                cfg.lr_translation
            }
        })
        .collect()
}

/// Hand-rolled Adam over the flat parameter vector (one learning rate per parameter).
pub(super) struct Adam {
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}

impl Adam {
    const B1: f64 = 0.9;
    const B2: f64 = 0.999;
    const EPS: f64 = 1e-8;

    /// Zero moments for `n` parameters.
    pub(super) fn new(n: usize) -> Self {
        Self {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    /// One update of `params` against `grads` (Algorithm 1 with bias-corrected moments).
    pub(super) fn step(&mut self, params: &mut [f64], grads: &[f64], lr: &[f64]) {
        self.t += 1;
        let (c1, c2) = (1.0 - Self::B1.powi(self.t), 1.0 - Self::B2.powi(self.t));
        for i in 0..params.len() {
            let g = grads[i];
            self.m[i] = Self::B1 * self.m[i] + (1.0 - Self::B1) * g;
            self.v[i] = Self::B2 * self.v[i] + (1.0 - Self::B2) * g * g;
            let (mh, vh) = (self.m[i] / c1, self.v[i] / c2);
            params[i] -= lr[i] * mh / (vh.sqrt() + Self::EPS);
        }
    }
}

/// What [`minimise`] did.
pub(super) struct Minimised {
    /// The parameters after the last update, or, where a loss or gradient turned non-finite,
    /// the last parameters at which both were finite.
    pub params: Vec<f64>,
    /// Updates made.
    pub iterations: usize,
    /// Loss at each evaluation, before its update.
    pub losses: Vec<f64>,
    /// Why it stopped early, if for a non-finite value.
    pub warnings: Vec<String>,
}

/// The early stop (notes §3.6): the last `window` loss changes each below `tolerance`, on
/// `passes` consecutive iterations.
struct EarlyStop {
    window: usize,
    tolerance: f64,
    passes: usize,
    deltas: Vec<f64>,
    passed: usize,
}

impl EarlyStop {
    fn new(cfg: &IccConfig) -> Self {
        Self {
            window: cfg.early_stop_window,
            tolerance: cfg.early_stop_tolerance,
            passes: cfg.early_stop_passes,
            deltas: Vec::new(),
            passed: 0,
        }
    }

    /// Takes the change from `previous` to `loss`; whether to stop now.
    fn stop_after(&mut self, previous: Option<f64>, loss: f64) -> bool {
        if let Some(prev) = previous {
            self.deltas.push((loss - prev).abs());
            if self.deltas.len() > self.window {
                self.deltas.remove(0);
            }
        }
        if self.deltas.len() == self.window && self.deltas.iter().all(|&d| d < self.tolerance) {
            self.passed += 1;
            self.passed >= self.passes
        } else {
            self.passed = 0;
            false
        }
    }
}

/// Minimises `evaluate` (loss and gradient at the given parameters) from `params` with Adam at
/// learning rates `lr`, for at most [`IccConfig::max_iterations`] updates and the early stop.
pub(super) fn minimise(
    mut params: Vec<f64>,
    lr: &[f64],
    cfg: &IccConfig,
    mut evaluate: impl FnMut(&[f64]) -> (f64, Vec<f64>),
) -> Minimised {
    let mut adam = Adam::new(params.len());
    let mut early_stop = EarlyStop::new(cfg);
    let mut losses: Vec<f64> = Vec::new();
    let mut warnings = Vec::new();
    let mut last_finite = params.clone();
    let mut iterations = 0;
    let mut diverged = false;
    for _ in 0..cfg.max_iterations {
        let (loss, grad) = evaluate(&params);
        if !loss.is_finite() || grad.iter().any(|g| !g.is_finite()) {
            warnings.push(format!(
                "iteration {iterations}: non-finite loss or gradient; stopped at the last finite poses"
            ));
            diverged = true;
            break;
        }
        last_finite.clone_from(&params);
        let stop = early_stop.stop_after(losses.last().copied(), loss);
        losses.push(loss);
        if stop {
            break;
        }
        adam.step(&mut params, &grad, lr);
        iterations += 1;
    }
    // Unless the last parameters gave a non-finite loss, they are the result.
    if !diverged && params.iter().all(|v| v.is_finite()) {
        last_finite = params;
    }
    Minimised {
        params: last_finite,
        iterations,
        losses,
        warnings,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Adam (Kingma & Ba 2015, Algorithm 1) against its closed form: after `t` steps
    /// `m_t = (1 - b1) sum_i b1^(t-i) g_i`, `v_t = (1 - b2) sum_i b2^(t-i) g_i^2`, each step moving
    /// by `lr m_t / (1 - b1^t) / (sqrt(v_t / (1 - b2^t)) + eps)`; the first step moves every
    /// parameter by its learning rate against the sign of its gradient (by hand).
    #[test]
    fn adam_steps_follow_the_closed_form() {
        let grads = [[0.5, -2.0], [-0.25, -1.0], [4.0, 0.125]];
        let lr = [0.01, 0.001];
        let mut params = [1.0, -3.0];
        let mut adam = Adam::new(2);
        let mut expected = params;
        for t in 1..=grads.len() {
            adam.step(&mut params, &grads[t - 1], &lr);
            for k in 0..2 {
                let (mut m, mut v) = (0.0, 0.0);
                for (i, g) in grads[..t].iter().enumerate() {
                    m += (1.0 - 0.9) * 0.9f64.powi((t - 1 - i) as i32) * g[k];
                    v += (1.0 - 0.999) * 0.999f64.powi((t - 1 - i) as i32) * g[k] * g[k];
                }
                let m_hat = m / (1.0 - 0.9f64.powi(t as i32));
                let v_hat = v / (1.0 - 0.999f64.powi(t as i32));
                expected[k] -= lr[k] * m_hat / (v_hat.sqrt() + 1e-8);
                assert!(
                    (params[k] - expected[k]).abs() < 1e-12,
                    "step {t}, parameter {k}: {} vs {}",
                    params[k],
                    expected[k]
                );
            }
            if t == 1 {
                assert!((params[0] - (1.0 - 0.01)).abs() < 1e-9, "{}", params[0]);
                assert!((params[1] - (-3.0 + 0.001)).abs() < 1e-9, "{}", params[1]);
            }
        }
    }

    /// Four quaternion rates, then three translation rates, per object.
    #[test]
    fn each_object_has_four_quaternion_rates_then_three_translation_rates() {
        let cfg = IccConfig {
            lr_quaternion: 0.5,
            lr_translation: 0.25,
            ..IccConfig::default()
        };
        let (q, t) = (0.5, 0.25);
        assert_eq!(
            learning_rates(3, &cfg),
            [
                q, q, q, q, t, t, t, q, q, q, q, t, t, t, q, q, q, q, t, t, t
            ]
        );
    }

    fn stopping(max_iterations: usize, window: usize, tolerance: f64, passes: usize) -> IccConfig {
        IccConfig {
            max_iterations,
            early_stop_window: window,
            early_stop_tolerance: tolerance,
            early_stop_passes: passes,
            ..IccConfig::default()
        }
    }

    /// A flat loss: the first evaluation has no change, the `window`-th change completes the
    /// window (evaluation `window + 1`), and each evaluation after it is one more pass, so the
    /// stop comes at evaluation `window + passes`, after `window + passes - 1` updates.
    #[test]
    fn a_flat_loss_stops_after_window_plus_passes_minus_one_updates() {
        for (window, passes) in [(3, 2), (1, 1), (4, 3)] {
            let cfg = stopping(50, window, 0.001, passes);
            let run = minimise(vec![0.3, -0.2], &[0.01, 0.01], &cfg, |_| {
                (1.0, vec![1.0, 1.0])
            });
            assert_eq!(
                run.iterations,
                window + passes - 1,
                "window {window}, passes {passes}"
            );
            assert_eq!(run.losses.len(), window + passes);
            assert!(run.warnings.is_empty());
        }
    }

    /// A change exactly at the tolerance is not below it: no early stop; half of it is.
    #[test]
    fn a_change_equal_to_the_tolerance_does_not_stop() {
        let cfg = stopping(12, 2, 0.25, 1);
        let mut calls = 0.0;
        let run = minimise(vec![0.0], &[0.01], &cfg, |_| {
            calls += 1.0;
            (8.0 - 0.25 * calls, vec![1.0])
        });
        assert_eq!(run.iterations, 12);
        assert_eq!(run.losses.len(), 12);
        // A constant gradient moves Adam by its rate each step; the result is the parameters
        // after the twelfth update, not the twelfth evaluation's.
        assert!((run.params[0] + 0.12).abs() < 1e-6, "{:?}", run.params);
        let mut calls = 0.0;
        let run = minimise(vec![0.0], &[0.01], &cfg, |_| {
            calls += 1.0;
            (8.0 - 0.125 * calls, vec![1.0])
        });
        assert_eq!(run.iterations, 2);
    }

    /// A pass interrupted by a large change starts counting again.
    #[test]
    fn a_large_change_resets_the_passes() {
        let cfg = stopping(50, 1, 0.01, 2);
        // Changes: 0, 5 (resets), 0, 0 -> two passes in a row at evaluation 5.
        let losses = [1.0, 1.0, 6.0, 6.0, 6.0, 6.0];
        let mut k = 0;
        let run = minimise(vec![0.0], &[0.01], &cfg, |_| {
            k += 1;
            (losses[k - 1], vec![1.0])
        });
        assert_eq!(run.losses.len(), 5);
        assert_eq!(run.iterations, 4);
    }

    /// A finite loss with a non-finite gradient stops the run at the parameters of the last
    /// finite evaluation, with a warning; without one the result is the last update.
    #[test]
    fn a_non_finite_gradient_stops_at_the_last_finite_parameters() {
        let cfg = stopping(10, 10, 0.0, 3);
        let mut seen: Vec<Vec<f64>> = Vec::new();
        let run = minimise(vec![1.0, 2.0], &[0.1, 0.1], &cfg, |p| {
            seen.push(p.to_vec());
            let g = if seen.len() == 3 { f64::NAN } else { 1.0 };
            (seen.len() as f64, vec![1.0, g])
        });
        assert_eq!(run.iterations, 2);
        assert_eq!(run.params, seen[1]);
        assert_eq!(run.losses, [1.0, 2.0]);
        assert_eq!(run.warnings.len(), 1, "{:?}", run.warnings);
        // Adam's first steps move each parameter by its rate against the gradient's sign.
        assert!((seen[1][0] - 0.9).abs() < 1e-6 && (seen[1][1] - 1.9).abs() < 1e-6);
        let run = minimise(vec![1.0, 2.0], &[0.1, 0.1], &cfg, |p| {
            (p[0] * p[0], vec![2.0 * p[0], 0.0])
        });
        assert_eq!(run.iterations, 10);
        assert!(run.warnings.is_empty());
        assert!(
            (run.params[0] - 0.0).abs() < 0.2 && run.params[1] == 2.0,
            "{:?}",
            run.params
        );
    }

    /// A non-finite loss stops the run too.
    #[test]
    fn a_non_finite_loss_stops_at_the_last_finite_parameters() {
        let cfg = stopping(10, 10, 0.0, 3);
        let mut calls = 0;
        let run = minimise(vec![1.0], &[0.1], &cfg, |_| {
            calls += 1;
            (if calls == 2 { f64::INFINITY } else { 0.5 }, vec![1.0])
        });
        assert_eq!(run.iterations, 1);
        assert_eq!(run.params, [1.0]);
        assert_eq!(run.warnings.len(), 1);
    }
}
