//! `morefusion eval`: single-view predictions over a split, the YCB-Video metrics per class
//! (ADD, ADD-S, ADD(-S) AUC up to 0.1 m, < 2 cm rate), for all instances and for the heavily
//! occluded ones (visibility < 0.3), as text, markdown, JSON, CSV, BOP results and AUC curves.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use morefusion_data::DataError;
use morefusion_data::error_table::{ErrorTable, GroupSummary, class_mean, median};
use morefusion_data::geometry::Pose;
use morefusion_data::metrics::{AUC_MAX_THRESHOLD, PoseErrors, accuracy_curve, vocap_auc};
use morefusion_data::models::ModelSet;
use morefusion_viz::plot::{LinePlot, PALETTE, Series};
use serde::{Deserialize, Serialize};

use crate::checkpoint::write_atomic;
use crate::source::FrameList;
use morefusion_predict::{Outcome, Predictor};

pub use morefusion_data::error_table::OCCLUDED_VISIBILITY;

/// The evaluation of one target instance.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct InstanceResult {
    /// Scene of the frame (BOP numbering).
    pub scene_id: u32,
    /// Image of the frame within its scene.
    pub image_id: u32,
    /// Instance id in the frame's label image.
    pub instance_id: u16,
    /// YCB-Video class id (1..=21).
    pub class_id: u32,
    /// Visible fraction (NaN when unknown; `null` in JSON).
    #[serde(deserialize_with = "morefusion_data::metrics::null_as_nan")]
    pub visibility: f64,
    /// Ground-truth pose, object to camera.
    #[serde(with = "morefusion_data::format::pose_rows")]
    pub truth: Pose,
    /// `None` for a missed detection.
    #[serde(default, with = "optional_pose")]
    pub prediction: Option<Pose>,
    /// Confidence of the chosen per-point pose (the network's `c`).
    pub confidence: f32,
    /// ADD, ADD-S, ADD(-S), rotation and translation errors (all infinite for a missed one).
    pub errors: PoseErrors,
    /// Seconds of inference for the whole image (BOP `time`).
    pub image_seconds: f64,
}

mod optional_pose {
    use morefusion_data::geometry::{Pose, pose_from_rows, pose_to_rows};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// `None` as `null`, a pose as its 4x4 rows.
    pub fn serialize<S: Serializer>(p: &Option<Pose>, s: S) -> Result<S::Ok, S::Error> {
        p.as_ref().map(pose_to_rows).serialize(s)
    }

    /// The inverse of [`serialize`], with the rigid-matrix check.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Pose>, D::Error> {
        let rows = Option::<[[f64; 4]; 4]>::deserialize(d)?;
        rows.map(|r| pose_from_rows(&r).map_err(serde::de::Error::custom))
            .transpose()
    }
}

/// Runs `predictor` over every frame of `list` (or the first `max_frames`); targets are the
/// object instances of `classes` (all when empty) with some visibility.
pub fn evaluate(
    predictor: &Predictor,
    list: &FrameList,
    classes: &[u32],
    max_frames: Option<usize>,
    progress: bool,
) -> Result<Vec<InstanceResult>, DataError> {
    let models = predictor.models();
    let n = max_frames.unwrap_or(usize::MAX).min(list.len());
    let bar = crate::progress::bar(n as u64, "frames", progress);
    let mut results = Vec::new();
    for i in 0..n {
        let frame = list.read(i, models)?;
        let (scene_id, image_id) = list.ids[i];
        let t = Instant::now();
        let outcomes = predictor.predict_frame(&frame);
        let seconds = t.elapsed().as_secs_f64();
        for o in outcomes {
            let id = match &o {
                Outcome::Predicted(p) => p.instance_id,
                Outcome::Skipped { instance_id, .. } => *instance_id,
            };
            let Some(inst) = frame.instances.iter().find(|x| x.id == id) else {
                continue;
            };
            if !classes.is_empty() && !classes.contains(&inst.class_id) {
                continue;
            }
            let visibility = inst.visibility.unwrap_or(f64::NAN);
            if visibility == 0.0 {
                continue;
            }
            let model = models.require(inst.class_id)?;
            let (prediction, confidence, errors) = match o {
                Outcome::Predicted(p) => (
                    Some(p.pose),
                    p.confidence,
                    PoseErrors::compute(
                        &model.points,
                        &inst.cad_to_cam,
                        &p.pose,
                        model.class.symmetric,
                    ),
                ),
                Outcome::Skipped { .. } => (None, 0.0, PoseErrors::MISSED),
            };
            results.push(InstanceResult {
                scene_id,
                image_id,
                instance_id: id,
                class_id: inst.class_id,
                visibility,
                truth: inst.cad_to_cam,
                prediction,
                confidence,
                errors,
                image_seconds: seconds,
            });
        }
        bar.inc(1);
        bar.set_message(format!("{} instances", results.len()));
    }
    bar.finish_and_clear();
    Ok(results)
}

/// The metrics of one class (or of the class mean).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ClassRow {
    /// Class id (0 for the class mean).
    pub class_id: u32,
    /// Class name.
    pub name: String,
    /// Target instances evaluated.
    pub instances: usize,
    /// Of them, instances the network gave no pose for.
    pub missed: usize,
    /// AUCs in percent.
    pub auc_add_or_add_s: f64,
    /// ADD-S AUC, percent.
    pub auc_add_s: f64,
    /// ADD AUC, percent.
    pub auc_add: f64,
    /// Percentage of ADD(-S) below 2 cm.
    pub below_2cm: f64,
    /// Median geodesic rotation error of the predictions made, degrees (NaN when none).
    #[serde(default = "nan")]
    pub rotation_deg_median: f64,
    /// Percentage of predictions with rotation error below 15 degrees.
    #[serde(default = "nan")]
    pub rotation_below_15deg: f64,
    /// Median translation error of the predictions made, millimetres.
    #[serde(default = "nan")]
    pub translation_mm_median: f64,
    /// Percentage of predictions that are near-symmetry flips (rotation error above 90 degrees
    /// with ADD-S under 1 cm, [`PoseErrors::is_near_symmetry_flip`]).
    #[serde(default = "nan")]
    pub flips: f64,
}

fn nan() -> f64 {
    f64::NAN
}

impl ClassRow {
    /// The row of class `class_id` (0: the mean) from its summary.
    pub fn new(class_id: u32, name: String, s: &GroupSummary) -> Self {
        Self {
            class_id,
            name,
            instances: s.instances,
            missed: s.missed,
            auc_add_or_add_s: s.auc_add_or_add_s,
            auc_add_s: s.auc_add_s,
            auc_add: s.auc_add,
            below_2cm: s.below_2cm,
            rotation_deg_median: s.rotation_deg_median,
            rotation_below_15deg: s.rotation_below_15deg,
            translation_mm_median: s.translation_mm_median,
            flips: s.flips,
        }
    }

    /// The metric columns of the tables, in their order (`table.md`, `table.csv`).
    fn metrics(&self) -> [f64; 8] {
        [
            self.auc_add_or_add_s,
            self.auc_add_s,
            self.auc_add,
            self.below_2cm,
            self.rotation_deg_median,
            self.rotation_below_15deg,
            self.translation_mm_median,
            self.flips,
        ]
    }
}

/// Per-class rows, their mean and the summary pooled over instances.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Table {
    /// Heading of the table (what was evaluated).
    pub title: String,
    /// One row per class, in class order.
    pub rows: Vec<ClassRow>,
    /// The mean over classes (class_id 0): the paper's Tables 1-2 summary.
    pub mean: ClassRow,
    /// The same metrics over all instances together (class_id 0, name "pooled"). Where a class
    /// has only a few instances (a visibility bin, a subset) its AUC swings by up to 100 / n
    /// points per instance and moves the class mean with it; the pooled row weighs every
    /// instance once. Absent (None) in summaries written before it existed.
    #[serde(default)]
    pub pooled: Option<ClassRow>,
}

/// The shared error table of `results` (a missed detection: no prediction).
pub fn error_table<'a>(results: impl IntoIterator<Item = &'a InstanceResult>) -> ErrorTable {
    let mut t = ErrorTable::new();
    for r in results {
        t.push(
            r.class_id,
            r.visibility,
            r.prediction.is_some().then_some(r.errors),
        );
    }
    t
}

/// Builds the per-class table of the results accepted by `keep`.
pub fn table(
    title: &str,
    results: &[InstanceResult],
    models: &ModelSet,
    keep: impl Fn(&InstanceResult) -> bool,
) -> Table {
    let errors = error_table(results.iter().filter(|r| keep(r)));
    let per_class = errors.per_class();
    let rows: Vec<ClassRow> = per_class
        .iter()
        .map(|(c, summary)| {
            let name = models
                .get(*c)
                .map(|m| m.class.name.clone())
                .unwrap_or_else(|| format!("class {c}"));
            ClassRow::new(*c, name, summary)
        })
        .collect();
    let mean = ClassRow::new(0, "mean".into(), &class_mean(&per_class));
    let pooled = ClassRow::new(0, "pooled".into(), &errors.summary());
    Table {
        title: title.into(),
        rows,
        mean,
        pooled: Some(pooled),
    }
}

impl Table {
    /// A markdown table (also readable as plain text).
    pub fn markdown(&self) -> String {
        if self.rows.is_empty() {
            // No means of nothing (they would print as -0.0 and NaN).
            return format!("{}\n\nno instances\n", self.title);
        }
        let mut s = format!(
            "{}\n\n| class | instances | missed | ADD(-S) AUC | ADD-S AUC | ADD AUC | ADD(-S) < 2 cm | rot. err. median (deg) | rot. err. < 15 deg (%) | trans. err. median (mm) | symmetry flips (%) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
            self.title
        );
        for r in self.rows_and_means() {
            let name = if r.class_id == 0 {
                format!("**{}**", r.name)
            } else {
                format!("{:02} {}", r.class_id, r.name)
            };
            s.push_str(&format!("| {name} | {} | {} |", r.instances, r.missed));
            for v in r.metrics() {
                // Not applicable: the rotation columns of a symmetric class (no instance).
                if v.is_nan() {
                    s.push_str(" n/a |");
                } else {
                    s.push_str(&format!(" {v:.1} |"));
                }
            }
            s.push('\n');
        }
        s
    }

    /// The class rows, then the class mean, then the pooled row (where present).
    fn rows_and_means(&self) -> impl Iterator<Item = &ClassRow> {
        self.rows
            .iter()
            .chain(std::iter::once(&self.mean))
            .chain(self.pooled.as_ref())
    }

    /// The table as CSV: a header line, then the class rows, the class mean and the pooled row.
    pub fn csv(&self) -> String {
        let header = [
            "class_id",
            "name",
            "instances",
            "missed",
            "auc_add_or_add_s",
            "auc_add_s",
            "auc_add",
            "below_2cm",
            "rotation_deg_median",
            "rotation_below_15deg",
            "translation_mm_median",
            "flips",
        ];
        morefusion_data::csv_table::csv_text(
            &header,
            self.rows_and_means().map(|r| {
                [
                    r.class_id.to_string(),
                    r.name.clone(),
                    r.instances.to_string(),
                    r.missed.to_string(),
                ]
                .into_iter()
                .chain(r.metrics().into_iter().map(|v| {
                    if v.is_nan() {
                        String::new()
                    } else {
                        format!("{v:.4}")
                    }
                }))
                .collect::<Vec<_>>()
            }),
        )
    }
}

/// Width of one bin of the rotation-error histogram, degrees.
pub const ROTATION_BIN_DEG: f64 = 10.0;

/// Rotation-error histograms per class (the predictions made), as a chart: one line per class,
/// the share of its predictions in each [`ROTATION_BIN_DEG`] bin from 0 to 180 degrees.
pub fn rotation_histogram_plot(results: &[InstanceResult], models: &ModelSet) -> LinePlot {
    let mut by_class: BTreeMap<u32, Vec<f64>> = BTreeMap::new();
    for r in results.iter().filter(|r| r.prediction.is_some()) {
        if r.errors.rotation_deg.is_finite() {
            by_class
                .entry(r.class_id)
                .or_default()
                .push(r.errors.rotation_deg);
        }
    }
    let bins = (180.0 / ROTATION_BIN_DEG).round() as usize;
    LinePlot {
        title: "rotation error per class (share of predictions per 10-degree bin)".into(),
        x_label: "rotation error (deg)".into(),
        y_label: "share".into(),
        series: by_class
            .iter()
            .enumerate()
            .map(|(i, (&c, errs))| {
                let mut counts = vec![0usize; bins];
                for &e in errs {
                    counts[((e / ROTATION_BIN_DEG) as usize).min(bins - 1)] += 1;
                }
                let name = models
                    .get(c)
                    .map(|m| m.class.name.clone())
                    .unwrap_or_else(|| format!("class {c}"));
                Series {
                    name: format!("{c:02} {name} (median {:.0})", median(errs.clone())),
                    color: PALETTE[i % PALETTE.len()],
                    points: counts
                        .iter()
                        .enumerate()
                        .map(|(k, &n)| {
                            (
                                (k as f64 + 0.5) * ROTATION_BIN_DEG,
                                n as f64 / errs.len() as f64,
                            )
                        })
                        .collect(),
                }
            })
            .collect(),
        x_range: Some((0.0, 180.0)),
        y_range: None,
        legend_at_bottom: true,
    }
}

/// BOP results CSV (`scene_id,im_id,obj_id,score,R,t,time`; R row-major, t in millimetres).
pub fn bop_csv(results: &[InstanceResult]) -> String {
    let rows: Vec<morefusion_data::bop::BopResult> = results
        .iter()
        .filter_map(|r| {
            r.prediction.map(|pose| morefusion_data::bop::BopResult {
                scene_id: r.scene_id,
                im_id: r.image_id,
                obj_id: r.class_id,
                score: f64::from(r.confidence),
                pose,
                time: r.image_seconds,
            })
        })
        .collect();
    morefusion_data::bop::results_csv(&rows)
}

/// Accuracy-threshold curves of ADD(-S) (all instances, and visibility < 0.3) as a chart.
pub fn curves_plot(title: &str, groups: &[(&str, Vec<f64>)]) -> LinePlot {
    LinePlot {
        title: title.into(),
        x_label: "threshold (m)".into(),
        y_label: "accuracy".into(),
        series: groups
            .iter()
            .enumerate()
            .map(|(i, (name, errors))| Series {
                name: format!(
                    "{name} (pooled AUC {:.1})",
                    100.0 * vocap_auc(errors, AUC_MAX_THRESHOLD)
                ),
                color: PALETTE[i % PALETTE.len()],
                points: accuracy_curve(errors, AUC_MAX_THRESHOLD, 100),
            })
            .collect(),
        x_range: Some((0.0, AUC_MAX_THRESHOLD)),
        y_range: Some((0.0, 1.0)),
        legend_at_bottom: false,
    }
}

/// Writes the evaluation outputs into `dir`: `results.json` (per instance), `table.md`,
/// `table.csv`, `occluded.csv`, `summary.json`, `bop.csv`, `auc.png`, `rotation_error.png`.
pub fn write_outputs(
    dir: &Path,
    results: &[InstanceResult],
    models: &ModelSet,
    all: &Table,
    occluded: &Table,
) -> Result<(), DataError> {
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    remove_stale_scratch(dir);
    // Everything is written into a scratch folder inside `dir` first and moved into place only
    // once all of it is written: a full disk or a failure midway leaves `dir` as it was (no
    // folder that looks finished with half of the outputs), and the scratch folder is removed.
    let scratch = dir.join(format!(".partial-{}", std::process::id()));
    let written = write_all(&scratch, results, models, all, occluded);
    let moved = written.and_then(|names| {
        for name in names {
            std::fs::rename(scratch.join(name), dir.join(name))
                .map_err(|e| DataError::io(dir.join(name), e))?;
        }
        Ok(())
    });
    let _ = std::fs::remove_dir_all(&scratch);
    moved
}

/// Removes the scratch folders (`.partial-<pid>`) that an evaluation killed while writing left
/// in `dir`: those whose process is gone (Linux: no `/proc/<pid>`; elsewhere: older than an
/// hour). A running evaluation's folder is kept.
fn remove_stale_scratch(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name
            .to_str()
            .and_then(|n| n.strip_prefix(".partial-"))
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        let gone = if cfg!(target_os = "linux") {
            !Path::new(&format!("/proc/{pid}")).exists()
        } else {
            entry
                .metadata()
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok())
                .is_some_and(|age| age.as_secs() > 3600)
        };
        if pid != std::process::id() && gone {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

/// Writes every evaluation output into `dir`; returns their names.
fn write_all(
    dir: &Path,
    results: &[InstanceResult],
    models: &ModelSet,
    all: &Table,
    occluded: &Table,
) -> Result<Vec<&'static str>, DataError> {
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    write_atomic(&dir.join("results.json"), to_json(&results).as_bytes())?;
    write_atomic(
        &dir.join("table.md"),
        format!("{}\n{}", all.markdown(), occluded.markdown()).as_bytes(),
    )?;
    write_atomic(&dir.join("table.csv"), all.csv().as_bytes())?;
    write_atomic(&dir.join("occluded.csv"), occluded.csv().as_bytes())?;
    write_atomic(
        &dir.join("summary.json"),
        to_json(&[all, occluded]).as_bytes(),
    )?;
    write_atomic(&dir.join("bop.csv"), bop_csv(results).as_bytes())?;
    let errs = |occ: bool| -> Vec<f64> {
        results
            .iter()
            .filter(|r| !occ || r.visibility < OCCLUDED_VISIBILITY)
            .map(|r| r.errors.add_or_add_s)
            .collect()
    };
    let plot = curves_plot(
        "ADD(-S) accuracy vs threshold",
        &[("all", errs(false)), ("visibility < 0.3", errs(true))],
    );
    plot.render(720, 480).save_png(&dir.join("auc.png"))?;
    rotation_histogram_plot(results, models)
        .render(720, 520)
        .save_png(&dir.join("rotation_error.png"))?;
    Ok(vec![
        "results.json",
        "table.md",
        "table.csv",
        "occluded.csv",
        "summary.json",
        "bop.csv",
        "auc.png",
        "rotation_error.png",
    ])
}

fn to_json<T: Serialize>(v: &T) -> String {
    // Infinite errors (missed detections) and unknown visibilities are written as null.
    serde_json::to_string_pretty(v).expect("outputs serialise")
}

#[cfg(test)]
mod tests {
    use super::*;
    use morefusion_data::geometry::Pose;

    fn result(class_id: u32, errors: Option<PoseErrors>) -> InstanceResult {
        let truth = Pose::translation(0.0, 0.0, 0.6);
        InstanceResult {
            scene_id: 0,
            image_id: 0,
            instance_id: 1,
            class_id,
            visibility: 0.5,
            truth,
            prediction: errors.map(|_| truth),
            confidence: 0.9,
            errors: errors.unwrap_or(PoseErrors::MISSED),
            image_seconds: 0.1,
        }
    }

    fn errors(add: f64, add_s: f64, symmetric: bool) -> PoseErrors {
        PoseErrors {
            add,
            add_s,
            add_or_add_s: if symmetric { add_s } else { add },
            rotation_deg: 10.0,
            translation: 0.001,
            symmetric,
        }
    }

    /// A hand-made results set: class 1 (asymmetric) with errors 0 and 1.5 cm and one missed
    /// detection, class 21 (symmetric) one half-turn (ADD 20 cm, ADD-S 0).
    #[test]
    fn the_table_takes_class_means_counts_misses_and_picks_add_s_for_symmetric_classes() {
        let results = vec![
            result(1, Some(errors(0.0, 0.0, false))),
            result(1, Some(errors(0.015, 0.01, false))),
            result(1, None),
            result(21, Some(errors(0.2, 0.0, true))),
        ];
        let models = ModelSet::procedural();
        let t = table("all", &results, &models, |_| true);
        assert_eq!(t.rows.len(), 2);
        let (a, s) = (&t.rows[0], &t.rows[1]);
        assert_eq!((a.instances, a.missed), (3, 1));
        // VOCap of [0, 0.015, missed] up to 0.1 m: the toolbox's right-endpoint sum gives each
        // interval the accuracy at its right end, (0.015 * 2/3 + 0.085 * 2/3) / 0.1 = 2/3.
        assert!(
            (a.auc_add_or_add_s - 200.0 / 3.0).abs() < 1e-9,
            "{}",
            a.auc_add_or_add_s
        );
        assert_eq!(a.auc_add_or_add_s, a.auc_add, "asymmetric: ADD(-S) is ADD");
        assert_eq!((s.instances, s.missed), (1, 0));
        assert_eq!(s.auc_add_or_add_s, 100.0, "symmetric: ADD(-S) is ADD-S");
        assert_eq!(
            s.auc_add, 0.0,
            "an ADD of 20 cm is beyond the 10 cm of the curve"
        );
        // The mean is over classes, not instances.
        assert_eq!((t.mean.instances, t.mean.missed), (4, 1));
        let want = (200.0 / 3.0 + 100.0) / 2.0;
        assert!((t.mean.auc_add_or_add_s - want).abs() < 1e-9);
        assert!(
            t.markdown().contains("| **mean** | 4 | 1 | 83.3 |"),
            "{}",
            t.markdown()
        );
        // Pooled over the four instances, ADD(-S) {0, 0.015, missed, 0}: each interval at its
        // right end's accuracy, (0.015 * 3/4 + 0.085 * 3/4) / 0.1 = 75%, below the class mean
        // because the class with the miss has three of the four instances.
        let pooled = t.pooled.as_ref().unwrap();
        assert_eq!((pooled.instances, pooled.missed), (4, 1));
        assert!((pooled.auc_add_or_add_s - 75.0).abs() < 1e-9, "{pooled:?}");
        assert!(t.markdown().contains("| **pooled** | 4 | 1 | 75.0 |"));
        let csv = t.csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert!(
            lines[lines.len() - 2].starts_with("0,mean,4,1,83.3333,"),
            "{csv}"
        );
        assert!(
            lines[lines.len() - 1].starts_with("0,pooled,4,1,75.0000,"),
            "{csv}"
        );
        // Written outputs hold these tables; a failure midway leaves the folder as it was.
        let tmp = tempfile::tempdir().unwrap();
        let occluded = table("occluded", &results, &models, |_| false);
        write_outputs(tmp.path(), &results, &models, &t, &occluded).unwrap();
        let md = std::fs::read_to_string(tmp.path().join("table.md")).unwrap();
        assert!(md.contains("| **mean** | 4 | 1 | 83.3 |"), "{md}");
        assert!(md.contains("occluded\n\nno instances\n"), "{md}");
        assert!(!md.contains("NaN") && !md.contains("-0.0"), "{md}");
        // (NaN metrics of the empty occluded table are JSON nulls: read as values.)
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(tmp.path().join("summary.json")).unwrap())
                .unwrap();
        let mean = &summary[0]["mean"];
        assert_eq!(
            (mean["instances"].as_u64(), mean["missed"].as_u64()),
            (Some(4), Some(1))
        );
        assert!((mean["auc_add_or_add_s"].as_f64().unwrap() - want).abs() < 1e-9);
        assert_eq!(summary[0]["pooled"]["name"].as_str(), Some("pooled"));
        assert!((summary[0]["pooled"]["auc_add_or_add_s"].as_f64().unwrap() - 75.0).abs() < 1e-9);
        assert_eq!(summary[1]["mean"]["instances"].as_u64(), Some(0));
        let back: Vec<InstanceResult> =
            serde_json::from_slice(&std::fs::read(tmp.path().join("results.json")).unwrap())
                .unwrap();
        assert_eq!(back.len(), 4);
        assert!(back[2].prediction.is_none() && back[3].errors.add_s == 0.0);
        let bop = std::fs::read_to_string(tmp.path().join("bop.csv")).unwrap();
        assert_eq!(
            bop.lines().count(),
            1 + 3,
            "one row per prediction made: {bop}"
        );
        let fresh = tmp.path().join("fresh");
        std::fs::create_dir_all(fresh.join(format!(".partial-{}", std::process::id()))).unwrap();
        // A folder where a file must go: the scratch `results.json` cannot be written.
        std::fs::create_dir_all(
            fresh
                .join(format!(".partial-{}", std::process::id()))
                .join("results.json"),
        )
        .unwrap();
        assert!(write_outputs(&fresh, &results, &models, &t, &occluded).is_err());
        let left: Vec<_> = std::fs::read_dir(&fresh).unwrap().collect();
        assert!(left.is_empty(), "{left:?}");
        // The share below 2 cm ADD(-S) counts the missed detection as a failure.
        assert!((a.below_2cm - 200.0 / 3.0).abs() < 1e-9, "{}", a.below_2cm);
    }
}
