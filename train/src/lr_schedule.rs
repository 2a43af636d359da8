//! The learning-rate schedule of training: an optional linear warm-up from a small rate to the
//! peak `lr`, then constant (the paper: Adam at 1e-4 throughout), cosine decay to a final
//! fraction of the peak (Loshchilov & Hutter, ICLR 2017, without restarts), or step decay by a
//! factor at given fractions of training.
//!
//! This warm-up is of the *learning rate*; the paper's warm-up (plain ADD before ADD-S,
//! `warmup_epochs`) is a different thing and is unchanged.

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;

/// Rate at the first warm-up iteration, as a fraction of the peak.
pub const WARMUP_START_FRACTION: f64 = 0.01;

/// How the rate evolves after the warm-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrDecay {
    /// The peak rate until the end (the paper).
    #[default]
    Constant,
    /// `final + (peak - final) (1 + cos(pi s)) / 2`, `s` from 0 (end of warm-up) to 1 (last
    /// iteration).
    Cosine,
    /// The peak rate times `gamma^k`, `k` the number of milestones passed.
    Step,
}

/// A learning-rate schedule over `total` iterations.
#[derive(Debug, Clone, PartialEq)]
pub struct LrSchedule {
    /// Peak rate (the config's `lr`).
    pub peak: f64,
    /// Iterations of linear warm-up from `WARMUP_START_FRACTION * peak` to `peak`.
    pub warmup: usize,
    /// What follows the warm-up: constant, cosine or step decay.
    pub decay: LrDecay,
    /// Cosine: the last rate as a fraction of the peak.
    pub final_fraction: f64,
    /// Step: milestones as fractions of `total`, increasing, in (0, 1).
    pub milestones: Vec<f64>,
    /// Step: the factor at each milestone.
    pub gamma: f64,
    /// Iterations of the whole run.
    pub total: usize,
}

impl LrSchedule {
    /// The rate of iteration `it` (0-based: the step that makes iteration `it + 1`).
    pub fn lr(&self, it: usize) -> f64 {
        if it < self.warmup {
            // Linear from WARMUP_START_FRACTION * peak at it = 0 to the peak at it = warmup.
            let s = it as f64 / self.warmup as f64;
            return self.peak * (WARMUP_START_FRACTION + (1.0 - WARMUP_START_FRACTION) * s);
        }
        match self.decay {
            LrDecay::Constant => self.peak,
            LrDecay::Cosine => {
                let span = self.total.saturating_sub(self.warmup + 1).max(1) as f64;
                let s = ((it - self.warmup) as f64 / span).min(1.0);
                let lo = self.peak * self.final_fraction;
                lo + (self.peak - lo) * 0.5 * (1.0 + (std::f64::consts::PI * s).cos())
            }
            LrDecay::Step => {
                let frac = it as f64 / self.total.max(1) as f64;
                let passed = self.milestones.iter().filter(|&&m| frac >= m).count();
                self.peak * self.gamma.powi(passed as i32)
            }
        }
    }

    /// Checks the numbers a type cannot express; messages name the `[train]` key.
    pub fn validate(
        final_fraction: f64,
        milestones: &[f64],
        gamma: f64,
    ) -> Result<(), ConfigError> {
        if !(0.0..=1.0).contains(&final_fraction) {
            return Err(ConfigError::value(format!(
                "[train] lr_final_fraction = {final_fraction}: expected 0..=1"
            )));
        }
        if !(gamma > 0.0 && gamma <= 1.0) {
            return Err(ConfigError::value(format!(
                "[train] lr_gamma = {gamma}: expected (0, 1]"
            )));
        }
        if milestones.iter().any(|m| !(*m > 0.0 && *m < 1.0))
            || milestones.windows(2).any(|w| w[0] >= w[1])
        {
            return Err(ConfigError::value(format!(
                "[train] lr_milestones = {milestones:?}: expected increasing fractions of \
                 training in (0, 1)"
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sched(decay: LrDecay) -> LrSchedule {
        LrSchedule {
            peak: 1e-3,
            warmup: 10,
            decay,
            final_fraction: 0.1,
            milestones: vec![0.5, 0.75],
            gamma: 0.1,
            total: 111,
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1e-12)
    }

    #[test]
    fn warmup_is_linear_to_the_peak() {
        let s = sched(LrDecay::Constant);
        assert!(close(s.lr(0), 1e-5));
        assert!(close(s.lr(5), 1e-3 * (0.01 + 0.99 * 0.5)));
        assert!(close(s.lr(10), 1e-3));
        assert!(close(s.lr(110), 1e-3));
        for i in 1..10 {
            assert!(s.lr(i) > s.lr(i - 1));
        }
    }

    #[test]
    fn cosine_known_values() {
        let s = sched(LrDecay::Cosine);
        // Span 100 iterations (10 .. 110): the peak, the midpoint, the final rate.
        assert!(close(s.lr(10), 1e-3));
        assert!(close(s.lr(60), 1e-4 + 0.9e-3 * 0.5));
        assert!(close(
            s.lr(35),
            1e-4 + 0.9e-3 * 0.5 * (1.0 + (0.25 * std::f64::consts::PI).cos())
        ));
        assert!(close(s.lr(110), 1e-4));
        // Past the end (a resumed run with more iterations than planned) it stays at the floor.
        assert!(close(s.lr(500), 1e-4));
        for i in 11..111 {
            assert!(s.lr(i) < s.lr(i - 1));
        }
    }

    #[test]
    fn step_known_values() {
        let s = sched(LrDecay::Step);
        assert!(close(s.lr(54), 1e-3));
        assert!(close(s.lr(56), 1e-4)); // 56 / 111 >= 0.5
        assert!(close(s.lr(83), 1e-4));
        assert!(close(s.lr(84), 1e-5)); // 84 / 111 >= 0.75
    }

    #[test]
    fn bad_values_name_the_key() {
        assert!(
            LrSchedule::validate(1.5, &[], 0.1)
                .unwrap_err()
                .to_string()
                .contains("lr_final_fraction")
        );
        assert!(
            LrSchedule::validate(0.0, &[0.6, 0.5], 0.1)
                .unwrap_err()
                .to_string()
                .contains("lr_milestones")
        );
        assert!(
            LrSchedule::validate(0.0, &[1.0], 0.1)
                .unwrap_err()
                .to_string()
                .contains("lr_milestones")
        );
        assert!(
            LrSchedule::validate(0.0, &[0.5], 0.0)
                .unwrap_err()
                .to_string()
                .contains("lr_gamma")
        );
        LrSchedule::validate(0.0, &[0.5, 0.8], 0.1).unwrap();
    }
}
