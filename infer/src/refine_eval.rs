//! The refinement comparison of paper Figure 9 (`morefusion refine-eval`): every method of
//! [`Method::ALL`] refines the same hypotheses of each frame, and the ADD(-S) AUC, pooled over
//! instances, is reported per visibility bin, with the mean errors and the seconds per frame;
//! then per class, with the class mean of paper Tables 1-2 and the heavily occluded instances,
//! so that a refined network reads against `eval`'s tables.

use burn::tensor::Device;
use morefusion_data::csv_table::csv_text;
use morefusion_data::error_table::{ErrorTable, GroupSummary, OCCLUDED_VISIBILITY};
use morefusion_data::frame::Frame;
use morefusion_data::metrics::PoseErrors;
use morefusion_data::models::ModelSet;
use morefusion_predict::{Outcome, Predictor};
use serde_json::json;

use crate::refine::{Hypothesis, IccModels, Method, RefineConfig, perturb, refine_frame};

/// Visibility bins of paper Figure 9 (0-0.2, ..., 0.8-1).
pub const VISIBILITY_BINS: usize = 5;

/// Where the hypotheses to refine come from.
pub enum HypothesisSource<'a> {
    /// A trained network's single-view poses.
    Network(&'a Predictor),
    /// The true poses, each translation axis disturbed by up to `translation` metres and
    /// rotated by `rotation_deg` degrees ([`perturb`]).
    PerturbedTruth {
        /// Largest translation error per axis, metres.
        translation: f64,
        /// Rotation error, degrees.
        rotation_deg: f64,
        /// The noise's generator.
        rng: Box<rand_chacha::ChaCha8Rng>,
    },
}

impl HypothesisSource<'_> {
    /// The hypotheses of the target instances of `frame`: labelled, of a class in `models` (and
    /// in `classes` unless empty), with some visibility.
    pub fn hypotheses(
        &mut self,
        frame: &Frame,
        models: &ModelSet,
        classes: &[u32],
    ) -> Vec<Hypothesis> {
        let targets: Vec<_> = frame
            .instances
            .iter()
            .filter(|x| {
                x.class_id > 0
                    && models.get(x.class_id).is_some()
                    && x.visibility.unwrap_or(1.0) > 0.0
                    && (classes.is_empty() || classes.contains(&x.class_id))
            })
            .collect();
        match self {
            Self::Network(p) => p
                .predict_frame(frame)
                .into_iter()
                .filter_map(|o| match o {
                    Outcome::Predicted(p) => Some(Hypothesis {
                        instance_id: p.instance_id,
                        class_id: p.class_id,
                        pose: p.pose,
                    }),
                    Outcome::Skipped { .. } => None,
                })
                .filter(|h| targets.iter().any(|t| t.id == h.instance_id))
                .collect(),
            Self::PerturbedTruth {
                translation,
                rotation_deg,
                rng,
            } => targets
                .iter()
                .map(|t| Hypothesis {
                    instance_id: t.id,
                    class_id: t.class_id,
                    pose: perturb(&t.cad_to_cam, *translation, *rotation_deg, rng.as_mut()),
                })
                .collect(),
        }
    }
}

/// The errors and times of every method over the frames seen so far.
pub struct MethodComparison {
    /// Per method of [`Method::ALL`].
    errors: Vec<ErrorTable>,
    seconds: Vec<f64>,
    frames: usize,
}

/// One row of the comparison: a visibility bin, or all instances.
pub struct BinRow {
    /// Visibility range; `(0, 1)` with `all` for the row of every instance.
    pub lo: f64,
    /// Upper end of the visibility range.
    pub hi: f64,
    /// Whether this is the row of every instance.
    pub all: bool,
    /// Instances in the bin.
    pub instances: usize,
    /// ADD(-S) AUC per method of [`Method::ALL`], pooled over the bin's instances.
    pub auc: Vec<f64>,
}

/// What a row of [`MethodComparison::class_rows`] covers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClassGroup {
    /// The instances of one class.
    Class(u32),
    /// The mean of the classes' AUCs (paper Tables 1-2).
    ClassMean,
    /// Every instance at once.
    Pooled,
    /// The class mean over the instances below [`OCCLUDED_VISIBILITY`] (paper Table 2).
    OccludedClassMean,
    /// The instances below [`OCCLUDED_VISIBILITY`] at once.
    OccludedPooled,
}

impl ClassGroup {
    /// The row's label; `name` names a class id.
    pub fn label(self, name: &dyn Fn(u32) -> String) -> String {
        match self {
            Self::Class(c) => format!("{c:02} {}", name(c)),
            Self::ClassMean => "class mean".into(),
            Self::Pooled => "pooled".into(),
            Self::OccludedClassMean => format!("class mean, visibility < {OCCLUDED_VISIBILITY}"),
            Self::OccludedPooled => format!("pooled, visibility < {OCCLUDED_VISIBILITY}"),
        }
    }

    /// A key for `summary.json` and the CSV: the class id, or the group's name.
    pub fn key(self) -> String {
        match self {
            Self::Class(c) => c.to_string(),
            Self::ClassMean => "class_mean".into(),
            Self::Pooled => "pooled".into(),
            Self::OccludedClassMean => "occluded_class_mean".into(),
            Self::OccludedPooled => "occluded_pooled".into(),
        }
    }
}

/// One row of the per-class comparison.
pub struct ClassRow {
    /// The instances the row covers.
    pub group: ClassGroup,
    /// Instances in the row (for a class mean: the total).
    pub instances: usize,
    /// ADD(-S) AUC per method of [`Method::ALL`].
    pub auc: Vec<f64>,
    /// ADD-S AUC per method of [`Method::ALL`].
    pub auc_add_s: Vec<f64>,
}

impl Default for MethodComparison {
    fn default() -> Self {
        Self::new()
    }
}

impl MethodComparison {
    /// An empty comparison.
    pub fn new() -> Self {
        Self {
            errors: vec![ErrorTable::new(); Method::ALL.len()],
            seconds: vec![0.0; Method::ALL.len()],
            frames: 0,
        }
    }

    /// Refines `hyps` of `frame` with every method and records the errors against the truth.
    /// Hypotheses of instances or classes the frame or `models` lack are an error.
    pub fn add_frame(
        &mut self,
        frame: &Frame,
        hyps: &[Hypothesis],
        models: &ModelSet,
        icc_models: &mut IccModels,
        cfg: &RefineConfig,
        device: &Device,
    ) -> morefusion_data::Result<()> {
        for (mi, method) in Method::ALL.iter().enumerate() {
            let t = std::time::Instant::now();
            let (poses, _) = refine_frame(frame, hyps, models, icc_models, *method, cfg, device);
            self.seconds[mi] += t.elapsed().as_secs_f64();
            for (h, pose) in hyps.iter().zip(&poses) {
                let inst = frame
                    .instances
                    .iter()
                    .find(|x| x.id == h.instance_id)
                    .ok_or_else(|| {
                        morefusion_data::DataError::invalid(format!(
                            "{}: no instance {} to compare hypothesis with",
                            frame.id, h.instance_id
                        ))
                    })?;
                let m = models.require(h.class_id)?;
                let pe = PoseErrors::compute(&m.points, &inst.cad_to_cam, pose, m.class.symmetric);
                self.errors[mi].push(h.class_id, inst.visibility.unwrap_or(1.0), Some(pe));
            }
        }
        self.frames += 1;
        Ok(())
    }

    /// Frames compared.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The [`VISIBILITY_BINS`] bins, then the row of all instances.
    pub fn rows(&self) -> Vec<BinRow> {
        (0..=VISIBILITY_BINS)
            .map(|b| {
                let all = b == VISIBILITY_BINS;
                let group = |t: &ErrorTable| {
                    if all {
                        t.clone()
                    } else {
                        t.visibility_bin(b, VISIBILITY_BINS)
                    }
                };
                let (lo, hi) = if all {
                    (0.0, 1.0)
                } else {
                    let n = VISIBILITY_BINS as f64;
                    (b as f64 / n, (b + 1) as f64 / n)
                };
                BinRow {
                    lo,
                    hi,
                    all,
                    instances: group(&self.errors[0]).len(),
                    auc: self
                        .errors
                        .iter()
                        .map(|t| group(t).summary().auc_add_or_add_s)
                        .collect(),
                }
            })
            .collect()
    }

    /// Each class present (ascending id), then the class mean, the pooled row, and the two
    /// again over the instances below [`OCCLUDED_VISIBILITY`] (where there are any).
    pub fn class_rows(&self) -> Vec<ClassRow> {
        let row = |group: ClassGroup, summary: &dyn Fn(&ErrorTable) -> GroupSummary| {
            let s: Vec<GroupSummary> = self.errors.iter().map(summary).collect();
            ClassRow {
                group,
                instances: s[0].instances,
                auc: s.iter().map(|s| s.auc_add_or_add_s).collect(),
                auc_add_s: s.iter().map(|s| s.auc_add_s).collect(),
            }
        };
        let mut rows: Vec<ClassRow> = self.errors[0]
            .per_class()
            .into_iter()
            .map(|(c, _)| {
                row(ClassGroup::Class(c), &|t| {
                    t.filter(|e| e.class_id == c).summary()
                })
            })
            .collect();
        if rows.is_empty() {
            return rows;
        }
        rows.push(row(ClassGroup::ClassMean, &|t| t.class_mean()));
        rows.push(row(ClassGroup::Pooled, &|t| t.summary()));
        if !self.errors[0]
            .below_visibility(OCCLUDED_VISIBILITY)
            .is_empty()
        {
            rows.push(row(ClassGroup::OccludedClassMean, &|t| {
                t.below_visibility(OCCLUDED_VISIBILITY).class_mean()
            }));
            rows.push(row(ClassGroup::OccludedPooled, &|t| {
                t.below_visibility(OCCLUDED_VISIBILITY).summary()
            }));
        }
        rows
    }

    /// The per-class table of `refine.md`: ADD(-S) AUC of each method, then ADD-S AUC.
    pub fn class_markdown(&self, name: &dyn Fn(u32) -> String) -> String {
        let mut md = String::from("| class | instances |");
        for metric in ["ADD(-S)", "ADD-S"] {
            for m in Method::ALL {
                md.push_str(&format!(" {} {metric} |", m.name()));
            }
        }
        md.push_str("\n|---|---:|");
        md.push_str(&"---:|".repeat(2 * Method::ALL.len()));
        md.push('\n');
        for r in self.class_rows() {
            let label = match r.group {
                ClassGroup::Class(_) => r.group.label(name),
                _ => format!("**{}**", r.group.label(name)),
            };
            md.push_str(&format!("| {label} | {} |", r.instances));
            for v in r.auc.iter().chain(&r.auc_add_s) {
                md.push_str(&format!(" {v:.1} |"));
            }
            md.push('\n');
        }
        md
    }

    /// `refine_classes.csv`: one line per row of [`Self::class_rows`], ADD(-S) then ADD-S AUC
    /// per method.
    pub fn class_csv(&self) -> String {
        let mut header = vec!["group".to_string(), "instances".to_string()];
        for metric in ["add_or_add_s", "add_s"] {
            for m in Method::ALL {
                header.push(format!("{}_{metric}", m.name()));
            }
        }
        let header: Vec<&str> = header.iter().map(String::as_str).collect();
        csv_text(
            &header,
            self.class_rows().iter().map(|r| {
                [r.group.key(), r.instances.to_string()]
                    .into_iter()
                    .chain(r.auc.iter().chain(&r.auc_add_s).map(|v| format!("{v:.3}")))
                    .collect::<Vec<_>>()
            }),
        )
    }

    /// `summary.json`'s `classes`: per row of [`Self::class_rows`], its key, instances and,
    /// per method, the ADD(-S) and ADD-S AUC.
    pub fn classes_json(&self) -> serde_json::Value {
        self.class_rows()
            .into_iter()
            .map(|r| {
                let methods: serde_json::Map<String, serde_json::Value> = Method::ALL
                    .iter()
                    .enumerate()
                    .map(|(mi, m)| {
                        (
                            m.name().to_string(),
                            json!({"auc": r.auc[mi], "auc_add_s": r.auc_add_s[mi]}),
                        )
                    })
                    .collect();
                json!({"group": r.group.key(), "instances": r.instances, "methods": methods})
            })
            .collect()
    }

    fn seconds_per_frame(&self, mi: usize) -> f64 {
        self.seconds[mi] / self.frames.max(1) as f64
    }

    /// Mean ADD and ADD(-S) of method `mi`, millimetres.
    fn mean_mm(&self, mi: usize) -> (f64, f64) {
        let mean = |v: Vec<f64>| 1e3 * v.iter().sum::<f64>() / v.len().max(1) as f64;
        (
            mean(self.errors[mi].distances(|e| e.add)),
            mean(self.errors[mi].distances(|e| e.add_or_add_s)),
        )
    }

    /// `refine.md`: the table by visibility, seconds per frame and mean errors, then the
    /// per-class table ([`Self::class_markdown`]); `title` is its first line, `name` names a
    /// class id.
    pub fn markdown(&self, title: &str, name: &dyn Fn(u32) -> String) -> String {
        let mut md = format!("{title}\n\n| visibility | instances |");
        for m in Method::ALL {
            md.push_str(&format!(" {} |", m.name()));
        }
        md.push_str("\n|---|---:|");
        md.push_str(&"---:|".repeat(Method::ALL.len()));
        md.push('\n');
        for r in self.rows() {
            let label = if r.all {
                "all".to_string()
            } else {
                format!("{:.1}-{:.1}", r.lo, r.hi)
            };
            md.push_str(&format!("| {label} | {} |", r.instances));
            for auc in &r.auc {
                md.push_str(&format!(" {auc:.1} |"));
            }
            md.push('\n');
        }
        md.push_str("\nSeconds per frame:");
        for (mi, m) in Method::ALL.iter().enumerate() {
            md.push_str(&format!(" {} {:.2};", m.name(), self.seconds_per_frame(mi)));
        }
        md.push_str("\nMean ADD / ADD(-S), mm:");
        for (mi, m) in Method::ALL.iter().enumerate() {
            let (add, add_or_add_s) = self.mean_mm(mi);
            md.push_str(&format!(" {} {add:.1} / {add_or_add_s:.1};", m.name()));
        }
        md.push_str("\n\nBy class (AUC; the class mean as in paper Tables 1-2):\n\n");
        md.push_str(&self.class_markdown(name));
        md
    }

    /// `refine.csv`: one line per row of [`Self::rows`].
    pub fn csv(&self) -> String {
        let mut header = vec!["visibility_lo", "visibility_hi", "instances"];
        header.extend(Method::ALL.iter().map(|m| m.name()));
        csv_text(
            &header,
            self.rows().iter().map(|r| {
                [r.lo.to_string(), r.hi.to_string(), r.instances.to_string()]
                    .into_iter()
                    .chain(r.auc.iter().map(|auc| format!("{auc:.3}")))
                    .collect::<Vec<_>>()
            }),
        )
    }

    /// Per method: AUC overall, mean errors, seconds per frame (`summary.json`'s `methods`).
    pub fn methods_json(&self) -> serde_json::Value {
        Method::ALL
            .iter()
            .enumerate()
            .map(|(mi, m)| {
                let (add, add_or_add_s) = self.mean_mm(mi);
                json!({
                    "method": m.name(),
                    "instances": self.errors[mi].len(),
                    "auc": self.errors[mi].summary().auc_add_or_add_s,
                    "mean_add_mm": add,
                    "mean_add_or_add_s_mm": add_or_add_s,
                    "seconds_per_frame": self.seconds_per_frame(mi),
                })
            })
            .collect()
    }

    /// Per method, `(bin centre, AUC)` of the non-empty bins: the curves of Figure 9.
    pub fn curves(&self) -> Vec<(&'static str, Vec<(f64, f64)>)> {
        let rows = self.rows();
        Method::ALL
            .iter()
            .enumerate()
            .map(|(mi, m)| {
                let points = rows
                    .iter()
                    .filter(|r| !r.all && r.instances > 0)
                    .map(|r| ((r.lo + r.hi) / 2.0, r.auc[mi]))
                    .collect();
                (m.name(), points)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errors(add: f64) -> PoseErrors {
        PoseErrors {
            add,
            add_s: add,
            add_or_add_s: add,
            rotation_deg: 0.0,
            translation: add,
            symmetric: false,
        }
    }

    /// Hand-made: "none" has an exact and a 20 cm pose below 0.2 visibility and an exact one
    /// above 0.8; every other method is exact everywhere. VOCap AUC (10 cm): 100 for an exact
    /// pose, 0 beyond 10 cm.
    #[test]
    fn tables_pool_the_instances_of_each_visibility_bin() {
        let mut c = MethodComparison::new();
        for (mi, t) in c.errors.iter_mut().enumerate() {
            let far = if mi == 0 { 0.2 } else { 0.0 };
            t.push(1, 0.1, Some(errors(0.0)));
            t.push(2, 0.15, Some(errors(far)));
            t.push(1, 0.9, Some(errors(0.0)));
        }
        c.seconds = vec![2.0, 4.0, 6.0, 8.0];
        c.frames = 2;
        let rows = c.rows();
        assert_eq!(rows.len(), VISIBILITY_BINS + 1);
        assert_eq!((rows[0].lo, rows[0].hi, rows[0].instances), (0.0, 0.2, 2));
        assert!((rows[0].auc[0] - 50.0).abs() < 1e-9 && (rows[0].auc[1] - 100.0).abs() < 1e-9);
        assert_eq!(rows[1].instances, 0);
        assert_eq!(
            (rows[4].instances, rows[5].all, rows[5].instances),
            (1, true, 3)
        );
        assert!((rows[5].auc[0] - 200.0 / 3.0).abs() < 1e-9);

        let csv = c.csv();
        assert_eq!(
            csv.lines().next(),
            Some("visibility_lo,visibility_hi,instances,none,icp,icc,icc+icp")
        );
        assert_eq!(
            csv.lines().nth(1),
            Some("0,0.2,2,50.000,100.000,100.000,100.000")
        );
        assert_eq!(
            csv.lines().last(),
            Some("0,1,3,66.667,100.000,100.000,100.000")
        );
        let md = c.markdown("title", &|id| format!("class{id}"));
        assert!(
            md.contains("| 0.0-0.2 | 2 | 50.0 | 100.0 | 100.0 | 100.0 |"),
            "{md}"
        );
        assert!(md.contains("| all | 3 | 66.7 |"), "{md}");
        assert!(
            md.contains("Seconds per frame: none 1.00; icp 2.00; icc 3.00; icc+icp 4.00;"),
            "{md}"
        );
        assert!(
            md.contains("none 66.7 / 66.7;"),
            "mean of 0, 200, 0 mm: {md}"
        );
        // Curves: only the non-empty bins, at their centres.
        let curves = c.curves();
        assert_eq!(curves[0].0, "none");
        assert_eq!(curves[0].1, vec![(0.1, 50.0), (0.9, 100.0)]);
        let methods = c.methods_json();
        assert_eq!(methods[3]["seconds_per_frame"], 4.0);
        assert_eq!(methods[0]["instances"], 3);

        // By class: "none" scores 100 on class 1 (two exact poses) and 0 on class 2 (20 cm), so
        // its class mean is 50 and its pooled AUC 200 / 3; below 0.3 visibility the exact
        // class-1 pose and the class-2 one: 50 either way.
        let rows = c.class_rows();
        let groups: Vec<ClassGroup> = rows.iter().map(|r| r.group).collect();
        assert_eq!(
            groups,
            vec![
                ClassGroup::Class(1),
                ClassGroup::Class(2),
                ClassGroup::ClassMean,
                ClassGroup::Pooled,
                ClassGroup::OccludedClassMean,
                ClassGroup::OccludedPooled,
            ]
        );
        let none: Vec<(usize, f64)> = rows.iter().map(|r| (r.instances, r.auc[0])).collect();
        let want = [
            (2, 100.0),
            (1, 0.0),
            (3, 50.0),
            (3, 200.0 / 3.0),
            (2, 50.0),
            (2, 50.0),
        ];
        for (got, want) in none.iter().zip(want) {
            assert_eq!(got.0, want.0);
            assert!((got.1 - want.1).abs() < 1e-9, "{none:?}");
        }
        assert!(rows.iter().all(|r| r.auc[1..] == [100.0; 3]));
        assert!(
            md.contains("| 02 class2 | 1 | 0.0 | 100.0 | 100.0 | 100.0 | 0.0 |"),
            "{md}"
        );
        assert!(md.contains("| **class mean** | 3 | 50.0 |"), "{md}");
        assert!(
            md.contains("| **pooled, visibility < 0.3** | 2 | 50.0 |"),
            "{md}"
        );
        let class_csv = c.class_csv();
        assert!(class_csv.starts_with("group,instances,none_add_or_add_s,"));
        assert!(
            class_csv.contains("\nclass_mean,3,50.000,100.000,"),
            "{class_csv}"
        );
        let classes = c.classes_json();
        assert_eq!(classes[4]["group"], "occluded_class_mean");
        assert_eq!(classes[0]["methods"]["icc+icp"]["auc"], 100.0);
    }

    /// No instance below 0.3 visibility: no occluded rows (no means of nothing); no instance
    /// at all: no rows.
    #[test]
    fn class_rows_leave_out_empty_groups() {
        let mut c = MethodComparison::new();
        assert!(c.class_rows().is_empty());
        for t in c.errors.iter_mut() {
            t.push(5, 0.9, Some(errors(0.01)));
        }
        let groups: Vec<ClassGroup> = c.class_rows().iter().map(|r| r.group).collect();
        assert_eq!(
            groups,
            vec![
                ClassGroup::Class(5),
                ClassGroup::ClassMean,
                ClassGroup::Pooled
            ]
        );
    }
}
