//! The error table: the pose errors of a set of evaluated instances, grouped per class and per
//! visibility bin, with the YCB-Video summary of each group (ADD(-S) / ADD-S / ADD AUC up to
//! 0.1 m, the < 2 cm rate, rotation and translation error medians, near-symmetry flips). The
//! one aggregation behind training validation, `eval`, `refine-eval` and `run`.
//!
//! Two means exist and both are used by the paper's protocol: the **class mean** (Table 1 and 2:
//! the AUC of each class, then their mean; validation and `eval`) and the **pooled** summary
//! over all instances (`refine-eval`'s visibility bins, `run`'s spawned objects).

use std::collections::BTreeMap;

use crate::metrics::{AUC_MAX_THRESHOLD, PoseErrors, SUCCESS_THRESHOLD, success_rate, vocap_auc};

/// Rotation error below which a prediction counts as a "good rotation", degrees.
pub const GOOD_ROTATION_DEG: f64 = 15.0;
/// Visibility below which an instance counts as heavily occluded (paper Table 2).
pub const OCCLUDED_VISIBILITY: f64 = 0.3;

/// One evaluated target instance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorEntry {
    /// Class of the instance.
    pub class_id: u32,
    /// Visible fraction in [0, 1] (NaN when unknown).
    pub visibility: f64,
    /// The errors of the prediction ([`PoseErrors::MISSED`] for a missed detection).
    pub errors: PoseErrors,
    /// Whether a prediction was made (false: missed).
    pub predicted: bool,
}

/// The summary of a group of instances. AUCs and rates in percent; medians over the
/// predictions made (NaN when none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupSummary {
    /// Instances in the group.
    pub instances: usize,
    /// Of them, instances without a prediction.
    pub missed: usize,
    /// ADD(-S) AUC (VOCap, 0-10 cm), percent.
    pub auc_add_or_add_s: f64,
    /// ADD-S AUC, percent.
    pub auc_add_s: f64,
    /// ADD AUC, percent.
    pub auc_add: f64,
    /// Percentage of ADD(-S) below [`SUCCESS_THRESHOLD`] (2 cm).
    pub below_2cm: f64,
    /// How many ADD(-S) are below [`SUCCESS_THRESHOLD`] (for a class mean: the total).
    pub below_2cm_count: usize,
    /// Median geodesic rotation error, degrees.
    pub rotation_deg_median: f64,
    /// Percentage of predictions with rotation error below [`GOOD_ROTATION_DEG`].
    pub rotation_below_15deg: f64,
    /// Median translation error, millimetres.
    pub translation_mm_median: f64,
    /// Percentage of predictions that are near-symmetry flips
    /// ([`PoseErrors::is_near_symmetry_flip`]).
    pub flips: f64,
}

/// Pose errors of evaluated instances, in the order they were added.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ErrorTable {
    entries: Vec<ErrorEntry>,
}

impl ErrorTable {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one instance: `errors` of its prediction, or `None` for a missed detection (it
    /// counts with infinite errors).
    pub fn push(&mut self, class_id: u32, visibility: f64, errors: Option<PoseErrors>) {
        self.entries.push(ErrorEntry {
            class_id,
            visibility,
            errors: errors.unwrap_or(PoseErrors::MISSED),
            predicted: errors.is_some(),
        });
    }

    /// Every instance, in the order pushed.
    pub fn entries(&self) -> &[ErrorEntry] {
        &self.entries
    }

    /// Number of instances.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the table has no instance.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The entries accepted by `keep`, in order.
    pub fn filter(&self, keep: impl Fn(&ErrorEntry) -> bool) -> Self {
        Self {
            entries: self.entries.iter().copied().filter(|e| keep(e)).collect(),
        }
    }

    /// The entries below `visibility` (heavily occluded: 0.3 in the paper's Table 2).
    pub fn below_visibility(&self, visibility: f64) -> Self {
        self.filter(|e| e.visibility < visibility)
    }

    /// The entries of visibility bin `bin` of `bins` equal bins over [0, 1] (a visibility of 1
    /// falls in the last bin).
    pub fn visibility_bin(&self, bin: usize, bins: usize) -> Self {
        self.filter(|e| visibility_bin(e.visibility, bins) == bin)
    }

    /// One list of a distance of every entry, in order (e.g. `|e| e.add_or_add_s`).
    pub fn distances(&self, f: impl Fn(&PoseErrors) -> f64) -> Vec<f64> {
        self.entries.iter().map(|e| f(&e.errors)).collect()
    }

    /// The summary pooled over all entries.
    pub fn summary(&self) -> GroupSummary {
        let a = self.distances(|e| e.add_or_add_s);
        let made: Vec<&PoseErrors> = self
            .entries
            .iter()
            .filter(|e| e.predicted)
            .map(|e| &e.errors)
            .collect();
        let share_of = |made: &[&PoseErrors], f: &dyn Fn(&PoseErrors) -> bool| {
            if made.is_empty() {
                f64::NAN
            } else {
                100.0 * made.iter().filter(|e| f(e)).count() as f64 / made.len() as f64
            }
        };
        let share = |f: &dyn Fn(&PoseErrors) -> bool| share_of(&made, f);
        // A symmetric object's rotation is defined only up to its symmetry: its geodesic error
        // says nothing (a foam brick turned by 180 degrees is the same brick), so the rotation
        // columns count asymmetric objects only (not applicable, NaN, for a symmetric class).
        let asymmetric: Vec<&PoseErrors> = made.iter().copied().filter(|e| !e.symmetric).collect();
        GroupSummary {
            instances: self.entries.len(),
            missed: self.entries.iter().filter(|e| !e.predicted).count(),
            auc_add_or_add_s: 100.0 * vocap_auc(&a, AUC_MAX_THRESHOLD),
            auc_add_s: 100.0 * vocap_auc(&self.distances(|e| e.add_s), AUC_MAX_THRESHOLD),
            auc_add: 100.0 * vocap_auc(&self.distances(|e| e.add), AUC_MAX_THRESHOLD),
            below_2cm: 100.0 * success_rate(&a, SUCCESS_THRESHOLD),
            below_2cm_count: a.iter().filter(|&&e| e < SUCCESS_THRESHOLD).count(),
            rotation_deg_median: median(asymmetric.iter().map(|e| e.rotation_deg).collect()),
            rotation_below_15deg: share_of(&asymmetric, &|e| e.rotation_deg < GOOD_ROTATION_DEG),
            translation_mm_median: median(made.iter().map(|e| 1000.0 * e.translation).collect()),
            flips: share(&|e| e.is_near_symmetry_flip()),
        }
    }

    /// The summary of each class present, by ascending class id.
    pub fn per_class(&self) -> Vec<(u32, GroupSummary)> {
        let mut by_class: BTreeMap<u32, ErrorTable> = BTreeMap::new();
        for e in &self.entries {
            by_class.entry(e.class_id).or_default().entries.push(*e);
        }
        by_class
            .into_iter()
            .map(|(c, t)| (c, t.summary()))
            .collect()
    }

    /// The class mean (paper Tables 1-2): each metric averaged over the classes present; the
    /// medians and shares over the classes where they are known. Counts are totals.
    pub fn class_mean(&self) -> GroupSummary {
        class_mean(&self.per_class())
    }
}

/// The mean over classes of per-class summaries (see [`ErrorTable::class_mean`]).
pub fn class_mean(rows: &[(u32, GroupSummary)]) -> GroupSummary {
    let k = rows.len().max(1) as f64;
    let mean = |f: fn(&GroupSummary) -> f64| rows.iter().map(|(_, r)| f(r)).sum::<f64>() / k;
    let known = |f: fn(&GroupSummary) -> f64| finite_mean(rows.iter().map(|(_, r)| f(r)));
    GroupSummary {
        instances: rows.iter().map(|(_, r)| r.instances).sum(),
        missed: rows.iter().map(|(_, r)| r.missed).sum(),
        auc_add_or_add_s: mean(|r| r.auc_add_or_add_s),
        auc_add_s: mean(|r| r.auc_add_s),
        auc_add: mean(|r| r.auc_add),
        below_2cm: mean(|r| r.below_2cm),
        below_2cm_count: rows.iter().map(|(_, r)| r.below_2cm_count).sum(),
        rotation_deg_median: known(|r| r.rotation_deg_median),
        rotation_below_15deg: known(|r| r.rotation_below_15deg),
        translation_mm_median: known(|r| r.translation_mm_median),
        flips: known(|r| r.flips),
    }
}

/// The bin of `visibility` among `bins` equal bins over [0, 1]; 1 (and above) falls in the last.
pub fn visibility_bin(visibility: f64, bins: usize) -> usize {
    ((visibility * bins as f64) as usize).min(bins.saturating_sub(1))
}

/// Median of the finite values (NaN when there are none).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Mean of the finite values (NaN when there are none).
fn finite_mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errors(add: f64, add_s: f64, symmetric: bool, rotation_deg: f64) -> PoseErrors {
        PoseErrors {
            add,
            add_s,
            add_or_add_s: if symmetric { add_s } else { add },
            rotation_deg,
            translation: add,
            symmetric,
        }
    }

    /// Class 1: errors 0 and 0.05 m plus a miss; class 2: one 0.2 m error. Hand-computed (VOCap:
    /// right-endpoint sums of the running precision): {0, 0.05, inf} up to 0.1 m gives
    /// (0.05 * 2/3 + 0.05 * 2/3) / 0.1 = 66.7%; {0.2}, beyond the maximum, 0%.
    fn hand_made() -> ErrorTable {
        let mut t = ErrorTable::new();
        t.push(1, 0.9, Some(errors(0.0, 0.0, false, 1.0)));
        t.push(1, 0.2, Some(errors(0.05, 0.001, false, 170.0)));
        t.push(1, 0.1, None);
        t.push(2, 0.5, Some(errors(0.2, 0.2, true, 10.0)));
        t
    }

    #[test]
    fn class_mean_and_pooled_summaries_have_the_hand_computed_values() {
        let t = hand_made();
        let rows = t.per_class();
        assert_eq!(rows.len(), 2);
        let (c1, s1) = rows[0];
        assert_eq!((c1, s1.instances, s1.missed), (1, 3, 1));
        assert!((s1.auc_add_or_add_s - 200.0 / 3.0).abs() < 1e-9, "{s1:?}");
        assert!((s1.below_2cm - 100.0 / 3.0).abs() < 1e-9);
        assert_eq!(s1.below_2cm_count, 1);
        // Medians over the two predictions made; one of them is a flip (170 deg, ADD-S 1 mm).
        assert!((s1.rotation_deg_median - 85.5).abs() < 1e-9);
        assert!((s1.rotation_below_15deg - 50.0).abs() < 1e-9);
        assert!((s1.flips - 50.0).abs() < 1e-9);
        assert!((s1.translation_mm_median - 25.0).abs() < 1e-9);
        let (c2, s2) = rows[1];
        assert_eq!((c2, s2.instances, s2.missed), (2, 1, 0));
        assert_eq!(s2.auc_add_or_add_s, 0.0);
        // Class 2 is symmetric: its rotation error (10 deg) means nothing and is not reported;
        // its flips still are.
        assert!(
            s2.rotation_deg_median.is_nan() && s2.rotation_below_15deg.is_nan(),
            "{s2:?}"
        );
        assert_eq!(s2.flips, 0.0);

        // Class mean: (66.7 + 0) / 2; counts are totals.
        let m = t.class_mean();
        assert!((m.auc_add_or_add_s - 100.0 / 3.0).abs() < 1e-9);
        assert_eq!((m.instances, m.missed), (4, 1));
        // Pooled: {0, 0.05, inf, 0.2} -> (0.05 * 2/4 + 0.05 * 2/4) / 0.1 = 50%.
        let p = t.summary();
        assert!((p.auc_add_or_add_s - 50.0).abs() < 1e-9, "{p:?}");
        // The pooled rotation columns over the asymmetric predictions only (1 and 170 deg).
        assert!((p.rotation_deg_median - 85.5).abs() < 1e-9, "{p:?}");
        // The class mean of the rotation median over the classes where it applies (class 1).
        assert!((m.rotation_deg_median - 85.5).abs() < 1e-9, "{m:?}");
        assert_ne!(p.auc_add_or_add_s, m.auc_add_or_add_s);
    }

    #[test]
    fn visibility_filters_and_bins_split_the_entries() {
        let t = hand_made();
        assert_eq!(t.below_visibility(0.3).len(), 2);
        let bins: Vec<usize> = (0..5).map(|b| t.visibility_bin(b, 5).len()).collect();
        assert_eq!(bins, vec![1, 1, 1, 0, 1]);
        assert_eq!(visibility_bin(1.0, 5), 4);
        assert_eq!(visibility_bin(0.19999, 5), 0);
        // An empty group: zero AUC, unknown medians.
        let empty = t.filter(|_| false).summary();
        assert_eq!((empty.instances, empty.auc_add_or_add_s), (0, 0.0));
        assert!(empty.rotation_deg_median.is_nan());
    }
}
