//! `morefusion refine`: refine the poses of a poses file (eval's `results.json` or a BOP results
//! CSV) with none / ICP / ICC / ICC+ICP ([`morefusion_infer::refine_poses`]).

use super::choices::{DatasetFormat, DeviceChoice};
use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::anyhow;
use morefusion_data::atomic::write_atomic;
use morefusion_data::models::ModelSet;
use morefusion_data::pose_list::{is_csv, read_pose_rows, rows_by_frame};
use morefusion_infer::refine::{IccModels, Method, RefineConfig};
use morefusion_infer::refine_poses::{RefinedRow, refine_rows, refined_csv, refined_json};
use morefusion_train::progress::println_above;
use morefusion_train::source::open_split;

#[derive(Debug, clap::Args)]
pub struct RefineArgs {
    /// Dataset the poses belong to (generated Cluttered YCB, YCB-Video or BOP).
    #[arg(long)]
    dataset: PathBuf,
    /// cluttered_ycb, ycb_video or bop (default: detected from the folder).
    #[arg(long, value_enum)]
    format: Option<DatasetFormat>,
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
    #[arg(long, value_enum, default_value_t = Method::IccIcp)]
    method: Method,
    /// Models folder (default: the embedded procedural objects).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Output: `.csv` writes a BOP results CSV (the refinement's seconds added to each image's
    /// time); otherwise JSON (the input rows with refined poses and their errors).
    #[arg(long)]
    out: PathBuf,
    /// cpu (flex), wgpu, cuda or ndarray: ICC runs there.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
}

/// The models of `--models`: a folder, or the embedded procedural set (`procedural` or none).
pub(super) fn models_from(path: Option<&std::path::Path>) -> anyhow::Result<ModelSet> {
    match path {
        Some(p) if p.as_os_str() != "procedural" => Ok(ModelSet::load_folder(p)?),
        _ => Ok(ModelSet::procedural()),
    }
}

pub fn run_refine(a: RefineArgs) -> anyhow::Result<()> {
    let method = a.method;
    let models = models_from(a.models.as_deref())?;
    let format = super::dataset_format(a.format, &a.dataset, None)?;
    let list = open_split(format, &a.dataset, &a.split).map_err(|e| anyhow!(e))?;
    super::writable_file("--out", &a.out)?;
    super::not_an_input("--out", &a.out, &[&a.poses, &a.dataset])?;
    let rows = read_pose_rows(&a.poses)?;
    let frames = rows_by_frame(&rows);
    let index: BTreeMap<(u32, u32), usize> = list
        .ids
        .iter()
        .enumerate()
        .map(|(k, &id)| (id, k))
        .collect();
    let device = super::device(a.device)?.autodiff();
    let mut icc_models = IccModels::default();
    let cfg = RefineConfig::default();
    let mut refined: Vec<Option<RefinedRow>> = vec![None; rows.len()];
    let mut unassigned = 0;
    let mut image_seconds: BTreeMap<usize, f64> = BTreeMap::new();
    let bar = morefusion_train::progress::bar(frames.len() as u64, "frames", true);
    for ((scene, image), members) in &frames {
        let k = *index.get(&(*scene, *image)).ok_or_else(|| {
            anyhow!(
                "scene {scene} image {image}: not in the `{}` split of {}",
                a.split,
                a.dataset.display()
            )
        })?;
        let frame = list.read(k, &models).map_err(|e| anyhow!(e))?;
        let done = refine_rows(
            &frame,
            &rows,
            members,
            &models,
            &mut icc_models,
            method,
            &cfg,
            &device,
        );
        for w in done.warnings {
            println_above(&bar, format!("scene {scene} image {image}: {w}"));
        }
        for (m, r) in done.refined {
            refined[m] = Some(r);
        }
        unassigned += done.unassigned;
        for &m in members {
            image_seconds.insert(m, done.seconds);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let text = if is_csv(&a.out) {
        refined_csv(&rows, &refined, &image_seconds)
    } else {
        serde_json::to_string_pretty(&refined_json(&rows, &refined, method))?
    };
    write_atomic(&a.out, text.as_bytes()).map_err(|e| anyhow!(e))?;
    // A row the method could not refine (no observed points, a pose far from its object) comes
    // back as it went in: count those apart instead of calling every returned row refined.
    let unchanged = refined
        .iter()
        .zip(&rows)
        .filter(|(r, row)| {
            matches!((r, row.pose), (Some(r), Some(p)) if r.pose == p) && method != Method::None
        })
        .count();
    let returned = refined.iter().flatten().count();
    println!(
        "refined {} of {} poses in {} frames with {}{}{}; wrote {}",
        returned - unchanged,
        rows.len(),
        frames.len(),
        method.name(),
        if unchanged > 0 {
            format!(" ({unchanged} left as they were: see the warnings above)")
        } else {
            String::new()
        },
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
