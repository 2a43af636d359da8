//! `morefusion refine` (refine a poses file) and `morefusion refine-eval` (the comparison of
//! paper Figure 9: ADD(-S) AUC of none / ICP / ICC / ICC+ICP by visibility).

use super::choices::{DeviceArg, FormatArg, MethodArg};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, anyhow};
use indicatif::{ProgressBar, ProgressStyle};
use morefusion_data::bop::{BopResult, read_results_csv, results_csv};
use morefusion_data::error_table::ErrorTable;
use morefusion_data::geometry::Pose;
use morefusion_data::geometry::{pose_from_rows, pose_to_rows};
use morefusion_data::grids::OccupancyCase;
use morefusion_data::metrics::PoseErrors;
use morefusion_data::models::ModelSet;
use morefusion_infer::refine::{
    Hypothesis, IccModels, Method, RefineConfig, assign_instances, perturb, refine_frame,
};
use morefusion_predict::Outcome;
use morefusion_train::checkpoint::{NetworkFile, write_atomic};
use morefusion_train::source::open_split;
use morefusion_train::trainer::println_above;
use morefusion_viz::plot::{LinePlot, PALETTE, Series};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct RefineArgs {
    /// Dataset the poses belong to (generated Cluttered YCB, YCB-Video or BOP).
    #[arg(long)]
    dataset: PathBuf,
    /// cluttered_ycb, ycb_video or bop (default: detected from the folder).
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// Split of the dataset the poses' frames are in (generated data: all; YCB-Video: an image
    /// set; BOP: a split folder such as test).
    #[arg(long, default_value = "all")]
    split: String,
    /// Poses: `results.json` of `morefusion eval` (scene_id, image_id, instance_id, class_id,
    /// prediction as 4x4 rows), or a BOP results CSV of any method (`.csv`: scene_id, im_id,
    /// obj_id, score, R, t, time; each row is given the labelled instance of its class whose
    /// observed points are nearest its translation).
    #[arg(long)]
    poses: PathBuf,
    /// none, icp, icc or icc+icp.
    #[arg(long, value_enum, default_value_t = MethodArg::IccIcp)]
    method: MethodArg,
    /// Models folder (default: the embedded procedural objects).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Output: `.csv` writes a BOP results CSV (the refinement's seconds added to each image's
    /// time); otherwise JSON (the input rows with refined poses and their errors).
    #[arg(long)]
    out: PathBuf,
    /// cpu (flex), wgpu or cuda: ICC runs there.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
}

#[derive(Debug, clap::Args)]
pub struct RefineEvalArgs {
    /// Dataset: generated Cluttered YCB, YCB-Video or BOP (needs ground-truth poses).
    #[arg(long)]
    dataset: PathBuf,
    /// cluttered_ycb, ycb_video or bop (default: detected from the folder).
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// Split: train / val / all, a YCB-Video image set, or a BOP split folder.
    #[arg(long, default_value = "val")]
    split: String,
    /// Hypotheses from this network (checkpoint or exported model) ...
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// ... or the true poses perturbed by this much translation (metres, each axis uniform in
    /// +-) and rotation (degrees about a random axis).
    #[arg(long, default_value_t = 0.015)]
    perturb_translation: f64,
    #[arg(long, default_value_t = 15.0)]
    perturb_rotation: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Models folder ("procedural" or a path; default: the checkpoint's, else procedural).
    #[arg(long)]
    models: Option<PathBuf>,
    #[arg(long)]
    max_frames: Option<usize>,
    /// Output folder for refine.md, refine.csv, refine.png and summary.json (per method: AUC,
    /// mean ADD and ADD(-S) in mm, seconds per frame).
    #[arg(long, default_value = "refine-eval")]
    out: PathBuf,
    /// cpu (flex), wgpu or cuda: the network and ICC run there.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    device: DeviceArg,
}

fn models_from(path: Option<&std::path::Path>) -> anyhow::Result<ModelSet> {
    match path {
        Some(p) if p.as_os_str() != "procedural" => Ok(ModelSet::load_folder(p)?),
        _ => Ok(ModelSet::procedural()),
    }
}

pub fn run_refine(a: RefineArgs) -> anyhow::Result<()> {
    let method = Method::from(a.method);
    let models = models_from(a.models.as_deref())?;
    let format = super::dataset_format(a.format, &a.dataset, None)?;
    let list = open_split(format, &a.dataset, &a.split).map_err(|e| anyhow!(e))?;
    super::writable_file("--out", &a.out)?;
    let rows = read_pose_rows(&a.poses)?;
    // Group by frame.
    let mut frames: BTreeMap<(u32, u32), Vec<usize>> = BTreeMap::new();
    for (k, r) in rows.iter().enumerate() {
        if r.pose.is_some() {
            frames.entry((r.scene, r.image)).or_default().push(k);
        }
    }
    let index: BTreeMap<(u32, u32), usize> = list
        .ids
        .iter()
        .enumerate()
        .map(|(k, &id)| (id, k))
        .collect();
    let device = super::device(a.device)?.autodiff();
    let mut icc_models = IccModels::default();
    let cfg = RefineConfig::default();
    // Per input row: the refined pose, its instance and its errors against the ground truth.
    let mut refined: Vec<Option<Refined>> = vec![None; rows.len()];
    let mut unassigned = 0;
    let mut image_seconds: BTreeMap<usize, f64> = BTreeMap::new();
    let bar = ProgressBar::new(frames.len() as u64);
    for ((scene, image), members) in &frames {
        let k = *index.get(&(*scene, *image)).ok_or_else(|| {
            anyhow!(
                "scene {scene} image {image}: not in the `{}` split of {}",
                a.split,
                a.dataset.display()
            )
        })?;
        let frame = list.read(k, &models).map_err(|e| anyhow!(e))?;
        // Rows without an instance id (BOP CSV) get the nearest instance of their class.
        let class_level: Vec<(u32, Pose, f64)> = members
            .iter()
            .map(|&m| {
                (
                    rows[m].class_id,
                    rows[m].pose.expect("grouped rows have poses"),
                    rows[m].score,
                )
            })
            .collect();
        // Only BOP rows need it: the centroids back-project every labelled instance.
        let assigned = if members.iter().all(|&m| rows[m].instance_id.is_some()) {
            vec![None; members.len()]
        } else {
            assign_instances(&frame, &class_level)
        };
        let mut hyps = Vec::new();
        let mut which = Vec::new();
        for (&m, guess) in members.iter().zip(assigned) {
            let Some(instance_id) = rows[m].instance_id.or(guess) else {
                unassigned += 1;
                continue;
            };
            hyps.push(Hypothesis {
                instance_id,
                class_id: rows[m].class_id,
                pose: rows[m].pose.expect("grouped rows have poses"),
            });
            which.push(m);
        }
        let t = std::time::Instant::now();
        let (poses, warnings) = refine_frame(
            &frame,
            &hyps,
            &models,
            &mut icc_models,
            method,
            &cfg,
            &device,
        );
        let seconds = t.elapsed().as_secs_f64();
        for w in warnings {
            println_above(&bar, format!("scene {scene} image {image}: {w}"));
        }
        for ((&m, hyp), pose) in which.iter().zip(&hyps).zip(poses) {
            let errors = frame
                .instances
                .iter()
                .find(|x| x.id == hyp.instance_id)
                .zip(models.get(hyp.class_id))
                .map(|(inst, model)| {
                    let e = PoseErrors::compute(
                        &model.points,
                        &inst.cad_to_cam,
                        &pose,
                        model.class.symmetric,
                    );
                    json!({"add": e.add, "add_s": e.add_s, "add_or_add_s": e.add_or_add_s})
                });
            refined[m] = Some((pose, Some(hyp.instance_id), errors));
        }
        for &m in members {
            image_seconds.insert(m, seconds);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let csv_out = a
        .out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let text = if csv_out {
        // BOP: refined rows (input rows that could not be refined keep their pose), the
        // refinement's seconds added to the image's time.
        let out: Vec<BopResult> = rows
            .iter()
            .enumerate()
            .filter_map(|(m, r)| {
                let pose = refined[m].as_ref().map(|x| x.0).or(r.pose)?;
                Some(BopResult {
                    scene_id: r.scene,
                    im_id: r.image,
                    obj_id: r.class_id,
                    score: r.score,
                    pose,
                    time: r.time.max(0.0) + image_seconds.get(&m).copied().unwrap_or(0.0),
                })
            })
            .collect();
        results_csv(&out)
    } else {
        let out: Vec<serde_json::Value> = rows
            .iter()
            .enumerate()
            .map(|(m, r)| {
                let mut v = r.json.clone();
                v["scene_id"] = json!(r.scene);
                v["image_id"] = json!(r.image);
                v["class_id"] = json!(r.class_id);
                if let Some((pose, id, errors)) = &refined[m] {
                    v["prediction"] = json!(pose_to_rows(pose));
                    v["instance_id"] = json!(id);
                    v["method"] = json!(method.name());
                    if let Some(e) = errors {
                        v["errors"] = e.clone();
                    }
                }
                v
            })
            .collect();
        serde_json::to_string_pretty(&out)?
    };
    write_atomic(&a.out, text.as_bytes()).map_err(|e| anyhow!(e))?;
    println!(
        "refined {} of {} poses in {} frames with {}{}; wrote {}",
        refined.iter().flatten().count(),
        rows.len(),
        frames.len(),
        method.name(),
        if unassigned > 0 {
            format!(
                " ({unassigned} class-level rows matched no labelled instance of their class \
                 within {} m, left as they were)",
                morefusion_infer::refine::MAX_ASSIGN_DISTANCE_M
            )
        } else {
            String::new()
        },
        a.out.display()
    );
    Ok(())
}

/// A refined row: pose, instance id, ADD / ADD-S against the ground truth.
type Refined = (Pose, Option<u16>, Option<serde_json::Value>);

/// One input pose of `refine`: a row of eval's `results.json` or of a BOP results CSV.
struct PoseRow {
    scene: u32,
    image: u32,
    /// Absent in BOP results: found by [`assign_instances`].
    instance_id: Option<u16>,
    class_id: u32,
    /// Absent for a missed detection of `results.json`.
    pose: Option<Pose>,
    score: f64,
    /// Seconds for the image (BOP), -1 when unknown.
    time: f64,
    /// The JSON row as read (kept in the JSON output); `{}` for CSV rows.
    json: serde_json::Value,
}

/// Reads `--poses`: a BOP results CSV (by its `.csv` extension) or eval's `results.json`.
fn read_pose_rows(path: &std::path::Path) -> anyhow::Result<Vec<PoseRow>> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        return Ok(read_results_csv(path)
            .map_err(|e| anyhow!(e))?
            .into_iter()
            .map(|r| PoseRow {
                scene: r.scene_id,
                image: r.im_id,
                instance_id: None,
                class_id: r.obj_id,
                pose: Some(r.pose),
                score: r.score,
                time: r.time,
                json: json!({}),
            })
            .collect());
    }
    let text = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
    let rows: Vec<serde_json::Value> = serde_json::from_str(&text).map_err(|e| {
        anyhow!(
            "{}: expected a JSON list of poses (eval's results.json) or a BOP results .csv: {e}",
            path.display()
        )
    })?;
    rows.into_iter()
        .enumerate()
        .map(|(i, r)| {
            let field = |k: &str| {
                r[k].as_u64().ok_or_else(|| {
                    anyhow!("{} row {i}: `{k}` missing or not a number", path.display())
                })
            };
            let pose = match r.get("prediction").filter(|p| !p.is_null()) {
                None => None,
                Some(pred) => {
                    let rows4: [[f64; 4]; 4] = serde_json::from_value(pred.clone())
                        .map_err(|e| anyhow!("{} row {i}: prediction: {e}", path.display()))?;
                    Some(
                        pose_from_rows(&rows4)
                            .map_err(|e| anyhow!("{} row {i}: {e}", path.display()))?,
                    )
                }
            };
            Ok(PoseRow {
                scene: field("scene_id")? as u32,
                image: field("image_id")? as u32,
                instance_id: Some(field("instance_id")? as u16),
                class_id: field("class_id")? as u32,
                pose,
                score: r["confidence"].as_f64().unwrap_or(1.0),
                time: r["image_seconds"].as_f64().unwrap_or(-1.0),
                json: r,
            })
        })
        .collect()
}

/// Visibility bins of paper Figure 9.
const BINS: usize = 5;

pub fn run_refine_eval(a: RefineEvalArgs) -> anyhow::Result<()> {
    super::non_negative("--perturb-translation", a.perturb_translation)?;
    super::non_negative("--perturb-rotation", a.perturb_rotation)?;
    let network = a
        .checkpoint
        .as_ref()
        .map(|c| NetworkFile::read(c).map_err(|e| anyhow!(e)))
        .transpose()?;
    let models = Arc::new(match (&network, &a.models) {
        (Some(f), m) => f.models(m.as_deref()).map_err(|e| anyhow!(e))?,
        (None, m) => models_from(m.as_deref())?,
    });
    let format = super::dataset_format(a.format, &a.dataset, None)?;
    let list = open_split(format, &a.dataset, &a.split).map_err(|e| anyhow!(e))?;
    super::writable_dir("--out", &a.out)?;
    let base_device = super::device(a.device)?;
    let predictor = network
        .as_ref()
        .map(|f| f.predictor(models.clone(), OccupancyCase::EmptyNontarget, &base_device))
        .transpose()
        .map_err(|e| anyhow!(e))?;
    let classes = network
        .as_ref()
        .map(|f| f.trained_classes())
        .unwrap_or_default();
    let device = base_device.clone().autodiff();
    let mut icc_models = IccModels::default();
    let cfg = RefineConfig {
        icp_after_icc_iterations: Some(30),
        ..RefineConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let n = a.max_frames.unwrap_or(usize::MAX).min(list.len());
    // The errors of every instance, per method (visibility unknown: 1).
    let mut errors = vec![ErrorTable::new(); Method::ALL.len()];
    let mut seconds = vec![0.0; Method::ALL.len()];
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} frames ETA {eta}",
        )
        .expect("template"),
    );
    for i in 0..n {
        let frame = list.read(i, &models).map_err(|e| anyhow!(e))?;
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
        let hyps: Vec<Hypothesis> = match &predictor {
            Some(p) => p
                .predict_frame(&frame)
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
            None => targets
                .iter()
                .map(|t| Hypothesis {
                    instance_id: t.id,
                    class_id: t.class_id,
                    pose: perturb(
                        &t.cad_to_cam,
                        a.perturb_translation,
                        a.perturb_rotation,
                        &mut rng,
                    ),
                })
                .collect(),
        };
        for (mi, method) in Method::ALL.iter().enumerate() {
            let t = std::time::Instant::now();
            let (poses, _) = refine_frame(
                &frame,
                &hyps,
                &models,
                &mut icc_models,
                *method,
                &cfg,
                &device,
            );
            seconds[mi] += t.elapsed().as_secs_f64();
            for (h, pose) in hyps.iter().zip(&poses) {
                let inst = frame
                    .instances
                    .iter()
                    .find(|x| x.id == h.instance_id)
                    .expect("a target");
                let m = models.require(h.class_id)?;
                let pe = PoseErrors::compute(&m.points, &inst.cad_to_cam, pose, m.class.symmetric);
                errors[mi].push(h.class_id, inst.visibility.unwrap_or(1.0), Some(pe));
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let source = match &a.checkpoint {
        Some(c) => format!("predictions of {}", c.display()),
        None => format!(
            "true poses perturbed by up to {} cm per axis and {} degrees",
            a.perturb_translation * 100.0,
            a.perturb_rotation
        ),
    };
    let mut md = format!(
        "ADD(-S) AUC (pooled over instances) by visibility, {} split of {}, {n} frames; hypotheses: {source}\n\n| visibility | instances |",
        a.split,
        a.dataset.display()
    );
    for m in Method::ALL {
        md.push_str(&format!(" {} |", m.name()));
    }
    md.push_str("\n|---|---:|");
    md.push_str(&"---:|".repeat(Method::ALL.len()));
    md.push('\n');
    let mut csv = String::from("visibility_lo,visibility_hi,instances");
    for m in Method::ALL {
        csv.push_str(&format!(",{}", m.name()));
    }
    csv.push('\n');
    let mut series: Vec<Series> = Method::ALL
        .iter()
        .enumerate()
        .map(|(i, m)| Series {
            name: m.name().to_string(),
            color: PALETTE[i],
            points: Vec::new(),
        })
        .collect();
    // `b` indexes the bins of every method's error lists.
    #[allow(clippy::needless_range_loop)]
    for b in 0..=BINS {
        let (lo, hi) = if b == BINS {
            (0.0, 1.0)
        } else {
            (b as f64 / BINS as f64, (b + 1) as f64 / BINS as f64)
        };
        // Pooled over the instances of the bin (all of them for the last row).
        let group = |t: &ErrorTable| {
            if b == BINS {
                t.clone()
            } else {
                t.visibility_bin(b, BINS)
            }
        };
        let count = group(&errors[0]).len();
        let label = if b == BINS {
            "all".to_string()
        } else {
            format!("{lo:.1}-{hi:.1}")
        };
        md.push_str(&format!("| {label} | {count} |"));
        csv.push_str(&format!("{lo},{hi},{count}"));
        for (mi, s) in series.iter_mut().enumerate() {
            let auc = group(&errors[mi]).summary().auc_add_or_add_s;
            md.push_str(&format!(" {auc:.1} |"));
            csv.push_str(&format!(",{auc:.3}"));
            if b < BINS && count > 0 {
                s.points.push(((lo + hi) / 2.0, auc));
            }
        }
        md.push('\n');
        csv.push('\n');
    }
    md.push_str("\nSeconds per frame:");
    for (mi, m) in Method::ALL.iter().enumerate() {
        md.push_str(&format!(
            " {} {:.2};",
            m.name(),
            seconds[mi] / n.max(1) as f64
        ));
    }
    md.push('\n');
    let mean_mm = |v: &[f64]| 1e3 * v.iter().sum::<f64>() / v.len().max(1) as f64;
    let adds: Vec<Vec<f64>> = errors.iter().map(|t| t.distances(|e| e.add)).collect();
    let add_or_add_s: Vec<Vec<f64>> = errors
        .iter()
        .map(|t| t.distances(|e| e.add_or_add_s))
        .collect();
    md.push_str("Mean ADD / ADD(-S), mm:");
    for (mi, m) in Method::ALL.iter().enumerate() {
        md.push_str(&format!(
            " {} {:.1} / {:.1};",
            m.name(),
            mean_mm(&adds[mi]),
            mean_mm(&add_or_add_s[mi])
        ));
    }
    md.push('\n');
    let summary = json!({
        "dataset": a.dataset.display().to_string(),
        "split": a.split,
        "frames": n,
        "hypotheses": source,
        "methods": Method::ALL.iter().enumerate().map(|(mi, m)| json!({
            "method": m.name(),
            "instances": errors[mi].len(),
            "auc": errors[mi].summary().auc_add_or_add_s,
            "mean_add_mm": mean_mm(&adds[mi]),
            "mean_add_or_add_s_mm": mean_mm(&add_or_add_s[mi]),
            "seconds_per_frame": seconds[mi] / n.max(1) as f64,
        })).collect::<Vec<_>>(),
    });
    std::fs::create_dir_all(&a.out)?;
    write_atomic(
        &a.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )
    .map_err(|e| anyhow!(e))?;
    write_atomic(&a.out.join("refine.md"), md.as_bytes()).map_err(|e| anyhow!(e))?;
    write_atomic(&a.out.join("refine.csv"), csv.as_bytes()).map_err(|e| anyhow!(e))?;
    LinePlot {
        title: "ADD(-S) AUC by visibility".into(),
        x_label: "visibility".into(),
        y_label: "AUC".into(),
        series,
        x_range: Some((0.0, 1.0)),
        y_range: Some((0.0, 100.0)),
        legend_at_bottom: true,
    }
    .render(720, 480)
    .save_png(&a.out.join("refine.png"))
    .map_err(|e| anyhow!(e))?;
    println!("{md}");
    println!(
        "wrote {}/refine.md, refine.csv, refine.png, summary.json",
        a.out.display()
    );
    Ok(())
}
