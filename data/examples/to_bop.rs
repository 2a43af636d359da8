//! Copies the scenes of a generated Cluttered-YCB dataset into a BOP split (`rgb/`, `depth/`,
//! `mask_visib/`, `scene_gt.json`, `scene_camera.json`, ...), for trying the BOP readers on
//! data whose truth is known:
//!
//! `cargo run --release --example to_bop -- <dataset> <bop_split_dir> [scene ...]`
//!
//! Without scene ids every scene of the dataset is copied. `tools/refactor_check.sh` uses it.

use std::path::PathBuf;

use morefusion_data::bop;
use morefusion_data::frame::{ClutteredYcb, SplitName};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [dataset, out, scenes @ ..] = args.as_slice() else {
        return Err("usage: to_bop <dataset> <bop_split_dir> [scene ...]".into());
    };
    let ds = ClutteredYcb::open(&PathBuf::from(dataset))?;
    let pairs = ds.frames(SplitName::All)?;
    let mut wanted: Vec<u32> = scenes
        .iter()
        .map(|s| s.parse::<u32>().map_err(|e| format!("scene `{s}`: {e}")))
        .collect::<Result<_, _>>()?;
    if wanted.is_empty() {
        wanted = pairs.iter().map(|&(s, _)| s).collect();
        wanted.dedup();
    }
    for scene in wanted {
        let frames = pairs
            .iter()
            .filter(|&&(s, _)| s == scene)
            .map(|&(s, f)| Ok((f, ds.read_frame(s, f)?)))
            .collect::<Result<Vec<_>, morefusion_data::error::DataError>>()?;
        if frames.is_empty() {
            return Err(format!("scene {scene}: not in {dataset}").into());
        }
        let rows: Vec<_> = frames.iter().map(|(f, fr)| (*f, fr)).collect();
        bop::write_scene(&PathBuf::from(out), scene, &rows)?;
        println!("scene {scene}: {} frames -> {out}/{scene:06}", rows.len());
    }
    Ok(())
}
