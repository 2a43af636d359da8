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

/// One evaluation's table of the instances at `indices` (into `entries`, one per instance).
fn table(entries: &[ErrorEntry], indices: &[usize]) -> ErrorTable {
    let mut t = ErrorTable::new();
    for &i in indices {
        let e = &entries[i];
        t.push(e.class_id, e.visibility, e.predicted.then_some(e.errors));
    }
    t
}

/// The mean over a side's evaluations of their [`metrics`] on the instances at `indices`.
fn side_metrics(side: &[Vec<ErrorEntry>], indices: &[usize]) -> [f64; 3] {
    let mut sum = [0.0; 3];
    for entries in side {
        for (total, m) in sum.iter_mut().zip(metrics(&table(entries, indices))) {
            *total += m;
        }
    }
    sum.map(|x| x / side.len() as f64)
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
    let replicates = Replicates {
        scenes: pairs.iter().map(|p| p.scene).collect(),
        a: vec![pairs.iter().map(|p| p.a).collect()],
        b: vec![pairs.iter().map(|p| p.b).collect()],
    };
    compare_replicates(&replicates, resamples, seed)
}

/// The same instances evaluated several times on each side: A's and B's evaluations (networks
/// trained with different seeds, say), each listing the instances in the same order.
#[derive(Debug, Clone, PartialEq)]
pub struct Replicates {
    /// The scene of each instance (the resampling unit).
    pub scenes: Vec<u32>,
    /// A's evaluations: `a[r][i]` is evaluation `r`'s errors of instance `i`.
    pub a: Vec<Vec<ErrorEntry>>,
    /// B's evaluations, as `a`.
    pub b: Vec<Vec<ErrorEntry>>,
}

impl Replicates {
    /// The instances (of every evaluation) for which `keep` holds of A's first evaluation's
    /// entry.
    pub fn filter(&self, keep: impl Fn(&ErrorEntry) -> bool) -> Replicates {
        let kept: Vec<usize> = (0..self.scenes.len())
            .filter(|&i| self.a.first().is_some_and(|a| keep(&a[i])))
            .collect();
        let pick = |side: &[Vec<ErrorEntry>]| -> Vec<Vec<ErrorEntry>> {
            side.iter()
                .map(|e| kept.iter().map(|&i| e[i]).collect())
                .collect()
        };
        Replicates {
            scenes: kept.iter().map(|&i| self.scenes[i]).collect(),
            a: pick(&self.a),
            b: pick(&self.b),
        }
    }
}

/// Compares the mean of A's evaluations with the mean of B's: each metric is averaged over a
/// side's evaluations, on all the instances and in every scene resample (the same scenes drawn
/// for every evaluation, so the comparison stays paired). The interval covers the choice of
/// scenes, not of the replicates (training seeds are not resampled). With one evaluation a side
/// this is [`compare`]. With no instances, or a side without evaluations, every value is NaN.
pub fn compare_replicates(r: &Replicates, resamples: usize, seed: u64) -> GroupComparison {
    let mut by_scene: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, &s) in r.scenes.iter().enumerate() {
        by_scene.entry(s).or_default().push(i);
    }
    let scenes: Vec<&Vec<usize>> = by_scene.values().collect();
    let empty = r.scenes.is_empty() || r.a.is_empty() || r.b.is_empty();
    let all: Vec<usize> = (0..r.scenes.len()).collect();
    let (ma, mb) = if empty {
        ([f64::NAN; 3], [f64::NAN; 3])
    } else {
        (side_metrics(&r.a, &all), side_metrics(&r.b, &all))
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut diffs: [Vec<f64>; 3] = Default::default();
    if !empty {
        for _ in 0..resamples {
            let drawn: Vec<usize> = (0..scenes.len())
                .flat_map(|_| scenes[rng.random_range(0..scenes.len())])
                .copied()
                .collect();
            let (xa, xb) = (side_metrics(&r.a, &drawn), side_metrics(&r.b, &drawn));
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
        instances: r.scenes.len(),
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

    /// `pairs`' instances as [`Replicates`] with A's evaluations `a` (errors by scene) and B's.
    fn replicates(scenes: u32, a: &[&dyn Fn(u32) -> f64], b: &dyn Fn(u32) -> f64) -> Replicates {
        let side = |f: &dyn Fn(u32) -> f64| -> Vec<ErrorEntry> {
            pairs(scenes, f, |_| 0.0).iter().map(|p| p.a).collect()
        };
        Replicates {
            scenes: pairs(scenes, |_| 0.0, |_| 0.0)
                .iter()
                .map(|p| p.scene)
                .collect(),
            a: a.iter().map(|f| side(*f)).collect(),
            b: vec![side(b)],
        }
    }

    #[test]
    fn replicates_are_averaged_and_one_replicate_is_the_plain_comparison() {
        let (good, bad) = (
            |s: u32| 0.01 + 0.002 * s as f64,
            |s: u32| 0.05 - 0.001 * s as f64,
        );
        let b = |_: u32| 0.03;
        // One evaluation a side: exactly `compare`, intervals included.
        let one = compare_replicates(&replicates(12, &[&good], &b), 300, 4);
        assert_eq!(one, compare(&pairs(12, good, b), 300, 4));
        // Two: the point values are the means of the two plain comparisons'.
        let (ca, cb) = (
            compare(&pairs(12, good, b), 300, 4),
            compare(&pairs(12, bad, b), 300, 4),
        );
        let two = compare_replicates(&replicates(12, &[&good, &bad], &b), 300, 4);
        for (d, da, db) in [
            (two.class_mean, ca.class_mean, cb.class_mean),
            (two.pooled, ca.pooled, cb.pooled),
            (
                two.add_s_class_mean,
                ca.add_s_class_mean,
                cb.add_s_class_mean,
            ),
        ] {
            assert!((d.a - (da.a + db.a) / 2.0).abs() < 1e-9, "{d:?}");
            assert!((d.difference - (da.difference + db.difference) / 2.0).abs() < 1e-9);
            assert!(d.low <= d.difference && d.difference <= d.high, "{d:?}");
        }
        // The same evaluation twice is that evaluation once.
        let twice = compare_replicates(&replicates(12, &[&good, &good], &b), 300, 4);
        assert_eq!(twice.pooled, one.pooled);
        // Filtering keeps every evaluation's entries of the kept instances.
        let r = replicates(12, &[&good, &bad], &b);
        let low = r.filter(|e| e.class_id == 2);
        assert_eq!((low.scenes.len(), low.a.len(), low.a[1].len()), (12, 2, 12));
        assert!(low.a[1].iter().all(|e| e.class_id == 2));
        assert!(
            compare_replicates(&low.filter(|_| false), 10, 0)
                .pooled
                .a
                .is_nan()
        );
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
