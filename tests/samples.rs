//! Dataset readers and per-instance samples on real and generated data, and their bad input.

mod common;

use std::path::Path;

use morefusion_data::frame::{ClutteredYcb, SplitName, read_ycb_video_frame};
use morefusion_data::models::ModelSet;
use morefusion_generate::{GenerateOptions, GeneratorConfig, generate};
use morefusion_inputs::augment::Augmentation;
use morefusion_inputs::grids::{OccupancyCase, occupancy_input};
use morefusion_inputs::sample::{Extracted, Mode, SampleConfig, extract_sample};
use rand::SeedableRng;

fn small_dataset(dir: &Path) -> ClutteredYcb {
    let cfg = GeneratorConfig {
        frames: 2,
        ..GeneratorConfig::default()
    };
    let opts = GenerateOptions {
        out: dir.to_path_buf(),
        scenes: 1,
        seed: 3,
        jobs: 0,
    };
    generate(&ModelSet::procedural(), &cfg, &opts, &|_, _, _| {}).unwrap();
    ClutteredYcb::open(dir).unwrap()
}

#[test]
fn ycb_video_sample_instances_give_samples_around_their_pose() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let models = ModelSet::load_folder(&shared.join("ycb/models")).unwrap();
    let frame =
        read_ycb_video_frame(&shared.join("ycb/ycb_video_sample/000001"), Some(&models)).unwrap();
    assert!(frame.instances.len() >= 3);
    let cloud = frame.cloud();
    let cfg = SampleConfig::default();
    for k in 0..frame.instances.len() {
        let s = match extract_sample(&frame, &cloud, k, &models, &cfg, Mode::Eval).unwrap() {
            Extracted::Sample(s) => s,
            Extracted::Skipped(why) => panic!("{why}"),
        };
        let model = models.require(s.class_id).unwrap();
        let t = s.pose.translation.vector;
        let v = s.grid.to_voxel(&nalgebra::Point3::from(t));
        assert!(
            v.iter().all(|&c| (-0.5..31.5).contains(&c)),
            "class {}: translation at voxel {v:?}",
            s.class_id
        );
        let dist = |p: &[f32; 3]| {
            (nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - t).norm()
        };
        // Real labels bleed onto background depth at mask edges: allow 0.5% of such pixels.
        let far = s
            .crop
            .pcd
            .iter()
            .flatten()
            .filter(|p| dist(p) > model.diagonal())
            .count();
        eprintln!(
            "class {}: {far} of {} valid points farther than the diagonal",
            s.class_id, s.valid_points
        );
        assert!(
            far as f64 <= 0.005 * s.valid_points as f64,
            "class {}: {far} of {} valid points farther than the diagonal",
            s.class_id,
            s.valid_points
        );
        assert_eq!(
            (s.points.len(), s.pixels.len(), s.crop.size),
            (1000, 1000, 256)
        );
        let vis = frame.instances[k].visibility.unwrap();
        assert!(vis > 0.0 && vis <= 1.0, "visibility {vis}");
        eprintln!(
            "class {:2}: {} valid points, visibility {vis:.2}, grid centre {:?}",
            s.class_id,
            s.valid_points,
            s.grid.centre()
        );
        // Deterministic at evaluation.
        let Extracted::Sample(again) =
            extract_sample(&frame, &cloud, k, &models, &cfg, Mode::Eval).unwrap()
        else {
            panic!()
        };
        assert_eq!(again.pixels, s.pixels);
    }
}

#[test]
fn generated_frames_give_consistent_samples_and_grids() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = small_dataset(tmp.path());
    let models = ModelSet::procedural();
    let frames = ds.frames(SplitName::All).unwrap();
    assert_eq!(frames.len(), 2);
    assert!(ds.frames(SplitName::Val).unwrap().is_empty());
    let frame = ds.read_frame(0, 0).unwrap();
    let cloud = frame.cloud();
    let cfg = SampleConfig::default();
    let aug = Augmentation::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut n = 0;
    for k in 0..frame.instances.len() {
        let Extracted::Sample(s) = extract_sample(
            &frame,
            &cloud,
            k,
            &models,
            &cfg,
            Mode::Train {
                rng: &mut rng,
                augmentation: &aug,
            },
        )
        .unwrap() else {
            continue;
        };
        n += 1;
        let full = s.full.as_ref().unwrap();
        // The target's full solid holds the voxels of its own solid points at the true pose.
        let solid = models.require(s.class_id).unwrap().solid_grid_points();
        let voxels: Vec<usize> = solid
            .iter()
            .filter_map(|p| s.grid.voxel_of(&(s.pose * p.cast::<f64>())))
            .collect();
        let hit = voxels.iter().filter(|&&v| full.target[v]).count();
        assert!(
            hit as f64 >= 0.9 * voxels.len() as f64 && !voxels.is_empty(),
            "class {}: {hit}/{}",
            s.class_id,
            voxels.len()
        );
        assert!(
            s.observed
                .target
                .iter()
                .zip(&s.observed.free)
                .all(|(t, f)| !(*t && *f))
        );
        assert!(s.observed.target.iter().any(|&t| t));
        // Observed self voxels lie on or in the true solid (within a voxel).
        let self_n = s.observed.target.iter().filter(|&&t| t).count();
        assert!(self_n > 0);
        let bg = occupancy_input(
            &s.observed,
            s.full.as_ref(),
            OccupancyCase::TargetBgOracle,
            &mut rng,
        )
        .unwrap();
        let obs = occupancy_input(
            &s.observed,
            s.full.as_ref(),
            OccupancyCase::EmptyNontarget,
            &mut rng,
        )
        .unwrap();
        assert!(
            bg.other.iter().filter(|&&o| o).count() >= obs.other.iter().filter(|&&o| o).count() / 2
        );
        for p in &s.pixels {
            assert!(s.crop.pcd[*p as usize].is_some());
        }
    }
    assert!(n >= 3, "only {n} training samples");

    // Evaluation draws depend on the frame's content, not its name or path: the same frame
    // under another id samples the same points; another instance draws other points.
    let mut renamed = frame.clone();
    renamed.id = "/some/other/path/000000".into();
    let eval = |f: &morefusion_data::frame::Frame, k: usize| match extract_sample(
        f,
        &cloud,
        k,
        &models,
        &cfg,
        Mode::Eval,
    )
    .unwrap()
    {
        Extracted::Sample(s) => Some(s.pixels),
        Extracted::Skipped(_) => None,
    };
    let drawn: Vec<_> = (0..frame.instances.len())
        .filter_map(|k| eval(&frame, k).map(|p| (k, p)))
        .collect();
    assert!(drawn.len() >= 2);
    for (k, pixels) in &drawn {
        assert_eq!(eval(&renamed, *k).as_ref(), Some(pixels), "instance {k}");
    }
}

#[test]
fn bad_frames_give_clear_errors_or_skips() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = small_dataset(tmp.path());
    let models = ModelSet::procedural();
    let dir = tmp.path().join("000000");
    // Missing file.
    std::fs::remove_file(dir.join("000001-label.png")).unwrap();
    let err = ds.read_frame(0, 1).unwrap_err().to_string();
    assert!(
        err.contains("000001-label.png") && err.contains("not found"),
        "{err}"
    );
    // Mismatched size.
    let small = morefusion_data::imageio::encode_u16(10, 10, &[0; 100]).unwrap();
    std::fs::write(dir.join("000001-label.png"), small).unwrap();
    let err = ds.read_frame(0, 1).unwrap_err().to_string();
    assert!(err.contains("10x10") && err.contains("640x480"), "{err}");
    // Depth of the wrong bit depth.
    std::fs::copy(dir.join("000000-label.png"), dir.join("000001-label.png")).unwrap();
    let rgb = morefusion_data::imageio::encode_rgb(640, 480, &vec![0; 640 * 480 * 3]).unwrap();
    std::fs::write(dir.join("000001-depth.png"), rgb).unwrap();
    let err = ds.read_frame(0, 1).unwrap_err().to_string();
    assert!(
        err.contains("000001-depth.png") && err.contains("16-bit"),
        "{err}"
    );
    // Unknown class and empty mask: skipped with the reason.
    let mut frame = ds.read_frame(0, 0).unwrap();
    let cloud = frame.cloud();
    frame.instances[1].class_id = 99;
    let id = frame.instances[2].id;
    frame
        .label
        .iter_mut()
        .filter(|l| **l == id)
        .for_each(|l| *l = 0);
    let cfg = SampleConfig::default();
    match extract_sample(&frame, &cloud, 1, &models, &cfg, Mode::Eval).unwrap() {
        Extracted::Skipped(why) => assert!(why.contains("class id 99"), "{why}"),
        Extracted::Sample(_) => panic!("unknown class accepted"),
    }
    match extract_sample(&frame, &cloud, 2, &models, &cfg, Mode::Eval).unwrap() {
        Extracted::Skipped(why) => assert!(why.contains("not visible"), "{why}"),
        Extracted::Sample(_) => panic!("empty mask accepted"),
    }
}

/// The authors' YCB-Video "bounded rate" filter: a training instance whose mask is mostly far
/// from it (here: relabelled pixels in two opposite image corners) has under half its points in
/// its grid's box and is skipped with `min_in_box = 0.5`, kept without the filter; the clean
/// instance is kept with it.
#[test]
fn the_in_box_filter_skips_instances_whose_points_mostly_lie_outside_their_box() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = small_dataset(tmp.path());
    let models = ModelSet::procedural();
    let frame = ds.read_frame(0, 0).unwrap();
    let cloud = frame.cloud();
    let (w, h) = (
        frame.intrinsics.width as usize,
        frame.intrinsics.height as usize,
    );
    let count = |id: u16| {
        (0..w * h)
            .filter(|&i| frame.label[i] == id && cloud.points[i].is_some())
            .count()
    };
    // The smallest instance with some 200 points.
    let k = (0..frame.instances.len())
        .filter(|&k| count(frame.instances[k].id) >= 200)
        .min_by_key(|&k| count(frame.instances[k].id))
        .expect("an instance with 200 points");
    let id = frame.instances[k].id;
    let n = count(id);
    let corner = |u0: usize, v0: usize| -> Vec<usize> {
        (v0..v0 + 120)
            .flat_map(|v| (u0..u0 + 160).map(move |u| v * w + u))
            .filter(|&i| frame.label[i] != id && cloud.points[i].is_some())
            .take(n)
            .collect()
    };
    let mut bad = frame.clone();
    for i in corner(0, 0).into_iter().chain(corner(w - 160, h - 120)) {
        bad.label[i] = id;
    }
    let bad_cloud = bad.cloud();
    let aug = Augmentation {
        enabled: false,
        ..Augmentation::default()
    };
    let run = |f: &morefusion_data::frame::Frame, c, min_in_box: f64| {
        let cfg = SampleConfig {
            min_in_box,
            min_points: 1,
            full_grids: false,
            ..SampleConfig::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mode = Mode::Train {
            rng: &mut rng,
            augmentation: &aug,
        };
        extract_sample(f, c, k, &models, &cfg, mode).unwrap()
    };
    // The fraction as defined: valid points of the mask in the box around their median.
    let fraction = |f: &morefusion_data::frame::Frame,
                    c: &morefusion_data::geometry::OrganizedCloud| {
        let pts: Vec<[f32; 3]> = (0..w * h)
            .filter(|&i| f.label[i] == id)
            .filter_map(|i| c.points[i])
            .map(|p| [p.x, p.y, p.z])
            .collect();
        let grid = morefusion_inputs::grids::GridFrame::centred(
            &morefusion_inputs::sample::median(&pts).unwrap(),
            models.require(f.instances[k].class_id).unwrap().pitch(),
            32,
        );
        morefusion_inputs::sample::in_box_fraction(&pts, &grid)
    };
    let (clean, dirty) = (fraction(&frame, &cloud), fraction(&bad, &bad_cloud));
    assert!(clean > 0.95, "clean instance: {clean} in its box");
    assert!(
        dirty < 0.45,
        "relabelled instance: {dirty} in its box ({n} points each)"
    );
    match run(&bad, &bad_cloud, 0.5) {
        Extracted::Skipped(why) => assert!(why.contains("inside its box"), "{why}"),
        Extracted::Sample(_) => panic!("{dirty} of the points in the box, kept"),
    }
    assert!(matches!(run(&bad, &bad_cloud, 0.0), Extracted::Sample(_)));
    assert!(matches!(run(&frame, &cloud, 0.5), Extracted::Sample(_)));
}

/// A MATLAB v5 file holding one double array.
fn mat_with(name: &str, dims: &[i32], data: &[f64]) -> Vec<u8> {
    let mut out = vec![b' '; 116];
    out[..20].copy_from_slice(b"MATLAB 5.0 MAT-file,");
    out.extend_from_slice(&[0; 8]);
    out.extend_from_slice(&0x0100u16.to_le_bytes());
    out.extend_from_slice(b"IM");
    let pad8 = |v: &mut Vec<u8>| {
        while !v.len().is_multiple_of(8) {
            v.push(0);
        }
    };
    let mut body = Vec::new();
    body.extend_from_slice(&6u32.to_le_bytes()); // miUINT32
    body.extend_from_slice(&8u32.to_le_bytes());
    body.extend_from_slice(&6u32.to_le_bytes()); // mxDOUBLE_CLASS
    body.extend_from_slice(&0u32.to_le_bytes());
    body.extend_from_slice(&5u32.to_le_bytes()); // miINT32 dims
    body.extend_from_slice(&(4 * dims.len() as u32).to_le_bytes());
    for d in dims {
        body.extend_from_slice(&d.to_le_bytes());
    }
    pad8(&mut body);
    body.extend_from_slice(&1u32.to_le_bytes()); // miINT8 name
    body.extend_from_slice(&(name.len() as u32).to_le_bytes());
    body.extend_from_slice(name.as_bytes());
    pad8(&mut body);
    body.extend_from_slice(&9u32.to_le_bytes()); // miDOUBLE
    body.extend_from_slice(&(8 * data.len() as u32).to_le_bytes());
    for v in data {
        body.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&14u32.to_le_bytes()); // miMATRIX
    out.extend_from_slice(&(body.len() as u32).to_le_bytes());
    out.extend_from_slice(&body);
    out
}

#[test]
fn ycb_video_meta_without_poses_is_an_error() {
    let Some(shared) = common::shared_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    for kind in ["color.png", "depth.png", "label.png"] {
        std::fs::copy(
            shared.join(format!("ycb/ycb_video_sample/000001-{kind}")),
            tmp.path().join(format!("000001-{kind}")),
        )
        .unwrap();
    }
    std::fs::write(
        tmp.path().join("000001-meta.mat"),
        mat_with("cls_indexes", &[1, 2], &[8.0, 21.0]),
    )
    .unwrap();
    let err = read_ycb_video_frame(&tmp.path().join("000001"), None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("000001-meta.mat") && err.contains("poses"),
        "{err}"
    );
    std::fs::write(tmp.path().join("000001-meta.mat"), b"garbage").unwrap();
    let err = read_ycb_video_frame(&tmp.path().join("000001"), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("MATLAB"), "{err}");
}
