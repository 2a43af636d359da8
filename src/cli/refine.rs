//! `morefusion refine` (refine a poses file) and `morefusion refine-eval` (the comparison of
//! paper Figure 9: ADD(-S) AUC of none / ICP / ICC / ICC+ICP by visibility).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, anyhow};
use indicatif::{ProgressBar, ProgressStyle};
use morefusion_data::geometry::{pose_from_rows, pose_to_rows};
use morefusion_data::grids::OccupancyCase;
use morefusion_data::metrics::{AUC_MAX_THRESHOLD, PoseErrors, vocap_auc};
use morefusion_data::models::ModelSet;
use morefusion_data::plot::{LinePlot, PALETTE, Series};
use morefusion_infer::refine::{
    Hypothesis, IccModels, Method, RefineConfig, perturb, refine_frame,
};
use morefusion_train::checkpoint::{NetworkFile, write_atomic};
use morefusion_train::predict::Outcome;
use morefusion_train::source::open_split;
use morefusion_train::trainer::println_above;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct RefineArgs {
    /// Dataset the poses belong to (generated Cluttered YCB, YCB-Video or BOP).
    #[arg(long)]
    dataset: PathBuf,
    /// cluttered_ycb, ycb_video or bop (default: detected from the folder).
    #[arg(long)]
    format: Option<String>,
    /// Split of the dataset the poses' frames are in (generated data: all; YCB-Video: an image
    /// set; BOP: a split folder such as test).
    #[arg(long, default_value = "all")]
    split: String,
    /// Poses: `results.json` of `morefusion eval` (scene_id, image_id, instance_id, class_id,
    /// prediction as 4x4 rows).
    #[arg(long)]
    poses: PathBuf,
    /// none, icp, icc or icc+icp.
    #[arg(long, default_value = "icc+icp")]
    method: String,
    /// Models folder (default: the embedded procedural objects).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Output JSON (the input rows with refined poses and their errors).
    #[arg(long)]
    out: PathBuf,
    /// cpu (flex), wgpu or cuda: ICC runs there.
    #[arg(long, default_value = "cpu")]
    device: String,
}

#[derive(Debug, clap::Args)]
pub struct RefineEvalArgs {
    /// Dataset: generated Cluttered YCB, YCB-Video or BOP (needs ground-truth poses).
    #[arg(long)]
    dataset: PathBuf,
    /// cluttered_ycb, ycb_video or bop (default: detected from the folder).
    #[arg(long)]
    format: Option<String>,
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
    #[arg(long, default_value = "cpu")]
    device: String,
}

fn models_from(path: Option<&std::path::Path>) -> anyhow::Result<ModelSet> {
    match path {
        Some(p) if p.as_os_str() != "procedural" => Ok(ModelSet::load_folder(p)?),
        _ => Ok(ModelSet::procedural()),
    }
}

pub fn run_refine(a: RefineArgs) -> anyhow::Result<()> {
    let method: Method = a
        .method
        .parse()
        .map_err(|e: String| anyhow!("--method: {e}"))?;
    let models = models_from(a.models.as_deref())?;
    let format = super::dataset_format(a.format.as_deref(), &a.dataset, None)?;
    let list = open_split(format, &a.dataset, &a.split).map_err(|e| anyhow!(e))?;
    super::writable_file("--out", &a.out)?;
    let text = std::fs::read_to_string(&a.poses).with_context(|| a.poses.display().to_string())?;
    let rows: Vec<serde_json::Value> = serde_json::from_str(&text)
        .map_err(|e| anyhow!("{}: expected a JSON list of poses: {e}", a.poses.display()))?;
    // Group by frame.
    let mut frames: BTreeMap<(u32, u32), Vec<(usize, Hypothesis)>> = BTreeMap::new();
    for (i, r) in rows.iter().enumerate() {
        let field = |k: &str| {
            r[k].as_u64().ok_or_else(|| {
                anyhow!(
                    "{} row {i}: `{k}` missing or not a number",
                    a.poses.display()
                )
            })
        };
        let (scene, image) = (field("scene_id")? as u32, field("image_id")? as u32);
        let Some(pred) = r.get("prediction").filter(|p| !p.is_null()) else {
            continue;
        };
        let rows4: [[f64; 4]; 4] = serde_json::from_value(pred.clone())
            .map_err(|e| anyhow!("{} row {i}: prediction: {e}", a.poses.display()))?;
        let pose =
            pose_from_rows(&rows4).map_err(|e| anyhow!("{} row {i}: {e}", a.poses.display()))?;
        frames.entry((scene, image)).or_default().push((
            i,
            Hypothesis {
                instance_id: field("instance_id")? as u16,
                class_id: field("class_id")? as u32,
                pose,
            },
        ));
    }
    let index: BTreeMap<(u32, u32), usize> = list
        .ids
        .iter()
        .enumerate()
        .map(|(k, &id)| (id, k))
        .collect();
    let device = super::device(&a.device)?.autodiff();
    let mut icc_models = IccModels::default();
    let cfg = RefineConfig::default();
    let mut out = rows.clone();
    let bar = ProgressBar::new(frames.len() as u64);
    for ((scene, image), hyps) in &frames {
        let k = *index.get(&(*scene, *image)).ok_or_else(|| {
            anyhow!(
                "scene {scene} image {image}: not in {}",
                a.dataset.display()
            )
        })?;
        let frame = list.read(k, &models).map_err(|e| anyhow!(e))?;
        let h: Vec<Hypothesis> = hyps.iter().map(|(_, h)| *h).collect();
        let (poses, warnings) =
            refine_frame(&frame, &h, &models, &mut icc_models, method, &cfg, &device);
        for w in warnings {
            println_above(&bar, format!("scene {scene} image {image}: {w}"));
        }
        for ((row, hyp), pose) in hyps.iter().zip(poses) {
            let mut v = rows[*row].clone();
            v["prediction"] = json!(pose_to_rows(&pose));
            v["method"] = json!(method.name());
            if let (Some(inst), Some(m)) = (
                frame.instances.iter().find(|x| x.id == hyp.instance_id),
                models.get(hyp.class_id),
            ) {
                let e = PoseErrors::compute(&m.points, &inst.cad_to_cam, &pose, m.class.symmetric);
                v["errors"] =
                    json!({"add": e.add, "add_s": e.add_s, "add_or_add_s": e.add_or_add_s});
            }
            out[*row] = v;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    write_atomic(&a.out, serde_json::to_string_pretty(&out)?.as_bytes()).map_err(|e| anyhow!(e))?;
    println!(
        "refined {} poses in {} frames with {}; wrote {}",
        rows.len(),
        frames.len(),
        method.name(),
        a.out.display()
    );
    Ok(())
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
    let format = super::dataset_format(a.format.as_deref(), &a.dataset, None)?;
    let list = open_split(format, &a.dataset, &a.split).map_err(|e| anyhow!(e))?;
    super::writable_dir("--out", &a.out)?;
    let base_device = super::device(&a.device)?;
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
    // errors[method][bin] (and the last bin index BINS = all).
    let mut errors = vec![vec![Vec::<f64>::new(); BINS + 1]; Method::ALL.len()];
    // Plain ADD (metres) of every instance, per method.
    let mut adds = vec![Vec::<f64>::new(); Method::ALL.len()];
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
                adds[mi].push(pe.add);
                let e = pe.add_or_add_s;
                let vis = inst.visibility.unwrap_or(1.0);
                let bin = ((vis * BINS as f64) as usize).min(BINS - 1);
                errors[mi][bin].push(e);
                errors[mi][BINS].push(e);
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
        let count = errors[0][b].len();
        let label = if b == BINS {
            "all".to_string()
        } else {
            format!("{lo:.1}-{hi:.1}")
        };
        md.push_str(&format!("| {label} | {count} |"));
        csv.push_str(&format!("{lo},{hi},{count}"));
        for (mi, s) in series.iter_mut().enumerate() {
            let auc = 100.0 * vocap_auc(&errors[mi][b], AUC_MAX_THRESHOLD);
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
    md.push_str("Mean ADD / ADD(-S), mm:");
    for (mi, m) in Method::ALL.iter().enumerate() {
        md.push_str(&format!(
            " {} {:.1} / {:.1};",
            m.name(),
            mean_mm(&adds[mi]),
            mean_mm(&errors[mi][BINS])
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
            "instances": errors[mi][BINS].len(),
            "auc": 100.0 * vocap_auc(&errors[mi][BINS], AUC_MAX_THRESHOLD),
            "mean_add_mm": mean_mm(&adds[mi]),
            "mean_add_or_add_s_mm": mean_mm(&errors[mi][BINS]),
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
