//! Paired comparison of two evaluations of the same instances (two networks, or one network with
//! two settings): the difference of their ADD(-S) / ADD-S AUCs with a bootstrap confidence
//! interval.
//!
//! The instances of one scene are not independent (the same objects seen from 15 cameras, the
//! same pile), so the bootstrap resamples **scenes** with replacement and keeps all of a drawn
//! scene's instances (a cluster bootstrap); both evaluations are resampled together (paired),
//! so what the frames have in common cancels in the difference. The interval is the percentile
//! interval of the resampled differences (Efron & Tibshirani, *An Introduction to the
//! Bootstrap*, 1993, §13.3).

use std::collections::BTreeMap;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error_table::{ErrorEntry, ErrorTable};

/// Coverage of the reported interval.
pub const CONFIDENCE: f64 = 0.95;

/// One instance as evaluated by A and by B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairedInstance {
    /// The scene the instance belongs to (the resampling unit).
    pub scene: u32,
    /// A's errors of the instance.
    pub a: ErrorEntry,
    /// B's errors of the same instance.
    pub b: ErrorEntry,
}

/// One metric of A and B, their difference, and its bootstrap interval. Percent (AUC points).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Difference {
    /// A's value on all the instances.
    pub a: f64,
    /// B's value on all the instances.
    pub b: f64,
    /// `a - b`.
    pub difference: f64,
    /// Lower end of the [`CONFIDENCE`] percentile interval of the difference.
    pub low: f64,
    /// Upper end of that interval.
    pub high: f64,
    /// Share of the resamples in which A is ahead (difference above 0), in [0, 1].
    pub a_ahead: f64,
}

/// The comparison of A and B on one group of instances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupComparison {
    /// Instances in the group.
    pub instances: usize,
    /// Scenes they come from.
    pub scenes: usize,
    /// ADD(-S) AUC, class mean (paper Tables 1-2).
    pub class_mean: Difference,
    /// ADD(-S) AUC pooled over the instances.
    pub pooled: Difference,
    /// ADD-S AUC, class mean.
    pub add_s_class_mean: Difference,
}

/// The three compared metrics of one evaluation: class-mean ADD(-S), pooled ADD(-S), class-mean
/// ADD-S AUC.
fn metrics(table: &ErrorTable) -> [f64; 3] {
    let mean = table.class_mean();
    [
        mean.auc_add_or_add_s,
        table.summary().auc_add_or_add_s,
        mean.auc_add_s,
    ]
}

fn tables<'a>(pairs: impl Iterator<Item = &'a PairedInstance>) -> (ErrorTable, ErrorTable) {
    let (mut a, mut b) = (ErrorTable::new(), ErrorTable::new());
    for p in pairs {
        for (table, e) in [(&mut a, &p.a), (&mut b, &p.b)] {
            table.push(e.class_id, e.visibility, e.predicted.then_some(e.errors));
        }
    }
    (a, b)
}

/// The `q` quantile of sorted values, interpolating between neighbouring order statistics.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let x = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x.fract());
    let next = sorted[(i + 1).min(sorted.len() - 1)];
    sorted[i] + f * (next - sorted[i])
}

/// Compares A and B on `pairs` with `resamples` scene resamples drawn from `seed` (the same
/// seed gives the same interval). With no pairs every value is NaN.
pub fn compare(pairs: &[PairedInstance], resamples: usize, seed: u64) -> GroupComparison {
    let mut by_scene: BTreeMap<u32, Vec<&PairedInstance>> = BTreeMap::new();
    for p in pairs {
        by_scene.entry(p.scene).or_default().push(p);
    }
    let scenes: Vec<&Vec<&PairedInstance>> = by_scene.values().collect();
    let (a, b) = tables(pairs.iter());
    let (ma, mb) = if pairs.is_empty() {
        ([f64::NAN; 3], [f64::NAN; 3])
    } else {
        (metrics(&a), metrics(&b))
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut diffs: [Vec<f64>; 3] = Default::default();
    if !scenes.is_empty() {
        for _ in 0..resamples {
            let drawn = (0..scenes.len()).flat_map(|_| scenes[rng.random_range(0..scenes.len())]);
            let (ra, rb) = tables(drawn.copied());
            let (xa, xb) = (metrics(&ra), metrics(&rb));
            for k in 0..3 {
                diffs[k].push(xa[k] - xb[k]);
            }
        }
    }
    let tail = (1.0 - CONFIDENCE) / 2.0;
    let difference = |k: usize| {
        let mut d = diffs[k].clone();
        d.sort_by(f64::total_cmp);
        Difference {
            a: ma[k],
            b: mb[k],
            difference: ma[k] - mb[k],
            low: quantile(&d, tail),
            high: quantile(&d, 1.0 - tail),
            a_ahead: if d.is_empty() {
                f64::NAN
            } else {
                d.iter().filter(|&&x| x > 0.0).count() as f64 / d.len() as f64
            },
        }
    };
    GroupComparison {
        instances: pairs.len(),
        scenes: scenes.len(),
        class_mean: difference(0),
        pooled: difference(1),
        add_s_class_mean: difference(2),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::PoseErrors;

    fn entry(class_id: u32, add: f64) -> ErrorEntry {
        ErrorEntry {
            class_id,
            visibility: 0.5,
            errors: PoseErrors {
                add,
                add_s: add,
                add_or_add_s: add,
                rotation_deg: 0.0,
                translation: 0.0,
                symmetric: false,
            },
            predicted: true,
        }
    }

    /// Scene `s` holds one instance of class 1 and one of class 2; A's errors are `a(s)`, B's
    /// `b(s)` (metres).
    fn pairs(scenes: u32, a: impl Fn(u32) -> f64, b: impl Fn(u32) -> f64) -> Vec<PairedInstance> {
        (0..scenes)
            .flat_map(|s| {
                [1, 2].map(|c| PairedInstance {
                    scene: s,
                    a: entry(c, a(s)),
                    b: entry(c, b(s)),
                })
            })
            .collect()
    }

    #[test]
    fn identical_evaluations_differ_by_zero_in_every_resample() {
        let p = pairs(10, |s| 0.005 * s as f64, |s| 0.005 * s as f64);
        let c = compare(&p, 200, 0);
        assert_eq!((c.instances, c.scenes), (20, 10));
        for d in [c.class_mean, c.pooled, c.add_s_class_mean] {
            assert_eq!(d.difference, 0.0);
            assert_eq!((d.low, d.high, d.a_ahead), (0.0, 0.0, 0.0));
        }
    }

    /// VOCap AUC (percent) of `n` equal errors `e` (metres): the right-endpoint sum of
    /// metrics::vocap_auc gives 1 - (e / 0.1) (1 - 1/n).
    fn equal_errors_auc(n: usize, e: f64) -> f64 {
        100.0 * (1.0 - e / 0.1 * (1.0 - 1.0 / n as f64))
    }

    #[test]
    fn known_values_and_a_constant_lead_give_a_tight_interval() {
        // 8 scenes: 8 instances per class, 16 in all. A: every error 0.02 m, B: 0.05 m. Every
        // resample has the same counts and errors, so the interval is the difference itself.
        let c = compare(&pairs(8, |_| 0.02, |_| 0.05), 100, 1);
        for (d, n) in [(c.class_mean, 8), (c.pooled, 16), (c.add_s_class_mean, 8)] {
            let (a, b) = (equal_errors_auc(n, 0.02), equal_errors_auc(n, 0.05));
            assert!((d.a - a).abs() < 1e-9 && (d.b - b).abs() < 1e-9, "{d:?}");
            assert!((d.difference - (a - b)).abs() < 1e-9);
            assert!((d.low - d.difference).abs() < 1e-9 && (d.high - d.difference).abs() < 1e-9);
            assert_eq!(d.a_ahead, 1.0);
        }
        assert!((c.class_mean.a - 82.5).abs() < 1e-9);
    }

    #[test]
    fn the_interval_holds_the_difference_and_widens_with_fewer_scenes() {
        // A is better on even scenes, B on odd ones: the difference depends on which scenes
        // are drawn.
        let a = |s: u32| if s.is_multiple_of(2) { 0.01 } else { 0.06 };
        let b = |_: u32| 0.04;
        let wide = compare(&pairs(6, a, b), 500, 0).pooled;
        let narrow = compare(&pairs(60, a, b), 500, 0).pooled;
        for d in [wide, narrow] {
            assert!(d.low < d.difference && d.difference < d.high, "{d:?}");
            assert!(d.a_ahead > 0.0 && d.a_ahead < 1.0);
        }
        assert!(narrow.high - narrow.low < wide.high - wide.low);
        // The same seed gives the same interval.
        assert_eq!(compare(&pairs(6, a, b), 500, 0).pooled, wide);
    }

    #[test]
    fn no_pairs_give_nan_not_a_panic() {
        let c = compare(&[], 100, 0);
        assert_eq!((c.instances, c.scenes), (0, 0));
        assert!(c.class_mean.difference.is_nan() && c.pooled.low.is_nan());
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let v = [0.0, 1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&v, 0.0), 0.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert!((quantile(&v, 0.625) - 2.5).abs() < 1e-12);
    }
}
