//! `morefusion compare`: two evaluations of the same instances (eval's `results.json`, plain or
//! gzip-compressed), their ADD(-S) / ADD-S AUC differences over all instances and below 0.3
//! visibility, each with a paired scene-bootstrap 95% interval (`data::paired_bootstrap`); the
//! files are read and paired by `train::eval_results`. `--with-a` / `--with-b` add replicates
//! (networks trained with other seeds) whose metrics are averaged into their side's.

use std::path::{Path, PathBuf};

use anyhow::bail;
use morefusion_data::atomic::write_atomic;
use morefusion_data::error_table::{ErrorEntry, OCCLUDED_VISIBILITY};
use morefusion_data::paired_bootstrap::{
    CONFIDENCE, Difference, GroupComparison, PairedInstance, Replicates, compare_replicates,
};
use morefusion_train::eval_results::{pair, read_results, results_file};
use serde_json::json;

/// Below this many scenes the percentile interval under-covers (a bootstrap sees only the
/// scenes it has); the output says so.
const FEW_SCENES: usize = 10;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Evaluation A: an eval output folder or its `results.json` / `results.json.gz`.
    a: PathBuf,
    /// Evaluation B, of the same instances (same dataset, split and frames).
    b: PathBuf,
    /// Another evaluation on A's side, of the same instances (a replicate: the same recipe
    /// trained with another seed); A's metrics are then the mean over its evaluations.
    /// Repeatable.
    #[arg(long = "with-a", value_name = "EVAL")]
    with_a: Vec<PathBuf>,
    /// Another evaluation on B's side, as `--with-a`. Repeatable.
    #[arg(long = "with-b", value_name = "EVAL")]
    with_b: Vec<PathBuf>,
    /// Bootstrap resamples of the scenes.
    #[arg(long, default_value_t = 2000)]
    resamples: usize,
    /// Seed of the resampling (the same seed gives the same intervals).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the comparison as JSON to this file.
    #[arg(long)]
    out: Option<PathBuf>,
}

fn row(what: &str, d: &Difference) -> String {
    format!(
        "| {what} | {:.1} | {:.1} | {:+.1} | [{:+.1}, {:+.1}] | {:.1}% |",
        d.a,
        d.b,
        d.difference,
        d.low,
        d.high,
        100.0 * d.a_ahead
    )
}

fn difference_json(d: &Difference) -> serde_json::Value {
    json!({"a": d.a, "b": d.b, "difference": d.difference, "low": d.low, "high": d.high, "a_ahead": d.a_ahead})
}

fn group_json(g: &GroupComparison) -> serde_json::Value {
    json!({
        "instances": g.instances, "scenes": g.scenes,
        "add_or_add_s_class_mean": difference_json(&g.class_mean),
        "add_or_add_s_pooled": difference_json(&g.pooled),
        "add_s_class_mean": difference_json(&g.add_s_class_mean),
    })
}

/// The most bootstrap resamples `compare` takes (each resample is a pass over the instances).
const MAX_RESAMPLES: usize = 1_000_000;

pub fn run(a: Args) -> anyhow::Result<()> {
    if !(1..=MAX_RESAMPLES).contains(&a.resamples) {
        bail!(
            "--resamples {}: expected 1..={MAX_RESAMPLES} (2000 gives stable 95% intervals)",
            a.resamples
        );
    }
    let side_a: Vec<&PathBuf> = std::iter::once(&a.a).chain(&a.with_a).collect();
    let side_b: Vec<&PathBuf> = std::iter::once(&a.b).chain(&a.with_b).collect();
    distinct_evaluations(&side_a, &side_b)?;
    if let Some(out) = &a.out {
        super::writable_file("--out", out)?;
        let inputs: Vec<&Path> = side_a.iter().chain(&side_b).map(|p| p.as_path()).collect();
        super::not_an_input("--out", out, &inputs)?;
    }
    let all = read_replicates(&side_a, &side_b)?;
    let occluded = all.filter(|e| e.visibility < OCCLUDED_VISIBILITY);
    let groups = [
        (
            "all instances",
            compare_replicates(&all, a.resamples, a.seed),
        ),
        (
            "visibility < 0.3",
            compare_replicates(&occluded, a.resamples, a.seed),
        ),
    ];
    println!("A: {}\nB: {}", names(&side_a), names(&side_b));
    if side_a.len() + side_b.len() > 2 {
        println!(
            "\neach side's metrics are the mean over its evaluations; the intervals resample the \
             test scenes, not the replicates"
        );
    }
    for (name, g) in &groups {
        println!(
            "\n{name}: {} instances from {} scenes; {:.0}% intervals from {} scene resamples (paired)\n",
            g.instances,
            g.scenes,
            100.0 * CONFIDENCE,
            a.resamples
        );
        if g.scenes < FEW_SCENES {
            println!(
                "note: only {} scenes; a bootstrap over so few gives intervals that are too narrow\n",
                g.scenes
            );
        }
        println!("| AUC | A | B | A - B | interval | resamples with A ahead |");
        println!("|---|---:|---:|---:|---|---:|");
        println!("{}", row("ADD(-S), class mean", &g.class_mean));
        println!("{}", row("ADD(-S), pooled", &g.pooled));
        println!("{}", row("ADD-S, class mean", &g.add_s_class_mean));
    }
    if let Some(out) = &a.out {
        let doc = json!({
            "a": a.a.display().to_string(), "b": a.b.display().to_string(),
            "with_a": a.with_a.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "with_b": a.with_b.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "resamples": a.resamples, "seed": a.seed, "confidence": CONFIDENCE,
            "all": group_json(&groups[0].1), "below_0.3_visibility": group_json(&groups[1].1),
        });
        write_atomic(out, serde_json::to_string_pretty(&doc)?.as_bytes())?;
        println!("\nwrote {}", out.display());
    }
    Ok(())
}

/// Refuses an evaluation given twice (A against itself, A as its own replicate, a replicate
/// listed twice), whatever the spelling: a folder and its `results.json`, a link, `..`. A
/// comparison with itself would report a difference of exactly 0 with an interval of
/// [0, 0]; a replicate counted twice would weigh one training seed double.
fn distinct_evaluations(side_a: &[&PathBuf], side_b: &[&PathBuf]) -> anyhow::Result<()> {
    let named: Vec<(String, &PathBuf)> = side_a
        .iter()
        .enumerate()
        .map(|(k, p)| {
            (
                if k == 0 {
                    "EVAL_A".into()
                } else {
                    "--with-a".into()
                },
                *p,
            )
        })
        .chain(side_b.iter().enumerate().map(|(k, p)| {
            (
                if k == 0 {
                    "EVAL_B".into()
                } else {
                    "--with-b".into()
                },
                *p,
            )
        }))
        .collect();
    let files: Vec<PathBuf> = named
        .iter()
        .map(|(_, p)| results_file(p).unwrap_or_else(|_| p.to_path_buf()))
        .collect();
    for i in 0..files.len() {
        for j in i + 1..files.len() {
            if same_file::is_same_file(&files[i], &files[j]).unwrap_or(false) {
                bail!(
                    "{} {} and {} {} are the same evaluation ({}): compare two different \
                     evaluations, each replicate once",
                    named[i].0,
                    named[i].1.display(),
                    named[j].0,
                    named[j].1.display(),
                    files[i].display()
                );
            }
        }
    }
    Ok(())
}

/// The paths of one side, joined with ` + `.
fn names(side: &[&PathBuf]) -> String {
    let names: Vec<String> = side.iter().map(|p| p.display().to_string()).collect();
    names.join(" + ")
}

/// Reads every evaluation of both sides once and pairs each with A's first (the same instances,
/// in its order); refuses an evaluation of other instances, naming both files.
fn read_replicates(side_a: &[&PathBuf], side_b: &[&PathBuf]) -> anyhow::Result<Replicates> {
    let first = read_results(side_a[0])?;
    let own = pair(&first, &first, (side_a[0], side_a[0]))?;
    let entries =
        |pairs: &[PairedInstance]| -> Vec<ErrorEntry> { pairs.iter().map(|p| p.b).collect() };
    let others = |paths: &[&PathBuf]| -> anyhow::Result<Vec<Vec<ErrorEntry>>> {
        paths
            .iter()
            .map(|path| {
                Ok(entries(&pair(
                    &first,
                    &read_results(path)?,
                    (side_a[0], path),
                )?))
            })
            .collect()
    };
    let mut a = vec![entries(&own)];
    a.extend(others(&side_a[1..])?);
    Ok(Replicates {
        scenes: own.iter().map(|p| p.scene).collect(),
        a,
        b: others(side_b)?,
    })
}
